"""Body coupling on flows with exact answers (warp_rsph/analytic_flows.py; docs/method.md, "Body coupling").

Curved and off-lattice walls: circular Couette flow between a spinning cylinder and a fixed outer one (centre off
the nodes) and plane Poiseuille flow in a channel at slope 1/2, each from the exact field to its discrete steady
state at three resolutions, with ``numerics.body_coupling = "ghost"``.
"""

import numpy as np
import pytest

import warp_rsph as wr
from warp_rsph import analytic_flows as af
from warp_rsph.bodies import BAND_REACH

CELLS = (32, 48, 64)


@pytest.fixture(scope="module")
def couette_ghost():
    return [af.run_couette(n, "ghost") for n in CELLS]


@pytest.fixture(scope="module")
def channel_ghost():
    return [af.run_channel(n, "ghost") for n in CELLS]


def test_couette_velocity_second_order(couette_ghost):
    """L-inf velocity error over the fluid up to both walls (measured 2.42e-2, 8.48e-3, 3.58e-3 of Omega R1 at
    h = 1/32-1/64: order 2.75; the direct forcing: 9.04e-2, 7.34e-2, 5.01e-2, order 0.83)."""
    hs = [r["h"] for r in couette_ghost]
    errors = [r["error"] for r in couette_ghost]
    assert af.observed_order(hs, errors) >= 1.8, errors
    assert errors[-1] < 5e-3, errors


def test_couette_torques_converge(couette_ghost):
    """Surface-stress torques on both cylinders against 4 pi mu Omega R1^2 R2^2 / (R2^2 - R1^2): orders >= 1.5
    (measured errors 6.6%, 2.7%, 1.7% inner, 3.6%, 1.4%, 0.67% outer: orders 2.00, 2.43); they are opposite to
    3.0%, 1.3%, 0.99% (the 1e-3 aimed at is not reached: the stress fit's error, docs/method.md)."""
    hs = [r["h"] for r in couette_ghost]
    exact = couette_ghost[0]["torque_exact"]
    inner = [abs(-r["torque_inner"] - exact) / exact for r in couette_ghost]
    outer = [abs(r["torque_outer"] - exact) / exact for r in couette_ghost]
    assert af.observed_order(hs, inner) >= 1.5, inner
    assert af.observed_order(hs, outer) >= 1.5, outer
    assert all(r["torque_inner"] < 0.0 < r["torque_outer"] for r in couette_ghost)  # the fluid brakes the inner one
    mismatch = [abs(r["torque_inner"] + r["torque_outer"]) / exact for r in couette_ghost]
    assert mismatch[-1] < mismatch[0] and mismatch[-1] < 0.012, mismatch


def test_couette_wall_vorticity_converges(couette_ghost):
    """The wall vorticity of the surface fit (warp_rsph.ghost.wall_vorticity) on the simulated Couette flow, against
    its exact 2 A: RMS errors over the inner cylinder 11.9%, 7.2%, 3.1% at h = 1/48, 1/64, 1/96 (order 1.9; 19.4% at
    1/32, where R1 = 4.8 h), over the outer one 0.77%, 0.31%, 0.11% (order 2.8). The direct forcing's fit does not
    converge (inner 115%, 112%, 110%, outer 33%, 28%, 31%; docs/method.md, "The wall vorticity")."""
    rows = couette_ghost[1:] + [af.run_couette(96, "ghost")]
    hs = [r["h"] for r in rows]
    inner, outer = ([r["wall_vorticity_error"][b] for r in rows] for b in (0, 1))
    assert af.observed_order(hs, inner) >= 1.8, inner
    assert af.observed_order(hs, outer) >= 2.0, outer
    assert inner[-1] < 0.04 and outer[-1] < 0.002, (inner, outer)


def test_couette_control_volume_torques(couette_ghost):
    """The torques from the momentum balance of a smooth control volume (warp_rsph.ghost.control_volume_forces: the
    inner half of the gap for the inner cylinder, the outer half for the outer one, disjoint) against the exact
    one: order >= 2.5 (measured errors over the whole gap 0.97%, 0.30%, 0.12%: order 3.1) and opposite to < 1e-3
    at h = 1/64 (measured 8.1e-3, 1.1e-3, 4.3e-4): the discrete flow carries the exact torque, the surface fit's
    (test above) is what errs."""
    hs = [r["h"] for r in couette_ghost]
    exact = couette_ghost[0]["torque_exact"]
    gap = [abs(-r["cv_gap"] - exact) / exact for r in couette_ghost]
    assert af.observed_order(hs, gap) >= 2.5, gap
    assert gap[-1] < 2e-3, gap
    for key, sign in (("cv_inner", -1.0), ("cv_outer", 1.0)):
        err = [abs(sign * r[key] - exact) / exact for r in couette_ghost]
        assert err[-1] < 2e-3, (key, err)  # measured 0.34%, 0.36%, 0.14% inner; 1.15%, 0.25%, 0.10% outer
    mismatch = [abs(r["cv_inner"] + r["cv_outer"]) / exact for r in couette_ghost]
    assert mismatch[-1] < 1e-3 and mismatch[-1] < mismatch[0], mismatch


def test_inclined_channel_second_order(channel_ghost):
    """Poiseuille flow between the faces of a slab at slope 1/2 (walls on no lattice line): velocity error
    (measured 5.39e-3, 2.79e-3, 1.65e-3 of the peak at h = 1/32-1/64, 7.8e-4 at 1/96: order 1.83 between the two
    finest here, 1.84 over 1/48-1/96, 1.70 with the coarsest; the direct forcing 1.06e-1, 5.82e-2, 3.86e-2); the
    wall shear's order >= 1.5 (relative errors 2.1e-4, 6.2e-5, 5.4e-5: 2.05)."""
    hs = [r["h"] for r in channel_ghost]
    errors = [r["error"] for r in channel_ghost]
    shear = [abs(r["wall_shear"] - r["wall_shear_exact"]) / r["wall_shear_exact"] for r in channel_ghost]
    assert af.observed_order(hs[1:], errors[1:]) >= 1.8, errors
    assert af.observed_order(hs, shear) >= 1.5, shear
    assert errors[-1] < 2e-3 and shear[-1] < 1e-4, (errors, shear)


def test_lambda42_remeshing_takes_the_inclined_channel_to_second_order(channel_ghost):
    """numerics.remesh = "lambda42-eq17" (Lambda_{4,2}, which conserves the third moment: no O(h^2) dispersion of
    the shear across the lattice; Eq. 17 finalisation) on the inclined channel with the ghost coupling: velocity
    error order >= 1.8 over h = 1/32-1/64 (measured 3.16e-3, 1.52e-3, 7.57e-4: order 2.05, against 5.39e-3, 2.79e-3,
    1.65e-3 with M4': 1.70), each error below 0.6 of the M4' one. (The plain finalisation, "lambda42", is not for
    this case: 4.1e-2, 3.8e-2, 1.8e-2, as plain M4' 5.7e-2, 4.4e-2, 2.4e-2; docs/method.md.)"""
    rows = [af.run_channel(n, "ghost", remesh="lambda42-eq17") for n in CELLS]
    hs = [r["h"] for r in rows]
    errors = [r["error"] for r in rows]
    assert af.observed_order(hs, errors) >= 1.8, errors
    assert errors[-1] < 1e-3, errors
    assert all(e < 0.6 * m["error"] for e, m in zip(errors, channel_ghost, strict=True)), (errors, channel_ghost)


def test_lambda42_with_ghost_remesh_and_euler_meets_every_target():
    """numerics.ghost_remesh (the band's ghosts enter the remeshing with their ghost velocity, displaced by it) with
    remesh = "lambda42-eq17" and time.integrator = "euler": the 3-cell stencil sees the fluid's continuation instead
    of a kink at the surface (and Eq. 17 no longer drifts the fluid's mass there), and the one stage is on the nodes
    (no O(dt) error of the later stages). Channel: velocity error 2.71e-5, 3.49e-6, 8.23e-7 of the peak at
    h = 1/32-1/64, wall shear -3.3e-5, -4.3e-6, -1.06e-6 (each face's within 1.3e-6 at 1/64; with RK2 instead
    1.46e-3, 9.18e-4, 5.87e-4: order 1.32, the later stage's error); Couette: 2.01e-2, 7.48e-3, 3.82e-3 (order
    2.40), torques 6.61%, 2.65%, 1.67% inner, 3.58%, 1.36%, 0.67% outer (docs/method.md)."""
    opts = {"remesh": "lambda42-eq17", "ghost_remesh": True, "scene_set": {"time.integrator": "euler"}}
    rows = [af.run_channel(n, "ghost", **opts) for n in CELLS]
    hs = [r["h"] for r in rows]
    errors = [r["error"] for r in rows]
    exact = rows[0]["wall_shear_exact"]
    shear = [abs(r["wall_shear"] - exact) / exact for r in rows]
    faces = [abs(f - exact) / exact for f in rows[-1]["wall_shear_faces"]]
    assert af.observed_order(hs, errors) >= 1.8 and errors[-1] < 2e-6, errors
    assert af.observed_order(hs, shear) >= 1.5 and shear[-1] < 3e-6, shear
    assert max(faces) < 3e-6, faces
    rows = [af.run_couette(n, "ghost", **opts) for n in CELLS]
    errors = [r["error"] for r in rows]
    assert af.observed_order(hs, errors) >= 1.8 and errors[-1] < 5e-3, errors
    exact = rows[0]["torque_exact"]
    inner = [abs(-r["torque_inner"] - exact) / exact for r in rows]
    outer = [abs(r["torque_outer"] - exact) / exact for r in rows]
    assert af.observed_order(hs, inner) >= 1.5 and af.observed_order(hs, outer) >= 1.5, (inner, outer)


