"""Swimmer kinematics (warp_rsph/swimmer.py): shape, midline, body frame, outline and its level set."""

import math

import numpy as np
import pytest
import warp as wp
from warp_rsph.kernels.swimmer import polygon_levelset_kernels

import warp_rsph as wr
from warp_rsph.swimmer import (
    BodyFrame,
    MassQuadrature,
    SwimmerShape,
    SwimmerTable,
    outline,
    outline_parameters,
    polygon_signed_distance,
)

SHAPE = SwimmerShape()
TIMES = [0.0, 0.13, 0.5, 0.77]


@pytest.fixture(scope="module")
def frame():
    return BodyFrame(SHAPE)


def test_shape_is_continuous_and_matches_the_paper():
    s = np.array([0.0, 0.04, 0.95, 1.0])
    np.testing.assert_allclose(SHAPE.half_width(s), [0.0, 0.04, 0.01, 0.0], atol=1e-15)
    for x in (0.04, 0.95):  # continuous across the segment ends
        assert SHAPE.half_width(x - 1e-12) == pytest.approx(SHAPE.half_width(x + 1e-12), abs=1e-10)
    assert SHAPE.half_height(0.51) == pytest.approx(0.08, rel=1e-15) and SHAPE.half_height(0.0) == 0.0
    # the mass quadrature integrates the area int 2 w ds and volume int pi w h ds (reference: fine trapezoid)
    sf = np.linspace(0.0, 1.0, 2_000_001)
    area = np.trapezoid(2.0 * SHAPE.half_width(sf), sf)
    vol = np.trapezoid(math.pi * SHAPE.half_width(sf) * SHAPE.half_height(sf), sf)
    assert MassQuadrature(SHAPE, 2).total_mass() == pytest.approx(area, rel=1e-8)
    assert MassQuadrature(SHAPE, 3).total_mass() == pytest.approx(vol, rel=1e-8)


def test_midline_keeps_arc_length_and_eq34():
    """The midline is arc-length parametrised (length L at all times) with the lateral displacement of Eq. 34, and
    r_t is its time derivative: the central difference with delta = 1e-4 differs from it by its truncation error,
    estimated by Richardson from delta and 2 delta ((D(2 delta) - D(delta)) / 3; ~6e-8 here), to 1.5x plus rounding."""
    s = np.linspace(0.0, 1.0, 20001)
    for t in TIMES:
        m = SHAPE.midline(s, t)
        seg = np.linalg.norm(np.diff(m["r"], axis=0), axis=1).sum()
        assert seg == pytest.approx(1.0, abs=2e-9)  # polyline of 2e4 chords: deficit ~ L ds^2 kappa^2 / 24
        y = 0.125 * (s + 0.03125) / 1.03125 * np.sin(2.0 * math.pi * (s - t))
        np.testing.assert_allclose(m["r"][:, 1], y, atol=1e-15)
        fd = [(SHAPE.midline(s, t + d)["r"] - SHAPE.midline(s, t - d)["r"]) / (2.0 * d) for d in (1e-4, 2e-4)]
        truncation = np.abs(fd[1] - fd[0]).max() / 3.0
        assert np.abs(m["r_t"] - fd[0]).max() < 1.5 * truncation + 1e-11


@pytest.mark.parametrize("dim", [2, 3])
def test_body_frame_keeps_centre_and_angular_momentum(frame, dim):
    """In the body frame the centre of mass stays at the origin and the angular momentum is zero, to 1e-10 in
    float64 (relative to M L and to M L times the tail speed), at several phases, in 2D and 3D (elliptic sections),
    while the raw deformation has an angular momentum that would spin the body (|phi_dot| up to 0.86 / T)."""
    bf = frame if dim == 2 else BodyFrame(SHAPE, MassQuadrature(SHAPE, 3))
    q = bf.quad
    speed = 2.0 * math.pi * SHAPE.amplitude  # tail speed scale A omega
    spins = []
    for t in TIMES:
        m, _ = q.masses(t)
        M = m.sum()
        X, V = bf.points(q.s, q.eta, t, phi=bf.angle(t) if t < 0.2 else 0.3)  # any frame angle: a rotation
        com = (m[:, None] * X).sum(0) / M
        ang = (m * (X[:, 0] * V[:, 1] - X[:, 1] * V[:, 0])).sum() / (M * speed)
        assert np.abs(com).max() < 1e-10 and abs(ang) < 1e-10, (t, com, ang)
        spins.append(bf.spin_rate(t))
    assert max(abs(w) for w in spins) > 0.1


