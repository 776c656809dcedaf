"""Rigid bodies: prescribed and free (fluid-driven) motion of immersed bodies.

Body state (per body, float64 on the device; see kernels/rigid.py): centre x, velocity u, angular velocity w,
ang = int w dt (the angle in 2D), orientation q. Mass and inertia come from the body's density and geometry
(per unit depth in 2D):

    cylinder  V = pi r^2,        I = m r^2 / 2
    sphere    V = 4/3 pi r^3,    I = 2 m r^2 / 5

Free bodies follow m du/dt = F + (m - rho_f V) g and I dw/dt = T with the fluid force F and torque T of each RK
stage. The IB holds the fluid enclosed by a body at the body's velocity (interior forcing), so the forcing
includes the force that accelerates that fluid; the force on the body adds back the rate of change of the
enclosed momentum (d/dt of rho_f sum_inside v u, measured from the fluid within the stage):

    F = -sum_b rho0 dV_b f_b  -  sum_inside rho0 v_p f_p  +  sum_inside rho0 v_p (u_body - u_n,p) / c

(and the same with r x for the torque). What is left is minus the forcing of the fluid outside the body plus the
pressure and viscous force of the outside fluid on the enclosed particles. Gravity acts on the body with its
buoyancy, (m - rho_f V) g: the fluid itself carries no hydrostatic pressure (a periodic box cannot hold one), and
instead receives the opposite of the bodies' net weight as a uniform body force, so that the box as a whole does not
accelerate (``fluid_counterweight``).

Coupling, stage by stage with the fluid's tableau: the forcing of stage s drives the boundary to the body state
of stage s (u_desired = u_s + w_s x r); the stage's force then gives the body rates k_s and the next stage's state.
The boundary therefore lags the body by one stage (an O(dt du/dt) velocity error; explicit coupling). Explicit
coupling is stable while the fluid mass the forcing accelerates in one stage (a band of about 2 h either side of
the surface) stays below the body's mass: a cylinder of d = 8 h started at u = 0.5, w = 4 in fluid at rest was
stable for rho_s / rho_f = 0.7, 1.041 and 1.5 and blew up within 16 steps at 0.5. Lighter bodies need an implicit
scheme (not provided).

Prescribed bodies keep u and w constant: their centre and orientation advance exactly with the same stages (the
tableau integrates x = x0 + u t exactly), and after every stage the boundary points are placed at the body's stage
position, X_b = x + R(q) r_b, with u_desired = u + w x r (on the device, no host synchronisation); after remeshing
the level set and the interior flags are reset from the moved geometry, like those of fixed bodies. Fixed bodies
launch none of this.
"""

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from .kernels.arguments import RigidBodyArrays, Slab, StageStep, pass_structs
from .kernels.ib import VOLUME_SLOTS, VOLUME_SUMMED, VS_VOLUME, volume_rate_kernels
from .kernels.rigid import (
    MOTION_FIXED,
    MOTION_FREE,
    MOTION_PRESCRIBED,
    RigidState,
    localize_points_kernel,
    place_points_kernel,
    rigid_stage_kernel,  # fmt: skip
)
from .scene import Body, Scene
from .state import host_copy

MOTIONS = {"fixed": MOTION_FIXED, "prescribed": MOTION_PRESCRIBED, "free": MOTION_FREE}


def body_volume(body: Body, dim: int) -> float:
    """Volume [length^dim] (area per unit depth in 2D) of a cylinder or sphere."""
    r = 0.5 * body.diameter
    return math.pi * r * r if dim == 2 else 4.0 / 3.0 * math.pi * r**3


def body_mass_inertia(body: Body, dim: int, fluid_density: float) -> tuple[float, float]:
    """Mass and (isotropic) moment of inertia of a solid cylinder or sphere of the body's density."""
    if body.kind == "wall":
        return math.inf, math.inf
    rho_s = body.density if body.density is not None else fluid_density
    m = rho_s * body_volume(body, dim)
    r = 0.5 * body.diameter
    return m, (0.5 if dim == 2 else 0.4) * m * r * r


