"""Rigid-body integrator (warp_rsph/rigid.py): exact for constant acceleration and constant torque."""

import math

import numpy as np
import pytest
import warp as wp
from warp_rsph.kernels.integrate import INTEGRATORS
from warp_rsph.kernels.rigid import MOTION_FREE, MOTION_PRESCRIBED

import warp_rsph as wr
from warp_rsph.rigid import RigidBodies, RigidSpec, body_mass_inertia, body_volume, fluid_counterweight
from warp_rsph.scene import Body

EPS = np.finfo(np.float64).eps


def quat_axis_angle(axis, angle):
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    return np.concatenate([axis * math.sin(0.5 * angle), [math.cos(0.5 * angle)]])


@pytest.mark.parametrize("integrator", ["rk2", "rk4"])
@pytest.mark.parametrize("dim", [2, 3])
def test_free_fall_is_exact(device, integrator, dim):
    """Constant acceleration without fluid: x = x0 + u0 t + g t^2 / 2 and u = u0 + g t to rounding (both schemes
    integrate quadratics exactly); a prescribed body beside it moves at its constant velocity."""
    g = np.array([0.3, -20.0, 0.7])[:dim] if dim == 3 else np.array([0.3, -20.0])
    x0, u0 = np.array([1.0, 5.0, 2.0]), np.array([0.25, 1.5, -0.5])
    if dim == 2:
        x0[2] = u0[2] = 0.0
    a = np.zeros(3)
    a[:dim] = g
    specs = [RigidSpec(MOTION_FREE, 0.7, 0.1, tuple(x0), tuple(u0), accel=tuple(a)),
             RigidSpec(MOTION_PRESCRIBED, 1.0, 1.0, tuple(x0), tuple(u0), accel=tuple(a))]  # fmt: skip
    rb = RigidBodies(specs, INTEGRATORS[integrator], dim, device=device)
    dt, steps = 1.0e-3, 500
    for _ in range(steps):
        rb.step(dt)
    t = steps * dt
    s = rb.numpy()
    x_exact = x0 + u0 * t + 0.5 * a * t * t
    u_exact = u0 + a * t
    tol = 4 * steps * EPS  # rounding of one add per stage and step, relative to the largest magnitude
    np.testing.assert_allclose(s["x"][0], x_exact, rtol=0, atol=tol * np.abs(x_exact).max())
    np.testing.assert_allclose(s["u"][0], u_exact, rtol=0, atol=tol * np.abs(u_exact).max())
    np.testing.assert_allclose(s["x"][1], x0 + u0 * t, rtol=0, atol=tol * np.abs(x0 + u0 * t).max())
    np.testing.assert_array_equal(s["u"][1], u0)  # prescribed: the velocity never changes
    np.testing.assert_array_equal(s["q"][0], [0.0, 0.0, 0.0, 1.0])  # no torque, no rotation


@pytest.mark.parametrize("integrator", ["rk2", "rk4"])
@pytest.mark.parametrize("dim", [2, 3])
def test_constant_torque_is_exact(device, integrator, dim):
    """A constant torque T about a fixed axis n (w0 along n): w = w0 + T t / I, angle = |w0| t + |T| t^2 / (2 I),
    and the orientation is the rotation by that angle about n, all to rounding."""
    n = np.array([0.0, 0.0, 1.0]) if dim == 2 else np.array([1.0, -2.0, 0.5]) / math.sqrt(5.25)
    inertia, torque, w0 = 0.05, 0.02, 1.5
    spec = RigidSpec(MOTION_FREE, 1.0, inertia, (0.5, 0.5, 0.0 if dim == 2 else 0.5), w=tuple(w0 * n))
    rb = RigidBodies([spec], INTEGRATORS[integrator], dim, device=device)
    load = np.zeros((1, 4, 3))
    load[0, 1] = torque * n
    dt, steps = 2.0e-3, 400
    for _ in range(steps):
        for st in range(rb.tableau.stages):
            rb.stage_sum.assign(wp.array(load, dtype=wp.vec3d, device=device))  # cleared by every stage
            rb.stage(st, dt)
    t = steps * dt
    s = rb.numpy()
    alpha = torque / inertia
    angle = w0 * t + 0.5 * alpha * t * t
    tol = 8 * steps * EPS
    np.testing.assert_allclose(s["w"][0], (w0 + alpha * t) * n, rtol=0, atol=tol * (w0 + alpha * t))
    np.testing.assert_allclose(s["ang"][0], angle * n, rtol=0, atol=tol * angle)
    q = s["q"][0] * np.sign(s["q"][0][3])
    np.testing.assert_allclose(q, quat_axis_angle(n, angle), rtol=0, atol=tol * angle)
    np.testing.assert_allclose(s["x"][0], spec.x, rtol=0, atol=0)  # no force: the centre stays
    assert np.abs(s["u"][0]).max() == 0.0


