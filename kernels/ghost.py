"""Ghost velocities in the body band (``numerics.body_coupling = "ghost"``; docs/method.md, "Body coupling").

Every particle p inside a body within the operators' reach of its surface (-band < phi_p < 0) gets, for the SPH and
PSE stencils of its fluid neighbours, the odd extension of the fluid across the surface along the normal:

    u_ghost(x_p) = 2 u_wall(x_b) - u(x_image),   x_b = x_p + s n,   x_image = x_p + 2 s n,

s = -phi(x_p) the depth, n the body's unit normal into the fluid (analytic geometry, kernels/levelset.py), u_wall
the rigid velocity of the surface at x_b, and u(x_image) the value at x_image of a weighted linear least-squares fit
over the fluid particles within IMAGE_RADIUS h of the image, with the wall point (x_b, u_wall) as one more sample
(Tseng & Ferziger 2003; Mittal et al. 2008). This generalises ``numerics.wall_reflection`` (lattice-aligned walls,
where the image is a node) to curved, off-lattice and moving surfaces; the ghost densities already extend the
density evenly. The particles' own velocities are not changed: the operators read a copy of u with the ghosts
filled in (``u_ops``), the enclosed particles keep moving with the body (interior forcing).
"""

from functools import cache

import warp as wp

from .arguments import named, pass_structs, rolled_kernel
from .levelset import levelset_kernels
from .neighbours import lattice_funcs
from .rigid import rigid_funcs
from .smoothing import QUARTIC_SUPPORT

IMAGE_RADIUS = 2.0  # [h] the fit's reach around the image point
BLOCK = 6  # nodes per axis of the block searched around the image (covers IMAGE_RADIUS plus a displacement)
QUAD_RADIUS = 3.0  # [h] the quadratic fit's reach around the wall point
QUAD_BLOCK = 8  # nodes per axis searched around the wall point
TRACTION_RADIUS = 2.5  # [h] fluid particles within this distance of a boundary point enter its stress fit
TRACTION_BLOCK = 8  # nodes per axis searched around a boundary point (covers TRACTION_RADIUS plus a displacement)
CUBIC_TRACTION_RADIUS = 3.5  # [h] the same for numerics.ghost_stress_fit = "cubic" (the wall vorticity's fit)
CUBIC_TRACTION_BLOCK = 10


def spd_solver(n: int, mat_t, vec_t, dtype):
    """A Warp function solving m z = rhs for the symmetric positive definite n x n matrices mat_t."""

    @wp.func
    def solve_spd(m: mat_t, rhs: vec_t) -> vec_t:
        """m z = rhs by Cholesky (m symmetric positive definite, regularised by 1e-12 of its trace)."""
        tr = dtype(0.0)
        for i in range(n):
            tr += m[i, i]
        reg = dtype(1.0e-12) * tr
        low = mat_t()
        for j in range(n):
            sj = m[j, j] + reg
            for k in range(j):
                sj -= low[j, k] * low[j, k]
            ljj = wp.sqrt(wp.max(sj, reg))
            low[j, j] = ljj
            for i in range(j + 1, n):
                t = m[i, j]
                for k in range(j):
                    t -= low[i, k] * low[j, k]
                low[i, j] = t / ljj
        y = vec_t()
        for i in range(n):
            t = rhs[i]
            for k in range(i):
                t -= low[i, k] * y[k]
            y[i] = t / low[i, i]
        z = vec_t()
        for ii in range(n):
            i = n - 1 - ii
            t = y[i]
            for k in range(i + 1, n):
                t -= low[k, i] * z[k]
            z[i] = t / low[i, i]
        return z

    return solve_spd


