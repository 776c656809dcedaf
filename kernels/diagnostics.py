"""Device-side reductions for conservation monitors (no host synchronisation until read).

Totals are accumulated in float64 whatever the state's precision. Layout of the output vector:

    0 sum_p (rho_p - rho0) v_p / h^d      (mass perturbation, in units of rho0-free lattice mass)
    1..3 sum_p m_p u_p / h^d              (momentum, padded with 0 in 2D)
    4 sum_p m_p |u_p|^2 / (2 h^d)         (kinetic energy)
    5 max_p |u_p|^2
    6 number of non-finite values in (d, u, drho0, eps_v)
    7 sum_p (v_p / h^d) rho0 ((1 + x) ln(1 + x) - x), x = (rho_p - rho0) / rho0: times c0^2 h^d, the acoustic
      (isothermal compression) energy c0^2 int (rho ln(rho/rho0) - rho + rho0) dV, exact in x
"""

from functools import cache

import warp as wp

from .arguments import pass_structs

TOTALS_SIZE = 8


@wp.func
def acoustic_energy_density(x: wp.float64) -> wp.float64:
    """(1 + x) ln(1 + x) - x for the density ratio rho / rho0 = 1 + x: the internal energy rho e(rho) / (rho0 c0^2) of
    the isothermal fluid p = c0^2 (rho - rho0), e' = p / rho^2.

    For |x| < 0.1 its series x^2 sum_k (-1)^k x^k / ((k + 1)(k + 2)), k = 0..14, in Horner form (remainder below
    1e-17 of the value): the closed form cancels there (relative error eps / x^2, 2e-10 at x = 1e-3), which made
    totals of states equal to rounding differ by 1e-12. Measured against 50-digit arithmetic: 2.5e-16 relative
    for |x| < 0.1, 3e-15 above. The series to x^3 alone, used before, is short by about
    x^4/12 (0.7% of the energy at x = 0.2)."""
    if wp.abs(x) < wp.float64(0.1):
        s = wp.float64(0.0)
        for i in range(15):
            k = 14 - i
            c = wp.float64(1.0) / wp.float64((k + 1) * (k + 2))
            if k % 2 == 1:
                c = -c
            s = s * x + c
        return x * x * s
    y = wp.float64(1.0) + x  # y - 1 is exact: the value of the rounded density ratio, consistently
    if y <= wp.float64(0.0):  # no density left: the limit 1 at y = 0, continued finite (the guard reads it)
        return -x
    return y * wp.log(y) - (y - wp.float64(1.0))


@cache
def totals_kernel(dim: int, dtype):
    Particles = pass_structs(dim, dtype).Particles

    @wp.kernel(module="unique", enable_backward=False)
    def reduce_totals(rho0: dtype, parts: Particles, totals: wp.array(dtype=wp.float64)):
        p = wp.tid()
        up = parts.u[p]
        dr = parts.drho0[p]
        m = wp.float64(rho0) + wp.float64(dr)  # mass / h^d
        wp.atomic_add(totals, 0, wp.float64(dr))
        u2 = wp.float64(0.0)
        bad = int(0)
        for a in range(dim):
            ua = wp.float64(up[a])
            wp.atomic_add(totals, 1 + a, m * ua)
            u2 = u2 + ua * ua
            if not wp.isfinite(up[a]) or not wp.isfinite(parts.d[p][a]):
                bad += 1
        wp.atomic_add(totals, 4, wp.float64(0.5) * m * u2)
        wp.atomic_max(totals, 5, u2)
        ev = wp.float64(parts.eps_v[p])
        r0 = wp.float64(rho0)
        x = (wp.float64(dr) - r0 * ev) / ((wp.float64(1.0) + ev) * r0)
        wp.atomic_add(totals, 7, (wp.float64(1.0) + ev) * r0 * acoustic_energy_density(x))
        if not wp.isfinite(dr) or not wp.isfinite(parts.eps_v[p]):
            bad += 1
        if bad > 0:
            wp.atomic_add(totals, 6, wp.float64(bad))

    return reduce_totals
