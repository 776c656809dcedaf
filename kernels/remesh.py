"""M4' remeshing (Hieber & Koumoutsakos 2008, Eq. 16-17), periodic, in perturbation form.

Each particle scatters its mass and momentum to the 4^d nodes around it with tensor-product M4'
weights W_pj. Quantities are scattered divided by h^d, and mass as a perturbation about rho0:

    node_drho[j] = sum_p [ drho0_p W_pj + rho0 (W_pj - delta_pj) ]   = sum_p m_p W_pj / h^d - rho0
    node_mom[j]  = sum_p (rho0 + drho0_p) u_p W_pj                  = sum_p m_p u_p W_pj / h^d

Since every node is the home node of exactly one particle, sum_p delta_pj = 1 and the first line is
exact; but it is formed from small numbers only (W_pj - delta_pj is small for a particle near its
node and is computed without cancellation), so float32 keeps the density perturbation's precision.

Two finalisations, chosen per scene:

* ``m4p`` (plain, exactly conservative): rho_j = rho0 + node_drho[j], u_j = node_mom[j] / rho_j.
  Plain M4' weights sum to one over the nodes and conserve the moments of order 0, 1 and 2, so
  total mass and momentum are conserved to rounding.
* ``m4p-eq17`` (the paper's volume normalisation, Eq. 17): every quantity is divided by the
  scattered volume, node_dvol[j] = sum_p [eps_p W_pj + (W_pj - delta_pj)] = sum_p v_p W_pj / h^d - 1.
  Then rho_j - rho0 = sum_p (rho_p - rho0) v_p W_pj / sum_p v_p W_pj, so this variant scatters
  node_drho[j] = sum_p (drho0_p - rho0 eps_p) W_pj (= sum_p (rho_p - rho0) v_p W_pj / h^d, no cancellation)
  and rho_j - rho0 = node_drho / (1 + node_dvol). The velocity is the same as with plain weights (mass and
  momentum share the factor). Consistent, but total mass drifts when particle volumes do not tile space.

* ``lambda42`` and ``lambda42-eq17``: the two finalisations above with the kernel Lambda_{4,2} of Cottet,
  Etancelin, Perret & Weynans 2014 in place of M4': C2, support 3, 6^d nodes per particle; it conserves the moments
  up to the fourth, so remeshing a shear across the lattice adds no O(h^2) dispersion (M4' conserves them up to
  the second only). It reaches 3 cells from a particle's node where M4' reaches 2, for which the gather's block, the
  tiled scatter's tile and a slab's halo are built: the scatter only (the scene refuses the rest; the inflow/outflow
  image layers take one more, Scene.image_layers), in the same perturbation form (the home node's defect from
  smoothing_funcs.lambda42_defect0).

New particles sit on their nodes (d = 0) with v = h^d (eps_v = 0). The finalisation zeroes the node
buffers it has read, so the next scatter needs no separate clearing pass.
"""

from functools import cache

import warp as wp

from .arguments import named, pass_structs, rolled_kernel
from .neighbours import lattice_funcs
from .smoothing import smoothing_funcs

REMESH_SCHEMES = ("m4p", "m4p-eq17", "lambda42", "lambda42-eq17")
TILE_BOX = {2: (16, 8, 1), 3: (8, 4, 4)}
TILE_THREADS = 128
"""The box of particles (x, y, z) of one block of the tiled scatter (remesh_scatter_m4p_tiled): 128 threads; its
shared tile holds the nodes within two cells of it, 20 x 12 (2D) or 12 x 8 x 8 (3D)."""
FILTER_MASK_RAMP = 2.0  # [h] width over which a body-masked filter's mask rises from 0 to 1


def _kernel4(fn):
    return wp.kernel(fn, module="unique", enable_backward=False, module_options={"max_unroll": 4})


