"""Bodies with prescribed motion (warp_rsph/rigid.py): geometry, level set, no-slip and a Galilean check."""

import math

import numpy as np
import pytest

import warp_rsph as wr

U = 0.5  # body speed
N = 32  # lattice nodes per side of the periodic unit box
D = 0.25  # cylinder diameter (8 h)


def twin_scene(moving: bool, t_end: float, **body) -> wr.Scene:
    """A cylinder moving at +U through fluid at rest, or (moving=False) a fixed cylinder in fluid moving at -U:
    the same flow seen from two frames (periodic box, Re = U d / nu = 10, Mach 0.1, RK2)."""
    b = {"kind": "cylinder", "center": [0.5, 0.5], "diameter": D, **body}
    if moving:
        b.update(motion="prescribed", velocity=[U, 0.0])
        initial = {"kind": "rest"}
    else:
        initial = {"kind": "uniform", "velocity": [-U, 0.0]}
    return wr.scene_from_dict({
        "domain": {"dim": 2, "cells": [N, N]},
        "fluid": {"reynolds": 10.0, "mach": 0.1, "velocity": U, "length": D},
        "initial": initial,
        "time": {"t_end": t_end, "integrator": "rk2"},
        "bodies": [b],
        "output": {"diagnostics_every": 1},
    })  # fmt: skip


def run_window(sim: wr.Simulation, t0: float, t1: float, target: np.ndarray, every: int = 3):
    """Run to t0, then to t1 sampling the force (every step) and the slip max_b |u(X_b) - u_body| / U."""
    sim.run(t0)
    n0 = len(sim.history["time"])
    slip = []
    while sim.time < t1 - 1e-12:
        sim.run(min(t1, sim.time + every * sim.dt))
        slip.append(np.abs(sim.solver.bodies.interpolate_velocity() - target).max() / U)
    force = np.asarray(sim.history["body_force"][n0:])[:, 0, :2]
    return force, np.asarray(slip)


@pytest.fixture(scope="module")
def galilean_twins():
    t0, t1 = 0.3, 0.6
    moving = wr.Simulation(twin_scene(True, t1), device="cpu", precision="float64")
    fixed = wr.Simulation(twin_scene(False, t1), device="cpu", precision="float64")
    fm, sm = run_window(moving, t0, t1, np.array([U, 0.0]))
    ff, sf = run_window(fixed, t0, t1, np.zeros(2))
    return {"moving": moving, "fixed": fixed, "force": (fm, ff), "slip": (sm, sf)}


def test_moving_cylinder_has_no_slip(galilean_twins):
    """The fluid at the moving boundary points follows the body as closely as at a fixed body.

    Tolerance from the IB's measured slip: the fixed twin's slip (max over the points, sampled every 3 steps over
    t in [0.3, 0.6], where the start-up pressure waves of the periodic box modulate it) averages 2.0% of U, largest
    3.1% (at t = 1 it is 1.4-1.5% for the body at 0, 1/4 and 1/2 h off the lattice: the sub-grid position matters
    little); the moving body, which crosses 4.8 h of lattice in the window with particles entering and leaving
    it, measured 1.14x the mean (2.3%) and 1.3x the largest (4.0%). Allowed: 1.5x the twin's mean and largest,
    and the twin's own mean slip under 3% of U."""
    sm, sf = galilean_twins["slip"]
    assert sf.mean() < 0.03, sf.mean()
    assert sm.mean() < 1.5 * sf.mean(), (sm.mean(), sf.mean())
    assert sm.max() < 1.5 * sf.max(), (sm.max(), sf.max())
    moving = galilean_twins["moving"]
    x = moving.solver.bodies.motion.state_numpy()["x"][0]
    assert x[0] == pytest.approx(0.5 + U * moving.time, abs=1e-12) and x[1] == 0.5


