"""Anguilliform swimmer kinematics (paper Sec. 5.1, Eq. 34; shape of Kern & Koumoutsakos 2006), float64 on the host.

Midline. s in [0, L] is the arc length; the lateral displacement in the swimmer's local frame is (Eq. 34)

    y(s, t) = 0.125 L (s/L + 0.03125) / 1.03125 sin(2 pi (s/L - t/T)),

and the midline is the arc-length parametrised curve r(s, t) = (x(s, t), y(s, t)) with
x(s, t) = int_0^s sqrt(1 - y_s^2) ds' (so s stays the arc length as the body bends; |y_s| <= 0.80 < 1). Tangent
t = (x_s, y_s), normal n = (-y_s, x_s), curvature kappa = y_ss / x_s.

Shape. Half width (the quadratic middle segment, as paper-notes.md gives it; the public code that uses a linear one
is not followed), with w_h = s_b = 0.04 L, s_t = 0.95 L, w_t = 0.01 L:

    w(s) = sqrt(2 w_h s - s^2)                              0 <= s < s_b     (a circular nose of radius w_h)
         = w_h - (w_h - w_t) ((s - s_b)/(s_t - s_b))^2      s_b <= s < s_t
         = w_t (L - s)/(L - s_t)                            s_t <= s <= L

w is C1 at s_b and only C0 at s_t (slopes -0.066 and -0.2): the outline has a corner there, and one at the tail tip.
In 3D the cross sections are ellipses with half axes w(s) (in plane) and h(s) = b sqrt(1 - ((s - a)/a)^2) (along z),
a = 0.51 L, b = 0.08 L.

Material points are (s, eta) (2D) or (s, eta, zeta) (3D): X = r(s, t) + eta n(s, t) [+ zeta e_z]; the deformation
velocity is V = r_t + eta n_t. The area element is (1 - eta kappa) ds deta, so the mass per ds is 2 w (2D) or
pi w h (3D) whatever the bending.

Body frame. The deformation is expressed in a frame that keeps the centre of mass fixed and carries no angular
momentum: with the centre of mass X_c (uniform density), its rate dX_c/dt, the moment of inertia
I = int |X - X_c|^2 dm and the angular momentum L = int (X - X_c) x (V - dX_c/dt) dm of the raw deformation,

    X' = R(-phi) (X - X_c),   V' = R(-phi) [ (V - dX_c/dt) - phi_dot e_z x (X - X_c) ],   phi_dot = L / I,

phi(0) = 0. Then int X' dm = 0 at all times (the centre stays at the origin), int X' x V' dm = 0, and V' = dX'/dt
exactly (what the IB needs: the desired velocity is the motion of the surface). These hold to rounding for the
quadrature used (``MassQuadrature``). Note: (s, eta) is not an area-preserving parametrisation (the element
(1 - eta kappa) ds deta changes as the body bends), so the linear momentum of V', -sum (dm/dt) X', is not exactly
zero: 1.5e-3 of M times the tail speed 2 pi A / T (a uniform velocity; the convention that zeroes it instead leaves
V' - dX'/dt of that size). The swimmer's translation and yaw in the inertial frame follow Newton's equations (paper
Eq. 37-39).
"""

import math
from dataclasses import dataclass

import numpy as np

# Gauss-Legendre nodes and weights on [0, 1]
_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)
_GL_X, _GL_W = 0.5 * (_GL_X + 1.0), 0.5 * _GL_W


