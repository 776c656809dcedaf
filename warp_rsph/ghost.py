"""The ghost-velocity body coupling (``numerics.body_coupling = "ghost"``) and the surface traction of the bodies.

With the ghost coupling the no-slip condition enters through the operators' stencils (kernels/ghost.py): before the
divergence and momentum passes of every RK stage the particles inside a body within the neighbour reach of its
surface get the odd extension of the fluid velocity across it. The boundary points do no direct forcing; the
enclosed particles are still driven to the body's velocity (interior forcing), so they move with it. The force and
torque on a body are the surface integral of the fluid's stress (``surface_tractions``), measured at the boundary
points from a least-squares fit of the fluid particles.
"""

import numpy as np
import warp as wp

from .kernels.ghost import ghost_kernels

TRACTION_RADIUS = 3.0  # [h] fluid particles within this distance of a boundary point enter its stress fit


class GhostVelocities:
    """Fills ``u_ops`` (the velocity the SPH operators read) once per RK stage."""

    def __init__(self, ib):
        self.ib = ib
        sv = ib.solver
        s = sv.state
        self.k = ghost_kernels(ib.dim, ib.dtype, sv.scene.numerics.ghost_extension)
        self.u_ops = wp.zeros(s.count, dtype=s.vec, device=ib.device)
        self.band = ib.dtype(sv.scene.neighbour_reach * s.lattice.h)
        vec3 = wp.types.vector(3, ib.dtype)
        self.fixed_w = wp.zeros(len(sv.scene.bodies), dtype=vec3, device=ib.device)

    def fill(self) -> None:
        ib, sv = self.ib, self.ib.solver
        s = sv.state
        body_w = ib.motion.body_w if ib.motion is not None else self.fixed_w
        sv.launch(self.k.ghost_velocity, dim=s.count,
                  inputs=[sv.lattice_args(), self.band, ib.shape_args(), ib.body_u, body_w, ib.phi, ib.inside,
                          sv.particle_args()],
                  outputs=[self.u_ops])  # fmt: skip

    def divergence(self) -> None:
        """The band's ghosts take the divergence at their image (before the momentum pass reads grad div)."""
        ib, sv = self.ib, self.ib.solver
        s = sv.state
        sv.launch(self.k.ghost_divergence, dim=s.count,
                  inputs=[sv.lattice_args(), self.band, ib.shape_args(), ib.phi, ib.inside, sv.particle_args()],
                  outputs=[sv.div_u])  # fmt: skip


def surface_tractions(ib) -> tuple[np.ndarray, np.ndarray]:
    """(traction sigma . n of the fluid on the body at every boundary point (count, dim), surface element (count,)),
    host. sigma = -p I + mu (grad u + grad u^T - 2/3 div u I), p = c0^2 (rho - rho0); n points into the fluid.
    grad u: a weighted least-squares fit u - u_wall = G r + r^T H r / 2 over the fluid particles within
    TRACTION_RADIUS h (the wall value exact at the point: second order in the gradient); rho: a linear fit."""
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
    mu = scene.fluid.density * scene.fluid.kinematic_viscosity if scene.effects.viscosity else 0.0
    c0_sq = scene.fluid.sound_speed**2
    reach = int(np.ceil(TRACTION_RADIUS)) + 1
    offs = np.stack(np.meshgrid(*[np.arange(-reach, reach + 1)] * dim, indexing="ij"), axis=-1).reshape(-1, dim)
    quad = [(a, b) for a in range(dim) for b in range(a, dim)]
    out = np.zeros((len(xb), dim))
    for i, x0 in enumerate(xb):
        nodes = np.floor(x0 / h).astype(int) + offs
        wrapped = np.mod(nodes, cells)
        idx = wrapped[:, 0] + cells[0] * (wrapped[:, 1] + (cells[1] * wrapped[:, 2] if dim == 3 else 0))
        r = (nodes * h + d[idx] - x0) / h
        dist = np.linalg.norm(r, axis=1)
        sel = (phi[idx] > 0.0) & (dist < TRACTION_RADIUS)
        r, idx = r[sel], idx[sel]
        w = np.sqrt((1.0 - (dist[sel] / TRACTION_RADIUS) ** 2) ** 2)
        a = np.concatenate([r, np.stack([r[:, p] * r[:, q] * (0.5 if p == q else 1.0) for p, q in quad], 1)], 1)
        coef = np.linalg.lstsq(w[:, None] * a, w[:, None] * (u[idx] - ub[i]), rcond=None)[0]
        grad = coef[:dim].T / h  # grad[c, a] = d u_c / d x_a
        a1 = np.concatenate([np.ones((len(r), 1)), r], 1)
        rho_b = np.linalg.lstsq(w[:, None] * a1, w * drho[idx], rcond=None)[0][0]
        sigma = mu * (grad + grad.T - (2.0 / 3.0) * np.trace(grad) * np.eye(dim)) - c0_sq * rho_b * np.eye(dim)
        out[i] = sigma @ normal[i]
    return out, ib.points.area.copy()


def surface_forces_torques(ib) -> tuple[np.ndarray, np.ndarray]:
    """(force (bodies, dim), torque about each body's centre (bodies,) in 2D, (bodies, 3) in 3D) of the fluid on
    every body: the surface integral of the traction (``surface_tractions``)."""
    t, area = surface_tractions(ib)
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