def net_weight(scene: Scene) -> np.ndarray:
    """Sum over free bodies of (m - rho_f V) g [mass length/time^2], zero without gravity."""
    dim = scene.domain.dim
    total = np.zeros(dim)
    g = scene.effects.gravity
    if g is None:
        return total
    for b in scene.bodies:
        if b.motion == "free":
            m, _ = body_mass_inertia(b, dim, scene.fluid.density)
            total += (m - scene.fluid.density * body_volume(b, dim)) * np.asarray(g, dtype=np.float64)
    return total


def fluid_counterweight(scene: Scene) -> list[float] | None:
    """The uniform acceleration of the fluid that balances the free bodies' net weight (None where there is none):
    -sum (m - rho_f V) g / (rho_f V_box), so that the fluid and the bodies together do not accelerate."""
    w = net_weight(scene)
    if not np.any(w != 0.0):
        return None
    box = math.prod(scene.domain.lengths)
    return list(-w / (scene.fluid.density * box))


@dataclass
class RigidSpec:
    """One body for :class:`RigidBodies`: motion code, mass [mass], inertia [mass length^2] (inf: immovable),
    initial centre, velocity, angular velocity (3-vectors; w along z in 2D), constant acceleration a_g."""

    motion: int
    mass: float
    inertia: float
    x: tuple
    u: tuple = (0.0, 0.0, 0.0)
    w: tuple = (0.0, 0.0, 0.0)
    accel: tuple = (0.0, 0.0, 0.0)


def _pad3(v, fill=0.0) -> list[float]:
    v = list(v) if v is not None else []
    return [float(c) for c in v] + [fill] * (3 - len(v))


class RigidBodies:
    """The body equations of a set of rigid bodies on the device, advanced with an RK tableau stage by stage.

    ``stage(s, dt)`` reads the stage's force: ``stage_sum`` (bodies, 4) vec3d (force, torque, rate of change of
    enclosed momentum and angular momentum, cleared by the stage) and, if ``points`` are given, the per-point
    forcing of the IB. Without a fluid the caller writes ``stage_sum`` (tests of the integrator).
    """

    def __init__(self, specs: list[RigidSpec], tableau, dim: int, dtype=wp.float64, device=None, *,
                 points: dict | None = None):  # fmt: skip
        self.dim, self.dtype, self.tableau = dim, dtype, tableau
        self.device = wp.get_device(device)
        self.count = len(specs)
        dev = self.device
        vec = wp.types.vector(dim, dtype)
        self.motion = wp.array(np.array([s.motion for s in specs], dtype=np.int32), dtype=int, device=dev)
        free = [s.motion == MOTION_FREE for s in specs]
        inv_m = [1.0 / s.mass if f and math.isfinite(s.mass) else 0.0 for s, f in zip(specs, free, strict=True)]
        inv_i = [1.0 / s.inertia if f and math.isfinite(s.inertia) else 0.0 for s, f in zip(specs, free, strict=True)]
        self.inv_mass = wp.array(np.array(inv_m), dtype=wp.float64, device=dev)
        self.inv_inertia = wp.array(np.array(inv_i), dtype=wp.float64, device=dev)
        self.accel = wp.array(np.array([_pad3(s.accel) for s in specs]), dtype=wp.vec3d, device=dev)
        states = []
        for s in specs:
            st = RigidState()
            st.x, st.u, st.w = wp.vec3d(*_pad3(s.x)), wp.vec3d(*_pad3(s.u)), wp.vec3d(*_pad3(s.w))
            st.ang = wp.vec3d(0.0, 0.0, 0.0)
            st.q = wp.quatd(0.0, 0.0, 0.0, 1.0)
            states.append(st)
        self.state = wp.array(states, dtype=RigidState, device=dev)
        self.base = wp.array(states, dtype=RigidState, device=dev)
        self.acc = wp.array(states, dtype=RigidState, device=dev)
        self.stage_sum = wp.zeros((self.count, 4), dtype=wp.vec3d, device=dev)
        pts = points or {}
        empty_vec = wp.empty(0, dtype=vec, device=dev)
        self.point_start = pts.get("start", wp.zeros(self.count, dtype=int, device=dev))
        self.point_end = pts.get("end", wp.zeros(self.count, dtype=int, device=dev))
        self.xb = pts.get("xb", empty_vec)
        self.center = pts.get("center", wp.zeros(self.count, dtype=vec, device=dev))
        self.stage_acc = pts.get("stage_acc", empty_vec)
        acc = tableau.needs_accumulator
        n = tableau.stages
        self.kernels = [rigid_stage_kernel(dim, dtype, first=(s == 0), last=(s == n - 1), accumulate=acc)
                        for s in range(n)]  # fmt: skip

    def _launch(self, kernel, dt_a: float, dt: float, b: float, launch) -> None:
        step = StageStep()
        step.dt_a, step.dt, step.b = dt_a, dt, b
        bodies = RigidBodyArrays()
        bodies.motion, bodies.inv_mass, bodies.inv_inertia, bodies.accel = self.motion, self.inv_mass, \
            self.inv_inertia, self.accel  # fmt: skip
        bodies.point_start, bodies.point_end = self.point_start, self.point_end
        forces = pass_structs(self.dim, self.dtype).StageForces()
        forces.xb, forces.center, forces.stage_acc, forces.stage_sum = self.xb, self.center, self.stage_acc, \
            self.stage_sum  # fmt: skip
        inputs = [step, bodies, forces, self.state, self.base, self.acc]
        if launch is None:
            wp.launch(kernel, dim=self.count, inputs=inputs, device=self.device)
        else:
            launch(kernel, dim=self.count, inputs=inputs)

    def stage(self, stage: int, dt: float, launch=None) -> None:
        """Stage ``stage`` of the tableau with the force in ``stage_sum`` (and the points' forcing)."""
        tab = self.tableau
        last = stage == tab.stages - 1
        a_next = 0.0 if last else tab.a[stage]
        self._launch(self.kernels[stage], a_next * dt, dt, tab.b[stage], launch)

    def step(self, dt: float, launch=None) -> None:
        """All stages of one step (the force in ``stage_sum`` is read and cleared by each)."""
        for s in range(self.tableau.stages):
            self.stage(s, dt, launch)

    def numpy(self) -> dict[str, np.ndarray]:
        """Host copy of the state: x, u, w, ang (bodies, 3) and q (bodies, 4: x y z w)."""
        s = host_copy(self.state)
        return {k: np.array(s[k], dtype=np.float64, copy=True) for k in ("x", "u", "w", "ang", "q")}


