"""The argument structs that the particle passes share (cached per dimension and scalar type).

A pass over the particles (the SPH operators, the immersed boundary, remeshing, the level set) takes the lattice
it runs on, the particle state and the solver's work arrays of the stage as three structs rather than as long
positional lists, so that a launch cannot pair a value with the wrong parameter:

    Lattice     the periodic lattice and its neighbour search (offset table, or hash grid and its points)
    Particles   the particle state (lattice order)
    StageWork   the solver's per-stage work arrays

``Solver.lattice_args``, ``Solver.particle_args`` and ``Solver.work_args`` fill them. Every other pass takes one
struct of its own, declared here too (``pass_structs``; the float64 ones of the body equations at module level),
so that all launch arguments are declared in one place. ``rolled_kernel`` and ``named`` are the kernel
factories' shared plumbing.
"""

from functools import cache
from types import SimpleNamespace

import warp as wp


def rolled_kernel(fn):
    """A kernel of its own module whose loops stay rolled (max_unroll = 1): the neighbour and stencil loops run over
    tens to hundreds of entries, and unrolled nested loops compile for minutes on the CPU."""
    return wp.kernel(fn, module="unique", enable_backward=False, module_options={"max_unroll": 1})


def named(*items, **values) -> SimpleNamespace:
    """The Warp functions, kernels and structs ``items`` under their Python names, plus ``values``."""
    def name(item):
        return item.cls.__name__ if hasattr(item, "cls") else item.func.__name__  # a struct; a function or kernel

    return SimpleNamespace(**{name(item): item for item in items}, **values)


