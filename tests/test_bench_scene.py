"""``warp-rsph bench --scene NAME``: a scene's own step is timed (its lattice, integrator, bodies, open boundary), a
row with its name and particle count, nothing written; bad input is one line, exit status 2; a baseline without
``--scene`` is one line and the bench goes on."""

import argparse
import math

import pytest

from warp_rsph.bench import (
    SCENE_OUTPUTS_OFF,
    baseline_scene_rows,
    bench_scene,
    format_scene_comparison,
    neighbours_cell,
    time_scene,
)
from warp_rsph.cli import main
from warp_rsph.scene import load_scene
from warp_rsph.simulation import Simulation


def fake_checkout(folder, body: str):
    """A checkout whose ``warp_rsph.cli.main(argv)`` runs ``body`` (argv in scope); as in test_bench_baseline.py."""
    pkg = folder / "warp_rsph"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    lines = "".join(f"    {ln}\n" for ln in body.splitlines())
    (pkg / "cli.py").write_text(f"import sys\n\n\ndef main(argv):\n{lines}")
    return folder


FAKE_SCENE = """\
from types import SimpleNamespace


class FakeScene:
    def __init__(self, source, over=None):
        self.source, self.over = source, dict(over or {})
        self.name = "small-cylinder"
        self.domain = SimpleNamespace(dim=2, cells=[64, 32])
        self.time = SimpleNamespace(integrator="rk4")
        self.numerics = SimpleNamespace(precision=self.over.get("numerics.precision"))

    def replace(self, **over):
        if "output.checkpoint_every" in over:
            raise KeyError("output.checkpoint_every")  # an output this old checkout does not have
        return FakeScene(self.source, {**self.over, **over})


def load_scene(source):
    if "missing" in str(source):
        raise FileNotFoundError(source)
    return FakeScene(source)
"""

FAKE_SIMULATION = """\
import time


class Simulation:
    def __init__(self, scene, device):
        self.scene, self.device, self.precision = scene, device, "float64"
        open({seen!r}, "a").write(f"{{scene.source}} {{sorted(scene.over.items())}}\\n")

    def step(self, count=1):
        time.sleep(0.02 * count)  # 20 ms a step
"""


def fake_checkout_of_modules(folder, seen):
    """A checkout with only ``warp_rsph.scene.load_scene`` and ``warp_rsph.simulation.Simulation`` (no cli: as
    far as the scene timing goes, an older checkout's shape); the fake records each scene it was given."""
    pkg = folder / "warp_rsph"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "scene.py").write_text(FAKE_SCENE)
    (pkg / "simulation.py").write_text(FAKE_SIMULATION.format(seen=str(seen)))
    return folder


SMALL = """\
name = "small-cylinder"

[domain]
dim = 2
cells = [64, 32]
length = [8.0, 4.0]

[initial]
kind = "rest"

[boundaries]
x = "inflow-outflow"
inflow_velocity = 1.0
ramp_time = 2.0
sponge_length = 2.0

[[bodies]]
kind = "cylinder"
center = [2.5, 2.0]
diameter = 1.0

[time]
t_end = 1.0
dt = 1.0e-3
integrator = "rk4"

[output]
diagnostics_every = 1
fields_every = 1
usd_every = 1
checkpoint_every = 1
"""
"""A small cylinder in an inflow-outflow channel (RK4, the IB) whose every output is due at every step."""


def error_lines(err: str) -> list[str]:
    return [ln for ln in err.splitlines() if ln.startswith("warp-rsph: error")]


def table_row(out: str, name: str) -> list[str]:
    rows = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in out.splitlines() if ln.startswith("|")]
    return [r for r in rows if len(r) == 11 and r[1] == name][-1]  # after the baseline's own table


def test_a_scene_file_is_timed_at_its_own_setup_and_writes_nothing(tmp_path, monkeypatch, capsys):
    """The row has the scene's name, lattice, RK4 and its particles with the open boundary's buffers; the working
    folder holds the scene file only afterwards; a baseline that prints the same row gives the ratio."""
    work = tmp_path / "work"
    work.mkdir()
    (work / "small.toml").write_text(SMALL)
    expected = Simulation(load_scene(work / "small.toml"), device="cpu").state.count
    assert expected > 64 * 32  # the inflow and outflow buffers
    seen = tmp_path / "seen.txt"
    base = fake_checkout_of_modules(tmp_path / "base", seen)
    monkeypatch.chdir(work)
    code = main(["bench", "--device", "cpu", "--scene", "small.toml", "--repeats", "2", "--steps", "1",
                 "--baseline", str(base)])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0, err
    assert sorted(p.name for p in work.iterdir()) == ["small.toml"]
    row = table_row(out.split("before / after:")[0], "small-cylinder")
    assert row[2:9] == ["2", "64x32", f"{expected:,}", "lattice", "scatter", "float64", "rk4"]
    ms = float(row[9])
    assert 0.0 < ms < math.inf
    assert float(row[10]) == pytest.approx(expected / (ms * 1e-3), rel=1e-3)
    # the baseline ran in its own folder: the scene file's path made absolute, its outputs off where it has them
    assert seen.read_text() == (f"{work / 'small.toml'} [('output.fields_every', None), "
                                "('output.usd_every', None)]\n")  # fmt: skip
    comparison = out.split("before / after:")[1]
    line = next(ln for ln in comparison.splitlines() if ln.startswith("| small-cylinder |"))
    cells = [c.strip() for c in line.strip().strip("|").split("|")]
    assert cells[:7] == ["small-cylinder", "2", "64x32", "lattice", "scatter", "float64", "rk4"]
    base_ms = float(cells[7])
    assert base_ms >= 20.0  # the fake's step sleeps 20 ms: the time is the baseline's, measured in its process
    assert float(cells[8]) == ms and float(cells[9].rstrip("x")) == pytest.approx(base_ms / ms, abs=0.01)