@cache
def remesh_kernels(dim: int, dtype, scheme: str, filter_momentum: bool = True, filter_order: int = 2,
                   filter_masked: bool = False, advance_clock: bool = False, eq17_masked: bool = False):
    """remesh_scatter_m4p and remesh_finalize for one configuration (cached). ``filter_masked``: the filter
    spares the nodes near bodies (remesh_finalize_filtered's mask arguments are read). ``eq17_masked`` (Eq. 17
    only): remesh_finalize takes a mask, and the nodes near bodies take the plain finalisation. ``advance_clock``: the
    scatter (or gather) also advances the device clock of time-dependent effects by ``clock_dt`` (one thread: no
    launch of its own; the remeshing does not read the clock)."""
    if scheme not in REMESH_SCHEMES:
        raise ValueError(f"remesh scheme must be one of {REMESH_SCHEMES}, got {scheme!r}")
    eq17 = scheme in ("m4p-eq17", "lambda42-eq17")
    wide = scheme.startswith("lambda42")  # Lambda_{4,2}: 6 nodes per axis, the scatter and the finalisations only
    width = 6 if wide else 4  # the stencil's nodes per axis, from base = floor(delta) - lo
    lo = 2 if wide else 1
    if filter_order not in (2, 4):
        raise ValueError(f"filter order must be 2 or 4, got {filter_order}")
    # symmetric, conservative 1D filters: transfer 1 - sin^2(kh/2) (order 2) or 1 - sin^4(kh/2) (order 4);
    # both remove the odd-even mode, the fourth-order one barely touches resolved scales
    fw5 = (0.0, 0.25, 0.5, 0.25, 0.0) if filter_order == 2 else (-1.0 / 16, 4.0 / 16, 10.0 / 16, 4.0 / 16, -1.0 / 16)
    lf = lattice_funcs(dim, dtype)
    sf = smoothing_funcs(dtype)
    vec = lf.vec
    vec4 = wp.types.vector(4, dtype)
    vecw = wp.types.vector(width, dtype)  # one axis's weights (vec4 for M4')
    args = pass_structs(dim, dtype)
    Lattice, Particles = args.Lattice, args.Particles
    NodeSums, FilterMask = args.NodeSums, args.FilterMask

    rows5 = 5 ** (dim - 1)  # the rows of five nodes along x of the 5^d block around a node (the gather, the filter)

    @wp.func
    def block_row(row: int) -> wp.vec3i:
        """The y and z offsets (x = 0) of row ``row`` of the 5^d block from the block's centre: rows along x, y
        fastest, then z, so node i of the row, offset (i - 2, y, z), is lattice_funcs.block_node(i + 5 row, 5) - 2."""
        oz = 0
        if wp.static(dim == 3):
            oz = row // 5 - 2
        return wp.vec3i(0, row % 5 - 2, oz)

    @wp.func
    def row_index(c: wp.vec3i, o: wp.vec3i, n: wp.vec3i) -> int:
        """The y and z part of the lattice index of the row o (block_row) around node c: lattice_funcs'
        neighbour_index_any(c, o + (i - 2, 0, 0), n) is x_i plus this, x_0 = wrap_any(c[0] - 2, n[0]) and each
        next x one more, wrapped to 0 at n[0] (next_x): the walk takes two integer remainders per row (one in 2D)
        and one for the block's x_0, none per node."""
        ry = lf.wrap_any(c[1] + o[1], n[1])
        if wp.static(dim == 3):
            ry = ry + n[1] * lf.wrap_any(c[2] + o[2], n[2])
        return n[0] * ry

    @wp.func
    def next_x(x: int, n: int) -> int:
        """The wrapped x of the next node of a row."""
        if x + 1 == n:
            return 0
        return x + 1

    @wp.func
    def clear_nodes(nodes: NodeSums, j: int):
        nodes.drho[j] = dtype(0.0)
        nodes.mom[j] = vec()
        if wp.static(eq17):
            nodes.dvol[j] = dtype(0.0)

    @wp.func
    def axis_weights(delta: dtype):
        """Base offset, the 4 M4' (6 Lambda_{4,2}) weights of one axis, the home node's slot (or -1) and its
        defect."""
        base = int(0)
        if wp.isfinite(delta):  # a non-finite displacement scatters NaN near home, never out of bounds
            base = int(wp.floor(wp.clamp(delta, dtype(-1.0e6), dtype(1.0e6)))) - lo
        w = vecw()
        for a in range(width):
            if wp.static(wide):
                w[a] = sf.lambda42_offset(base + a, delta)
            else:
                w[a] = sf.m4p_offset(base + a, delta)
        home = -base
        if home < 0 or home > width - 1:
            home = -1
        if wp.static(wide):
            return base, w, home, sf.lambda42_defect0(delta)
        return base, w, home, sf.m4p_defect0(delta)

    @wp.func
    def home_defect(ex: dtype, ey: dtype, ez: dtype) -> dtype:
        """prod_k (1 + e_k) - 1 without cancellation."""
        t = ex + ey + ex * ey
        if wp.static(dim == 3):
            t = t + ez + t * ez
        return t

    @wp.func
    def particle_weights(dp: vec):
        """The particle's 4^d (6^d) stencil from its displacement dp (in h): base offset, the weights of each axis,
        the home node's slot per axis (or -1) and the home node's W - 1."""
        bx, wx, hx, ex = axis_weights(dp[0])
        by, wy, hy, ey = axis_weights(dp[1])
        bz = int(0)
        wz = vecw()
        wz[0] = dtype(1.0)
        hz = int(0)
        ez = dtype(0.0)
        if wp.static(dim == 3):
            bz, wz, hz, ez = axis_weights(dp[2])
        return wp.vec3i(bx, by, bz), wx, wy, wz, wp.vec3i(hx, hy, hz), home_defect(ex, ey, ez)

    @wp.func
    def node_share(w: dtype, w_minus_delta: dtype, dr: dtype, ev: dtype, mom: vec, rho0: dtype):
        """What a particle (density perturbation dr, volume strain ev, momentum mom per h^d) gives a node of weight
        w: (to node_drho, to node_mom, to node_dvol), Eq. 16 (and 17)."""
        if wp.static(eq17):
            return (dr - rho0 * ev) * w, w * mom, ev * w + w_minus_delta
        return dr * w + rho0 * w_minus_delta, w * mom, dtype(0.0)

    @_kernel4
    def remesh_scatter_m4p(lat: Lattice, rho0: dtype, parts: Particles, nodes: NodeSums,
                           clock: wp.array(dtype=wp.float64), clock_dt: wp.float64):  # fmt: skip
        """Scatter mass, momentum (and for Eq. 17 volume) to the 4^d nearest nodes (Eq. 16); Lambda_{4,2}: 6^d."""
        p = wp.tid()
        if wp.static(advance_clock):
            if p == 0:
                clock[0] = clock[0] + clock_dt
        cp = lf.lattice_coords(p, lat.n)
        dr = parts.drho0[p]
        mom = (rho0 + dr) * parts.u[p]
        ev = parts.eps_v[p]
        base, wx, wy, wz, home, home_w_minus_delta = particle_weights(parts.d[p] * lat.inv_h)
        nz = 1
        if wp.static(dim == 3):
            nz = width
        home_seen = bool(False)
        for c in range(nz):
            for b in range(width):
                wyz = wy[b] * wz[c]
                for a in range(width):
                    w = wx[a] * wyz
                    j = lf.neighbour_index_any(cp, base + wp.vec3i(a, b, c), lat.n)
                    w_minus_delta = w
                    if a == home[0] and b == home[1] and c == home[2]:
                        w_minus_delta = home_w_minus_delta
                        home_seen = True
                    to_drho, to_mom, to_dvol = node_share(w, w_minus_delta, dr, ev, mom, rho0)
                    wp.atomic_add(nodes.mom, j, to_mom)
                    wp.atomic_add(nodes.drho, j, to_drho)
                    if wp.static(eq17):
                        wp.atomic_add(nodes.dvol, j, to_dvol)
        if not home_seen:
            # a particle displaced by two cells or more (Lambda_{4,2}: three): its home node still owes the -delta_pj
            if wp.static(eq17):
                wp.atomic_add(nodes.dvol, p, dtype(-1.0))
            else:
                wp.atomic_add(nodes.drho, p, -rho0)

    # the tiled scatter: a block of TILE_BOX particles (a box of the lattice) adds its shares to a shared-memory
    # tile of the nodes they can reach, then adds the tile to the lattice: (tile nodes x quantities) / 128 atomics per
    # particle instead of quantities x 4^d (3D: 30 instead of 320 with Eq. 17, 24 instead of 256 without)
    tbx, tby, tbz = TILE_BOX[dim]
    nbx, nby, nbz = tbx + 4, tby + 4, (tbz + 4 if dim == 3 else 1)  # the nodes within two cells of the box
    tile_nodes = nbx * nby * nbz
    tile_threads = tbx * tby * tbz
    quantities = 1 + dim + (1 if eq17 else 0)  # drho, mom, (dvol)
    vecq = wp.types.vector(quantities, dtype)

    @wp.func
    def add_share(nodes: NodeSums, j: int, to_drho: dtype, to_mom: vec, to_dvol: dtype):
        wp.atomic_add(nodes.mom, j, to_mom)
        wp.atomic_add(nodes.drho, j, to_drho)
        if wp.static(eq17):
            wp.atomic_add(nodes.dvol, j, to_dvol)

    @_kernel4
    def remesh_scatter_m4p_tiled(lat: Lattice, rho0: dtype, parts: Particles, nodes: NodeSums,
                                 clock: wp.array(dtype=wp.float64), clock_dt: wp.float64):  # fmt: skip
        """remesh_scatter_m4p by blocks (launch_tiled, dim = the blocks of TILE_BOX particles covering the lattice,
        block_dim = their count): a particle displaced less than one cell per axis adds its 4^d shares to the
        block's shared-memory tile of the nodes within two cells of the box (tile_scatter_add), a particle
        displaced further adds them to the lattice itself as remesh_scatter_m4p does; then the block's threads add
        the tile's nonzero nodes to the lattice (wrapped periodically). The same sums in another order: equal to
        the scatter to rounding. Thread l takes the box's particles l, l + block_dim, ... (one each on CUDA; all of
        them with one thread per block, the CPU without warp.config.enable_cpu_blocks)."""
        blk, lane = wp.tid()
        n = lat.n
        blocks_x = (n[0] + tbx - 1) // tbx
        blocks_y = (n[1] + tby - 1) // tby
        corner = wp.vec3i(tbx * (blk % blocks_x), tby * ((blk // blocks_x) % blocks_y),
                          tbz * (blk // (blocks_x * blocks_y)))
        tile = wp.tile_zeros(dtype=vecq, shape=tile_nodes, storage="shared")
        nz = 1
        if wp.static(dim == 3):
            nz = 4
        for q in range(lane, tile_threads, wp.block_dim()):
            lc = wp.vec3i(q % tbx, (q // tbx) % tby, q // (tbx * tby))
            cp = corner + lc
            inside = cp[0] < n[0] and cp[1] < n[1]
            if wp.static(dim == 3):
                inside = inside and cp[2] < n[2]
            p = int(0)
            dr = dtype(0.0)
            ev = dtype(0.0)
            mom = vec()
            base = wp.vec3i(-1, -1, 0)
            wx = vec4()
            wy = vec4()
            wz = vec4()
            home = wp.vec3i(-1, -1, -1)
            home_w_minus_delta = dtype(0.0)
            near = bool(False)
            if inside:
                p = cp[0] + n[0] * (cp[1] + n[1] * cp[2])
                if wp.static(advance_clock):
                    if p == 0:
                        clock[0] = clock[0] + clock_dt
                dr = parts.drho0[p]
                mom = (rho0 + dr) * parts.u[p]
                ev = parts.eps_v[p]
                base, wx, wy, wz, home, home_w_minus_delta = particle_weights(parts.d[p] * lat.inv_h)
                near = base[0] >= -2 and base[0] <= -1 and base[1] >= -2 and base[1] <= -1
                if wp.static(dim == 3):
                    near = near and base[2] >= -2 and base[2] <= -1
            home_seen = bool(False)
            for c in range(nz):
                for b in range(4):
                    wyz = wy[b] * wz[c]
                    for a in range(4):
                        share = vecq()
                        k = int(0)
                        if inside:
                            w = wx[a] * wyz
                            w_minus_delta = w
                            if a == home[0] and b == home[1] and c == home[2]:
                                w_minus_delta = home_w_minus_delta
                                home_seen = True
                            to_drho, to_mom, to_dvol = node_share(w, w_minus_delta, dr, ev, mom, rho0)
                            if near:
                                o = lc + base + wp.vec3i(a + 2, b + 2, c + 2)
                                if wp.static(dim == 2):
                                    o = wp.vec3i(o[0], o[1], 0)
                                k = o[0] + nbx * (o[1] + nby * o[2])
                                share[0] = to_drho
                                for e in range(dim):
                                    share[1 + e] = to_mom[e]
                                if wp.static(eq17):
                                    share[1 + dim] = to_dvol
                            else:
                                add_share(nodes, lf.neighbour_index_any(cp, base + wp.vec3i(a, b, c), n), to_drho,
                                          to_mom, to_dvol)  # fmt: skip
                        wp.tile_scatter_add(tile, k, share, inside and near)  # every thread of the block takes part
            if inside and not home_seen:  # as in remesh_scatter_m4p: a particle two cells or more from home
                if wp.static(eq17):
                    wp.atomic_add(nodes.dvol, p, dtype(-1.0))
                else:
                    wp.atomic_add(nodes.drho, p, -rho0)
        for k in range(lane, tile_nodes, wp.block_dim()):
            v = tile[k]
            nonzero = bool(False)
            for e in range(quantities):
                if v[e] != dtype(0.0):
                    nonzero = True
            if nonzero:
                o = wp.vec3i(k % nbx - 2, (k // nbx) % nby - 2, k // (nbx * nby) - 2)
                if wp.static(dim == 2):
                    o = wp.vec3i(o[0], o[1], 0)
                to_mom = vec()
                for e in range(dim):
                    to_mom[e] = v[1 + e]
                to_dvol = dtype(0.0)
                if wp.static(eq17):
                    to_dvol = v[1 + dim]
                add_share(nodes, lf.neighbour_index_any(corner, o, n), v[0], to_mom, to_dvol)

    @wp.func
    def gather_weight(k: int, delta: dtype) -> dtype:
        """The weight the scatter gives the node k steps from a particle's home (0 outside its 4 nodes): the
        same M4' evaluation, so that gather and scatter differ only in the order of the sums."""
        base = int(0)
        if wp.isfinite(delta):
            base = int(wp.floor(wp.clamp(delta, dtype(-1.0e6), dtype(1.0e6)))) - 1
        else:
            return delta  # NaN in, NaN out (as the scatter spreads it)
        if k < base or k > base + 3:
            return dtype(0.0)
        return sf.m4p_offset(k, delta)

    @rolled_kernel
    def remesh_gather_m4p(lat: Lattice, rho0: dtype, parts: Particles, nodes: NodeSums,
                          clock: wp.array(dtype=wp.float64), clock_dt: wp.float64):  # fmt: skip
        """The scatter's sums (Eq. 16), formed per node from the particles of the 5^d nodes around it: no
        atomics, a fixed order of summation, so CUDA runs are reproducible bit for bit. Exact for displacements
        under one cell (the scene's max_displacement is at most 0.5 h); the scatter handles any displacement."""
        j = wp.tid()
        if wp.static(advance_clock):
            if j == 0:
                clock[0] = clock[0] + clock_dt
        cj = lf.lattice_coords(j, lat.n)
        acc_drho = dtype(0.0)
        acc_dvol = dtype(0.0)
        acc_mom = vec()
        x0 = lf.wrap_any(cj[0] - 2, lat.n[0])
        for row in range(rows5):
            oyz = block_row(row)
            r = row_index(cj, oyz, lat.n)
            x = x0
            for i in range(5):
                o = wp.vec3i(i - 2, oyz[1], oyz[2])
                p = x + r
                x = next_x(x, lat.n[0])
                dp = parts.d[p] * lat.inv_h
                # node j sits -o steps from particle p's home node
                w = gather_weight(-o[0], dp[0]) * gather_weight(-o[1], dp[1])
                if wp.static(dim == 3):
                    w = w * gather_weight(-o[2], dp[2])
                w_minus_delta = w
                if o[0] == 0 and o[1] == 0 and o[2] == 0:
                    ez = dtype(0.0)
                    if wp.static(dim == 3):
                        ez = sf.m4p_defect0(dp[2])
                    w_minus_delta = home_defect(sf.m4p_defect0(dp[0]), sf.m4p_defect0(dp[1]), ez)
                if w != dtype(0.0) or w_minus_delta != dtype(0.0):
                    dr = parts.drho0[p]
                    ev = dtype(0.0)
                    if wp.static(eq17):
                        ev = parts.eps_v[p]
                    to_drho, to_mom, to_dvol = node_share(w, w_minus_delta, dr, ev, (rho0 + dr) * parts.u[p], rho0)
                    acc_mom += to_mom
                    acc_drho += to_drho
                    if wp.static(eq17):
                        acc_dvol += to_dvol
        nodes.drho[j] = acc_drho
        nodes.mom[j] = acc_mom
        if wp.static(eq17):
            nodes.dvol[j] = acc_dvol

    @wp.func
    def new_particle(parts: Particles, j: int, u: vec, dr: dtype):
        """The new particle j on its node (d = 0, eps_v = 0) with velocity u and density perturbation dr."""
        parts.u[j] = u
        parts.drho0[j] = dr
        parts.d[j] = vec()
        parts.eps_v[j] = dtype(0.0)

    @wp.func
    def filter_mask(phi: dtype, lo: dtype, inv_width: dtype) -> dtype:
        """The masked filter's weight of a node: 0 within lo of a body, rising linearly to 1 over 1 / inv_width."""
        return wp.clamp((phi - lo) * inv_width, dtype(0.0), dtype(1.0))

    @rolled_kernel
    def remesh_finalize(rho0: dtype, nodes: NodeSums, mask: FilterMask, parts: Particles):
        """New particles on the nodes: density and velocity from the scattered sums (Eq. 17); the sums are
        cleared for the next scatter.

        Masked Eq. 17 (``eq17_masked``; the mask is read only then): with m_j = clamp((phi_j - lo) inv_width, 0, 1),
        0 inside and near the bodies, the node's volume normalisation is m_j dvol_j, so
        rho_j - rho0 = (node_drho + (1 - m_j) rho0 dvol_j) / (1 + m_j dvol_j): Eq. 17 where m = 1, the plain
        (mass-conserving) finalisation where m = 0 (node_drho + rho0 dvol is the plain scatter's sum)."""
        j = wp.tid()
        dr = nodes.drho[j]
        if wp.static(eq17):
            dv = nodes.dvol[j]
            if wp.static(eq17_masked):
                m = filter_mask(mask.phi[j], mask.lo, mask.inv_width)
                dr = dr + (dtype(1.0) - m) * rho0 * dv
                dv = m * dv
            dr = dr / (dtype(1.0) + dv)
            new_particle(parts, j, nodes.mom[j] / ((rho0 + dr) * (dtype(1.0) + dv)), dr)
        else:
            new_particle(parts, j, nodes.mom[j] / (rho0 + dr), dr)
        clear_nodes(nodes, j)

    fw_edge, fw_next, fw_mid = dtype(fw5[0]), dtype(fw5[1]), dtype(fw5[2])

    @wp.func
    def filter_weight(a: int) -> dtype:
        if a == 2:
            return fw_mid
        if a == 1 or a == 3:
            return fw_next
        return fw_edge

    @rolled_kernel
    def remesh_finalize_filtered(lat: Lattice, rho0: dtype, nodes: NodeSums, mask: FilterMask, parts: Particles):
        """As remesh_finalize, with the scattered mass, momentum (and volume) filtered first by the tensor
        product of (1/4, 1/2, 1/4) (second order, the paper's) or (-1, 4, 10, 4, -1)/16 (fourth order):
        conservative (the weights sum to one over every node and every source), and both remove the
        odd-even lattice mode that the centred operators do not see.

        Masked (``filter_masked``; the mask is read only then): with m_j = clamp((phi_j - lo) inv_width, 0, 1),
        0 inside and near the bodies, the filter is
        applied in exchange form, f'_j = f_j + m_j sum_q w_(q-j) m_q (f_q - f_j). Every pair exchanges
        equal and opposite amounts (w is symmetric), so total mass, momentum and volume stay conserved to
        rounding; a node with m = 0 neither changes nor feeds its neighbours, and where m = 1 over the
        stencil it is the plain filter (the weights sum to one)."""
        j = wp.tid()
        cj = lf.lattice_coords(j, lat.n)
        dr_plain = nodes.drho[j]
        mom_plain = nodes.mom[j]
        dv_plain = dtype(0.0)
        if wp.static(eq17):
            dv_plain = nodes.dvol[j]
        dr = dtype(0.0)
        dv = dtype(0.0)
        mom = vec()
        x0 = lf.wrap_any(cj[0] - 2, lat.n[0])
        for row in range(rows5):
            o = block_row(row)
            r = row_index(cj, o, lat.n)
            x = x0
            wy = filter_weight(o[1] + 2)
            wz = dtype(1.0)
            if wp.static(dim == 3):
                wz = filter_weight(o[2] + 2)
            for i in range(5):
                w = filter_weight(i) * wy
                if wp.static(dim == 3):
                    w = w * wz
                q = x + r
                x = next_x(x, lat.n[0])
                if wp.static(filter_masked):
                    w = w * filter_mask(mask.phi[q], mask.lo, mask.inv_width)
                    dr += w * (nodes.drho[q] - dr_plain)
                    mom += w * (nodes.mom[q] - mom_plain)
                    if wp.static(eq17):
                        dv += w * (nodes.dvol[q] - dv_plain)
                else:
                    dr += w * nodes.drho[q]
                    mom += w * nodes.mom[q]
                    if wp.static(eq17):
                        dv += w * nodes.dvol[q]
        if wp.static(filter_masked):
            m_j = filter_mask(mask.phi[j], mask.lo, mask.inv_width)
            dr = dr_plain + m_j * dr
            mom = mom_plain + m_j * mom
            dv = dv_plain + m_j * dv
        if wp.static(not filter_momentum):  # filter the density only; the velocity is the plain remeshed one
            mom = mom_plain
            dr_u = dr_plain
            dv_u = dv_plain
        else:
            dr_u = dr
            dv_u = dv
        if wp.static(eq17):
            u_new = mom / ((rho0 + dr_u / (dtype(1.0) + dv_u)) * (dtype(1.0) + dv_u))
            new_particle(parts, j, u_new, dr / (dtype(1.0) + dv))
        else:
            new_particle(parts, j, mom / (rho0 + dr_u), dr)

    @rolled_kernel
    def remesh_clear(nodes: NodeSums):
        clear_nodes(nodes, wp.tid())

    @_kernel4
    def interpolate_m4p(lat: Lattice, d: wp.array(dtype=vec), node_f: wp.array(dtype=dtype), f: wp.array(dtype=dtype)):
        """f_p = sum_j node_f[j] M4'(x_p - X_j): node-to-particle interpolation, the adjoint of the scatter."""
        p = wp.tid()
        cp = lf.lattice_coords(p, lat.n)
        base, wx, wy, wz, home, home_w_minus_delta = particle_weights(d[p] * lat.inv_h)
        nz = 1
        if wp.static(dim == 3):
            nz = 4
        acc = dtype(0.0)
        for c in range(nz):
            for b in range(4):
                for a in range(4):
                    j = lf.neighbour_index_any(cp, base + wp.vec3i(a, b, c), lat.n)
                    acc = acc + wx[a] * wy[b] * wz[c] * node_f[j]
        f[p] = acc

    # the kernels, and the node sums' functions (the tests' references of the block walks build on them)
    found = named(remesh_scatter_m4p, remesh_scatter_m4p_tiled, remesh_gather_m4p, remesh_finalize,
                  remesh_finalize_filtered, remesh_clear, interpolate_m4p, gather_weight, home_defect, node_share,
                  new_particle, filter_weight, filter_mask, eq17=eq17, filter_masked=filter_masked,
                  eq17_masked=eq17_masked, wide=wide)
    if wide:  # the tiled scatter, the gather and the interpolation are written for the 4 nodes of M4' (never built)
        found.remesh_scatter_m4p_tiled = found.remesh_gather_m4p = found.interpolate_m4p = None
    return found
