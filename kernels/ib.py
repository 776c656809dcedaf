"""Immersed boundary by direct forcing (Hieber & Koumoutsakos 2008, Eq. 20-25).

Per RK stage, after the momentum right-hand side rhs_p is known, the stage would produce the tentative
velocity u*_p = base_p + c rhs_p (base = u_n, or u_n + dt sum_s b_s k_s in the last stage of a scheme
with an accumulator; c = a_{s+1} dt, or b_last dt in the last stage). The forcing makes the velocity at
every boundary point X_b equal to the body velocity after the stage:

    1. interpolate   u*_b = sum_p v_p u*_p W_bp / V_b,    V_b = sum_p v_p W_bp
    2. force         f_b = (u_desired_b - u*_b) / c      (the paper's f_b = u_desired/dt plus the
                                                           interpolated f_p = -u/dt - rhs/rho)
    3. spread        rhs_p += sum_b f_b dV_b W_bp / V_b
    4. advance       the stage update then uses rhs_p with the forcing included.

W_bp = prod_k delta((X_b - x_p)_k / h), delta = M4' (the paper's) or Peskin's four-point delta
(numerics.ib_kernel), over the particles whose home nodes are in the 5^d block around X_b (4^d for the kernel
support plus one layer for their displacement), and dV_b = (surface element) * h.
Interpolation and spreading are adjoint in the inner products weighted by v_p and dV_b, and spreading
conserves the total force: sum_p v_p f_p = sum_b dV_b f_b exactly. Several passes (``iterations``)
re-interpolate with the forcing already spread (multi-direct forcing), since the kernels of neighbouring
boundary points overlap. The force the fluid exerts on the body is -rho0 sum_b f_b dV_b, accumulated per
step with the RK weights b_s.

Each pass over the boundary points comes in two forms that compute the same sums: one thread per point walking its
5^d block (``ib_interpolate``, ``ib_spread``; the CPU's, whose backend runs one thread), and the block's nodes
spread over threads (``ib_interpolate_lanes``: a block of LANES threads per point and a tile reduction;
``ib_spread_lanes``: one thread per (point, node) pair; CUDA's). A scene has a few tens to a few hundred points, so
a thread-per-point launch on a GPU is a few tens of threads, each walking 25 or 125 nodes in series, each node a
chain of dependent global loads; spread over lanes, each thread takes one node (2D) or up to four (3D).
``ImmersedBodies`` picks them (``Simulation(ib_lanes=...)``; docs/performance.md). For fixed bodies a third form,
``ib_stage_fused`` (``Simulation(ib_fused=True)``), runs a stage's interior forcing, its passes and the interior
forcing again in one block, the phases ordered by the block's barriers instead of by separate launches.
"""

from functools import cache

import warp as wp

from .arguments import named, pass_structs, rolled_kernel
from .neighbours import lattice_funcs
from .rigid import rigid_funcs
from .smoothing import smoothing_funcs
from .swimmer import swimmer_geometry_kernels

FUSED_THREADS = 256
"""Threads of the block of ``ib_stage_fused`` (one block per stage)."""
FUSED_POINTS = 512
"""The most boundary points ``ib_stage_fused`` serves (its shared tile of the points' sums)."""
FUSED_PAIRS = 8192
"""The most (point, node) pairs ``ib_stage_fused`` serves: 32 rounds of its block per phase. Its one block runs on
one multiprocessor, so a body with many more pairs (the sphere scene: 452 points x 125 nodes) keeps the separate
launches, which spread them over the card."""
LANES = 32
"""Threads per boundary point of ``ib_interpolate_lanes`` (its launch's block_dim): one warp. The 25 nodes of a 2D
block take one round (7 lanes idle), the 125 of a 3D block four (the last with 29 of 32 lanes busy: 98% of the
lanes used); a block of one warp reduces by register shuffles alone (Warp's tile_sum takes that path when the
block is one warp), where a wider block would leave most of a 2D block's lanes idle and add a reduction across
warps through shared memory."""