@pytest.mark.parametrize("displacement, channel_bound", [("ghost", 5e-4), ("body", 8e-4)])
def test_lambda42_ghost_remesh_and_the_cubic_fit_meet_every_target_with_rk2_when_dt_falls_as_h2(displacement,
                                                                                                channel_bound):
    """The same remeshing with RK2 and the cubic stress fit, the time step falling as h^2 (time.cfl_acoustic =
    0.25 x 32 / cells: the later stage's O(dt) error, which is not the coupling's, then falls as h^2 too). Channel:
    velocity error 1.458e-3, 6.07e-4, 3.39e-4 (order 2.11; with dt falling as h: 1.46e-3, 9.18e-4, 5.87e-4, order
    1.30), each face's shear within 1.04e-3 at h = 1/64; Couette: 2.00e-2, 7.47e-3, 3.83e-3 (order 2.39), torques
    opposite to 2.1e-4 at 1/64, the outer one's error 1.39%, 0.41%, 0.26% (the inner one's -3.0%, -0.13%, +0.24%
    changes sign); the Galilean pair at d = 12 h, t = 0.5-1: 0.16% (docs/method.md, "Which configuration meets which
    target"). With numerics.ghost_remesh_displacement = "body" (the carried ghosts moved with the body, which holds
    coarser lattices: docs/stability.md): channel 3.57e-3, 1.33e-3, 5.84e-4 (order 2.60), faces within 1.56e-3;
    Couette 2.08e-2, 7.43e-3, 3.53e-3 (2.56), torques opposite to 2.0e-4; the pair 0.20%."""
    def opts(n):
        return {"remesh": "lambda42-eq17", "ghost_remesh": True,
                "scene_set": {"numerics.ghost_stress_fit": "cubic", "time.cfl_acoustic": 0.25 * 32 / n,
                              "numerics.ghost_remesh_displacement": displacement}}  # fmt: skip
    rows = [af.run_channel(n, "ghost", **opts(n)) for n in CELLS]
    hs = [r["h"] for r in rows]
    errors = [r["error"] for r in rows]
    exact = rows[0]["wall_shear_exact"]
    faces = [max(abs(f - exact) / exact for f in r["wall_shear_faces"]) for r in rows]
    assert af.observed_order(hs, errors) >= 1.8 and errors[-1] < channel_bound, errors
    assert af.observed_order(hs, faces) >= 1.5 and faces[-1] < 2e-3, faces
    rows = [af.run_couette(n, "ghost", **opts(n)) for n in CELLS]
    errors = [r["error"] for r in rows]
    assert af.observed_order(hs, errors) >= 1.8 and errors[-1] < 5e-3, errors
    exact = rows[0]["torque_exact"]
    outer = [abs(r["torque_outer"] - exact) / exact for r in rows]
    assert af.observed_order(hs, outer) >= 1.5 and abs(-rows[-1]["torque_inner"] - exact) < 5e-3 * exact, outer
    assert abs(rows[-1]["torque_inner"] + rows[-1]["torque_outer"]) < 1e-3 * exact, rows[-1]
    r = af.run_galilean(48, "ghost", windows=((0.5, 1.0),), **opts(48))
    assert r["difference"] < 0.01, (r["moving"], r["fixed"])


@pytest.mark.parametrize("coupling, remesh, message", [
    ("ghost", "m4p-eq17", "serves numerics.remesh = 'lambda42'"),
    ("ghost", "m4p", "serves numerics.remesh = 'lambda42'"),
    ("direct-forcing", "lambda42-eq17", "needs numerics.body_coupling = 'ghost'"),
])  # fmt: skip
def test_ghost_remesh_refuses_what_it_does_not_serve(coupling, remesh, message):
    with pytest.raises(wr.SceneError, match=message):
        af.channel_scene(32, coupling, remesh=remesh, ghost_remesh=True)


GHOST_REMESH_EULER = {"remesh": "lambda42-eq17", "ghost_remesh": True, "scene_set": {"time.integrator": "euler"}}


def unreached_by_ghost_density(phi: np.ndarray, inside: np.ndarray, cells) -> np.ndarray:
    """The enclosed nodes of a 2D lattice (eps = h) with no fluid node within the quartic's support (2.5 h)."""
    fluid = (phi > 0.0).reshape(cells[1], cells[0])
    near = np.zeros_like(fluid)
    for a in range(-2, 3):
        for b in range(-2, 3):
            if a * a + b * b < 2.5**2:
                near |= np.roll(fluid, (b, a), axis=(0, 1))
    return (inside >= 0) & ~near.reshape(-1)


def test_ghost_remesh_resets_the_enclosed_nodes_the_ghost_density_misses():
    """numerics.ghost_remesh: the carried ghosts scatter mass into enclosed nodes that the ghost density does not
    reset (no fluid node within 2.5 eps: the deep interior and, at a convex wall, band nodes); there it drifted
    without bound (the Galilean pair's fixed cylinder at d = 8 h: max |drho0| 7.7e-1, 5.5e1, 7.0e2 rho0 at
    t = 0.031, 0.062, 0.094, then the blow-up at t = 0.247). They take the reference density after every remeshing
    (kernels/ghost.py, ghost_remesh_density): at t = 0.1 the enclosed particles' |drho0| stays at the fluid's."""
    scene = af.galilean_scene(32, False, "ghost", remesh="lambda42-eq17", ghost_remesh=True)
    sim = wr.Simulation(scene.replace(**{"time.integrator": "euler"}), device="cpu", precision="float64")
    for _ in range(192):
        sim.step()
    ib, s = sim.solver.bodies, sim.solver.state
    phi, inside, drho0 = ib.phi.numpy(), ib.inside.numpy(), s.drho0.numpy()
    unreached = unreached_by_ghost_density(phi, inside, s.lattice.cells)
    assert unreached.sum() == 12 and np.all(drho0[unreached] == 0.0), drho0[unreached]
    enclosed, fluid = np.abs(drho0[inside >= 0]).max(), np.abs(drho0[phi > 0]).max()
    assert np.isfinite(drho0).all() and enclosed <= fluid < 0.2, (enclosed, fluid)


def test_ghost_remesh_runs_the_galilean_pair_to_t_1():
    """The Galilean pair (d = 8 h, Re 20, Mach 0.2) with numerics.ghost_remesh and Euler runs to t = 1 (it blew up at
    t = 0.247 and 0.478 before the enclosed nodes the ghost density misses were reset). Mean drags over t = 0.25-0.5
    and 0.5-1: fixed 0.2161, 0.2336, moving 0.2080, 0.2269, 3.76% and 2.88% apart (without the option 0.2127,
    0.2335 fixed, 0.93% and 2.27% apart; docs/method.md)."""
    r = af.run_galilean(32, "ghost", windows=((0.25, 0.5), (0.5, 1.0)), **GHOST_REMESH_EULER)
    for key, drag in r["history"].items():
        drag = np.asarray(drag)
        assert np.isfinite(drag).all() and abs(drag[-1, 0] - 1.0) < 1e-9, key
    assert r["difference"] < 0.045 and r["difference_1"] < 0.035, r
    assert abs(r["fixed"] / 0.2127 - 1.0) < 0.03 and abs(r["fixed_1"] / 0.2335 - 1.0) < 0.01, r


