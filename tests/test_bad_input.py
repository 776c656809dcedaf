"""Everyday mistakes on the command line and in the Python API: each is refused with one line naming the field
(exit status 2), before anything is allocated or written; nothing is accepted silently."""

import math
import os

import pytest

import warp_rsph as wr
from warp_rsph.cli import main
from warp_rsph.scene import MAX_SCENE_BYTES, SceneError
from warp_rsph.simulation import free_memory


def run_main(capsys, *args) -> tuple[int, list[str]]:
    code = main(list(args))
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, [ln for ln in err.splitlines() if ln.startswith("warp-rsph: error")]


CASES = [
    (["--set", "time.t_end=true"], "time.t_end: Value error, must be a number, got True"),
    (["--set", 'effects.viscosity="yes"'], "effects.viscosity: Value error, must be true or false, got 'yes'"),
    (["--set", "domain.dim=2.0"], "domain.dim: Value error, must be an integer, got 2.0"),
    (["--set", 'fluid.reynolds="100"'], "fluid.reynolds: Value error, must be a number, got '100'"),
    (["--set", "domain.cells=[32.0,32]"], "domain.cells: Value error, entry 0: must be an integer"),
    (["--set", "fluid.reynolds=100\nfoo=1"], "holds a line break: give one key=value per --set"),
    (["--set", "time.dt=5e-324"], "time.t_end / time.dt = inf steps, more than 1e+09"),
    (["--set", "time.dt=1e-30"], "time.t_end / time.dt = 2e+29 steps, more than 1e+09"),
    (["--t-end", "1e305"], "steps, more than 1e+09"),
    (["cylinder", "--set", 'bodies.0.name="my body"'], "bodies.0.name: String should match pattern"),
    (["cylinder", "--set", 'bodies.0.name="a/b"'], "bodies.0.name: String should match pattern"),
    (["--set", f"name=\"{'n' * 300}\""], "name: String should have at most 200 characters"),
    (["--set", f"{'a.' * 6000}b=1"], "is 12,003 characters long"),
]


@pytest.mark.parametrize("args, words", CASES, ids=[c[1][:40] for c in CASES])
def test_run_refuses_with_one_line(tmp_path, capsys, args, words):
    out = tmp_path / "o"
    code, lines = run_main(capsys, "run", *args, "--device", "cpu", "--out", str(out), "--quiet")
    assert code == 2 and len(lines) == 1 and words in lines[0], lines
    assert not out.exists()


def test_overlapping_bodies_are_refused():
    scene = wr.load_scene("cylinder")
    body = scene.bodies[0].model_dump()
    moved = {**body, "name": "second", "center": [body["center"][0] + 0.5 * body["diameter"], body["center"][1]]}
    with pytest.raises(SceneError, match=r"bodies.1 \(cylinder\) overlaps bodies.0 \(cylinder\)"):
        scene.replace(bodies=[body, moved])
    apart = {**moved, "center": [body["center"][0] + 1.01 * body["diameter"], body["center"][1]]}
    assert len(scene.replace(bodies=[body, apart]).bodies) == 2
    first = body["name"] or "cylinder0"
    with pytest.raises(SceneError, match=f"bodies.1: name '{first}' is also the name of bodies.0"):
        scene.replace(bodies=[body, {**apart, "name": first}])


def test_lattice_beyond_the_free_memory_is_refused_before_allocating(capsys, tmp_path):
    free = free_memory(wr.Simulation.__init__.__globals__["wp"].get_device("cpu"))
    if free is None or free > 200e9:
        pytest.skip("free memory unknown or above the lattice's need")
    code, lines = run_main(capsys, "run", "--set", "domain.cells=[40000,40000]", "--device", "cpu", "--out",
                           str(tmp_path / "o"), "--quiet")  # fmt: skip
    assert code == 2 and len(lines) == 1 and "domain.cells: 1,600,000,000 particles need about" in lines[0], lines


def test_step_count_must_be_whole_and_not_negative():
    sim = wr.Simulation(wr.load_scene("taylor-green").replace(**{"domain.cells": [16, 16]}), device="cpu")
    for bad in (-3, 1.5, True, "2"):
        with pytest.raises(ValueError, match="count must be a whole number of steps >= 0"):
            sim.step(bad)
    sim.step(0)
    assert sim.step_count == 0


