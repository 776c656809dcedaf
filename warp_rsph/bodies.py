"""Immersed bodies: geometry, boundary points, level set and the direct-forcing IB of the solver.

Coordinates given to kernels are lattice-relative (the lattice node c sits at c h); the scene's
coordinates are the fluid domain's, and the lattice origin (image layers before x = 0) is subtracted here.
"""

import math
import warnings
from dataclasses import dataclass

import numpy as np
import warp as wp

from .ghost import GhostVelocities, control_volume_forces, surface_forces_torques, surface_tractions, wall_vorticity
from .kernels.arguments import pass_structs
from .kernels.ib import (
    FUSED_PAIRS,
    FUSED_POINTS,
    FUSED_THREADS,
    LANES,
    body_force_kernel,
    ib_band_kernels,
    ib_kernels,
    ib_normalise_kernels,
)
from .kernels.levelset import BODY_BALL, BODY_BALL_INSIDE, BODY_SLAB, BODY_WALL, levelset_kernels
from .kernels.smoothing import IB_DELTA_NUMPY, QUARTIC_SUPPORT
from .rigid import BodyMotion
from .scene import Body, Scene, SceneError, StabilityWarning
from .state import carried, host_copy
from .swimmer import SwimmerShape, SwimmerTable
from .swimmer_motion import SwimmerMotion


@dataclass
class BoundaryPoints:
    """Points on the body surfaces (host arrays, scene coordinates).

    x        positions [length], (count, dim)
    normal   outward unit normals, (count, dim)
    area     surface element [length^(dim-1)], (count,)
    body     index of the body each point belongs to, (count,)
    velocity desired velocity [length/time], (count, dim)
    """

    x: np.ndarray
    normal: np.ndarray
    area: np.ndarray
    body: np.ndarray
    velocity: np.ndarray

    @property
    def count(self) -> int:
        return len(self.area)

    def retracted(self, scene: Scene) -> tuple[np.ndarray, np.ndarray]:
        """(positions, surface elements) where the direct forcing acts: the points moved numerics.ib_retraction h
        into their body along the normal (Breugem 2012), the elements of a cylinder or sphere scaled with its
        radius there ((R -+ r h) / R to the power dim - 1; slabs and walls: unchanged). Without retraction the
        points themselves."""
        r = scene.numerics.ib_retraction * scene.domain.h
        if r == 0.0:
            return self.x, self.area
        scale, shift = np.ones(self.count), np.full(self.count, r)
        for i, b in enumerate(scene.bodies):
            if b.kind in ("cylinder", "sphere"):
                radius = 0.5 * b.diameter
                scale[self.body == i] = ((radius + r if b.inside else radius - r) / radius) ** (scene.domain.dim - 1)
            elif b.kind == "swimmer":  # its table holds the retracted points already (swimmer.retract_points)
                shift[self.body == i] = 0.0
        return self.x - shift[:, None] * self.normal, self.area * scale