def test_ghost_remesh_gives_no_stability_warning():
    """With the enclosed nodes reset, numerics.ghost_remesh ran the Galilean pair's cylinders at d = 8 h and 12 h to
    t = 1 (Euler and RK2) and the channel's slab to t = 2: no scene with it is warned for it."""
    cylinder = af.galilean_scene(32, False, "ghost", remesh="lambda42-eq17", ghost_remesh=True)
    assert not any("ghost_remesh" in w for w in cylinder.stability_warnings())
    channel = af.channel_scene(32, "ghost", remesh="lambda42-eq17", ghost_remesh=True)
    assert not any("ghost_remesh" in w for w in channel.stability_warnings())


def test_euler_with_a_body_warns():
    """Forward Euler blew up the cylinder at Re 40 (12 d x 6 d, d = 8 h) at t = 9.8-10.2 where RK4 ran it to t = 20: a
    body scene with it gets the StabilityWarning; the same scene with RK4, and Euler without a body, do not."""
    euler = {"time.integrator": "euler", "time.dt": None}
    cylinder = wr.load_scene("cylinder")
    assert any("'euler' with a body" in w for w in cylinder.replace(**euler).stability_warnings())
    assert not any("'euler'" in w for w in cylinder.stability_warnings())
    assert not any("'euler'" in w for w in wr.load_scene("taylor-green").replace(**euler).stability_warnings())


def test_ghost_coupling_in_3d_warns():
    """The 3D ghost coupling blew up the cubic array of spheres (benchmarks/sphere_array.py, d = 8 h): a 3D scene
    with it and a body gets the StabilityWarning; the 2D one and the 3D direct forcing do not."""
    sphere = wr.load_scene("sphere").replace(**{"numerics.body_coupling": "ghost", "numerics.ib_interior_depth": 0.0,
                                                "numerics.ib_retraction": 0.0})  # fmt: skip
    assert any("in 3D blew up" in w for w in sphere.stability_warnings())
    assert not any("in 3D blew up" in w for w in wr.load_scene("sphere").stability_warnings())
    assert not any("in 3D blew up" in w for w in af.galilean_scene(32, False, "ghost").stability_warnings())


def test_ghost_remesh_off_costs_nothing():
    """Without numerics.ghost_remesh its kernels are not launched; with it once a step each (after one more ghost
    fill)."""
    off = wr.Simulation(af.channel_scene(32, "ghost", t_end=0.001, remesh="lambda42-eq17"), device="cpu")
    on = wr.Simulation(af.channel_scene(32, "ghost", t_end=0.001, remesh="lambda42-eq17", ghost_remesh=True),
                       device="cpu")  # fmt: skip
    off.step()
    on.step()
    stages = off.solver.tableau.stages
    counts_off, counts_on = off.solver.launch_counts, on.solver.launch_counts
    assert "ghost_remesh_carry" not in counts_off and "ghost_remesh_density" not in counts_off
    assert counts_off["ghost_velocity"] == stages
    assert counts_on["ghost_remesh_carry"] == 1 and counts_on["ghost_remesh_density"] == 1
    assert counts_on["ghost_velocity"] == stages + 1


def test_aligned_channel_shows_the_inclined_ones_error_is_the_remeshing():
    """The same channel along the lattice's x axis (faces off the lattice lines; af.CHANNEL_ALIGNED): velocity error
    order >= 2.2 and below 1e-5 at h = 1/64 (measured 2.68e-5, 1.07e-5, 4.69e-6: order 2.50; wall shear 3.1e-5,
    4.1e-6, 1.2e-6), 100x and more below the inclined channel's. What the inclined one adds is the M4' remeshing's
    dispersion of a shear across the lattice (af.run_shear_wave, tests/test_remesh.py), not the coupling."""
    rows = [af.run_channel(n, "ghost", **af.CHANNEL_ALIGNED) for n in CELLS]
    hs = [r["h"] for r in rows]
    errors = [r["error"] for r in rows]
    assert af.observed_order(hs, errors) >= 2.2, errors
    assert errors[-1] < 1e-5, errors
    shear = [abs(r["wall_shear"] - r["wall_shear_exact"]) / r["wall_shear_exact"] for r in rows]
    assert shear[-1] < 1e-5, shear
    inclined = af.run_channel(CELLS[0], "ghost")["error"]
    assert errors[0] < 0.01 * inclined, (errors, inclined)


def test_direct_forcing_retraction_halves_the_couette_and_channel_errors():
    """numerics.ib_retraction = 0.1 moves the direct forcing's points 0.1 h into their bodies (the diagnostics' points
    stay on the surfaces). On Couette (h = 1/32) and the inclined channel (h = 1/48) the velocity error falls to
    about half (measured 9.04e-2 -> 4.55e-2, 5.82e-2 -> 2.75e-2); 0.25 h overshoots on both at h = 1/64."""
    plain, moved = (af.run_couette(32, "direct-forcing", ib_retraction=r)["error"] for r in (0.0, 0.1))
    assert moved < 0.6 * plain, (plain, moved)
    plain, moved = (af.run_channel(48, "direct-forcing", ib_retraction=r)["error"] for r in (0.0, 0.1))
    assert moved < 0.6 * plain, (plain, moved)
    sim = wr.Simulation(af.couette_scene(32, "direct-forcing", ib_retraction=0.1), device="cpu", precision="float64")
    ib, h = sim.solver.bodies, sim.scene.domain.h
    forcing = ib.xb.numpy() + np.asarray(sim.state.lattice.origin[:2])
    r_forcing = np.linalg.norm(forcing - np.asarray(af.COUETTE_CENTER), axis=1)
    r_surface = np.linalg.norm(ib.points.x - np.asarray(af.COUETTE_CENTER), axis=1)
    inner = ib.points.body == 0
    np.testing.assert_allclose(r_surface[inner], af.COUETTE_R1, atol=1e-12)  # the diagnostics' points: on the wall
    np.testing.assert_allclose(r_forcing[inner], af.COUETTE_R1 - 0.1 * h, atol=1e-12)
    np.testing.assert_allclose(r_forcing[~inner], af.COUETTE_R2 + 0.1 * h, atol=1e-12)
    with pytest.raises(wr.SceneError, match="ghost coupling has none"):
        af.couette_scene(32, "ghost", ib_retraction=0.1)


def test_galilean_pair_forces_agree():
    """A cylinder (d = 12 h, Re = 20, Mach 0.2) moving at U through fluid at rest and the same cylinder fixed in fluid
    starting at -U: the mean drags over t = 0.5-1 agree to < 1% (measured 0.32%; over 0.25-0.5: 0.9%; the direct
    forcing: 2.1% and 3.1%). The moving body crosses the lattice, so its particles are covered and uncovered. The
    agreement is the sum's: by parts the moving body's friction is +5.4% and its pressure -3.6% (docs/method.md,
    "The pair's drag by parts")."""
    r = af.run_galilean(48, "ghost", windows=((0.5, 1.0),))
    assert r["difference"] < 0.01, (r["moving"], r["fixed"])
    assert r["fixed"] > 0.0


def test_galilean_pair_control_volume_forces_agree():
    """numerics.ghost_force = "control-volume" on the Galilean pair at d = 8 h: the moving body's shell moves with it
    (the flux of u - U; the momentum of all its particles less the enclosed region's rigid share). The mean drags
    over t = 0.5-1 agree to < 1% (measured 0.54%; at d = 12 h, 16 h: 0.65%, 0.37%; the surface integral 2.2% at
    8 h), and the moving drag is that of the surface integral to 2% (measured 1.4%)."""
    r = af.run_galilean(32, "ghost", windows=((0.5, 1.0),), ghost_force="control-volume",
                        ghost_force_shell=(1.5, 3.0))  # fmt: skip
    assert r["difference"] < 0.01, (r["moving"], r["fixed"])
    surface = af.run_galilean(32, "ghost", windows=((0.5, 1.0),))
    assert abs(r["moving"] - surface["moving"]) < 0.02 * surface["moving"], (r["moving"], surface["moving"])


def falling_cylinder_scene(**numerics) -> wr.Scene:
    """A free cylinder (density 2, d = 8 h) falling from rest under gravity in the unit periodic box."""
    return wr.scene_from_dict({
        "domain": {"dim": 2, "cells": [32, 32]},
        "fluid": {"reynolds": 20.0, "mach": 0.1, "length": 0.25},
        "initial": {"kind": "rest"},
        "effects": {"gravity": [0.0, -2.0]},
        "numerics": numerics,
        "bodies": [{"kind": "cylinder", "center": [0.5123, 0.4829], "diameter": 0.25, "motion": "free",
                    "density": 2.0}],
        "output": {"diagnostics_every": 1000000, "fields_every": None, "guard_every": None},
    })  # fmt: skip