@cache
def ghost_kernels(dim: int, dtype, extension: str = "quadratic", stress_fit: str = "quadratic"):
    """``extension``: "odd" (2 u_wall - u(image), the image from a linear fit) or "quadratic" (the fluid's
    quadratic least-squares fit through the wall value, evaluated at the ghost: the smooth continuation).
    ``stress_fit``: the traction's velocity fit, "quadratic" within TRACTION_RADIUS h or "cubic" within
    CUBIC_TRACTION_RADIUS h."""
    if extension not in ("odd", "quadratic"):
        raise ValueError(f"ghost extension must be 'odd' or 'quadratic', got {extension!r}")
    if stress_fit not in ("quadratic", "cubic"):
        raise ValueError(f"ghost stress fit must be 'quadratic' or 'cubic', got {stress_fit!r}")
    quadratic = extension == "quadratic"
    lf = lattice_funcs(dim, dtype)
    ls = levelset_kernels(dim, dtype)
    rf = rigid_funcs(dim, dtype)
    args = pass_structs(dim, dtype)
    Lattice, Particles, BodyShapes = args.Lattice, args.Particles, args.BodyShapes
    vec = lf.vec
    vec3 = wp.types.vector(3, dtype)
    nb = dim + 1
    vec_b = wp.types.vector(nb, dtype)
    mat_b = wp.types.matrix((nb, nb), dtype)
    radius = dtype(IMAGE_RADIUS)
    nq = dim + dim * (dim + 1) // 2  # gradient and Hessian entries
    mat_q = wp.types.matrix((nq, nq), dtype)
    vec_q = wp.types.vector(nq, dtype)
    qradius = dtype(QUAD_RADIUS)
    image_nodes, quad_nodes = BLOCK**dim, QUAD_BLOCK**dim  # the blocks the fits search

    @wp.func
    def fit_block_base(x: vec, inv_h: dtype, width: int) -> wp.vec3i:
        """The first node of the block of width^dim nodes searched around x."""
        base = wp.vec3i(0, 0, 0)
        for a in range(dim):
            base[a] = int(wp.floor(x[a] * inv_h)) - width // 2 + 1
        return base

    @wp.func
    def fit_sample(base: wp.vec3i, k: int, width: int, x0: vec, reach: dtype, lat: Lattice,
                   phi: wp.array(dtype=dtype), d: wp.array(dtype=vec)):  # fmt: skip
        """Node k of the block: its particle q, the offset r = (x_q - x0) / h and the fit's weight
        (1 - (r / reach)^2)^2, 0 for a particle in a body or beyond reach."""
        cq = base + lf.block_node(k, width)
        q = lf.neighbour_index_any(cq, wp.vec3i(0, 0, 0), lat.n)
        r = vec()
        w = dtype(0.0)
        if phi[q] > dtype(0.0):
            r = (lf.node_position(cq, lat.h) + d[q] - x0) * lat.inv_h
            s2 = wp.dot(r, r) / (reach * reach)
            if s2 < dtype(1.0):
                w = (dtype(1.0) - s2) * (dtype(1.0) - s2)
        return q, r, w

    @wp.func
    def quad_basis(r: vec) -> vec_q:
        b = vec_q()
        for a in range(dim):
            b[a] = r[a]
        i = dim
        for a in range(dim):
            for c in range(a, dim):
                f = r[a] * r[c]
                if a == c:
                    f = dtype(0.5) * f
                b[i] = f
                i += 1
        return b

    solve_spd = spd_solver(nq, mat_q, vec_q, dtype)

    @wp.func
    def quadratic_sums(xb: vec, ub: vec, lat: Lattice, phi: wp.array(dtype=dtype), d: wp.array(dtype=vec),
                       u: wp.array(dtype=vec), first: int, stride: int):  # fmt: skip
        """The normal matrix and right-hand sides of the quadratic fit around the wall point xb over the block's
        nodes first, first + stride, ... (the whole block: 0, 1)."""
        m = mat_q()
        r0 = vec_q()
        r1 = vec_q()
        r2 = vec_q()
        base = fit_block_base(xb, lat.inv_h, QUAD_BLOCK)
        for k in range(first, quad_nodes, stride):
            q, r, w = fit_sample(base, k, QUAD_BLOCK, xb, qradius, lat, phi, d)
            if w > dtype(0.0):
                bq = quad_basis(r)
                m = m + w * wp.outer(bq, bq)
                y = u[q] - ub
                r0 = r0 + (w * y[0]) * bq
                r1 = r1 + (w * y[1]) * bq
                if wp.static(dim == 3):
                    r2 = r2 + (w * y[2]) * bq
        return m, r0, r1, r2

    @wp.func
    def quadratic_value(m: mat_q, r0: vec_q, r1: vec_q, r2: vec_q, xg: vec, xb: vec, ub: vec,
                        inv_h: dtype) -> vec:  # fmt: skip
        """The quadratic fit's value at xg from its sums."""
        z = solve_spd(m, quad_basis((xg - xb) * inv_h))
        out = ub
        out[0] = out[0] + wp.dot(z, r0)
        out[1] = out[1] + wp.dot(z, r1)
        if wp.static(dim == 3):
            out[2] = out[2] + wp.dot(z, r2)
        return out

    @wp.func
    def quadratic_continuation(xg: vec, xb: vec, ub: vec, lat: Lattice, phi: wp.array(dtype=dtype),
                               d: wp.array(dtype=vec), u: wp.array(dtype=vec)) -> vec:  # fmt: skip
        """u at xg from the weighted least-squares fit u - u_wall = G r + r^T H r / 2 (r = (x - xb) / h) over the
        fluid particles within QUAD_RADIUS h of the wall point xb: the smooth continuation of the fluid."""
        m, r0, r1, r2 = quadratic_sums(xb, ub, lat, phi, d, u, 0, 1)
        return quadratic_value(m, r0, r1, r2, xg, xb, ub, lat.inv_h)

    @wp.func
    def basis(r: vec) -> vec_b:
        b = vec_b()
        b[0] = dtype(1.0)
        for a in range(dim):
            b[a + 1] = r[a]
        return b

    @wp.func
    def image_sums(xi: vec, xb: vec, ub: vec, lat: Lattice, phi: wp.array(dtype=dtype), d: wp.array(dtype=vec),
                   u: wp.array(dtype=vec), first: int, stride: int):  # fmt: skip
        """The linear image fit's normal matrix and right-hand sides over the block's nodes first, first + stride,
        ...; the wall sample (xb, ub) in the sums of first = 0 only."""
        m = mat_b()
        rhs0 = vec_b()
        rhs1 = vec_b()
        rhs2 = vec_b()
        if first == 0:
            bb = basis((xb - xi) * lat.inv_h)
            m = wp.outer(bb, bb)
            rhs0 = bb * ub[0]
            rhs1 = bb * ub[1]
            if wp.static(dim == 3):
                rhs2 = bb * ub[2]
        base = fit_block_base(xi, lat.inv_h, BLOCK)
        for k in range(first, image_nodes, stride):
            q, r, w = fit_sample(base, k, BLOCK, xi, radius, lat, phi, d)
            if w > dtype(0.0):
                bq = basis(r)
                m = m + w * wp.outer(bq, bq)
                uq = u[q]
                rhs0 = rhs0 + (w * uq[0]) * bq
                rhs1 = rhs1 + (w * uq[1]) * bq
                if wp.static(dim == 3):
                    rhs2 = rhs2 + (w * uq[2]) * bq
        return m, rhs0, rhs1, rhs2

    @wp.func
    def image_value(m: mat_b, rhs0: vec_b, rhs1: vec_b, rhs2: vec_b) -> vec:
        minv = wp.inverse(m)
        out = vec()
        out[0] = (minv * rhs0)[0]
        out[1] = (minv * rhs1)[0]
        if wp.static(dim == 3):
            out[2] = (minv * rhs2)[0]
        return out

    @wp.func
    def image_fit(xi: vec, xb: vec, ub: vec, lat: Lattice, phi: wp.array(dtype=dtype), d: wp.array(dtype=vec),
                  u: wp.array(dtype=vec)) -> vec:  # fmt: skip
        """The value at xi of the weighted linear least-squares fit to the fluid particles within IMAGE_RADIUS h of
        xi and the wall sample (xb, ub) (coordinates in h around xi, weight (1 - (r / R)^2)^2, the wall's 1)."""
        m, rhs0, rhs1, rhs2 = image_sums(xi, xb, ub, lat, phi, d, u, 0, 1)
        return image_value(m, rhs0, rhs1, rhs2)

    @wp.func
    def scalar_sums(xi: vec, lat: Lattice, phi: wp.array(dtype=dtype), d: wp.array(dtype=vec),
                    f: wp.array(dtype=dtype), first: int, stride: int):  # fmt: skip
        """The linear fit's normal matrix and right-hand side for f over the block's nodes first, first + stride,
        ..."""
        m = mat_b()
        rhs = vec_b()
        base = fit_block_base(xi, lat.inv_h, BLOCK)
        for k in range(first, image_nodes, stride):
            q, r, w = fit_sample(base, k, BLOCK, xi, radius, lat, phi, d)
            if w > dtype(0.0):
                bq = basis(r)
                m = m + w * wp.outer(bq, bq)
                rhs = rhs + (w * f[q]) * bq
        return m, rhs

    @wp.func
    def scalar_fit(xi: vec, lat: Lattice, phi: wp.array(dtype=dtype), d: wp.array(dtype=vec),
                   f: wp.array(dtype=dtype)) -> dtype:  # fmt: skip
        """The value at xi of the weighted linear least-squares fit to f over the fluid particles near xi."""
        m, rhs = scalar_sums(xi, lat, phi, d, f, 0, 1)
        return (wp.inverse(m) * rhs)[0]

    @wp.func
    def ghost_points(p: int, bid: int, lat: Lattice, shapes: BodyShapes, body_u: wp.array(dtype=vec),
                     body_w: wp.array(dtype=vec3), d: wp.array(dtype=vec)):  # fmt: skip
        """Ghost p's position x, its wall point x_b = x + s n, its image x_b + s n and the wall's velocity at x_b."""
        x = lf.node_position(lf.lattice_coords(p, lat.n), lat.h) + d[p]
        dist, nrm = ls.shape_geometry(x, shapes, bid, lat.box)
        depth = wp.max(-dist, dtype(0.0))
        xb = x + depth * nrm
        xi = xb + depth * nrm
        uw = rf.rigid_velocity(body_u[bid], body_w[bid], lf.min_image(xb - shapes.center[bid], lat.box))
        return x, xb, xi, uw

    @wp.func
    def divergence_image(p: int, bid: int, lat: Lattice, shapes: BodyShapes, d: wp.array(dtype=vec)) -> vec:
        """Ghost p's image x + 2 s n, where its divergence is fitted."""
        x = lf.node_position(lf.lattice_coords(p, lat.n), lat.h) + d[p]
        dist, nrm = ls.shape_geometry(x, shapes, bid, lat.box)
        depth = wp.max(-dist, dtype(0.0))
        return x + dtype(2.0) * depth * nrm

    @rolled_kernel
    def ghost_velocity(lat: Lattice, band: dtype, shapes: BodyShapes, body_u: wp.array(dtype=vec),
                       body_w: wp.array(dtype=vec3), phi: wp.array(dtype=dtype), inside: wp.array(dtype=int),
                       parts: Particles, u_ops: wp.array(dtype=vec)):  # fmt: skip
        """u_ops = u, with the ghost velocity at the enclosed particles within ``band`` of the surface."""
        p = wp.tid()
        bid = inside[p]
        d = parts.d
        u = parts.u
        if bid < 0 or phi[p] <= -band:
            u_ops[p] = u[p]
            return
        x, xb, xi, uw = ghost_points(p, bid, lat, shapes, body_u, body_w, d)
        if wp.static(quadratic):
            u_ops[p] = quadratic_continuation(x, xb, uw, lat, phi, d, u)
        else:
            ui = image_fit(xi, xb, uw, lat, phi, d, u)
            u_ops[p] = dtype(2.0) * uw - ui

    @rolled_kernel
    def ghost_divergence(lat: Lattice, band: dtype, shapes: BodyShapes, phi: wp.array(dtype=dtype),
                         inside: wp.array(dtype=int), parts: Particles, div_u: wp.array(dtype=dtype)):  # fmt: skip
        """The band's ghosts take the divergence at their image (the odd extension of u has an even divergence), from
        the fluid's linear fit; their own stencil reaches the body's deeper particles, which carry no ghost. The
        deeper particles move rigidly: divergence 0 (their stencils see the ghosts' continuation, whose divergence
        would otherwise strain them step after step, and their density is never reset)."""
        p = wp.tid()
        bid = inside[p]
        if bid < 0:
            return
        if phi[p] <= -band:
            div_u[p] = dtype(0.0)
            return
        xi = divergence_image(p, bid, lat, shapes, parts.d)
        div_u[p] = scalar_fit(xi, lat, phi, parts.d, div_u)

    # the lane passes (launch_tiled over the enclosed particles of fixed bodies, a block of lanes each): lane l sums
    # the fit's nodes l, l + block_dim, ...; one tile sum of the packed sums; lane 0 solves and writes
    fit_rows = nq if quadratic else nb
    fit_mat = mat_q if quadratic else mat_b
    fit_vec = vec_q if quadratic else vec_b
    packed_v = wp.types.vector(fit_rows * fit_rows + 3 * fit_rows, dtype)
    packed_s = wp.types.vector(nb * nb + nb, dtype)

    @wp.func
    def pack_v(m: fit_mat, r0: fit_vec, r1: fit_vec, r2: fit_vec) -> packed_v:
        out = packed_v()
        n = fit_rows
        for i in range(n):
            for j in range(n):
                out[i * n + j] = m[i, j]
            out[n * n + i] = r0[i]
            out[n * n + n + i] = r1[i]
            out[n * n + 2 * n + i] = r2[i]
        return out

    @wp.func
    def unpack_v(t: packed_v):
        m = fit_mat()
        r0 = fit_vec()
        r1 = fit_vec()
        r2 = fit_vec()
        n = fit_rows
        for i in range(n):
            for j in range(n):
                m[i, j] = t[i * n + j]
            r0[i] = t[n * n + i]
            r1[i] = t[n * n + n + i]
            r2[i] = t[n * n + 2 * n + i]
        return m, r0, r1, r2

    @rolled_kernel
    def ghost_velocity_lanes(lat: Lattice, band: dtype, shapes: BodyShapes, body_u: wp.array(dtype=vec),
                             body_w: wp.array(dtype=vec3), phi: wp.array(dtype=dtype), inside: wp.array(dtype=int),
                             parts: Particles, index: wp.array(dtype=int), u_ops: wp.array(dtype=vec)):  # fmt: skip
        """ghost_velocity for the listed particles (``index``: the enclosed particles; u_ops holds u already), the
        fit's nodes spread over the block's lanes (launch_tiled, dim = [listed], block_dim = LANES). Equal to it to
        rounding (the order of the additions differs); with block_dim 1 (the CPU without
        warp.config.enable_cpu_blocks) bit for bit."""
        i, lane = wp.tid()
        p = index[i]
        bid = inside[p]
        if bid < 0 or phi[p] <= -band:  # the same p for every lane: the whole block returns
            return
        d = parts.d
        u = parts.u
        x, xb, xi, uw = ghost_points(p, bid, lat, shapes, body_u, body_w, d)
        if wp.static(quadratic):
            m, r0, r1, r2 = quadratic_sums(xb, uw, lat, phi, d, u, lane, wp.block_dim())
        else:
            m, r0, r1, r2 = image_sums(xi, xb, uw, lat, phi, d, u, lane, wp.block_dim())
        total = wp.tile_sum(wp.tile(pack_v(m, r0, r1, r2), preserve_type=True))[0]
        if lane == 0:
            m, r0, r1, r2 = unpack_v(total)
            if wp.static(quadratic):
                u_ops[p] = quadratic_value(m, r0, r1, r2, x, xb, uw, lat.inv_h)
            else:
                u_ops[p] = dtype(2.0) * uw - image_value(m, r0, r1, r2)

    @rolled_kernel
    def ghost_divergence_lanes(lat: Lattice, band: dtype, shapes: BodyShapes, phi: wp.array(dtype=dtype),
                               inside: wp.array(dtype=int), parts: Particles, index: wp.array(dtype=int),
                               div_u: wp.array(dtype=dtype)):  # fmt: skip
        """ghost_divergence for the listed particles (the enclosed ones), its fit's nodes over the block's lanes as
        in ghost_velocity_lanes."""
        i, lane = wp.tid()
        p = index[i]
        bid = inside[p]
        if bid < 0:
            return
        if phi[p] <= -band:
            if lane == 0:
                div_u[p] = dtype(0.0)
            return
        xi = divergence_image(p, bid, lat, shapes, parts.d)
        m, rhs = scalar_sums(xi, lat, phi, parts.d, div_u, lane, wp.block_dim())
        part = packed_s()
        for a in range(nb):
            for c in range(nb):
                part[a * nb + c] = m[a, c]
            part[nb * nb + a] = rhs[a]
        total = wp.tile_sum(wp.tile(part, preserve_type=True))[0]
        if lane == 0:
            for a in range(nb):
                for c in range(nb):
                    m[a, c] = total[a * nb + c]
                rhs[a] = total[nb * nb + a]
            div_u[p] = (wp.inverse(m) * rhs)[0]

    @wp.func
    def listed_particle(t: int, index: wp.array(dtype=int)) -> int:
        """Thread t's particle: t over every particle (an empty ``index``), else the t-th listed one (the enclosed
        particles of fixed bodies, GhostVelocities.enclosed_index)."""
        if index.shape[0] > 0:
            return index[t]
        return t

    @rolled_kernel
    def ghost_remesh_carry(band: dtype, dt: dtype, phi: wp.array(dtype=dtype), inside: wp.array(dtype=int),
                           u_ops: wp.array(dtype=vec), parts: Particles, index: wp.array(dtype=int)):  # fmt: skip
        """numerics.ghost_remesh, before the remeshing: an enclosed particle within ``band`` of the surface carries
        its ghost velocity (u_ops, filled at the end of the step) and is displaced by it over the step, d = dt u_ghost
        (not by what it moved in the stages: its velocity at the step's start is the remeshed node's, which the
        interior forcing then drove to the body's), so that the remeshing's stencil sees the fluid's continuation
        instead of a kink; the interior forcing of the next step drives the node back to the body's velocity."""
        p = listed_particle(wp.tid(), index)
        if inside[p] < 0 or phi[p] <= -band:
            return
        ug = u_ops[p]
        parts.d[p] = dt * ug
        parts.u[p] = ug

    @rolled_kernel
    def ghost_remesh_carry_body(lat: Lattice, band: dtype, dt: dtype, shapes: BodyShapes, body_u: wp.array(dtype=vec),
                                body_w: wp.array(dtype=vec3), phi: wp.array(dtype=dtype), inside: wp.array(dtype=int),
                                u_ops: wp.array(dtype=vec), parts: Particles, index: wp.array(dtype=int)):  # fmt: skip
        """ghost_remesh_carry with numerics.ghost_remesh_displacement = "body": the band's ghost carries its ghost
        velocity but is displaced by the body's rigid velocity at it, d = dt u_body(x) (0 for a fixed body). The
        displacement by the ghost velocity (up to about 10 U at Re 100) is what blew up coarse lattices
        (docs/stability.md, "The ghost coupling on coarse lattices")."""
        p = listed_particle(wp.tid(), index)
        bid = inside[p]
        if bid < 0 or phi[p] <= -band:
            return
        x = lf.node_position(lf.lattice_coords(p, lat.n), lat.h) + parts.d[p]
        parts.d[p] = dt * rf.rigid_velocity(body_u[bid], body_w[bid], lf.min_image(x - shapes.center[bid], lat.box))
        parts.u[p] = u_ops[p]

    support = dtype(QUARTIC_SUPPORT)

    @rolled_kernel
    def ghost_remesh_density(lat: Lattice, offsets: wp.array(dtype=wp.vec3i), phi: wp.array(dtype=dtype),
                             inside: wp.array(dtype=int), index: wp.array(dtype=int),
                             drho0: wp.array(dtype=dtype)):  # fmt: skip
        """numerics.ghost_remesh, after the remeshing and the level set: an enclosed particle with no fluid node
        within the quartic's support (which the ghost density therefore leaves alone: the deep interior, and band
        nodes at a convex wall whose nearest fluid node is farther than 2.5 eps) takes the reference density
        (drho0 = 0). The carried ghosts scatter mass into such nodes at every remeshing; nothing else resets them,
        and their mass drifts without bound (the Galilean pair's fixed cylinder at d = 8 h: |drho0| = 7e2 rho0 by
        t = 0.094, then the carry scatters it into the fluid)."""
        p = listed_particle(wp.tid(), index)
        if inside[p] < 0:
            return
        cp = lf.lattice_coords(p, lat.n)
        for k in range(offsets.shape[0]):
            o = offsets[k]
            if phi[lf.neighbour_index(cp, o, lat.n)] > dtype(0.0):
                if wp.length(lf.offset_vector(o, lat.h)) * lat.inv_eps < support:
                    return
        drho0[p] = dtype(0.0)

    mat_d = wp.types.matrix((dim, dim), dtype)
    if stress_fit == "cubic":
        ns = nq + dim * (dim + 1) * (dim + 2) // 6  # and the third-degree monomials
        mat_s = wp.types.matrix((ns, ns), dtype)
        vec_s = wp.types.vector(ns, dtype)
        solve_s = spd_solver(ns, mat_s, vec_s, dtype)
        trad, tblock = dtype(CUBIC_TRACTION_RADIUS), CUBIC_TRACTION_BLOCK

        @wp.func
        def stress_basis(r: vec) -> vec_s:
            b = vec_s()
            bq = quad_basis(r)
            for i in range(nq):
                b[i] = bq[i]
            i = nq
            for a in range(dim):
                for c in range(a, dim):
                    for e in range(c, dim):
                        b[i] = r[a] * r[c] * r[e]
                        i += 1
            return b
    else:
        mat_s, vec_s, solve_s, stress_basis = mat_q, vec_q, solve_spd, quad_basis
        trad, tblock = dtype(TRACTION_RADIUS), TRACTION_BLOCK
    traction_nodes = tblock**dim

    @rolled_kernel
    def ghost_traction(lat: Lattice, mu: dtype, c0_sq: dtype, rho0: dtype, xb: wp.array(dtype=vec),
                       ub: wp.array(dtype=vec), area: wp.array(dtype=dtype), body_id: wp.array(dtype=int),
                       shapes: BodyShapes, phi: wp.array(dtype=dtype), parts: Particles, traction: wp.array(dtype=vec),
                       sums: wp.array2d(dtype=wp.vec3d)):  # fmt: skip
        """Traction sigma . n of the fluid at boundary point b, sigma = -p I + mu (grad u + grad u^T - 2/3 div u I),
        p = c0^2 (rho - rho0): grad u from the weighted least-squares fit u - u_wall = G r + r^T H r / 2 over the
        fluid particles within TRACTION_RADIUS h (``stress_fit = "cubic"``: with the cubic terms, within
        CUBIC_TRACTION_RADIUS h), rho from a linear fit; adds traction x area to sums[body, 0] and
        its torque about the body's centre to sums[body, 1]."""
        b = wp.tid()
        x0 = xb[b]
        bid = body_id[b]
        d = parts.d
        dist, nrm = ls.shape_geometry(x0, shapes, bid, lat.box)
        uw = ub[b]
        m = mat_s()
        r0 = vec_s()
        r1 = vec_s()
        r2 = vec_s()
        m1 = wp.outer(vec_b(), vec_b())
        rr = vec_b()
        base = fit_block_base(x0, lat.inv_h, tblock)
        for k in range(traction_nodes):
            q, r, w = fit_sample(base, k, tblock, x0, trad, lat, phi, d)
            if w > dtype(0.0):
                bq = stress_basis(r)
                m = m + w * wp.outer(bq, bq)
                y = parts.u[q] - uw
                r0 = r0 + (w * y[0]) * bq
                r1 = r1 + (w * y[1]) * bq
                if wp.static(dim == 3):
                    r2 = r2 + (w * y[2]) * bq
                bl = basis(r)
                m1 = m1 + w * wp.outer(bl, bl)
                ev = parts.eps_v[q]
                rr = rr + (w * (parts.drho0[q] - rho0 * ev) / (dtype(1.0) + ev)) * bl
        grad = mat_d()
        for a in range(dim):
            e = vec_s()
            e[a] = dtype(1.0)
            z = solve_s(m, e)  # grad[c, a] = (m^-1 rhs_c)[a] = z_a . rhs_c (m symmetric)
            grad[0, a] = wp.dot(z, r0) * lat.inv_h
            grad[1, a] = wp.dot(z, r1) * lat.inv_h
            if wp.static(dim == 3):
                grad[2, a] = wp.dot(z, r2) * lat.inv_h
        drho = (wp.inverse(m1) * rr)[0]
        div = wp.trace(grad)
        t = mu * ((grad + wp.transpose(grad)) * nrm) - (c0_sq * drho + dtype(2.0 / 3.0) * mu * div) * nrm
        traction[b] = t
        f = t * area[b]
        arm = lf.min_image(x0 - shapes.center[bid], lat.box)
        f3 = wp.vec3d()
        a3 = wp.vec3d()
        for a in range(dim):
            f3[a] = wp.float64(f[a])
            a3[a] = wp.float64(arm[a])
        wp.atomic_add(sums, bid, 0, f3)
        wp.atomic_add(sums, bid, 1, wp.cross(a3, f3))

    return named(ghost_velocity, ghost_divergence, ghost_velocity_lanes, ghost_divergence_lanes, ghost_traction,
                 ghost_remesh_carry, ghost_remesh_carry_body, ghost_remesh_density)