def test_drag_opposes_motion_and_is_galilean(galilean_twins):
    """Over the window the drag is finite and against the motion (F_x < 0 for the body moving at +U; the fixed
    twin in the stream -U is pushed along -x too), and the two frames give the same force: the window means
    agree to 3% (measured 0.3%: -0.1192 vs -0.1196) and the step-by-step force to 8% rms (measured 6.2%; the
    pressure waves of the impulsive start ring in the box and dominate the instantaneous force)."""
    fm, ff = galilean_twins["force"]
    assert np.all(np.isfinite(fm)) and np.all(np.isfinite(ff))
    assert fm[:, 0].mean() < 0.0 and ff[:, 0].mean() < 0.0
    assert abs(fm[:, 0].mean() / ff[:, 0].mean() - 1.0) < 0.03, (fm[:, 0].mean(), ff[:, 0].mean())
    rms = np.sqrt(((fm[:, 0] - ff[:, 0]) ** 2).mean() / (ff[:, 0] ** 2).mean())
    assert rms < 0.08, rms
    assert np.abs(fm[:, 1]).max() < 1e-6 * np.abs(fm[:, 0]).max()  # symmetric: no lift


def test_moving_geometry_and_levelset_follow_the_body():
    """Prescribed translation and rotation: boundary points at x(t) + R(w t) r_b and the level set of the moved
    body (to rounding); the desired velocity is u + w x r."""
    w = 3.0
    scene = twin_scene(True, 1.0, angular_velocity=[w])
    sim = wr.Simulation(scene, device="cpu", precision="float64")
    sim.step(7)
    t = sim.time
    ib = sim.solver.bodies
    c = np.array([0.5 + U * t, 0.5])
    rot = np.array([[math.cos(w * t), -math.sin(w * t)], [math.sin(w * t), math.cos(w * t)]])
    r0 = ib.points.x - 0.5
    r = r0 @ rot.T
    np.testing.assert_allclose(ib.xb.numpy(), c + r, rtol=0, atol=1e-14)
    np.testing.assert_allclose(ib.ub.numpy(), np.array([U, 0.0]) + w * np.stack([-r[:, 1], r[:, 0]], 1), atol=1e-13)
    rel = sim.state.lattice.node_positions() - c
    dist = np.linalg.norm(rel - np.round(rel), axis=1)  # periodic unit box: minimum image
    np.testing.assert_allclose(ib.phi.numpy(), dist - 0.5 * D, atol=1e-13)
    assert np.all((ib.inside.numpy() == 0) == (dist < 0.5 * D))
    ang = ib.motion.state_numpy()["ang"][0]
    assert ang[2] == pytest.approx(w * t, rel=1e-13)


def test_fixed_bodies_launch_no_motion_kernel():
    """An effect that is off costs no launch: fixed bodies run the IB kernels built without motion and no body
    equation; moving ones one rigid_stage and one place_points per stage (plus one placement at set-up)."""
    fixed = wr.Simulation(twin_scene(False, 1.0), device="cpu")
    fixed.step(2)
    counts = fixed.solver.launch_counts
    assert counts["ib_interpolate"] == 2 * 2 * 2 and counts["ib_interior"] == 2 * 2 * 2
    assert not any(k.startswith(("rigid", "place_points")) for k in counts), counts
    assert fixed.solver.bodies.motion is None
    moving = wr.Simulation(twin_scene(True, 1.0), device="cpu")
    moving.step(2)
    counts = moving.solver.launch_counts
    assert counts["rigid_stage"] == 2 * 2 and counts["place_points"] == 2 * 2 + 1
    assert counts["ib_interpolate"] == 2 * 2 * 2
    # the two build different specialisations of the IB kernels (wp.static: the motion's code is absent when fixed)
    assert fixed.solver.bodies.stage_kernels[0].ib_interior is not moving.solver.bodies.stage_kernels[0].ib_interior


def falling_cylinder(remesh: str, ghost: bool) -> wr.Scene:
    """A cylinder of density 1.5 (d = 0.3 = 9.6 h, 30 boundary points: mirror-symmetric about x = 0.5) released
    from rest under g = 20 in a periodic 1 x 2 box, Re = 100 (U = 1, L = d), Mach 0.25, RK2."""
    return wr.scene_from_dict({
        "domain": {"dim": 2, "cells": [32, 64], "length": [1.0, 2.0]},
        "fluid": {"reynolds": 100.0, "mach": 0.25, "velocity": 1.0, "length": 0.3},
        "initial": {"kind": "rest"},
        "effects": {"gravity": [0.0, -20.0], "ghost_density": ghost},
        "numerics": {"remesh": remesh},
        "time": {"t_end": 0.4, "integrator": "rk2"},
        "bodies": [{"kind": "cylinder", "center": [0.5, 1.5], "diameter": 0.3, "motion": "free", "density": 1.5}],
        "output": {"diagnostics_every": 64},
    })  # fmt: skip