def test_a_built_in_body_scene_with_a_smaller_lattice(tmp_path, monkeypatch):
    """The cylinder scene (RK4, the IB, inflow-outflow, a USD output) on a smaller lattice: outputs off, the row's
    particles are the simulation's, the time is positive and finite."""
    monkeypatch.chdir(tmp_path)
    cylinder = load_scene("cylinder")
    assert cylinder.output.usd_every is not None  # the scene has an output that the bench must switch off
    scene = cylinder.replace(**{"domain.cells": [96, 48], "domain.length": [12.0, 6.0], "bodies.0.center": [3.0, 3.0],
                                **SCENE_OUTPUTS_OFF})  # fmt: skip
    row = time_scene(scene, device="cpu", repeats=1, steps=1)
    assert row["scene"] == "cylinder" and row["integrator"] == "rk4" and row["bodies"] == 1
    assert row["lattice"] == "96x48"
    assert row["particles"] == Simulation(scene, device="cpu").state.count > 96 * 48
    assert 0.0 < row["ms_per_step"] < math.inf
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="output.fields_every must be None"):  # the default: a frame per 100 steps
        time_scene(cylinder, device="cpu")
    with pytest.raises(ValueError, match="output.usd_every must be None"):
        time_scene(cylinder.replace(**{"output.fields_every": None}), device="cpu")


def test_bench_scene_switches_every_output_off(tmp_path):
    (tmp_path / "small.toml").write_text(SMALL)
    scene = bench_scene(str(tmp_path / "small.toml"), precision="float32")
    out = scene.output
    assert (out.fields_every, out.usd_every, out.checkpoint_every) == (None, None, None)
    assert scene.numerics.precision == "float32" and scene.time.integrator == "rk4"
    assert bench_scene("cylinder").numerics.precision == load_scene("cylinder").numerics.precision


@pytest.mark.parametrize("argv, line", [
    (["--scene", "no-such-scene"], "warp-rsph: error: scene 'no-such-scene' is neither a file nor a built-in scene"),
    (["--scene", "cylinder", "--cells", "8"], "warp-rsph: error: --scene times each scene at its own setup: --cells "
                                              "cannot go with it"),
    (["--dim", "2", "--scene", "cylinder", "--integrator", "rk4"], "warp-rsph: error: --scene times each scene at "
                                                                   "its own setup: --dim, --integrator cannot"),
    (["--scene", "cylinder", "--kernels"], "warp-rsph: error: --scene times each scene at its own setup: --kernels"),
])  # fmt: skip
def test_bad_scene_input_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys, argv, line):
    """Refused before anything runs: the baseline (here one that would leave a file) is not started."""
    base = fake_checkout(tmp_path / "base", f"open({str(tmp_path / 'ran')!r}, 'w')\nreturn 0")
    monkeypatch.chdir(tmp_path)
    code = main(["bench", "--device", "cpu", *argv, "--baseline", str(base)])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and err.startswith(line)
    assert not (tmp_path / "ran").exists()


def test_a_failing_baseline_scene_timing_is_one_line(tmp_path, capsys):
    """A scene the baseline cannot load: the end of its stderr, then one error line; no comparison."""
    base = fake_checkout_of_modules(tmp_path / "base", tmp_path / "seen.txt")
    args = argparse.Namespace(baseline=str(base), scene=["missing-scene"], precision=None, repeats=1, steps=1)
    assert baseline_scene_rows(args, "cpu") is None
    err = capsys.readouterr().err
    lines = error_lines(err)
    assert len(lines) == 1 and "Traceback" in err  # the child's traceback tail is shown, then the one line
    assert lines[0].startswith(f"warp-rsph: error: --baseline {base}: its scene timing exited with status 1 "
                               "(FileNotFoundError: missing-scene)")  # fmt: skip


