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

from .arguments import named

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
    """Conversions between the fluid's vectors (dim, dtype) and the bodies' float64 3-vectors."""
    vec = wp.types.vector(dim, dtype)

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

    return named(to3d, from3d, vec=vec)


@cache
def rigid_stage_kernel(dim: int, dtype, *, first: bool, last: bool, accumulate: bool):
    """One RK stage of the body equations, specialised for its place in the scheme (cached)."""
    rf = rigid_funcs(dim, dtype)
    vec = rf.vec

    @wp.kernel(module="unique", enable_backward=False, module_options={"max_unroll": 1})
    def rigid_stage(
        dt_a: wp.float64,
        dt: wp.float64,
        b: wp.float64,
        motion: wp.array(dtype=int),
        inv_mass: wp.array(dtype=wp.float64),
        inv_inertia: wp.array(dtype=wp.float64),
        accel: wp.array(dtype=wp.vec3d),
        point_start: wp.array(dtype=int),
        point_end: wp.array(dtype=int),
        xb: wp.array(dtype=vec),
        center: wp.array(dtype=vec),
        stage_acc: wp.array(dtype=vec),
        stage_sum: wp.array2d(dtype=wp.vec3d),
        state: wp.array(dtype=RigidState),
        base: wp.array(dtype=RigidState),
        acc: wp.array(dtype=RigidState),
    ):
        """Body i: rates from the stage's force and torque, then y_{s+1} = y_n + a dt k_s (or the final update).

        The force of a free body is the sum of its boundary points' stage forcing ``stage_acc`` (torque about the
        centre of the step, ``center``) and of ``stage_sum[i]`` = (interior force, interior torque, rate of change
        of the enclosed momentum, of the enclosed angular momentum), which this kernel reads and clears."""
        i = wp.tid()
        m = motion[i]
        s = state[i]
        zero = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
        ku = zero
        kw = zero
        if m == MOTION_FREE:
            f = stage_sum[i, 0] + stage_sum[i, 2]
            t = stage_sum[i, 1] + stage_sum[i, 3]
            c = center[i]
            for p in range(point_start[i], point_end[i]):
                fp = rf.to3d(stage_acc[p])
                f = f + fp
                t = t + wp.cross(rf.to3d(xb[p] - c), fp)
            ku = f * inv_mass[i] + accel[i]
            kw = t * inv_inertia[i]
            if wp.static(dim == 2):
                kw = wp.vec3d(wp.float64(0.0), wp.float64(0.0), kw[2])
        for k in range(4):
            stage_sum[i, k] = zero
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
        rot = zero
        if wp.static(last):
            if wp.static(accumulate):
                a = acc[i]
                s.x = b0.x + dt * (a.x + b * kx)
                s.u = b0.u + dt * (a.u + b * ku)
                s.w = b0.w + dt * (a.w + b * kw)
                rot = dt * (a.ang + b * kang)
            else:
                s.x = b0.x + dt * kx
                s.u = b0.u + dt * ku
                s.w = b0.w + dt * kw
                rot = dt * kang
        else:
            if wp.static(accumulate):
                a = acc[i]
                if wp.static(first):
                    a.x = b * kx
                    a.u = b * ku
                    a.w = b * kw
                    a.ang = b * kang
                else:
                    a.x = a.x + b * kx
                    a.u = a.u + b * ku
                    a.w = a.w + b * kw
                    a.ang = a.ang + b * kang
                acc[i] = a
            s.x = b0.x + dt_a * kx
            s.u = b0.u + dt_a * ku
            s.w = b0.w + dt_a * kw
            rot = dt_a * kang
        s.ang = b0.ang + rot
        s.q = wp.normalize(rotation_exp(rot) * b0.q)
        state[i] = s

    return rigid_stage


@cache
def place_points_kernel(dim: int, dtype):
    """Boundary points and body arrays of the IB from the body state (cached)."""
    rf = rigid_funcs(dim, dtype)
    vec = rf.vec
    vec3 = wp.types.vector(3, dtype)

    @wp.func
    def wrapped(x: wp.vec3d, origin: wp.vec3d, box: wp.vec3d) -> wp.vec3d:
        """Lattice-relative position folded into the periodic box [0, box)."""
        r = x - origin
        for a in range(dim):
            r[a] = r[a] - box[a] * wp.floor(r[a] / box[a])
        return r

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
        xb: wp.array(dtype=vec),
        ub: wp.array(dtype=vec),
        center: wp.array(dtype=vec),
        wall_pos: wp.array(dtype=dtype),
        body_u: wp.array(dtype=vec),
        body_w: wp.array(dtype=vec3),
    ):
        """Point p of a moving body: u_desired = u + w x r with r = R(q) r_ref; with update_positions also
        X_p = x + r (and the body's level-set centre / wall position). Thread i < n_bodies also writes the body's
        velocity and angular velocity for the interior forcing."""
        t = wp.tid()
        if t < n_bodies:
            s = state[t]
            if motion[t] != MOTION_FIXED:
                if update_positions == 1:
                    c = wrapped(s.x, origin, box)
                    center[t] = rf.from3d(c)
                    if is_wall[t] == 1:
                        wall_pos[t] = dtype(c[wall_axis[t]])
                body_u[t] = rf.from3d(s.u)
                body_w[t] = vec3(dtype(s.w[0]), dtype(s.w[1]), dtype(s.w[2]))
        if t < n_points:
            i = body_id[t]
            if motion[i] != MOTION_FIXED:
                s = state[i]
                r = wp.quat_rotate(s.q, r_ref[t])
                if update_positions == 1:
                    xb[t] = rf.from3d(wrapped(s.x, origin, box) + r)
                ub[t] = rf.from3d(s.u + wp.cross(s.w, r))

    return place_points


@cache
def localize_points_kernel(dim: int, dtype):
    """Several ranks: the boundary points and centres of a slab's local lattice from the global ones (cached)."""
    rf = rigid_funcs(dim, dtype)
    vec = rf.vec

    @wp.kernel(module="unique", enable_backward=False)
    def localize_points(
        n_bodies: int,
        n_points: int,
        axis: int,
        start: int,
        stop: int,
        h: wp.float64,
        box: wp.vec3d,
        shift: wp.vec3d,
        xb_global: wp.array(dtype=vec),
        center_global: wp.array(dtype=vec),
        dvb_full: wp.array(dtype=dtype),
        xb: wp.array(dtype=vec),
        center: wp.array(dtype=vec),
        dvb: wp.array(dtype=dtype),
    ):
        """Point p (global lattice-relative X_p, as one rank places it): folded into the periodic box, its row
        along ``axis`` decides the owner (rows [start, stop) are this rank's); the local position is X_p - shift
        (the local lattice's origin is the global one + shift). A point this rank does not own gets dV_b = 0: its
        interpolation, strength, force and spreading are all zero here (its owner does them). Thread
        i < n_bodies: the body's local centre (level set, interior forcing)."""
        t = wp.tid()
        if t < n_bodies:
            center[t] = rf.from3d(rf.to3d(center_global[t]) - shift)
        if t < n_points:
            x = rf.to3d(xb_global[t])
            for a in range(dim):
                x[a] = x[a] - box[a] * wp.floor(x[a] / box[a])
                if x[a] >= box[a]:  # a point a rounding below 0 folds onto box itself
                    x[a] = x[a] - box[a]
            row = int(wp.floor(x[axis] / h))
            xb[t] = rf.from3d(x - shift)
            if row >= start and row < stop:
                dvb[t] = dvb_full[t]
            else:
                dvb[t] = dtype(0.0)

    return localize_points
