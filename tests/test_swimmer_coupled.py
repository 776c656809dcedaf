"""The self-propelled swimmer coupled to the fluid (warp_rsph/swimmer_motion.py): deformation table, short coupled
runs of the 2D and 3D scenes (finite, mass conserved, swimming forward), the moving frame, and the carried state."""

import math

import numpy as np
import pytest

import warp_rsph as wr
from warp_rsph.bodies import host_row_sums
from warp_rsph.diagnostics import (
    lateral_velocity_amplitude,
    mean_forward_velocity,
    swimmer_slip,
    swimmer_strouhal,
    swimmer_summary,
    tail_beat_amplitude,
)
from warp_rsph.swimmer import SwimmerShape, SwimmerTable

# coarse versions of the paper's scenes: 2D h = 1/64 in a 2 x 1 box, 3D h = 1/24 in 1.5 x 0.5 x 0.5
SMALL_2D = {"domain.cells": [128, 64], "domain.length": [2.0, 1.0], "bodies.0.center": [1.0, 0.5],
            "output.diagnostics_every": 10}  # fmt: skip
SMALL_3D = {"domain.cells": [36, 12, 12], "domain.length": [1.5, 0.5, 0.5], "bodies.0.center": [0.75, 0.25, 0.25],
            "output.diagnostics_every": 5}  # fmt: skip


def small(name: str, **extra):
    return wr.load_scene(name).replace(**{**(SMALL_2D if name.endswith("2d") else SMALL_3D), **extra})


def run_history(scene):
    """Run the scene (CPU, float64) and return its history after checking it stayed finite and kept its mass to
    1e-3."""
    sim = wr.Simulation(scene, device="cpu", precision="float64")
    sim.run()
    h = sim.history_arrays()
    assert h["nonfinite"].max() == 0
    m = h["mass"]
    assert abs(m[-1] - m[0]) / m[0] < 1e-3, (m[0], m[-1])
    return sim, h


@pytest.mark.parametrize("dim", [2, 3])
def test_table_interpolates_the_body_frame(dim):
    """The device's Hermite table reproduces BodyFrame.points between samples; the frame angle is T-periodic;
    dI/dt in the table is the rate of I."""
    tab = SwimmerTable(SwimmerShape(), dim, 1.0 / 32.0)
    assert abs(tab.phi_drift) < 1e-12
    for t in (0.0, 0.3711, 1.6543):  # beyond one period: the table is periodic
        x, v = tab.interpolate(t)
        X, V = tab.frame.points(tab.s, tab.eta, t)
        np.testing.assert_allclose(x[:, :2], X, atol=1e-7)
        np.testing.assert_allclose(v[:, :2], V, atol=1e-5)
    # centre of mass fixed and zero angular momentum of the tabulated motion (mass quadrature of BodyFrame)
    q = tab.frame.quad
    m, _ = q.masses(0.37)
    X, V = tab.frame.points(q.s, q.eta, 0.37)
    assert np.abs((m[:, None] * X).sum(0)).max() < 1e-12
    assert abs((m * (X[:, 0] * V[:, 1] - X[:, 1] * V[:, 0])).sum()) < 1e-12
    k, d = 17, 1e-5
    i_p, _ = tab.yaw_inertia(k / tab.samples + d, tab.frame.angle(k / tab.samples + d))
    i_m, _ = tab.yaw_inertia(k / tab.samples - d, tab.frame.angle(k / tab.samples - d))
    assert tab.inertia[k, 1] == pytest.approx((i_p - i_m) / (2 * d), rel=1e-5, abs=1e-12)


@pytest.fixture(scope="module")
def swim2d():
    sim = wr.Simulation(small("swimmer-2d", **{"time.t_end": 0.2}), device="cpu", precision="float64")
    x0 = sim.solver.bodies.swimmer.swimmer_numpy()["position"].copy()
    sim.run()
    return sim, x0