@dataclass(frozen=True)
class SwimmerShape:
    """Geometry and gait of the swimmer (lengths in units of ``length``, times in units of ``period``)."""

    length: float = 1.0  # L
    period: float = 1.0  # T
    amplitude: float = 0.125  # tail amplitude / L of Eq. 34
    w_h: float = 0.04
    s_b: float = 0.04
    s_t: float = 0.95
    w_t: float = 0.01
    a: float = 0.51
    b: float = 0.08

    # --- shape -----------------------------------------------------------------------------------------
    def half_width(self, s) -> np.ndarray:
        """w(s) [length], 0 outside [0, L]."""
        L = self.length
        x = np.clip(np.asarray(s, dtype=np.float64) / L, 0.0, 1.0)
        wh, sb, st, wt = self.w_h, self.s_b, self.s_t, self.w_t
        head = np.sqrt(np.maximum(2.0 * wh * x - x * x, 0.0))
        mid = wh - (wh - wt) * ((x - sb) / (st - sb)) ** 2
        tail = wt * (1.0 - x) / (1.0 - st)
        return L * np.where(x < sb, head, np.where(x < st, mid, tail))

    def half_height(self, s) -> np.ndarray:
        """h(s) [length] of the elliptic cross sections (3D)."""
        L = self.length
        x = np.clip(np.asarray(s, dtype=np.float64) / L, 0.0, 1.0)
        return L * self.b * np.sqrt(np.maximum(1.0 - ((x - self.a) / self.a) ** 2, 0.0))

    # --- midline ---------------------------------------------------------------------------------------
    def lateral(self, s, t):
        """y and its derivatives y_s, y_ss, y_t, y_st, y_sst at (s, t) (arrays broadcast)."""
        L, T = self.length, self.period
        s = np.asarray(s, dtype=np.float64)
        k, om = 2.0 * math.pi / L, 2.0 * math.pi / T
        c = self.amplitude / 1.03125
        amp = c * (s + 0.03125 * L)  # 0.125 L (s/L + 0.03125) / 1.03125
        amp_s = c
        ph = k * s - om * t
        sn, cs = np.sin(ph), np.cos(ph)
        y = amp * sn
        y_s = amp_s * sn + amp * k * cs
        y_ss = 2.0 * amp_s * k * cs - amp * k * k * sn
        y_t = -amp * om * cs
        y_st = -amp_s * om * cs + amp * k * om * sn
        y_sst = 2.0 * amp_s * k * om * sn + amp * k * k * om * cs
        return y, y_s, y_ss, y_t, y_st, y_sst

    def midline(self, s, t, intervals: int = 256) -> dict:
        """Midline at arc lengths ``s`` (1D array) and time t: r, r_t (n, 2), tangent, normal, normal rate n_t,
        curvature kappa. x(s) = int_0^s sqrt(1 - y_s^2) by composite 6-point Gauss-Legendre on ``intervals`` equal
        pieces of [0, L] (error ~ (L / intervals)^12: rounding) and on the partial piece up to s."""
        s = np.asarray(s, dtype=np.float64)
        L = self.length
        ds = L / intervals
        edges = np.arange(intervals + 1) * ds

        def integrals(a, b):
            """int_a^b (x_s, x_st) ds' for arrays a <= b (6-point Gauss)."""
            q = a[:, None] + (b - a)[:, None] * _GL_X[None, :]
            _, ys, _, _, yst, _ = self.lateral(q, t)
            xs = np.sqrt(1.0 - ys * ys)
            return ((b - a)[:, None] * _GL_W * xs).sum(1), ((b - a)[:, None] * _GL_W * (-ys * yst / xs)).sum(1)

        px, pxt = integrals(edges[:-1], edges[1:])
        cum_x = np.concatenate([[0.0], np.cumsum(px)])
        cum_xt = np.concatenate([[0.0], np.cumsum(pxt)])
        j = np.clip(np.floor(s / ds).astype(int), 0, intervals - 1)
        part_x, part_xt = integrals(edges[j], s)
        x = cum_x[j] + part_x
        x_t = cum_xt[j] + part_xt
        y, y_s, y_ss, y_t, y_st, y_sst = self.lateral(s, t)
        x_s = np.sqrt(1.0 - y_s * y_s)
        x_st = -y_s * y_st / x_s
        return {
            "r": np.stack([x, y], axis=-1),
            "r_t": np.stack([x_t, y_t], axis=-1),
            "tangent": np.stack([x_s, y_s], axis=-1),
            "normal": np.stack([-y_s, x_s], axis=-1),
            "normal_t": np.stack([-y_st, x_st], axis=-1),
            "kappa": y_ss / x_s,
            "kappa_t": y_sst / x_s - y_ss * x_st / (x_s * x_s),
        }

    def material(self, s, eta, t) -> tuple[np.ndarray, np.ndarray]:
        """Positions X = r + eta n and deformation velocities V = r_t + eta n_t of the material points (s, eta)."""
        m = self.midline(s, t)
        eta = np.asarray(eta, dtype=np.float64)[:, None]
        return m["r"] + eta * m["normal"], m["r_t"] + eta * m["normal_t"]