def test_body_frame_velocity_is_the_motion_of_the_points(frame):
    """V' = dX'/dt (what the IB needs): the central difference in time of the body-frame positions (frame angle
    phi(t) integrated by Gauss quadrature) with delta = 1e-4 differs from V' by its truncation error, estimated by
    Richardson from delta and 2 delta (~5e-8, about delta^2 (2 pi / T)^3 A / 6), to 1.5x plus rounding; a V'
    without the rate of the centre of mass (the convention that zeroes the momentum instead) is off by 8e-4."""
    q = frame.quad

    def central(t, d):
        xp, _ = frame.points(q.s, q.eta, t + d, frame.angle(t + d))
        xm, _ = frame.points(q.s, q.eta, t - d, frame.angle(t - d))
        return (xp - xm) / (2.0 * d)

    for t in (0.37, 0.81):
        _, v = frame.points(q.s, q.eta, t, frame.angle(t))
        fd1, fd2 = central(t, 1e-4), central(t, 2e-4)
        truncation = np.abs(fd2 - fd1).max() / 3.0
        assert np.abs(fd1 - v).max() < 1.5 * truncation + 1e-11, (np.abs(fd1 - v).max(), truncation)


def test_outline_points_normals_and_areas(frame):
    """Boundary points about h apart on the outline, counter-clockwise, nose, corners and tail tip included, outward
    normals, area elements summing to the polygon's perimeter, enclosed area that of the body to O(h^2)."""
    h = 1.0 / 64.0
    t = 0.3
    o = outline(frame, h, t, frame.angle(t))
    seg = np.linalg.norm(np.roll(o.x, -1, axis=0) - o.x, axis=1)
    assert 0.8 * h < seg.min() and seg.max() < 1.25 * h, (seg.min() / h, seg.max() / h)
    assert np.sum(o.area) == pytest.approx(seg.sum(), rel=1e-14)
    x = o.x
    signed_area = 0.5 * np.sum(x[:, 0] * np.roll(x[:, 1], -1) - np.roll(x[:, 0], -1) * x[:, 1])
    assert signed_area == pytest.approx(frame.quad.total_mass(), rel=2e-3)  # positive: counter-clockwise
    assert {0.0, 0.95, 1.0} <= set(np.round(o.s, 12))
    assert np.all(polygon_signed_distance(x + 1e-4 * o.normal, x) > 0.0)
    assert np.all(polygon_signed_distance(x - 1e-4 * o.normal, x) < 0.0)
    np.testing.assert_allclose(np.linalg.norm(o.normal, axis=1), 1.0, atol=1e-14)


def _circle_curvature(p: np.ndarray) -> np.ndarray:
    a, b, c = p[:-2], p[1:-1], p[2:]
    cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    return 2.0 * cross / (np.linalg.norm(b - a, axis=1) * np.linalg.norm(c - b, axis=1) * np.linalg.norm(a - c, axis=1))


def test_levelset_of_the_outline(frame):
    """The level set (signed distance to the polygon through the boundary points, Warp kernel) is 0 at the boundary
    points and, on the exact outline between them, within the sagitta of each segment, R - sqrt(R^2 - delta^2 / 4)
    with delta the chord and 1 / R the largest curvature of the outline over the segment (three-point circles on
    65 samples; bound x 1.01 for that estimate). The bound is tight (largest ratio 0.9997 measured). Negative inside
    (on the midline), positive outside; the kernel agrees with the numpy reference."""
    h = 1.0 / 64.0
    t = 0.3
    phi_t = frame.angle(t)
    s, eta = outline_parameters(SHAPE, h)
    o = outline(frame, h, t, phi_t, (s, eta))
    k = polygon_levelset_kernels(wp.float64)
    verts = wp.array(o.x, dtype=wp.vec2d, device="cpu")

    def phi_of(points):
        out = wp.zeros(len(points), dtype=wp.float64, device="cpu")
        wp.launch(k.polygon_distance_at, dim=len(points), inputs=[wp.array(points, dtype=wp.vec2d, device="cpu"),
                                                                   verts, out], device="cpu")  # fmt: skip
        return out.numpy()

    assert np.abs(phi_of(o.x)).max() < 1e-15
    samples, bounds = [], []
    n = len(s)
    for i in range(n):
        j = (i + 1) % n
        side = np.sign(eta[i] + eta[j])
        ss = np.linspace(s[i], s[j], 65)
        p, _ = frame.points(ss, side * SHAPE.half_width(ss), t, phi_t)
        radius = 1.0 / _circle_curvature(p).max()
        chord = np.linalg.norm(p[-1] - p[0])
        bounds.append(np.full(63, 1.01 * (radius - math.sqrt(max(radius * radius - 0.25 * chord * chord, 0.0)))))
        samples.append(p[1:-1])
    samples, bounds = np.concatenate(samples), np.concatenate(bounds)
    phi = phi_of(samples)
    ratio = np.abs(phi) / bounds
    assert ratio.max() <= 1.0 and ratio.max() > 0.9, ratio.max()
    np.testing.assert_allclose(phi, polygon_signed_distance(samples, o.x), atol=1e-15)
    mid, _ = frame.points(np.linspace(0.02, 0.98, 49), np.zeros(49), t, phi_t)
    assert np.all(phi_of(mid) < 0.0)
    outside = mid + np.array([0.0, 0.2])
    np.testing.assert_allclose(phi_of(outside), polygon_signed_distance(outside, o.x), atol=1e-15)
    assert np.all(phi_of(outside) > 0.0)