def momentum_budget(sim, t_end: float) -> tuple[float, float]:
    """Run the falling cylinder to ``t_end``: its velocity along y and |body + outside fluid momentum| / |body's|
    (the fluid balances the net weight, so the total is conserved)."""
    from warp_rsph.rigid import body_mass_inertia

    sim.run(t_end=t_end)
    ib, h = sim.solver.bodies, sim.scene.domain.h
    mass = body_mass_inertia(sim.scene.bodies[0], 2, 1.0)[0]
    body = mass * ib.motion.state_numpy()["u"][0][1]
    fluid = (sim.densities() * sim.velocities()[:, 1] * h * h)[ib.phi.numpy() > 0].sum()
    return body / mass, abs(fluid + body) / abs(body)


def test_free_cylinder_momentum_budget():
    """A free cylinder (density 2, d = 8 h) falling under gravity with the ghost coupling: its body equations take the
    surface stress at every stage; the fluid's and the body's momentum together stay within 3% of the body's (the
    fluid balances the net weight, so the total is conserved; measured 1.2%, 0.6% at t = 0.05, 0.1)."""
    sim = wr.Simulation(falling_cylinder_scene(body_coupling="ghost"), device="cpu", precision="float64")
    for t in (0.05, 0.1):
        u, imbalance = momentum_budget(sim, t)
        assert u < -0.01 and imbalance < 0.03, (u, imbalance)  # it falls


def test_control_volume_force_balances_the_shells_momentum():
    """numerics.ghost_force = "control-volume" on the fixed cylinder of the Galilean pair (d = 8 h, impulsive start,
    acoustic waves in the periodic box): two different shells report the same mean drag over t = 0.1-0.25 once the
    rate of their momentum is taken (measured 0.1596, 0.1595: 0.11%); their steady parts alone differ by a factor
    two (-0.116, -0.235)."""
    drags = []
    for shell in ((1.2, 3.0), (1.6, 3.8)):
        scene = af.galilean_scene(32, False, "ghost", t_end=0.25, ghost_force="control-volume",
                                  ghost_force_shell=list(shell))  # fmt: skip
        sim = wr.Simulation(scene.replace(**{"output.diagnostics_every": 5}), device="cpu", precision="float64")
        rows = []
        while sim.time < 0.25 - 1e-12:
            for _ in range(5):
                sim.step()
            ib = sim.solver.bodies
            rows.append((sim.time, -ib.forces(sim.time)[0, 0], -ib.forces()[0, 0]))
        rows = np.asarray(rows)
        drags.append(rows[rows[:, 0] > 0.1, 1:].mean(axis=0))
    (full_a, steady_a), (full_b, steady_b) = drags
    assert abs(full_a - full_b) < 0.01 * abs(full_a), drags
    assert abs(steady_a - steady_b) > 0.2 * abs(full_a), drags


@pytest.mark.parametrize("numerics, bodies, message", [
    ({}, [{"kind": "cylinder", "center": [0.5, 0.5], "diameter": 0.2, "inside": True}], "fluid outside"),
    ({"ghost_force_shell": [3.0, 2.0]}, [{"kind": "cylinder", "center": [0.5, 0.5], "diameter": 0.2}], "1 < a < b"),
    ({"ghost_force_shell": [1.2, 6.0]}, [{"kind": "cylinder", "center": [0.5, 0.5], "diameter": 0.2}],
     "does not fit"),
    ({}, [{"kind": "cylinder", "center": [0.32, 0.5], "diameter": 0.1},
          {"kind": "cylinder", "center": [0.5, 0.5], "diameter": 0.1}], "reaches bodies.1"),
])  # fmt: skip
def test_control_volume_force_refuses_what_it_cannot_do(numerics, bodies, message):
    with pytest.raises(wr.SceneError, match=message):
        wr.scene_from_dict({"numerics": {"body_coupling": "ghost", "ghost_force": "control-volume", **numerics},
                            "bodies": bodies})


def test_ghost_coupling_off_costs_nothing():
    """Without the option no ghost kernel is launched and no ghost array exists; with it the surface forcing's
    passes are not launched."""
    plain = wr.Simulation(af.channel_scene(32, t_end=0.001), device="cpu")
    ghost = wr.Simulation(af.channel_scene(32, "ghost", t_end=0.001), device="cpu")
    plain.step()
    ghost.step()
    assert plain.solver.bodies.ghost_velocities is None
    assert not any(k in plain.solver.launch_counts for k in ("ghost_velocity", "ghost_divergence"))
    stages = plain.solver.tableau.stages
    assert ghost.solver.launch_counts["ghost_velocity"] == stages
    assert ghost.solver.launch_counts["ib_interpolate"] == 0 and plain.solver.launch_counts["ib_interpolate"] > 0


def test_levelset_of_slab_and_inside_cylinder():
    """The slab's and the inner-fluid cylinder's level sets are the signed distances (positive in the fluid)."""
    sim = wr.Simulation(af.channel_scene(32), device="cpu", precision="float64")
    x = sim.state.lattice.node_positions()
    n, t, spacing, thickness = af.channel_geometry()
    eta = (x - np.asarray(af.CHANNEL_CENTER)) @ n
    eta -= spacing * np.round(eta / spacing)
    np.testing.assert_allclose(sim.solver.bodies.phi.numpy(), np.abs(eta) - 0.5 * thickness, atol=1e-12)
    sim = wr.Simulation(af.couette_scene(32), device="cpu", precision="float64")
    x = sim.state.lattice.node_positions()
    rel = x - np.asarray(af.COUETTE_CENTER)
    r = np.linalg.norm(rel - np.round(rel), axis=1)  # the nearest periodic image (unit box)
    np.testing.assert_allclose(sim.solver.bodies.phi.numpy(), np.minimum(r - af.COUETTE_R1, af.COUETTE_R2 - r),
                               atol=1e-12)  # fmt: skip


@pytest.mark.parametrize("body, message", [
    ({"kind": "wall", "axis": 1, "position": 0.25}, "a thin wall has no inside"),
    ({"kind": "swimmer", "center": [0.5, 0.5], "length": 0.5, "period": 1.0, "motion": "free"}, "no analytic normal"),
])  # fmt: skip
def test_ghost_coupling_refuses_what_it_cannot_do(body, message):
    with pytest.raises(wr.SceneError, match=message):
        wr.scene_from_dict({"numerics": {"body_coupling": "ghost"}, "bodies": [body]})


@pytest.mark.parametrize("body, message", [
    ({"kind": "slab", "center": [0.5, 0.5], "thickness": 0.2, "periods": [2, 2]}, "without a common factor"),
    ({"kind": "slab", "center": [0.5, 0.5], "thickness": 0.01, "periods": [0, 1]}, "margin"),
    ({"kind": "wall", "inside": True}, "inside = true needs a cylinder"),
])  # fmt: skip
def test_bad_slab_or_inside_is_refused(body, message):
    with pytest.raises(wr.SceneError, match=message):
        wr.scene_from_dict({"bodies": [body]})


def test_wall_vorticity_fit_on_the_exact_couette_field():
    """The wall vorticity from the surface fit (warp_rsph.ghost.wall_vorticity: cubic within 3.5 h, the wall value
    exact) on the exact Couette field, whose vorticity is 2 A everywhere: on both cylinders its RMS error falls at
    order >= 1.8 over h = 1/48-1/96, is under 1.5% (inner, R1 = 14.4 h) at 1/96, and below the quadratic 2.5 h
    fit's (the traction's) on the curved inner wall at every h."""
    from warp_rsph.ghost import wall_vorticity

    exact = af.couette_vorticity_exact()  # 2 A
    cells = (48, 64, 96)
    errs, quad = [], []
    for n in cells:
        sim = wr.Simulation(af.couette_scene(n, "ghost"), device="cpu", precision="float64")
        u0, _, fluid = af.couette_exact(sim.state.lattice.node_positions())
        af.start_from(sim, np.where(fluid[:, None], u0, 0.0))
        body = sim.solver.bodies.points.body

        def rms(w, body=body):
            return [np.sqrt(np.mean((w[body == b] - exact) ** 2)) / abs(exact) for b in (0, 1)]

        errs.append(rms(sim.solver.bodies.wall_vorticity()))
        quad.append(rms(wall_vorticity(sim.solver.bodies, order=2, radius=2.5)))
    errs, quad = np.asarray(errs), np.asarray(quad)
    hs = 1.0 / np.asarray(cells)
    for b in (0, 1):
        assert af.observed_order(hs, errs[:, b]) >= 1.8, (b, errs[:, b])
    assert errs[-1, 0] < 0.015
    assert np.all(errs[:, 0] < quad[:, 0]), (errs[:, 0], quad[:, 0])


