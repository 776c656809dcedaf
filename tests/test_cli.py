"""The command line, driven as a subprocess: output layout and one-line errors."""

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "warp_rsph.cli", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300)  # fmt: skip


def test_run_writes_diagnostics(tmp_path):
    out = tmp_path / "run"
    res = run_cli("run", "--device", "cpu", "--out", str(out), "--t-end", "0.02", "--set", "domain.cells=[16,16]",
                  "--set", "output.diagnostics_every=5")  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "Taylor-Green L1 error" in res.stdout
    err = float(res.stdout.split("solution:")[1].split()[0])
    assert 0.0 < err < 0.02
    with h5py.File(out / "diagnostics.h5") as f:
        g = f["diagnostics"]
        t = g["time"][()]
        assert t[0] == 0.0 and t[-1] == pytest.approx(0.02)
        assert np.all(np.diff(g["step"][()]) > 0)
        assert g["momentum"].shape == (len(t), 3)
        m = g["mass"][()]
        assert np.max(np.abs(m - m[0])) / m[0] < 1e-12
        assert np.all(np.diff(g["kinetic_energy"][()]) < 0)
        assert json.loads(f.attrs["scene"])["domain"]["cells"] == [16, 16]
        assert f.attrs["precision"] == "float64"


@pytest.mark.parametrize(
    "args, words",
    [
        (["run", "--set", "domain.cells=[-4,16]"], "domain.cells"),
        (["run", "--set", "fluid.colour=1"], "unknown scene key 'fluid.colour'"),
        (["run", "--set", "time.dt=1.0"], "time.dt"),
        (["run", "missing.toml"], "neither a file nor a built-in scene"),
    ],
)
def test_bad_input_is_one_line(tmp_path, args, words):
    res = run_cli(*args, "--device", "cpu", "--out", str(tmp_path / "o"))
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("warp-rsph: error")]
    assert len(lines) == 1 and words in lines[0], res.stderr


def test_scenes_lists_builtins():
    res = run_cli("scenes")
    assert res.returncode == 0
    assert "taylor-green " in res.stdout and "taylor-green-3d" in res.stdout


def test_bench_smoke():
    """The benchmark runs on a tiny lattice and reports a positive rate for both neighbour paths."""
    res = run_cli("bench", "--device", "cpu", "--dim", "2", "--cells", "16", "--repeats", "2", "--steps", "2")
    assert res.returncode == 0, res.stderr
    rows = [ln for ln in res.stdout.splitlines() if ln.startswith("| cpu")]
    assert len(rows) == 2
    rates = [float(r.split("|")[-2]) for r in rows]
    assert all(r > 0 for r in rates)