def test_mass_inertia_and_buoyancy():
    """Mass and inertia of a solid disc / ball from density and diameter; gravity with buoyancy on the body and
    the opposite net weight on the fluid."""
    cyl = wr.scene_from_dict({
        "domain": {"dim": 2, "cells": [32, 64], "length": [1.0, 2.0]},
        "effects": {"gravity": [0.0, -2.0]},
        "bodies": [{"kind": "cylinder", "center": [0.5, 1.5], "diameter": 0.25, "motion": "free", "density": 1.5}],
    })  # fmt: skip
    b = cyl.bodies[0]
    m, inertia = body_mass_inertia(b, 2, 1.0)
    assert m == pytest.approx(1.5 * math.pi * 0.125**2, rel=1e-15)
    assert inertia == pytest.approx(0.5 * m * 0.125**2, rel=1e-15)
    counter = fluid_counterweight(cyl)  # -(m - rho V) g / (rho V_box)
    assert counter == pytest.approx([0.0, 0.5 * math.pi * 0.125**2 * 2.0 / 2.0], rel=1e-14)
    sph = Body(kind="sphere", center=[0.0, 0.0, 0.0], diameter=1.0, density=1.041, motion="free")
    m, inertia = body_mass_inertia(sph, 3, 1.0)
    assert body_volume(sph, 3) == pytest.approx(math.pi / 6.0, rel=1e-15)
    assert m == pytest.approx(1.041 * math.pi / 6.0, rel=1e-15) and inertia == pytest.approx(0.1 * m, rel=1e-15)
    neutral = Body(kind="sphere", center=[0.0, 0.0, 0.0], diameter=1.0, motion="free")
    assert body_mass_inertia(neutral, 3, 2.0)[0] == pytest.approx(2.0 * math.pi / 6.0, rel=1e-15)


@pytest.mark.parametrize(
    "body, message",
    [
        ({"kind": "wall", "motion": "free"}, "cannot be free"),
        ({"kind": "cylinder", "center": [0.5, 0.5], "diameter": 0.3, "angular_velocity": [1.0]}, "needs motion"),
        ({"kind": "cylinder", "center": [0.5, 0.5], "diameter": 0.3, "motion": "prescribed",
          "angular_velocity": [1.0, 2.0, 3.0]}, "angular_velocity has 3"),
        ({"kind": "cylinder", "center": [0.5, 0.5], "diameter": 0.3, "density": 0.0}, "density"),
    ],
)  # fmt: skip
def test_motion_fields_are_validated(body, message):
    with pytest.raises(wr.SceneError, match=message):
        wr.scene_from_dict({"domain": {"dim": 2, "cells": [24, 24]}, "bodies": [body]})
    with pytest.raises(wr.SceneError, match="effects.gravity"):
        wr.scene_from_dict({"domain": {"dim": 2, "cells": [24, 24]}, "effects": {"gravity": [0.0, 0.0, -1.0]}})
