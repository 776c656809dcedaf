"""The self-propelled swimmer coupled to the fluid (paper Sec. 5).

The swimmer is a rigid body (centre of mass x_c, velocity u_c, yaw theta, yaw rate omega) that carries a prescribed
deformation expressed in its body frame (warp_rsph/swimmer.py: centre of mass fixed at the origin, zero angular
momentum). Every RK stage, on the device and without host synchronisation:

1. the boundary points and the midline are placed from the tabulated body-frame deformation (``SwimmerTable``,
   Hermite in time) at the stage's time: X_b = x_c + R(theta) X'_b, and the desired velocity is the deformation
   velocity plus the rigid motion, u_desired = u_c + omega e_z x R X'_b + R V'_b;
2. the direct forcing of the IB (kernels/ib.py) drives the fluid to u_desired; the particles enclosed by the body
   are forced to the velocity of the nearest midline segment (kernels/ib.py, ``ib_interior``);
3. the stage's fluid force F and yaw torque M_z (forcing of the boundary points, interior forcing and the rate of
   change of the enclosed momentum, as for rigid bodies, warp_rsph/rigid.py) advance Newton's equations (paper
   Eq. 37-39): m du_c/dt = F,  d(I omega)/dt = M_z, i.e. d omega/dt = (M_z - dI/dt omega) / I, with I(t), dI/dt
   of the deforming body; x_c and theta follow. Same tableau as the fluid (the boundary lags the body by a stage).

After remeshing, the level set and the interior flags are rebuilt from the midline (``swimmer_levelset``), and the
ghost density is set as for any body.

Moving frame (``effects.moving_frame``, paper Sec. 5.3): the domain moves along x with the swimmer's x velocity,
so the swimmer keeps its x position in the domain. The fluid receives the fictitious force -a_frame e_x (one extra
launch per stage, only when enabled), with a_frame = F_x / m the swimmer's lab acceleration; the velocities of the
fluid and of the body in the state are relative to the domain, and the diagnostics add the frame's velocity and
travel (``frame_u``, ``frame_x``) back for the lab frame.

Explicit coupling of a neutrally buoyant body is unstable where the fluid the forcing accelerates with the body (a
band about the surface) outweighs the body; the thin swimmer (half width 0.01-0.04 L) is such a body. The body
equations are therefore solved with an added mass m_a (``numerics.swimmer_added_mass`` times rho_f S h, S the
surface): (m + m_a) k = F + m_a k_prev per stage, whose fixed point is Newton's law (see kernels/swimmer.py).
"""

import math

import numpy as np
import warp as wp

from .kernels.arguments import StageStep, SwimmerBody, pass_structs
from .kernels.swimmer import SwimmerState, swimmer_geometry_kernels, swimmer_stage_kernel
from .scene import Scene
from .state import host_copy
from .swimmer import SwimmerShape, SwimmerTable


def swimmer_shape(body) -> SwimmerShape:
    return SwimmerShape(length=body.length, period=body.period)


