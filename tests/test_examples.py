"""Every script in examples/ at a tiny size on the CPU, checked on what it prints or writes; bad input to any of
them is one line and exit status 2."""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"


def run_script(script: str, *args: str, cwd: Path, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, str(EXAMPLES / script), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600)  # fmt: skip
    if check:
        assert proc.returncode == 0, f"{script} {' '.join(args)} exited {proc.returncode}:\n{proc.stderr[-3000:]}"
    return proc


def table_rows(stdout: str) -> list[list[str]]:
    """The rows of the markdown table a script prints last, header and rule left out."""
    lines = [line for line in stdout.splitlines() if line.startswith("|")]
    return [[c.strip() for c in line.strip("|").split("|")] for line in lines[2:]]


def test_every_example_has_a_smoke_test():
    tested = set(re.findall(r'"(\w+\.py)"', Path(__file__).read_text(encoding="utf-8")))
    assert {p.name for p in EXAMPLES.glob("*.py")} <= tested


def test_taylor_green(tmp_path):
    proc = run_script("taylor_green.py", "--device", "cpu", "--cells", "16", "32", "--t-end", "0.02", cwd=tmp_path)
    rows = table_rows(proc.stdout)
    assert [r[0] for r in rows] == ["16^2", "32^2"]
    errors = [float(r[3]) for r in rows]
    assert 0.0 < errors[1] < errors[0] < 2e-3
    assert 1.3 < float(rows[1][4]) < 3.0  # second order, pre-asymptotic at 16^2
    assert all(float(r[6]) < 1e-12 for r in rows)  # m4p remeshing conserves mass to rounding


def test_poiseuille(tmp_path):
    proc = run_script("poiseuille.py", "--device", "cpu", "--cells", "8", "16", "--t-end", "0.5", cwd=tmp_path)
    rows = table_rows(proc.stdout)
    assert [r[0] for r in rows] == ["8^2", "16^2"]
    errors = [float(r[2]) for r in rows]
    assert 0.0 < errors[1] < errors[0] < 5e-3  # against the start-up series, relative to the centre-line velocity
    assert float(rows[1][3]) > 1.0


def test_flow_past_body(tmp_path):
    """A coarse cylinder started by a fast ramp: the drag pushes downstream, the lift is nil by symmetry, the pressure
    is highest at the front stagnation point and lowest near the shoulders."""
    summary = tmp_path / "summary.jsonl"
    proc = run_script("flow_past_body.py", "--device", "cpu", "--set", "domain.cells=[48,24]",
                      "--set", "domain.length=[12.0,6.0]", "--set", "bodies.0.center=[3.0,3.0]",
                      "--set", "boundaries.sponge_length=2.0", "--set", "boundaries.ramp_time=0.5",
                      "--set", "fluid.mach=0.2", "--set", "time.dt=none", "--t-end", "3", "--average-from", "2",
                      "--json", str(summary), cwd=tmp_path)  # fmt: skip
    res = json.loads(summary.read_text().splitlines()[-1])
    printed = re.search(r"Cd = ([-\d.]+)", proc.stdout)
    assert printed and abs(float(printed.group(1)) - res["cd_mean"]) < 1e-4
    assert 0.5 < res["cd_mean"] < 20.0
    assert res["cl_amplitude"] < 0.05 * res["cd_mean"]
    assert math.isnan(res["strouhal"]) and "does not oscillate" in proc.stdout  # a short run says why St is nan
    angle, cp = np.array(res["surface"]["angle_deg"]), np.array(res["surface"]["cp"])
    assert abs(angle[np.argmax(cp)] - 180.0) < 30.0 and 0.5 < cp.max() < 3.0
    assert 50.0 < min(angle[np.argmin(cp)], 360.0 - angle[np.argmin(cp)]) < 130.0