@cache
def pass_structs(dim: int, dtype):
    vec = wp.types.vector(dim, dtype)
    vec3 = wp.types.vector(3, dtype)

    @wp.struct
    class Lattice:
        """n: nodes per axis (1 beyond dim); h, inv_h: spacing and its inverse [length, 1/length]; inv_eps: 1 / the
        kernel width; box: the periodic box [length]; offsets: the neighbour offset table (lattice search; empty
        for the hash grid); linear: each offset's shift of the lattice index, q - p, for a particle whose node is
        at least linear_margin nodes from every face (where no offset wraps); empty: no such shortcut; grid,
        points: the hash grid and its points (hash-grid search; 0 and empty otherwise)."""

        n: wp.vec3i
        h: dtype
        inv_h: dtype
        inv_eps: dtype
        box: vec
        offsets: wp.array(dtype=wp.vec3i)
        linear: wp.array(dtype=int)
        linear_margin: int
        grid: wp.uint64
        points: wp.array(dtype=vec3)

    @wp.struct
    class Particles:
        """d: displacement from the home node [length]; u: velocity [length/time]; drho0: density perturbation at
        the start of the step [mass/length^dim]; eps_v: volume strain [-]."""

        d: wp.array(dtype=vec)
        u: wp.array(dtype=vec)
        drho0: wp.array(dtype=dtype)
        eps_v: wp.array(dtype=dtype)

    @wp.struct
    class StageWork:
        """div_u: <div u> of the stage [1/time]; dudt: the momentum right-hand side [length/time^2]; u0: the
        velocity at the start of the step (schemes of several stages); acc_d, acc_u, acc_e: the RK accumulators
        sum_s b_s k_s of d, u and eps_v (schemes that need them; empty otherwise); B, rho_pert: the correction
        matrix and density perturbation rho - rho0 of each particle, kept by eval_divergence for eval_momentum_rhs
        where the solver reuses them (sph_kernels' ``reuse_sums``; empty otherwise); rho0: the rest density."""

        div_u: wp.array(dtype=dtype)
        dudt: wp.array(dtype=vec)
        u0: wp.array(dtype=vec)
        acc_d: wp.array(dtype=vec)
        acc_u: wp.array(dtype=vec)
        acc_e: wp.array(dtype=dtype)
        B: wp.array(dtype=wp.types.matrix((dim, dim), dtype))
        rho_pert: wp.array(dtype=dtype)
        rho0: dtype

    # --- the SPH passes (kernels/sph.py) --------------------------------------------------------------------------

    @wp.struct
    class Momentum:
        """What eval_momentum_rhs reads beside the particles: div_u of the stage [1/time] and the output dudt;
        rho0, c0_sq, mu: rest density, sound speed squared, dynamic viscosity (0 when off); body_force [length/time^2];
        sponge = (x_start, 1 / length, sigma, U) and sponge_ramp [time] of the absorbing layer; clock: the device
        time of the step's start (float64, one element); walls, wall_u: the walls the viscous stencil reflects
        across, (axis, 2 x position in node units, -), and their velocities; B, rho_pert: eval_divergence's
        (StageWork) where the solver reuses them, else empty."""

        div_u: wp.array(dtype=dtype)
        B: wp.array(dtype=wp.types.matrix((dim, dim), dtype))
        rho_pert: wp.array(dtype=dtype)
        rho0: dtype
        c0_sq: dtype
        mu: dtype
        body_force: vec
        sponge: wp.types.vector(4, dtype)
        sponge_ramp: dtype
        clock: wp.array(dtype=wp.float64)
        walls: wp.array(dtype=wp.vec3i)
        wall_u: wp.array(dtype=vec)
        dudt: wp.array(dtype=vec)

    @wp.struct
    class Operators:
        """eval_operators' fields f (scalar) and u (vector), and its outputs grad f, div u and lap u."""

        f: wp.array(dtype=dtype)
        u: wp.array(dtype=vec)
        grad_f: wp.array(dtype=vec)
        div_u: wp.array(dtype=dtype)
        lap_u: wp.array(dtype=vec)

    @wp.struct
    class NodeStencil:
        """The first RK stage's pair weights (lattice neighbours): right after remeshing every particle sits on its
        node with volume h^d, so grad W, the PSE weights and the correction matrix depend on the offset only.
        offsets: the offset table's entries within the kernel's support (in the table's order); linear: their
        lattice-index shifts (Lattice.linear; empty: none); g, eta: their
        g_pq and eta_pq; b_inv = B^-1, b_inv_t = B^-T / eps; lap_scale = 2 d / (eps^2 sum_q eta_pq |r / eps|^2).
        Made by node_stencil_table (kernels/sph.py) from the same functions and sums as the general pass, so that
        both give the same floating-point values."""

        offsets: wp.array(dtype=wp.vec3i)
        linear: wp.array(dtype=int)
        g: wp.array(dtype=vec)
        eta: wp.array(dtype=dtype)
        b_inv: wp.types.matrix((dim, dim), dtype)
        b_inv_t: wp.types.matrix((dim, dim), dtype)
        lap_scale: dtype

    @wp.struct
    class NeighbourList:
        """list_neighbours' radius [length] and outputs: count[p] and the first neighbours.shape[1] of them."""

        radius: dtype
        count: wp.array(dtype=int)
        neighbours: wp.array2d(dtype=int)

    # --- remeshing (kernels/remesh.py) ----------------------------------------------------------------------------

    @wp.struct
    class NodeSums:
        """Per node, divided by h^d: drho, the mass perturbation; mom, the momentum; dvol, the volume minus h^d
        (Eq. 17 only; else empty)."""

        drho: wp.array(dtype=dtype)
        mom: wp.array(dtype=vec)
        dvol: wp.array(dtype=dtype)

    @wp.struct
    class FilterMask:
        """The masked filter's mask (effects.filter_body_band): phi, the nodes' level set; 0 within lo of a body,
        rising linearly to 1 over 1 / inv_width [length]."""

        phi: wp.array(dtype=dtype)
        lo: dtype
        inv_width: dtype

    # --- the immersed boundary (kernels/ib.py) and the level set (kernels/levelset.py) ----------------------------

    @wp.struct
    class BoundaryPoints:
        """xb: positions X_b (lattice-relative) [length]; ub: desired velocities [length/time]; dvb: the surface
        elements the forcing uses [length^dim]; strength: f_b dV_b / V_b of the last pass; force_acc: the body
        force accumulator (RK-weighted); stage_acc: the unweighted force of the stage (free bodies; else empty)."""

        xb: wp.array(dtype=vec)
        ub: wp.array(dtype=vec)
        dvb: wp.array(dtype=dtype)
        strength: wp.array(dtype=vec)
        force_acc: wp.array(dtype=vec)
        stage_acc: wp.array(dtype=vec)

    @wp.struct
    class StageForcing:
        """rho0: rest density; c: the stage's coefficient of the right-hand side (u* = base + c rhs) [time];
        b_weight: the stage's RK weight b_s; dt: the step [time]."""

        rho0: dtype
        c: dtype
        b_weight: dtype
        dt: dtype

    @wp.struct
    class Enclosed:
        """The bodies as the interior forcing sees them. inside: the body that holds particle p, or -1; body_u,
        body_w, body_x: each body's velocity, angular velocity and centre (lattice-relative); interior_force: the
        RK-weighted interior forcing per body; moving bodies also: interior_dp, the RK-weighted rate of change of
        the enclosed momentum, and stage_sum (free bodies: interior force, torque, rate of change of the enclosed
        momentum and of its moment, [the swimmer:] enclosed mass); the swimmer: mid_x, mid_u, its midline;
        moving rigid bodies with numerics.ib_interior_depth: free_band, 1 for an enclosed particle left to the surface
        forcing; with numerics.ib_enclosed_rate = "body": prev_inside (inside at the last step) and prev_u (an
        enclosed particle's velocity at the end of the last step, before the remeshing); with "volume": prev_inside
        and volume_sums (bodies, VOLUME_SLOTS), the per-body sums and state of that rate (kernels/ib.py), with
        volume_jump_here 1 on the one rank that adds the bodies' step terms (rank 0; the sums over ranks follow)."""

        inside: wp.array(dtype=int)
        body_u: wp.array(dtype=vec)
        body_w: wp.array(dtype=vec3)
        body_x: wp.array(dtype=vec)
        interior_force: wp.array(dtype=vec)
        interior_dp: wp.array(dtype=vec)
        stage_sum: wp.array2d(dtype=wp.vec3d)
        mid_x: wp.array(dtype=vec)
        mid_u: wp.array(dtype=vec)
        free_band: wp.array(dtype=int)
        prev_inside: wp.array(dtype=int)
        prev_u: wp.array(dtype=vec)
        volume_sums: wp.array2d(dtype=wp.vec3d)
        volume_jump_here: int

    @wp.struct
    class BodyShapes:
        """The bodies' shapes as the level set reads them, one entry per body (kernels/levelset.py): kind, center,
        radius, wall axis and position, and normal (a slab's wave vector)."""

        kind: wp.array(dtype=int)
        center: wp.array(dtype=vec)
        radius: wp.array(dtype=dtype)
        axis: wp.array(dtype=int)
        pos: wp.array(dtype=dtype)
        normal: wp.array(dtype=vec)

    # --- the bodies' motion (kernels/rigid.py, kernels/swimmer.py) ------------------------------------------------

    @wp.struct
    class StageForces:
        """The stage's forcing as the body equations read it. xb: the boundary points (lattice-relative, as the
        torque arms see them); center: the body centres; stage_acc: the points' unweighted force of the stage;
        stage_sum[body]: (interior force, interior torque, rate of change of the enclosed momentum, of its moment,
        [the swimmer:] enclosed mass), read and cleared by the stage."""

        xb: wp.array(dtype=vec)
        center: wp.array(dtype=vec)
        stage_acc: wp.array(dtype=vec)
        stage_sum: wp.array2d(dtype=wp.vec3d)

    @wp.struct
    class Placed:
        """What a placement of the boundary points writes (kernels/rigid.py place_points, kernels/swimmer.py
        swimmer_place): the points' positions xb and desired velocities ub, the bodies' centres, velocities body_u and
        angular velocities body_w, the walls' positions wall_pos; the swimmer's midline mid_x, mid_u."""

        xb: wp.array(dtype=vec)
        ub: wp.array(dtype=vec)
        center: wp.array(dtype=vec)
        body_u: wp.array(dtype=vec)
        body_w: wp.array(dtype=wp.types.vector(3, dtype))
        wall_pos: wp.array(dtype=dtype)
        mid_x: wp.array(dtype=vec)
        mid_u: wp.array(dtype=vec)

    # --- the open boundary (kernels/boundaries.py) ----------------------------------------------------------------

    @wp.struct
    class Inflow:
        """layers: the image layers at each end; nx_fluid: the fluid's nodes along x; inflow_u, ramp_time: the inflow
        speed and its sin^2 ramp; perturbation, perturbation_period, perturbation_until: the transverse kick
        (fraction of inflow_u, period, end time); rho0, c0: rest density and sound speed."""

        layers: int
        nx_fluid: int
        inflow_u: dtype
        ramp_time: dtype
        perturbation: dtype
        perturbation_period: dtype
        perturbation_until: dtype
        rho0: dtype
        c0: dtype

    return named(Lattice, Particles, StageWork, Momentum, Operators, NodeStencil, NeighbourList, NodeSums, FilterMask,
                 BoundaryPoints, StageForcing, Enclosed, BodyShapes, StageForces, Placed, Inflow, vec=vec, vec3=vec3)


