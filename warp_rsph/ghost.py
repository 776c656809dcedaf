"""The ghost-velocity body coupling (``numerics.body_coupling = "ghost"``) and the surface traction of the bodies.

With the ghost coupling the no-slip condition enters through the operators' stencils (kernels/ghost.py): before the
divergence and momentum passes of every RK stage the particles inside a body within the neighbour reach of its
surface get the continuation of the fluid velocity into the body. The boundary points do no direct forcing; the
enclosed particles are still driven to the body's velocity (interior forcing), so they move with it. The force and
torque on a body are the surface integral of the fluid's stress, measured at the boundary points from a
least-squares fit of the fluid particles (on the device: kernels/ghost.py ghost_traction, also the per-stage force
of free bodies; ``surface_tractions`` is the host version, used for the direct forcing's measurement and as a
reference).
"""

import numpy as np
import warp as wp

from .kernels.ghost import TRACTION_RADIUS, ghost_kernels
from .kernels.ib import LANES
from .kernels.levelset import BODY_BALL_INSIDE


class GhostVelocities:
    """Fills ``u_ops`` (the velocity the SPH operators read) once per RK stage."""

    def __init__(self, ib):
        self.ib = ib
        sv = ib.solver
        s = sv.state
        self.k = ghost_kernels(ib.dim, ib.dtype, sv.scene.numerics.ghost_extension, sv.scene.numerics.ghost_stress_fit)
        self.u_ops = wp.zeros(s.count, dtype=s.vec, device=ib.device)
        self.band = ib.dtype(sv.scene.neighbour_reach * s.lattice.h)
        depth = sv.scene.numerics.ghost_remesh_depth  # the carried ghosts' depth (numerics.ghost_remesh)
        self.carry_band = self.band if depth is None else ib.dtype(min(depth, sv.scene.neighbour_reach) * s.lattice.h)
        vec3 = wp.types.vector(3, ib.dtype)
        self.fixed_w = wp.zeros(len(sv.scene.bodies), dtype=vec3, device=ib.device)
        self.traction = wp.zeros(ib.points.count, dtype=s.vec, device=ib.device)
        self.area = wp.array(ib.points.area.astype(wp.dtype_to_numpy(ib.dtype)), dtype=ib.dtype, device=ib.device)
        self.sums = wp.zeros((len(sv.scene.bodies), 2), dtype=wp.vec3d, device=ib.device)  # force, torque per body
        fluid = sv.scene.fluid
        self.c0_sq = ib.dtype(fluid.sound_speed**2)
        self.enclosed_index = None  # set_enclosed_list: the lane passes' particles (fixed bodies, lanes on)

    def set_enclosed_list(self, inside: np.ndarray | None) -> None:
        """Fixed bodies with the lane passes (``ib.lanes``, CUDA's default): the ghost passes launch a block of
        LANES threads per enclosed particle (``inside``, host, ascending) instead of a thread per particle, so that
        the band's fits, a few hundred per body, are spread over lanes rather than run one after another in the
        few threads that hold them. None: the full launches."""
        self.enclosed_index = None
        if inside is not None and self.ib.lanes:
            self.enclosed_index = wp.array(np.flatnonzero(inside >= 0).astype(np.int32), dtype=int,
                                           device=self.ib.device)  # fmt: skip

    def fill(self) -> None:
        """u_ops = u with the band's ghost velocities."""
        ib, sv = self.ib, self.ib.solver
        s = sv.state
        body_w = ib.motion.body_w if ib.motion is not None else self.fixed_w
        if self.enclosed_index is not None:
            wp.copy(self.u_ops, s.u)
            if self.enclosed_index.shape[0] > 0:
                sv.launch(self.k.ghost_velocity_lanes, dim=self.enclosed_index.shape[0], block_dim=LANES,
                          inputs=[sv.lattice_args(), self.band, ib.shape_args(), ib.body_u, body_w, ib.phi, ib.inside,
                                  sv.particle_args(), self.enclosed_index],
                          outputs=[self.u_ops])  # fmt: skip
            return
        sv.launch(self.k.ghost_velocity, dim=s.count,
                  inputs=[sv.lattice_args(), self.band, ib.shape_args(), ib.body_u, body_w, ib.phi, ib.inside,
                          sv.particle_args()],
                  outputs=[self.u_ops])  # fmt: skip

    def divergence(self) -> None:
        """The band's ghosts take the divergence at their image, the deeper enclosed particles 0 (before the momentum
        pass reads grad div)."""
        ib, sv = self.ib, self.ib.solver
        s = sv.state
        if self.enclosed_index is not None:
            if self.enclosed_index.shape[0] > 0:
                sv.launch(self.k.ghost_divergence_lanes, dim=self.enclosed_index.shape[0], block_dim=LANES,
                          inputs=[sv.lattice_args(), self.band, ib.shape_args(), ib.phi, ib.inside, sv.particle_args(),
                                  self.enclosed_index],
                          outputs=[sv.div_u])  # fmt: skip
            return
        sv.launch(self.k.ghost_divergence, dim=s.count,
                  inputs=[sv.lattice_args(), self.band, ib.shape_args(), ib.phi, ib.inside, sv.particle_args()],
                  outputs=[sv.div_u])  # fmt: skip

    def _listed(self) -> tuple[int, object]:
        """(launch dim, index) of the passes that touch enclosed particles only: the enclosed list where the lane
        passes made one (fixed bodies), else every particle (an empty index)."""
        if self.enclosed_index is not None:
            return self.enclosed_index.shape[0], self.enclosed_index
        return self.ib.solver.state.count, self.ib.no_index

    def remesh_carry(self, dt: float) -> None:
        """numerics.ghost_remesh, before the remeshing: the band's ghosts carry the ghost velocity of the state at
        the end of the step and are displaced by it over the step (kernels/ghost.py, ghost_remesh_carry)."""
        ib, sv = self.ib, self.ib.solver
        self.fill()
        count, index = self._listed()
        if count == 0:
            return
        if sv.scene.numerics.ghost_remesh_displacement == "body":
            body_w = ib.motion.body_w if ib.motion is not None else self.fixed_w
            sv.launch(self.k.ghost_remesh_carry_body, dim=count,
                      inputs=[sv.lattice_args(), self.carry_band, ib.dtype(dt), ib.shape_args(), ib.body_u, body_w,
                              ib.phi, ib.inside, self.u_ops, sv.particle_args(), index])  # fmt: skip
            return
        sv.launch(self.k.ghost_remesh_carry, dim=count,
                  inputs=[self.carry_band, ib.dtype(dt), ib.phi, ib.inside, self.u_ops, sv.particle_args(),
                          index])  # fmt: skip

    def remesh_density(self) -> None:
        """numerics.ghost_remesh, after the remeshing and the level set: the enclosed particles the ghost density
        does not reach (no fluid node within its support) take the reference density (kernels/ghost.py,
        ghost_remesh_density)."""
        ib, sv = self.ib, self.ib.solver
        count, index = self._listed()
        if count == 0:
            return
        sv.launch(self.k.ghost_remesh_density, dim=count,
                  inputs=[sv.lattice_args(), sv.lattice_offsets, ib.phi, ib.inside, index],
                  outputs=[sv.state.drho0])  # fmt: skip

    def surface_sums(self, sums=None) -> None:
        """The traction at the boundary points (``traction``) and its force and torque per body added to ``sums``
        (default: ``self.sums``, cleared first): rows (body, 0) force, (body, 1) torque about the centre (vec3d)."""
        ib, sv = self.ib, self.ib.solver
        if sums is None:
            sums = self.sums
            sums.zero_()
        sv.launch(self.k.ghost_traction, dim=ib.points.count,
                  inputs=[sv.lattice_args(), sv.mu, self.c0_sq, sv.rho0, ib.xb, ib.ub, self.area, ib.body_id,
                          ib.shape_args(), ib.phi, sv.particle_args()],
                  outputs=[self.traction, sums])  # fmt: skip