def test_falling_sphere(tmp_path):
    """Released from rest, the sphere first accelerates as (rho_s - rho_f) g / (rho_s + C rho_f), C the added mass
    coefficient, 1/2 for a sphere in an unbounded fluid: below that without the added mass, above half of it."""
    summary = tmp_path / "summary.jsonl"
    t_end = 0.03
    proc = run_script("falling_sphere.py", "--device", "cpu", "--set", "domain.cells=[18,36,18]",
                      "--set", "domain.length=[3.0,6.0,3.0]", "--set", "bodies.0.center=[1.5,4.0,1.5]",
                      "--t-end", str(t_end), "--json", str(summary), cwd=tmp_path)  # fmt: skip
    res = json.loads(summary.read_text().splitlines()[-1])
    rho_s, g = 1.041, 20.0
    without_added_mass = (rho_s - 1.0) * g / rho_s * t_end
    with_added_mass = (rho_s - 1.0) * g / (rho_s + 0.5) * t_end
    assert 0.5 * with_added_mass < res["velocity_end"] < without_added_mass
    assert f"U(t = {t_end:g}) = {res['velocity_end']:.4f}" in proc.stdout
    assert res["max_lateral_velocity"] < 1e-3 * res["velocity_end"] and abs(res["mass_drift"]) < 1e-6
    # the fluid carries the opposite of the sphere's net weight: its momentum balances the sphere's
    volume_s, volume_f = math.pi / 6.0, 3.0 * 6.0 * 3.0 - math.pi / 6.0
    balance = -rho_s * volume_s * res["velocity_end"] / volume_f
    assert abs(res["fluid_velocity_mean"] - balance) < 0.03 * abs(balance)
    assert 0.0 < res["drag_end"] < (rho_s - 1.0) * volume_s * g  # still accelerating: the drag below the net weight


def test_swimmer(tmp_path):
    summary = tmp_path / "summary.jsonl"
    proc = run_script("swimmer.py", "--scene", "swimmer-2d", "--device", "cpu", "--set", "domain.cells=[128,64]",
                      "--set", "domain.length=[2.0,1.0]", "--set", "bodies.0.center=[1.0,0.5]", "--t-end", "0.05",
                      "--json", str(summary), cwd=tmp_path)  # fmt: skip
    res = json.loads(summary.read_text().splitlines()[-1])
    assert res["nonfinite"] == 0 and abs(res["mass_drift"]) < 1e-3
    assert 0.0 < res["tail_beat_amplitude"] < 0.2  # the paper's is 0.16 L once swimming
    assert abs(res["forward_velocity"]) < 0.5 and math.isfinite(res["slip"])
    assert f"U = {res['forward_velocity']:.4f}" in proc.stdout


def test_wall_vorticity(tmp_path):
    summary = tmp_path / "summary.jsonl"
    proc = run_script("wall_vorticity.py", "--device", "cpu", "--cells", "16", "24", "36", "--t-end", "0.05",
                      "--json", str(summary), cwd=tmp_path)  # fmt: skip
    rows = json.loads(summary.read_text().splitlines()[-1])["rows"]
    drag = [r["drag_over_mu_u"] for r in rows]
    # Hasimoto's steady drag of this array is F / (mu U) = 15.4; the flow starting from rest is near it, converging
    assert all(10.0 < f < 30.0 for f in drag) and abs(drag[2] - drag[1]) < abs(drag[1] - drag[0])
    table = {r[0]: r[1:] for r in table_rows(proc.stdout)}
    assert [float(v) for v in table["drag_over_mu_u"][:3]] == pytest.approx(drag, rel=1e-4)
    assert all(r["rms_vorticity_0d"] > 0.0 for r in rows)