def test_swimmer_2d_swims_forward_and_conserves_mass(swim2d):
    """t = 0.2 T at h = 1/64: finite, mass conserved, the swimmer moves head first (-x) in the lab while its x
    stays fixed in the moving domain, and the domain's acceleration is applied every stage."""
    sim, x0 = swim2d
    h = sim.history_arrays()
    assert h["nonfinite"].max() == 0 and np.all(np.isfinite(h["swimmer_velocity"]))
    m = h["mass"]
    assert abs(m[-1] - m[0]) / m[0] < 1e-3, (m[0], m[-1])
    u = h["swimmer_velocity"]
    assert u[-1, 0] < -0.05, u[-1]  # forward = -x (head towards -x), measured -0.2 (t = 0.2, start-up)
    assert h["swimmer_position"][-1, 0] < x0[0] - 0.005
    # thrust: the mean x force over the first 0.1 T points forward
    early = h["time"] <= 0.1
    assert h["swimmer_force"][early, 0].mean() < 0.0
    # moving frame: the centre keeps its x in the domain; the domain travels with the swimmer
    st = sim.solver.bodies.swimmer.state.numpy()[0]
    assert st["x"][0] == pytest.approx(1.0, abs=1e-14)
    assert st["frame_u"] == pytest.approx(u[-1, 0], rel=1e-12)
    assert sim.solver.launch_counts["frame_acceleration"] == 4 * sim.step_count
    assert abs(u[-1, 1]) < 0.2 and abs(h["swimmer_yaw"][-1]) < 0.2  # recoil, not a run-away
    tip = h["swimmer_tail_tip"]
    assert np.ptp(tip[:, 1]) > 0.02  # the tail beats


def test_swimmer_2d_with_retracted_points(swim2d):
    """numerics.ib_retraction = 0.25 on the 2D swimmer (its points r h inside, swimmer.retract_points): at t = 0.2 T
    and h = 1/64 finite, mass conserved as without it, thrust forward, and faster than the surface points' run
    (measured -0.150 against -0.137: the forcing no longer holds the fluid h / 4 outside the body)."""
    plain, _ = swim2d
    sim, h = run_history(small("swimmer-2d", **{"time.t_end": 0.2, "numerics.ib_retraction": 0.25}))
    assert h["swimmer_force"][h["time"] <= 0.1, 0].mean() < 0.0
    u, u_plain = h["swimmer_velocity"][-1, 0], plain.history_arrays()["swimmer_velocity"][-1, 0]
    assert u < u_plain < -0.05, (u, u_plain)
    assert sim.solver.bodies.swimmer_table.retraction == pytest.approx(0.25 * sim.scene.domain.h)


def test_moving_frame_matches_the_fixed_domain():
    """The moving frame changes the frame, not the physics: at t = 20 steps of h = 1/32 the lab velocity of the
    swimmer with and without the moving frame agree to 4% (measured 3.0%), and the gap shrinks with h (0.6% at
    h = 1/64, the same time): what is left is the O(h) difference of the enclosed particle set as it changes; without
    the moving frame, no frame_acceleration is launched."""
    gaps = []
    for cells, steps in (([64, 32], 20), ([128, 64], 40)):
        runs = {}
        for mf in (True, False):
            sim = wr.Simulation(small("swimmer-2d", **{"effects.moving_frame": mf, "domain.cells": cells}),
                                device="cpu", precision="float64")  # fmt: skip
            sim.step(steps)
            runs[mf] = (sim, sim.solver.bodies.swimmer.swimmer_numpy())
        assert "frame_acceleration" not in runs[False][0].solver.launch_counts
        ua, ub = runs[True][1]["velocity"], runs[False][1]["velocity"]
        gaps.append(np.linalg.norm(ua - ub) / np.linalg.norm(ub))
    assert gaps[0] < 0.04 and gaps[1] < 0.4 * gaps[0], gaps
    assert runs[False][1]["frame_u"] == 0.0 and runs[True][1]["frame_u"] == pytest.approx(ua[0])


def test_swimmer_3d_short_run():
    """3D, h = 1/24 (5,184 particles), t = 0.1 T: finite, mass conserved, forward motion, no vertical force."""
    sim, h = run_history(small("swimmer-3d", **{"time.t_end": 0.1}))
    u = h["swimmer_velocity"]
    assert u[-1, 0] < -0.02, u[-1]  # measured -0.06
    f = h["swimmer_force"]
    assert np.abs(f[:, 2]).max() < 0.05 * np.abs(f[:, :2]).max() + 1e-12  # symmetric about the swimming plane
    # the scene normalises the forcing (numerics.ib_normalise): row sums of the deformed body's points as the host
    # reference has them, and above 1 where its faces share nodes (1.7 measured at h = 1/24), so the scaling acts
    ib = sim.solver.bodies
    ib.update_point_weights()  # at the remeshed state (particles on their nodes, as the reference assumes)
    ref = host_row_sums(sim)
    np.testing.assert_allclose(ib.row_sum.numpy(), ref, rtol=1e-10)
    assert ref.max() > 1.3, ref.max()