def test_ib_passes_time_each_version_and_their_ratio(tmp_path, monkeypatch, capsys):
    """--ib-passes threads lanes fused: a row per version of the boundary-point passes, each a Simulation with that
    ib_lanes / ib_fused (seen by a wrapper), and each one's speed-up over the first (threads)."""
    import warp_rsph.bench as bench

    (tmp_path / "small.toml").write_text(SMALL)
    monkeypatch.chdir(tmp_path)
    made = []
    real = bench.Simulation

    def spy(scene, **kw):
        made.append((kw.get("ib_lanes"), kw.get("ib_fused")))
        return real(scene, **kw)

    monkeypatch.setattr(bench, "Simulation", spy)
    code = main(["bench", "--device", "cpu", "--scene", "small.toml", "--repeats", "1", "--steps", "1",
                 "--ib-passes", "threads", "lanes", "fused"])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0, err
    assert made == [(False, False), (True, False), (None, True)]
    versions = ("threads", "lanes", "fused")
    ms = {v: float(table_row(out, f"small-cylinder [ib {v}]")[9]) for v in versions}
    table = out.split("ib passes, against the first given:")[1]
    line = next(ln for ln in table.splitlines() if ln.startswith("| small-cylinder |"))
    cells = [c.strip() for c in line.strip().strip("|").split("|")]
    assert cells[:3] == ["small-cylinder", "64x32", "float64"]
    assert tuple(float(c) for c in cells[3:6]) == tuple(ms[v] for v in versions)
    for cell, v in zip(cells[6:8], versions[1:], strict=True):
        assert float(cell.rstrip("x")) == pytest.approx(ms["threads"] / ms[v], abs=0.01)


@pytest.mark.parametrize("argv, line", [
    (["--ib-passes", "lanes"], "warp-rsph: error: --ib-passes times body scenes: give it with --scene"),
    (["--scene", "cylinder", "--ib-passes", "lanes", "--baseline", "."], "warp-rsph: error: --ib-passes compares"),
])  # fmt: skip
def test_ib_passes_refused_without_scene_or_with_baseline(tmp_path, monkeypatch, capsys, argv, line):
    monkeypatch.chdir(tmp_path)
    code = main(["bench", "--device", "cpu", *argv])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and err.startswith(line)


def test_neighbour_lanes_time_each_scene_off_and_on(tmp_path, monkeypatch, capsys):
    """--scene ... --neighbour-lanes off on: a row per setting of numerics.neighbour_lanes (the second's neighbours
    'lattice lanes'), each a Simulation of the scene with that setting (seen by a wrapper), and the speed-up of on
    over off; a scene that refuses the lanes (the hash grid) is one line before anything runs."""
    import warp_rsph.bench as bench

    (tmp_path / "small.toml").write_text(SMALL)
    (tmp_path / "hashgrid.toml").write_text(SMALL + '\n[numerics]\nneighbours = "hashgrid"\n')
    monkeypatch.chdir(tmp_path)
    made = []
    real = bench.Simulation

    def spy(scene, **kw):
        made.append(scene.numerics.neighbour_lanes)
        return real(scene, **kw)

    monkeypatch.setattr(bench, "Simulation", spy)
    code = main(["bench", "--device", "cpu", "--scene", "small.toml", "--repeats", "1", "--steps", "1",
                 "--neighbour-lanes", "off", "on"])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0, err
    assert made == [False, True]
    rows = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in out.splitlines() if ln.startswith("| cpu")]
    assert [(r[1], r[5]) for r in rows] == [("small-cylinder", "lattice"), ("small-cylinder", "lattice lanes")]
    ms = [float(r[9]) for r in rows]
    table = out.split("neighbour lanes, against the first given:")[1]
    line = next(ln for ln in table.splitlines() if ln.startswith("| small-cylinder |"))
    cells = [c.strip() for c in line.strip().strip("|").split("|")]
    assert cells[:4] == ["small-cylinder", "64x32", "float64", "rk4"]
    assert [float(c) for c in cells[4:6]] == ms
    assert float(cells[6].rstrip("x")) == pytest.approx(ms[0] / ms[1], abs=0.01)
    made.clear()
    code = main(["bench", "--device", "cpu", "--scene", "hashgrid.toml", "--neighbour-lanes", "off", "on"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and made == []
    assert err.startswith("warp-rsph: error: --scene hashgrid.toml --neighbour-lanes on: ") and \
        "numerics.neighbour_lanes needs numerics.neighbours = 'lattice'" in err


def test_scene_comparison_names_the_passes_this_code_ran():
    """The before / after table's neighbours cell is this code's row's, tiles or lanes included, as in the table of
    the rows."""
    row = {"scene": "sphere", "dim": 3, "lattice": "180x120x120", "neighbours": "lattice", "neighbour_tiles": True,
           "remesh_sums": "gather", "precision": "float32", "integrator": "rk4", "ms_per_step": 10.0}
    base = {("sphere", 3, "180x120x120", "float32", "rk4"): 12.5}
    table = format_scene_comparison(base, [row])
    assert neighbours_cell(row) == "lattice tiles"
    assert "| sphere | 3 | 180x120x120 | lattice tiles | gather | float32 | rk4 | 12.500 | 10.000 | 1.25x |" in table
