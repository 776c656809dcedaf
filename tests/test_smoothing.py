"""Smoothing and interpolation kernels (kernels/smoothing.py): moments, references and precision.

Every check evaluates the profiles through Warp (``profile_kernel``, ``offset_kernel``) and
integrates or sums them on the host; the expected values are derived here independently of the
module (exact rational integration of the paper's Eq. 14, the M4' moment conditions, Eq. 29-30).
"""

import math
from fractions import Fraction

import numpy as np
import pytest
import warp as wp
from warp_rsph.kernels.smoothing import (
    m4p_numpy,
    offset_kernel,
    profile_kernel,
    pse_norm,
    quartic_numpy,
    quartic_radial_norm,
)

NP = {wp.float32: np.float32, wp.float64: np.float64}


def eval_profiles(s, device, dtype=wp.float64) -> np.ndarray:
    """Columns: quartic(s), quartic_ds(|s|), m4p(s), eta_profile(s), evaluated by Warp."""
    s = np.ascontiguousarray(np.ravel(s), dtype=NP[dtype])
    out = wp.zeros((len(s), 4), dtype=dtype, device=device)
    wp.launch(profile_kernel(dtype), dim=len(s), inputs=[wp.array(s, dtype=dtype, device=device)], outputs=[out],
              device=device)  # fmt: skip
    return out.numpy().astype(np.float64)


def eval_m4p_offset(o, delta, device, dtype=wp.float64) -> np.ndarray:
    """Columns: m4p_offset(o, delta), m4p_defect0(delta), evaluated by Warp."""
    o = np.ascontiguousarray(np.ravel(o), dtype=np.int32)
    delta = np.ascontiguousarray(np.ravel(delta), dtype=NP[dtype])
    out = wp.zeros((len(o), 2), dtype=dtype, device=device)
    wp.launch(offset_kernel(dtype), dim=len(o),
              inputs=[wp.array(o, dtype=int, device=device), wp.array(delta, dtype=dtype, device=device)],
              outputs=[out], device=device)  # fmt: skip
    return out.numpy().astype(np.float64)


# --- an independent, exact description of the quartic spline (paper Eq. 14) ---------------------------------
_QUARTIC = [  # (lo, hi, coefficients of s^0..s^4), written from the paper, not from the module
    (Fraction(0), Fraction(1, 2), [Fraction(115, 192), 0, Fraction(-5, 8), 0, Fraction(1, 4)]),
    (Fraction(1, 2), Fraction(3, 2),
     [Fraction(55, 96), Fraction(5, 24), Fraction(-5, 4), Fraction(5, 6), Fraction(-1, 6)]),
    # (5/2 - s)^4 / 24 expanded
    (Fraction(3, 2), Fraction(5, 2), [Fraction(math.comb(4, j)) * Fraction(5, 2) ** (4 - j) * (-1) ** j / 24
                                      for j in range(5)]),
]  # fmt: skip


def radial_integral(k: int) -> Fraction:
    """int_0^{5/2} s^k f(s) ds, exactly."""
    return sum(
        c * (b ** (n + k + 1) - a ** (n + k + 1)) / (n + k + 1) for a, b, cs in _QUARTIC for n, c in enumerate(cs)
    )


def isotropic_second_moment(dim: int) -> Fraction:
    """int x_1^2 W(x) dx for W = sigma_d f(|x|): (1/d) I_{d+1} / I_{d-1} (the surface constant cancels)."""
    return Fraction(1, dim) * radial_integral(dim + 1) / radial_integral(dim - 1)


def test_exact_quartic_reference_is_the_m5_b_spline():
    # the M5 B-spline integrates to 1 and has variance 5/12 (five convolved unit boxes, 1/12 each)
    assert 2 * radial_integral(0) == 1
    assert isotropic_second_moment(1) == Fraction(5, 12)


@pytest.mark.parametrize("dtype", [wp.float64, wp.float32])
def test_profiles_match_numpy_references(device, dtype):
    rng = np.random.default_rng(1)
    knots = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
    s = np.concatenate([np.linspace(-3.0, 3.0, 6001), rng.uniform(-3.0, 3.0, 4000), knots, -knots,
                        knots + 1e-9, knots - 1e-9])  # fmt: skip
    s = s.astype(NP[dtype]).astype(np.float64)  # the values Warp actually sees
    out = eval_profiles(s, device, dtype)
    a = np.abs(s)
    ds = np.zeros_like(a)
    for lo, hi, cs in _QUARTIC:
        sel = (a >= float(lo)) & (a < float(hi))
        ds[sel] = sum(n * float(c) * a[sel] ** (n - 1) for n, c in enumerate(cs) if n > 0)
    # float64: rounding of a degree-4 polynomial of values <= 1; float32: ~10 ulp of float32
    tol = 4e-15 if dtype == wp.float64 else 2e-6
    np.testing.assert_allclose(out[:, 0], quartic_numpy(s), rtol=0, atol=tol)
    np.testing.assert_allclose(out[:, 1], ds, rtol=0, atol=tol)
    np.testing.assert_allclose(out[:, 2], m4p_numpy(s), rtol=0, atol=tol)
    np.testing.assert_allclose(out[:, 3], 1.0 / (a**10 + 1.0), rtol=tol, atol=0)