def _wall_layer_sim(cells: int, length: float, stress_fit: str = "quadratic"):
    """(sim, the body's centre in the bodies' frame, the exact wall vorticity of the points' offsets): the cylinder
    (d = 1, ghost coupling) in a ``length`` box of ``cells`` with its centre off the nodes, started from the wall
    layer of af.boundary_layer_exact (delta = d / 10)."""
    h = length / cells
    scene = wr.load_scene("cylinder").replace(**{
        "domain.cells": [cells, cells], "domain.length": [length, length],
        "bodies.0.center": [0.5 * length + 0.31 * h, 0.5 * length + 0.17 * h], "numerics.body_coupling": "ghost",
        "numerics.ghost_stress_fit": stress_fit, "boundaries.sponge_length": 1.0, "time.dt": None,
        "output.fields_every": None})  # fmt: skip
    sim = wr.Simulation(scene, device="cpu", precision="float64")
    center = sim.solver.bodies.center.numpy()[0, :2]  # the bodies' frame: node i at i h
    x = sim.state.lattice.node_positions()[:, :2] - np.asarray(sim.state.lattice.origin[:2])
    u, exact = af.boundary_layer_exact(x, center, 0.5 * scene.bodies[0].diameter, 0.1)
    af.start_from(sim, u)
    return sim, center, exact


def test_wall_vorticity_fit_resolves_a_wall_layer_of_the_re40_cylinder():
    """The wall fit (cubic within 3.5 h, the wall value exact) on a wall layer as thin as the cylinder's at Re = 40
    (af.boundary_layer_exact, delta = d / 10, the centre off the nodes): its RMS error is under 1.5% from d = 18 h
    and falls at order >= 1.8 over d = 18, 24, 36 h (measured 1.28%, 0.68%, 0.22%). At d = 12 h it is 6.2%: the
    fit's truncation at the validation's coarsest lattice is part of why the ghost coupling's simulated wall
    vorticity at Re = 40 shows order 1.2 (docs/method.md, "The wall vorticity")."""
    per_d = (18, 24, 36)
    errs = []
    for n in per_d:
        sim, center, exact = _wall_layer_sim(3 * n, 3.0)
        ib = sim.solver.bodies
        w_exact = exact(ib.xb.numpy()[:, :2] - center)
        errs.append(np.sqrt(np.mean((ib.wall_vorticity() - w_exact) ** 2) / np.mean(w_exact**2)))
    assert errs[0] < 0.015, errs
    assert af.observed_order(1.0 / np.asarray(per_d), errs) >= 1.8, errs


def _wall_layer_friction(cells: int, stress_fit: str) -> tuple[float, float]:
    """(largest |device traction - host fit| over the largest host traction, the device's friction drag over the
    exact one - 1) on af.boundary_layer_exact (delta = d / 10) around the cylinder in a 3.75 d box of ``cells``."""
    from warp_rsph.ghost import surface_tractions

    sim, center, exact = _wall_layer_sim(cells, 3.75, stress_fit)
    ib, fluid = sim.solver.bodies, sim.scene.fluid
    device, area = ib.surface_tractions()
    host, _ = surface_tractions(ib, **({"order": 3, "radius": 3.5} if stress_fit == "cubic" else {}))
    off = ib.xb.numpy()[:, :2] - center
    tangent_x = -off[:, 1] / np.linalg.norm(off, axis=1)
    friction = np.sum(area * fluid.density * fluid.kinematic_viscosity * exact(off) * tangent_x)
    return float(np.abs(device - host).max() / np.abs(host).max()), float(np.sum(area * device[:, 0]) / friction - 1)


def test_cubic_stress_fit_cuts_the_friction_error_of_a_thin_wall_layer():
    """numerics.ghost_stress_fit = "cubic": the device traction is the host's cubic 3.5 h fit (to 1e-8), and on a
    wall layer as thin as the Re = 40 cylinder's (delta = d / 10) its friction drag errs by at most 0.6 times the
    quadratic 2.5 h fit's at h = d / 12.8, d / 19.2, d / 25.6 (measured -6.5%, -2.2%, -1.1% against -11.2%, -5.6%,
    -3.5%), falling at order >= 2 (measured 2.6)."""
    cells = (48, 72, 96)
    quadratic = [_wall_layer_friction(n, "quadratic") for n in cells]
    cubic = [_wall_layer_friction(n, "cubic") for n in cells]
    assert max(q[0] for q in quadratic + cubic) < 1e-7, (quadratic, cubic)  # the Cholesky regularisation
    for q, c in zip(quadratic, cubic, strict=True):
        assert abs(c[1]) < 0.6 * abs(q[1]), (quadratic, cubic)
    assert af.observed_order(3.75 / np.asarray(cells), [abs(c[1]) for c in cubic]) >= 2.0, cubic


def test_last_step_stress_drag_reads_the_device_traction():
    """warp_rsph.diagnostics.last_step_stress_drag (in examples/flow_past_body.py's summary): its quadratic and
    cubic values are the ghost coupling's own surface force with numerics.ghost_stress_fit = "quadratic" and
    "cubic" (the same field: the wall layer of af.boundary_layer_exact), to 1e-8."""
    from warp_rsph.diagnostics import last_step_stress_drag

    for fit, key in (("quadratic", "quadratic_2.5h"), ("cubic", "cubic_3.5h")):
        sim, _, _ = _wall_layer_sim(48, 3.75, fit)
        fluid = sim.scene.fluid
        device = sim.solver.bodies.forces(sim.time)[0, 0] / (0.5 * fluid.density * fluid.velocity**2)
        drag = last_step_stress_drag(sim)
        assert abs(drag[key] / device - 1.0) < 1e-8, (fit, drag, device)
        assert abs(drag["cubic_3.5h"] - drag["quadratic_2.5h"]) > 0.01 * abs(device), drag


def test_cubic_stress_fit_makes_the_couette_torques_opposite_to_1e_3():
    """Circular Couette flow with the ghost coupling: with numerics.ghost_stress_fit = "cubic" the surface integral's
    torques on the two cylinders are opposite to 1e-3 of the exact torque at h = 1/64 (measured 4.3e-4; the
    quadratic fit's 9.9e-3) and each within 0.5% of it (measured +0.23%, +0.27%); the outer one's error falls from
    h = 1/48 (0.43%)."""
    errs = {}
    for n in (48, 64):
        r = af.run_couette(n, "ghost", scene_set={"numerics.ghost_stress_fit": "cubic"})
        exact = r["torque_exact"]
        errs[n] = (-r["torque_inner"] / exact - 1.0, r["torque_outer"] / exact - 1.0,
                   abs(r["torque_inner"] + r["torque_outer"]) / exact)  # fmt: skip
    assert errs[64][2] < 1e-3, errs
    assert abs(errs[64][0]) < 5e-3 and abs(errs[64][1]) < 5e-3, errs
    assert abs(errs[64][1]) < abs(errs[48][1]), errs


def test_stress_fit_needs_the_ghost_coupling():
    with pytest.raises(wr.SceneError, match="ghost_stress_fit"):
        wr.load_scene("cylinder").replace(**{"numerics.ghost_stress_fit": "cubic"})


def test_cylinder_array_agrees_with_sangani_acrivos():
    """Stokes flow through the square array of cylinders (analytic_flows; d = 0.4 in the unit box, phi = 0.1257; the
    F / (mu U) of Sangani & Acrivos' series 1982, U = 0.6601, about 0.2% above the exact U). The direct forcing's
    mean velocity approaches it from below at about first order (measured -3.89%, -2.17%, -1.54% at d = 8, 12,
    16 h; -1.17% at 24 h); the ghost coupling's is within 0.5% already at d = 8 h (measured +0.02%; -0.17%, -0.18%
    at 12 h, 16 h). The control volume's drag, with the body force on its fluid, is rho g V_fluid to 1% at d = 8 h
    and 0.2% at 16 h (measured +0.49%, +0.004% with the direct forcing; the ghost coupling's +0.44% at 8 h)."""
    df = [af.run_cylinder_array(n, "direct-forcing") for n in (20, 30, 40)]
    errors = [r["error"] for r in df]
    assert all(e < 0.0 for e in errors), errors
    assert abs(errors[0]) > abs(errors[1]) > abs(errors[2]), errors
    assert af.observed_order([r["h"] for r in df], errors) > 0.9, errors
    ghost = af.run_cylinder_array(20, "ghost")
    assert abs(ghost["error"]) < 0.005, ghost
    assert abs(df[0]["cv_force"] - 1.0) < 0.01 and abs(df[2]["cv_force"] - 1.0) < 0.002, [r["cv_force"] for r in df]
    assert abs(ghost["cv_force"] - 1.0) < 0.01, ghost