def surface_fits(ib, *, order: int = 2, radius: float = TRACTION_RADIUS, wall_ramp: float = 0.0,
                 ramp_density: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """(grad u (count, dim, dim), grad[b, c, a] = d u_c / d x_a; rho - rho0 (count,); the normal into the fluid
    (count, dim)) at every boundary point, host: a weighted least-squares fit u - u_wall = G r + r^T H r / 2 over
    the fluid particles within ``radius`` h (the wall value exact at the point: second order in the gradient), and a
    linear fit of the density.

    ``wall_ramp`` [h] > 0 (an analysis of where force spikes come from; the device fit has no such option): the
    weights w of the particles within that distance of the wall (level set phi) are scaled by
    sqrt(S(phi / (wall_ramp h))), S the C1 smoothstep, so that a particle the surface uncovers enters the fit
    from zero weight; ``ramp_density = False`` ramps the velocity fit only."""
    sv = ib.solver
    s, scene = sv.state, sv.scene
    lat = s.lattice
    h, dim = lat.h, lat.dim
    cells = np.asarray(lat.cells[:dim])
    box = cells * h
    xb = ib.xb.numpy().astype(np.float64)
    ub = ib.ub.numpy().astype(np.float64)
    centers = ib.center.numpy().astype(np.float64)
    kinds = ib.kind.numpy()
    body = ib.points.body
    normal = ib.points.normal.copy()
    for i, kind in enumerate(kinds):  # balls: the normal from the centre (the points of moving bodies move)
        sel = body == i
        if kind in (0, 2):
            r = xb[sel] - centers[i]
            r -= np.round(r / box) * box
            nrm = r / np.linalg.norm(r, axis=1)[:, None]
            normal[sel] = -nrm if kind == 2 else nrm
    d = s.d.numpy().astype(np.float64)
    phi = ib.phi.numpy()
    u = s.velocities()
    eps_v = s.eps_v.numpy().astype(np.float64)
    drho = (s.drho0.numpy().astype(np.float64) - scene.fluid.density * eps_v) / (1.0 + eps_v)
    reach = int(np.ceil(radius)) + 1
    offs = np.stack(np.meshgrid(*[np.arange(-reach, reach + 1)] * dim, indexing="ij"), axis=-1).reshape(-1, dim)
    terms = [(a,) for a in range(dim)]  # monomials of r (multi-indices) of degree 1 to order
    for deg in range(2, order + 1):
        terms += [t for t in _multi_indices(dim, deg)]
    grads, rhos = np.zeros((len(xb), dim, dim)), np.zeros(len(xb))
    for i, x0 in enumerate(xb):
        nodes = np.floor(x0 / h).astype(int) + offs
        wrapped = np.mod(nodes, cells)
        idx = wrapped[:, 0] + cells[0] * (wrapped[:, 1] + (cells[1] * wrapped[:, 2] if dim == 3 else 0))
        r = (nodes * h + d[idx] - x0) / h
        dist = np.linalg.norm(r, axis=1)
        sel = (phi[idx] > 0.0) & (dist < radius)
        r, idx = r[sel], idx[sel]
        w = np.sqrt((1.0 - (dist[sel] / radius) ** 2) ** 2)
        w_rho = w
        if wall_ramp > 0.0:
            z = np.clip(phi[idx] / (wall_ramp * h), 0.0, 1.0)
            w = w * np.sqrt(z * z * (3.0 - 2.0 * z))
            if ramp_density:
                w_rho = w
        a = np.stack([np.prod(r[:, list(t)], axis=1) for t in terms], 1)
        coef = np.linalg.lstsq(w[:, None] * a, w[:, None] * (u[idx] - ub[i]), rcond=None)[0]
        grad = coef[:dim].T / h  # grad[c, a] = d u_c / d x_a
        a1 = np.concatenate([np.ones((len(r), 1)), r], 1)
        grads[i] = grad
        rhos[i] = np.linalg.lstsq(w_rho[:, None] * a1, w_rho * drho[idx], rcond=None)[0][0]
    return grads, rhos, normal


def surface_traction_parts(ib, *, order: int = 2, radius: float = TRACTION_RADIUS,
                           **ramp) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """(viscous traction mu (grad u + grad u^T - 2/3 div u I) . n, pressure traction -p n, each (count, dim), surface
    element (count,)) of the fluid on the body at every boundary point, host: p = c0^2 (rho - rho0); n points into
    the fluid; grad u and rho from ``surface_fits`` (TRACTION_RADIUS h: second order in the gradient; ``ramp``: its
    ``wall_ramp`` and ``ramp_density``)."""
    scene = ib.solver.scene
    grads, rhos, normal = surface_fits(ib, order=order, radius=radius, **ramp)
    dim = grads.shape[1]
    mu = scene.fluid.density * scene.fluid.kinematic_viscosity if scene.effects.viscosity else 0.0
    c0_sq = scene.fluid.sound_speed**2
    eye = np.eye(dim)
    sym = grads + np.transpose(grads, (0, 2, 1)) - (2.0 / 3.0) * np.trace(grads, axis1=1, axis2=2)[:, None, None] * eye
    viscous = np.einsum("bca,ba->bc", mu * sym, normal)
    pressure = -c0_sq * rhos[:, None] * normal
    return viscous, pressure, ib.points.area.copy()


def surface_tractions(ib, *, order: int = 2, radius: float = TRACTION_RADIUS,
                      **ramp) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(traction sigma . n of the fluid on the body at every boundary point (count, dim), surface element (count,)),
    host. sigma = -p I + mu (grad u + grad u^T - 2/3 div u I) (``surface_traction_parts``)."""
    viscous, pressure, area = surface_traction_parts(ib, order=order, radius=radius, **ramp)
    return viscous + pressure, area


WALL_VORTICITY_FIT = {"order": 3, "radius": 3.5}
"""The wall vorticity's fit: cubic over the fluid particles within 3.5 h. On the exact circular Couette field the
quadratic fit within 2.5 h (the traction's) errs by 11%, 6.7%, 4.5%, 2.2% (RMS over the inner cylinder, R1 = 4.8-14.4 h,
h = 1/32-1/96): its truncation is O((2.5 h / R)^2) on a curved wall; this one by 7.7%, 4.3%, 2.5%, 1.0%
(tests/test_body_coupling.py::test_wall_vorticity_fit_on_the_exact_couette_field). A cubic fit within 3 h was
ill-conditioned at some points (29% at h = 1/48)."""


def wall_vorticity(ib, *, order: int = WALL_VORTICITY_FIT["order"],
                   radius: float = WALL_VORTICITY_FIT["radius"]) -> np.ndarray:  # fmt: skip
    """The vorticity at every boundary point from the surface fit's velocity gradient (``surface_fits``), host:
    omega_z = d v / d x - d u / d y in 2D (count,), |curl u| in 3D (count,). At the wall itself, with the wall
    value exact in the fit: no smoothing over the IB's stencil (docs/method.md)."""
    g, _, _ = surface_fits(ib, order=order, radius=radius)
    if g.shape[1] == 2:
        return g[:, 1, 0] - g[:, 0, 1]
    curl = np.stack([g[:, 2, 1] - g[:, 1, 2], g[:, 0, 2] - g[:, 2, 0], g[:, 1, 0] - g[:, 0, 1]], axis=1)
    return np.linalg.norm(curl, axis=1)


def _multi_indices(dim: int, degree: int) -> list[tuple[int, ...]]:
    """The monomials of degree ``degree`` in dim variables, as sorted tuples of axes."""
    if degree == 0:
        return [()]
    return [t + (a,) for t in _multi_indices(dim, degree - 1) for a in range(t[-1] if t else 0, dim)]


def surface_forces_torques(ib, **fit) -> tuple[np.ndarray, np.ndarray]:
    """(force (bodies, dim), torque about each body's centre (bodies,) in 2D, (bodies, 3) in 3D) of the fluid on
    every body: the surface integral of the traction (``surface_tractions``; ``fit``: its order, radius, wall_ramp and
    ramp_density)."""
    t, area = surface_tractions(ib, **fit)
    dim = t.shape[1]
    nb = len(ib.scene.bodies)
    xb = ib.xb.numpy().astype(np.float64)
    centers = ib.center.numpy().astype(np.float64)
    lat = ib.solver.state.lattice
    box = np.asarray(lat.cells[:dim]) * lat.h
    force = np.zeros((nb, dim))
    torque = np.zeros((nb,) if dim == 2 else (nb, 3))
    for i in range(nb):
        sel = ib.points.body == i
        f = t[sel] * area[sel, None]
        force[i] = f.sum(axis=0)
        r = xb[sel] - centers[i]
        r -= np.round(r / box) * box
        if dim == 2:
            torque[i] = (r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0]).sum()
        else:
            torque[i] = np.cross(r, f).sum(axis=0)
    return force, torque