def test_swimmer_3d_with_retracted_points():
    """numerics.ib_retraction = 0.25 on the 3D swimmer (h = 1/24, t = 0.1 T): finite, mass conserved, forward, still
    symmetric about the swimming plane (each point moves within its section, swimmer.retract_points)."""
    _, h = run_history(small("swimmer-3d", **{"time.t_end": 0.1, "numerics.ib_retraction": 0.25}))
    assert h["swimmer_velocity"][-1, 0] < -0.02, h["swimmer_velocity"][-1]
    f = h["swimmer_force"]
    assert np.abs(f[:, 2]).max() < 0.05 * np.abs(f[:, :2]).max() + 1e-12


def test_swimmer_state_is_carried(tmp_path):
    """Simulation._load_modules (the warm-up step before a CUDA graph capture) restores the swimmer exactly, and a
    checkpoint restart continues bit for bit."""
    from warp_rsph.io.checkpoint import restore_simulation, save_checkpoint

    scene = small("swimmer-2d", **{"domain.cells": [64, 32]})
    a = wr.Simulation(scene, device="cpu", precision="float64")
    a.step(2)
    save_checkpoint(tmp_path / "ck.h5", a)
    a.step(3)
    b = restore_simulation(tmp_path / "ck.h5", device="cpu")
    b._load_modules()
    b.step(3)
    np.testing.assert_array_equal(a.velocities(), b.velocities())
    for k in ("position", "velocity", "force"):
        np.testing.assert_array_equal(a.solver.bodies.swimmer.swimmer_numpy()[k],
                                      b.solver.bodies.swimmer.swimmer_numpy()[k])  # fmt: skip


def test_swimmer_diagnostics_functions():
    """The library's swimming metrics on a synthetic history with known answers."""
    T = 1.0
    t = np.linspace(0.0, 6.0, 6001)
    u = np.stack([-0.5 + 0.01 * np.sin(4 * math.pi * t), 0.04 * np.sin(2 * math.pi * t), 0 * t], axis=1)
    tip = np.stack([0 * t, 1.0 + 0.001 * t + 0.16 * np.sin(2 * math.pi * t + 0.3), 0 * t], axis=1)
    assert mean_forward_velocity(t, u, T, 2.0) == pytest.approx(0.5, abs=1e-4)
    assert lateral_velocity_amplitude(t, u, T, 2.0) == pytest.approx(0.04, rel=1e-4)
    assert tail_beat_amplitude(t, tip, T, 2.0) == pytest.approx(0.16, rel=1e-3)
    assert swimmer_strouhal(1.0, 0.16, 0.54) == pytest.approx(0.5926, rel=1e-3)  # the paper's St = 0.59
    assert swimmer_slip(0.54, 1.0, 0.73) == pytest.approx(0.74, rel=1e-2)
    s = swimmer_summary({"time": t, "swimmer_velocity": u, "swimmer_tail_tip": tip}, T)
    assert s["strouhal"] == pytest.approx(2 * 0.16 / 0.5, rel=2e-3)
    assert s["slip"] == pytest.approx(s["forward_velocity"] / (1.0 * 1.0), rel=1e-12)  # lambda = L by default
    s73 = swimmer_summary({"time": t, "swimmer_velocity": u, "swimmer_tail_tip": tip}, T, wavelength=0.73)
    assert s73["slip"] == pytest.approx(s["forward_velocity"] / 0.73, rel=1e-12)


def test_swimmer_float32_matches_float64():
    """The GPU's default precision: 20 steps of the 2D swimmer in float32 agree with float64 (measured 5e-8 of the
    velocity; the bound leaves 20x for other compilers and devices)."""
    u = {}
    for prec in ("float32", "float64"):
        sim = wr.Simulation(small("swimmer-2d", **{"domain.cells": [64, 32]}), device="cpu", precision=prec)
        sim.step(20)
        u[prec] = sim.solver.bodies.swimmer.swimmer_numpy()["velocity"]
    assert np.linalg.norm(u["float32"] - u["float64"]) < 1e-6 * np.linalg.norm(u["float64"]), u
