"""The blow-up guard (warp_rsph/guard.py): a NaN injected mid-run, runaway energy, the cadence of its checks, and
the CLI's message, exit status and last good checkpoint."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

import warp_rsph as wr
from warp_rsph.guard import BlowUpError
from warp_rsph.io.checkpoint import load_checkpoint

STATE = ("d", "u", "drho0", "eps_v")


def tg16(**overrides) -> wr.Scene:
    return wr.load_scene("taylor-green").replace(**{"domain.cells": [16, 16], "output.diagnostics_every": 10,
                                                    **overrides})  # fmt: skip


def periodic_distance(a, b, length=1.0) -> float:
    d = np.abs(np.asarray(a) - np.asarray(b))
    return float(np.linalg.norm(np.minimum(d, length - d)))


def test_injected_nan_stops_with_location_and_restores_the_last_good_state():
    """NaN written into one velocity at step 10 (after that step's check): the check at step 11 stops the run, names
    the step, time, quantity and a particle within the NaN's one-step reach of the injection, and leaves the
    simulation holding the state of step 10 bit for bit, with the diagnostics recorded up to it."""
    sim = wr.Simulation(tg16(**{"output.guard_every": 1}), device="cpu")
    p0 = 100
    saved = {}

    def inject(s):
        if s.step_count == 10:
            saved.update({k: getattr(s.state, k).numpy().copy() for k in STATE})
            u = s.state.u.numpy().copy()
            u[p0, 0] = np.nan
            s.state.u.assign(u)

    with pytest.raises(BlowUpError) as info:
        sim.run(callback=inject)
    err = info.value
    assert (err.step, err.quantity, err.last_good_step) == (11, "non-finite", 10)
    assert err.time == pytest.approx(11 * sim.dt) and err.last_good_time == pytest.approx(10 * sim.dt)
    for words in ("blow-up at step 11", "non-finite velocity", "last good state: step 10"):
        assert words in str(err)
    # one step spreads the NaN by two stages of the neighbour reach and the M4' stencil (2 h)
    reach = (2 * sim.scene.neighbour_reach + 2.0) * sim.scene.domain.h
    home = sim.state.lattice.node_positions()[p0]
    assert periodic_distance(err.position, home) <= reach
    assert sim.step_count == 10 and sim.time == pytest.approx(10 * sim.dt)
    for k in STATE:
        assert getattr(sim.state, k).numpy().tobytes() == saved[k].tobytes(), k
    assert sim.history["step"][-1] == 10 and all(n == 0 for n in sim.history["nonfinite"])


def test_blow_up_names_the_spread_and_the_seat_of_the_growth():
    """The first non-finite particle in lattice order need not be where the growth began (a NaN spreads a few h
    per step): the error also gives the box of nodes that the non-finite particles span, and the fastest particle
    of the last good state, which here is the seeded spike, far from the first index."""
    from warp_rsph.guard import Guard

    sim = wr.Simulation(tg16(), device="cpu")
    guard = Guard(sim)
    seat = 8 * 16 + 11  # node (11, 8) of the 16 x 16 lattice
    u = sim.state.u.numpy().copy()
    u[seat] = (3.0, 0.0)  # a finite spike: the last good state's fastest particle
    sim.state.u.assign(u)
    guard.check()
    nodes = sim.state.lattice.node_positions()
    block = [j * 16 + i for j in range(6, 11) for i in range(9, 14)]
    u[block, 1] = np.nan
    sim.state.u.assign(u)
    with pytest.raises(BlowUpError) as info:
        guard.check()
    msg = str(info.value)
    assert info.value.particle == min(block) and "first in lattice order" in msg
    lo, hi = nodes[block].min(axis=0), nodes[block].max(axis=0)
    box = " x ".join(f"[{a:.4g}, {b:.4g}]" for a, b in zip(lo, hi, strict=True))
    assert f"25 of 256 particles, their nodes within {box}" in msg, msg
    x = ", ".join(f"{c:.4g}" for c in nodes[seat] + sim.state.d.numpy()[seat])
    assert f"fastest particle, |u| = 3, was {seat} at x = ({x})" in msg, msg


def test_runaway_energy_stops_before_any_nan():
    """An unstable fixed dt (3x the acoustic limit, only with unsafe) grows exponentially: the energy check stops it
    while every value is still finite, at the fastest particle, and the state kept passed its check."""
    base = tg16()
    dt = 3.0 * base.time_step_limits()["acoustic"]
    with pytest.warns(wr.scene.UnsafeSceneWarning, match="time.dt"):
        sim = wr.Simulation(tg16(**{"time.dt": dt, "time.t_end": 2000 * dt, "output.guard_every": 1}), device="cpu",
                            unsafe=True)  # fmt: skip
    with pytest.raises(BlowUpError) as info:
        sim.run()
    err = info.value
    assert err.quantity == "energy" and "runaway energy" in str(err)
    tot = sim.totals()  # the restored state: finite and within the energy bound
    assert tot["nonfinite"] == 0 and sim.step_count == err.last_good_step == err.step - 1
    assert tot["kinetic_energy"] + tot["acoustic_energy"] <= 10.0 * sim.guard.reference_energy()
    speed = np.linalg.norm(sim.velocities(), axis=1)
    assert np.isfinite(speed).all()


def test_checks_at_their_cadence_only():
    """One totals reduction at the start and one per check (every guard_every steps in a run of 16 x guard_every
    steps), shared with the records: no host synchronisation in between."""
    sim = wr.Simulation(tg16(**{"output.guard_every": 25, "output.diagnostics_every": 100}), device="cpu")
    calls = []
    real = sim.totals
    sim.totals = lambda: calls.append(sim.step_count) or real()
    sim.run(400 * sim.dt)
    assert calls == list(range(0, 401, 25))
    assert sim.history["step"] == [0, 100, 200, 300, 400]


def test_guard_off_keeps_no_copy_and_still_stops_on_nan():
    sim = wr.Simulation(tg16(**{"output.guard_every": None}), device="cpu")
    assert sim.guard is None

    def inject(s):
        u = s.state.u.numpy().copy()
        u[3, 1] = np.inf
        s.state.u.assign(u)

    with pytest.raises(BlowUpError) as info:
        sim.run(callback=inject)
    assert info.value.last_good_step is None and "no last good state" in str(info.value)
    assert info.value.step == 20  # the next record after the injection at step 10


def test_reference_energy_counts_the_work_of_the_body_force():
    """Under a constant body force g from rest, u = g t: the energy grows as M g^2 t^2 / 2, exactly the work of the
    force, which the reference adds, so a long acceleration is not taken for a blow-up."""
    g = [2.0, 0.0]
    sim = wr.Simulation(tg16(**{"initial.kind": "rest", "effects.body_force": g, "output.guard_every": 5,
                                "time.t_end": 1.0}), device="cpu")  # fmt: skip
    sim.run()  # u = 2 at the end: E = 2 = 4 x 1/2 rho0 U^2 V, so the work is what keeps it under 10 x the reference
    energy = sim.totals()["kinetic_energy"]
    assert energy == pytest.approx(0.5 * (2.0 * sim.time) ** 2, rel=1e-9)
    assert sim.guard.work == pytest.approx(energy, rel=1e-3)


# --- the command line ----------------------------------------------------------------------------------------------
def run_cli(*args, code=None, cwd=None):
    argv = [sys.executable, "-m", "warp_rsph.cli", *args]
    if code is not None:  # a wrapper that patches the simulation before handing the arguments to the CLI
        argv = [sys.executable, "-c", textwrap.dedent(code) + "\nimport sys\nfrom warp_rsph.cli import main\n"
                f"sys.exit(main({list(args)!r}))\n"]  # fmt: skip
    return subprocess.run(argv, capture_output=True, text=True, cwd=cwd, timeout=300)


TINY = ["--device", "cpu", "--set", "domain.cells=[16,16]", "--set", "output.diagnostics_every=10",
        "--set", "output.guard_every=10", "--quiet"]  # fmt: skip
T_END = str(60 * 0.2 / 269)  # 60 steps of the 16^2 time step


def test_cli_blow_up_exits_3_with_one_line_and_the_last_good_checkpoint(tmp_path):
    """NaN injected at step 20 (after its check and record): the run stops at the next check, step 21 (a 60-step run
    checks every 3 steps: at least 16 times), with exit status
    3 and one line naming step, time, quantity, particle and the checkpoint; the checkpoint is the state of step 20
    (finite, bit for bit the state before the injection), and --restart from it finishes the run exactly as a run
    without the injection."""
    out, clean = tmp_path / "o", tmp_path / "clean"
    saved = tmp_path / "saved.npz"
    code = f"""
        import numpy as np
        import warp_rsph.simulation as S
        record = S.Simulation.record
        def inject(self, totals=None):
            record(self, totals)
            if self.step_count == 20:
                np.savez({str(saved)!r}, **{{k: getattr(self.state, k).numpy() for k in {STATE!r}}})
                u = self.state.u.numpy().copy()
                u[77, 1] = np.nan
                self.state.u.assign(u)
        S.Simulation.record = inject
    """
    res = run_cli("run", *TINY, "--out", str(out), "--t-end", T_END, code=code)
    assert res.returncode == 3, res.stderr
    assert "Traceback" not in res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("warp-rsph: error")]
    assert len(lines) == 1, res.stderr
    line = lines[0]
    for words in ("blow-up at step 21", "non-finite velocity", "first in lattice order: particle", "near x = (",
                  "last good state: step 20", "checkpoint", "step_00000020.h5"):  # fmt: skip
        assert words in line, line
    ck = load_checkpoint(out)
    assert ck.step_count == 20 and ck.path.name == "step_00000020.h5"
    before = np.load(saved)
    for k in STATE:
        assert np.isfinite(ck.arrays[k]).all(), k
        assert ck.arrays[k].tobytes() == before[k].tobytes(), k
    assert list(ck.history["step"]) == [0, 10, 20]

    res = run_cli("run", "--restart", str(out), "--device", "cpu", "--quiet")
    assert res.returncode == 0, res.stderr
    res = run_cli("run", *TINY, "--out", str(clean), "--t-end", T_END)
    assert res.returncode == 0, res.stderr
    a, b = load_checkpoint(out), load_checkpoint(clean)
    assert a.step_count == b.step_count == 60
    for k in STATE:
        assert a.arrays[k].tobytes() == b.arrays[k].tobytes(), k


def test_cli_unsafe_dt(tmp_path):
    """A fixed dt 3x the acoustic limit: refused (exit 2, naming the field, the limit and --unsafe) and, with
    --unsafe, run with a one-line warning until the guard stops it (exit 3, runaway energy)."""
    args = ["run", *TINY, "--set", "time.dt=0.0025", "--t-end", "2.0"]
    res = run_cli(*args, "--out", str(tmp_path / "a"))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    (line,) = [ln for ln in res.stderr.splitlines() if ln.startswith("warp-rsph: error")]
    assert "time.dt = 0.0025 exceeds the acoustic limit" in line and "--unsafe" in line
    res = run_cli(*args, "--out", str(tmp_path / "b"), "--unsafe")
    assert res.returncode == 3, res.stderr
    unsafe = [ln for ln in res.stderr.splitlines() if ln.startswith("warp-rsph: warning: unsafe:")]
    assert len(unsafe) == 1 and "time.dt = 0.0025 exceeds the acoustic limit" in unsafe[0]
    (line,) = [ln for ln in res.stderr.splitlines() if ln.startswith("warp-rsph: error")]
    assert "runaway energy" in line and "checkpoint" in line
    ck = load_checkpoint(tmp_path / "b")
    assert all(np.isfinite(ck.arrays[k]).all() for k in STATE)


def test_a_field_non_finite_everywhere_says_the_location_is_lost_and_names_the_body_state():
    """When every particle is non-finite (a global quantity went first: a body's force through the moving frame, or
    the checks are too far apart), the message says the particle it names is not where it started, and which
    moving-body arrays are non-finite."""
    from warp_rsph.guard import locate_blow_up

    scene = wr.scene_from_dict({
        "domain": {"dim": 2, "cells": [32, 32]}, "initial": {"kind": "rest"},
        "fluid": {"reynolds": 50.0, "mach": 0.2, "velocity": 1.0, "length": 0.25},
        "time": {"t_end": 0.01, "integrator": "rk2"},
        "bodies": [{"kind": "cylinder", "center": [0.5, 0.5], "diameter": 0.25, "motion": "free", "density": 1.5}],
    })  # fmt: skip
    sim = wr.Simulation(scene, device="cpu", precision="float64")
    what, p, _, where = locate_blow_up(sim)
    assert what == "" and "fastest" in where and "body state" not in where  # a finite state: no claim
    u = sim.state.u.numpy()
    u[:] = np.nan
    sim.state.u.assign(u)
    what, p, _, where = locate_blow_up(sim)
    assert what == "velocity" and p == 0 and "does not say where it started" in where and "body state" not in where
    rigid = sim.solver.bodies.motion.rigid.state
    st = rigid.numpy()
    field = next(f for f in st.dtype.names if np.issubdtype(st[f].dtype, np.floating))
    st[field][0] = np.nan
    rigid.assign(st)
    assert "non-finite body state: state" in locate_blow_up(sim)[3]


def speeds_check(sim, speeds):
    """Feed the guard checks at steps 0, 2, 4, ... with the given max |u| (the state itself is the healthy one)."""
    base = sim.totals()
    for k, v in enumerate(speeds):
        sim.step_count, sim.time = 2 * k, 2 * k * sim.dt
        sim.guard.check({**base, "max_speed": float(v)})


@pytest.mark.parametrize("start", ["linear", "quadratic", "jump"])
def test_growth_check_lets_a_flow_starting_from_rest_through(start):
    """A flow that starts from rest grows like a power of time (or jumps to its speed): no blow-up, up to and past
    the reference speed."""
    sim = wr.Simulation(tg16(), device="cpu")
    u_ref = sim.guard.reference_speed()
    k = np.arange(1, 40)
    speeds = {"linear": 0.05 * k, "quadratic": 0.004 * k**2, "jump": np.full(len(k), 1.2)}[start] * u_ref
    speeds_check(sim, np.r_[0.0, speeds])


def test_growth_check_stops_an_exponential_growth_below_the_energy_bound():
    """max |u| growing x1.5 per step from far below the reference speed: stopped at the first check where it is above
    half of it with four checks of growth behind it, with the last good state kept; off with guard_growth = None."""
    sim = wr.Simulation(tg16(), device="cpu")
    u_ref = sim.guard.reference_speed()
    speeds = 1e-3 * u_ref * 1.5 ** (2 * np.arange(12))
    with pytest.raises(BlowUpError, match=r"exponential growth: max \|u\| grew x1\.5 per step") as info:
        speeds_check(sim, speeds)
    first = int(np.argmax(speeds >= 0.5 * u_ref))
    assert info.value.quantity == "growth" and info.value.step == 2 * first
    assert info.value.last_good_step == 2 * (first - 1)
    off = wr.Simulation(tg16(**{"output.guard_growth": None}), device="cpu")
    speeds_check(off, speeds)


def test_short_run_checks_at_least_16_times(monkeypatch):
    """A run of 20 steps with guard_every = 100 still checks at 16 or more distinct steps."""
    sim = wr.Simulation(tg16(), device="cpu")
    seen = []
    real = sim.guard.check
    monkeypatch.setattr(sim.guard, "check", lambda tot=None: (seen.append(sim.step_count), real(tot))[1])
    sim.run(20 * sim.dt)
    assert sim.step_count == 20 and len(set(seen) - {0}) >= 16


def test_restart_from_a_blown_up_checkpoint_writes_nothing(tmp_path):
    """A checkpoint holding a NaN, continued into a new folder: exit 3, one line saying the starting state fails (the
    guard is on), and no field frame of it."""
    from warp_rsph.io.checkpoint import save_checkpoint

    sim = wr.Simulation(tg16(), device="cpu")
    sim.step(3)
    u = sim.state.u.numpy()
    u[5, 1] = np.nan
    sim.state.u.assign(u)
    save_checkpoint(tmp_path / "nan.h5", sim)
    res = subprocess.run([sys.executable, "-m", "warp_rsph.cli", "run", "--restart", str(tmp_path / "nan.h5"),
                          "--out", str(tmp_path / "o"), "--device", "cpu", "--quiet"], capture_output=True, text=True,
                         timeout=300)  # fmt: skip
    assert res.returncode == 3, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("warp-rsph: error")]
    assert len(lines) == 1 and "the state the run started from already fails the check" in lines[0], res.stderr
    assert "guard_every is off" not in res.stderr
    assert not (tmp_path / "o" / "fields.h5").exists()