def operator_stress(ib, u: np.ndarray, drho: np.ndarray, *, u_ops: bool = True) -> np.ndarray:
    """sigma = -p I + mu (grad u + grad u^T - 2/3 div u I) at every particle, (count, dim, dim), p = c0^2 drho, grad u
    the operators' corrected SPH gradient of the velocity they read (``u``, the particles' (count, dim); ``u_ops``:
    the ghost-filled one), host."""
    sv = ib.solver
    s, scene = sv.state, sv.scene
    dim = s.lattice.dim
    uo = u
    gv = ib.ghost_velocities
    if u_ops and gv is not None:
        gv.fill()
        uo = gv.u_ops.numpy().astype(np.float64)
    grad = np.zeros((s.count, dim, dim))  # grad[p, c, a] = d u_c / d x_a
    for c in range(dim):
        g, _, _ = sv.apply_operators(uo[:, c], uo)
        grad[:, c, :] = g
    rho0 = scene.fluid.density
    mu = rho0 * scene.fluid.kinematic_viscosity if scene.effects.viscosity else 0.0
    div = np.trace(grad, axis1=1, axis2=2)
    return mu * (grad + np.transpose(grad, (0, 2, 1))) - (scene.fluid.sound_speed**2 * drho
                                                          + (2.0 / 3.0) * mu * div)[:, None, None] * np.eye(dim)


