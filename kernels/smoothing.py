"""Smoothing and interpolation functions of rSPH (Hieber & Koumoutsakos 2008, Sec. 3).

Every function here is a ``@wp.func`` of a scaled distance ``s = |x| / eps`` (or ``|x| / h``)
and is generated once per scalar type (float32 / float64) by :func:`smoothing_funcs`.

* ``quartic``       the M5 quartic B-spline of the paper (Eq. 14), support s < 5/2;
* ``quartic_ds``    its derivative d f / d s;
* ``m4p``           the M4' remeshing kernel (Eq. 16), support s < 2, interpolating
                    (M4'(0) = 1, M4'(1) = M4'(2) = 0) and exact for quadratics;
* ``m4p_offset``    M4' evaluated for a node ``o`` lattice steps from a particle's home node and a
                    displacement ``delta`` (in units of h), written so that small weights near the
                    knots keep full relative precision in float32;
* ``m4p_defect0``   M4'(delta) - 1 for the home node, to full relative precision;
* ``lambda42``, ``lambda42_offset``, ``lambda42_defect0``  the same three for Lambda_{4,2} (Cottet, Etancelin,
                    Perret & Weynans 2014, ESAIM: M2AN 48): C2, support s < 3, interpolating, conserving the
                    moments of order 0 to 4 (``numerics.remesh = "lambda42"``);
* ``eta_profile``   the PSE kernel profile 1 / (s^10 + 1) (Eq. 29-30).

Radial normalisation constants (so that the kernel integrates to one in d dimensions) and the PSE
constants (second moment 2) are computed on the host by exact polynomial integration.
"""

import math
from functools import cache

import numpy as np
import warp as wp
from numpy.polynomial import Polynomial as P

from .arguments import named

QUARTIC_SUPPORT = 2.5
"""Support radius of the quartic spline, in units of eps."""

M4P_SUPPORT = 2.0
"""Support radius of M4', in units of h."""

LAMBDA42_SUPPORT = 3.0
"""Support radius of Lambda_{4,2}, in units of h."""


def quartic_pieces() -> list[tuple[float, float, P]]:
    """The quartic spline f(s) as (s_lo, s_hi, polynomial) pieces (paper Eq. 14)."""
    return [
        (0.0, 0.5, P([115.0 / 192.0, 0.0, -5.0 / 8.0, 0.0, 1.0 / 4.0])),
        (0.5, 1.5, P([55.0 / 96.0, 5.0 / 24.0, -5.0 / 4.0, 5.0 / 6.0, -1.0 / 6.0])),
        (1.5, 2.5, P([2.5, -1.0]) ** 4 / 24.0),
    ]


def quartic_radial_norm(dim: int) -> float:
    """sigma_d with sigma_d * int_{R^d} f(|x|) dx = 1: the radial normalisation of the quartic spline."""
    if dim == 1:
        return 1.0 / (2.0 * sum((p.integ()(b) - p.integ()(a)) for a, b, p in quartic_pieces()))
    surface = {2: 2.0 * math.pi, 3: 4.0 * math.pi}[dim]
    radial = P([0.0] * (dim - 1) + [1.0])  # s^(d-1)
    integral = sum(((p * radial).integ()(b) - (p * radial).integ()(a)) for a, b, p in quartic_pieces())
    return 1.0 / (surface * integral)


def pse_norm(dim: int) -> float:
    """C_d with int x_1^2 C_d / (|x|^10 + 1) dx = 2 over R^d (paper Eq. 29-30).

    Uses int_0^inf r^(a-1) / (1 + r^b) dr = (pi / b) / sin(pi a / b).
    3D: 15 / pi^2 (the extracted text's "15 / (eps^3 pi)" lost a factor of pi); 2D: 20 sin(2 pi/5) / pi^2.
    """
    b = 10.0
    if dim == 2:
        radial = (math.pi / b) / math.sin(math.pi * 4.0 / b)  # int r^3 / (1 + r^10)
        return 2.0 / (0.5 * 2.0 * math.pi * radial)
    if dim == 3:
        radial = (math.pi / b) / math.sin(math.pi * 5.0 / b)  # int r^4 / (1 + r^10)
        return 2.0 / ((1.0 / 3.0) * 4.0 * math.pi * radial)
    raise ValueError(f"dim must be 2 or 3, got {dim}")


