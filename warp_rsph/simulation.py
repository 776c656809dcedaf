"""Simulation: the Python API for scripts (scene -> state -> solver -> diagnostics).

    import warp_rsph
    scene = warp_rsph.load_scene("taylor-green").replace(**{"domain.cells": [32, 32]})
    sim = warp_rsph.Simulation(scene, device="cpu")
    sim.run(callback=lambda s: print(s.time, s.totals()["kinetic_energy"]))
    print(warp_rsph.taylor_green_error(sim))
"""

import math
import time as _time
import warnings
from collections.abc import Callable

import numpy as np
import warp as wp

from .bodies import reference_area
from .distributed import Partition
from .guard import MIN_CHECKS, BlowUpError, Guard, locate_blow_up
from .kernels.arguments import pass_structs
from .kernels.diagnostics import TOTALS_SIZE, totals_kernel
from .scene import Scene, SceneError, StabilityWarning, UnsafeSceneWarning
from .scripts import init_warp
from .solver import Solver
from .state import Lattice, ParticleState, host_copy

_DTYPES = {"float32": wp.float32, "float64": wp.float64}


def taylor_green_fields(scene: Scene, x: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity [length/time] and incompressible pressure / rho0 [length^2/time^2] of the Taylor-Green vortex.

    2D: u = -U cos(kx) sin(ky) F, v = U sin(kx) cos(ky) F, p/rho0 = -U^2/4 (cos 2kx + cos 2ky) F^2,
    F = exp(-2 k^2 nu t) (exact Navier-Stokes solution). 3D: the Brachet et al. initial field
    u = U sin(kx) cos(ky) cos(kz), v = -U cos(kx) sin(ky) cos(kz), w = 0,
    p/rho0 = U^2/16 (cos 2kx + cos 2ky)(cos 2kz + 2), with the viscous decay F = exp(-3 k^2 nu t) of the
    low-Reynolds-number limit. k = 2 pi / length along x.
    """
    U = scene.fluid.velocity
    k = 2.0 * math.pi / scene.domain.lengths[0]
    nu = scene.fluid.kinematic_viscosity if scene.effects.viscosity else 0.0
    kx = k * x
    if scene.domain.dim == 2:
        F = math.exp(-2.0 * k * k * nu * t)
        u = np.stack([-np.cos(kx[:, 0]) * np.sin(kx[:, 1]), np.sin(kx[:, 0]) * np.cos(kx[:, 1])], axis=-1) * U * F
        p = -0.25 * U * U * (np.cos(2 * kx[:, 0]) + np.cos(2 * kx[:, 1])) * F * F
    else:
        F = math.exp(-3.0 * k * k * nu * t)
        c, s = np.cos(kx), np.sin(kx)
        u = np.stack([s[:, 0] * c[:, 1] * c[:, 2], -c[:, 0] * s[:, 1] * c[:, 2], np.zeros(len(x))], axis=-1) * U * F
        p = U * U / 16.0 * (np.cos(2 * kx[:, 0]) + np.cos(2 * kx[:, 1])) * (np.cos(2 * kx[:, 2]) + 2.0) * F * F
    return u, p


def scene_lattice(scene: Scene) -> Lattice:
    """The lattice of a scene: its fluid nodes plus the inflow / outflow image layers along x."""
    dom = scene.domain
    g = scene.image_layers
    cells = (dom.cells[0] + 2 * g, *dom.cells[1:])
    origin = (-g * dom.h, 0.0, 0.0)
    return Lattice(dim=dom.dim, cells=cells, h=dom.h, origin=origin, image_layers=g)


def initial_state(scene: Scene, dtype, device, lattice: Lattice | None = None) -> ParticleState:
    """Particles on the lattice (default: the scene's; a rank's slab of it) with the scene's initial velocity and
    the matching density."""
    lattice = scene_lattice(scene) if lattice is None else lattice
    state = ParticleState.zeros(lattice, dtype, device)
    kind = scene.initial.kind
    if kind == "rest":  # zeros already: no host arrays (they cost minutes at a billion particles)
        return state
    x = lattice.node_positions()
    if kind == "taylor-green":
        u, p = taylor_green_fields(scene, x, 0.0)
        drho = scene.fluid.density * p / scene.fluid.sound_speed**2
    elif kind == "uniform":
        u = np.broadcast_to(np.asarray(scene.initial.velocity, dtype=np.float64), x.shape)
        drho = np.zeros(len(x))
    else:
        raise ValueError(f"unknown initial.kind {kind!r}")
    state.set(u=u, drho0=drho)
    return state


class Simulation:
    """A scene running on one device.

    Args:
        scene: the scene to run.
        device: "cpu", "cuda:0", ... (default: Warp's preferred device).
        precision: "float32" or "float64"; default from the scene, else float64 on CPU and float32 on CUDA.
        graph: capture the step as a CUDA graph (default: on for CUDA devices).
        unsafe: run a scene beyond its stability or model limits (``Scene.unsafe_reasons()``: Mach number, fixed
            dt, ...), with an :class:`UnsafeSceneWarning` for each; without it such a scene is a SceneError.
        comm: an MPI communicator (mpi4py) to run this rank's slab of the lattice (:mod:`warp_rsph.distributed`);
            ``state`` then holds the slab with its halo, and the diagnostics are totals over all ranks. Without it
            (default) the simulation is the whole lattice on one device.
        ib_lanes: the immersed boundary's passes over the boundary points (``ib_interpolate``, ``ib_spread``) with
            the stencil's nodes spread over threads (True) or one thread per point walking its stencil (False);
            both compute the same sums, to rounding. Default (None): the former on CUDA devices (a thread per point
            makes launches of a few tens of threads, each walking its stencil in series), the latter on the CPU,
            whose backend runs one thread. With the ghost coupling, the same choice for the band's fits of fixed
            bodies (``ghost_velocity_lanes``, ``ghost_divergence_lanes``: a block of lanes per enclosed particle).
            For tests and benchmarks.
        ib_fused: each RK stage's whole forcing of fixed bodies (the interior forcing, the passes over the boundary
            points, the interior forcing again) in one launch of one block (kernels/ib.py ``ib_stage_fused``) instead
            of six; where it cannot apply (moving bodies, the ghost coupling, several ranks, more than
            ``FUSED_POINTS`` points or ``FUSED_PAIRS`` (point, node) pairs) the separate launches stay. The same
            sums in another order. Default False: not yet timed on a GPU.
    """

    def __init__(self, scene: Scene, *, device: str | None = None, precision: str | None = None,
                 graph: bool | None = None, unsafe: bool = False, comm=None,
                 ib_lanes: bool | None = None, ib_fused: bool = False):  # fmt: skip
        if not isinstance(scene, Scene):
            raise TypeError(f"Simulation needs a Scene (warp_rsph.load_scene(name)), got {type(scene).__name__}")
        if wp.config.log_level == wp.LOG_INFO:  # Warp's default: its banner, CUDA notice and module loads stay quiet
            init_warp()
        else:
            wp.init()
        reasons = scene.unsafe_reasons()
        if reasons and not unsafe:
            raise SceneError(f"{reasons[0]}; pass --unsafe (Simulation(unsafe=True)) to run anyway")
        if reasons and scene.numerics.remesh_sums == "gather":
            # beyond the limits a particle may move a cell or more in a step, which the gather would lose
            raise SceneError(f"numerics.remesh_sums = 'gather' needs a scene within its limits ({reasons[0]}); "
                             "use the scatter (the default) with --unsafe")  # fmt: skip
        if comm is None or comm.Get_rank() == 0:  # several ranks: one warning, not one per rank
            for reason in reasons:
                warnings.warn(f"unsafe: {reason}", UnsafeSceneWarning, stacklevel=2)
            for reason in scene.stability_warnings():
                warnings.warn(reason, StabilityWarning, stacklevel=2)
        self.unsafe = bool(unsafe)
        self.scene = scene
        try:
            self.device = wp.get_device(device)
        except (ValueError, RuntimeError) as err:
            known = ", ".join(d.alias for d in wp.get_devices())
            raise SceneError(f"device {device!r}: {err} (this machine has: {known})") from None
        precision = precision or scene.numerics.precision or ("float64" if self.device.is_cpu else "float32")
        if precision not in _DTYPES:
            raise SceneError(f"precision must be 'float32' or 'float64', got {precision!r}")
        self.precision = precision
        self.dtype = _DTYPES[precision]
        self.dt = scene.time_step(unsafe=unsafe)
        _check_steps(scene.time.t_end, self.dt, "time.t_end / time.dt")
        if scene.time.dt is None:  # land on t_end exactly
            self.dt = scene.time.t_end / math.ceil(scene.time.t_end / self.dt * (1.0 - 1e-12))
        local_count = scene.domain.particle_count if comm is None else scene.domain.particle_count // comm.Get_size()
        _check_memory(local_count, self.dtype, self.device)
        self.partition = None
        if comm is not None:
            self.partition = Partition(scene, scene_lattice(scene), comm)
        with wp.ScopedDevice(self.device):
            local = self.partition.local if self.partition is not None else None
            self.state = initial_state(scene, self.dtype, self.device, local)
            self.solver = Solver(scene, self.state, halo=self.partition, ib_lanes=ib_lanes, ib_fused=ib_fused)
            self.solver.prepare(0.0)
            self._totals = wp.zeros(TOTALS_SIZE, dtype=wp.float64, device=self.device)
            self._totals_kernel = totals_kernel(scene.domain.dim, self.dtype)
        self.time = 0.0
        self.step_count = 0
        self.wall_time = 0.0  # [s] stepping, without the one-off compilation and graph capture (setup_time)
        self.setup_time = 0.0
        self.use_graph = self.device.is_cuda if graph is None else bool(graph)
        if self.partition is not None:  # the step holds host MPI exchanges
            self.use_graph = False
        self._graphs: dict[bool, object] = {}
        keys = list(_HISTORY_KEYS)
        if scene.bodies:
            keys += ["body_force", "drag_coefficient", "lift_coefficient"]
            if any(b.motion != "fixed" for b in scene.bodies):  # (bodies, 3) each; angle: int w dt (2D: about z)
                keys += ["body_position", "body_velocity", "body_angular_velocity", "body_angle"]
            if scene.bodies[0].kind == "swimmer":  # lab frame (the moving frame's travel added); see swimmer_numpy
                keys += list(_SWIMMER_KEYS)
        self.history: dict[str, list] = {k: [] for k in keys}
        self.record()
        self.guard = Guard(self) if scene.output.guard_every else None  # allocates its copy at the first check

    # --- stepping --------------------------------------------------------------------------------------
    def _capture(self, filtered: bool):
        with wp.ScopedCapture(device=self.device) as cap:
            self.solver.step(self.dt, filtered=filtered)
        self._graphs[filtered] = cap.graph
        return cap.graph

    def _filtered_next(self) -> bool:
        every = self.scene.effects.filter_every
        return every is not None and (self.step_count + 1) % every == 0

    def step(self, count: int = 1, *, wait: bool = True) -> None:
        """Advance by ``count`` steps of ``self.dt`` (a whole number >= 0). ``wait=False`` (CUDA): return once the
        steps are enqueued on the device's current stream, without waiting for them (``warp_rsph.concurrent``:
        several runs on streams of their own); ``wall_time`` then counts the enqueueing only."""
        if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 0:
            raise ValueError(f"step: count must be a whole number of steps >= 0, got {count!r}")
        t0 = _time.perf_counter()
        with wp.ScopedDevice(self.device):
            for _ in range(count):
                filtered = self._filtered_next()
                if self.use_graph:
                    graph = self._graphs.get(filtered)
                    if graph is None:  # one-off: compile/load the kernels and capture; not stepping time
                        s0 = _time.perf_counter()
                        self._load_modules()
                        graph = self._capture(filtered)
                        wp.synchronize_device(self.device)
                        self.setup_time += _time.perf_counter() - s0
                        t0 += _time.perf_counter() - s0
                    wp.capture_launch(graph)
                else:
                    self.solver.step(self.dt, filtered=filtered)
                self.step_count += 1
                self.time = self.step_count * self.dt
        if self.device.is_cuda and wait:
            wp.synchronize_stream(wp.get_stream(self.device))  # this run's work is all on the current stream
        self.wall_time += _time.perf_counter() - t0

    def _load_modules(self) -> None:
        """Compile every kernel of the step before a capture (no compilation may happen inside one)."""
        saved, on_nodes = self._snapshot(), self.state.on_nodes
        self.solver.step(self.dt, filtered=self._filtered_next())
        self._restore(saved)
        self.state.on_nodes = on_nodes  # the captured first stage is the one this state needs (Solver.stage_on_nodes)

    def carried_arrays(self) -> dict:
        """Every device array the next step reads, by name (the carried-state protocol, ``state.carried``):
        ``state/<name>`` the particles', ``solver/<name>`` the solver's (open boundary, bodies). A checkpoint holds
        exactly these datasets; the guard's last good state and the snapshot before a capture copy exactly these."""
        return {**{f"state/{k}": a for k, a in self.state.carried_arrays().items()},
                **{f"solver/{k}": a for k, a in self.solver.carried_arrays().items()}}  # fmt: skip

    def carried_scalars(self) -> dict:
        """The host numbers the run continues from (a checkpoint's attributes of the same names)."""
        return {"time": float(self.time), "step_count": int(self.step_count), "dt": float(self.dt),
                "wall_time": float(self.wall_time)}  # fmt: skip

    def carried_host(self) -> dict[str, np.ndarray]:
        """The host arrays the next diagnostics record reads, by dataset path: ``control_volume/<name>``, the
        bodies' samples of their shells' momentum up to now (``ImmersedBodies.carried_host``) with
        numerics.ghost_force = "control-volume"; empty for every other scene. A checkpoint holds exactly these
        besides the carried arrays."""
        bodies = self.solver.bodies
        if bodies is None:
            return {}
        return {f"control_volume/{k}": a for k, a in bodies.carried_host(self.time).items()}

    def restore_host(self, arrays: dict[str, np.ndarray]) -> None:
        """Put back the host arrays of ``carried_host`` (a checkpoint's, by dataset path; missing ones: none)."""
        if self.solver.bodies is not None:
            self.solver.bodies.restore_host({k.removeprefix("control_volume/"): a for k, a in arrays.items()
                                             if k.startswith("control_volume/")})  # fmt: skip

    def _snapshot(self):
        return [(a, wp.clone(a)) for a in self.carried_arrays().values()]

    @staticmethod
    def _restore(saved) -> None:
        for a, copy in saved:
            wp.copy(a, copy)

    def steps_to(self, t_end: float | None = None) -> int:
        """The step count at which a run to ``t_end`` (default: the scene's) ends: the first multiple of dt at or
        past it (a step within 1e-9 dt of it counts as reaching it)."""
        t_end = self.scene.time.t_end if t_end is None else t_end
        return int(math.ceil(t_end / self.dt - 1e-9))

    def run(self, t_end: float | None = None, *, callback: Callable[["Simulation"], None] | None = None,
            progress: bool = False, outputs=None) -> None:  # fmt: skip
        """Run to ``t_end`` (default: the scene's), recording diagnostics every ``output.diagnostics_every`` steps.

        ``callback(sim)`` is called after each recording. ``outputs`` (e.g. :class:`warp_rsph.outputs.Outputs`) is
        called as ``outputs(sim, final)`` whenever the step count reaches a multiple of ``diagnostics_every`` or of
        one of ``outputs.cadences``, and at the end (``final`` True); if it returns True the run stops there.

        The blow-up guard (:mod:`warp_rsph.guard`, ``output.guard_every``) checks the state at the start, at every
        multiple of ``guard_every`` (of a smaller interval in a run of fewer than 16 x ``guard_every`` steps: at
        least ``guard.MIN_CHECKS`` checks per run) and before each record and output. A failed check raises
        :class:`warp_rsph.guard.BlowUpError` (a RuntimeError) with the simulation put back to the last good state;
        with the guard off, a non-finite value in a diagnostics record raises it with the failed state left in place.
        """
        t_end = self.scene.time.t_end if t_end is None else float(t_end)
        if not math.isfinite(t_end):
            raise ValueError(f"t_end must be a finite time, got {t_end}")
        _check_steps(t_end, self.dt, "t_end / dt")
        total = max(0, self.steps_to(t_end) - self.step_count)
        every = self.scene.output.diagnostics_every
        guard = self.guard
        # a short run checks at least MIN_CHECKS times, so that the growth check sees an instability
        guard_every = None if guard is None else min(guard.every, max(1, total // MIN_CHECKS))
        cadences = (every, *((guard_every,) if guard is not None else ()),
                    *(outputs.cadences if outputs is not None else ()))  # fmt: skip
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=total, unit="step", leave=False)
        try:
            if guard is not None:
                guard.check()  # the state this run starts from (fresh, or restored from a checkpoint)
            done = 0
            while done < total:
                n = min(min(c - self.step_count % c for c in cadences), total - done)
                self.step(n)
                done += n
                if bar is not None:
                    bar.update(n)
                tot = None
                if guard is not None:  # every stop of this loop is a guard, record or output cadence
                    tot = self.totals()
                    guard.check(tot)
                if self.step_count % every == 0 or done == total:
                    self.record(tot)
                    self.raise_if_nonfinite()
                    if callback is not None:
                        callback(self)
                if outputs is not None and outputs(self, done == total):
                    break
        finally:
            if bar is not None:
                bar.close()

    def raise_if_nonfinite(self) -> None:
        """Without the guard: a BlowUpError (the failed state left in place) if the last record counted non-finite
        values. (With the guard on, its check has already put the last good state back and raised.)"""
        if self.guard is None and self.history["nonfinite"][-1] > 0:
            what, p, pos, where = locate_blow_up(self)
            raise BlowUpError(step=self.step_count, time=self.time, quantity="non-finite",
                              detail=f"non-finite {what} ({int(self.history['nonfinite'][-1])} values, {where})",
                              particle=p, position=pos, last_good_step=None, last_good_time=None)  # fmt: skip

    # --- diagnostics -----------------------------------------------------------------------------------
    def totals(self) -> dict:
        """Conserved and monitored totals of the current state (one device reduction, one host read)."""
        s = self.state
        self._totals.zero_()
        part = self.partition
        arrays = [s.d, s.u, s.drho0, s.eps_v]
        count = s.count
        if part is not None:  # the own rows of this rank, then the sum over ranks
            arrays = [a[part.owned.start : part.owned.stop] for a in arrays]
            count = part.owned.stop - part.owned.start
        parts = pass_structs(s.lattice.dim, self.dtype).Particles()
        parts.d, parts.u, parts.drho0, parts.eps_v = arrays
        wp.launch(self._totals_kernel, dim=count, inputs=[self.solver.rho0, parts], outputs=[self._totals],
                  device=self.device)  # fmt: skip
        t = host_copy(self._totals)
        if part is not None:
            t = part.allreduce_totals(t)
            count = part.global_lattice.count
        hd = s.lattice.h**s.lattice.dim
        rho0 = self.scene.fluid.density
        return {
            "mass": hd * (rho0 * count + t[0]),
            "mass_perturbation": hd * t[0],
            "momentum": hd * t[1 : 1 + s.lattice.dim],
            "kinetic_energy": hd * t[4],
            "acoustic_energy": hd * self.scene.fluid.sound_speed**2 * t[7],
            "max_speed": math.sqrt(max(t[5], 0.0)),
            "nonfinite": int(t[6]),
        }

    def record(self, totals: dict | None = None) -> None:
        """Append a row of diagnostics (``totals``: ``self.totals()`` of the current state, if already computed)."""
        tot = self.totals() if totals is None else totals
        mom = np.zeros(3)
        mom[: len(tot["momentum"])] = tot["momentum"]
        row = {"time": self.time, "step": self.step_count, "mass": tot["mass"], "momentum": mom,
               "kinetic_energy": tot["kinetic_energy"],
               "acoustic_energy": tot["acoustic_energy"], "max_speed": tot["max_speed"],
               "nonfinite": tot["nonfinite"], "wall_time": self.wall_time}  # fmt: skip
        if self.solver.bodies is not None:
            forces = self.solver.bodies.forces(self.time)
            padded = np.zeros((len(forces), 3))
            padded[:, : forces.shape[1]] = forces
            coef = self.force_coefficients(forces)
            row.update(body_force=padded, drag_coefficient=coef[:, 0], lift_coefficient=coef[:, 1])
            if self.solver.bodies.motion is not None:
                st = self.solver.bodies.motion.state_numpy()
                row.update(body_position=st["x"], body_velocity=st["u"], body_angular_velocity=st["w"],
                           body_angle=st["ang"])  # fmt: skip
            if self.solver.bodies.swimmer is not None:
                sw = self.solver.bodies.swimmer.swimmer_numpy()
                row.update({f"swimmer_{k}": sw[k] for k in _SWIMMER_KEYS_SHORT})
        for k, v in row.items():
            self.history[k].append(v)

    def force_coefficients(self, forces: np.ndarray) -> np.ndarray:
        """C = 2 F / (rho0 U^2 A) per body and axis, with A the diameter (2D) or frontal area (3D)."""
        fl = self.scene.fluid
        areas = np.array([reference_area(b, self.scene.domain.dim) for b in self.scene.bodies])
        return 2.0 * forces / (fl.density * fl.velocity**2 * areas[:, None])

    def history_arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.history.items()}

    # --- state as numpy ------------------------------------------------------------------------------
    def positions(self) -> np.ndarray:
        return self.state.positions()

    def velocities(self) -> np.ndarray:
        return self.state.velocities()

    def densities(self) -> np.ndarray:
        return self.state.densities(self.scene.fluid.density)