class SwimmerMotion:
    """The swimmer of an :class:`~warp_rsph.bodies.ImmersedBodies` (its only body): table, state, kernels."""

    def __init__(self, scene: Scene, ib, table: SwimmerTable):
        self.scene, self.ib, self.table = scene, ib, table
        sv = ib.solver
        dim, dtype, device = ib.dim, ib.dtype, ib.device
        self.dim, self.dtype, self.device = dim, dtype, device
        body = scene.bodies[0]
        lat = sv.state.lattice
        rho_f = scene.fluid.density
        rho_s = body.density if body.density is not None else rho_f
        self.mass = rho_s * table.mass  # the table is in the body's units (SwimmerShape(length=L, period=T))
        self.fluid_mass = rho_f * table.mass
        surface = float(table.area.sum())
        self.added_mass = scene.numerics.swimmer_added_mass * rho_f * surface * scene.domain.h
        self.moving_frame = bool(scene.effects.moving_frame)
        self.period = body.period
        n_all = len(table.s)
        self.n_points, self.n_all = table.point_count, n_all
        np_dtype = wp.dtype_to_numpy(dtype)
        self.tab_x = wp.array(table.x.reshape(-1, 3), dtype=wp.vec3d, device=device)
        self.tab_v = wp.array(table.v.reshape(-1, 3), dtype=wp.vec3d, device=device)
        self.inertia = wp.array(table.inertia * rho_s, dtype=wp.vec2d, device=device)
        self.mid_w = wp.array(table.mid_w.astype(np_dtype), dtype=dtype, device=device)
        self.mid_h = wp.array(table.mid_h.astype(np_dtype), dtype=dtype, device=device)
        self.mid_x = wp.zeros(table.mid_count, dtype=sv.state.vec, device=device)
        self.mid_u = wp.zeros(table.mid_count, dtype=sv.state.vec, device=device)
        self.radius = dtype(table.radius + 3.0 * scene.eps)
        st = SwimmerState()
        c = list(body.center) + [0.0] * (3 - dim)
        st.x = wp.vec3d(*c)
        for name in ("u", "ku", "force"):
            setattr(st, name, wp.vec3d(0.0, 0.0, 0.0))
        for name in ("theta", "omega", "frame_x", "frame_u", "frame_a", "t", "kw", "torque"):
            setattr(st, name, 0.0)
        self.state = wp.array([st], dtype=SwimmerState, device=device)
        self.base = wp.array([st], dtype=SwimmerState, device=device)
        self.acc = wp.array([st], dtype=SwimmerState, device=device)
        self.stage_acc = wp.zeros(table.point_count, dtype=sv.state.vec, device=device)
        self.stage_sum = wp.zeros((1, 5), dtype=wp.vec3d, device=device)  # F, M, dP/dt, its moment, enclosed mass
        self.interior_dp = wp.zeros(1, dtype=sv.state.vec, device=device)
        tab = sv.tableau
        self.stage_kernels = [swimmer_stage_kernel(dim, dtype, first=(s == 0), last=(s == tab.stages - 1),
                                                   accumulate=tab.needs_accumulator, moving_frame=self.moving_frame)
                              for s in range(tab.stages)]  # fmt: skip
        self.k = swimmer_geometry_kernels(dim, dtype)
        self.origin = wp.vec3d(*(list(lat.origin[:dim]) + [0.0] * (3 - dim)))
        self.box = wp.vec3d(*(list(lat.lengths) + [1.0] * (3 - dim)))
        self.place()

    # --- per stage ---------------------------------------------------------------------------------------
    def place(self) -> None:
        ib, sv = self.ib, self.ib.solver
        out = pass_structs(self.dim, self.dtype).Placed()
        out.xb, out.ub, out.center, out.body_u, out.mid_x, out.mid_u = ib.xb, ib.ub, ib.center, ib.body_u, \
            self.mid_x, self.mid_u  # fmt: skip
        sv.launch(self.k.place, dim=self.n_all,
                  inputs=[self.origin, self.box, wp.float64(self.period), self.table.samples, self.n_points,
                          self.n_all, self.tab_x, self.tab_v, self.state, out])  # fmt: skip

    def before_stage(self, stage: int) -> None:
        """The fictitious force of the moving frame on the fluid (before the IB forcing reads du/dt)."""
        if self.moving_frame:
            sv = self.ib.solver
            sv.launch(self.k.frame_acceleration, dim=sv.state.count, inputs=[self.state], outputs=[sv.dudt])

    def enclosed_arrays(self) -> dict:
        """The swimmer's fields of the interior forcing's Enclosed struct (kernels/ib.py)."""
        return {"interior_dp": self.interior_dp, "stage_sum": self.stage_sum, "mid_x": self.mid_x, "mid_u": self.mid_u}

    def after_stage(self, stage: int, dt: float) -> None:
        """The swimmer's RK stage with the stage's force, then the points at the next stage's time."""
        sv, tab = self.ib.solver, self.ib.solver.tableau
        last = stage == tab.stages - 1
        a_next = 0.0 if last else tab.a[stage]
        step = StageStep()
        step.dt_a, step.dt, step.b = a_next * dt, dt, tab.b[stage]
        body = SwimmerBody()
        body.mass, body.added_mass, body.fluid_mass, body.period = self.mass, self.added_mass, self.fluid_mass, \
            self.period  # fmt: skip
        body.samples, body.inertia = self.table.samples, self.inertia
        forces = pass_structs(self.dim, self.dtype).StageForces()
        forces.xb, forces.center, forces.stage_acc, forces.stage_sum = self.ib.xb, self.ib.center, self.stage_acc, \
            self.stage_sum  # fmt: skip
        sv.launch(self.stage_kernels[stage], dim=1,
                  inputs=[step, body, self.n_points, forces, self.state, self.base, self.acc])
        self.place()

    # --- after remeshing -----------------------------------------------------------------------------------
    def levelset(self) -> None:
        """phi and the interior flags from the midline at the end of the step (see swimmer_levelset)."""
        ib, sv = self.ib, self.ib.solver
        sv.launch(self.k.levelset, dim=sv.state.count,
                  inputs=[sv.lattice_args(), self.radius, ib.center, self.mid_x, self.mid_w, self.mid_h],
                  outputs=[ib.phi, ib.inside])  # fmt: skip

    def carried_arrays(self) -> dict:
        """The swimmer's state (with the RK base and accumulator), the placed points and midline, the enclosed
        momentum's rate of the last step and the level set, by name."""
        ib = self.ib
        return {"state": self.state, "base": self.base, "acc": self.acc, "xb": ib.xb, "ub": ib.ub,
                "center": ib.center, "body_u": ib.body_u, "mid_x": self.mid_x, "mid_u": self.mid_u,
                "interior_dp": self.interior_dp, "phi": ib.phi, "inside": ib.inside}  # fmt: skip

    # --- diagnostics ---------------------------------------------------------------------------------------
    def swimmer_numpy(self) -> dict:
        """The swimmer in the lab frame: position of the centre (the domain's travel added), velocity, yaw, yaw
        rate, the last step's fluid force and torque, and the tail tip's position (host Hermite of the table)."""
        s = host_copy(self.state)[0]
        x = np.array(s["x"], dtype=np.float64)
        u = np.array(s["u"], dtype=np.float64)
        x[0] += float(s["frame_x"])
        u[0] += float(s["frame_u"])
        theta = float(s["theta"])
        X, _ = self.table.interpolate(float(s["t"]))
        tip = X[self.table.tail_index]
        c, sn = math.cos(theta), math.sin(theta)
        tip_lab = x + np.array([c * tip[0] - sn * tip[1], sn * tip[0] + c * tip[1], tip[2]])
        return {"position": x, "velocity": u, "yaw": theta, "yaw_rate": float(s["omega"]),
                "force": np.array(s["force"], dtype=np.float64), "torque": float(s["torque"]), "tail_tip": tip_lab,
                "frame_x": float(s["frame_x"]), "frame_u": float(s["frame_u"]), "time": float(s["t"])}  # fmt: skip

    def state_numpy(self) -> dict[str, np.ndarray]:
        """As RigidBodies.numpy() (bodies, 3): centre and velocity in the domain, angular velocity and angle."""
        s = host_copy(self.state)[0]
        return {"x": np.asarray(s["x"], dtype=np.float64)[None], "u": np.asarray(s["u"], dtype=np.float64)[None],
                "w": np.array([[0.0, 0.0, float(s["omega"])]]), "ang": np.array([[0.0, 0.0, float(s["theta"])]])}