def test_control_volume_force_in_3d_matches_the_fluids_momentum_balance():
    """numerics.ghost_force = "control-volume" on a sphere (the cubic array of benchmarks/sphere_array.py, d = 6 h,
    starting from rest under the body force g on the fluid): the shell's balance, with the rate of its momentum,
    follows the drag that the whole fluid's momentum gives, g M_fluid - dP_fluid/dt (the periodic box has no other
    exchange), to 2% over t = 0.02-0.06 (measured +1.1%; over t = 0.03-0.1 also +1.1%, and the surface stress -4.2%;
    the 3D ghost coupling warns, for its blow-up at t = 1.37 at d = 8 h, not this start)."""
    scene = af.sphere_array_scene(15, "ghost", 0.06, ghost_force="control-volume", ghost_force_shell=[1.2, 2.4])
    assert any("in 3D blew up" in w for w in scene.stability_warnings())
    sim = wr.Simulation(scene, device="cpu", precision="float64")
    s, ib = sim.state, sim.solver.bodies
    rows = []
    while sim.time < 0.06 - 1e-12:
        sim.step(10)
        fluid = ib.phi.numpy() > 0.0
        eps_v = s.eps_v.numpy()
        mass = (1.0 + (s.drho0.numpy() - eps_v) / (1.0 + eps_v)) * s.lattice.h**3 * (1.0 + eps_v)
        momentum = (mass[fluid] * sim.velocities()[fluid, 0]).sum()
        rows.append((sim.time, ib.forces(sim.time)[0, 0], mass[fluid].sum(), momentum))
    t, cv, m, p = np.asarray(rows).T
    balance = af.ARRAY_G * m - np.gradient(p, t)
    sel = (t > 0.02) & (t < t[-1])
    assert abs(cv[sel].mean() / balance[sel].mean() - 1.0) < 0.02, (cv[sel], balance[sel])
    assert ib.control_volume_torques([(0, 0.24, 0.48)]).shape == (1, 3)


def test_interior_depth_takes_the_time_step_out_of_the_direct_forcing():
    """The square array at d = 8 h: with the default interior forcing the direct forcing's mean velocity moves by
    more than 1 point between the default dt and dt / 4 (measured -3.89%, -5.66%); with numerics.ib_interior_depth
    = 1 (the interior forcing only beyond 1 h inside the surface, and where the surface forcing does not reach) by
    under 0.3 (measured -4.68%, -4.95%). Only the enclosed particles deeper than 1 h (28 of 49) and those within it
    reached by less than BAND_REACH (11) are listed for it."""
    errors = {}
    for depth in (0.0, 1.0):
        for factor in (1.0, 0.25):
            r = af.run_cylinder_array(20, "direct-forcing", ib_interior_depth=depth,
                                      scene_set={"time.cfl_viscous": 0.125 * factor})  # fmt: skip
            errors[depth, factor] = r["error"]
    assert abs(errors[0.0, 1.0] - errors[0.0, 0.25]) > 0.01, errors
    assert abs(errors[1.0, 1.0] - errors[1.0, 0.25]) < 0.003, errors
    sim = wr.Simulation(af.cylinder_array_scene(20, ib_interior_depth=1.0), device="cpu", precision="float64")
    ib = sim.solver.bodies
    phi = ib.phi.numpy()
    listed = ib.interior_index.numpy()
    deep = (phi < -1.0 / 20) | (ib.surface_reach() < BAND_REACH)  # and those the surface forcing does not reach
    assert np.array_equal(listed, np.flatnonzero((ib.inside.numpy() >= 0) & deep)), listed
    assert 0 < len(listed) < int((ib.inside.numpy() >= 0).sum())


def test_deep_density_holds_the_deep_interior_at_one_density():
    """numerics.ib_deep_density with numerics.ib_interior_depth on a fixed body: the band left to the surface
    forcing moves, and its remeshing carries mass into the held particles behind it. The enclosed particles deeper
    than the ghost band take their body's mean density perturbation after each remeshing (two launches a step, none
    without the option), so the remeshed mass gathered there spreads over them: they end every step at one value,
    with their sum (their mass) what it was before."""
    out = {}
    for on in (False, True):
        sim = wr.Simulation(af.cylinder_array_scene(24, ib_interior_depth=1.0, ib_deep_density=on, t_end=0.05),
                            device="cpu", precision="float64")  # fmt: skip
        ib = sim.solver.bodies
        sim.step(40)
        out[on] = (sim, dict(sim.solver.launch_counts))
    sim, counts = out[True]
    ib, drho0 = sim.solver.bodies, sim.state.drho0.numpy()
    deep = ib.deep_index.numpy()
    phi, inside = ib.phi.numpy(), ib.inside.numpy()
    assert np.array_equal(deep, np.flatnonzero((inside >= 0) & (phi <= -float(ib.ghost_band)))) and deep.size > 0
    assert np.ptp(drho0[deep]) == 0.0 and abs(drho0[deep][0]) > 0.0, drho0[deep]
    assert counts["deep_density_sums"] == counts["deep_density_set"] == 41  # the fresh state's reset and 40 steps
    assert out[False][0].solver.bodies.deep_index is None and "deep_density_sums" not in out[False][1]
    assert {k: n for k, n in counts.items() if not k.startswith("deep_")} == out[False][1]
    spread = drho0.copy()  # a spread of densities over the deep set: the reset keeps their sum, to rounding
    spread[deep] = np.random.default_rng(3).normal(0.0, 1e-2, deep.size)
    sim.state.drho0.assign(spread)
    ib.deep_density()
    after = sim.state.drho0.numpy()
    assert np.ptp(after[deep]) == 0.0 and abs(after[deep].sum() - spread[deep].sum()) < 1e-15 * deep.size
    np.testing.assert_array_equal(np.delete(after, deep), np.delete(spread, deep))


def test_interior_depth_forces_the_particles_the_surface_forcing_does_not_reach():
    """The sphere at h = d/8 with numerics.ib_interior_depth = 1: the 30 particles 1 h inside its surface (3 h from
    the centre, on their nodes) get a spread per unit slip of -0.13..-0.01 from the surface forcing (M4' is 0 at
    1 h, negative beyond); left free, they ran away (the sphere scene at 120 x 80 x 80 went non-finite at t = 3.2,
    its fastest particle one of them). They are listed for the interior forcing with the particles deeper than
    1 h; every enclosed particle left to the surface forcing is reached by at least BAND_REACH."""
    scene = wr.load_scene("sphere").replace(**{
        "domain.cells": [32, 24, 24], "domain.length": [4.0, 3.0, 3.0], "bodies.0.center": [2.0, 1.5, 1.5],
        "boundaries.sponge_length": 1.0, "numerics.ib_interior_depth": 1.0})  # fmt: skip
    sim = wr.Simulation(scene, device="cpu", precision="float64")
    ib, h = sim.solver.bodies, scene.domain.h
    phi, enclosed = ib.phi.numpy() / h, ib.inside.numpy() >= 0
    reach = ib.surface_reach()
    listed = np.zeros(sim.state.count, dtype=bool)
    listed[ib.interior_index.numpy()] = True
    edge = np.abs(phi + 1.0) < 1e-9
    assert edge.sum() == 30 and reach[edge].max() < 0.15 and reach[edge].min() < 0.0, reach[edge]
    assert listed[edge].all()
    assert np.array_equal(listed & ~enclosed, np.zeros_like(listed)) and listed[enclosed & (phi < -1.0)].all()
    free = enclosed & ~listed
    assert free.sum() == 80 and reach[free].min() >= BAND_REACH and phi[free].min() > -1.0, (free.sum(), reach[free])


def test_interior_depth_on_a_free_body_keeps_the_momentum_budget():
    """A free cylinder (density 2, d = 8 h) falling under gravity with numerics.ib_interior_depth = 1 and the points
    0.1 h inside: the enclosed particles it leaves to the surface forcing move with the fluid, so their rate of
    momentum is part of the body's force. The body's and the outside fluid's momentum together stay within 0.1% of
    the body's (measured with numerics.ib_enclosed_rate = "body" 2.0e-5, 4.6e-5 at t = 0.05, 0.1; 6.8e-5, 2.6e-4 with
    the paper's "fluid"; 21.6%, 21.5% with the band's rate left out). The band is marked at every step by the rule
    the fixed bodies' lists use (set_index_lists)."""
    sim = wr.Simulation(falling_cylinder_scene(ib_interior_depth=1.0, ib_retraction=0.1, ib_enclosed_rate="body"),
                        device="cpu", precision="float64")  # fmt: skip
    ib, h = sim.solver.bodies, sim.scene.domain.h
    for t in (0.05, 0.1):
        u, imbalance = momentum_budget(sim, t)
        assert u < -0.01 and imbalance < 1e-3, (u, imbalance)
        phi = ib.phi.numpy()
        band = (ib.inside.numpy() >= 0) & (phi >= -h) & (ib.surface_reach() >= BAND_REACH)
        assert band.sum() >= 10 and np.array_equal(ib.free_band.numpy() == 1, band), band.sum()


