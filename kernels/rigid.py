"""Rigid-body motion of immersed bodies: the RK stage update of the body equations and the placement of the
boundary points (positions and desired velocities) from the body state.

Body equations (paper Sec. 4.4 and Eq. 37-39), per body, in float64 whatever the fluid's precision:

    dx/dt = u,    m du/dt = F + m a_g,    I dw/dt = T,    dq/dt = (1/2) w q,    d(ang)/dt = w

F and T are the fluid force and torque of the stage (the direct forcing of the boundary points, plus the interior
forcing, plus the rate of change of the momentum of the fluid held inside the body; see warp_rsph/rigid.py);
a_g = (1 - rho_f / rho_s) g is gravity with buoyancy. ``ang`` is the time integral of w (the angle in 2D, where w
is along z; the rotation vector of a rotation about a fixed axis in 3D); q is the orientation. The update uses
the fluid's Runge-Kutta tableau (sub-diagonal: stage s+1 = y_n + a_{s+1} dt k_s, end y_n + dt sum_s b_s k_s);
the orientation is advanced by the exponential map of the same combination of stage angular velocities,
q = exp(dt sum_s b_s w_s) q_n, which is exact for rotation about a fixed axis. Inertia is isotropic (discs and
spheres), so there is no gyroscopic term.

Motion codes: 0 fixed (nothing moves), 1 prescribed (constant u and w), 2 free.
"""

from functools import cache

import warp as wp

from .arguments import RigidBodyArrays, Slab, StageStep, named, pass_structs, rolled_kernel
from .integrate import rk_increment_func

MOTION_FIXED = 0
MOTION_PRESCRIBED = 1
MOTION_FREE = 2


@wp.struct
class RigidState:
    """One body: centre x [length], velocity u [length/time], angular velocity w [1/time], ang = int w dt [-],
    orientation q (unit quaternion, x y z w), all float64 and 3-vectors (z = 0 for x, u in 2D; w along z)."""

    x: wp.vec3d
    u: wp.vec3d
    w: wp.vec3d
    ang: wp.vec3d
    q: wp.quatd


@wp.func
def rotation_exp(theta: wp.vec3d) -> wp.quatd:
    """The unit quaternion of the rotation vector theta (axis theta/|theta|, angle |theta|)."""
    a = wp.length(theta)
    if a > wp.float64(0.0):
        return wp.quat_from_axis_angle(theta / a, a)
    return wp.quatd(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0), wp.float64(1.0))


@cache
def rigid_funcs(dim: int, dtype):
    """Conversions between the fluid's vectors (dim, dtype) and the bodies' float64 3-vectors, the periodic fold of
    a body position, the stage's force and torque on a body from the forcing, and a rigid motion's velocity."""
    vec = wp.types.vector(dim, dtype)
    vec3 = wp.types.vector(3, dtype)
    StageForces = pass_structs(dim, dtype).StageForces

    @wp.func
    def to3d(v: vec) -> wp.vec3d:
        if wp.static(dim == 2):
            return wp.vec3d(wp.float64(v[0]), wp.float64(v[1]), wp.float64(0.0))
        else:
            return wp.vec3d(wp.float64(v[0]), wp.float64(v[1]), wp.float64(v[2]))

    @wp.func
    def from3d(v: wp.vec3d) -> vec:
        if wp.static(dim == 2):
            return vec(dtype(v[0]), dtype(v[1]))
        else:
            return vec(dtype(v[0]), dtype(v[1]), dtype(v[2]))

    @wp.func
    def wrapped(x: wp.vec3d, origin: wp.vec3d, box: wp.vec3d) -> wp.vec3d:
        """Lattice-relative position folded into the periodic box [0, box)."""
        r = x - origin
        for a in range(dim):
            r[a] = r[a] - box[a] * wp.floor(r[a] / box[a])
        return r

    @wp.func
    def stage_force(i: int, start: int, end: int, forces: StageForces):
        """Body i's force and torque about its centre: its points start..end-1 and its interior sums."""
        f = forces.stage_sum[i, 0] + forces.stage_sum[i, 2]
        t = forces.stage_sum[i, 1] + forces.stage_sum[i, 3]
        c = forces.center[i]
        for p in range(start, end):
            fp = to3d(forces.stage_acc[p])
            f = f + fp
            t = t + wp.cross(to3d(forces.xb[p] - c), fp)
        return f, t

    @wp.func
    def clear_stage_sum(i: int, forces: StageForces):
        zero = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
        for k in range(forces.stage_sum.shape[1]):
            forces.stage_sum[i, k] = zero

    @wp.func
    def rigid_velocity(u: vec, w: vec3, r: vec) -> vec:
        """u + w x r at the offset r from the centre (2D: w along z)."""
        out = u
        if wp.static(dim == 2):
            out = u + vec(-w[2] * r[1], w[2] * r[0])
        else:
            out = u + wp.cross(w, r)
        return out

    return named(to3d, from3d, wrapped, stage_force, clear_stage_sum, rigid_velocity, vec=vec)