def test_quartic_derivative_is_consistent_with_the_profile(device):
    s = np.linspace(0.01, 2.6, 2000)
    step = 1e-5
    f = eval_profiles(np.concatenate([s + step, s - step]), device)[:, 0]
    fd = (f[: len(s)] - f[len(s) :]) / (2.0 * step)
    ds = eval_profiles(s, device)[:, 1]
    np.testing.assert_allclose(ds, fd, rtol=0, atol=1e-9)


@pytest.mark.parametrize("dim, cells", [(2, 400), (3, 100)])
def test_quartic_radial_moments(device, dim, cells):
    """sigma_d f(|x|): zeroth moment 1, first moments 0, isotropic second moment (1/d) I_{d+1}/I_{d-1}.

    Midpoint quadrature on a Cartesian grid over [-5/2, 5/2]^d, shifted off the origin so that the odd
    moments are not zero by the grid's symmetry alone. The kernel is C^3, so the rule converges fast
    (~1e-11 at these grids); a float32-rounded coefficient would show as ~1e-8.
    """
    dx = 5.0 / cells
    shift = np.array([0.37, -0.21, 0.13][:dim]) * dx
    axes = [-2.5 - dx + dx * (np.arange(cells + 2) + 0.5) + shift[a] for a in range(dim)]
    x = np.meshgrid(*axes, indexing="ij")
    r = np.sqrt(sum(c * c for c in x))
    w = eval_profiles(r, device)[:, 0].reshape(r.shape) * quartic_radial_norm(dim)
    dv = dx**dim
    m2_exact = float(isotropic_second_moment(dim))
    assert w.sum() * dv == pytest.approx(1.0, abs=1e-9)
    for a in range(dim):
        assert (w * x[a]).sum() * dv == pytest.approx(0.0, abs=1e-9)
        assert (w * x[a] ** 2).sum() * dv == pytest.approx(m2_exact, rel=1e-9)
        for b in range(a):
            assert (w * x[a] * x[b]).sum() * dv == pytest.approx(0.0, abs=1e-9)
    # the stated values: 2D 9759/24416 = 0.399697, 3D 23/60 = 0.383333
    assert isotropic_second_moment(dim) == {2: Fraction(9759, 24416), 3: Fraction(23, 60)}[dim]


def test_pse_norm_closed_forms():
    # paper-notes: the 3D constant is 15/pi^2; 2D by the same derivation 20 sin(2 pi/5) / pi^2
    assert pse_norm(3) == pytest.approx(15.0 / math.pi**2, rel=1e-14)
    assert pse_norm(2) == pytest.approx(20.0 * math.sin(2.0 * math.pi / 5.0) / math.pi**2, rel=1e-14)


@pytest.mark.parametrize("dim", [2, 3])
def test_pse_second_moment_radial(device, dim):
    """int x_1^2 C_d / (|x|^10 + 1) dx = 2 over R^d: (S_d / d) int_0^R r^(d+1) eta dr + the r^-10 tail."""
    radius, count = 40.0, 400_000
    dr = radius / count
    r = dr * (np.arange(count) + 0.5)
    eta = eval_profiles(r, device)[:, 3]
    surface = {2: 2.0 * math.pi, 3: 4.0 * math.pi}[dim]
    tail = radius ** (dim - 8) / (8 - dim)  # int_R^inf r^(d+1) r^-10 dr (next term ~R^(d-18))
    m2 = pse_norm(dim) * surface / dim * ((r ** (dim + 1) * eta).sum() * dr + tail)
    assert m2 == pytest.approx(2.0, rel=1e-10)


def test_pse_second_moment_cartesian_2d(device):
    """The same on a Cartesian grid over [-40, 40]^2 (the outside of the square adds < 1e-9)."""
    half, dx = 40.0, 0.08
    ax = -half + dx * (np.arange(int(round(2 * half / dx))) + 0.5)
    x, y = np.meshgrid(ax, ax, indexing="ij")
    eta = eval_profiles(np.sqrt(x * x + y * y), device)[:, 3].reshape(x.shape) * pse_norm(2)
    assert (eta * x * x).sum() * dx * dx == pytest.approx(2.0, rel=1e-9)
    assert (eta * y * y).sum() * dx * dx == pytest.approx(2.0, rel=1e-9)
    assert (eta * x * y).sum() * dx * dx == pytest.approx(0.0, abs=1e-12)