@pytest.mark.parametrize(
    "remesh, ghost, mass_tol",
    [
        ("m4p", False, 1e-13),  # plain M4' conserves mass to rounding; measured 0
        ("m4p", True, 5e-4),  # the ghost density is not conservative: measured +1.7e-4 at t = 0.4
        ("m4p-eq17", True, 1.5e-3),  # the default: measured -5.4e-4 (Eq. 17 alone, no ghosts: +1.8e-5)
    ],
)
def test_falling_cylinder_coupled_run(remesh, ghost, mass_tol):
    """Free rigid body driven by the fluid force: finite, falls, conserves mass (to the remeshing's and ghost
    density's measured drift), stays mirror-symmetric, and the momentum of the body plus the fluid outside it
    stays near zero (gravity's net weight is balanced by the fluid's counterweight).

    Start: the body accelerates first with the added mass of a cylinder (C_a = 1 in 2D), a = g (rho_s - rho_f) /
    (rho_s + C_a rho_f) = 4.0: measured v(0.05) / 0.05 = 3.94 (asserted within 10%; without fluid it would be
    g (1 - rho_f / rho_s) = 6.67). Then drag slows it: v(0.4) = -0.867 (m4p) / -0.882 (Eq. 17), against -1.6 with
    added mass alone: 0.54-0.55 of it (asserted within 0.45-0.65, so a drag error of 20% fails). |u_x| ~ 1e-7,
    |w| ~ 1e-7. The balance |P_outside + m U| / |m U| measured 4-6%; without the enclosed momentum's rate in the
    body force it would be ~ rho_f / rho_s = 67%."""
    scene = falling_cylinder(remesh, ghost)
    sim = wr.Simulation(scene, device="cpu", precision="float64")
    a_added = 20.0 * (1.5 - 1.0) / (1.5 + 1.0)
    sim.run(0.05)
    v_start = sim.solver.bodies.motion.state_numpy()["u"][0][1]
    assert abs(-v_start / sim.time / a_added - 1.0) < 0.1, (v_start / sim.time, a_added)
    sim.run()
    st = sim.solver.bodies.motion.state_numpy()
    u, w = st["u"][0], st["w"][0][2]
    hist = sim.history_arrays()
    assert np.all(hist["nonfinite"] == 0)
    assert abs(hist["mass"][-1] / hist["mass"][0] - 1.0) < mass_tol, hist["mass"][-1] / hist["mass"][0] - 1.0
    assert -0.65 * a_added * sim.time < u[1] < -0.45 * a_added * sim.time, u
    assert st["x"][0][1] < 1.5 - 0.1  # it fell
    assert abs(u[0]) < 1e-5 and abs(w) < 1e-4, (u, w)
    m = 1.5 * math.pi * 0.15**2
    p = (sim.densities() * sim.state.volumes())[:, None] * sim.velocities()
    outside = sim.solver.bodies.inside.numpy() < 0
    balance = p[outside, 1].sum() + m * u[1]
    assert abs(balance) < 0.1 * abs(m * u[1]), (balance, m * u[1])


def test_free_body_state_is_carried(tmp_path):
    """The body state travels with the run: a checkpoint restart continues bit for bit, and the warm-up step
    before a CUDA graph capture (Simulation._load_modules) leaves the bodies where they were."""
    from warp_rsph.io.checkpoint import restore_simulation, save_checkpoint

    scene = falling_cylinder("m4p-eq17", True)
    a = wr.Simulation(scene, device="cpu", precision="float64")
    a.step(5)
    save_checkpoint(tmp_path / "ck.h5", a)
    a.step(5)
    b = restore_simulation(tmp_path / "ck.h5", device="cpu")
    b._load_modules()  # one step, then everything put back
    b.step(5)
    for k in ("x", "u", "w", "q"):
        np.testing.assert_array_equal(a.solver.bodies.motion.state_numpy()[k], b.solver.bodies.motion.state_numpy()[k])
    np.testing.assert_array_equal(a.velocities(), b.velocities())
    np.testing.assert_array_equal(a.solver.bodies.xb.numpy(), b.solver.bodies.xb.numpy())


