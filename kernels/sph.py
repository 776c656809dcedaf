"""SPH operators of rSPH (Hieber & Koumoutsakos 2008, Sec. 3.2.1 and Eq. 26-30).

Particles carry a displacement d from their home lattice node, a velocity u, a density
perturbation at the start of the step ``drho0`` (so m_p = (rho0 + drho0_p) h^d) and a volume
strain ``eps_v`` (v_p = h^d (1 + eps_v)). The density perturbation rho_p - rho0 =
(drho0 - rho0 eps_v) / (1 + eps_v) is formed from small numbers only, so its differences between
neighbours keep their precision in float32 at low Mach number (DESIGN, "float32 and low Mach").

First derivatives use the SPH difference form with a per-particle correction matrix,

    <grad F>_p = B_p^{-T} sum_q w_q (F_q - F_p) g_pq,   B_p = sum_q w_q (x_q - x_p) (x) g_pq,

with g_pq proportional to grad W(x_p - x_q) of the quartic spline and w_q = v_q / h^d. B_p generalises
the paper's scalar normalisation n_d1: the operator is exact for linear fields on any particle set,
and equals the scalar form on a regular lattice. The constant factors of grad W cancel in B^{-1}.

The Laplacian is particle strength exchange (Eq. 29-30) with eta ~ 1/(s^10 + 1), truncated at the
spline's support and normalised per particle by its discrete second moment, so that it is exact for
quadratic fields on a lattice:

    <lap u>_p = 2 d sum_q w_q (u_q - u_p) eta_pq / sum_q w_q |x_q - x_p|^2 eta_pq.

grad div u applies the corrected gradient to the divergence of the previous pass (two neighbour
passes per RK stage).
"""

from dataclasses import dataclass
from functools import cache

import warp as wp

from .neighbours import lattice_funcs
from .smoothing import QUARTIC_SUPPORT, smoothing_funcs


@dataclass(frozen=True)
class MomentumTerms:
    """Which terms the momentum right-hand side contains (removed at compile time when off)."""

    viscosity: bool = True
    body_force: bool = False
    sponge: bool = False  # absorbing layer before the outflow: -sigma s^2 (u - U(t) e_x), s in [0, 1] across it
    # lattice-aligned fixed walls: a viscous pair that straddles a wall sees the odd reflection of p's side across it
    # (numerics.wall_reflection; docs/method.md, "Walls and the viscous stencil")
    wall_reflection: bool = False


@cache
def pair_funcs(dim: int, dtype) -> "object":
    """Per-pair kernel weights shared by every operator (cached per dim and dtype)."""
    sf = smoothing_funcs(dtype)
    vec = wp.types.vector(dim, dtype)

    @wp.func
    def grad_weight(r: vec, inv_eps: dtype) -> vec:
        """g_pq = (r / eps) f'(s) / s with r = x_p - x_q, s = |r| / eps: grad W up to a constant factor."""
        rs = r * inv_eps
        s = wp.length(rs)
        if s <= dtype(0.0) or s >= dtype(QUARTIC_SUPPORT):
            return vec()
        return rs * (sf.quartic_ds(s) / s)

    @wp.func
    def pse_weight(r: vec, inv_eps: dtype) -> dtype:
        """eta(|r| / eps) truncated at the spline support."""
        s = wp.length(r) * inv_eps
        if s >= dtype(QUARTIC_SUPPORT):
            return dtype(0.0)
        return sf.eta_profile(s)

    @wp.func
    def density_pert(drho0: dtype, eps_v: dtype, rho0: dtype) -> dtype:
        """rho - rho0 from the start-of-step perturbation and the volume strain."""
        return (drho0 - rho0 * eps_v) / (dtype(1.0) + eps_v)

    class Funcs:
        pass

    f = Funcs()
    f.grad_weight, f.pse_weight, f.density_pert = grad_weight, pse_weight, density_pert
    return f


def _kernel(fn):
    return wp.kernel(fn, module="unique", enable_backward=False, module_options={"max_unroll": 1})