def test_galilean_pair_direct_forcing_agrees_with_the_body_and_volume_rates():
    """The direct forcing's Galilean pair at d = 12 h over t = 0.5-1: with numerics.ib_enclosed_rate = "body" the moving
    cylinder's drag is within 1% of the fixed one's (measured +0.46%; +0.48% at d = 8 h), with "volume" (the
    default) within 0.5% (measured +0.06%; -0.17% at d = 8 h), with the paper's rate ("fluid") 2.14% above it (2.73%
    at 8 h): that rate counts the remeshing's change of the enclosed particles' velocity, the momentum the remeshing
    moves across the surface, as the body's. At d = 12 h the moving drag's largest spike is no larger than with the
    paper's rate for both (measured 0.0039 and 0.0039 against 0.0050; at d = 8 h they are larger, 0.0156 and 0.0139
    against 0.0120)."""
    body = af.run_galilean(48, windows=((0.5, 1.0),), ib_enclosed_rate="body")
    volume = af.run_galilean(48, windows=((0.5, 1.0),))  # the default
    fluid = af.run_galilean(48, windows=((0.5, 1.0),), ib_enclosed_rate="fluid")  # the paper's rate
    assert body["fixed"] == fluid["fixed"] == volume["fixed"]  # a fixed body has no enclosed rate
    assert body["difference"] < 0.01 and fluid["difference"] > 0.015, (body["change"], fluid["change"])
    assert volume["difference"] < 0.005, volume["change"]
    for rate in (body, volume):
        assert rate["moving_spike"] <= fluid["moving_spike"], (rate["moving_spike"], fluid["moving_spike"])


def test_volume_rate_counts_the_momentum_the_body_carries():
    """The translating-body hard case (warp_rsph/hardcases.py: d = 8 h started impulsively at U_b = 3 in fluid at
    rest, to t = 0.15): the enclosed-momentum part of the force, its impulse sum (F - forcing) dt, is the momentum
    of the fluid the body carries, rho0 V_b U_b, to 0.2% with numerics.ib_enclosed_rate = "volume" (measured
    -0.08%; V_b the cylinder's exact area). The sharp count of the paper's rate misses it by more than 10% (measured
    -14.6%: 46 enclosed particles for V_b / h^2 = 50.3, and the remeshing's exchange left out)."""
    import math

    errors = {}
    for rate in ("volume", "fluid"):
        sim = wr.Simulation(wr.scene_from_dict({
            "domain": {"dim": 2, "cells": [32, 32]}, "fluid": {"reynolds": 100.0, "mach": 0.1},
            "initial": {"kind": "rest"}, "time": {"t_end": 0.15},
            "numerics": {"remesh": "m4p", "ib_enclosed_rate": rate},
            "bodies": [{"kind": "cylinder", "center": [0.3, 0.5], "diameter": 0.25, "velocity": [3.0, 0.0],
                        "motion": "prescribed"}],
            "output": {"diagnostics_every": 1000000, "fields_every": None, "guard_every": None}}),
            device="cpu", precision="float64")  # fmt: skip
        ib, enclosed = sim.solver.bodies, 0.0
        while sim.time < 0.15 - 1e-12:
            sim.step()
            enclosed += float(ib.motion.interior_dp.numpy()[0, 0]) * sim.dt
        carried = math.pi * 0.125**2 * 3.0
        errors[rate] = enclosed / carried - 1.0
    assert abs(errors["volume"]) < 2e-3 and abs(errors["fluid"]) > 0.1, errors


def test_volume_rate_free_cylinder_momentum_budget():
    """The free cylinder of test_direct_forcing_free_cylinder_momentum_budget with numerics.ib_enclosed_rate =
    "volume": the body, all the fluid and less the enclosed momentum as the rate counts it, rho0 V_b times the
    enclosed particles' mean velocity, stay within 1e-4 of the body's momentum (measured 4.1e-6, 9.8e-6 at t = 0.05,
    0.1; rho0 weights). The sharp budget of the other test (body and the fluid outside the enclosed particles) is
    off by the enclosed set's volume defect, (V_b - v |S|) u / (m_b U), measured 1.7%."""
    import math

    sim = wr.Simulation(falling_cylinder_scene(ib_enclosed_rate="volume"), device="cpu", precision="float64")
    ib, h = sim.solver.bodies, sim.scene.domain.h
    mass = 2.0 * math.pi * 0.125**2
    for t in (0.05, 0.1):
        sim.run(t_end=t)
        body = mass * ib.motion.state_numpy()["u"][0][1]
        m = h * h * (1.0 + sim.state.eps_v.numpy())
        u = sim.velocities()[:, 1]
        inside = ib.inside.numpy() >= 0
        mean = (m[inside] * u[inside]).sum() / m[inside].sum()
        budget = abs(body + (m * u).sum() - math.pi * 0.125**2 * mean) / abs(body)
        sharp = abs(body + (m * u)[~inside].sum()) / abs(body)
        assert body < 0.0 and budget < 1e-4 and sharp > 1e-2, (body, budget, sharp)


def test_volume_rate_costs_two_launches_per_step():
    """numerics.ib_enclosed_rate = "volume" on the moving cylinder of the Galilean pair adds two launches per step
    (the enclosed sums, the per-body update) and nothing else."""
    counts = {}
    for rate in ("fluid", "volume"):
        sim = wr.Simulation(af.galilean_scene(32, True, ib_enclosed_rate=rate), device="cpu", precision="float64")
        sim.step()
        before = sim.solver.launch_counts.copy()
        for _ in range(3):
            sim.step()
        counts[rate] = sim.solver.launch_counts - before
    extra = counts["volume"] - counts["fluid"]
    assert dict(extra) == {"enclosed_sums": 3, "volume_rate_update": 3}, extra
    assert not counts["fluid"] - counts["volume"]


def test_volume_rate_keeps_the_papers_rate_for_walls():
    """A wall has no volume: under numerics.ib_enclosed_rate = "volume" (the default) a moving wall's force is the
    paper's-rate one to the last bit, while the moving cylinder beside it gets the volume rate (prescribed bodies:
    the flow is the same in both runs)."""
    forces = {}
    for rate in ("fluid", "volume"):
        scene = wr.scene_from_dict({
            "domain": {"dim": 2, "cells": [32, 32]}, "fluid": {"reynolds": 20.0, "mach": 0.1},
            "numerics": {"ib_enclosed_rate": rate},
            "bodies": [{"kind": "cylinder", "center": [0.5123, 0.6], "diameter": 0.25, "motion": "prescribed",
                        "velocity": [1.0, 0.0]},
                       {"kind": "wall", "axis": 1, "position": 0.1, "motion": "prescribed", "velocity": [0.5, 0.0]}],
            "output": {"diagnostics_every": 1000000, "fields_every": None, "guard_every": None}})  # fmt: skip
        sim = wr.Simulation(scene, device="cpu", precision="float64")
        sim.step(4)
        forces[rate] = sim.solver.bodies.forces()
    np.testing.assert_array_equal(forces["volume"][1], forces["fluid"][1])
    assert not np.array_equal(forces["volume"][0], forces["fluid"][0])



def test_direct_forcing_free_cylinder_momentum_budget():
    """The free cylinder of test_interior_depth_on_a_free_body_keeps_the_momentum_budget with the plain direct
    forcing and numerics.ib_enclosed_rate = "body": body and outside fluid together within 1e-4 of the body's
    momentum (measured 1.75e-5, 2.9e-5 at t = 0.05, 0.1; the paper's rate 5.0e-5, 1.6e-4)."""
    sim = wr.Simulation(falling_cylinder_scene(ib_enclosed_rate="body"), device="cpu", precision="float64")
    for t in (0.05, 0.1):
        u, imbalance = momentum_budget(sim, t)
        assert u < -0.01 and imbalance < 1e-4, (u, imbalance)