@wp.struct
class StageStep:
    """One RK stage of the body equations: dt_a = a_{s+1} dt, dt, and the stage's weight b_s (float64)."""

    dt_a: wp.float64
    dt: wp.float64
    b: wp.float64


@wp.struct
class RigidBodyArrays:
    """Per body: motion code; 1 / mass and 1 / moment of inertia; the acceleration of gravity with buoyancy;
    the range [point_start, point_end) of its boundary points."""

    motion: wp.array(dtype=int)
    inv_mass: wp.array(dtype=wp.float64)
    inv_inertia: wp.array(dtype=wp.float64)
    accel: wp.array(dtype=wp.vec3d)
    point_start: wp.array(dtype=int)
    point_end: wp.array(dtype=int)


@wp.struct
class Slab:
    """This rank's slab of the global lattice: rows [start, stop) along ``axis``, spacing h; the local lattice's
    origin is the global one + shift."""

    axis: int
    start: int
    stop: int
    h: wp.float64
    shift: wp.vec3d


@wp.struct
class SwimmerBody:
    """The swimmer's constants for its body equations: mass, the added mass of the stabilisation and the fluid's
    mass in the body's volume [mass]; the deformation's period [time], its table's samples and the sampled
    (I, dI/dt) of the yaw inertia."""

    mass: wp.float64
    added_mass: wp.float64
    fluid_mass: wp.float64
    period: wp.float64
    samples: int
    inertia: wp.array(dtype=wp.vec2d)