def quartic_numpy(s: np.ndarray) -> np.ndarray:
    """Host reference of the quartic spline, for tests and tables."""
    s = np.abs(np.asarray(s, dtype=np.float64))
    out = np.zeros_like(s)
    for a, b, p in quartic_pieces():
        sel = (s >= a) & (s < b)
        out[sel] = p(s[sel])
    return out


def m4p_numpy(s: np.ndarray) -> np.ndarray:
    """Host reference of M4' (paper Eq. 16)."""
    s = np.abs(np.asarray(s, dtype=np.float64))
    return np.where(s < 1.0, 1.0 - 2.5 * s**2 + 1.5 * s**3, np.where(s < 2.0, 0.5 * (1.0 - s) * (2.0 - s) ** 2, 0.0))


def lambda42_numpy(s: np.ndarray) -> np.ndarray:
    """Host reference of Lambda_{4,2} (Cottet, Etancelin, Perret & Weynans 2014): piecewise quintic, C2, support 3."""
    x = np.abs(np.asarray(s, dtype=np.float64))
    inner = -(x - 1.0) * (25.0 * x**4 - 38.0 * x**3 - 3.0 * x**2 + 12.0 * x + 12.0) / 12.0
    middle = (x - 1.0) * (x - 2.0) * (25.0 * x**3 - 114.0 * x**2 + 153.0 * x - 48.0) / 24.0
    outer = -(x - 2.0) * (x - 3.0) ** 3 * (5.0 * x - 8.0) / 24.0
    return np.where(x < 1.0, inner, np.where(x < 2.0, middle, np.where(x < 3.0, outer, 0.0)))


def peskin4_numpy(s: np.ndarray) -> np.ndarray:
    """Host reference of Peskin's four-point regularised delta function (Peskin 2002, Acta Numerica, Eq. 6.27)."""
    s = np.abs(np.asarray(s, dtype=np.float64))
    inner = (3.0 - 2.0 * s + np.sqrt(np.clip(1.0 + 4.0 * s - 4.0 * s**2, 0.0, None))) / 8.0
    outer = (5.0 - 2.0 * s - np.sqrt(np.clip(-7.0 + 12.0 * s - 4.0 * s**2, 0.0, None))) / 8.0
    return np.where(s < 1.0, inner, np.where(s < 2.0, outer, 0.0))


IB_DELTA_NUMPY = {"m4p": m4p_numpy, "peskin4": peskin4_numpy}


