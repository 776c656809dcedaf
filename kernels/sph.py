"""SPH operators of rSPH (Hieber & Koumoutsakos 2008, Sec. 3.2.1 and Eq. 26-30).

Particles carry a displacement d from their home lattice node, a velocity u, a density
perturbation at the start of the step ``drho0`` (so m_p = (rho0 + drho0_p) h^d) and a volume
strain ``eps_v`` (v_p = h^d (1 + eps_v)). The density perturbation rho_p - rho0 =
(drho0 - rho0 eps_v) / (1 + eps_v) is formed from small numbers only, so its differences between
neighbours keep their precision in float32 at low Mach number (docs/method.md, 'State and data layout').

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

import math
from dataclasses import dataclass
from functools import cache
from typing import Any

import warp as wp

from .arguments import named, pass_structs, rolled_kernel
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

    return named(grad_weight, pse_weight, density_pert)


NEIGHBOUR_TILE_BOXES = ((8, 4, 4), (4, 4, 4))
"""The boxes of particles (x, y, z) that one block of the tiled neighbour passes takes (eval_divergence_tiled,
eval_momentum_rhs_tiled; numerics.neighbour_tiles), the first whose shared tile fits NEIGHBOUR_TILE_BYTES: a block
has a thread per particle of its box (128 or 64)."""
NEIGHBOUR_TILE_BYTES = 48 * 1024


def neighbour_tile_fields(viscosity: bool) -> dict[str, int]:
    """The numbers each node of a tiled pass's shared tile holds (3D): the divergence pass d, u and the weight
    w = 1 + eps_v; the momentum pass d, w, rho - rho0 and, with viscosity, u and div u."""
    return {"divergence": 7, "momentum": 9 if viscosity else 5}


def neighbour_tile_layout(halo: int, scalar_bytes: int, viscosity: bool):
    """(box, tile nodes, bytes of the larger of the two passes' tiles) for a halo of ``halo`` nodes (the offset
    table's largest component) and scalars of ``scalar_bytes``: the first of NEIGHBOUR_TILE_BOXES within
    NEIGHBOUR_TILE_BYTES, or None. The tile holds the box and ``halo`` nodes around it on every side; float32 with
    the default table (halo 2): 12 x 8 x 8 = 768 nodes, 27,648 bytes (momentum with viscosity; divergence 21,504)."""
    per_node = max(neighbour_tile_fields(viscosity).values()) * scalar_bytes
    for box in NEIGHBOUR_TILE_BOXES:
        nodes = math.prod(b + 2 * halo for b in box)
        if nodes * per_node <= NEIGHBOUR_TILE_BYTES:
            return box, nodes, nodes * per_node
    return None


NEIGHBOUR_LANES = 32
"""Threads per particle of the lane passes (eval_divergence_lanes, eval_momentum_rhs_lanes and their node-stencil
forms; numerics.neighbour_lanes): one warp, whose lanes share the particle's offsets (the 20 of the default 2D
table in one round, the 80 of 3D in three) and reduce their partial sums by register shuffles alone (Warp's
tile_sum takes that path when the block is one warp)."""
# numerics.neighbour_lanes = "auto" takes the lanes up to this many particles: none, since they were measured slower
# than a thread per particle at every size timed (0.46x on the cylinder scene, 0.19-0.34x on 2D lattices of 65,536 to
# 1,048,576 particles; docs/performance.md, "Neighbour passes by warp lanes")
NEIGHBOUR_LANES_MAX_PARTICLES = 0


@cache
def sph_kernels(dim: int, dtype, neighbours: str, terms: MomentumTerms = MomentumTerms(), reuse_sums: bool = False,
                tile: tuple | None = None, lanes: bool = False):
    """Build eval_divergence, eval_momentum_rhs, eval_operators and list_neighbours for one configuration.

    ``neighbours`` is "lattice" (offset table) or "hashgrid" (periodic wp.HashGrid). Every kernel takes the
    Lattice, the Particles and one struct of its own (kernels/arguments.py). ``reuse_sums``: eval_divergence keeps
    each particle's correction matrix B and density perturbation (StageWork.B, rho_pert) and eval_momentum_rhs reads
    them instead of forming them again (the same values: the same sums over the same pairs), for one more array of
    dim^2 + 1 numbers per particle. ``tile`` = (box, halo): also the tiled lattice passes eval_divergence_tiled and
    eval_momentum_rhs_tiled (3D; a block per box of particles, its neighbours' fields in a shared tile of the box
    and ``halo`` nodes around it; numerics.neighbour_tiles). ``lanes``: also the lane passes eval_divergence_lanes,
    eval_momentum_rhs_lanes and their node-stencil forms (lattice neighbours; a block of NEIGHBOUR_LANES threads per
    particle sharing its offsets; numerics.neighbour_lanes).
    """
    if neighbours not in ("lattice", "hashgrid"):
        raise ValueError(f"neighbours must be 'lattice' or 'hashgrid', got {neighbours!r}")
    use_hash = neighbours == "hashgrid"
    lf = lattice_funcs(dim, dtype)
    pf = pair_funcs(dim, dtype)
    args = pass_structs(dim, dtype)
    Lattice, Particles, StageWork = args.Lattice, args.Particles, args.StageWork
    Momentum, Operators, NeighbourList = args.Momentum, args.Operators, args.NeighbourList
    NodeStencil = args.NodeStencil
    vec = lf.vec
    mat = wp.types.matrix((dim, dim), dtype)
    support = dtype(QUARTIC_SUPPORT)
    two_d = dtype(2 * dim)

    def neighbour_sum(Args, Sums, pair, lanes: bool = False):
        """The loop over the neighbours q of particle p (the offset table, or the hash grid within ``radius``):
        sums = pair(sums, lat, parts, args, cp, o, q, r) for each, r = x_p - x_q, cp = p's node, o = q's node
        offset from it (zero on the hash grid). One loop, rolled (max_unroll = 1), for every pass. ``lanes``: the
        loop of one lane of a block instead (the lane passes; the offset table only): the offsets k = first,
        first + stride, ... in the table's order, each pair formed as the thread loop forms it."""
        if lanes:
            # the offset walk is written out again rather than shared with the thread loop below: routing the thread
            # passes through a shared function changed their sm_90 register counts, and the thread passes are the
            # measured faster ones (docs/performance.md, "Neighbour passes by warp lanes")

            @wp.func
            def lane_loop(lat: Lattice, parts: Particles, args: Args, p: int, first: int, stride: int,
                          sums: Sums) -> Sums:  # fmt: skip
                cp = lf.lattice_coords(p, lat.n)
                dp = parts.d[p]
                away = lf.away_from_faces(cp, lat.n, lat.linear_margin) and lat.linear.shape[0] > 0
                for k in range(first, lat.offsets.shape[0], stride):
                    o = lat.offsets[k]
                    q = int(0)
                    if away:
                        q = p + lat.linear[k]
                    else:
                        q = lf.neighbour_index(cp, o, lat.n)
                    r = dp - parts.d[q] - lf.offset_vector(o, lat.h)
                    sums = pair(sums, lat, parts, args, cp, o, q, r)
                return sums

            return lane_loop

        @wp.func
        def loop(lat: Lattice, parts: Particles, args: Args, p: int, radius: dtype, sums: Sums) -> Sums:
            cp = lf.lattice_coords(p, lat.n)
            dp = parts.d[p]
            if wp.static(use_hash):
                query = wp.hash_grid_query(lat.grid, lat.points[p], radius)
                q = int(0)
                while wp.hash_grid_query_next(query, q):
                    if q != p:
                        r = lf.pair_displacement_wrapped(cp, lf.lattice_coords(q, lat.n), dp, parts.d[q], lat.h,
                                                         lat.box)  # fmt: skip
                        sums = pair(sums, lat, parts, args, cp, wp.vec3i(0, 0, 0), q, r)
            else:
                # away from the faces no offset wraps: q = p + linear[k], the same q without the three wraps
                away = lf.away_from_faces(cp, lat.n, lat.linear_margin) and lat.linear.shape[0] > 0
                for k in range(lat.offsets.shape[0]):
                    o = lat.offsets[k]
                    q = int(0)
                    if away:
                        q = p + lat.linear[k]
                    else:
                        q = lf.neighbour_index(cp, o, lat.n)
                    r = dp - parts.d[q] - lf.offset_vector(o, lat.h)
                    sums = pair(sums, lat, parts, args, cp, o, q, r)
            return sums

        return loop

    @wp.func
    def correction_pair(B: mat, r: vec, wq: dtype, inv_eps: dtype):
        """The pair's part of the correction matrix B_p, and its kernel gradient g_pq."""
        g = pf.grad_weight(r, inv_eps)
        return B + wq * wp.outer(-r * inv_eps, g), g

    @wp.func
    def pse_pair(lap: vec, m2: dtype, r: vec, wq: dtype, du: vec, inv_eps: dtype):
        """The pair's parts of the PSE sum and of its normalising second moment (Eq. 29-30)."""
        eta = pf.pse_weight(r, inv_eps)
        rs = r * inv_eps
        return lap + (wq * eta) * du, m2 + wq * eta * wp.dot(rs, rs)

    # --- eval_divergence ----------------------------------------------------------------------------------------
    @wp.struct
    class DivergenceSums:
        B: mat
        S: mat
        up: vec

    @wp.func
    def div_pair(sums: DivergenceSums, lat: Lattice, parts: Particles, work: StageWork, cp: wp.vec3i, o: wp.vec3i,
                 q: int, r: vec) -> DivergenceSums:  # fmt: skip
        wq = dtype(1.0) + parts.eps_v[q]
        B, g = correction_pair(sums.B, r, wq, lat.inv_eps)
        sums.B = B
        sums.S = sums.S + wq * wp.outer(parts.u[q] - sums.up, g)
        return sums

    divergence_sum = neighbour_sum(StageWork, DivergenceSums, div_pair)

    @wp.func
    def divergence_store(lat: Lattice, parts: Particles, work: StageWork, p: int, sums: DivergenceSums):
        """div u of particle p from its sums B and S (and, reused, its B and rho - rho0)."""
        grad_u = sums.S * wp.inverse(sums.B) * lat.inv_eps
        work.div_u[p] = wp.trace(grad_u)
        if wp.static(reuse_sums):
            work.B[p] = sums.B
            work.rho_pert[p] = pf.density_pert(parts.drho0[p], parts.eps_v[p], work.rho0)

    @rolled_kernel
    def eval_divergence(lat: Lattice, parts: Particles, work: StageWork):
        """div_u[p] = trace(<grad u>_p)  [1/time]."""
        p = wp.tid()
        sums = DivergenceSums()
        sums.up = parts.u[p]
        sums = divergence_sum(lat, parts, work, p, support / lat.inv_eps, sums)
        divergence_store(lat, parts, work, p, sums)

    # --- eval_momentum_rhs --------------------------------------------------------------------------------------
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

    @wp.struct
    class MomentumSums:
        B: mat
        g_rho: vec
        lap: vec
        m2: dtype
        g_div: vec
        up: vec
        rp: dtype
        divp: dtype

    @wp.func
    def mom_pair(sums: MomentumSums, lat: Lattice, parts: Particles, mom: Momentum, cp: wp.vec3i, o: wp.vec3i,
                 q: int, r: vec) -> MomentumSums:  # fmt: skip
        ev = parts.eps_v[q]
        uq = parts.u[q]
        if wp.static(terms.wall_reflection and not use_hash):
            uq = reflected_velocity(cp, o, lat.n, mom.walls, mom.wall_u, parts.u, uq)
        wq = dtype(1.0) + ev
        g = vec()
        rho_q = dtype(0.0)
        if wp.static(reuse_sums):  # B and rho_q as eval_divergence formed them
            g = pf.grad_weight(r, lat.inv_eps)
            rho_q = mom.rho_pert[q]
        else:
            B, g_pq = correction_pair(sums.B, r, wq, lat.inv_eps)
            sums.B = B
            g = g_pq
            rho_q = pf.density_pert(parts.drho0[q], ev, mom.rho0)
        sums.g_rho = sums.g_rho + (wq * (rho_q - sums.rp)) * g
        if wp.static(terms.viscosity):
            lap, m2 = pse_pair(sums.lap, sums.m2, r, wq, uq - sums.up, lat.inv_eps)
            sums.lap = lap
            sums.m2 = m2
            sums.g_div = sums.g_div + (wq * (mom.div_u[q] - sums.divp)) * g
        return sums

    momentum_sum = neighbour_sum(Momentum, MomentumSums, mom_pair)

    @wp.func
    def momentum_rhs(lat: Lattice, parts: Particles, mom: Momentum, p: int, up: vec, rp: dtype, b_inv_t: mat,
                     g_rho: vec, lap_u: vec, g_div: vec) -> vec:  # fmt: skip
        """du/dt of particle p from its sums: B^-T / eps, sum_q w_q (rho_q - rho_p) g_pq, <lap u>_p and
        sum_q w_q (div_q - div_p) g_pq."""
        force = -mom.c0_sq * (b_inv_t * g_rho)
        if wp.static(terms.viscosity):
            force = force + mom.mu * (lap_u + (b_inv_t * g_div) / dtype(3.0))
        acc = force / (mom.rho0 + rp)
        if wp.static(terms.body_force):
            acc = acc + mom.body_force
        if wp.static(terms.sponge):
            # sponge = (x_start, 1 / length, sigma, U), lattice-relative x; U follows the inflow's ramp
            sponge = mom.sponge
            s = (dtype(lf.lattice_coords(p, lat.n)[0]) * lat.h + parts.d[p][0] - sponge[0]) * sponge[1]
            if s > dtype(0.0):
                target = vec()
                target[0] = sponge[3]
                t = dtype(mom.clock[0])
                if t < mom.sponge_ramp:
                    ramp = wp.sin(dtype(0.5 * wp.pi) * t / mom.sponge_ramp)
                    target[0] = sponge[3] * ramp * ramp
                acc = acc - (sponge[2] * wp.min(s, dtype(1.0)) * wp.min(s, dtype(1.0))) * (up - target)
        return acc

    @rolled_kernel
    def eval_momentum_rhs(lat: Lattice, parts: Particles, mom: Momentum):
        """du/dt = (-c0^2 <grad rho> + mu (<lap u> + <grad div u> / 3)) / rho + f   (paper Eq. 28)."""
        p = wp.tid()
        inv_eps = lat.inv_eps
        sums = MomentumSums()
        sums.up = parts.u[p]
        sums.rp = pf.density_pert(parts.drho0[p], parts.eps_v[p], mom.rho0)
        sums.divp = mom.div_u[p]
        sums = momentum_sum(lat, parts, mom, p, support / inv_eps, sums)
        if wp.static(reuse_sums):
            sums.B = mom.B[p]
        b_inv_t = wp.inverse(wp.transpose(sums.B)) * inv_eps
        lap_u = vec()
        if wp.static(terms.viscosity):
            lap_u = sums.lap * (two_d * inv_eps * inv_eps / sums.m2)
        mom.dudt[p] = momentum_rhs(lat, parts, mom, p, sums.up, sums.rp, b_inv_t, sums.g_rho, lap_u, sums.g_div)

    # --- the first stage: particles on their nodes (kernels/sph.py, NodeStencil) -------------------------------
    @rolled_kernel
    def node_stencil_table(lat: Lattice, zero: wp.array(dtype=vec), g: wp.array(dtype=vec), eta: wp.array(dtype=dtype),
                           within: wp.array(dtype=int), b_inv: wp.array(dtype=mat), b_inv_t: wp.array(dtype=mat),
                           lap_scale: wp.array(dtype=dtype)):  # fmt: skip
        """One thread: the pair weights of every offset for particles on their nodes (d = 0, eps_v = 0; ``zero``
        holds one zero displacement, so that r is formed by the same operations as in the passes), whether the
        offset lies within the support, and B^-1, B^-T / eps and the PSE scale from the sums over the whole
        offset table in its order, as eval_divergence and eval_momentum_rhs form them."""
        inv_eps = lat.inv_eps
        one = dtype(1.0)  # w_q = 1 + eps_v = 1
        B = mat()
        lap = vec()
        m2 = dtype(0.0)
        for k in range(lat.offsets.shape[0]):
            r = zero[0] - zero[0] - lf.offset_vector(lat.offsets[k], lat.h)
            B, gk = correction_pair(B, r, one, inv_eps)
            lap, m2 = pse_pair(lap, m2, r, one, vec(), inv_eps)
            eta_k = pf.pse_weight(r, inv_eps)
            g[k] = gk
            eta[k] = eta_k
            within[k] = 0
            if eta_k != dtype(0.0) or wp.length_sq(gk) != dtype(0.0):
                within[k] = 1
        b_inv[0] = wp.inverse(B)
        b_inv_t[0] = wp.inverse(wp.transpose(B)) * inv_eps
        lap_scale[0] = two_d * inv_eps * inv_eps / m2

    @wp.func
    def node_div_term(S: mat, parts: Particles, st: NodeStencil, k: int, q: int, up: vec) -> mat:
        """The pair's part of the node-stencil divergence sum."""
        return S + wp.outer(parts.u[q] - up, st.g[k])

    @wp.func
    def node_mom_terms(g_rho: vec, lap: vec, g_div: vec, lat: Lattice, parts: Particles, mom: Momentum,
                       st: NodeStencil, cp: wp.vec3i, o: wp.vec3i, k: int, q: int, up: vec, rp: dtype, divp: dtype):
        """The pair's parts of the node-stencil momentum sums."""
        g = st.g[k]
        g_rho = g_rho + (parts.drho0[q] - rp) * g
        if wp.static(terms.viscosity):
            uq = parts.u[q]
            if wp.static(terms.wall_reflection):
                uq = reflected_velocity(cp, o, lat.n, mom.walls, mom.wall_u, parts.u, uq)
            lap = lap + st.eta[k] * (uq - up)
            g_div = g_div + (mom.div_u[q] - divp) * g
        return g_rho, lap, g_div

    @rolled_kernel
    def eval_divergence_on_nodes(lat: Lattice, parts: Particles, work: StageWork, st: NodeStencil):
        """eval_divergence for particles on their nodes with volume h^d (the first stage after remeshing): the pair
        weights and B are the stencil's, and the offsets beyond the support (zero weight) are skipped. Every sum
        term is the general pass's (w_q = 1 multiplies exactly), so the result is the same to the last bit."""
        p = wp.tid()
        cp = lf.lattice_coords(p, lat.n)
        up = parts.u[p]
        S = mat()
        away = lf.away_from_faces(cp, lat.n, lat.linear_margin) and st.linear.shape[0] > 0
        for k in range(st.offsets.shape[0]):
            q = int(0)
            if away:
                q = p + st.linear[k]
            else:
                q = lf.neighbour_index(cp, st.offsets[k], lat.n)
            S = node_div_term(S, parts, st, k, q, up)
        work.div_u[p] = wp.trace(S * st.b_inv * lat.inv_eps)

    @rolled_kernel
    def eval_momentum_rhs_on_nodes(lat: Lattice, parts: Particles, mom: Momentum, st: NodeStencil):
        """eval_momentum_rhs for particles on their nodes with volume h^d, as eval_divergence_on_nodes: with
        eps_v = 0 a neighbour's density perturbation is its drho0."""
        p = wp.tid()
        cp = lf.lattice_coords(p, lat.n)
        up = parts.u[p]
        rp = pf.density_pert(parts.drho0[p], parts.eps_v[p], mom.rho0)
        divp = mom.div_u[p]
        g_rho = vec()
        lap = vec()
        g_div = vec()
        away = lf.away_from_faces(cp, lat.n, lat.linear_margin) and st.linear.shape[0] > 0
        for k in range(st.offsets.shape[0]):
            o = st.offsets[k]
            q = int(0)
            if away:
                q = p + st.linear[k]
            else:
                q = lf.neighbour_index(cp, o, lat.n)
            g_rho, lap, g_div = node_mom_terms(g_rho, lap, g_div, lat, parts, mom, st, cp, o, k, q, up, rp, divp)
        lap_u = vec()
        if wp.static(terms.viscosity):
            lap_u = lap * st.lap_scale
        mom.dudt[p] = momentum_rhs(lat, parts, mom, p, up, rp, st.b_inv_t, g_rho, lap_u, g_div)

    # --- eval_operators -----------------------------------------------------------------------------------------
    @wp.struct
    class OperatorSums:
        B: mat
        S: mat
        g_f: vec
        lap: vec
        m2: dtype
        up: vec
        fp: dtype

    @wp.func
    def ops_pair(sums: OperatorSums, lat: Lattice, parts: Particles, ops: Operators, cp: wp.vec3i, o: wp.vec3i,
                 q: int, r: vec) -> OperatorSums:  # fmt: skip
        wq = dtype(1.0) + parts.eps_v[q]
        du = ops.u[q] - sums.up
        B, g = correction_pair(sums.B, r, wq, lat.inv_eps)
        sums.B = B
        sums.S = sums.S + wq * wp.outer(du, g)
        sums.g_f = sums.g_f + (wq * (ops.f[q] - sums.fp)) * g
        lap, m2 = pse_pair(sums.lap, sums.m2, r, wq, du, lat.inv_eps)
        sums.lap = lap
        sums.m2 = m2
        return sums

    operator_sum = neighbour_sum(Operators, OperatorSums, ops_pair)

    @rolled_kernel
    def eval_operators(lat: Lattice, parts: Particles, ops: Operators):
        """Stand-alone corrected gradient, divergence and PSE Laplacian (tests, post-processing)."""
        p = wp.tid()
        inv_eps = lat.inv_eps
        sums = OperatorSums()
        sums.up = ops.u[p]
        sums.fp = ops.f[p]
        sums = operator_sum(lat, parts, ops, p, support / inv_eps, sums)
        b_inv = wp.inverse(sums.B)
        ops.grad_f[p] = wp.transpose(b_inv) * sums.g_f * inv_eps
        ops.div_u[p] = wp.trace(sums.S * b_inv) * inv_eps
        ops.lap_u[p] = sums.lap * (two_d * inv_eps * inv_eps / sums.m2)

    # --- list_neighbours ----------------------------------------------------------------------------------------
    @wp.struct
    class ListSums:
        p: int
        count: int

    @wp.func
    def list_pair(sums: ListSums, lat: Lattice, parts: Particles, out: NeighbourList, cp: wp.vec3i, o: wp.vec3i,
                  q: int, r: vec) -> ListSums:  # fmt: skip
        if wp.length(r) < out.radius:
            if sums.count < out.neighbours.shape[1]:
                out.neighbours[sums.p, sums.count] = q
            sums.count = sums.count + 1
        return sums

    list_sum = neighbour_sum(NeighbourList, ListSums, list_pair)

    @rolled_kernel
    def list_neighbours(lat: Lattice, parts: Particles, out: NeighbourList):
        """The particles q != p with |x_p - x_q| < radius, as the operators see them (tests)."""
        p = wp.tid()
        sums = ListSums()
        sums.p = p
        sums = list_sum(lat, parts, out, p, out.radius, sums)
        out.count[p] = sums.count

    kernels = [eval_divergence, eval_momentum_rhs, eval_operators, list_neighbours, node_stencil_table,
               eval_divergence_on_nodes, eval_momentum_rhs_on_nodes]
    if tile is not None:
        if dim != 3 or use_hash or terms.wall_reflection:
            raise ValueError("the tiled passes are for 3D lattice neighbours without wall reflection")
        kernels += tiled_passes(lf, pf, args, dtype, terms, reuse_sums, tile, correction_pair, pse_pair, momentum_rhs,
                                DivergenceSums, MomentumSums)  # fmt: skip
    if lanes:
        if use_hash:
            raise ValueError("the lane passes walk the offset table: lattice neighbours only")
        kernels += lane_passes(lf, args, dim, dtype, terms, reuse_sums, named(
            DivergenceSums, MomentumSums, divergence_store, momentum_rhs, node_div_term, node_mom_terms,
            divergence_sum=neighbour_sum(StageWork, DivergenceSums, div_pair, lanes=True),
            momentum_sum=neighbour_sum(Momentum, MomentumSums, mom_pair, lanes=True)))  # fmt: skip
    return named(*kernels)