def control_volume_forces(ib, shells, *, u_ops: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(force (k, dim), torque about the centre (k,), momentum in the control volume (k, dim)) of the fluid on a body
    from the momentum balance of a smooth control volume around it (a cylinder's in 2D, torque (k,); a sphere's in
    3D, torque (k, 3)), one row per shell (body, a, b): chi(r) = 1 - S((r - a) / (b - a)) of the distance r to the
    body's centre (S the C2 smoothstep 10 s^3 - 15 s^4 + 6 s^5; R <= a < b for a body with the fluid outside; chi =
    S((r - a) / (b - a)) for a cylinder with the fluid inside), host. Steady part (the force is this minus d/dt of
    the momentum sum_p v_p chi rho u):

        F = sum_p v_p (rho_p u_p (u_p - U) - sigma_p) . grad chi(x_p) + G + B,   T = sum_p v_p (x_p - c) x [...],

    over the fluid particles (phi > 0), chi centred on the body's centre c now and moving with its velocity U (the
    Reynolds transport of the moving region: its momentum flux is of u - U), G = sum_p v_p chi rho_p g the body
    force on the region's fluid (effects.body_force and the free bodies' counterweight; its torque enters T; the
    square array of analytic_flows tests it), B = -rho0 V omega x U (V the body's area pi R^2 in 2D, its volume 4/3
    pi R^3 in 3D) the momentum that the fluid on a wall spinning at omega and translating at U carries across the
    region's inner face (zero unless both; the torque is that of a body whose centre does not move). The momentum
    whose rate the force subtracts is, for a fixed body, that of the fluid particles in the region; for a moving
    one, that of all the particles in it (the enclosed ones too; with numerics.ghost_remesh, whose band stores the
    ghost velocities, the enclosed ones at the body's rigid velocity) less rho0 V U, the rigid momentum of the enclosed
    region: the same quantity without the jumps of particles the surface covers and uncovers, which the fluid-only
    sum has at every step (the continuous region's surface term that balances them averages to zero only over the
    whole surface), sigma = -p I + mu (grad u + grad u^T - 2/3 div u I), p = c0^2 (rho - rho0), grad u the
    operators' corrected SPH gradient (of the velocity the operators read: with the ghost coupling ``u_ops`` the
    ghost-filled one). The integrand is smooth and zero at the shell's ends, so the sum is the volume integral to
    high order: the force is the flow's, measured away from the wall."""
    sv = ib.solver
    s, scene = sv.state, sv.scene
    lat = s.lattice
    h, dim = lat.h, lat.dim
    box = np.asarray(lat.cells[:dim]) * h
    x = lat.node_positions() - np.asarray(lat.origin[:dim]) + s.d.numpy().astype(np.float64)
    eps_v = s.eps_v.numpy().astype(np.float64)
    rho0 = scene.fluid.density
    drho = (s.drho0.numpy().astype(np.float64) - rho0 * eps_v) / (1.0 + eps_v)
    rho = rho0 + drho
    vol = h**dim * (1.0 + eps_v)
    u = s.velocities().astype(np.float64)
    sigma = operator_stress(ib, u, drho, u_ops=u_ops)
    phi = ib.phi.numpy()
    centers = ib.center.numpy().astype(np.float64)
    kinds = ib.kind.numpy()
    body_u = ib.body_u.numpy().astype(np.float64)[:, :dim]
    radii = ib.radius.numpy().astype(np.float64)
    body_w = ib.motion.body_w.numpy().astype(np.float64) if ib.motion is not None else np.zeros((len(centers), 3))
    enclosed = np.pi * radii**2 if dim == 2 else 4.0 / 3.0 * np.pi * radii**3  # V of each ball
    gravity = None if not sv.terms.body_force else np.array([float(c) for c in sv.body_force])[:dim]
    forces, torques, momenta = [], [], []
    for body, a, b in shells:
        rel = x - centers[body][:dim]
        rel -= np.round(rel / box) * box
        r = np.linalg.norm(rel, axis=1)
        t = (r - a) / (b - a)
        fluid = phi > 0.0
        chi = _smooth_region(t[fluid])
        if kinds[body] == BODY_BALL_INSIDE:
            chi = 1.0 - chi
        if scene.bodies[body].motion == "fixed":
            momenta.append(((chi * rho[fluid] * vol[fluid])[:, None] * u[fluid]).sum(axis=0))
        else:  # the enclosed particles too (their ghost densities are reset), less the body's rigid share rho0 V U
            mass = np.where(fluid, rho * vol, rho0 * h**dim) * _smooth_region(t)
            u_region = _region_velocity(u, fluid, rel, body_u[body], body_w[body], scene.numerics.ghost_remesh)
            momenta.append((mass[:, None] * u_region).sum(axis=0) - rho0 * enclosed[body] * body_u[body])
        sel = (t > 0.0) & (t < 1.0) & fluid
        dchi = -30.0 * t[sel] ** 2 * (1.0 - t[sel]) ** 2 / (b - a)  # d chi / dr (fluid outside)
        if kinds[body] == BODY_BALL_INSIDE:  # the fluid inside
            dchi = -dchi
        gchi = dchi[:, None] * rel[sel] / r[sel, None]
        ub = body_u[body]  # the shell moves with the body: the flux is of the velocity relative to it
        flux = rho[sel, None] * u[sel] * ((u[sel] - ub) * gchi).sum(axis=1)[:, None]
        integrand = vol[sel, None] * (flux - np.einsum("pca,pa->pc", sigma[sel], gchi))
        # the fluid on a spinning, translating wall crosses the moving region's inner face: -rho0 V w x U
        wall = -rho0 * enclosed[body] * np.cross(body_w[body], np.pad(ub, (0, 3 - dim)))[:dim]  # zero unless both
        torque = _torque(rel[sel], integrand)
        if gravity is not None:  # the body force on the region's fluid
            weight = (chi * rho[fluid] * vol[fluid])[:, None] * gravity
            wall = wall + weight.sum(axis=0)
            torque = torque + _torque(rel[fluid], weight)
        forces.append(integrand.sum(axis=0) + wall)
        torques.append(torque)
    return np.asarray(forces), np.asarray(torques), np.asarray(momenta)


