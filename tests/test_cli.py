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
        (["run", "--set", "time.t_end=soon"], "time.t_end: Value error, must be a number, got 'soon'"),
        (["run", "--set", "output.usd_stride=[2]"], "output.usd_stride"),
        (["run", "--set", "domain.cells=[-16,16]"], "every entry must be >= 4"),
        (["run", "--restart", "nowhere/step_00000010.h5"], "restart file nowhere/step_00000010.h5 does not exist"),
        (["run", "taylor-green", "--restart", "."], "give a scene or --restart, not both"),
        (["plot", "nowhere"], "nowhere is not a folder"),
    ],
)
def test_bad_input_is_one_line(tmp_path, args, words):
    extra = ["--device", "cpu", "--out", str(tmp_path / "o")] if args[0] == "run" else []
    res = run_cli(*args, *extra, cwd=tmp_path)
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("warp-rsph: error")]
    assert len(lines) == 1 and words in lines[0], res.stderr
    assert not (tmp_path / "o").exists()  # nothing is created before the input is known to be good


TINY = ["--device", "cpu", "--set", "domain.cells=[16,16]", "--set", "output.diagnostics_every=5"]


def test_existing_output_folder_needs_overwrite(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "diagnostics.h5").write_text("an older run")
    (out / "notes.txt").write_text("mine")
    res = run_cli("run", *TINY, "--out", str(out), "--t-end", "0.005")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("warp-rsph: error")]
    assert len(lines) == 1 and "exists and is not empty; pass --overwrite" in lines[0]
    assert (out / "diagnostics.h5").read_text() == "an older run"
    res = run_cli("run", *TINY, "--out", str(out), "--t-end", "0.005", "--overwrite", "--quiet")
    assert res.returncode == 0, res.stderr
    assert h5py.is_hdf5(out / "diagnostics.h5") and (out / "notes.txt").read_text() == "mine"
    assert "scene taylor-green" not in res.stdout  # --quiet: no report


def read_state(path):
    with h5py.File(path) as f:
        return {k: f["state"][k][()] for k in f["state"]}, int(f.attrs["step_count"])


def test_restart_continues_bit_for_bit(tmp_path):
    """A run to 30 steps with checkpoints every 10; then --restart from step 10 into a new folder and in place:
    both end in the uninterrupted run's final state and field frames, bit for bit."""
    a, b = tmp_path / "a", tmp_path / "b"
    t_end = str(30 * 0.2 / 269)  # 30 steps of the 16^2 time step
    common = [*TINY, "--set", "output.checkpoint_every=10", "--set", "output.fields_every=10", "--quiet"]
    res = run_cli("run", *common, "--out", str(a), "--t-end", t_end)
    assert res.returncode == 0, res.stderr
    final, step = read_state(a / "checkpoints" / "step_00000030.h5")
    assert step == 30
    with h5py.File(a / "fields.h5") as f:
        last_frame = {k: v[()] for k, v in f["fields/step_00000030"].items()}

    res = run_cli("run", "--restart", str(a / "checkpoints" / "step_00000020.h5"), "--device", "cpu", "--out", str(b),
                  "--quiet")  # fmt: skip
    assert res.returncode == 0, res.stderr
    state, step = read_state(b / "checkpoints" / "step_00000030.h5")
    assert step == 30
    for k in final:
        assert state[k].tobytes() == final[k].tobytes(), k
    with h5py.File(b / "fields.h5") as f:
        assert sorted(f["fields"]) == ["step_00000020", "step_00000030"]  # a new folder starts at the checkpoint
        for k, v in last_frame.items():
            assert f["fields/step_00000030"][k][()].tobytes() == v.tobytes(), k

    # in place, from the run folder's latest pointer, going on to 40 steps: no --overwrite needed
    res = run_cli("run", "--restart", str(a), "--device", "cpu", "--t-end", str(40 * 0.2 / 269))
    assert res.returncode == 0, res.stderr
    assert "from step 30" in res.stdout
    _, step = read_state(a / "checkpoints" / "step_00000040.h5")
    assert step == 40 and (a / "checkpoints" / "latest").read_text().strip() == "step_00000040.h5"