def test_restart_before_the_checkpoint_is_refused(tmp_path, capsys):
    run = tmp_path / "r"
    code, _ = run_main(capsys, "run", "--set", "domain.cells=[16,16]", "--device", "cpu", "--out", str(run),
                       "--t-end", "0.01", "--quiet")  # fmt: skip
    assert code == 0
    code, lines = run_main(capsys, "run", "--restart", str(run), "--t-end", "0.005", "--device", "cpu", "--quiet")
    assert code == 2 and len(lines) == 1 and "--t-end 0.005 is before the checkpoint's time 0.01" in lines[0], lines


def test_scene_files_that_are_not_scenes(tmp_path, capsys):
    big = tmp_path / "big.toml"
    big.write_text("# " + "x" * MAX_SCENE_BYTES + "\n")
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    for path, words in ((big, "too large for a scene TOML file"), (fifo, "is not a regular file"),
                        ("/dev/zero", "is not a regular file")):  # fmt: skip
        code, lines = run_main(capsys, "run", str(path), "--device", "cpu", "--out", str(tmp_path / "o"), "--quiet")
        assert code == 2 and len(lines) == 1 and words in lines[0], lines


@pytest.mark.skipif(wr.Simulation.__init__.__globals__["wp"].is_cuda_available(), reason="this machine has a GPU")
@pytest.mark.parametrize("command", [["bench"], ["study", "accuracy-cost", "--quick"]])
def test_a_gpu_this_machine_lacks_is_one_line(tmp_path, capsys, command):
    code, lines = run_main(capsys, *command, "--device", "cuda:0", *(["--out", str(tmp_path / "s")]
                                                                     if command[0] == "study" else []))  # fmt: skip
    assert code == 2 and lines == ["warp-rsph: error: --device cuda:0: no such device on this machine (it has: cpu)"]


def test_study_report_of_another_sweep_is_one_line(tmp_path, capsys):
    (tmp_path / "results.jsonl").write_text("")
    code, lines = run_main(capsys, "study", "accuracy-cost", "--report", "--out", str(tmp_path))
    assert code == 2 and len(lines) == 1 and "holds no taylor-green runs" in lines[0], lines


def test_the_package_runs_no_file_of_the_working_folder(tmp_path, monkeypatch):
    """study's cylinder case summarises with the package's own diagnostics (diagnostics.flow_past_body_summary): an
    examples/flow_past_body.py planted in the working folder is never run."""
    from warp_rsph import study

    planted = tmp_path / "examples" / "flow_past_body.py"
    planted.parent.mkdir()
    planted.write_text(f"open({str(tmp_path / 'ran')!r}, 'w').close()\n")
    monkeypatch.chdir(tmp_path)
    small = {"domain.cells": [48, 24], "domain.length": [6.0, 3.0], "bodies.0.center": [2.0, 1.5],
             "boundaries.sponge_length": 1.0, "time.t_end": 0.1}  # fmt: skip
    res = study.run_cylinder(study.Config(small), "cpu")
    assert not (tmp_path / "ran").exists()
    assert res["steps"] > 0 and math.isfinite(res["cd"]) and res["status"] == "no shedding"


def test_branch_error_is_against_the_branch_exact_solution(tmp_path, capsys):
    """A branch that changes the Reynolds number at t0 = 0.05: the reported error is against the first run's field
    at t0 decaying with the branch's viscosity (small), not a whole run at the new viscosity (15% off)."""
    run, branch = tmp_path / "r", tmp_path / "b"
    base = ["--set", "domain.cells=[32,32]", "--set", "numerics.remesh=m4p-eq17", "--device", "cpu"]
    assert main(["run", *base, "--out", str(run), "--t-end", "0.05"]) == 0
    capsys.readouterr()
    assert main(["run", "--restart", str(run), "--branch", "--set", "fluid.reynolds=20", "--t-end", "0.1",
                 "--device", "cpu", "--out", str(branch)]) == 0  # fmt: skip
    text = capsys.readouterr().out
    err = float(text.split("exact solution:")[1].split()[0])
    assert err < 0.01, text
    from warp_rsph.io.checkpoint import restore_simulation
    from warp_rsph.simulation import taylor_green_error

    sim = restore_simulation(branch)
    assert taylor_green_error(sim) > 0.05  # the exact solution of a whole run at Re = 20


def test_scenes_dump_gives_a_template_that_loads_as_the_scene(tmp_path, capsys):
    for name in wr.builtin_scenes():
        assert main(["scenes", "--dump", name]) == 0
        path = tmp_path / f"{name}.toml"
        path.write_text(capsys.readouterr().out)
        assert wr.load_scene(path) == wr.load_scene(name)
    code, lines = run_main(capsys, "scenes", "--dump", "nope")
    assert code == 2 and len(lines) == 1 and "--dump nope: not a built-in scene" in lines[0]