@cache
def rigid_stage_kernel(dim: int, dtype, *, first: bool, last: bool, accumulate: bool):
    """One RK stage of the body equations, specialised for its place in the scheme (cached)."""
    rf = rigid_funcs(dim, dtype)
    StageForces = pass_structs(dim, dtype).StageForces
    rk = rk_increment_func(first=first, last=last, accumulate=accumulate)

    @rolled_kernel
    def rigid_stage(step: StageStep, bodies: RigidBodyArrays, forces: StageForces, state: wp.array(dtype=RigidState),
                    base: wp.array(dtype=RigidState), acc: wp.array(dtype=RigidState)):  # fmt: skip
        """Body i: rates from the stage's force and torque, then y_{s+1} = y_n + a dt k_s (or the final update).

        The force of a free body is the sum of its boundary points' stage forcing ``stage_acc`` (torque about the
        centre of the step, ``center``) and of ``stage_sum[i]`` = (interior force, interior torque, rate of change
        of the enclosed momentum, of the enclosed angular momentum), which this kernel reads and clears."""
        i = wp.tid()
        m = bodies.motion[i]
        s = state[i]
        zero = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
        ku = zero
        kw = zero
        if m == MOTION_FREE:
            f, t = rf.stage_force(i, bodies.point_start[i], bodies.point_end[i], forces)
            ku = f * bodies.inv_mass[i] + bodies.accel[i]
            kw = t * bodies.inv_inertia[i]
            if wp.static(dim == 2):
                kw = wp.vec3d(wp.float64(0.0), wp.float64(0.0), kw[2])
        rf.clear_stage_sum(i, forces)
        kx = s.u
        kang = s.w
        if m == MOTION_FIXED:
            kx = zero
            kang = zero
        b0 = s
        if wp.static(first):
            base[i] = s
        else:
            b0 = base[i]
        a = acc[i]
        inc_x, acc_x = rk(a.x, kx, step.b, step.dt, step.dt_a)
        inc_u, acc_u = rk(a.u, ku, step.b, step.dt, step.dt_a)
        inc_w, acc_w = rk(a.w, kw, step.b, step.dt, step.dt_a)
        rot, acc_ang = rk(a.ang, kang, step.b, step.dt, step.dt_a)
        if wp.static(accumulate and not last):
            a.x = acc_x
            a.u = acc_u
            a.w = acc_w
            a.ang = acc_ang
            acc[i] = a
        s.x = b0.x + inc_x
        s.u = b0.u + inc_u
        s.w = b0.w + inc_w
        s.ang = b0.ang + rot
        s.q = wp.normalize(rotation_exp(rot) * b0.q)
        state[i] = s

    return rigid_stage


@cache
def place_points_kernel(dim: int, dtype):
    """Boundary points and body arrays of the IB from the body state (cached)."""
    rf = rigid_funcs(dim, dtype)
    vec3 = wp.types.vector(3, dtype)
    Placed = pass_structs(dim, dtype).Placed

    @wp.kernel(module="unique", enable_backward=False)
    def place_points(
        update_positions: int,
        n_bodies: int,
        n_points: int,
        origin: wp.vec3d,
        box: wp.vec3d,
        motion: wp.array(dtype=int),
        is_wall: wp.array(dtype=int),
        wall_axis: wp.array(dtype=int),
        state: wp.array(dtype=RigidState),
        r_ref: wp.array(dtype=wp.vec3d),
        body_id: wp.array(dtype=int),
        out: Placed,
    ):
        """Point p of a moving body: u_desired = u + w x r with r = R(q) r_ref; with update_positions also
        X_p = x + r (and the body's level-set centre / wall position). Thread i < n_bodies also writes the body's
        velocity and angular velocity for the interior forcing."""
        t = wp.tid()
        if t < n_bodies:
            s = state[t]
            if motion[t] != MOTION_FIXED:
                if update_positions == 1:
                    c = rf.wrapped(s.x, origin, box)
                    out.center[t] = rf.from3d(c)
                    if is_wall[t] == 1:
                        out.wall_pos[t] = dtype(c[wall_axis[t]])
                out.body_u[t] = rf.from3d(s.u)
                out.body_w[t] = vec3(dtype(s.w[0]), dtype(s.w[1]), dtype(s.w[2]))
        if t < n_points:
            i = body_id[t]
            if motion[i] != MOTION_FIXED:
                s = state[i]
                r = wp.quat_rotate(s.q, r_ref[t])
                if update_positions == 1:
                    out.xb[t] = rf.from3d(rf.wrapped(s.x, origin, box) + r)
                out.ub[t] = rf.from3d(s.u + wp.cross(s.w, r))

    return place_points


@cache
def localize_points_kernel(dim: int, dtype):
    """Several ranks: the boundary points and centres of a slab's local lattice from the global ones (cached)."""
    rf = rigid_funcs(dim, dtype)
    vec = rf.vec

    @wp.kernel(module="unique", enable_backward=False)
    def localize_points(n_bodies: int, n_points: int, slab: Slab, box: wp.vec3d, xb_global: wp.array(dtype=vec),
                        center_global: wp.array(dtype=vec), dvb_full: wp.array(dtype=dtype), xb: wp.array(dtype=vec),
                        center: wp.array(dtype=vec), dvb: wp.array(dtype=dtype)):  # fmt: skip
        """Point p (global lattice-relative X_p, as one rank places it): folded into the periodic box, its row
        along ``slab.axis`` decides the owner (rows [start, stop) are this rank's); the local position is
        X_p - shift. A point this rank does not own gets dV_b = 0: its interpolation, strength, force and spreading
        are all zero here (its owner does them). Thread i < n_bodies: the body's local centre (level set, interior
        forcing)."""
        t = wp.tid()
        shift = slab.shift
        if t < n_bodies:
            center[t] = rf.from3d(rf.to3d(center_global[t]) - shift)
        if t < n_points:
            x = rf.to3d(xb_global[t])
            for a in range(dim):
                x[a] = x[a] - box[a] * wp.floor(x[a] / box[a])
                if x[a] >= box[a]:  # a point a rounding below 0 folds onto box itself
                    x[a] = x[a] - box[a]
            row = int(wp.floor(x[slab.axis] / slab.h))
            xb[t] = rf.from3d(x - shift)
            if row >= slab.start and row < slab.stop:
                dvb[t] = dvb_full[t]
            else:
                dvb[t] = dtype(0.0)

    return localize_points
