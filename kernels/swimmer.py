"""Level set of a deforming 2D body given by its outline: the signed distance to a closed polygon.

The outline is the polygon through the body's boundary points (counter-clockwise, warp_rsph/swimmer.py), so the
level set is zero at the boundary points and deviates from the exact outline by at most the sagitta of each
segment, R - sqrt(R^2 - delta^2 / 4) for a chord delta on an arc of curvature <= 1 / R. The sign comes from the
even-odd crossing test (negative inside). Cost: one pass over the vertices per evaluation point.
"""

from functools import cache

import warp as wp

from .arguments import StageStep, SwimmerBody, named, pass_structs
from .integrate import rk_increment_func
from .neighbours import lattice_funcs
from .rigid import rigid_funcs


@cache
def polygon_levelset_kernels(dtype):
    vec2 = wp.types.vector(2, dtype)
    lf = lattice_funcs(2, dtype)

    @wp.func
    def polygon_distance(x: vec2, verts: wp.array(dtype=vec2), start: int, end: int) -> dtype:
        """Signed distance from x to the closed polygon verts[start:end] (negative inside)."""
        best = dtype(1.0e30)
        inside = int(0)
        for i in range(start, end):
            j = i + 1
            if j == end:
                j = start
            a = verts[i]
            b = verts[j]
            ab = b - a
            ap = x - a
            t = wp.clamp(wp.dot(ap, ab) / wp.dot(ab, ab), dtype(0.0), dtype(1.0))
            best = wp.min(best, wp.length_sq(ap - t * ab))
            if (a[1] > x[1]) != (b[1] > x[1]):
                xc = a[0] + (x[1] - a[1]) * ab[0] / ab[1]
                if x[0] < xc:
                    inside = 1 - inside
        d = wp.sqrt(best)
        if inside == 1:
            d = -d
        return d

    @wp.kernel(module="unique", enable_backward=False)
    def polygon_distance_at(points: wp.array(dtype=vec2), verts: wp.array(dtype=vec2), phi: wp.array(dtype=dtype)):
        """phi[p] = signed distance from points[p] to the polygon (tests, diagnostics)."""
        p = wp.tid()
        phi[p] = polygon_distance(points[p], verts, 0, verts.shape[0])

    @wp.kernel(module="unique", enable_backward=False)
    def polygon_levelset(n: wp.vec3i, h: dtype, lo: vec2, hi: vec2, far: dtype, body: int, verts: wp.array(dtype=vec2),
                         phi: wp.array(dtype=dtype), inside: wp.array(dtype=int)):  # fmt: skip
        """Lattice node p: phi = signed distance to the outline where the node is within the box [lo, hi] (the
        outline's bounding box grown by the band that needs phi), else ``far``; inside = body where phi < 0."""
        p = wp.tid()
        x = lf.node_position(lf.lattice_coords(p, n), h)
        d = far
        if x[0] >= lo[0] and x[0] <= hi[0] and x[1] >= lo[1] and x[1] <= hi[1]:
            d = polygon_distance(x, verts, 0, verts.shape[0])
        phi[p] = d
        which = int(-1)
        if d < dtype(0.0):
            which = body
        inside[p] = which

    return named(polygon_distance, polygon_distance_at, polygon_levelset)


# --- the coupled swimmer (warp_rsph/swimmer_motion.py) ------------------------------------------------------------


@wp.struct
class SwimmerState:
    """The swimmer as a rigid body carrying its deformation (float64; paper Eq. 37-39).

    x      centre of mass [length], scene coordinates of the domain (which moves along x with the moving frame)
    u      velocity of the centre relative to the domain [length/time] (u_x = 0 with the moving frame)
    theta  yaw angle [rad] of the body frame;  omega = d theta/dt [1/time]
    frame_x, frame_u, frame_a   the domain's travel, velocity and acceleration along x (moving frame; else 0)
    t      time of the current stage [time]
    ku, kw the last stage's accelerations (lab frame), for the added-mass stabilisation
    force, torque  the RK-weighted fluid force (lab frame) and yaw torque of the last step (diagnostics)"""

    x: wp.vec3d
    u: wp.vec3d
    theta: wp.float64
    omega: wp.float64
    frame_x: wp.float64
    frame_u: wp.float64
    frame_a: wp.float64
    t: wp.float64
    ku: wp.vec3d
    kw: wp.float64
    force: wp.vec3d
    torque: wp.float64


@wp.func
def hermite_phase(t: wp.float64, period: wp.float64, samples: int) -> wp.vec3d:
    """(i, f, dt_k) of time t in the table: sample i = floor(tau), fraction f, sample spacing dt_k = T / K."""
    tau = (t / period - wp.floor(t / period)) * wp.float64(samples)
    fi = wp.floor(tau)
    return wp.vec3d(fi, tau - fi, period / wp.float64(samples))