def test_swimmer_scenes_load():
    """The paper's setups load (the coupled runs are in test_swimmer_coupled.py)."""
    two, three = wr.load_scene("swimmer-2d"), wr.load_scene("swimmer-3d")
    assert two.domain.lengths == (4.0, 2.0) and two.time.integrator == "rk4" and two.fluid.mach == 0.1
    assert two.fluid.kinematic_viscosity == pytest.approx(1.4e-4, rel=1e-12)
    assert three.domain.lengths == (3.0, 2.0, 2.0) and three.fluid.kinematic_viscosity == pytest.approx(1.4e-4)
    assert two.bodies[0].kind == "swimmer" and two.bodies[0].density == two.fluid.density
    assert two.effects.moving_frame and three.effects.moving_frame


def test_retracted_outline_lies_the_retraction_inside():
    """numerics.ib_retraction on the 2D swimmer (retract_points): every boundary point of the table moves r into the
    body, on the body's own outline at each sample time: its signed distance to the unretracted outline polygon is
    -r to 0.1% for most points and to 5% wherever the body is thicker than 2 r (the nose, of radius a few h, where a
    vertex's normal is the mean of its two segments'), and no point leaves the body; without it the table is
    unchanged bit for bit."""
    h, r = 1.0 / 64.0, 0.25 / 64.0
    plain = SwimmerTable(SHAPE, 2, h)
    same = SwimmerTable(SHAPE, 2, h, retraction=0.0)
    assert np.array_equal(plain.x, same.x) and np.array_equal(plain.area, same.area)
    moved = SwimmerTable(SHAPE, 2, h, retraction=r)
    n = plain.point_count
    assert moved.point_count == n
    thick = SHAPE.half_width(plain.s[:n]) > 2.0 * r
    for k in (0, 37, 90):  # sample times over the period: the points follow the deforming body
        d = polygon_signed_distance(moved.x[k, :n, :2], plain.x[k, :n, :2])
        assert np.all(d < 0.0)
        np.testing.assert_allclose(d[thick], -r, rtol=0.05)
        assert np.mean(np.abs(d[thick] / -r - 1.0) < 1e-3) > 0.9
    assert thick.sum() > 0.9 * n
    # the forcing's surface elements: the retracted outline's, shorter than the surface's by about 2 pi r
    assert 0.0 < plain.area.sum() - moved.area.sum() < 2.0 * math.pi * r * 1.5


def test_retracted_surface_moves_each_point_within_its_section():
    """The 3D swimmer's points with the retraction: each moves r along its elliptic section's inward normal (exactly r
    where the section's half axes exceed r), stays inside the section, keeps its station s; the surface elements
    shrink with the section's perimeter."""
    h, r = 1.0 / 24.0, 0.1 / 24.0
    plain, moved = SwimmerTable(SHAPE, 3, h), SwimmerTable(SHAPE, 3, h, retraction=r)
    n = plain.point_count
    s0, e0, z0 = plain.s[:n], plain.eta[:n], plain.zeta[:n]
    e1, z1 = moved.eta[:n], moved.zeta[:n]
    assert np.array_equal(moved.s[:n], s0)
    w, hh = SHAPE.half_width(s0), SHAPE.half_height(s0)
    ok = (w > 2.0 * r) & (hh > 2.0 * r)
    assert ok.sum() > 0.8 * n
    np.testing.assert_allclose(np.hypot(e1 - e0, z1 - z0)[ok], r, rtol=1e-12)
    inside = (e1[ok] / w[ok]) ** 2 + (z1[ok] / hh[ok]) ** 2
    assert np.all(inside < 1.0)
    assert np.all(moved.area <= plain.area) and moved.area.sum() < plain.area.sum()