def lane_passes(lf, args, dim: int, dtype, terms: MomentumTerms, reuse_sums: bool, fn) -> list:
    """eval_divergence_lanes and eval_momentum_rhs_lanes, and their node-stencil forms eval_divergence_on_nodes_lanes
    and eval_momentum_rhs_on_nodes_lanes for the first stage (sph_kernels' ``lanes``; lattice neighbours).

    A block of NEIGHBOUR_LANES threads per particle (wp.launch_tiled, dim = the particles): lane l sums the pairs
    of the offsets l, l + block_dim, ... with the thread passes' pair terms (``fn``: sph_kernels' sums structs, pair
    and store functions and the lane loops), the summed values are packed into one vector, one tile sum adds the
    block's, and lane 0 unpacks the totals and finishes the particle as the thread pass does. The same values as
    the thread passes to rounding (the order of the additions differs); with one thread per block (the CPU without
    warp.config.enable_cpu_blocks) the one lane walks the table in the thread pass's order, and the result is the
    same to the last bit."""
    Lattice, Particles, StageWork, Momentum, NodeStencil = (args.Lattice, args.Particles, args.StageWork,
                                                            args.Momentum, args.NodeStencil)  # fmt: skip
    DivergenceSums, MomentumSums = fn.DivergenceSums, fn.MomentumSums
    divergence_sum, momentum_sum, divergence_store = fn.divergence_sum, fn.momentum_sum, fn.divergence_store
    momentum_rhs, node_div_term, node_mom_terms = fn.momentum_rhs, fn.node_div_term, fn.node_mom_terms
    pf = pair_funcs(dim, dtype)
    vec = lf.vec
    mat = wp.types.matrix((dim, dim), dtype)
    viscosity = terms.viscosity
    two_d = dtype(2 * dim)
    dd = dim * dim
    nb = 0 if reuse_sums else dd  # the momentum sums' B: none where the divergence pass's is read
    DivPart = wp.types.vector(2 * dd, dtype)  # B, S
    MomPart = wp.types.vector(nb + (3 * dim + 1 if viscosity else dim), dtype)  # [B], g_rho, [lap, g_div, m2]
    NodeDivPart = wp.types.vector(dd, dtype)  # S
    NodeMomPart = wp.types.vector(3 * dim if viscosity else dim, dtype)  # g_rho, [lap, g_div]

    @wp.func
    def mat_into(v: Any, at: int, m: mat):
        """v with matrix m in v[at], v[at + 1], ... (row by row; the loops unrolled: constant indices)."""
        for i in range(wp.static(dim)):
            for j in range(wp.static(dim)):
                v[at + i * dim + j] = m[i, j]
        return v

    @wp.func
    def mat_from(v: Any, at: int) -> mat:
        m = mat()
        for i in range(wp.static(dim)):
            for j in range(wp.static(dim)):
                m[i, j] = v[at + i * dim + j]
        return m

    @wp.func
    def vec_into(v: Any, at: int, x: vec):
        for i in range(wp.static(dim)):
            v[at + i] = x[i]
        return v

    @wp.func
    def vec_from(v: Any, at: int) -> vec:
        x = vec()
        for i in range(wp.static(dim)):
            x[i] = v[at + i]
        return x

    @wp.func
    def stencil_neighbour(lat: Lattice, st: NodeStencil, p: int, cp: wp.vec3i, away: bool, k: int) -> int:
        """Particle p's neighbour at the node stencil's offset k, as the thread passes find it."""
        q = int(0)
        if away:
            q = p + st.linear[k]
        else:
            q = lf.neighbour_index(cp, st.offsets[k], lat.n)
        return q

    # --- eval_divergence_lanes, eval_divergence_on_nodes_lanes --------------------------------------------------
    @rolled_kernel
    def eval_divergence_lanes(lat: Lattice, parts: Particles, work: StageWork):
        """eval_divergence with particle p's offsets spread over the lanes of its block; one tile sum of B and S."""
        p, lane = wp.tid()
        sums = DivergenceSums()
        sums.up = parts.u[p]
        sums = divergence_sum(lat, parts, work, p, lane, wp.block_dim(), sums)
        part = mat_into(mat_into(DivPart(), 0, sums.B), dd, sums.S)
        total = wp.tile_sum(wp.tile(part, preserve_type=True))[0]  # every lane takes part (a block-wide step)
        if lane == 0:
            sums.B = mat_from(total, 0)
            sums.S = mat_from(total, dd)
            divergence_store(lat, parts, work, p, sums)

    @rolled_kernel
    def eval_divergence_on_nodes_lanes(lat: Lattice, parts: Particles, work: StageWork, st: NodeStencil):
        """eval_divergence_on_nodes with particle p's stencil offsets spread over the lanes of its block."""
        p, lane = wp.tid()
        cp = lf.lattice_coords(p, lat.n)
        up = parts.u[p]
        S = mat()
        away = lf.away_from_faces(cp, lat.n, lat.linear_margin) and st.linear.shape[0] > 0
        for k in range(lane, st.offsets.shape[0], wp.block_dim()):
            S = node_div_term(S, parts, st, k, stencil_neighbour(lat, st, p, cp, away, k), up)
        total = wp.tile_sum(wp.tile(mat_into(NodeDivPart(), 0, S), preserve_type=True))[0]  # every lane takes part
        if lane == 0:
            work.div_u[p] = wp.trace(mat_from(total, 0) * st.b_inv * lat.inv_eps)

    # --- eval_momentum_rhs_lanes, eval_momentum_rhs_on_nodes_lanes ----------------------------------------------
    @rolled_kernel
    def eval_momentum_rhs_lanes(lat: Lattice, parts: Particles, mom: Momentum):
        """eval_momentum_rhs with particle p's offsets spread over the lanes of its block; one tile sum of [B],
        sum w (rho_q - rho_p) g and (viscosity) the PSE sum, its moment and sum w (div_q - div_p) g."""
        p, lane = wp.tid()
        inv_eps = lat.inv_eps
        sums = MomentumSums()
        sums.up = parts.u[p]
        sums.rp = pf.density_pert(parts.drho0[p], parts.eps_v[p], mom.rho0)
        sums.divp = mom.div_u[p]
        sums = momentum_sum(lat, parts, mom, p, lane, wp.block_dim(), sums)
        part = MomPart()
        if wp.static(not reuse_sums):
            part = mat_into(part, 0, sums.B)
        part = vec_into(part, nb, sums.g_rho)
        if wp.static(viscosity):
            part = vec_into(vec_into(part, nb + dim, sums.lap), nb + 2 * dim, sums.g_div)
            part[nb + 3 * dim] = sums.m2
        total = wp.tile_sum(wp.tile(part, preserve_type=True))[0]  # every lane takes part (a block-wide step)
        if lane == 0:
            B = mat()
            if wp.static(reuse_sums):  # the divergence pass's, as the thread pass reads it
                B = mom.B[p]
            else:
                B = mat_from(total, 0)
            b_inv_t = wp.inverse(wp.transpose(B)) * inv_eps
            lap_u = vec()
            g_div = vec()
            if wp.static(viscosity):
                lap_u = vec_from(total, nb + dim) * (two_d * inv_eps * inv_eps / total[nb + 3 * dim])
                g_div = vec_from(total, nb + 2 * dim)
            mom.dudt[p] = momentum_rhs(lat, parts, mom, p, sums.up, sums.rp, b_inv_t, vec_from(total, nb), lap_u,
                                       g_div)  # fmt: skip

    @rolled_kernel
    def eval_momentum_rhs_on_nodes_lanes(lat: Lattice, parts: Particles, mom: Momentum, st: NodeStencil):
        """eval_momentum_rhs_on_nodes with particle p's stencil offsets spread over the lanes of its block."""
        p, lane = wp.tid()
        cp = lf.lattice_coords(p, lat.n)
        up = parts.u[p]
        rp = pf.density_pert(parts.drho0[p], parts.eps_v[p], mom.rho0)
        divp = mom.div_u[p]
        g_rho = vec()
        lap = vec()
        g_div = vec()
        away = lf.away_from_faces(cp, lat.n, lat.linear_margin) and st.linear.shape[0] > 0
        for k in range(lane, st.offsets.shape[0], wp.block_dim()):
            g_rho, lap, g_div = node_mom_terms(g_rho, lap, g_div, lat, parts, mom, st, cp, st.offsets[k], k,
                                               stencil_neighbour(lat, st, p, cp, away, k), up, rp, divp)  # fmt: skip
        part = vec_into(NodeMomPart(), 0, g_rho)
        if wp.static(viscosity):
            part = vec_into(vec_into(part, dim, lap), 2 * dim, g_div)
        total = wp.tile_sum(wp.tile(part, preserve_type=True))[0]  # every lane takes part (a block-wide step)
        if lane == 0:
            lap_u = vec()
            if wp.static(viscosity):
                lap_u = vec_from(total, dim) * st.lap_scale
                g_div = vec_from(total, 2 * dim)
            mom.dudt[p] = momentum_rhs(lat, parts, mom, p, up, rp, st.b_inv_t, vec_from(total, 0), lap_u, g_div)

    return [eval_divergence_lanes, eval_momentum_rhs_lanes, eval_divergence_on_nodes_lanes,
            eval_momentum_rhs_on_nodes_lanes]