@cache
def smoothing_funcs(dtype):
    """The ``@wp.func`` smoothing functions for one scalar type (cached).

    Rational constants are written ``(dtype(a) / dtype(b))``: inside a Warp function ``dtype(a / b)``
    evaluates ``a / b`` on float32 literals, which would cost float64 kernels ~1e-8 of accuracy.
    """

    @wp.func
    def quartic(s: dtype) -> dtype:
        s = wp.abs(s)
        s2 = s * s
        if s < dtype(0.5):
            return s2 * s2 * dtype(0.25) - s2 * dtype(0.625) + (dtype(115.0) / dtype(192.0))
        elif s < dtype(1.5):
            return (
                -s2 * s2 / dtype(6.0)
                + (dtype(5.0) / dtype(6.0)) * s2 * s
                - dtype(1.25) * s2
                + (dtype(5.0) / dtype(24.0)) * s
                + (dtype(55.0) / dtype(96.0))
            )
        elif s < dtype(2.5):
            t = dtype(2.5) - s
            return t * t * t * t / dtype(24.0)
        return dtype(0.0)

    @wp.func
    def quartic_ds(s: dtype) -> dtype:
        """d f / d s for s >= 0."""
        s2 = s * s
        if s < dtype(0.5):
            return s2 * s - dtype(1.25) * s
        elif s < dtype(1.5):
            return -(dtype(2.0) / dtype(3.0)) * s2 * s + dtype(2.5) * s2 - dtype(2.5) * s + (dtype(5.0) / dtype(24.0))
        elif s < dtype(2.5):
            t = dtype(2.5) - s
            return -t * t * t / dtype(6.0)
        return dtype(0.0)

    @wp.func
    def m4p(s: dtype) -> dtype:
        s = wp.abs(s)
        if s < dtype(1.0):
            return dtype(1.0) - dtype(2.5) * s * s + dtype(1.5) * s * s * s
        elif s < dtype(2.0):
            t = dtype(2.0) - s
            return dtype(0.5) * (dtype(1.0) - s) * t * t
        return dtype(0.0)

    @wp.func
    def peskin4(s: dtype) -> dtype:
        """Peskin's four-point delta: positive, support 2, sum_j phi(s - j) = 1 and sum_j (s - j) phi(s - j) = 0
        (linear fields interpolate exactly) and sum_j phi(s - j)^2 = 3/8 for every s."""
        s = wp.abs(s)
        if s < dtype(1.0):
            return (dtype(3.0) - dtype(2.0) * s + wp.sqrt(wp.max(dtype(1.0) + dtype(4.0) * s - dtype(4.0) * s * s,
                                                                  dtype(0.0)))) / dtype(8.0)  # fmt: skip
        elif s < dtype(2.0):
            return (dtype(5.0) - dtype(2.0) * s - wp.sqrt(wp.max(dtype(-7.0) + dtype(12.0) * s - dtype(4.0) * s * s,
                                                                  dtype(0.0)))) / dtype(8.0)  # fmt: skip
        return dtype(0.0)

    @wp.func
    def m4p_offset(o: int, delta: dtype) -> dtype:
        """M4'(|o - delta|) for a node o steps from the home node of a particle displaced by delta.

        The distances to the knots (1 - |a|, 2 - |a|) are formed from delta directly, so that a weight
        near a knot (small when the particle sits near a lattice node) keeps its relative precision.
        """
        if o == 0:
            return m4p(delta)
        sg = dtype(1.0)
        if o < 0:
            sg = dtype(-1.0)
        ao = wp.abs(o)
        r1 = dtype(0.0)
        r2 = dtype(0.0)
        if dtype(ao) - sg * delta >= dtype(0.0):
            r1 = dtype(1 - ao) + sg * delta
            r2 = dtype(2 - ao) + sg * delta
        else:
            r1 = dtype(1 + ao) - sg * delta
            r2 = dtype(2 + ao) - sg * delta
        if r1 > dtype(0.0):
            return r1 * (dtype(0.5) + r1 * (dtype(2.0) - dtype(1.5) * r1))
        elif r2 > dtype(0.0):
            return dtype(0.5) * r1 * r2 * r2
        return dtype(0.0)

    @wp.func
    def m4p_defect0(delta: dtype) -> dtype:
        """M4'(delta) - 1, exact in relative terms for small delta."""
        a = wp.abs(delta)
        if a < dtype(1.0):
            return a * a * (dtype(1.5) * a - dtype(2.5))
        return m4p(a) - dtype(1.0)

    @wp.func
    def lambda42_pieces(x: dtype, t1: dtype, t2: dtype, t3: dtype) -> dtype:
        """Lambda_{4,2}(x) for x >= 0 from x and its distances to the knots t_k = x - k (formed by the caller
        without cancellation, so that a weight near a knot keeps its relative precision)."""
        if x < dtype(1.0):
            return -t1 * ((((dtype(25.0) * x - dtype(38.0)) * x - dtype(3.0)) * x + dtype(12.0)) * x
                          + dtype(12.0)) / dtype(12.0)  # fmt: skip
        elif x < dtype(2.0):
            return t1 * t2 * (((dtype(25.0) * x - dtype(114.0)) * x + dtype(153.0)) * x - dtype(48.0)) / dtype(24.0)
        elif x < dtype(3.0):
            return -t2 * t3 * t3 * t3 * (dtype(5.0) * x - dtype(8.0)) / dtype(24.0)
        return dtype(0.0)

    @wp.func
    def lambda42(s: dtype) -> dtype:
        x = wp.abs(s)
        return lambda42_pieces(x, x - dtype(1.0), x - dtype(2.0), x - dtype(3.0))

    @wp.func
    def lambda42_offset(o: int, delta: dtype) -> dtype:
        """Lambda_{4,2}(|o - delta|) for a node o steps from the home node of a particle displaced by delta, the
        distances to the knots formed from delta directly (as m4p_offset)."""
        if o == 0:
            return lambda42(delta)
        sg = dtype(1.0)
        if o < 0:
            sg = dtype(-1.0)
        ao = wp.abs(o)
        if dtype(ao) - sg * delta >= dtype(0.0):  # x = ao - sg delta
            return lambda42_pieces(dtype(ao) - sg * delta, dtype(ao - 1) - sg * delta, dtype(ao - 2) - sg * delta,
                                   dtype(ao - 3) - sg * delta)  # fmt: skip
        return lambda42_pieces(sg * delta - dtype(ao), sg * delta - dtype(ao + 1), sg * delta - dtype(ao + 2),
                               sg * delta - dtype(ao + 3))  # fmt: skip

    @wp.func
    def lambda42_defect0(delta: dtype) -> dtype:
        """Lambda_{4,2}(delta) - 1 = -(x^2 / 12)(25 x^3 - 63 x^2 + 35 x + 15) for x = |delta| < 1, exact in relative
        terms for small delta."""
        x = wp.abs(delta)
        if x < dtype(1.0):
            return -x * x * (((dtype(25.0) * x - dtype(63.0)) * x + dtype(35.0)) * x + dtype(15.0)) / dtype(12.0)
        return lambda42(x) - dtype(1.0)

    @wp.func
    def eta_profile(s: dtype) -> dtype:
        s2 = s * s
        s4 = s2 * s2
        return dtype(1.0) / (s4 * s4 * s2 + dtype(1.0))

    return named(quartic, quartic_ds, m4p, peskin4, m4p_offset, m4p_defect0, lambda42, lambda42_offset,
                 lambda42_defect0, eta_profile)