@wp.func
def hermite_weights(f: wp.float64) -> wp.vec4d:
    """Cubic Hermite basis h00, h10, h01, h11 at fraction f."""
    f2 = f * f
    f3 = f2 * f
    one = wp.float64(1.0)
    two = wp.float64(2.0)
    three = wp.float64(3.0)
    return wp.vec4d(two * f3 - three * f2 + one, f3 - two * f2 + f, -two * f3 + three * f2, f3 - f2)


@wp.func
def hermite_dweights(f: wp.float64) -> wp.vec4d:
    """d/df of the cubic Hermite basis."""
    f2 = f * f
    six = wp.float64(6.0)
    return wp.vec4d(six * f2 - six * f, wp.float64(3.0) * f2 - wp.float64(4.0) * f + wp.float64(1.0),
                    -six * f2 + six * f, wp.float64(3.0) * f2 - wp.float64(2.0) * f)  # fmt: skip


@wp.func
def table_inertia(t: wp.float64, period: wp.float64, samples: int, inertia: wp.array(dtype=wp.vec2d)) -> wp.vec2d:
    """(I, dI/dt) at t by Hermite interpolation of the sampled (I, dI/dt) (I's rate from the second entry)."""
    ph = hermite_phase(t, period, samples)
    i = int(ph[0]) % samples
    j = (i + 1) % samples
    hw = hermite_weights(ph[1])
    a = inertia[i]
    b = inertia[j]
    val = hw[0] * a[0] + hw[1] * ph[2] * a[1] + hw[2] * b[0] + hw[3] * ph[2] * b[1]
    rate = a[1] + ph[1] * (b[1] - a[1])
    return wp.vec2d(val, rate)


@cache
def swimmer_stage_kernel(dim: int, dtype, *, first: bool, last: bool, accumulate: bool, moving_frame: bool):
    """One RK stage of the swimmer's body equations (cached per place in the scheme)."""
    rf = rigid_funcs(dim, dtype)
    StageForces = pass_structs(dim, dtype).StageForces
    rk = rk_increment_func(first=first, last=last, accumulate=accumulate)

    @wp.kernel(module="unique", enable_backward=False, module_options={"max_unroll": 1})
    def swimmer_stage(step: StageStep, body: SwimmerBody, n_points: int, forces: StageForces,
                      state: wp.array(dtype=SwimmerState), base: wp.array(dtype=SwimmerState),
                      acc: wp.array(dtype=SwimmerState)):  # fmt: skip
        """Rates of the stage, then y_{s+1} = y_n + a dt k_s (or the final update), for

            dx/dt = u,  m du/dt = F,  dtheta/dt = omega,  d(I omega)/dt = M_z  (dI/dt from the deformation),

        F = sum_b stage_acc_b + stage_sum (interior force + rate of change of the enclosed momentum), M_z its
        moment about the centre. Moving frame: the fluid is computed in the domain that moves with the swimmer's x
        velocity; the enclosed momentum's rate is measured in the domain, so the lab force adds m_f a_frame
        (m_f = sum of rho0 v_p over the enclosed particles of the stage, slot 4 of stage_sum). The lab
        acceleration a_x = F_x / m becomes the domain's (frame_a, the fictitious force -frame_a on the fluid of the
        next stage) and the centre keeps its x in the domain.
        Added-mass stabilisation of the explicit coupling (m_a = ``added_mass``):
            (m + m_a) k_u = F + m_a k_u,prev,   (I + I_a) k_w = M_z - dI/dt omega + I_a k_w,prev,  I_a = I m_a / m,
        whose fixed point is Newton's law; it damps the stage-to-stage oscillation of the explicit scheme when the
        fluid the forcing accelerates outweighs the body (neutrally buoyant thin swimmers)."""
        s = state[0]
        b = step.b
        mass = body.mass
        added_mass = body.added_mass
        f, tq = rf.stage_force(0, 0, n_points, forces)
        enclosed_mass = forces.stage_sum[0, 4][0]
        rf.clear_stage_sum(0, forces)
        if wp.static(moving_frame):
            # the interior forcing cancelled the fictitious force -a on exactly the enclosed particles: add their
            # mass times a back (the smooth body's rho_f V, fluid_mass, differs from it by O(h))
            f = f + wp.vec3d(enclosed_mass * s.frame_a, wp.float64(0.0), wp.float64(0.0))
        iw = table_inertia(s.t, body.period, body.samples, body.inertia)
        ia = iw[0] * added_mass / mass
        ku = (f + added_mass * s.ku) / (mass + added_mass)
        if wp.static(dim == 2):
            ku = wp.vec3d(ku[0], ku[1], wp.float64(0.0))
        kw = (tq[2] - iw[1] * s.omega + ia * s.kw) / (iw[0] + ia)
        s.ku = ku
        s.kw = kw
        if wp.static(first):
            s.force = b * f
            s.torque = b * tq[2]
        else:
            s.force = s.force + b * f
            s.torque = s.torque + b * tq[2]
        kx = s.u
        kuu = ku
        kfx = wp.float64(0.0)
        kfu = wp.float64(0.0)
        if wp.static(moving_frame):
            kuu = wp.vec3d(wp.float64(0.0), ku[1], ku[2])
            kfx = s.frame_u
            kfu = ku[0]
            s.frame_a = ku[0]
        kth = s.omega
        b0 = s
        if wp.static(first):
            base[0] = s
        else:
            b0 = base[0]
        a = acc[0]
        inc_x, acc_x = rk(a.x, kx, b, step.dt, step.dt_a)
        inc_u, acc_u = rk(a.u, kuu, b, step.dt, step.dt_a)
        inc_th, acc_th = rk(a.theta, kth, b, step.dt, step.dt_a)
        inc_om, acc_om = rk(a.omega, kw, b, step.dt, step.dt_a)
        inc_fx, acc_fx = rk(a.frame_x, kfx, b, step.dt, step.dt_a)
        inc_fu, acc_fu = rk(a.frame_u, kfu, b, step.dt, step.dt_a)
        if wp.static(accumulate and not last):
            a.x = acc_x
            a.u = acc_u
            a.theta = acc_th
            a.omega = acc_om
            a.frame_x = acc_fx
            a.frame_u = acc_fu
            acc[0] = a
        s.x = b0.x + inc_x
        s.u = b0.u + inc_u
        s.theta = b0.theta + inc_th
        s.omega = b0.omega + inc_om
        s.frame_x = b0.frame_x + inc_fx
        s.frame_u = b0.frame_u + inc_fu
        if wp.static(last):
            s.t = b0.t + step.dt
        else:
            s.t = b0.t + step.dt_a
        state[0] = s

    return swimmer_stage