class BodyMotion:
    """Moving bodies of an :class:`~warp_rsph.bodies.ImmersedBodies`: the rigid state, the body equations per
    RK stage (free bodies) or per step (prescribed only), and the placement of the boundary points."""

    def __init__(self, scene: Scene, ib):
        self.scene, self.ib = scene, ib
        sv = ib.solver
        dim, dtype, device = ib.dim, ib.dtype, ib.device
        self.dim = dim
        lat = sv.state.lattice
        fluid_rho = scene.fluid.density
        g = np.asarray(scene.effects.gravity or [0.0] * dim, dtype=np.float64)
        specs, refs = [], []
        for b in scene.bodies:
            motion = MOTIONS[b.motion]
            if b.kind == "wall":
                x = [0.0] * dim
                x[b.axis] = b.position
            else:
                x = list(b.center)
            m, inertia = body_mass_inertia(b, dim, fluid_rho)
            accel = [0.0] * dim
            if motion == MOTION_FREE:
                accel = list((1.0 - fluid_rho * body_volume(b, dim) / m) * g)
            w = [0.0, 0.0, b.angular_velocity[0]] if (dim == 2 and b.angular_velocity) else b.angular_velocity
            specs.append(RigidSpec(motion, m, inertia, tuple(x), tuple(_pad3(b.velocity)), tuple(_pad3(w)),
                                   tuple(_pad3(accel))))  # fmt: skip
            refs.append(x)
        pts = ib.points
        body = pts.body.astype(np.int64)
        start = np.searchsorted(body, np.arange(len(specs)), side="left").astype(np.int32)
        end = np.searchsorted(body, np.arange(len(specs)), side="right").astype(np.int32)
        self.couple = any(s.motion == MOTION_FREE for s in specs)
        self.stage_acc = wp.zeros(pts.count, dtype=sv.state.vec, device=device) if self.couple else \
            wp.empty(0, dtype=sv.state.vec, device=device)  # fmt: skip
        # several ranks: every rank holds all the points and the body state. The points are placed as on one rank
        # (global lattice-relative, xb_global / center_global: the body equations' torque arms), then moved into
        # the slab's local lattice with dV_b = 0 where another rank owns them (localize_points, every placement)
        self.halo = halo = ib.halo
        xb_rigid, center_rigid = ib.xb, ib.center
        if halo is not None:
            self.xb_global, self.center_global = wp.zeros_like(ib.xb), wp.zeros_like(ib.center)
            self.dvb_full = wp.clone(ib.dvb)
            self.localize_kernel = localize_points_kernel(dim, dtype)
            xb_rigid, center_rigid = self.xb_global, self.center_global
            lat = halo.global_lattice
        point_arrays = {"start": wp.array(start, dtype=int, device=device),
                        "end": wp.array(end, dtype=int, device=device),
                        "xb": xb_rigid, "center": center_rigid, "stage_acc": self.stage_acc}  # fmt: skip
        self.rigid = RigidBodies(specs, sv.tableau, dim, dtype, device, points=point_arrays)
        # reference offsets r_b = X_b - x in the body frame (the initial orientation is the identity)
        r_ref = np.zeros((pts.count, 3))
        r_ref[:, :dim] = ib.forcing_x - np.asarray(refs, dtype=np.float64)[body]
        self.r_ref = wp.array(r_ref, dtype=wp.vec3d, device=device)
        self.is_wall = wp.array(np.array([b.kind == "wall" for b in scene.bodies], dtype=np.int32), dtype=int,
                                device=device)  # fmt: skip
        self.body_w = wp.zeros(len(specs), dtype=wp.types.vector(3, dtype), device=device)
        self.interior_dp = wp.zeros(len(specs), dtype=sv.state.vec, device=device)
        # numerics.ib_enclosed_rate = "body" or "volume": which body enclosed each particle at the last step (-1 at
        # the start); "body": its velocity at the end of that step; "volume": per body the sums and state of the
        # rate (kernels/ib.py, volume_rate_kernels; slot VS_VOLUME holds the body's volume)
        self.body_rate = ib.stage_kernels[0].body_rate
        self.volume_rate = ib.stage_kernels[0].volume_rate
        if self.body_rate or self.volume_rate:
            self.prev_inside = wp.full(sv.state.count, -1, dtype=int, device=device)
        if self.body_rate:
            self.prev_u = wp.zeros(sv.state.count, dtype=sv.state.vec, device=device)
        if self.volume_rate:
            sums = np.zeros((len(specs), VOLUME_SLOTS, 3))
            sums[:, int(VS_VOLUME), 0] = [0.0 if b.kind == "wall" else body_volume(b, dim) for b in scene.bodies]
            self.volume_sums = wp.array(sums, dtype=wp.vec3d, device=device)
            self.volume_kernels = volume_rate_kernels(dim, dtype)
        self.origin = wp.vec3d(*_pad3(lat.origin[:dim]))
        self.box = wp.vec3d(*_pad3(lat.lengths, 1.0))
        self.place_kernel = place_points_kernel(dim, dtype)
        self.launch_dim = max(pts.count, len(specs))
        self.stage_positions = True  # place the points at every stage's body position (False: once per step)
        self.place(update_positions=True)  # ub, body_u, body_w from the initial state

    def place(self, update_positions: bool) -> None:
        ib, sv, halo = self.ib, self.ib.solver, self.halo
        out = pass_structs(self.dim, ib.dtype).Placed()
        out.xb, out.center = (ib.xb, ib.center) if halo is None else (self.xb_global, self.center_global)
        out.ub, out.wall_pos, out.body_u, out.body_w = ib.ub, ib.pos, ib.body_u, self.body_w
        sv.launch(self.place_kernel, dim=self.launch_dim,
                  inputs=[1 if update_positions else 0, self.rigid.count, ib.points.count, self.origin, self.box,
                          self.rigid.motion, self.is_wall, ib.axis, self.rigid.state, self.r_ref, ib.body_id, out])
        if halo is not None and update_positions:  # ownership follows the points: each placement decides it again
            slab = Slab()
            slab.axis, slab.start, slab.stop = halo.axis, halo.start, halo.stop
            slab.h, slab.shift = halo.global_lattice.h, wp.vec3d(*halo.shift)
            sv.launch(self.localize_kernel, dim=self.launch_dim,
                      inputs=[self.rigid.count, ib.points.count, slab, self.box, self.xb_global, self.center_global,
                              self.dvb_full],
                      outputs=[ib.xb, ib.center, ib.dvb])  # fmt: skip

    # --- arguments of the moving IB kernels -------------------------------------------------------------
    def enclosed_arrays(self) -> dict:
        """The moving bodies' fields of the interior forcing's Enclosed struct (kernels/ib.py)."""
        arrays = {"body_w": self.body_w, "interior_dp": self.interior_dp, "stage_sum": self.rigid.stage_sum}
        if self.body_rate:
            arrays.update(prev_inside=self.prev_inside, prev_u=self.prev_u)
        if self.volume_rate:
            arrays.update(prev_inside=self.prev_inside, volume_sums=self.volume_sums,
                          volume_jump_here=1 if self.halo is None or self.halo.rank == 0 else 0)
        return arrays

    def keep_enclosure(self) -> None:
        """numerics.ib_enclosed_rate = "body" or "volume": before a new level set, which body encloses each particle
        now."""
        if self.body_rate or self.volume_rate:
            wp.copy(self.prev_inside, self.ib.inside)

    def after_levelset(self, dt: float | None) -> None:
        """numerics.ib_enclosed_rate = "volume": the enclosed sums of the new level set and each body's rate terms
        of the step of ``dt`` (two launches). ``dt`` None: a fresh state (Solver.prepare), whose level set also
        becomes the last step's enclosure, so that the first step captures nothing and closes no last step."""
        if not self.volume_rate:
            return
        ib, sv = self.ib, self.ib.solver
        fresh = dt is None
        if fresh:
            wp.copy(self.prev_inside, ib.inside)
        enclosed_sums, update = self.volume_kernels
        lat = sv.state.lattice
        sv.launch(enclosed_sums, dim=sv.state.count,
                  inputs=[ib.inside, sv.particle_args(), float(self.scene.fluid.density * lat.h**self.dim)],
                  outputs=[self.volume_sums])  # fmt: skip
        if self.halo is not None:  # each rank summed its own particles: the bodies' sums over all ranks
            sums = host_copy(self.volume_sums)
            sums[:, :VOLUME_SUMMED] = self.halo.sum_in_rank_order(np.ascontiguousarray(sums[:, :VOLUME_SUMMED]))
            self.volume_sums.assign(sums)
        sv.launch(update, dim=self.rigid.count,
                  inputs=[self.volume_sums, ib.body_u, self.body_w, ib.radius, float(self.scene.fluid.density),
                          1.0 if fresh else float(dt), float(lat.h), 1 if fresh else 0])  # fmt: skip

    # --- per stage ---------------------------------------------------------------------------------------
    def after_stage(self, stage: int, dt: float) -> None:
        """After the forcing of stage ``stage``: the bodies take their RK stage (free ones with the stage's force,
        prescribed ones at constant velocity) and the points get the next stage's positions and desired velocity."""
        sv = self.ib.solver
        if self.halo is not None and self.couple:  # the global force: each point's (one owner), interiors' sums
            sv.launch_counts["halo_sum"] += 1
            self.halo.sum_arrays([self.stage_acc, self.rigid.stage_sum])
        self.rigid.stage(stage, dt, sv.launch)
        self.place(update_positions=self.stage_positions or stage == sv.tableau.stages - 1)

    def carried_arrays(self) -> dict:
        """The body state and everything placed from it (points, level-set centres, body velocities), and the
        enclosed momentum's rate of the last step (part of forces()), by name."""
        ib = self.ib
        arrays = {"state": self.rigid.state, "xb": ib.xb, "ub": ib.ub, "center": ib.center, "pos": ib.pos,
                  "body_u": ib.body_u, "body_w": self.body_w, "interior_dp": self.interior_dp, "phi": ib.phi,
                  "inside": ib.inside}  # fmt: skip
        if self.body_rate:
            arrays.update(prev_inside=self.prev_inside, prev_u=self.prev_u)
        if self.volume_rate:
            arrays.update(prev_inside=self.prev_inside, volume_sums=self.volume_sums)
        if self.halo is not None:  # several ranks: the global placement and this rank's ownership
            arrays.update(xb_global=self.xb_global, center_global=self.center_global, dvb=ib.dvb)
        return arrays

    # --- diagnostics ---------------------------------------------------------------------------------------
    def state_numpy(self) -> dict[str, np.ndarray]:
        return self.rigid.numpy()