@cache
def profile_kernel(dtype):
    """A kernel that evaluates every profile on an array of s (for tests and plots)."""
    f = smoothing_funcs(dtype)

    @wp.kernel(module="unique", enable_backward=False)
    def eval_profiles(s: wp.array(dtype=dtype), out: wp.array2d(dtype=dtype)):
        i = wp.tid()
        out[i, 0] = f.quartic(s[i])
        out[i, 1] = f.quartic_ds(wp.abs(s[i]))
        out[i, 2] = f.m4p(s[i])
        out[i, 3] = f.eta_profile(s[i])

    return eval_profiles


@cache
def offset_kernel(dtype, kernel: str = "m4p"):
    """A kernel that evaluates ``kernel``'s offset weight and home-node defect (``m4p_offset`` and ``m4p_defect0``,
    or ``lambda42_offset`` and ``lambda42_defect0``) for the precision tests."""
    if kernel not in ("m4p", "lambda42"):
        raise ValueError(f"kernel must be 'm4p' or 'lambda42', got {kernel!r}")
    f = smoothing_funcs(dtype)
    weight, defect = (f.m4p_offset, f.m4p_defect0) if kernel == "m4p" else (f.lambda42_offset, f.lambda42_defect0)

    @wp.kernel(module="unique", enable_backward=False)
    def eval_offset(o: wp.array(dtype=int), delta: wp.array(dtype=dtype), out: wp.array2d(dtype=dtype)):
        i = wp.tid()
        out[i, 0] = weight(o[i], delta[i])
        out[i, 1] = defect(delta[i])

    return eval_offset