def test_interior_depth_on_a_moving_body_costs_two_launches_per_step():
    """The moving cylinder of the Galilean pair: with numerics.ib_interior_depth each step adds the band's two
    launches (the reach, the marking) and nothing else; without it neither is launched."""
    counts = {}
    for depth in (0.0, 1.0):
        sim = wr.Simulation(af.galilean_scene(32, True, ib_interior_depth=depth), device="cpu", precision="float64")
        sim.step()  # the first step's set-up launches
        before = sim.solver.launch_counts.copy()
        for _ in range(3):
            sim.step()
        counts[depth] = sim.solver.launch_counts - before
    extra = counts[1.0] - counts[0.0]
    assert dict(extra) == {"ib_surface_reach": 3, "mark_free_band": 3}, extra
    assert not counts[0.0] - counts[1.0]


@pytest.mark.parametrize("numerics, body, message", [
    ({"body_coupling": "ghost"}, {}, "needs numerics.body_coupling"),
    ({"ib_interior": False}, {}, "needs numerics.body_coupling"),
    ({}, {"kind": "swimmer", "length": 0.4, "period": 1.0, "motion": "free"}, "serves rigid bodies"),
])  # fmt: skip
def test_interior_depth_refuses_what_it_does_not_serve(numerics, body, message):
    with pytest.raises(wr.SceneError, match=message):
        wr.scene_from_dict({"numerics": {"ib_interior_depth": 1.0, **numerics},
                            "bodies": [{"kind": "cylinder", "center": [0.5, 0.5], "diameter": 0.2, **body}]})


def test_the_moving_cylinders_drag_spikes_come_from_the_density_fit():
    """The moving cylinder of the Galilean pair (ghost coupling, d = 8 h, the cubic 3.5 h host stress fit): its
    drag's step-to-step spikes are the density fit's. Weights ramped in from the wall over 1 h (``wall_ramp``) in
    the velocity fit alone leave them; in both fits they fall below a sixth (docs/method.md, "Moving bodies: drag
    spikes and momentum")."""
    from warp_rsph.ghost import surface_forces_torques

    variants = ({}, {"wall_ramp": 1.0, "ramp_density": False}, {"wall_ramp": 1.0})
    sim = wr.Simulation(af.galilean_scene(32, True, "ghost", t_end=0.35), device="cpu", precision="float64")
    drags = []
    while sim.time < 0.35 - 1e-12:
        sim.step()
        if sim.time > 0.25:
            ib = sim.solver.bodies
            drags.append([-surface_forces_torques(ib, order=3, radius=3.5, **v)[0][0, 0] for v in variants])
    d = np.asarray(drags)
    spikes = np.abs(d[1:-1] - 0.5 * (d[:-2] + d[2:])).max(axis=0)
    plain, velocity_ramped, both_ramped = spikes
    assert velocity_ramped > 0.8 * plain, spikes
    assert both_ramped < plain / 6.0, spikes


def test_second_order_couplings_drag_spikes_stay_below_the_direct_forcings_at_the_same_step():
    """The moving cylinder of the Galilean pair at d = 12 h with the configuration of numerics.second_order_coupling
    (Lambda_{4,2}, the carried ghosts, the cubic fit; the time step falling as h^2): the largest spike of its drag
    over t = 0.25-1 is below 0.8 of the direct forcing's at the same time step (measured 0.00552 against 0.00858;
    0.00531 for the direct forcing at its own, larger step: benchmarks/galilean_spikes.py), and the pair's mean
    drags over t = 0.5-1 agree to 1%."""
    step = {"time.cfl_acoustic": 0.25 * 32 / 48}
    windows = ((0.25, 1.0), (0.5, 1.0))
    second = af.run_galilean(48, "ghost", windows=windows, remesh="lambda42-eq17", ghost_remesh=True,
                             scene_set={"numerics.ghost_stress_fit": "cubic", **step})  # fmt: skip
    direct = af.run_galilean(48, "direct-forcing", windows=windows, scene_set=step)
    assert second["moving_spike"] < 0.8 * direct["moving_spike"], (second["moving_spike"], direct["moving_spike"])
    assert second["difference_1"] < 0.01, (second["moving_1"], second["fixed_1"])


def test_the_control_volume_of_a_moving_body_with_carried_ghosts_takes_the_rigid_velocity_inside():
    """With numerics.ghost_remesh the ghost band stores its ghost velocities, reset at every step; the moving body's
    control volume counts the enclosed particles at the body's rigid velocity. The Galilean pair at d = 8 h (shell
    1.2-3 radii, drag every step, t = 0.5-1): the mean drags agree to 1% (measured -0.21%; +5.91% with the stored
    velocities) and the moving drag's largest spike is under 0.8 (0.469; 2.20 with them)."""
    r = af.run_galilean(32, "ghost", windows=((0.5, 1.0),), remesh="lambda42-eq17", ghost_remesh=True,
                        ghost_force="control-volume")  # fmt: skip
    assert r["difference"] < 0.01, (r["moving"], r["fixed"])
    assert r["moving_spike"] < 0.8, r["moving_spike"]


def test_ghost_remesh_displacement_needs_ghost_remesh():
    """numerics.ghost_remesh_displacement moves what numerics.ghost_remesh carries: without it, a clear error."""
    with pytest.raises(ValueError, match="needs numerics.ghost_remesh = true"):
        af.galilean_scene(32, False, "ghost", remesh="lambda42-eq17", ghost_remesh_displacement="body")


@pytest.mark.skipif(not wr.Simulation.__init__.__globals__["wp"].is_cuda_available(), reason="needs CUDA")
def test_the_lambda42_ghost_configuration_agrees_on_cpu_and_cuda():
    """The configuration that meets every analytic target (Lambda_{4,2}, numerics.ghost_remesh, the cubic fit,
    RK2) on the moving cylinder of the Galilean pair (d = 8 h, 40 steps), float64 on the CPU and on CUDA: the kernels
    that only the configuration launches (ghost_remesh_carry, ghost_remesh_density, the 6-node remeshing) give the
    same flow and force, to the atomic sums' order of addition."""
    scene = af.galilean_scene(32, True, "ghost", remesh="lambda42-eq17", ghost_remesh=True,
                              ghost_stress_fit="cubic")  # fmt: skip
    runs = {}
    for device in ("cpu", "cuda:0"):
        sim = wr.Simulation(scene, device=device, precision="float64")
        for _ in range(40):
            sim.step()
        s = sim.solver.state
        runs[device] = (s.u.numpy(), s.drho0.numpy(), np.asarray(sim.solver.bodies.forces(sim.time)[0]))
    (v0, r0, f0), (v1, r1, f1) = runs["cpu"], runs["cuda:0"]
    assert np.isfinite(v1).all() and np.abs(v1 - v0).max() < 1e-9 * np.abs(v0).max(), np.abs(v1 - v0).max()
    assert np.abs(r1 - r0).max() < 1e-9 * max(np.abs(r0).max(), 1e-12), np.abs(r1 - r0).max()
    assert np.abs(f1 - f0).max() < 1e-7 * np.abs(f0).max(), (f0, f1)


def test_ghost_remesh_depth_carries_only_the_shallower_ghosts():
    """numerics.ghost_remesh_depth = D: the carry gives the ghost velocity and its displacement to the enclosed
    particles within D h of the surface only; the deeper band keeps what it had, and without the option the whole
    band (the neighbour reach) is carried. Refused without numerics.ghost_remesh."""
    carried = {}
    for depth in (None, 1.0):
        scene = af.galilean_scene(32, False, "ghost", remesh="lambda42-eq17", ghost_remesh=True)
        if depth is not None:
            scene = scene.replace(**{"numerics.ghost_remesh_depth": depth})
        sim = wr.Simulation(scene, device="cpu", precision="float64")
        sim.step(3)
        ib, s = sim.solver.bodies, sim.solver.state
        rng = np.random.default_rng(3)
        s.set(u=rng.normal(size=s.u.numpy().shape), d=np.zeros(s.d.numpy().shape))
        before = s.u.numpy().copy()
        ib.ghost_velocities.remesh_carry(1e-3)
        moved = np.any(s.u.numpy() != before, axis=1) | np.any(s.d.numpy() != 0.0, axis=1)
        phi, inside, h = ib.phi.numpy(), ib.inside.numpy(), s.lattice.h
        reach = (scene.neighbour_reach if depth is None else depth) * h
        expected = (inside >= 0) & (phi > -reach)
        np.testing.assert_array_equal(moved, expected)
        carried[depth] = int(moved.sum())
    assert 0 < carried[1.0] < carried[None], carried
    with pytest.raises(wr.SceneError, match="ghost_remesh_depth"):
        af.galilean_scene(32, False, "ghost", remesh="lambda42-eq17").replace(**{"numerics.ghost_remesh_depth": 2.0})