MAX_STEPS = 10**9  # steps of one run: far beyond any run's, short of a dt or t_end typed wrong by powers of ten
# memory per particle: about 16 numbers of the run's precision and 32 bytes more (a lower bound: the resident memory
# of a CPU process grew by 146 bytes per particle for Taylor-Green at 512^2 and 186 at 64^3, float64, after one step)
BYTES_PER_PARTICLE = (16, 32)


def _check_steps(t_end: float, dt: float, what: str) -> None:
    steps = t_end / dt if dt > 0.0 else math.inf
    if not steps <= MAX_STEPS:
        raise SceneError(f"{what} = {steps:.3g} steps, more than {MAX_STEPS:.0e}: check time.dt and time.t_end")


def free_memory(device) -> int | None:
    """Bytes the device can still allocate (the CPU: MemAvailable of /proc/meminfo), or None where unknown."""
    if device.is_cuda:
        free = getattr(device, "free_memory", None)
        return int(free) if free else None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _check_memory(count: int, dtype, device) -> None:
    """A SceneError naming domain.cells when the particles cannot fit the device's free memory (before anything is
    allocated, instead of a failed allocation midway)."""
    words, extra = BYTES_PER_PARTICLE
    need = count * (words * wp.types.type_size_in_bytes(dtype) + extra)
    free = free_memory(device)
    if free is not None and need > free:
        raise SceneError(f"domain.cells: {count:,} particles need about {need / 1e9:.3g} GB on {device.alias}, more "
                         f"than the {free / 1e9:.3g} GB free there; use a coarser lattice")  # fmt: skip