class MassQuadrature:
    """Mass elements of the swimmer's body (density 1): nodes (s, eta) and masses m such that sum m f ~ int f dm.

    s: composite Gauss-Legendre on [0, s_b] in the nose angle (s = w_h (1 - cos a), where w = w_h sin a is smooth),
    on [s_b, s_t] and on [s_t, L] (w is smooth on each). eta: Gauss-Legendre on [-w, w] with the weight
    (1 - eta kappa) of the bent area element (2D), or Gauss-Chebyshev of the second kind for the elliptic section
    (3D: mass per (s, eta) 2 h sqrt(1 - eta^2 / w^2)). The kappa term makes the masses depend on time; their sum
    (2D: int 2 w ds; 3D: int pi w h ds) does not."""

    def __init__(self, shape: SwimmerShape, dim: int = 2, *, pieces: int = 64, eta_nodes: int = 4):
        self.shape, self.dim = shape, dim
        L = shape.length
        segs = []
        a_edges = np.linspace(0.0, 0.5 * math.pi, max(4, pieces // 8) + 1)  # nose: s = w_h (1 - cos a)
        for lo, hi in zip(a_edges[:-1], a_edges[1:], strict=True):
            a = lo + (hi - lo) * _GL_X
            segs.append((shape.w_h * L * (1.0 - np.cos(a)), (hi - lo) * _GL_W * shape.w_h * L * np.sin(a)))
        for s0, s1, n in ((shape.s_b * L, shape.s_t * L, pieces), (shape.s_t * L, L, max(4, pieces // 8))):
            e = np.linspace(s0, s1, n + 1)
            for lo, hi in zip(e[:-1], e[1:], strict=True):
                segs.append((lo + (hi - lo) * _GL_X, (hi - lo) * _GL_W))
        s = np.concatenate([q[0] for q in segs])
        ws = np.concatenate([q[1] for q in segs])
        w = shape.half_width(s)
        if dim == 2:
            xg, wg = np.polynomial.legendre.leggauss(eta_nodes)  # on [-1, 1]
            self.s = np.repeat(s, eta_nodes)
            self.eta = (w[:, None] * xg[None, :]).reshape(-1)
            self._m0 = (ws[:, None] * w[:, None] * wg[None, :]).reshape(-1)  # sums to 2 w ds
        else:
            k = np.arange(1, eta_nodes + 1)
            th = k * math.pi / (eta_nodes + 1)
            xg = np.cos(th)  # int_-1^1 sqrt(1 - x^2) f(x) dx ~ sum wc f(x)
            wc = math.pi / (eta_nodes + 1) * np.sin(th) ** 2
            hh = shape.half_height(s)
            self.s = np.repeat(s, eta_nodes)
            self.eta = (w[:, None] * xg[None, :]).reshape(-1)
            self._m0 = (ws[:, None] * 2.0 * hh[:, None] * w[:, None] * wc[None, :]).reshape(-1)

    def masses(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """m_k at time t (the rest masses times the bent area element 1 - eta kappa) and their rates dm_k/dt."""
        m = self.shape.midline(self.s, t)
        return self._m0 * (1.0 - self.eta * m["kappa"]), -self._m0 * self.eta * m["kappa_t"]

    def total_mass(self) -> float:
        return float(self._m0.sum())


def _cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _rotate(v: np.ndarray, angle) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


class BodyFrame:
    """The swimmer's deformation in its body frame: centre of mass fixed at 0, no angular momentum (see module)."""

    def __init__(self, shape: SwimmerShape, quad: MassQuadrature | None = None):
        self.shape = shape
        self.quad = quad or MassQuadrature(shape)

    def raw_moments(self, t: float) -> dict:
        """Of the raw (local-frame) deformation at t: centre of mass X_c and its rate dX_c/dt, mass M, inertia I and
        angular momentum L = sum m (X - X_c) x (V - dX_c/dt) about X_c."""
        q = self.quad
        m, m_t = q.masses(t)
        X, V = self.shape.material(q.s, q.eta, t)
        M = m.sum()
        xc = (m[:, None] * X).sum(0) / M
        xc_t = ((m[:, None] * V).sum(0) + (m_t[:, None] * X).sum(0)) / M  # M is constant: sum m_t = 0
        r = X - xc
        inertia = (m * (r * r).sum(1)).sum()
        ang = (m * _cross2(r, V - xc_t)).sum()
        return {"xc": xc, "xc_t": xc_t, "inertia": inertia, "angular_momentum": ang, "mass": M}

    def spin_rate(self, t: float) -> float:
        """phi_dot = L / I of the raw deformation."""
        mo = self.raw_moments(t)
        return mo["angular_momentum"] / mo["inertia"]

    def angle(self, t: float, pieces_per_period: int = 32) -> float:
        """phi(t) = int_0^t L / I dt' (composite 6-point Gauss-Legendre; phi_dot is smooth and T-periodic)."""
        if t == 0.0:
            return 0.0
        n = max(1, int(math.ceil(abs(t) / self.shape.period * pieces_per_period)))
        edges = np.linspace(0.0, t, n + 1)
        total = 0.0
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            total += sum(w * (hi - lo) * self.spin_rate(lo + (hi - lo) * x) for x, w in zip(_GL_X, _GL_W, strict=True))
        return total

    def points(self, s, eta, t: float, phi: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Body-frame positions X' and velocities V' = dX'/dt of material points (s, eta) at t (phi: the frame
        angle, from ``angle(t)`` unless given)."""
        mo = self.raw_moments(t)
        phi = self.angle(t) if phi is None else phi
        X, V = self.shape.material(s, eta, t)
        r = X - mo["xc"]
        w = mo["angular_momentum"] / mo["inertia"]
        rel = V - mo["xc_t"] - w * np.stack([-r[:, 1], r[:, 0]], axis=-1)
        return _rotate(r, -phi), _rotate(rel, -phi)


@dataclass
class Outline:
    """Boundary points on the 2D outline, counter-clockwise from the nose along the lower side (eta = -w) to the
    tail tip and back along the upper side; material coordinates (s, eta) fixed in time.

    x, normal (n, 2); area (n,) [length per unit depth]; s, eta (n,) material coordinates."""

    s: np.ndarray
    eta: np.ndarray
    x: np.ndarray = None
    normal: np.ndarray = None
    area: np.ndarray = None

    @property
    def count(self) -> int:
        return len(self.s)


def outline_parameters(shape: SwimmerShape, h: float, fine: int = 20000) -> tuple[np.ndarray, np.ndarray]:
    """Material coordinates (s, eta) of boundary points spaced about h along the straight body's outline, with the
    nose (s = 0), the corners at s_t and the tail tip (s = L) among them; counter-clockwise order."""
    L = shape.length
    a = np.linspace(0.0, 0.5 * math.pi, fine // 10)
    s_nose = shape.w_h * L * (1.0 - np.cos(a))
    body = np.linspace(shape.s_b * L, shape.s_t * L, fine)[1:]
    tail = np.linspace(shape.s_t * L, L, fine // 10)[1:]
    sf = np.concatenate([s_nose, body, tail])
    w = shape.half_width(sf)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(sf), np.diff(w)))])  # outline length of one side
    marks = [0.0, float(np.interp(shape.s_t * L, sf, arc)), float(arc[-1])]
    side = [0.0]
    for lo, hi in zip(marks[:-1], marks[1:], strict=True):
        n = max(1, int(round((hi - lo) / h)))
        side += list(lo + (hi - lo) * np.arange(1, n + 1) / n)
    s_side = np.interp(np.asarray(side), arc, sf)
    s_side[0], s_side[-1] = 0.0, L
    lower_s = s_side  # nose -> tail
    upper_s = s_side[-2:0:-1]  # tail -> nose, without the shared end points
    s = np.concatenate([lower_s, upper_s])
    eta = np.concatenate([-shape.half_width(lower_s), shape.half_width(upper_s)])
    return s, eta


def outline(frame: BodyFrame, h: float, t: float, phi: float | None = None, params=None) -> Outline:
    """Boundary points (body frame) at time t with outward normals and area elements (half the adjacent lengths)."""
    s, eta = params if params is not None else outline_parameters(frame.shape, h)
    x, _ = frame.points(s, eta, t, phi)
    nxt, prv = np.roll(x, -1, axis=0), np.roll(x, 1, axis=0)
    seg_next = np.linalg.norm(nxt - x, axis=1)
    seg_prev = np.linalg.norm(x - prv, axis=1)
    tan = (nxt - x) / seg_next[:, None] + (x - prv) / seg_prev[:, None]
    tan /= np.linalg.norm(tan, axis=1)[:, None]
    normal = np.stack([tan[:, 1], -tan[:, 0]], axis=-1)  # counter-clockwise: outward is the tangent turned right
    return Outline(s=s, eta=eta, x=x, normal=normal, area=0.5 * (seg_next + seg_prev))


def polygon_signed_distance(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Signed distance from points (m, 2) to the closed polygon ``vertices`` (n, 2): negative inside (even-odd)."""
    a = vertices
    b = np.roll(vertices, -1, axis=0)
    ab = b - a
    d2 = np.full(len(points), np.inf)
    inside = np.zeros(len(points), dtype=bool)
    for i in range(len(a)):
        ap = points - a[i]
        t = np.clip((ap @ ab[i]) / (ab[i] @ ab[i]), 0.0, 1.0)
        d2 = np.minimum(d2, ((ap - t[:, None] * ab[i]) ** 2).sum(1))
        crosses = (a[i, 1] > points[:, 1]) != (b[i, 1] > points[:, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = a[i, 0] + (points[:, 1] - a[i, 1]) * ab[i, 0] / ab[i, 1]
        inside ^= crosses & (points[:, 0] < xc)
    return np.where(inside, -1.0, 1.0) * np.sqrt(d2)


def ellipse_perimeter(a, b):
    """Ramanujan's perimeter of the ellipse of half axes a, b (numbers or arrays)."""
    return math.pi * (3.0 * (a + b) - np.sqrt(np.maximum((3.0 * a + b) * (a + 3.0 * b), 0.0)))


def surface_parameters(shape: SwimmerShape, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Material coordinates (s, eta, zeta) and area elements of boundary points spaced about h on the 3D body of
    elliptic sections: stations s_i (spaced about h along the straight outline, ``outline_parameters``), and on each
    n_i = max(1, round(P_i / h)) points eta = w cos(theta), zeta = h sin(theta), theta_j = 2 pi (j + 1/2) / n_i, with
    P_i Ramanujan's perimeter of the ellipse (w_i, h_i); area element ds_i P_i / n_i (ds_i: half the distance to the
    neighbouring stations)."""
    s_all, eta_all = outline_parameters(shape, h)
    st = np.unique(s_all)  # the lower side's stations, nose to tail
    ds = np.gradient(st) if len(st) > 2 else np.full(len(st), shape.length)
    ds[0], ds[-1] = 0.5 * (st[1] - st[0]), 0.5 * (st[-1] - st[-2])
    w, hh = shape.half_width(st), shape.half_height(st)
    out = [], [], [], []
    for si, dsi, wi, hi in zip(st, ds, w, hh, strict=True):
        per = float(ellipse_perimeter(wi, hi))
        n = max(1, int(round(per / h)))
        th = 2.0 * math.pi * (np.arange(n) + 0.5) / n
        out[0].append(np.full(n, si))
        out[1].append(wi * np.cos(th))
        out[2].append(hi * np.sin(th))
        out[3].append(np.full(n, dsi * per / n))
    return tuple(np.concatenate(o) for o in out)


def retract_points(s: np.ndarray, eta: np.ndarray, zeta: np.ndarray, area: np.ndarray, shape: SwimmerShape,
                   dim: int, r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The boundary points' material coordinates moved ``r`` into the body (numerics.ib_retraction h; Breugem 2012),
    on the straight body (the material frame). 2D: along the outline polygon's inward normal (the nose and the tail
    tip move along s); a point that would cross the midline stops on it. 3D: within its section, along the
    ellipse's inward normal, each side stopping on the midline, the area element scaled with the section's perimeter
    (Ramanujan's) at the half axes less r. The level set stays the body's own: only the forcing moves inside."""
    if r == 0.0:
        return s, eta, zeta, area
    if dim == 2:
        p = np.stack([s, eta], axis=1)
        tan = np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0)  # counter-clockwise: the outward normal is (t_y, -t_x)
        tan /= np.linalg.norm(tan, axis=1)[:, None]
        moved = p - r * np.stack([tan[:, 1], -tan[:, 0]], axis=1)
        new_eta = np.where(np.sign(moved[:, 1]) == np.sign(eta), moved[:, 1], 0.0)
        return np.clip(moved[:, 0], 0.0, shape.length), new_eta, zeta, area
    w, hh = np.maximum(shape.half_width(s), 1e-12), np.maximum(shape.half_height(s), 1e-12)
    nrm = np.stack([eta / w**2, zeta / hh**2], axis=1)
    norm = np.linalg.norm(nrm, axis=1)
    nrm = np.divide(nrm, norm[:, None], out=np.zeros_like(nrm), where=norm[:, None] > 0.0)
    new_eta, new_zeta = eta - r * nrm[:, 0], zeta - r * nrm[:, 1]
    new_eta = np.where(np.sign(new_eta) == np.sign(eta), new_eta, 0.0)
    new_zeta = np.where(np.sign(new_zeta) == np.sign(zeta), new_zeta, 0.0)
    ratio = ellipse_perimeter(np.maximum(w - r, 0.0), np.maximum(hh - r, 0.0)) / ellipse_perimeter(w, hh)
    return s, new_eta, new_zeta, area * ratio


class SwimmerTable:
    """The swimmer's deformation in its body frame sampled over one period, for the device (kernels/swimmer.py).

    Points: the boundary points (2D outline / 3D surface, spacing about h) followed by ``mid_count`` midline nodes
    (eta = 0, s uniform on [0, L]); the level set and the interior forcing are built from the midline and the half
    axes w(s), h(s) at its nodes. At the K sample times t_k = k T / K the table holds the body-frame positions X'
    and velocities V' = dX'/dt of every point (``BodyFrame.points`` with the frame angle phi(t_k)), and the yaw
    inertia I(t_k) = sum m |X'|^2 with its rate dI/dt = sum (dm/dt |X'|^2 + 2 m X'.V'). The device interpolates
    between samples with cubic Hermite polynomials in (X, V) (error ~ (T/K)^4 |X''''| / 384: 1.5e-10 L at K = 128).
    The deformation is T-periodic in the body frame: phi_dot(t + T/2) = -phi_dot(t) (the gait's half-period
    symmetry), so phi(T) = phi(0) = 0 (checked here to 1e-9).
    """

    def __init__(self, shape: SwimmerShape, dim: int, h: float, samples: int = 128, mid_count: int | None = None, *,
                 retraction: float = 0.0):
        self.shape, self.dim, self.h, self.samples = shape, dim, h, samples
        self.retraction = retraction  # [length]: the boundary points this far inside (retract_points)
        quad = MassQuadrature(shape, dim)
        self.frame = BodyFrame(shape, quad)
        L, T = shape.length, shape.period
        if dim == 2:
            s, eta = outline_parameters(shape, h)
            normal = outline(self.frame, h, 0.0, 0.0, params=(s, eta)).normal  # the surface's, before retraction
            s, eta, zeta, _ = retract_points(s, eta, np.zeros(len(s)), np.zeros(len(s)), shape, dim, retraction)
            # the retracted outline's elements, half the adjacent lengths as in outline(), whose normals are
            # undefined where retracted points meet on the midline
            x0, _ = self.frame.points(s, eta, 0.0, 0.0)
            seg = np.linalg.norm(np.roll(x0, -1, axis=0) - x0, axis=1)
            area = 0.5 * (seg + np.roll(seg, 1))
        else:
            s, eta, zeta, area = surface_parameters(shape, h)
            w, hh = np.maximum(shape.half_width(s), 1e-12), np.maximum(shape.half_height(s), 1e-12)
            nrm = np.stack([np.zeros(len(s)), eta / w**2, zeta / hh**2], axis=-1)  # the section's normal (t = 0)
            nrm[np.linalg.norm(nrm, axis=1) == 0.0, 0] = -1.0
            normal = nrm / np.linalg.norm(nrm, axis=1)[:, None]
            s, eta, zeta, area = retract_points(s, eta, zeta, area, shape, dim, retraction)
        self.point_count = len(s)
        self.mid_count = mid_count or max(16, int(math.ceil(L / h)) + 1)
        mid_s = np.linspace(0.0, L, self.mid_count)
        self.mid_w = shape.half_width(mid_s)
        self.mid_h = shape.half_height(mid_s) if dim == 3 else np.zeros(self.mid_count)
        self.s = np.concatenate([s, mid_s])
        self.eta = np.concatenate([eta, np.zeros(self.mid_count)])
        self.zeta = np.concatenate([zeta, np.zeros(self.mid_count)])
        self.area, self.normal0 = area, normal
        self.mass = quad.total_mass()
        # frame angle at the sample times: phi_{k+1} = phi_k + int phi_dot (6-point Gauss-Legendre per interval)
        tk = np.arange(samples + 1) * T / samples
        phi = np.zeros(samples + 1)
        for k in range(samples):
            lo, hi = tk[k], tk[k + 1]
            phi[k + 1] = phi[k] + sum(w * (hi - lo) * self.frame.spin_rate(lo + (hi - lo) * x)
                                      for x, w in zip(_GL_X, _GL_W, strict=True))  # fmt: skip
        self.phi_drift = float(phi[-1])
        if abs(self.phi_drift) > 1e-9:
            raise ValueError(f"swimmer frame angle not periodic: phi(T) = {self.phi_drift:.3e}")
        n_all = len(self.s)
        self.x = np.zeros((samples, n_all, 3))
        self.v = np.zeros((samples, n_all, 3))
        self.inertia = np.zeros((samples, 2))
        for k in range(samples):
            X, V = self.frame.points(self.s, self.eta, tk[k], phi[k])
            self.x[k, :, :2], self.v[k, :, :2] = X, V
            self.x[k, :, 2] = self.zeta
            self.inertia[k] = self.yaw_inertia(tk[k], phi[k])
        self.radius = float(np.linalg.norm(self.x[:, :, :2], axis=2).max())  # farthest point from the centre

    def yaw_inertia(self, t: float, phi: float) -> tuple[float, float]:
        """I(t) = sum m |X'|^2 about the centre of mass (in-plane) and dI/dt (body frame: invariant under phi)."""
        q = self.frame.quad
        m, m_t = q.masses(t)
        X, V = self.frame.points(q.s, q.eta, t, phi)
        return float((m * (X * X).sum(1)).sum()), float((m_t * (X * X).sum(1) + 2.0 * m * (X * V).sum(1)).sum())

    def interpolate(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Host version of the device's Hermite interpolation: X', V' (points, 3) at time t."""
        K, T = self.samples, self.shape.period
        tau = (t % T) / T * K
        i = int(math.floor(tau)) % K
        j = (i + 1) % K
        f = tau - math.floor(tau)
        d = T / K
        h00, h10, h01, h11 = 2 * f**3 - 3 * f**2 + 1, f**3 - 2 * f**2 + f, -2 * f**3 + 3 * f**2, f**3 - f**2
        g00, g10, g01, g11 = 6 * f**2 - 6 * f, 3 * f**2 - 4 * f + 1, -6 * f**2 + 6 * f, 3 * f**2 - 2 * f
        x = h00 * self.x[i] + h10 * d * self.v[i] + h01 * self.x[j] + h11 * d * self.v[j]
        v = (g00 * self.x[i] + g10 * d * self.v[i] + g01 * self.x[j] + g11 * d * self.v[j]) / d
        return x, v

    @property
    def tail_index(self) -> int:
        """Index of the boundary point at the tail tip (s = L, eta = 0 in 2D; the midline's last node in 3D)."""
        return len(self.s) - 1