def test_body_sweep_runs_give_the_single_runs(tmp_path):
    """body_sweep.py runs every combination together (warp_rsph.concurrent): two Reynolds numbers give, in their
    JSON lines, the drag and lift of flow_past_body.py's runs of the same scenes to the last digit, and a sweep value
    that no scene accepts is one line and exit status 2."""
    small = ["--set", "domain.cells=[48,24]", "--set", "domain.length=[12.0,6.0]", "--set", "bodies.0.center=[3.0,3.0]",
             "--set", "boundaries.ramp_time=0.5", "--set", "fluid.mach=0.2", "--set", "time.dt=none"]  # fmt: skip
    out = tmp_path / "sweep.jsonl"
    proc = run_script("body_sweep.py", "--device", "cpu", *small, "--sweep", "fluid.reynolds", "40", "100",
                      "--t-end", "1", "--average-from", "0.5", "--json", str(out), cwd=tmp_path)  # fmt: skip
    swept = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["sweep"] for r in swept] == [{"fluid.reynolds": 40}, {"fluid.reynolds": 100}]
    assert "2 runs on cpu" in proc.stdout and "0 failed" in proc.stdout
    for r in swept:
        single = tmp_path / f"single-{r['reynolds']:g}.jsonl"
        run_script("flow_past_body.py", "--device", "cpu", *small, "--set", f"fluid.reynolds={r['reynolds']:g}",
                   "--t-end", "1", "--average-from", "0.5", "--json", str(single), cwd=tmp_path)  # fmt: skip
        alone = json.loads(single.read_text().splitlines()[-1])
        for key in ("cd_mean", "cd_std", "cl_amplitude", "steps", "particles"):
            assert r[key] == alone[key], key
    assert swept[0]["cd_mean"] != swept[1]["cd_mean"]
    bad = run_script("body_sweep.py", "--device", "cpu", "--sweep", "fluid.reynolds", "-5", cwd=tmp_path, check=False)
    assert bad.returncode == 2 and len(bad.stderr.splitlines()) == 1 and "body_sweep.py: error:" in bad.stderr


ALL = ["taylor_green.py", "poiseuille.py", "flow_past_body.py", "falling_sphere.py", "swimmer.py",
       "wall_vorticity.py", "body_sweep.py"]  # fmt: skip


@pytest.mark.parametrize("script", ALL)
def test_a_bad_device_is_one_line(script, tmp_path):
    proc = run_script(script, "--device", "cuda:97", cwd=tmp_path, check=False)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.splitlines() == [f"{script}: error: --device cuda:97: no such device on this machine "
                                        f"(it has: {proc.stderr.split('(it has: ')[1].strip()}"]  # fmt: skip


@pytest.mark.parametrize("script", ["flow_past_body.py", "swimmer.py"])
def test_a_bad_scene_name_is_one_line(script, tmp_path):
    proc = run_script(script, "--scene", "no-such-scene", "--device", "cpu", cwd=tmp_path, check=False)
    assert proc.returncode == 2
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{script}: error: scene 'no-such-scene' is neither a file")


def test_the_readme_script(tmp_path):
    """The Python script of README.md runs and prints what the README says it prints, which is right: a small
    error against the exact Taylor-Green solution and its energy decay."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme.split("## From Python", 1)[1]
    script = section.split("```python\n", 1)[1].split("```", 1)[0]
    claimed = re.search(r"It ends with `([^`]+)` and `([^`]+)`", section)
    assert len(script.strip().splitlines()) <= 12 and claimed
    (tmp_path / "readme_script.py").write_text(script)
    proc = subprocess.run([sys.executable, "readme_script.py"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.strip().splitlines()
    assert lines[-2:] == [claimed.group(1), claimed.group(2)]
    error = float(re.search(r"L1 error of \|u\| ([\d.e+-]+)", lines[-2]).group(1))
    ours, exact = map(float, re.search(r"E/E0 = ([\d.]+), exact ([\d.]+)", lines[-1]).groups())
    assert error < 1e-3 and abs(ours / exact - 1.0) < 2e-3


def test_the_readme_figures_are_those_of_the_records():
    """Every number of README.md's headline table is in docs/validation.md or docs/performance.md, with a card."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    records = " ".join((ROOT / "docs" / name).read_text(encoding="utf-8") for name in ("validation.md",
                                                                                      "performance.md"))  # fmt: skip
    section = readme.split("## Headline figures", 1)[1].split("\n## ", 1)[0]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in section.splitlines() if line.startswith("|")]
    assert len(rows) > 8
    checked = 0
    for row in rows[2:]:
        assert row[-1] in ("CPU", "H100", "H200"), row
        for number in re.findall(r"[-+]?\d+\.\d+(?:e[-+]?\d+)?|\d+e\d+", " ".join(row[1:-1])):
            assert re.search(rf"(?<![\d.]){re.escape(number)}(?![\d])", records), f"{row[0]}: {number}"
            checked += 1
    assert checked > 20