def tiled_passes(lf, pf, args, dtype, terms: MomentumTerms, reuse_sums: bool, tile: tuple, correction_pair, pse_pair,
                 momentum_rhs, DivergenceSums, MomentumSums) -> list:  # fmt: skip
    """eval_divergence_tiled and eval_momentum_rhs_tiled, and their node-stencil forms eval_divergence_on_nodes_tiled
    and eval_momentum_rhs_on_nodes_tiled for the first stage (sph_kernels' ``tile``; 3D lattice neighbours).

    A block (wp.launch_tiled, dim = the blocks of ``box`` particles covering the lattice, block_dim = their count)
    first copies into one shared tile, node by node, what the pass reads of the particles whose home nodes lie in
    the box or within ``halo`` nodes of it (wrapped periodically: the offsets reach no further), packed as one
    vector per node (neighbour_tile_fields); the copy's writes end in a barrier (wp.tile_scatter_masked). Then
    each thread sums over its particle's offsets reading the tile, in the offset table's order and with the pair
    terms of the general pass (r = d_p - d_q - o h, w_q = 1 + eps_v_q, rho_q from the same function): the same
    values as eval_divergence and eval_momentum_rhs (the node-stencil forms: the stencil's offsets and weights, the
    tile holding u, and drho0 and div u for the momentum pass). Thread l takes the box's particles l, l + block_dim, ...
    (one each on CUDA; all of them with one thread per block on the CPU without warp.config.enable_cpu_blocks);
    the particles of a block that overhangs the lattice (cells not a multiple of the box) are skipped."""
    Lattice, Particles, StageWork, Momentum = args.Lattice, args.Particles, args.StageWork, args.Momentum
    vec = lf.vec
    two_d = dtype(6.0)
    (tbx, tby, tbz), halo = tile
    nbx, nby, nbz = tbx + 2 * halo, tby + 2 * halo, tbz + 2 * halo
    tile_nodes = nbx * nby * nbz
    box_count = tbx * tby * tbz
    fields = neighbour_tile_fields(terms.viscosity)
    DivNode = wp.types.vector(fields["divergence"], dtype)  # d, u, w
    MomNode = wp.types.vector(fields["momentum"], dtype)  # d, w, rho - rho0, [u, div u]
    viscosity = terms.viscosity

    @wp.func
    def block_corner(blk: int, n: wp.vec3i) -> wp.vec3i:
        """The first node of block blk's box (blocks x fastest, then y, then z)."""
        blocks_x = (n[0] + tbx - 1) // tbx
        blocks_y = (n[1] + tby - 1) // tby
        return wp.vec3i(tbx * (blk % blocks_x), tby * ((blk // blocks_x) % blocks_y),
                        tbz * (blk // (blocks_x * blocks_y)))

    @wp.func
    def tile_source(corner: wp.vec3i, k: int, n: wp.vec3i) -> int:
        """The lattice index of the particle whose home node is tile node k (x fastest), wrapped periodically."""
        o = wp.vec3i(k % nbx - halo, (k // nbx) % nby - halo, k // (nbx * nby) - halo)
        return lf.neighbour_index_any(corner, o, n)

    @wp.func
    def box_particle(corner: wp.vec3i, i: int, n: wp.vec3i):
        """Particle i of the box: its node, lattice index (-1 beyond the lattice) and tile node."""
        lc = wp.vec3i(i % tbx, (i // tbx) % tby, i // (tbx * tby))
        cp = corner + lc
        p = int(-1)
        if cp[0] < n[0] and cp[1] < n[1] and cp[2] < n[2]:
            p = cp[0] + n[0] * (cp[1] + n[1] * cp[2])
        return cp, p, (lc[0] + halo) + nbx * ((lc[1] + halo) + nby * (lc[2] + halo))

    @wp.func
    def tile_offset(o: wp.vec3i) -> int:
        """The tile-index shift of lattice offset o."""
        return o[0] + nbx * (o[1] + nby * o[2])

    # --- eval_divergence_tiled ----------------------------------------------------------------------------------
    @rolled_kernel
    def eval_divergence_tiled(lat: Lattice, parts: Particles, work: StageWork):
        """eval_divergence by blocks of particles with their neighbours' d, u and 1 + eps_v in a shared tile."""
        blk, lane = wp.tid()
        n = lat.n
        corner = block_corner(blk, n)
        t = wp.tile_zeros(dtype=DivNode, shape=tile_nodes, storage="shared")
        bd = wp.block_dim()
        for rnd in range((tile_nodes + bd - 1) // bd):  # the same rounds on every thread: the copy is cooperative
            k = lane + rnd * bd
            v = DivNode()
            has = k < tile_nodes
            if has:
                q = tile_source(corner, k, n)
                dq = parts.d[q]
                uq = parts.u[q]
                v = DivNode(dq[0], dq[1], dq[2], uq[0], uq[1], uq[2], dtype(1.0) + parts.eps_v[q])
            else:
                k = 0
            wp.tile_scatter_masked(t, k, v, has)  # every thread of the block takes part; a barrier
        inv_eps = lat.inv_eps
        for i in range(lane, box_count, bd):
            cp, p, c = box_particle(corner, i, n)
            if p >= 0:
                dp = parts.d[p]
                up = parts.u[p]
                sums = DivergenceSums()
                sums.up = up
                for k in range(lat.offsets.shape[0]):
                    o = lat.offsets[k]
                    v = t[c + tile_offset(o)]
                    r = dp - vec(v[0], v[1], v[2]) - lf.offset_vector(o, lat.h)
                    wq = v[6]
                    B, g = correction_pair(sums.B, r, wq, inv_eps)
                    sums.B = B
                    sums.S = sums.S + wq * wp.outer(vec(v[3], v[4], v[5]) - sums.up, g)
                grad_u = sums.S * wp.inverse(sums.B) * inv_eps
                work.div_u[p] = wp.trace(grad_u)
                if wp.static(reuse_sums):
                    work.B[p] = sums.B
                    work.rho_pert[p] = pf.density_pert(parts.drho0[p], parts.eps_v[p], work.rho0)

    # --- eval_momentum_rhs_tiled --------------------------------------------------------------------------------
    @wp.func
    def momentum_node(parts: Particles, mom: Momentum, q: int) -> MomNode:
        """Tile node of particle q: d, w = 1 + eps_v, rho - rho0 (eval_divergence's where the solver reuses it, as
        the general pass reads it), [u, div u]."""
        dq = parts.d[q]
        ev = parts.eps_v[q]
        rho_q = dtype(0.0)
        if wp.static(reuse_sums):
            rho_q = mom.rho_pert[q]
        else:
            rho_q = pf.density_pert(parts.drho0[q], ev, mom.rho0)
        v = MomNode()
        v[0] = dq[0]
        v[1] = dq[1]
        v[2] = dq[2]
        v[3] = dtype(1.0) + ev
        v[4] = rho_q
        if wp.static(viscosity):
            uq = parts.u[q]
            v[5] = uq[0]
            v[6] = uq[1]
            v[7] = uq[2]
            v[8] = mom.div_u[q]
        return v

    @rolled_kernel
    def eval_momentum_rhs_tiled(lat: Lattice, parts: Particles, mom: Momentum):
        """eval_momentum_rhs by blocks of particles with their neighbours' d, 1 + eps_v, rho - rho0 and (viscosity)
        u and div u in a shared tile."""
        blk, lane = wp.tid()
        n = lat.n
        corner = block_corner(blk, n)
        t = wp.tile_zeros(dtype=MomNode, shape=tile_nodes, storage="shared")
        bd = wp.block_dim()
        for rnd in range((tile_nodes + bd - 1) // bd):  # the same rounds on every thread: the copy is cooperative
            k = lane + rnd * bd
            v = MomNode()
            has = k < tile_nodes
            if has:
                v = momentum_node(parts, mom, tile_source(corner, k, n))
            else:
                k = 0
            wp.tile_scatter_masked(t, k, v, has)  # every thread of the block takes part; a barrier
        inv_eps = lat.inv_eps
        for i in range(lane, box_count, bd):
            cp, p, c = box_particle(corner, i, n)
            if p >= 0:
                sums = MomentumSums()
                sums.up = parts.u[p]
                sums.rp = pf.density_pert(parts.drho0[p], parts.eps_v[p], mom.rho0)
                sums.divp = mom.div_u[p]
                dp = parts.d[p]
                for k in range(lat.offsets.shape[0]):
                    o = lat.offsets[k]
                    v = t[c + tile_offset(o)]
                    r = dp - vec(v[0], v[1], v[2]) - lf.offset_vector(o, lat.h)
                    wq = v[3]
                    g = vec()
                    if wp.static(reuse_sums):
                        g = pf.grad_weight(r, inv_eps)
                    else:
                        B, g_pq = correction_pair(sums.B, r, wq, inv_eps)
                        sums.B = B
                        g = g_pq
                    sums.g_rho = sums.g_rho + (wq * (v[4] - sums.rp)) * g
                    if wp.static(viscosity):
                        lap, m2 = pse_pair(sums.lap, sums.m2, r, wq, vec(v[5], v[6], v[7]) - sums.up, inv_eps)
                        sums.lap = lap
                        sums.m2 = m2
                        sums.g_div = sums.g_div + (wq * (v[8] - sums.divp)) * g
                if wp.static(reuse_sums):
                    sums.B = mom.B[p]
                b_inv_t = wp.inverse(wp.transpose(sums.B)) * inv_eps
                lap_u = vec()
                if wp.static(viscosity):
                    lap_u = sums.lap * (two_d * inv_eps * inv_eps / sums.m2)
                mom.dudt[p] = momentum_rhs(lat, parts, mom, p, sums.up, sums.rp, b_inv_t, sums.g_rho, lap_u,
                                           sums.g_div)  # fmt: skip

    # --- the first stage: particles on their nodes (eval_divergence_on_nodes, eval_momentum_rhs_on_nodes) ------
    NodeStencil = args.NodeStencil
    DivOnNode = wp.types.vector(3, dtype)  # u
    mat3 = wp.types.matrix((3, 3), dtype)
    MomOnNode = wp.types.vector(5 if viscosity else 1, dtype)  # drho0, [u, div u]

    @rolled_kernel
    def eval_divergence_on_nodes_tiled(lat: Lattice, parts: Particles, work: StageWork, st: NodeStencil):
        """eval_divergence_on_nodes by blocks of particles with their neighbours' u in a shared tile."""
        blk, lane = wp.tid()
        n = lat.n
        corner = block_corner(blk, n)
        t = wp.tile_zeros(dtype=DivOnNode, shape=tile_nodes, storage="shared")
        bd = wp.block_dim()
        for rnd in range((tile_nodes + bd - 1) // bd):  # the same rounds on every thread: the copy is cooperative
            k = lane + rnd * bd
            v = DivOnNode()
            has = k < tile_nodes
            if has:
                v = parts.u[tile_source(corner, k, n)]
            else:
                k = 0
            wp.tile_scatter_masked(t, k, v, has)  # every thread of the block takes part; a barrier
        for i in range(lane, box_count, bd):
            cp, p, c = box_particle(corner, i, n)
            if p >= 0:
                up = parts.u[p]
                S = mat3()
                for k in range(st.offsets.shape[0]):
                    S = S + wp.outer(t[c + tile_offset(st.offsets[k])] - up, st.g[k])
                work.div_u[p] = wp.trace(S * st.b_inv * lat.inv_eps)

    @rolled_kernel
    def eval_momentum_rhs_on_nodes_tiled(lat: Lattice, parts: Particles, mom: Momentum, st: NodeStencil):
        """eval_momentum_rhs_on_nodes by blocks of particles with their neighbours' drho0 and (viscosity) u and
        div u in a shared tile."""
        blk, lane = wp.tid()
        n = lat.n
        corner = block_corner(blk, n)
        t = wp.tile_zeros(dtype=MomOnNode, shape=tile_nodes, storage="shared")
        bd = wp.block_dim()
        for rnd in range((tile_nodes + bd - 1) // bd):  # the same rounds on every thread: the copy is cooperative
            k = lane + rnd * bd
            v = MomOnNode()
            has = k < tile_nodes
            if has:
                q = tile_source(corner, k, n)
                v[0] = parts.drho0[q]
                if wp.static(viscosity):
                    uq = parts.u[q]
                    v[1] = uq[0]
                    v[2] = uq[1]
                    v[3] = uq[2]
                    v[4] = mom.div_u[q]
            else:
                k = 0
            wp.tile_scatter_masked(t, k, v, has)  # every thread of the block takes part; a barrier
        for i in range(lane, box_count, bd):
            cp, p, c = box_particle(corner, i, n)
            if p >= 0:
                up = parts.u[p]
                rp = pf.density_pert(parts.drho0[p], parts.eps_v[p], mom.rho0)
                divp = mom.div_u[p]
                g_rho = vec()
                lap = vec()
                g_div = vec()
                for k in range(st.offsets.shape[0]):
                    v = t[c + tile_offset(st.offsets[k])]
                    g = st.g[k]
                    g_rho = g_rho + (v[0] - rp) * g
                    if wp.static(viscosity):
                        lap = lap + st.eta[k] * (vec(v[1], v[2], v[3]) - up)
                        g_div = g_div + (v[4] - divp) * g
                lap_u = vec()
                if wp.static(viscosity):
                    lap_u = lap * st.lap_scale
                mom.dudt[p] = momentum_rhs(lat, parts, mom, p, up, rp, st.b_inv_t, g_rho, lap_u, g_div)

    return [eval_divergence_tiled, eval_momentum_rhs_tiled, eval_divergence_on_nodes_tiled,
            eval_momentum_rhs_on_nodes_tiled]