@cache
def sph_kernels(dim: int, dtype, neighbours: str, terms: MomentumTerms = MomentumTerms()):
    """Build eval_divergence, eval_momentum_rhs and eval_operators for one configuration.

    ``neighbours`` is "lattice" (offset table) or "hashgrid" (periodic wp.HashGrid).
    """
    if neighbours not in ("lattice", "hashgrid"):
        raise ValueError(f"neighbours must be 'lattice' or 'hashgrid', got {neighbours!r}")
    use_hash = neighbours == "hashgrid"
    lf = lattice_funcs(dim, dtype)
    pf = pair_funcs(dim, dtype)
    vec = lf.vec
    vec3 = wp.types.vector(3, dtype)
    mat = wp.types.matrix((dim, dim), dtype)
    support = dtype(QUARTIC_SUPPORT)
    two_d = dtype(2 * dim)

    @wp.func
    def div_pair(B: mat, S: mat, r: vec, wq: dtype, du: vec, inv_eps: dtype):
        g = pf.grad_weight(r, inv_eps)
        return B + wq * wp.outer(-r * inv_eps, g), S + wq * wp.outer(du, g)

    @_kernel
    def eval_divergence(
        n: wp.vec3i,
        h: dtype,
        inv_eps: dtype,
        box: vec,
        offsets: wp.array(dtype=wp.vec3i),
        grid: wp.uint64,
        points: wp.array(dtype=vec3),
        d: wp.array(dtype=vec),
        u: wp.array(dtype=vec),
        eps_v: wp.array(dtype=dtype),
        div_u: wp.array(dtype=dtype),
    ):
        """div_u[p] = trace(<grad u>_p)  [1/time]."""
        p = wp.tid()
        cp = lf.lattice_coords(p, n)
        dp = d[p]
        up = u[p]
        B = mat()
        S = mat()
        if wp.static(use_hash):
            query = wp.hash_grid_query(grid, points[p], support / inv_eps)
            q = int(0)
            while wp.hash_grid_query_next(query, q):
                if q != p:
                    r = lf.pair_displacement_wrapped(cp, lf.lattice_coords(q, n), dp, d[q], h, box)
                    B, S = div_pair(B, S, r, dtype(1.0) + eps_v[q], u[q] - up, inv_eps)
        else:
            for k in range(offsets.shape[0]):
                o = offsets[k]
                q = lf.neighbour_index(cp, o, n)
                r = dp - d[q] - lf.offset_vector(o, h)
                B, S = div_pair(B, S, r, dtype(1.0) + eps_v[q], u[q] - up, inv_eps)
        grad_u = S * wp.inverse(B) * inv_eps
        div_u[p] = wp.trace(grad_u)

    @wp.func
    def reflected_velocity(cp: wp.vec3i, o: wp.vec3i, n: wp.vec3i, walls: wp.array(dtype=wp.vec3i),
                           wall_u: wp.array(dtype=vec), u: wp.array(dtype=vec), uq: vec):  # fmt: skip
        """The velocity that particle p (node cp) uses for its neighbour at cp + o in the viscous stencil: u_q, or,
        when a wall lies strictly between the two nodes, 2 u_wall - u(mirror of q across the wall), the odd
        extension of p's own side. walls[w] = (axis, 2 x position in node units, -): planes on lattice lines (the
        doubled coordinate would also serve planes midway, which the scene refuses: the IB is first order there), so
        the mirror of a node is a node; the wall's periodic image nearest to p is used."""
        out = uq
        for w in range(walls.shape[0]):
            a = walls[w][0]
            two_n = 2 * n[a]
            two_cp = 2 * cp[a]
            k = int(wp.floor(float(two_cp - walls[w][1] + n[a]) / float(two_n)))
            p2 = walls[w][1] + k * two_n
            cq = cp[a] + o[a]
            side_p = two_cp - p2
            side_q = 2 * cq - p2
            if (side_p > 0 and side_q < 0) or (side_p < 0 and side_q > 0):
                cm = cp + o
                cm[a] = p2 - cq
                m = lf.neighbour_index_any(cm, wp.vec3i(0, 0, 0), n)
                out = dtype(2.0) * wall_u[w] - u[m]
        return out

    @wp.func
    def mom_pair(
        B: mat,
        g_rho: vec,
        lap: vec,
        m2: dtype,
        g_div: vec,
        r: vec,
        wq: dtype,
        drho: dtype,
        du: vec,
        ddiv: dtype,
        inv_eps: dtype,
    ):
        g = pf.grad_weight(r, inv_eps)
        B = B + wq * wp.outer(-r * inv_eps, g)
        g_rho = g_rho + (wq * drho) * g
        if wp.static(terms.viscosity):
            eta = pf.pse_weight(r, inv_eps)
            rs = r * inv_eps
            lap = lap + (wq * eta) * du
            m2 = m2 + wq * eta * wp.dot(rs, rs)
            g_div = g_div + (wq * ddiv) * g
        return B, g_rho, lap, m2, g_div

    @_kernel
    def eval_momentum_rhs(
        n: wp.vec3i,
        h: dtype,
        inv_eps: dtype,
        box: vec,
        offsets: wp.array(dtype=wp.vec3i),
        grid: wp.uint64,
        points: wp.array(dtype=vec3),
        rho0: dtype,
        c0_sq: dtype,
        mu: dtype,
        body_force: vec,
        sponge: wp.types.vector(4, dtype),
        sponge_ramp: dtype,
        clock: wp.array(dtype=wp.float64),
        d: wp.array(dtype=vec),
        u: wp.array(dtype=vec),
        eps_v: wp.array(dtype=dtype),
        drho0: wp.array(dtype=dtype),
        div_u: wp.array(dtype=dtype),
        walls: wp.array(dtype=wp.vec3i),
        wall_u: wp.array(dtype=vec),
        dudt: wp.array(dtype=vec),
    ):
        """du/dt = (-c0^2 <grad rho> + mu (<lap u> + <grad div u> / 3)) / rho + f   (paper Eq. 28)."""
        p = wp.tid()
        cp = lf.lattice_coords(p, n)
        dp = d[p]
        up = u[p]
        rp = pf.density_pert(drho0[p], eps_v[p], rho0)
        divp = div_u[p]
        B = mat()
        g_rho = vec()
        lap = vec()
        m2 = dtype(0.0)
        g_div = vec()
        if wp.static(use_hash):
            query = wp.hash_grid_query(grid, points[p], support / inv_eps)
            q = int(0)
            while wp.hash_grid_query_next(query, q):
                if q != p:
                    r = lf.pair_displacement_wrapped(cp, lf.lattice_coords(q, n), dp, d[q], h, box)
                    ev = eps_v[q]
                    B, g_rho, lap, m2, g_div = mom_pair(
                        B, g_rho, lap, m2, g_div, r, dtype(1.0) + ev,
                        pf.density_pert(drho0[q], ev, rho0) - rp, u[q] - up, div_u[q] - divp, inv_eps,
                    )  # fmt: skip
        else:
            for k in range(offsets.shape[0]):
                o = offsets[k]
                q = lf.neighbour_index(cp, o, n)
                r = dp - d[q] - lf.offset_vector(o, h)
                ev = eps_v[q]
                uq = u[q]
                if wp.static(terms.wall_reflection):
                    uq = reflected_velocity(cp, o, n, walls, wall_u, u, uq)
                B, g_rho, lap, m2, g_div = mom_pair(
                    B, g_rho, lap, m2, g_div, r, dtype(1.0) + ev,
                    pf.density_pert(drho0[q], ev, rho0) - rp, uq - up, div_u[q] - divp, inv_eps,
                )  # fmt: skip
        b_inv_t = wp.inverse(wp.transpose(B)) * inv_eps
        force = -c0_sq * (b_inv_t * g_rho)
        if wp.static(terms.viscosity):
            lap_u = lap * (two_d * inv_eps * inv_eps / m2)
            force = force + mu * (lap_u + (b_inv_t * g_div) / dtype(3.0))
        acc = force / (rho0 + rp)
        if wp.static(terms.body_force):
            acc = acc + body_force
        if wp.static(terms.sponge):
            # sponge = (x_start, 1 / length, sigma, U), lattice-relative x; U follows the inflow's ramp
            s = (dtype(cp[0]) * h + dp[0] - sponge[0]) * sponge[1]
            if s > dtype(0.0):
                target = vec()
                target[0] = sponge[3]
                t = dtype(clock[0])
                if t < sponge_ramp:
                    ramp = wp.sin(dtype(0.5 * wp.pi) * t / sponge_ramp)
                    target[0] = sponge[3] * ramp * ramp
                acc = acc - (sponge[2] * wp.min(s, dtype(1.0)) * wp.min(s, dtype(1.0))) * (up - target)
        dudt[p] = acc

    @wp.func
    def ops_pair(B: mat, S: mat, g_f: vec, lap: vec, m2: dtype, r: vec, wq: dtype, df: dtype, du: vec, inv_eps: dtype):
        g = pf.grad_weight(r, inv_eps)
        rs = r * inv_eps
        eta = pf.pse_weight(r, inv_eps)
        B = B + wq * wp.outer(-rs, g)
        S = S + wq * wp.outer(du, g)
        g_f = g_f + (wq * df) * g
        lap = lap + (wq * eta) * du
        m2 = m2 + wq * eta * wp.dot(rs, rs)
        return B, S, g_f, lap, m2

    @_kernel
    def eval_operators(
        n: wp.vec3i,
        h: dtype,
        inv_eps: dtype,
        box: vec,
        offsets: wp.array(dtype=wp.vec3i),
        grid: wp.uint64,
        points: wp.array(dtype=vec3),
        d: wp.array(dtype=vec),
        eps_v: wp.array(dtype=dtype),
        f: wp.array(dtype=dtype),
        u: wp.array(dtype=vec),
        grad_f: wp.array(dtype=vec),
        div_u: wp.array(dtype=dtype),
        lap_u: wp.array(dtype=vec),
    ):
        """Stand-alone corrected gradient, divergence and PSE Laplacian (tests, post-processing)."""
        p = wp.tid()
        cp = lf.lattice_coords(p, n)
        dp = d[p]
        up = u[p]
        fp = f[p]
        B = mat()
        S = mat()
        g_f = vec()
        lap = vec()
        m2 = dtype(0.0)
        if wp.static(use_hash):
            query = wp.hash_grid_query(grid, points[p], support / inv_eps)
            q = int(0)
            while wp.hash_grid_query_next(query, q):
                if q != p:
                    r = lf.pair_displacement_wrapped(cp, lf.lattice_coords(q, n), dp, d[q], h, box)
                    B, S, g_f, lap, m2 = ops_pair(
                        B, S, g_f, lap, m2, r, dtype(1.0) + eps_v[q], f[q] - fp, u[q] - up, inv_eps
                    )
        else:
            for k in range(offsets.shape[0]):
                o = offsets[k]
                q = lf.neighbour_index(cp, o, n)
                r = dp - d[q] - lf.offset_vector(o, h)
                B, S, g_f, lap, m2 = ops_pair(
                    B, S, g_f, lap, m2, r, dtype(1.0) + eps_v[q], f[q] - fp, u[q] - up, inv_eps
                )
        b_inv = wp.inverse(B)
        grad_f[p] = wp.transpose(b_inv) * g_f * inv_eps
        div_u[p] = wp.trace(S * b_inv) * inv_eps
        lap_u[p] = lap * (two_d * inv_eps * inv_eps / m2)

    @_kernel
    def list_neighbours(
        n: wp.vec3i,
        h: dtype,
        radius: dtype,
        box: vec,
        offsets: wp.array(dtype=wp.vec3i),
        grid: wp.uint64,
        points: wp.array(dtype=vec3),
        d: wp.array(dtype=vec),
        count: wp.array(dtype=int),
        neighbours: wp.array2d(dtype=int),
    ):
        """The particles q != p with |x_p - x_q| < radius, as the operators see them (tests)."""
        p = wp.tid()
        cp = lf.lattice_coords(p, n)
        dp = d[p]
        c = int(0)
        cap = neighbours.shape[1]
        if wp.static(use_hash):
            query = wp.hash_grid_query(grid, points[p], radius)
            q = int(0)
            while wp.hash_grid_query_next(query, q):
                if q != p:
                    r = lf.pair_displacement_wrapped(cp, lf.lattice_coords(q, n), dp, d[q], h, box)
                    if wp.length(r) < radius:
                        if c < cap:
                            neighbours[p, c] = q
                        c += 1
        else:
            for k in range(offsets.shape[0]):
                o = offsets[k]
                q = lf.neighbour_index(cp, o, n)
                r = dp - d[q] - lf.offset_vector(o, h)
                if wp.length(r) < radius:
                    if c < cap:
                        neighbours[p, c] = q
                    c += 1
        count[p] = c

    class Kernels:
        pass

    k = Kernels()
    k.eval_divergence, k.eval_momentum_rhs, k.eval_operators = eval_divergence, eval_momentum_rhs, eval_operators
    k.list_neighbours = list_neighbours
    return k