_SWIMMER_KEYS_SHORT = ("position", "velocity", "yaw", "yaw_rate", "force", "torque", "tail_tip", "frame_x", "frame_u")
_SWIMMER_KEYS = tuple(f"swimmer_{k}" for k in _SWIMMER_KEYS_SHORT)
_HISTORY_KEYS = ("time", "step", "mass", "momentum", "kinetic_energy", "acoustic_energy", "max_speed", "nonfinite",
                 "wall_time")  # fmt: skip


def taylor_green_error(sim: Simulation, *, start: tuple[Scene, float] | None = None) -> float:
    """Relative L1 error of the velocity magnitude against the exact Taylor-Green solution at sim.time.

    ``start`` = (scene, t0): the run is a branch that started at t0 from the state of a run of ``scene`` (another
    viscosity, say): the exact solution is that run's field at t0, decaying from then on with this scene's
    viscosity."""
    if sim.scene.initial.kind != "taylor-green":
        raise ValueError("taylor_green_error needs a scene with initial.kind = 'taylor-green'")
    x = sim.state.lattice.node_positions()
    if start is None:
        u_exact, _ = taylor_green_fields(sim.scene, x, sim.time)
    else:
        scene0, t0 = start
        u0, _ = taylor_green_fields(scene0, x, t0)
        u1, _ = taylor_green_fields(sim.scene, x, sim.time - t0)  # this scene's decay over the branch's time
        u_now, _ = taylor_green_fields(sim.scene, x, 0.0)
        scale = np.linalg.norm(u1) / np.linalg.norm(u_now) if np.linalg.norm(u_now) > 0.0 else 0.0
        u_exact = u0 * scale
    speed = np.linalg.norm(sim.velocities(), axis=1)
    speed_exact = np.linalg.norm(u_exact, axis=1)
    return float(np.abs(speed - speed_exact).sum() / speed_exact.sum())