@cache
def swimmer_geometry_kernels(dim: int, dtype):
    """Placement of the boundary points and midline, level set and fictitious frame force (the interior forcing:
    kernels/ib.py, ``ib_interior``)."""
    rf = rigid_funcs(dim, dtype)
    lf = lattice_funcs(dim, dtype)
    vec = rf.vec
    Lattice, Placed = pass_structs(dim, dtype).Lattice, pass_structs(dim, dtype).Placed

    @wp.kernel(module="unique", enable_backward=False)
    def swimmer_place(
        origin: wp.vec3d,
        box: wp.vec3d,
        period: wp.float64,
        samples: int,
        n_points: int,
        n_all: int,
        tab_x: wp.array(dtype=wp.vec3d),
        tab_v: wp.array(dtype=wp.vec3d),
        state: wp.array(dtype=SwimmerState),
        out: Placed,
    ):
        """Point p at the state's time t: X' and V' by Hermite interpolation of the table, then
        X_p = x_c + R(theta) X',  u_desired = u + omega e_z x R(theta) X' + R(theta) V'  (lattice-relative X_p).
        Boundary points write xb, ub; midline nodes mid_x, mid_u; thread 0 also the centre and velocity."""
        p = wp.tid()
        s = state[0]
        c = rf.wrapped(s.x, origin, box)
        if p == 0:
            out.center[0] = rf.from3d(c)
            out.body_u[0] = rf.from3d(s.u)
        ph = hermite_phase(s.t, period, samples)
        i = int(ph[0]) % samples
        j = (i + 1) % samples
        hw = hermite_weights(ph[1])
        gw = hermite_dweights(ph[1])
        d = ph[2]
        xi = tab_x[i * n_all + p]
        xj = tab_x[j * n_all + p]
        vi = tab_v[i * n_all + p]
        vj = tab_v[j * n_all + p]
        xl = hw[0] * xi + (hw[1] * d) * vi + hw[2] * xj + (hw[3] * d) * vj
        vl = (gw[0] * xi + (gw[1] * d) * vi + gw[2] * xj + (gw[3] * d) * vj) / d
        cs = wp.cos(s.theta)
        sn = wp.sin(s.theta)
        r = wp.vec3d(cs * xl[0] - sn * xl[1], sn * xl[0] + cs * xl[1], xl[2])
        rv = wp.vec3d(cs * vl[0] - sn * vl[1], sn * vl[0] + cs * vl[1], vl[2])
        uu = s.u + wp.vec3d(-s.omega * r[1], s.omega * r[0], wp.float64(0.0)) + rv
        if p < n_points:
            out.xb[p] = rf.from3d(c + r)
            out.ub[p] = rf.from3d(uu)
        else:
            out.mid_x[p - n_points] = rf.from3d(c + r)
            out.mid_u[p - n_points] = rf.from3d(uu)

    @wp.func
    def nearest_segment(x: vec, mid_x: wp.array(dtype=vec), box: vec) -> wp.vec3:
        """Nearest midline segment to x in the swimming plane: (k + t as a float, in-plane distance^2, t)."""
        best = float(1.0e30)
        kb = int(0)
        tb = float(0.0)
        for k in range(mid_x.shape[0] - 1):
            a = lf.min_image(mid_x[k] - x, box)
            ab = lf.min_image(mid_x[k + 1] - mid_x[k], box)  # not the difference of two images (the cut)
            t = wp.clamp(float(-(a[0] * ab[0] + a[1] * ab[1]) / (ab[0] * ab[0] + ab[1] * ab[1])), 0.0, 1.0)
            qx = float(a[0]) + t * float(ab[0])
            qy = float(a[1]) + t * float(ab[1])
            d2 = qx * qx + qy * qy
            if d2 < best:
                best = d2
                kb = k
                tb = t
        return wp.vec3(float(kb), best, tb)

    @wp.func
    def swimmer_distance(x: vec, c: vec, mid_x: wp.array(dtype=vec), mid_w: wp.array(dtype=dtype),
                         mid_h: wp.array(dtype=dtype), box: vec) -> dtype:  # fmt: skip
        """Approximate signed distance to the body (negative inside); see ``SwimmerMotion.levelset``."""
        ns = nearest_segment(x, mid_x, box)
        k = int(ns[0])
        t = dtype(ns[2])
        w = mid_w[k] + t * (mid_w[k + 1] - mid_w[k])
        eta = dtype(wp.sqrt(ns[1]))
        if wp.static(dim == 2):
            return eta - w
        else:
            hh = mid_h[k] + t * (mid_h[k + 1] - mid_h[k])
            zeta = lf.min_image(x - c, box)[2]
            tiny = dtype(1.0e-6)
            w = wp.max(w, tiny)
            hh = wp.max(hh, tiny)
            g2 = (eta / w) * (eta / w) + (zeta / hh) * (zeta / hh)
            grad = dtype(2.0) * wp.sqrt((eta / (w * w)) * (eta / (w * w)) + (zeta / (hh * hh)) * (zeta / (hh * hh)))
            deep = -wp.min(w, hh)
            if grad <= tiny:
                return deep
            return wp.max((g2 - dtype(1.0)) / grad, deep)

    @wp.kernel(module="unique", enable_backward=False, module_options={"max_unroll": 1})
    def swimmer_levelset(lat: Lattice, radius: dtype, center: wp.array(dtype=vec), mid_x: wp.array(dtype=vec),
                         mid_w: wp.array(dtype=dtype), mid_h: wp.array(dtype=dtype), phi: wp.array(dtype=dtype),
                         inside: wp.array(dtype=int)):  # fmt: skip
        """Node p within ``radius`` of the centre: phi = approximate signed distance to the swimmer (2D:
        eta - w(s) with eta the in-plane distance to the nearest point of the midline polyline; 3D: the first-order
        distance (g^2 - 1) / |grad g^2| to the elliptic section, g^2 = (eta / w)^2 + (zeta / h)^2, bounded below
        by -min(w, h)); elsewhere phi = radius. inside = 0 (the swimmer) where phi < 0, else -1."""
        p = wp.tid()
        x = lf.node_position(lf.lattice_coords(p, lat.n), lat.h)
        c = center[0]
        d = radius
        if wp.length(lf.min_image(x - c, lat.box)) < radius:
            d = swimmer_distance(x, c, mid_x, mid_w, mid_h, lat.box)
        phi[p] = d
        which = int(-1)
        if d < dtype(0.0):
            which = 0
        inside[p] = which

    @wp.kernel(module="unique", enable_backward=False)
    def frame_acceleration(state: wp.array(dtype=SwimmerState), dudt: wp.array(dtype=vec)):
        """Moving frame (paper Sec. 5.3): the fictitious force of the domain's acceleration, du/dt -= a_frame e_x."""
        p = wp.tid()
        a = dudt[p]
        a[0] = a[0] - dtype(state[0].frame_a)
        dudt[p] = a

    return named(swimmer_distance, nearest_segment, frame_acceleration, place=swimmer_place, levelset=swimmer_levelset)