def test_falling_sphere_3d_short_run():
    """3D path (sphere, Fibonacci points, quaternion): 24 steps of a coarse falling sphere stay finite, fall along
    -y, conserve mass to the measured drift (2e-5) x 5, and the scene `falling-sphere` loads with the paper's setup."""
    paper = wr.load_scene("falling-sphere")
    assert paper.bodies[0].density == 1.041 and paper.effects.gravity == (0.0, -20.0, 0.0)
    assert paper.domain.lengths == (6.0, 20.0, 6.0) and paper.time.dt == 1e-3 and paper.time.integrator == "rk2"
    assert paper.fluid.mach == 0.25 and paper.fluid.reynolds == 100.0 and paper.bodies[0].motion == "free"
    scene = paper.replace(**{
        "domain.cells": [16, 32, 16], "domain.length": [1.0, 2.0, 1.0], "fluid.length": 0.375, "time.dt": None,
        "time.t_end": 0.075, "effects.gravity": [0.0, -20.0, 0.0], "output.diagnostics_every": 8,
        "bodies": [{"kind": "sphere", "center": [0.5, 1.5, 0.5], "diameter": 0.375, "motion": "free",
                    "density": 1.5}],
    })  # fmt: skip
    sim = wr.Simulation(scene, device="cpu", precision="float64")
    sim.run()
    hist = sim.history_arrays()
    assert np.all(hist["nonfinite"] == 0)
    assert abs(hist["mass"][-1] / hist["mass"][0] - 1.0) < 1e-4
    u = hist["body_velocity"][-1][0]
    assert u[1] < 0.0 and abs(u[0]) < 0.05 * abs(u[1]) and abs(u[2]) < 0.05 * abs(u[1]), u
    assert -u[1] < 20.0 * (1.0 - 1.0 / 1.5) * sim.time  # slower than without fluid


def test_moving_cylinder_with_peskin_delta_has_no_slip():
    """Peskin's positive delta (numerics.ib_kernel = "peskin4") in the moving-body kernels: the fluid at the moving
    boundary points follows the body to 3% of U (mean over t in [0.3, 0.45]; measured 2.8%, M4' 2.6%), and the two
    deltas' mean forces on the body over the window agree to 15% (measured 7.8%: the kernels smooth the wall
    differently, which moves the start-up drag at Re = 10)."""
    out = {}
    for delta in ("m4p", "peskin4"):
        sim = wr.Simulation(twin_scene(True, 0.45).replace(**{"numerics.ib_kernel": delta}), device="cpu",
                            precision="float64")  # fmt: skip
        force, slip = run_window(sim, 0.3, 0.45, np.array([U, 0.0]))
        out[delta] = (force[:, 0].mean(), slip.mean())
    assert out["peskin4"][1] < 0.03, out
    assert abs(out["peskin4"][0] - out["m4p"][0]) < 0.15 * abs(out["m4p"][0]), out


def test_moving_cylinder_with_normalised_forcing():
    """numerics.ib_normalise on a moving body (row sums recomputed every stage): the slip stays at 3% of U (mean over
    t in [0.3, 0.45]; measured 2.5%, plain 2.6%) and the mean force moves by under 1% (measured 0.1%: the
    cylinder's row sums are 0.7-1.04, its lambda_max already about 1)."""
    out = {}
    for normalise in (False, True):
        sim = wr.Simulation(twin_scene(True, 0.45).replace(**{"numerics.ib_normalise": normalise}), device="cpu",
                            precision="float64")  # fmt: skip
        force, slip = run_window(sim, 0.3, 0.45, np.array([U, 0.0]))
        out[normalise] = (force[:, 0].mean(), slip.mean())
    assert out[True][1] < 0.03, out
    assert abs(out[True][0] - out[False][0]) < 0.01 * abs(out[False][0]), out