def m4p_node_weights(delta: np.ndarray, device, dtype=wp.float64):
    """Nodes o = -3..4 (every node the support of a particle with |delta| <= 1.5 can reach) and weights."""
    o = np.arange(-3, 5)
    oo, dd = np.meshgrid(o, delta, indexing="ij")
    w = eval_m4p_offset(oo, dd, device, dtype)[:, 0].reshape(oo.shape)
    return o, w


def test_m4p_offset_equals_m4p_of_distance(device):
    rng = np.random.default_rng(2)
    delta = np.concatenate([rng.uniform(-1.5, 1.5, 3000), [-1.0, -0.5, 0.0, 0.5, 1.0, 1e-12, -1e-12, 1.5, -1.5]])
    o, w = m4p_node_weights(delta, device)
    ref = m4p_numpy(o[:, None] - delta[None, :])
    np.testing.assert_allclose(w, ref, rtol=0, atol=2e-16 * 4)  # a few ulp of 1
    defect = eval_m4p_offset(np.zeros(len(delta)), delta, device)[:, 1]
    np.testing.assert_allclose(defect, m4p_numpy(delta) - 1.0, rtol=0, atol=8e-16)


def test_m4p_1d_moments(device):
    """sum_j W_j (j - delta)^k = [k == 0] for k = 0, 1, 2 and any delta; the third moment does not vanish."""
    rng = np.random.default_rng(3)
    delta = rng.uniform(-1.5, 1.5, 2000)
    o, w = m4p_node_weights(delta, device)
    r = o[:, None] - delta[None, :]
    np.testing.assert_allclose((w).sum(axis=0), 1.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose((w * r).sum(axis=0), 0.0, rtol=0, atol=2e-15)
    np.testing.assert_allclose((w * r * r).sum(axis=0), 0.0, rtol=0, atol=4e-15)
    # M4' is third order: the moment of order 3 is O(1) in general (its order is exactly 3)
    assert np.abs((w * r**3).sum(axis=0)).max() > 1e-2


@pytest.mark.parametrize("dim", [2, 3])
def test_m4p_tensor_product_moments(device, dim):
    """Tensor-product M4' on the 8^d nodes around a displaced particle: sum 1, moments of total order 1, 2 zero."""
    rng = np.random.default_rng(4 + dim)
    count = 200
    delta = rng.uniform(-1.5, 1.5, (count, dim))
    nodes = np.stack(np.meshgrid(*[np.arange(-3, 5)] * dim, indexing="ij"), axis=-1).reshape(-1, dim)
    oo = np.broadcast_to(nodes[None, :, :], (count, len(nodes), dim))
    dd = np.broadcast_to(delta[:, None, :], oo.shape)
    w = eval_m4p_offset(oo, dd, device)[:, 0].reshape(oo.shape).prod(axis=-1)  # [particle, node]
    r = oo - dd
    np.testing.assert_allclose(w.sum(axis=1), 1.0, rtol=0, atol=2e-15)
    for a in range(dim):
        np.testing.assert_allclose((w * r[..., a]).sum(axis=1), 0.0, rtol=0, atol=4e-15)
        for b in range(a + 1):
            np.testing.assert_allclose((w * r[..., a] * r[..., b]).sum(axis=1), 0.0, rtol=0, atol=8e-15)
    assert np.abs((w * r[..., 0] ** 3).sum(axis=1)).max() > 1e-2


def test_m4p_offset_float32_keeps_relative_precision_near_knots(device):
    """Particles ~1e-4 h from a node: float32 weights (small near the knots) within 1e-5 relative of float64."""
    mags = np.array([1e-4, 3e-4, 7e-5, 2.5e-4, 1.3e-4])
    delta32 = np.concatenate([mags, -mags]).astype(np.float32)
    delta = delta32.astype(np.float64)  # the same inputs in both precisions
    o = np.array([-2, -1, 0, 1, 2])
    oo, dd = np.meshgrid(o, delta, indexing="ij")
    w64 = eval_m4p_offset(oo, dd, device, wp.float64)
    w32 = eval_m4p_offset(oo, dd, device, wp.float32)
    inside = w64 != 0.0  # nodes beyond the support (|o - delta| >= 2) weigh exactly 0 in both precisions
    assert np.all(w32[~inside] == 0.0) and inside[:, 0].sum() == 4 * len(delta) and np.all(inside[:, 1])
    rel = np.abs(w32 - w64)[inside] / np.abs(w64[inside])
    assert rel.max() < 1e-5, f"float32 relative error {rel.max():.2e}"
    # the test is sensitive: M4' of the float32-rounded distance |o - delta| loses that precision
    near = inside[:, 0] & (oo.ravel() != 0)
    naive32 = eval_profiles((oo - dd).astype(np.float32), device, wp.float32)[:, 2]
    assert (np.abs(naive32 - w64[:, 0])[near] / np.abs(w64[near, 0])).max() > 1e-4