@cache
def ib_stencil_funcs(dim: int, dtype, delta: str = "m4p"):
    """The boundary point's stencil (the 5^d block of home nodes around it: the kernel's 4^d plus one layer for
    the particles' displacement) and the tensor weight W_bp."""
    if delta not in ("m4p", "peskin4"):
        raise ValueError(f"IB delta function must be 'm4p' or 'peskin4', got {delta!r}")
    lf = lattice_funcs(dim, dtype)
    sf = smoothing_funcs(dtype)
    vec = lf.vec
    delta_1d = sf.m4p if delta == "m4p" else sf.peskin4

    @wp.func
    def stencil_base(xb: vec, inv_h: dtype) -> wp.vec3i:
        c = wp.vec3i(0, 0, 0)
        for a in range(dim):
            c[a] = int(wp.floor(xb[a] * inv_h)) - 2
        return c

    @wp.func
    def stencil_node(base: wp.vec3i, row: int, i: int, n: wp.vec3i):
        """Node i of row ``row`` of the block (x along a row; rows y fastest, then z: node i + 5 row of the block in
        lattice_funcs.block_node's order) and the lattice index of its particle. The passes walk a row as a loop
        of its own, of five: the CUDA compiler unrolls it and issues the row's loads together (one loop over the
        whole block stays rolled, a load latency per node, in launches of a few tens of threads)."""
        cq = base + wp.vec3i(i, row % 5, row // 5)
        return cq, lf.neighbour_index_any(cq, wp.vec3i(0, 0, 0), n)

    @wp.func
    def weight(xb: vec, c: wp.vec3i, dq: vec, h: dtype, inv_h: dtype) -> dtype:
        """Tensor weight (M4' or Peskin's delta) between the boundary point and the particle of (unwrapped) node c."""
        r = xb - lf.node_position(c, h) - dq
        w = dtype(1.0)
        for a in range(dim):
            w = w * delta_1d(r[a] * inv_h)
        return w

    return named(stencil_base, stencil_node, weight, rows=5 ** (dim - 1))


@cache
def ib_normalise_kernels(dim: int, dtype, delta: str = "m4p"):
    """The row sums r_b = (A 1)_b of the forcing operator A = interpolation o spreading, and the surface elements
    scaled by 1 / r_b (``numerics.ib_normalise``; r_b bounded below by 0.1 for points that carry no surface).

    One direct-forcing pass multiplies the slip at the boundary points by (I - A); the passes converge only if
    the eigenvalues of A lie in (0, 2), and in one pass where they are near 1. Measured (host eigenvalues,
    docs/method.md): the cylinder at h = 0.078 d has lambda_max(A) = 0.98 with M4' but 0.38 with Peskin's delta
    (each pass removes only 38% of the slip); the 3D swimmer at h = L/88, thinner than 2 h over much of its length,
    has points of opposite faces sharing nodes, r_b up to 2.5 and lambda_max = 2.1-2.5 with M4': every pass
    amplifies the slip. Scaled by 1 / r_b (the row sums of the scaled operator are 1): lambda_max = 1.00 for the
    cylinder with either delta, 1.41 for the swimmer with M4'."""
    args = pass_structs(dim, dtype)
    Lattice, Particles, vec = args.Lattice, args.Particles, args.vec
    sf = ib_stencil_funcs(dim, dtype, delta)

    @wp.func
    def point_volume(x: vec, lat: Lattice, parts: Particles) -> dtype:
        base = sf.stencil_base(x, lat.inv_h)
        vol = dtype(0.0)
        for row in range(sf.rows):
            for i in range(5):
                cq, q = sf.stencil_node(base, row, i, lat.n)
                vol += sf.weight(x, cq, parts.d[q], lat.h, lat.inv_h) * (dtype(1.0) + parts.eps_v[q])
        return vol

    @rolled_kernel
    def ib_unit_spread(lat: Lattice, xb: wp.array(dtype=vec), dvb: wp.array(dtype=dtype), parts: Particles,
                       g: wp.array(dtype=dtype)):  # fmt: skip
        """g_p += dV_b W_bp / V_b: the spreading of a unit force at every point."""
        b = wp.tid()
        x = xb[b]
        s = dvb[b] / (point_volume(x, lat, parts) * wp.pow(lat.h, dtype(dim)))
        base = sf.stencil_base(x, lat.inv_h)
        for row in range(sf.rows):
            for i in range(5):
                cq, q = sf.stencil_node(base, row, i, lat.n)
                w = sf.weight(x, cq, parts.d[q], lat.h, lat.inv_h)
                if w != dtype(0.0):
                    wp.atomic_add(g, q, w * s)

    @rolled_kernel
    def ib_unit_gather(lat: Lattice, xb: wp.array(dtype=vec), dvb: wp.array(dtype=dtype), parts: Particles,
                       g: wp.array(dtype=dtype), row_sum: wp.array(dtype=dtype),
                       dvb_eff: wp.array(dtype=dtype)):  # fmt: skip
        """r_b = sum_p v_p W_bp g_p / V_b and dV_b,eff = dV_b / max(r_b, 0.1)."""
        b = wp.tid()
        x = xb[b]
        base = sf.stencil_base(x, lat.inv_h)
        vol = dtype(0.0)
        r = dtype(0.0)
        for row in range(sf.rows):
            for i in range(5):
                cq, q = sf.stencil_node(base, row, i, lat.n)
                vw = sf.weight(x, cq, parts.d[q], lat.h, lat.inv_h) * (dtype(1.0) + parts.eps_v[q])
                vol += vw
                r += vw * g[q]
        r = r / vol
        row_sum[b] = r
        dvb_eff[b] = dvb[b] / wp.max(r, dtype(0.1))

    return ib_unit_spread, ib_unit_gather


@cache
def ib_band_kernels(dim: int, dtype, delta: str = "m4p"):
    """numerics.ib_interior_depth for moving rigid bodies, once per step after the level set: the surface forcing's
    reach, sum_b W_bp dV_b / h^d (particles on their nodes; the host's ImmersedBodies.surface_reach for fixed
    bodies), and the enclosed particles that the interior forcing leaves to the surface forcing, those within the
    depth (phi >= -depth) that the surface forcing reaches by at least ``band_reach``."""
    args = pass_structs(dim, dtype)
    Lattice, vec = args.Lattice, args.vec
    sf = ib_stencil_funcs(dim, dtype, delta)

    @rolled_kernel
    def ib_surface_reach(lat: Lattice, xb: wp.array(dtype=vec), dvb: wp.array(dtype=dtype),
                         reach: wp.array(dtype=dtype)):  # fmt: skip
        """reach_p += W_bp dV_b / h^d over the 4^d nodes about point b."""
        b = wp.tid()
        x = xb[b]
        s = dvb[b] / wp.pow(lat.h, dtype(dim))
        base = sf.stencil_base(x, lat.inv_h)
        for row in range(sf.rows):
            for i in range(5):
                cq, q = sf.stencil_node(base, row, i, lat.n)
                w = sf.weight(x, cq, vec(), lat.h, lat.inv_h)
                if w != dtype(0.0):
                    wp.atomic_add(reach, q, w * s)

    @wp.kernel(module="unique", enable_backward=False)
    def mark_free_band(inside: wp.array(dtype=int), phi: wp.array(dtype=dtype), reach: wp.array(dtype=dtype),
                       depth: dtype, band_reach: dtype, free_band: wp.array(dtype=int)):  # fmt: skip
        """free_band_p = 1 for an enclosed particle with phi >= -depth and reach >= band_reach, else 0."""
        p = wp.tid()
        free = 0
        if inside[p] >= 0 and phi[p] >= -depth and reach[p] >= band_reach:
            free = 1
        free_band[p] = free

    return ib_surface_reach, mark_free_band


# numerics.ib_enclosed_rate = "volume": the slots of BodyMotion.volume_sums (bodies, VOLUME_SLOTS) vec3d
VS_MASS = wp.constant(0)  # (sum of rho0 v over the enclosed particles, 0, 0)
VS_MOMENTUM = wp.constant(1)  # sum of rho0 v u over them after remeshing
VS_RAW = wp.constant(2)  # the step's RK-weighted rate sum_p rho0 v du_p/dt (unscaled)
VS_CAPTURE = wp.constant(3)  # its part from the particles enclosed since the last step
VS_START = wp.constant(4)  # P at the step's start, rho0 V_b times the enclosed mean velocity
VS_END = wp.constant(5)  # P at the end of the last step
VS_CAPTURE_MEAN = wp.constant(6)  # the captures' rate averaged over half a lattice spacing of the body's motion
VS_SCALE = wp.constant(7)  # (rho0 V_b / mass, 1 - a, a): a, this step's weight in the captures' average
VS_JUMP = wp.constant(8)  # the rate that each stage adds: (P_start - P_end) / dt - the averaged captures
VS_VOLUME = wp.constant(9)  # (the body's volume V_b, 0, 0); 0 for a wall: the paper's rate (scale 1, no step term)
VOLUME_SLOTS = 10
VOLUME_SUMMED = 4  # slots 0-3 are sums over the particles (over the ranks too, before each update)


@cache
def volume_rate_kernels(dim: int, dtype):
    """numerics.ib_enclosed_rate = "volume", once per step after the level set: the enclosed particles' mass and
    momentum per body (``enclosed_sums``), then each body's rate terms of the step (``volume_rate_update``).

    The enclosed momentum is P = rho0 V_b u_S, V_b the body's exact volume and u_S the mass-weighted mean
    velocity of the particles it encloses: a particle that enters or leaves the set at the body's velocity does
    not change P (a sharp count would jump by rho0 v u_b), and P(0) = 0 for fluid at rest. Within a step the set
    is fixed, so each stage's rate is rho0 V_b / M times the particles' rates; between steps P jumps by
    P_start - P_end (the remeshing and the set's change), added as a rate over the step. The captured particles'
    own rates (a particle driven from the fluid's velocity to the body's in the step it is enclosed) are counted
    at once and re-added averaged over the time the body's surface moves half a lattice spacing, tau = h /
    (2 (|u_b| + |w| R)): the same impulse, without the spike of each capture."""
    args = pass_structs(dim, dtype)
    Particles, vec, vec3 = args.Particles, args.vec, wp.types.vector(3, dtype)
    rf = rigid_funcs(dim, dtype)

    @wp.kernel(module="unique", enable_backward=False)
    def enclosed_sums(inside: wp.array(dtype=int), parts: Particles, mass0: wp.float64,
                      sums: wp.array2d(dtype=wp.vec3d)):  # fmt: skip
        """sums[b, VS_MASS].x += rho0 v_p, sums[b, VS_MOMENTUM] += rho0 v_p u_p for each particle p of body b."""
        p = wp.tid()
        bid = inside[p]
        if bid < 0:
            return
        m = mass0 * (wp.float64(1.0) + wp.float64(parts.eps_v[p]))
        wp.atomic_add(sums, bid, VS_MASS, wp.vec3d(m, wp.float64(0.0), wp.float64(0.0)))
        wp.atomic_add(sums, bid, VS_MOMENTUM, m * rf.to3d(parts.u[p]))

    @wp.kernel(module="unique", enable_backward=False)
    def volume_rate_update(sums: wp.array2d(dtype=wp.vec3d), body_u: wp.array(dtype=vec),
                           body_w: wp.array(dtype=vec3), radius: wp.array(dtype=dtype), rho0: wp.float64,
                           dt: wp.float64, h: wp.float64, fresh: int):  # fmt: skip
        """Body b: the last step's P_end and averaged captures, this step's P_start, scale and jump; the sums of
        the next step cleared. ``fresh`` (a state just made or set): no last step to close, P_end = P_start."""
        b = wp.tid()
        zero = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
        mass = sums[b, VS_MASS][0]
        vb = sums[b, VS_VOLUME][0]
        scale = wp.float64(0.0)
        p_start = zero
        if mass > wp.float64(0.0):
            scale = rho0 * vb / mass
            p_start = scale * sums[b, VS_MOMENTUM]
        p_end = p_start
        c_mean = zero
        if fresh == 0:  # a last step to close: its P_end and the average with its captures (weight a_prev)
            p_end = sums[b, VS_START] + (sums[b, VS_SCALE][0] * dt) * sums[b, VS_RAW]
            a_prev = sums[b, VS_SCALE][2]
            c_mean = (wp.float64(1.0) - a_prev) * sums[b, VS_CAPTURE_MEAN] + a_prev * sums[b, VS_CAPTURE]
        w = body_w[b]
        speed = wp.length(rf.to3d(body_u[b])) + wp.length(wp.vec3d(wp.float64(w[0]), wp.float64(w[1]),
                                                                  wp.float64(w[2]))) * wp.float64(radius[b])
        a = wp.min(wp.float64(1.0), wp.float64(2.0) * dt * speed / h)  # this step's weight in the average
        if vb == wp.float64(0.0):  # a wall: the paper's rate, each particle's own, nothing added
            scale = wp.float64(1.0)
            p_start = zero
            p_end = zero
            c_mean = zero
            a = wp.float64(1.0)
        sums[b, VS_MASS] = zero
        sums[b, VS_MOMENTUM] = zero
        sums[b, VS_RAW] = zero
        sums[b, VS_CAPTURE] = zero
        sums[b, VS_START] = p_start
        sums[b, VS_END] = p_end
        sums[b, VS_CAPTURE_MEAN] = c_mean
        sums[b, VS_SCALE] = wp.vec3d(scale, wp.float64(1.0) - a, a)
        sums[b, VS_JUMP] = (p_start - p_end) / dt - (wp.float64(1.0) - a) * c_mean

    return enclosed_sums, volume_rate_update


@cache
def ib_kernels(dim: int, dtype, *, first: bool, last: bool, accumulate: bool, moving: bool = False,
               couple: bool = False, swimmer: bool = False, band: bool = False, body_rate: bool = False,
               volume_rate: bool = False, delta: str = "m4p"):  # fmt: skip
    """ib_interpolate / ib_spread / ib_interior for one place in the RK scheme (cached), and the two passes over the
    boundary points with the stencil's nodes spread over threads, ib_interpolate_lanes / ib_spread_lanes (the
    module's docstring; ``nodes``: 5^d, the pairs per point of ib_spread_lanes).

    ``moving``: bodies that move (warp_rsph/rigid.py): the interior forcing drives the enclosed particles to
    u + w x r (r from the body centre) and also accumulates the rate of change of the enclosed momentum
    (``interior_dp``, weighted like the force). ``couple`` (free bodies): the kernels also write the unweighted
    force of the stage (``stage_acc`` per boundary point; ``stage_sum`` per body: interior force, torque, rate of
    change of enclosed momentum and angular momentum) for the body equations. ``swimmer`` (a free, moving body;
    warp_rsph/swimmer_motion.py): the enclosed particles are driven to the velocity of the nearest midline segment
    moving rigidly, and the stage also sums the enclosed mass (slot 4 of ``stage_sum``). ``delta``: the
    one-dimensional factor of the interpolation/spreading weight, "m4p" (M4', the paper's, with negative lobes
    at 1 < |s| < 2) or "peskin4" (Peskin's positive four-point delta; numerics.ib_kernel). ``band`` (moving rigid
    bodies with numerics.ib_interior_depth): the enclosed particles marked in ``free_band`` are left to the surface
    forcing, and the second call of a stage adds their momentum rate, rho0 v du/dt after the surface forcing, to the
    enclosed momentum's. ``body_rate`` (moving rigid bodies, numerics.ib_enclosed_rate = "body"): a particle that
    was enclosed by the same body at the last step (``prev_inside``) also counts the remeshing's change of its
    velocity, rho0 v (u_n - u_prev) / dt (``prev_u``: its velocity at the end of the last step, which the last
    stage's second call keeps), so that its rates over the step add up to its change from where the last step left
    it, not from where the remeshing put it. ``volume_rate`` (moving rigid bodies, numerics.ib_enclosed_rate =
    "volume"): every enclosed particle's rate is scaled by rho0 V_b / M and a captured one's counted once more
    (``volume_dp``), and thread 0 of the first call adds each body's step term (volume_rate_kernels)."""
    if (band or body_rate or volume_rate) and (swimmer or not moving):
        raise ValueError("ib_kernels: band, body_rate and volume_rate serve moving rigid bodies")
    if body_rate and volume_rate:
        raise ValueError("ib_kernels: one enclosed rate, body_rate or volume_rate")
    if swimmer:
        moving = couple = True
    args = pass_structs(dim, dtype)
    Lattice, Particles, StageWork, vec = args.Lattice, args.Particles, args.StageWork, args.vec
    BoundaryPoints, StageForcing, Enclosed = args.BoundaryPoints, args.StageForcing, args.Enclosed
    lf = lattice_funcs(dim, dtype)
    rf = rigid_funcs(dim, dtype)
    sf = ib_stencil_funcs(dim, dtype, delta)
    nearest_segment = swimmer_geometry_kernels(dim, dtype).nearest_segment if swimmer else None
    nodes = 5**dim  # the stencil block's nodes
    sums = wp.types.vector(dim + 1, dtype)

    @wp.func
    def tentative_velocity(q: int, co: StageForcing, parts: Particles, work: StageWork) -> vec:
        """The velocity particle q would have after the stage without the forcing: base_q + c rhs_q."""
        un = parts.u[q]
        if wp.static(not first):
            un = work.u0[q]
        if wp.static(last and accumulate):
            un = un + co.dt * work.acc_u[q]
        return un

    @wp.func
    def point_forcing(b: int, vol: dtype, us: vec, lat: Lattice, co: StageForcing, first_pass: int,
                      pts: BoundaryPoints):  # fmt: skip
        """Step 2 at boundary point b from its stencil sums vol = V_b and us = sum_p v_p u*_p W_bp: strength_b, the
        body force accumulator and (``couple``) the stage's unweighted force of the point."""
        f = (pts.ub[b] - us / vol) / co.c
        pts.strength[b] = f * (pts.dvb[b] / (vol * wp.pow(lat.h, dtype(dim))))
        contribution = (-co.rho0 * co.b_weight * pts.dvb[b]) * f
        if wp.static(first):
            if first_pass == 1:
                pts.force_acc[b] = contribution
            else:
                pts.force_acc[b] = pts.force_acc[b] + contribution
        else:
            pts.force_acc[b] = pts.force_acc[b] + contribution
        if wp.static(couple):
            fb = (-co.rho0 * pts.dvb[b]) * f
            if first_pass == 1:
                pts.stage_acc[b] = fb
            else:
                pts.stage_acc[b] = pts.stage_acc[b] + fb

    @rolled_kernel
    def ib_interpolate(lat: Lattice, co: StageForcing, first_pass: int, pts: BoundaryPoints, parts: Particles,
                       work: StageWork):  # fmt: skip
        """Steps 1-2 at boundary point b: strength_b = f_b dV_b / V_b and the body force accumulator; with
        ``couple`` also the unweighted force of the fluid on the body from this point, -rho0 dV_b f_b, summed over
        the passes of the stage."""
        b = wp.tid()
        x = pts.xb[b]
        base = sf.stencil_base(x, lat.inv_h)
        vol = dtype(0.0)
        us = vec()
        for row in range(sf.rows):
            for i in range(5):
                cq, q = sf.stencil_node(base, row, i, lat.n)
                w = sf.weight(x, cq, parts.d[q], lat.h, lat.inv_h)
                if w != dtype(0.0):
                    vw = w * (dtype(1.0) + parts.eps_v[q])
                    un = tentative_velocity(q, co, parts, work)
                    vol += vw
                    us += vw * (un + co.c * work.dudt[q])
        point_forcing(b, vol, us, lat, co, first_pass, pts)

    @rolled_kernel
    def ib_interpolate_lanes(lat: Lattice, co: StageForcing, first_pass: int, pts: BoundaryPoints,
                             parts: Particles, work: StageWork):  # fmt: skip
        """ib_interpolate with the block's nodes spread over the lanes of a block per point (launch_tiled, dim =
        [points], block_dim = LANES): lane l takes nodes k = l, l + block_dim, ... (k = i + 5 row, the thread
        version's order), a tile sum gives V_b and sum_p v_p u*_p W_bp, lane 0 writes what ib_interpolate writes.
        Equal to it to rounding (the order of the additions differs); with block_dim 1 (the CPU without
        warp.config.enable_cpu_blocks) one lane walks the nodes in the thread version's order."""
        b, lane = wp.tid()
        x = pts.xb[b]
        base = sf.stencil_base(x, lat.inv_h)
        part = sums()  # (V_b, sum_p v_p u*_p W_bp) of this lane's nodes
        for k in range(lane, nodes, wp.block_dim()):
            cq, q = sf.stencil_node(base, k // 5, k % 5, lat.n)
            w = sf.weight(x, cq, parts.d[q], lat.h, lat.inv_h)
            if w != dtype(0.0):
                vw = w * (dtype(1.0) + parts.eps_v[q])
                un = tentative_velocity(q, co, parts, work)
                vu = vw * (un + co.c * work.dudt[q])
                part[0] = part[0] + vw
                for a in range(dim):
                    part[a + 1] = part[a + 1] + vu[a]
        total = wp.tile_sum(wp.tile(part, preserve_type=True))[0]  # every lane takes part (a block-wide step)
        if lane == 0:
            us = vec()
            for a in range(dim):
                us[a] = total[a + 1]
            point_forcing(b, total[0], us, lat, co, first_pass, pts)

    @rolled_kernel
    def ib_spread(lat: Lattice, pts: BoundaryPoints, parts: Particles, work: StageWork):
        """Step 3: dudt_p += strength_b W_bp for the particles around boundary point b."""
        b = wp.tid()
        x = pts.xb[b]
        base = sf.stencil_base(x, lat.inv_h)
        s = pts.strength[b]
        for row in range(sf.rows):
            for i in range(5):
                cq, q = sf.stencil_node(base, row, i, lat.n)
                w = sf.weight(x, cq, parts.d[q], lat.h, lat.inv_h)
                if w != dtype(0.0):
                    wp.atomic_add(work.dudt, q, w * s)

    @rolled_kernel
    def ib_spread_lanes(lat: Lattice, pts: BoundaryPoints, parts: Particles, work: StageWork):
        """ib_spread with one thread per (point, node) pair (dim = points x 5^d; thread t: point t // 5^d, node
        t % 5^d in the thread version's order): the same atomic adds, in another order on a GPU (in the same one
        on the CPU, whose backend runs the threads in order)."""
        t = wp.tid()
        b = t // nodes
        k = t - b * nodes
        x = pts.xb[b]
        cq, q = sf.stencil_node(sf.stencil_base(x, lat.inv_h), k // 5, k % 5, lat.n)
        w = sf.weight(x, cq, parts.d[q], lat.h, lat.inv_h)
        if w != dtype(0.0):
            wp.atomic_add(work.dudt, q, w * pts.strength[b])

    @wp.func
    def swimmer_velocity(x: vec, bodies: Enclosed, box: vec) -> vec:
        """The velocity of the swimmer's nearest midline segment moving rigidly at x, u_k + t (u_k+1 - u_k) +
        w_seg e_z x (x - q), w_seg = (r_k+1 - r_k) x (u_k+1 - u_k) / |r_k+1 - r_k|^2 (q: the segment's nearest
        point)."""
        ns = nearest_segment(x, bodies.mid_x, box)
        k = int(ns[0])
        t = dtype(ns[2])
        a = lf.min_image(bodies.mid_x[k] - x, box)
        ab = lf.min_image(bodies.mid_x[k + 1] - bodies.mid_x[k], box)
        du = bodies.mid_u[k + 1] - bodies.mid_u[k]
        wseg = (ab[0] * du[1] - ab[1] * du[0]) / (ab[0] * ab[0] + ab[1] * ab[1])
        rq = -(a + t * ab)  # x - q
        ub = bodies.mid_u[k] + t * du
        ub[0] = ub[0] - wseg * rq[1]
        ub[1] = ub[1] + wseg * rq[0]
        return ub

    @wp.func
    def remesh_rate(p: int, bid: int, vol: dtype, co: StageForcing, bodies: Enclosed, parts: Particles,
                    work: StageWork) -> vec:  # fmt: skip
        """numerics.ib_enclosed_rate = "body": rho0 v (u_n - u_prev) / dt for a particle the same body enclosed at
        the last step (u_n: its velocity at the step's start), else 0."""
        out = vec()
        if bodies.prev_inside[p] == bid:
            un = parts.u[p]
            if wp.static(not first):
                un = work.u0[p]
            out = (co.rho0 * vol / co.dt) * (un - bodies.prev_u[p])
        return out

    @wp.func
    def volume_dp(p: int, bid: int, dp: vec, co: StageForcing, bodies: Enclosed) -> vec:
        """numerics.ib_enclosed_rate = "volume": a particle's rate dp into the body's sums (unscaled, and as a
        capture if the body did not enclose it at the last step); returns what the stage counts, rho0 V_b / M dp,
        plus dp again for a capture (volume_rate_kernels)."""
        dp3 = rf.to3d(dp)
        wp.atomic_add(bodies.volume_sums, bid, VS_RAW, wp.float64(co.b_weight) * dp3)
        out = dtype(bodies.volume_sums[bid, VS_SCALE][0]) * dp
        if bodies.prev_inside[p] != bid:
            wp.atomic_add(bodies.volume_sums, bid, VS_CAPTURE, wp.float64(co.b_weight) * dp3)
            out = out + dtype(bodies.volume_sums[bid, VS_SCALE][1]) * dp  # (1 - a): the rest is in the average
        return out

    @wp.func
    def free_band_rate(bid: int, dp: vec, r: vec, co: StageForcing, bodies: Enclosed):
        """A free band particle's rate of momentum into the enclosed momentum's sums (as interior_one's dp)."""
        wp.atomic_add(bodies.interior_dp, bid, co.b_weight * dp)
        if wp.static(couple):
            dp3 = rf.to3d(dp)
            wp.atomic_add(bodies.stage_sum, bid, 2, dp3)
            wp.atomic_add(bodies.stage_sum, bid, 3, wp.cross(rf.to3d(r), dp3))

    @wp.func
    def interior_one(p: int, lat: Lattice, co: StageForcing, first_call: int, bodies: Enclosed, parts: Particles,
                     work: StageWork):  # fmt: skip
        """ib_interior's work for particle p."""
        bid = bodies.inside[p]
        if bid < 0:
            return
        un = tentative_velocity(p, co, parts, work)
        ub = bodies.body_u[bid]
        r = vec()
        if wp.static(moving):
            x = lf.node_position(lf.lattice_coords(p, lat.n), lat.h) + parts.d[p]
            r = lf.min_image(x - bodies.body_x[bid], lat.box)
            if wp.static(swimmer):
                ub = swimmer_velocity(x, bodies, lat.box)
            else:
                ub = rf.rigid_velocity(ub, bodies.body_w[bid], r)
        vol = dtype(0.0)
        if wp.static(swimmer):  # the swimmer's particle volume as h h (1 + eps_v) [h]
            vol = lat.h * lat.h * (dtype(1.0) + parts.eps_v[p])
            if wp.static(dim == 3):
                vol = vol * lat.h
        else:
            vol = wp.pow(lat.h, dtype(dim)) * (dtype(1.0) + parts.eps_v[p])
        if wp.static(band):
            if bodies.free_band[p] != 0:
                if first_call == 0:  # the surface forcing is spread: the particle's whole rate of momentum
                    dp = (co.rho0 * vol) * work.dudt[p]
                    if wp.static(body_rate):
                        dp = dp + remesh_rate(p, bid, vol, co, bodies, parts, work)
                        if wp.static(last):
                            bodies.prev_u[p] = un + co.c * work.dudt[p]
                    if wp.static(volume_rate):
                        dp = volume_dp(p, bid, dp, co, bodies)
                    free_band_rate(bid, dp, r, co, bodies)
                return
        f = (ub - (un + co.c * work.dudt[p])) / co.c
        work.dudt[p] = work.dudt[p] + f
        wp.atomic_add(bodies.interior_force, bid, (-co.rho0 * co.b_weight * vol) * f)
        if wp.static(moving):
            dp = vec()
            if first_call == 1:
                dp = (co.rho0 * vol / co.c) * (ub - un)
                if wp.static(body_rate):
                    dp = dp + remesh_rate(p, bid, vol, co, bodies, parts, work)
                if wp.static(volume_rate):
                    dp = volume_dp(p, bid, dp, co, bodies)
                wp.atomic_add(bodies.interior_dp, bid, co.b_weight * dp)
            elif wp.static(body_rate and last):
                bodies.prev_u[p] = ub  # where this step leaves it
            if wp.static(couple):
                fp = rf.to3d((-co.rho0 * vol) * f)
                r3 = rf.to3d(r)
                wp.atomic_add(bodies.stage_sum, bid, 0, fp)
                wp.atomic_add(bodies.stage_sum, bid, 1, wp.cross(r3, fp))
                if first_call == 1:
                    if wp.static(swimmer):
                        wp.atomic_add(bodies.stage_sum, bid, 4,
                                      wp.vec3d(wp.float64(co.rho0 * vol), wp.float64(0.0), wp.float64(0.0)))
                    dp3 = rf.to3d(dp)
                    wp.atomic_add(bodies.stage_sum, bid, 2, dp3)
                    wp.atomic_add(bodies.stage_sum, bid, 3, wp.cross(r3, dp3))

    @wp.func
    def volume_jump(co: StageForcing, bodies: Enclosed):
        """numerics.ib_enclosed_rate = "volume": each body's step term (VS_JUMP) into its enclosed rate."""
        for b in range(bodies.volume_sums.shape[0]):
            jump = bodies.volume_sums[b, VS_JUMP]
            wp.atomic_add(bodies.interior_dp, b, co.b_weight * rf.from3d(jump))
            if wp.static(couple):
                wp.atomic_add(bodies.stage_sum, b, 2, jump)

    @rolled_kernel
    def ib_interior(lat: Lattice, co: StageForcing, first_call: int, bodies: Enclosed, parts: Particles,
                    work: StageWork, index: wp.array(dtype=int)):  # fmt: skip
        """Particles inside a body (phi < 0) are forced to the body's velocity u_b: f_p = (u_b - u*_p) / c.

        Launched over every particle with an empty ``index``, or over a list of particles (``index``, ascending:
        fixed bodies' enclosed particles, warp_rsph/bodies.py); the threads of the others return at once.

        The surface forcing alone leaves the enclosed fluid free to circulate (driven by body forces or by
        the smoothed boundary); the level set identifies the enclosed particles. Moving bodies: u_b = u + w x r
        (r from the body centre; the swimmer: its midline's velocity), and the first of the two calls of a stage
        also accumulates the rate of change of the enclosed momentum, rho0 v (u_b - u_n) / c: the force on the body
        is the forcing plus that rate (paper Sec. 3.3)."""
        p = wp.tid()
        if index.shape[0] > 0:
            p = index[p]
        interior_one(p, lat, co, first_call, bodies, parts, work)
        if wp.static(volume_rate):  # moving bodies launch over every particle: thread 0 exists
            if first_call == 1 and wp.tid() == 0 and bodies.volume_jump_here == 1:
                volume_jump(co, bodies)

    @wp.func
    def pair_weight(t: int, lat: Lattice, pts: BoundaryPoints, parts: Particles):
        """Pair t of the (point, node) pairs: the point b = t // nodes, the node's particle q and W_bq (the order of
        ib_spread_lanes)."""
        b = t // nodes
        k = t - b * nodes
        x = pts.xb[b]
        cq, q = sf.stencil_node(sf.stencil_base(x, lat.inv_h), k // 5, k % 5, lat.n)
        return b, q, sf.weight(x, cq, parts.d[q], lat.h, lat.inv_h)

    @rolled_kernel
    def ib_stage_fused(lat: Lattice, co: StageForcing, passes: int, points: int, bodies: Enclosed,
                       pts: BoundaryPoints, parts: Particles, work: StageWork, index: wp.array(dtype=int)):  # fmt: skip
        """A stage's whole forcing in one block (launch_tiled, dim = 1, block_dim = FUSED_THREADS) for fixed bodies
        with at most FUSED_POINTS boundary points: the interior forcing of the listed enclosed particles
        (``index``), ``passes`` times interpolation (the (point, node) pairs over the threads, each point's sums in a
        shared tile), the points' forcing, the spreading, then the interior forcing again; the block's barriers
        (those of tile_scatter_add) order the phases, where the separate launches (ib_interior,
        ib_interpolate_lanes, ib_spread_lanes) are ordered by the stream. The same terms as those launches, summed
        in another order: equal to rounding."""
        blk, lane = wp.tid()
        nt = wp.block_dim()
        acc = wp.tile_zeros(dtype=sums, shape=FUSED_POINTS, storage="shared")
        zero = sums()
        for t in range(lane, index.shape[0], nt):
            interior_one(index[t], lat, co, 1, bodies, parts, work)
        wp.tile_scatter_add(acc, 0, zero, False)  # a barrier: the interior's du/dt before the interpolation
        pairs = points * nodes
        rounds = (pairs + nt - 1) // nt  # the same count in every thread: tile_scatter_add is block-wide
        slots = (FUSED_POINTS + nt - 1) // nt
        for it in range(passes):
            for r in range(rounds):
                t = lane + r * nt
                share = sums()
                b = int(0)
                add = bool(False)
                if t < pairs:
                    b, q, w = pair_weight(t, lat, pts, parts)
                    if w != dtype(0.0):
                        vw = w * (dtype(1.0) + parts.eps_v[q])
                        vu = vw * (tentative_velocity(q, co, parts, work) + co.c * work.dudt[q])
                        share[0] = vw
                        for a in range(dim):
                            share[a + 1] = vu[a]
                        add = True
                wp.tile_scatter_add(acc, b, share, add)
            first_pass = int(0)
            if it == 0:
                first_pass = 1
            for b in range(lane, points, nt):
                total = acc[b]
                us = vec()
                for a in range(dim):
                    us[a] = total[a + 1]
                point_forcing(b, total[0], us, lat, co, first_pass, pts)
            wp.tile_scatter_add(acc, 0, zero, False)  # a barrier: every strength before the spreading
            for r in range(rounds):
                t = lane + r * nt
                if t < pairs:
                    b, q, w = pair_weight(t, lat, pts, parts)
                    if w != dtype(0.0):
                        wp.atomic_add(work.dudt, q, w * pts.strength[b])
            for r in range(slots):  # the tile back to zero for the next pass (x - x = 0 exactly); a barrier
                b = lane + r * nt
                v = sums()
                if b < FUSED_POINTS:
                    v = -acc[b]
                wp.tile_scatter_add(acc, b, v, b < FUSED_POINTS)
        for t in range(lane, index.shape[0], nt):
            interior_one(index[t], lat, co, 0, bodies, parts, work)

    return named(ib_interpolate, ib_spread, ib_interpolate_lanes, ib_spread_lanes, ib_interior, ib_stage_fused,
                 nodes=nodes, body_rate=body_rate, volume_rate=volume_rate)


@cache
def body_force_kernel(dim: int, dtype):
    vec = wp.types.vector(dim, dtype)

    @wp.kernel(module="unique", enable_backward=False)
    def reduce_body_force(body_id: wp.array(dtype=int), force_acc: wp.array(dtype=vec),
                          forces: wp.array2d(dtype=wp.float64)):  # fmt: skip
        """forces[body, axis] = sum over the body's boundary points of the accumulated force."""
        b = wp.tid()
        f = force_acc[b]
        for a in range(dim):
            wp.atomic_add(forces, body_id[b], a, wp.float64(f[a]))

    return reduce_body_force