def test_ctrl_c_writes_a_checkpoint_and_exits_130(tmp_path):
    import signal
    import time

    import warp_rsph as wr
    from warp_rsph.io.checkpoint import load_checkpoint

    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "warp_rsph.cli", "run", *TINY, "--out", str(out), "--t-end", "50",
                             "--set", "output.fields_every=5"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    try:
        deadline = time.time() + 120
        while not (out / "fields.h5").exists() and time.time() < deadline:  # the run is stepping
            time.sleep(0.1)
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "stopped at step" in stderr and "--restart" in stderr
    ck = load_checkpoint(out)
    assert 0 < ck.step_count < 50 / ck.dt
    # the checkpoint holds the state of an uninterrupted run after that many steps, bit for bit
    sim = wr.Simulation(wr.scene_from_dict(ck.scene), device="cpu")
    assert sim.dt == ck.dt
    sim.step(ck.step_count)
    for name, arr in ck.arrays.items():
        assert getattr(sim.state, name).numpy().tobytes() == arr.tobytes(), name


def test_plot_writes_pngs(tmp_path):
    out = tmp_path / "o"
    res = run_cli("run", *TINY, "--out", str(out), "--t-end", "0.02", "--quiet", "--set", "output.fields_every=10")
    assert res.returncode == 0, res.stderr
    res = run_cli("plot", str(out))
    assert res.returncode == 0, res.stderr
    names = sorted(p.name for p in (out / "plots").iterdir())
    assert names == ["energy.png", "mass.png", "vorticity.png"]  # no force coefficients in this scene
    for name in names:
        assert (out / "plots" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    from warp_rsph.io.hdf5 import read_fields
    from warp_rsph.plot import plot_run, vorticity_image

    img, extent, t = vorticity_image(out / "fields.h5")
    fields, frame = read_fields(out / "fields.h5")
    assert t == frame["time"] == pytest.approx(0.02)
    np.testing.assert_array_equal(img, fields["vorticity"].reshape(16, 16))  # lattice order: x fastest
    assert extent == pytest.approx((-1 / 32, 1 - 1 / 32, -1 / 32, 1 - 1 / 32))
    # force coefficients, when the diagnostics have them, get their own plot
    with h5py.File(out / "diagnostics.h5", "a") as f:
        n = len(f["diagnostics/time"])
        f["diagnostics"].create_dataset("drag_coefficient", data=np.ones((n, 1)))
    assert "forces.png" in [p.name for p in plot_run(out, tmp_path / "p")]


def test_info_names_warp_and_the_cpu():
    res = run_cli("info")
    assert res.returncode == 0
    assert "warp-rsph" in res.stdout and "warp 1." in res.stdout and "cpu" in res.stdout


def test_scenes_lists_builtins():
    res = run_cli("scenes")
    assert res.returncode == 0
    assert "taylor-green " in res.stdout and "taylor-green-3d" in res.stdout
    assert "2D Taylor-Green vortex on the periodic unit square" in res.stdout  # the description of each scene


def test_bench_smoke():
    """The benchmark runs on a tiny lattice and reports a positive rate for both neighbour paths."""
    res = run_cli("bench", "--device", "cpu", "--dim", "2", "--cells", "16", "--repeats", "2", "--steps", "2")
    assert res.returncode == 0, res.stderr
    rows = [ln for ln in res.stdout.splitlines() if ln.startswith("| cpu")]
    assert len(rows) == 2
    rates = [float(r.split("|")[-2]) for r in rows]
    assert all(r > 0 for r in rates)


def test_bench_kernels_smoke():
    """The per-kernel benchmark reports every kernel of the step with a positive rate and the copy bandwidth."""
    res = run_cli("bench", "--device", "cpu", "--kernels", "--dim", "2", "--cells", "16", "--repeats", "1")
    assert res.returncode == 0, res.stderr
    assert "copy bandwidth" in res.stdout
    rows = [ln for ln in res.stdout.splitlines() if ln.startswith("| ") and not ln.startswith("| kernel")]
    names = [r.split("|")[1].strip() for r in rows]
    for expected in ("eval_divergence (lattice)", "eval_momentum_rhs (lattice)", "eval_divergence (lattice lanes)",
                     "eval_momentum_rhs (lattice lanes)", "remesh (scatter + finalize)", "hash_grid_build",
                     "reset_levelset + ghost_density"):  # fmt: skip
        assert expected in names, names
    assert all(float(r.split("|")[4]) > 0 for r in rows)