def _region_velocity(u, fluid, rel, body_u, body_w, ghost_remesh: bool) -> np.ndarray:
    """The velocities whose momentum a moving body's control volume sums: the particles' own, but with
    numerics.ghost_remesh, whose band stores its ghost velocities (reset at every step, which the body's momentum
    does not carry), the enclosed particles at the body's rigid velocity U + w x (x - c)."""
    if not ghost_remesh:
        return u
    spin = (np.stack([-body_w[2] * rel[:, 1], body_w[2] * rel[:, 0]], axis=1) if rel.shape[1] == 2
            else np.cross(body_w, rel))  # fmt: skip
    return np.where(fluid[:, None], u, body_u + spin)


def _smooth_region(t: np.ndarray) -> np.ndarray:
    """chi = 1 - S(t), S the C2 smoothstep 10 t^3 - 15 t^4 + 6 t^5 of t clipped to [0, 1]."""
    tc = np.clip(t, 0.0, 1.0)
    return 1.0 - tc**3 * (10.0 - 15.0 * tc + 6.0 * tc**2)


def _torque(arm: np.ndarray, force: np.ndarray):
    """The sum of arm x force over rows: about z (a float) for rows (n, 2), a vector (3,) for rows (n, 3)."""
    if arm.shape[1] == 2:
        return float((arm[:, 0] * force[:, 1] - arm[:, 1] * force[:, 0]).sum())
    return np.cross(arm, force).sum(axis=0)