def cylinder_points(center, diameter: float, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """N ~ pi d / h points evenly on the circle, offset by half a spacing."""
    count = max(8, int(round(math.pi * diameter / h)))
    theta = 2.0 * math.pi * (np.arange(count) + 0.5) / count
    normal = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    x = np.asarray(center, dtype=np.float64) + 0.5 * diameter * normal
    return x, normal, np.full(count, math.pi * diameter / count)


def sphere_points(center, diameter: float, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """N ~ pi d^2 / h^2 points on a Fibonacci spiral: nearly uniform, spacing about h."""
    count = max(32, int(round(math.pi * diameter**2 / h**2)))
    i = np.arange(count) + 0.5
    z = 1.0 - 2.0 * i / count
    rho = np.sqrt(1.0 - z * z)
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i
    normal = np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)
    x = np.asarray(center, dtype=np.float64) + 0.5 * diameter * normal
    return x, normal, np.full(count, math.pi * diameter**2 / count)


def wall_points(axis: int, position: float, lengths, h: float, dim: int) -> tuple[np.ndarray, ...]:
    """Points on the plane x_axis = position at the lattice nodes of the other axes (spacing h)."""
    axes = [np.arange(int(round(lengths[a] / h))) * h if a != axis else np.array([position]) for a in range(dim)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    normal = np.zeros_like(grid)
    normal[:, axis] = 1.0
    return grid, normal, np.full(len(grid), h ** (dim - 1))


def slab_wavevector(body: Body, lengths) -> list[float]:
    """k = (periods_a / L_a): the slab's mid-plane is k.(x - center) = integer [1/length]."""
    return [p / L for p, L in zip(body.periods, lengths, strict=True)]


def slab_points(body: Body, lengths, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points spaced about h on both faces of a 2D slab over one period of its (wrapping) lines: a face closes
    after the box vector (periods_1 L_0, -periods_0 L_1); normals point into the fluid."""
    k = np.asarray(slab_wavevector(body, lengths))
    n = k / np.linalg.norm(k)
    period = np.array([body.periods[1] * lengths[0], -body.periods[0] * lengths[1]])
    count = max(8, int(round(np.linalg.norm(period) / h)))
    s = (np.arange(count) + 0.5) / count
    xs, normals = [], []
    for side in (1.0, -1.0):
        x = np.asarray(body.center) + side * 0.5 * body.thickness * n + s[:, None] * period
        xs.append(np.mod(x, np.asarray(lengths)))
        normals.append(np.broadcast_to(side * n, x.shape))
    area = np.full(2 * count, np.linalg.norm(period) / count)
    return np.concatenate(xs), np.concatenate(normals), area


def boundary_points(scene: Scene) -> BoundaryPoints:
    h, dim = scene.domain.h, scene.domain.dim
    parts = []
    for i, b in enumerate(scene.bodies):
        if b.kind == "slab":
            x, nrm, area = slab_points(b, scene.domain.lengths, h)
        elif b.kind == "cylinder":
            x, nrm, area = cylinder_points(b.center, b.diameter, h)
        elif b.kind == "sphere":
            x, nrm, area = sphere_points(b.center, b.diameter, h)
        else:
            x, nrm, area = wall_points(b.axis, b.position, scene.domain.lengths, h, dim)
        if b.inside:  # the fluid is inside the surface: the normals point inwards
            nrm = -nrm
        vel = np.broadcast_to(np.asarray(b.velocity or [0.0] * dim, dtype=np.float64), x.shape)
        parts.append((x, nrm, area, np.full(len(area), i, dtype=np.int32), vel))
    cat = [np.concatenate([p[k] for p in parts]) for k in range(5)]
    return BoundaryPoints(*cat)


def body_mesh(body: Body, domain, h: float) -> tuple[np.ndarray, np.ndarray]:
    """A surface mesh for display (scene coordinates): (points (n, 3), faces (m, k) vertex indices).

    Cylinder: a polygon disk in z = 0; sphere: a latitude-longitude sphere; wall: a quad over the domain.
    """
    if body.kind == "cylinder":
        count = max(16, int(round(math.pi * body.diameter / h)))
        theta = 2.0 * math.pi * np.arange(count) / count
        pts = np.zeros((count, 3))
        pts[:, 0] = body.center[0] + 0.5 * body.diameter * np.cos(theta)
        pts[:, 1] = body.center[1] + 0.5 * body.diameter * np.sin(theta)
        return pts, np.arange(count)[None, :]
    if body.kind == "sphere":
        n_lat, n_lon = 16, 32
        lat = np.linspace(0.0, math.pi, n_lat + 1)
        lon = np.linspace(0.0, 2.0 * math.pi, n_lon, endpoint=False)
        la, lo = np.meshgrid(lat, lon, indexing="ij")
        unit = np.stack([np.sin(la) * np.cos(lo), np.sin(la) * np.sin(lo), np.cos(la)], axis=-1).reshape(-1, 3)
        pts = np.asarray(body.center) + 0.5 * body.diameter * unit
        faces = []
        for i in range(n_lat):
            for j in range(n_lon):
                a, b = i * n_lon + j, i * n_lon + (j + 1) % n_lon
                faces.append([a, b, b + n_lon, a + n_lon])
        return pts, np.asarray(faces)
    lengths = list(domain.lengths) + [0.0] * (3 - domain.dim)
    corners = np.zeros((4, 3))
    others = [a for a in range(3) if a != body.axis][:2]
    for k, (s0, s1) in enumerate([(0, 0), (1, 0), (1, 1), (0, 1)]):
        corners[k, body.axis] = body.position
        corners[k, others[0]] = s0 * lengths[others[0]]
        corners[k, others[1]] = s1 * lengths[others[1]]
    return corners, np.arange(4)[None, :]


def reference_area(body: Body, dim: int) -> float:
    """Frontal area (3D) or length (2D) that force coefficients are normalised with."""
    if body.kind in ("wall", "slab"):
        return 1.0
    if body.kind == "swimmer":  # its length (2D) or length squared (3D)
        return body.length ** (dim - 1)
    return body.diameter if dim == 2 else math.pi * body.diameter**2 / 4.0


class ImmersedBodies:
    """Direct-forcing immersed boundary and level set of a scene's bodies (allocated only when it has some)."""

    def __init__(self, scene: Scene, solver):
        self.scene = scene
        self.solver = solver
        s = solver.state
        self.dim, self.dtype, self.device = s.lattice.dim, s.dtype, s.device
        self.halo = solver.halo
        self.swimmer_table = None
        self.points = self._rank_points(scene)
        self._allocate_points(scene)
        self._build_stage_kernels(scene)
        self._allocate_levelset(scene)
        self._build_motion(scene)
        self._build_normalisation(scene)

    # --- construction ---------------------------------------------------------------------------------
    def _rank_points(self, scene: Scene) -> BoundaryPoints:
        """The boundary points (scene coordinates) this rank holds: all of them on one rank."""
        if scene.bodies[0].kind == "swimmer":  # the only body (scene validation)
            if self.halo is not None:
                raise SceneError("bodies: a swimmer runs on one rank only (its boundary points move between slabs)")
            pts = self._swimmer_points(scene)
        else:
            pts = boundary_points(scene)
        self.point_index = None  # several ranks: the global indices of the boundary points this rank holds
        if self.halo is not None:  # fixed bodies: the points in its rows; moving ones: all (rigid.BodyMotion)
            moving = any(b.motion != "fixed" for b in scene.bodies)
            self.point_index = np.arange(pts.count) if moving else self.halo.own_points(pts.x)
            i = self.point_index
            pts = BoundaryPoints(pts.x[i], pts.normal[i], pts.area[i], pts.body[i], pts.velocity[i])
        return pts

    def _allocate_points(self, scene: Scene) -> None:
        """The points' device arrays (lattice-relative positions), their forcing and the per-body force sums."""
        s, pts, dtype, vec, device = self.solver.state, self.points, self.dtype, self.solver.state.vec, self.device
        origin = np.asarray(s.lattice.origin[: self.dim])
        np_dtype = wp.dtype_to_numpy(dtype)
        self.forcing_x, forcing_area = pts.retracted(scene)  # the points themselves unless numerics.ib_retraction
        self.xb = wp.array((self.forcing_x - origin).astype(np_dtype), dtype=vec, device=device)
        self.ub = wp.array(pts.velocity.astype(np_dtype), dtype=vec, device=device)
        self.dvb = wp.array((forcing_area * s.lattice.h).astype(np_dtype), dtype=dtype, device=device)
        self.body_id = wp.array(pts.body, dtype=int, device=device)
        self.strength = wp.zeros(pts.count, dtype=vec, device=device)
        self.force_acc = wp.zeros(pts.count, dtype=vec, device=device)
        self.forces_buf = wp.zeros((len(scene.bodies), self.dim), dtype=wp.float64, device=device)
        self.iterations = scene.numerics.ib_iterations

    def _build_stage_kernels(self, scene: Scene) -> None:
        """The IB kernels of each RK stage, built for the bodies' motion: moving (prescribed or free), coupled (free),
        the swimmer."""
        tab = self.solver.tableau
        self.moving = any(b.motion != "fixed" for b in scene.bodies)
        self.delta = scene.numerics.ib_kernel
        # the passes over the boundary points with the stencil's nodes spread over threads (kernels/ib.py): on CUDA,
        # where a thread per point makes launches of a few tens of threads walking 25 or 125 nodes in series; not on
        # the CPU, whose backend runs one thread
        lanes = self.solver.ib_lanes
        self.lanes = wp.get_device(self.device).is_cuda if lanes is None else bool(lanes)
        # one launch per stage (kernels/ib.py ib_stage_fused): fixed bodies forced at the surface and inside, one rank
        self.fused = (self.solver.ib_fused and not self.moving and self.swimmer_table is None and self.halo is None
                      and scene.numerics.body_coupling != "ghost" and scene.numerics.ib_interior
                      and self.points.count <= FUSED_POINTS
                      and self.points.count * 5**self.dim <= FUSED_PAIRS)  # fmt: skip
        # numerics.ib_interior_depth on moving rigid bodies: the band is marked at every step (mark_free_band)
        self.moving_band = (self.moving and self.swimmer_table is None and scene.numerics.ib_interior_depth > 0.0
                            and scene.numerics.body_coupling != "ghost")  # fmt: skip
        moving_flags = {"moving": True, "couple": any(b.motion == "free" for b in scene.bodies)} if self.moving else {}
        if self.moving_band:
            moving_flags["band"] = True
        rate = _enclosed_rate(scene)
        if rate is not None:
            moving_flags[rate + "_rate"] = True
        self.stage_kernels = [
            ib_kernels(self.dim, self.dtype, first=(st == 0), last=(st == tab.stages - 1),
                       accumulate=tab.needs_accumulator, swimmer=self.swimmer_table is not None, delta=self.delta,
                       **moving_flags)
            for st in range(tab.stages)
        ]  # fmt: skip
        self.force_kernel = body_force_kernel(self.dim, self.dtype)

    def _allocate_levelset(self, scene: Scene) -> None:
        """The bodies' geometry for the level set (lattice-relative), the level set and the interior forcing."""
        s, dim, dtype, vec, device = self.solver.state, self.dim, self.dtype, self.solver.state.vec, self.device
        origin = np.asarray(s.lattice.origin[:dim])
        np_dtype = wp.dtype_to_numpy(dtype)
        kinds, centers, radii, axes, positions, normals = [], [], [], [], [], []
        for b in scene.bodies:
            normals.append(slab_wavevector(b, scene.domain.lengths) if b.kind == "slab" else [0.0] * dim)
            if b.kind == "slab":
                kinds.append(BODY_SLAB)
                centers.append(np.asarray(b.center) - origin)
                radii.append(0.5 * b.thickness)
                axes.append(0)
                positions.append(0.0)
            elif b.kind == "wall":
                kinds.append(BODY_WALL)
                centers.append([0.0] * dim)
                radii.append(0.0)
                axes.append(b.axis)
                positions.append(b.position - origin[b.axis])
            else:  # (a swimmer's level set comes from its midline: SwimmerMotion.levelset)
                kinds.append(BODY_BALL_INSIDE if b.inside else BODY_BALL)
                centers.append(np.asarray(b.center) - origin)
                radii.append(0.5 * b.diameter if b.diameter is not None else 0.0)
                axes.append(0)
                positions.append(0.0)
        self.kind = wp.array(np.asarray(kinds, dtype=np.int32), dtype=int, device=device)
        self.center = wp.array(np.asarray(centers, dtype=np_dtype).reshape(-1, dim), dtype=vec, device=device)
        self.radius = wp.array(np.asarray(radii, dtype=np_dtype), dtype=dtype, device=device)
        self.axis = wp.array(np.asarray(axes, dtype=np.int32), dtype=int, device=device)
        self.pos = wp.array(np.asarray(positions, dtype=np_dtype), dtype=dtype, device=device)
        self.normal = wp.array(np.asarray(normals, dtype=np_dtype).reshape(-1, dim), dtype=vec, device=device)
        self.phi = wp.zeros(s.count, dtype=dtype, device=device)
        self.inside = wp.zeros(s.count, dtype=int, device=device)
        body_u = [list(b.velocity or [0.0] * dim) for b in scene.bodies]
        self.body_u = wp.array(np.asarray(body_u, dtype=np_dtype), dtype=vec, device=device)
        self.interior_force = wp.zeros(len(scene.bodies), dtype=vec, device=device)
        self.interior_forcing = scene.numerics.ib_interior and any(b.kind != "wall" for b in scene.bodies)
        self.ls = levelset_kernels(dim, dtype)
        self.ghost = scene.effects.ghost_density and any(b.kind != "wall" for b in scene.bodies)
        self.ghost_band = dtype(QUARTIC_SUPPORT * scene.eps)
        # fixed bodies: ib_interior and ghost_density launched over the particles they can touch (set_index_lists);
        # numerics.ib_interior_depth works through the interior list for them, through free_band for moving ones
        self.interior_depth = float(scene.numerics.ib_interior_depth * scene.domain.h)
        self.reach = self.free_band = None
        if self.moving_band:
            self.reach = wp.zeros(s.count, dtype=dtype, device=device)
            self.free_band = wp.zeros(s.count, dtype=int, device=device)
            self.band_k = ib_band_kernels(self.dim, dtype, self.delta)
        self.index_lists = True
        self.deep_index = None  # set_index_lists: fixed bodies with numerics.ib_interior_depth (deep_density)
        self.deep_sums = wp.zeros(len(scene.bodies), dtype=wp.vec2d, device=device) if (
            scene.numerics.ib_deep_density) else None  # fmt: skip
        self.no_index = wp.empty(0, dtype=int, device=device)
        self.index_store = None  # int32: the enclosed particles, then the ghost band (ascending); None: full launches
        self.interior_index = self.ghost_index = self.no_index

    def _build_motion(self, scene: Scene) -> None:
        """The motion of moving bodies (the swimmer's, or the rigid bodies'; None for fixed bodies) and, with
        numerics.body_coupling = "ghost", the ghost velocities for the operators instead of the surface forcing."""
        self.swimmer = None
        self.motion = None
        self.motion_name = "swimmer" if self.swimmer_table is not None else "motion"  # in the carried names
        if self.swimmer_table is not None:
            self.motion = self.swimmer = SwimmerMotion(scene, self, self.swimmer_table)
        elif self.moving:
            self.motion = BodyMotion(scene, self)
        self.ghost_velocities = None
        if scene.numerics.body_coupling == "ghost":
            if self.halo is not None:
                raise SceneError("numerics.body_coupling = 'ghost' runs on one rank only")
            self.ghost_velocities = GhostVelocities(self)
        self.cv_shells = None  # numerics.ghost_force = "control-volume": (body, a, b) per body [length]
        if self.ghost_velocities is not None and scene.numerics.ghost_force == "control-volume":
            a, b = scene.numerics.ghost_force_shell
            self.cv_shells = [(i, a * 0.5 * body.diameter, b * 0.5 * body.diameter)
                              for i, body in enumerate(scene.bodies)]  # fmt: skip
            self.cv_samples = []  # (time, momentum in each shell) of the last calls

    def _build_normalisation(self, scene: Scene) -> None:
        """numerics.ib_normalise: the forcing uses dV_b / (A 1)_b (kernels/ib.py, ib_normalise_kernels); fixed
        bodies compute it once, moving ones at every stage from the points' current positions. Without it, the
        forcing's gain is checked once."""
        self.dvb_forcing = self.dvb
        self.normalise = scene.numerics.ib_normalise
        self.forcing_gain = None  # lambda_max of the plain forcing at the first positions (checked when not normalised)
        if not self.normalise and self.halo is None:
            self._check_forcing_gain(scene)
        if self.normalise:
            if self.halo is not None:
                raise SceneError("numerics.ib_normalise runs on one rank only (its row sums span the slabs)")
            self.dvb_forcing = wp.clone(self.dvb)
            self.row_sum = wp.zeros(self.points.count, dtype=self.dtype, device=self.device)
            self.unit_spread = wp.zeros(self.solver.state.count, dtype=self.dtype, device=self.device)
            self.normalise_k = ib_normalise_kernels(self.dim, self.dtype, self.delta)
            self.update_point_weights()

    def _swimmer_points(self, scene: Scene) -> BoundaryPoints:
        """Boundary points of a swimmer at t = 0 (scene coordinates) from its deformation table."""
        b = scene.bodies[0]
        dim = scene.domain.dim
        table = SwimmerTable(SwimmerShape(length=b.length, period=b.period), dim, scene.domain.h,
                             retraction=scene.numerics.ib_retraction * scene.domain.h)
        self.swimmer_table = table
        n = table.point_count
        x = np.asarray(b.center, dtype=np.float64) + table.x[0, :n, :dim]
        return BoundaryPoints(x=x, normal=table.normal0[:, :dim], area=table.area, body=np.zeros(n, dtype=np.int32),
                              velocity=table.v[0, :n, :dim].copy())  # fmt: skip

    def _check_forcing_gain(self, scene: Scene) -> None:
        """Warn (StabilityWarning) where the forcing passes amplify the slip: lambda_max of interpolation o
        spreading at or above FORCING_GAIN_LIMIT at the points' first positions (a host power iteration)."""
        lat = self.solver.state.lattice
        gain = forcing_gain(self.xb.numpy().astype(np.float64), self.dvb.numpy().astype(np.float64), lat.h,
                            lat.cells, IB_DELTA_NUMPY[self.delta])["plain"]  # fmt: skip
        self.forcing_gain = gain
        if gain >= FORCING_GAIN_LIMIT:
            warnings.warn(f"bodies: the direct forcing's passes amplify the slip at the boundary points "
                          f"(largest eigenvalue of interpolation o spreading {gain:.3g} >= {FORCING_GAIN_LIMIT}: "
                          f"points of opposite faces share lattice nodes, a body thinner than ~2 h); set "
                          f"numerics.ib_normalise = true (docs/method.md)", StabilityWarning, stacklevel=4)  # fmt: skip

    # --- per stage ------------------------------------------------------------------------------------
    def update_point_weights(self) -> None:
        """numerics.ib_normalise: the row sums r_b of interpolation o spreading at the points' current positions,
        and the surface elements the forcing uses, dV_b / max(r_b, 0.1)."""
        sv = self.solver
        spread, gather = self.normalise_k
        self.unit_spread.zero_()
        lat, parts = sv.lattice_args(), sv.particle_args()
        sv.launch(spread, dim=self.points.count, inputs=[lat, self.xb, self.dvb, parts], outputs=[self.unit_spread])
        sv.launch(gather, dim=self.points.count, inputs=[lat, self.xb, self.dvb, parts, self.unit_spread],
                  outputs=[self.row_sum, self.dvb_forcing])  # fmt: skip

    def apply(self, stage: int, dt: float) -> None:
        """Add the direct forcing of every boundary point to the stage's right-hand side (solver.dudt)."""
        sv = self.solver
        if self.normalise and self.motion is not None:  # the points moved with the last stage
            self.update_point_weights()
        tab = sv.tableau
        last = stage == tab.stages - 1
        c = tab.b[stage] * dt if last else tab.a[stage] * dt
        k = self.stage_kernels[stage]
        if self.swimmer is not None:
            self.swimmer.before_stage(stage)  # the moving frame's fictitious force, if enabled
        if self.interior_forcing and stage == 0:
            self.interior_force.zero_()
            if self.motion is not None:
                self.motion.interior_dp.zero_()
        if self.fused and self.index_store is not None:  # the whole stage in one block
            sv.launch(k.ib_stage_fused, dim=1, block_dim=FUSED_THREADS,
                      inputs=[sv.lattice_args(), self.stage_forcing(c, tab.b[stage], dt), self.iterations,
                              self.points.count, self.enclosed_args(), self.point_args(), sv.particle_args(),
                              sv.work_args(), self.interior_index])  # fmt: skip
            return
        if self.interior_forcing:
            self._interior(k, c, stage, dt, first_call=True)
        halo = self.halo
        if halo is not None:  # the stencils of points near a slab face read halo particles' du/dt
            sv.exchange_halo([sv.dudt])
        forcing = self.stage_forcing(c, tab.b[stage], dt)
        passes = 0 if self.ghost_velocities is not None else self.iterations  # ghosts: no surface forcing
        for it in range(passes):
            self.interpolate(k, forcing, first_pass=it == 0)
            if halo is not None:  # the halo rows collect this rank's spreading only, which goes to their owners
                halo.zero_halo([sv.dudt])
            self.spread(k)
            if halo is not None:
                sv.launch_counts["halo_reverse_add"] += 1
                halo.reverse_add([sv.dudt])
                sv.exchange_halo([sv.dudt])
        if self.ghost_velocities is not None and self.motion is not None and self.motion.couple:
            # free bodies: the stage's force and torque are the fluid's surface stress (not the interior forcing)
            self.motion.rigid.stage_sum.zero_()
            self.ghost_velocities.surface_sums(self.motion.rigid.stage_sum)
        if self.interior_forcing and self.ghost_velocities is None:
            # the spreading reaches 2 h into the body: hold the enclosed particles at the body's velocity again
            self._interior(k, c, stage, dt, first_call=False)
            if halo is not None:  # halo du/dt as the owner's (the RK4 accumulator of halo particles reads it)
                sv.exchange_halo([sv.dudt])
        if self.motion is not None:
            self.motion.after_stage(stage, dt)  # body equations (free), new boundary velocity / positions

    # --- the launches of the forcing (kernels/ib.py) ---------------------------------------------------------
    def stage_forcing(self, c: float, b_weight: float, dt: float):
        """The forcing's coefficients for a stage: u* = base + c rhs, RK weight b_weight, step dt."""
        co = pass_structs(self.dim, self.dtype).StageForcing()
        co.rho0, co.c, co.b_weight, co.dt = self.solver.rho0, self.dtype(c), self.dtype(b_weight), self.dtype(dt)
        return co

    def point_args(self):
        """The boundary points' arrays (kernels/ib.py, BoundaryPoints)."""
        pts = pass_structs(self.dim, self.dtype).BoundaryPoints()
        pts.xb, pts.ub, pts.dvb, pts.strength, pts.force_acc = self.xb, self.ub, self.dvb_forcing, self.strength, \
            self.force_acc  # fmt: skip
        if self.motion is not None:
            pts.stage_acc = self.motion.stage_acc
        return pts

    def enclosed_args(self):
        """The bodies as the interior forcing sees them (kernels/ib.py, Enclosed)."""
        enc = pass_structs(self.dim, self.dtype).Enclosed()
        enc.inside, enc.body_u, enc.body_x, enc.interior_force = self.inside, self.body_u, self.center, \
            self.interior_force  # fmt: skip
        if self.motion is not None:
            for name, array in self.motion.enclosed_arrays().items():
                setattr(enc, name, array)
        if self.free_band is not None:
            enc.free_band = self.free_band
        return enc

    def interpolate(self, k, forcing, *, first_pass: bool) -> None:
        """Steps 1-2 of one forcing pass: the points' strength and force from the tentative velocity."""
        sv = self.solver
        inputs = [sv.lattice_args(), forcing, 1 if first_pass else 0, self.point_args(), sv.particle_args(),
                  sv.work_args()]  # fmt: skip
        if self.lanes:
            sv.launch(k.ib_interpolate_lanes, dim=self.points.count, inputs=inputs, block_dim=LANES)
        else:
            sv.launch(k.ib_interpolate, dim=self.points.count, inputs=inputs)

    def spread(self, k) -> None:
        """Step 3 of one forcing pass: the points' strength onto du/dt."""
        sv = self.solver
        inputs = [sv.lattice_args(), self.point_args(), sv.particle_args(), sv.work_args()]
        if self.lanes:
            sv.launch(k.ib_spread_lanes, dim=self.points.count * k.nodes, inputs=inputs)
        else:
            sv.launch(k.ib_spread, dim=self.points.count, inputs=inputs)

    def _interior(self, k, c: float, stage: int, dt: float, first_call: bool = True) -> None:
        sv, tab = self.solver, self.solver.tableau
        if self.index_store is None and self.interior_depth > 0.0 and not self.moving_band:
            raise RuntimeError("numerics.ib_interior_depth acts through the fixed bodies' interior list, which is off")
        count = sv.state.count if self.index_store is None else self.interior_index.shape[0]
        if count == 0:
            return  # a listed launch with no enclosed particle
        sv.launch(k.ib_interior, dim=count,
                  inputs=[sv.lattice_args(), self.stage_forcing(c, tab.b[stage], dt), 1 if first_call else 0,
                          self.enclosed_args(), sv.particle_args(), sv.work_args(), self.interior_index])  # fmt: skip

    # --- after remeshing ----------------------------------------------------------------------------------
    def levelset(self) -> None:
        """phi and the enclosed particles' body index from the bodies' current geometry (no ghost density)."""
        sv = self.solver
        if self.swimmer is not None:
            self.swimmer.levelset()
        else:
            sv.launch(self.ls.reset_levelset, dim=sv.state.count, inputs=[sv.lattice_args(), self.shape_args()],
                      outputs=[self.phi, self.inside])  # fmt: skip

    def shape_args(self):
        """The bodies' shapes for the level set (kernels/levelset.py, BodyShapes)."""
        shapes = pass_structs(self.dim, self.dtype).BodyShapes()
        shapes.kind, shapes.center, shapes.radius, shapes.axis, shapes.pos, shapes.normal = self.kind, self.center, \
            self.radius, self.axis, self.pos, self.normal  # fmt: skip
        return shapes

    def reset_levelset(self, *, geometry: bool = True, dt: float | None = None) -> None:
        """The level set (``geometry``; the step leaves it out for bodies that do not move: their phi and enclosed
        particles stay what they are), then the ghost density. ``dt``: the step that follows (None: a fresh state;
        numerics.ib_enclosed_rate = "volume")."""
        sv = self.solver
        if geometry:
            if isinstance(self.motion, BodyMotion):
                self.motion.keep_enclosure()
            self.levelset()
        if self.halo is not None:  # an enclosed particle is forced (and its force counted) by its owner only
            self.halo.fill_halo(self.inside, -1)
        if geometry and self.index_store is None and self.index_lists and self.motion is None:
            self.set_index_lists(True)  # once: a fixed body's level set is the same every time it is made
        if geometry and self.moving_band:
            self.mark_free_band()
        if geometry and isinstance(self.motion, BodyMotion):
            self.motion.after_levelset(dt)
        if self.ghost:
            if self.halo is not None:  # ghosts near a slab face average the halo particles' remeshed density
                sv.exchange_halo([sv.state.drho0])
            count = sv.state.count if self.index_store is None else self.ghost_index.shape[0]
            if count > 0:
                sv.launch(self.ls.ghost_density, dim=count,
                          inputs=[sv.lattice_args(), self.ghost_band, sv.lattice_offsets, self.phi, self.ghost_index],
                          outputs=[sv.state.drho0])  # fmt: skip
        if self.deep_index is not None:
            self.deep_density()

    def deep_density(self) -> None:
        """numerics.ib_deep_density (fixed bodies with numerics.ib_interior_depth): the enclosed particles deeper
        than the ghost band take their body's mean density perturbation (its sum, so the mass, kept). The band that
        the depth leaves to the surface forcing moves, and its remeshing carries mass into the held particles behind
        it, which nothing pushes back: without this their density grew without bound (the cylinder at d = 8 h,
        Re 100: the enclosed maximum from 1.016 to 1.23 rho0 over t = 10-80; docs/method.md). Several ranks: each
        rank's sums over its own particles, added over the ranks on the host, then set."""
        sv = self.solver
        sv.launch(self.ls.deep_density_sums, dim=1, inputs=[self.deep_index, self.inside, sv.state.drho0],
                  outputs=[self.deep_sums])  # fmt: skip
        if self.halo is not None:
            self.deep_sums.assign(self.halo.allreduce(host_copy(self.deep_sums)))
        sv.launch(self.ls.deep_density_set, dim=self.deep_index.shape[0],
                  inputs=[self.deep_index, self.inside, self.deep_sums], outputs=[sv.state.drho0])  # fmt: skip

    def mark_free_band(self) -> None:
        """numerics.ib_interior_depth on moving rigid bodies: the enclosed particles that the interior forcing
        leaves to the surface forcing, from the current level set and points (kernels/ib.py, ib_band_kernels; the
        rule of set_index_lists for fixed bodies)."""
        sv = self.solver
        reach_spread, mark = self.band_k
        self.reach.zero_()
        sv.launch(reach_spread, dim=self.points.count, inputs=[sv.lattice_args(), self.xb, self.dvb],
                  outputs=[self.reach])  # fmt: skip
        sv.launch(mark, dim=sv.state.count,
                  inputs=[self.inside, self.phi, self.reach, self.dtype(self.interior_depth), self.dtype(BAND_REACH)],
                  outputs=[self.free_band])  # fmt: skip

    def set_index_lists(self, listed: bool) -> None:
        """Fixed bodies (``listed``): ib_interior and ghost_density launch over the particles they can touch, not
        over the lattice. Their level set is made once (the lattice does not move), so the lists are made with it:
        the enclosed particles (inside >= 0, ascending, so the CPU's atomic sums keep their order) and the ghost
        band (-band < phi < 0, with a margin: the kernels test their condition again), in one int32 array of
        (enclosed + band) entries, ``index_store``. Otherwise (moving bodies, or ``listed`` False) full launches.
        reset_levelset makes them the first time it makes a fixed body's level set (unless ``index_lists`` is
        False)."""
        self.index_store = None
        self.interior_index = self.ghost_index = self.no_index
        inside = self.inside.numpy() if listed else None
        if self.ghost_velocities is not None:
            self.ghost_velocities.set_enclosed_list(inside)
        if not listed:
            return
        phi = self.phi.numpy().astype(np.float64)
        band = float(QUARTIC_SUPPORT * self.scene.eps)
        enclosed = inside >= 0
        if self.interior_depth > 0.0:  # numerics.ib_interior_depth: the band within it is the surface forcing's,
            enclosed &= (phi < -self.interior_depth) | (self.surface_reach() < BAND_REACH)  # where it reaches
        interior = np.flatnonzero(enclosed) if self.interior_forcing else np.zeros(0, dtype=np.int64)
        ghosts = np.flatnonzero((phi < 0.0) & (phi > -1.01 * band)) if self.ghost else np.zeros(0, dtype=np.int64)
        if self.deep_sums is not None:  # numerics.ib_interior_depth: the enclosed particles beyond the ghost band
            deep = np.flatnonzero((inside >= 0) & (phi <= -band))
            self.deep_index = wp.array(deep.astype(np.int32), dtype=int, device=self.device) if deep.size else None
        store = np.concatenate([interior, ghosts]).astype(np.int32)
        self.index_store = wp.array(store, dtype=int, device=self.device)
        n = interior.size
        if n > 0:
            self.interior_index = self.index_store[:n]
        if ghosts.size > 0:
            self.ghost_index = self.index_store[n:]

    def surface_reach(self) -> np.ndarray:
        """Per particle, the surface forcing's spread per unit slip, sum_b W_bp dV_b / h^d (host; particles on their
        nodes): about 1 at a flat surface's points, 0 beyond the delta's support, and near 0 or negative (M4''s
        lobes) about 1 h beyond the points, where a particle that the interior forcing leaves alone is free."""
        h = self.solver.state.lattice.h
        idx, w = _spread_weights(self.xb.numpy().astype(np.float64), h, self.solver.state.lattice.cells,
                                 IB_DELTA_NUMPY[self.delta])  # fmt: skip
        weights = w * self.dvb.numpy().astype(np.float64)[:, None] / h**self.dim
        return np.bincount(idx.ravel(), weights=weights.ravel(), minlength=self.solver.state.count)

    def carried_arrays(self) -> dict:
        """Device arrays that carry state from one step to the next, by name: the step's force (``force_acc``)
        and, for moving bodies, the motion's (``motion.*``; the swimmer's ``swimmer.*``)."""
        arrays = {"force_acc": self.force_acc, **carried({self.motion_name: self.motion})}
        if self.free_band is not None:  # marked after the last level set
            arrays["free_band"] = self.free_band
        return arrays

    # --- diagnostics ----------------------------------------------------------------------------------------
    def forces(self, time: float | None = None) -> np.ndarray:
        """Force of the fluid on each body over the last step [mass length/time^2 (per unit depth in 2D)]; with the
        ghost coupling the surface integral of the fluid's stress now (kernels/ghost.py, ghost_traction), or with
        numerics.ghost_force = "control-volume" the momentum balance of a shell around each body
        (``control_volume_balance``; ``time``: the state's, for the rate of the shell's momentum)."""
        if self.ghost_velocities is not None:
            if self.cv_shells is not None:
                return self.control_volume_balance(time)
            self.ghost_velocities.surface_sums()
            return host_copy(self.ghost_velocities.sums)[:, 0, : self.dim].copy()
        self.forces_buf.zero_()
        wp.launch(self.force_kernel, dim=self.points.count, inputs=[self.body_id, self.force_acc],
                  outputs=[self.forces_buf], device=self.device)  # fmt: skip
        forces = host_copy(self.forces_buf)
        if self.interior_forcing:
            forces = forces + host_copy(self.interior_force).astype(np.float64)
            if self.motion is not None:  # plus the rate of change of the momentum enclosed by a moving body
                forces = forces + host_copy(self.motion.interior_dp).astype(np.float64)
        if self.halo is not None:  # each rank summed its own boundary points and enclosed particles
            forces = self.halo.allreduce(forces)
        return forces

    def body_forces(self) -> np.ndarray:
        """The coupling's own force on each body (``forces``)."""
        return self.forces()

    def surface_tractions(self) -> tuple[np.ndarray, np.ndarray]:
        """Traction of the fluid at the boundary points and their surface elements (the ghost coupling's own, on the
        device; otherwise the host fit of warp_rsph/ghost.py)."""
        if self.ghost_velocities is not None:
            self.ghost_velocities.surface_sums()
            return host_copy(self.ghost_velocities.traction).astype(np.float64), self.points.area.copy()
        return surface_tractions(self)

    def wall_vorticity(self) -> np.ndarray:
        """The vorticity at every boundary point from a cubic fit of the fluid's velocity with the wall value
        exact (host, warp_rsph/ghost.py ``wall_vorticity``; either coupling): 2D omega_z, 3D |omega|."""
        return wall_vorticity(self)

    def surface_torques(self) -> np.ndarray:
        """Torque of the fluid on each body about its centre from the surface traction: (bodies,) about z in 2D,
        (bodies, 3) in 3D (the ghost coupling's own, on the device; otherwise the host fit of warp_rsph/ghost.py)."""
        if self.ghost_velocities is not None:
            self.ghost_velocities.surface_sums()
            t = host_copy(self.ghost_velocities.sums)[:, 1, :]
            return t[:, 2].copy() if self.dim == 2 else t.copy()
        return surface_forces_torques(self)[1]

    def control_volume_balance(self, time: float | None = None) -> np.ndarray:
        """numerics.ghost_force = "control-volume": the force on each body from the momentum balance of its shell
        (numerics.ghost_force_shell; warp_rsph/ghost.py, control_volume_forces), less the rate of the shell's
        momentum: the derivative at ``time`` of the interpolant through this call's momentum and the last two
        calls' (the first call: none; the second: their difference). Without ``time`` the steady part only."""
        force, _, momentum = control_volume_forces(self, self.cv_shells)
        if time is None:
            return force
        samples = [s for s in self.cv_samples if s[0] < time]  # a restart or a repeated call: from here
        samples = (samples + [(time, momentum)])[-3:]
        self.cv_samples = samples
        t = [s[0] for s in samples]
        p = [s[1] for s in samples]
        if len(samples) == 2:
            force = force - (p[1] - p[0]) / (t[1] - t[0])
        elif len(samples) == 3:  # d/dt at t2 of the quadratic through the three samples
            rate = (p[2] * (2.0 * t[2] - t[0] - t[1]) / ((t[2] - t[0]) * (t[2] - t[1]))
                    - p[1] * (t[2] - t[0]) / ((t[1] - t[0]) * (t[2] - t[1]))
                    + p[0] * (t[2] - t[1]) / ((t[1] - t[0]) * (t[2] - t[0])))  # fmt: skip
            force = force - rate
        return force

    def carried_host(self, time: float | None = None) -> dict[str, np.ndarray]:
        """Host arrays that the next diagnostics record reads, by name: with numerics.ghost_force = "control-volume"
        the samples of the shells' momentum that the rate term differentiates (``time`` (n,), ``momentum``
        (n, shells, dim): the last records, up to three, those at or before ``time`` if given) and the shells they
        belong to (``shells``: rows (body, a, b)); none otherwise. A checkpoint holds them (/control_volume), so
        that a continued run's first records take the same rate as the uninterrupted run's."""
        if self.cv_shells is None:
            return {}
        k = len(self.cv_shells)
        samples = [s for s in self.cv_samples if time is None or s[0] <= time]
        return {"time": np.array([s[0] for s in samples], dtype=np.float64),
                "momentum": np.array([s[1] for s in samples], dtype=np.float64).reshape(-1, k, self.dim),
                "shells": np.asarray(self.cv_shells, dtype=np.float64)}  # fmt: skip

    def restore_host(self, arrays: dict[str, np.ndarray]) -> bool:
        """Put back what ``carried_host`` gave (a checkpoint's); returns whether it was used. Samples of other
        shells (a branch that changed numerics.ghost_force_shell), or none (a checkpoint of a run without the
        control volume, or written before it kept them), leave no samples: the rate then starts again from the
        next records, as at the start of a run."""
        if self.cv_shells is None:
            return False
        mine = self.carried_host()
        usable = (set(arrays) == set(mine) and np.array_equal(arrays["shells"], mine["shells"])
                  and arrays["momentum"].shape[1:] == mine["momentum"].shape[1:]
                  and arrays["momentum"].shape[0] == arrays["time"].shape[0])  # fmt: skip
        self.cv_samples = ([(float(t), np.array(m, dtype=np.float64)) for t, m in
                            zip(arrays["time"], arrays["momentum"], strict=True)] if usable else [])  # fmt: skip
        return usable

    def control_volume_forces(self, shells) -> np.ndarray:
        """Force of the fluid on bodies from the momentum balance of smooth control volumes around them, steady
        flows, 2D (warp_rsph/ghost.py, control_volume_forces; ``shells``: rows (body, a, b)): (len(shells), dim)."""
        return control_volume_forces(self, shells)[0]

    def control_volume_torques(self, shells) -> np.ndarray:
        """Torque about the centre of the fluid on bodies, as ``control_volume_forces``: (len(shells),)."""
        return control_volume_forces(self, shells)[1]

    def interpolate_velocity(self) -> np.ndarray:
        """Velocity of the fluid at the boundary points now (the IB's delta, volume-weighted), host (count, dim)."""
        x = self.points.x - np.asarray(self.solver.state.lattice.origin[: self.dim])
        if self.motion is not None:
            x = self.xb.numpy().astype(np.float64)  # the points' current (lattice-relative) positions
        return interpolate_at(self.solver.state, x, delta=self.delta)


def interpolate_at(state, x: np.ndarray, values: np.ndarray | None = None, *, delta: str = "m4p") -> np.ndarray:
    """Host interpolation, volume-weighted as the IB's, of particle ``values`` (default: the velocity) at
    lattice-relative points x (tests, diagnostics), with the IB's delta function ``delta`` ("m4p" or "peskin4").
    ``values`` has shape (count,) or (count, k)."""
    delta_1d = IB_DELTA_NUMPY[delta]

    lat = state.lattice
    h, dim = lat.h, lat.dim
    d = state.d.numpy().astype(np.float64)
    u = state.velocities() if values is None else np.asarray(values, dtype=np.float64)
    scalar = u.ndim == 1
    if scalar:
        u = u[:, None]
    w_vol = 1.0 + state.eps_v.numpy().astype(np.float64)
    cells = np.asarray(lat.cells)
    out = np.zeros((len(x), u.shape[1]))
    offs = np.stack(np.meshgrid(*[np.arange(-2, 3)] * dim, indexing="ij"), axis=-1).reshape(-1, dim)
    for i, xb in enumerate(x):
        base = np.floor(xb / h).astype(int)
        nodes = base + offs
        wrapped = np.mod(nodes, cells[:dim])
        idx = wrapped[:, 0] + cells[0] * (wrapped[:, 1] + (cells[1] * wrapped[:, 2] if dim == 3 else 0))
        r = xb - nodes * h - d[idx]
        w = np.prod(delta_1d(r / h), axis=1) * w_vol[idx]
        out[i] = (w[:, None] * u[idx]).sum(axis=0) / w.sum()
    return out[:, 0] if scalar else out


def host_row_sums(sim) -> np.ndarray:
    """Host reference (tests) of the row sums that numerics.ib_normalise uses, (A 1)_b = sum_p v_p W_bp g_p / V_b
    with g_p = sum_c dV_c W_cp / V_c, for particles on their nodes (a remeshed state)."""
    ib, lat = sim.solver.bodies, sim.state.lattice
    xb, dvb = ib.xb.numpy().astype(np.float64), ib.dvb.numpy().astype(np.float64)
    apply, vol = _forcing_operator(xb, lat.h, lat.cells, IB_DELTA_NUMPY[ib.delta])
    return apply(dvb / vol) / vol


def _enclosed_rate(scene: Scene) -> str | None:
    """numerics.ib_enclosed_rate where it acts ("body" or "volume"; None for the paper's "fluid" or where it does
    not act): moving rigid bodies under the direct forcing with its interior forcing."""
    n = scene.numerics
    bodies = scene.bodies
    acts = (any(b.motion != "fixed" for b in bodies) and all(b.kind != "swimmer" for b in bodies)
            and n.body_coupling != "ghost" and n.ib_interior and any(b.kind != "wall" for b in bodies))  # fmt: skip
    return n.ib_enclosed_rate if acts and n.ib_enclosed_rate != "fluid" else None


# numerics.ib_interior_depth leaves an enclosed particle to the surface forcing only where the forcing reaches it
# (ImmersedBodies.surface_reach) at least this much: about 1 h beyond the points the reach is near 0 or negative, and
# free particles there ran away (h = d/8, Re 100: 3D sphere at depth 1, reach -0.13..0.11, non-finite at t = 3.2; 2D
# cylinder, reach -0.02..0.10, at t = 10); with these forced (the free ones reached by >= 0.54 on the sphere, 0.78 on
# the cylinder) both stayed bounded (docs/method.md, "The band now holds only the particles ...")
BAND_REACH = 0.5

# above 2 every forcing pass amplifies the slip; the margin covers the points' motion after the check (the 3D
# swimmer at h = L/88: 2.45 at t = 0, 2.10 at t = 0.39 T; at L/64 1.77-1.83, and it ran)
FORCING_GAIN_LIMIT = 1.9


def _spread_weights(xb: np.ndarray, h: float, cells, delta):
    """(node index, W_bp) of the 4^d nodes around each lattice-relative point, (points, 4^d) each, on the host
    (particles on their nodes, periodic lattice)."""
    dim = xb.shape[1]
    cells = np.asarray(cells[:dim])
    offs = np.stack(np.meshgrid(*[np.arange(4)] * dim, indexing="ij"), axis=-1).reshape(-1, dim)
    nodes = (np.floor(xb / h).astype(int) - 1)[:, None, :] + offs[None]
    w = np.prod(delta((xb[:, None, :] - nodes * h) / h), axis=-1)
    wrapped = np.mod(nodes, cells)
    idx = wrapped[..., 0] + cells[0] * (wrapped[..., 1] + (cells[1] * wrapped[..., 2] if dim == 3 else 0))
    return idx, w


def _forcing_operator(xb: np.ndarray, h: float, cells, delta):
    """(v -> W W^T v h^d, V_b) on the host: W_bp the IB weights of the 4^d nodes around each lattice-relative point
    (particles on their nodes, periodic lattice) and V_b = sum_p h^d W_bp."""
    dim = xb.shape[1]
    idx, w = _spread_weights(xb, h, cells, delta)
    uniq, inv = np.unique(idx.ravel(), return_inverse=True)
    inv = inv.reshape(idx.shape)

    def apply(v):
        nodal = np.bincount(inv.ravel(), weights=(w * v[:, None]).ravel(), minlength=len(uniq))
        return (w * nodal[inv]).sum(axis=1) * h**dim

    return apply, w.sum(axis=1) * h**dim


def forcing_gain(xb: np.ndarray, dvb: np.ndarray, h: float, cells, delta, *, iterations: int = 100) -> dict:
    """lambda_max of the forcing operator A = interpolation o spreading (plain, and with the surface elements
    normalised by the row sums r_b = (A 1)_b) and the range of r_b, on the host: power iteration on the symmetric
    form q W W^T q h^d (q = sqrt(dV) / V), particles on their nodes of a periodic lattice (lattice-relative xb).
    One forcing pass multiplies the slip by (I - A): the passes converge for eigenvalues in (0, 2)."""
    apply, vol = _forcing_operator(xb, h, cells, delta)
    row = apply(dvb / vol) / vol
    out = {"r_min": float(row.min()), "r_max": float(row.max())}
    for name, dv in (("plain", dvb), ("normalised", dvb / np.maximum(row, 0.1))):
        q = np.sqrt(dv) / vol
        x = np.random.default_rng(0).normal(size=len(xb))
        lam = 0.0
        for _ in range(iterations):
            y = q * apply(q * x)
            lam = float(np.linalg.norm(y) / np.linalg.norm(x))
            x = y / np.linalg.norm(y)
        out[name] = lam
    return out
