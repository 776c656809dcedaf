"""Solver: one rSPH time step as the list of launches of the paper's algorithm.

    for each RK stage:
        [hashgrid] rebuild the neighbour grid
        eval_divergence      div u                         (dv/dt = <div u> v)
        eval_momentum_rhs    du/dt: pressure, [PSE viscosity, grad div], [body force]
        rk_stage_update      d, u, eps_v
    remesh_scatter_m4p + remesh_finalize                    (mass, momentum -> lattice, Eq. 16-17)

Effects that the scene does not enable are absent from the compiled kernels (``wp.static``), and
arrays they would need are not allocated. Every launch goes through ``Solver.launch``, which counts
launches per kernel name (``Solver.launch_counts``) so tests can prove what a scene runs.
"""

import math
from collections import Counter
from functools import partial

import numpy as np
import warp as wp

from .bodies import ImmersedBodies
from .boundaries import OpenBoundaryX
from .kernels.arguments import pass_structs
from .kernels.integrate import rk_stage_kernel
from .kernels.neighbours import PeriodicHashGrid, lattice_offsets
from .kernels.remesh import FILTER_MASK_RAMP, TILE_BOX, TILE_THREADS, remesh_kernels
from .kernels.smoothing import QUARTIC_SUPPORT
from .kernels.sph import (
    NEIGHBOUR_LANES,
    NEIGHBOUR_LANES_MAX_PARTICLES,
    NEIGHBOUR_TILE_BYTES,
    MomentumTerms,
    neighbour_tile_layout,
    sph_kernels,
)
from .rigid import fluid_counterweight
from .scene import Scene, SceneError
from .state import ParticleState, carried


def _kernel_name(kernel) -> str:
    """The kernel's Python name (Warp's key is qualified by the factory that built it)."""
    func = getattr(kernel, "func", None)
    return func.__name__ if func is not None else str(kernel)


def neighbour_tiles_chosen(option: bool | str, *, cuda: bool, dim: int, precision: str, neighbours: str,
                           partitioned: bool, wall_reflection: bool, halo: int, viscosity: bool,
                           lanes: bool = False) -> bool:  # fmt: skip
    """Whether the neighbour passes run by shared-memory tiles for ``numerics.neighbour_tiles = option``: True and
    False as given (True where the tiles do not serve is refused by the scene and by ``Solver._neighbour_tiles``);
    "auto" where they were measured faster (docs/performance.md, "Neighbour passes by shared-memory tiles"): a CUDA
    device, 3D, float32 (``precision``, Warp's name of the particle arrays' type), the lattice neighbours, one rank
    (not ``partitioned``), no viscous wall reflection (``MomentumTerms.wall_reflection``) and a tile layout within
    the shared memory for the offset table's ``halo`` (``neighbour_tile_layout``), unless ``lanes``
    (``numerics.neighbour_lanes = true``: the lane passes replace the thread passes instead); off otherwise,
    silently."""
    if option != "auto":
        return bool(option)
    return (not lanes and cuda and dim == 3 and precision == "float32" and neighbours == "lattice" and not partitioned
            and not wall_reflection and neighbour_tile_layout(halo, 4, viscosity) is not None)  # fmt: skip


def neighbour_lanes_chosen(option: bool | str, *, cuda: bool, neighbours: str, tiles: bool, count: int) -> bool:
    """Whether the neighbour passes run by warp lanes (a block of NEIGHBOUR_LANES threads per particle) for
    ``numerics.neighbour_lanes = option``: True and False as given (True with the hash grid or the tiles is refused
    by the scene); "auto": a CUDA device, the lattice neighbours, the tiles not chosen (``tiles``: what
    ``neighbour_tiles_chosen`` chose) and at most NEIGHBOUR_LANES_MAX_PARTICLES particles (``count``), where a
    thread per particle leaves the card mostly idle (docs/performance.md, "Neighbour passes by warp lanes"); a
    thread per particle otherwise, silently."""
    if option != "auto":
        return bool(option)
    return cuda and neighbours == "lattice" and not tiles and count <= NEIGHBOUR_LANES_MAX_PARTICLES


class Solver:
    """Advances a :class:`ParticleState` by one time step of rSPH for a :class:`Scene`."""

    def __init__(self, scene: Scene, state: ParticleState, halo=None, *, ib_lanes: bool | None = None,
                 ib_fused: bool = False):  # fmt: skip
        """``halo``: this rank's :class:`warp_rsph.distributed.Partition` in a run over several ranks, else None.
        ``ib_lanes``: the immersed boundary's passes over the boundary points with the stencil's nodes spread over
        threads (True; kernels/ib.py ib_interpolate_lanes, ib_spread_lanes) or one thread per point (False);
        None (default): the former on CUDA devices, the latter on the CPU. ``ib_fused``: each stage's whole forcing
        of fixed bodies in one launch (kernels/ib.py ib_stage_fused; ImmersedBodies.fused says where it applies)."""
        self.scene = scene
        self.ib_lanes = ib_lanes
        self.ib_fused = bool(ib_fused)
        self.halo = halo
        self.state = state
        self.dim, self.dtype, self.device = state.lattice.dim, state.dtype, state.device
        self.launch_counts: Counter[str] = Counter()
        self._replays = {} if wp.get_device(self.device).is_cpu else None  # Solver.launch
        self._struct_cache, self._kept_structs = {}, set()
        self._derive(scene)
        self._build_kernels(scene)
        self._allocate()
        self._build_effects(scene)

    # --- construction: derive the constants, build the kernels, allocate the work arrays, build the effects ----
    def _derive(self, scene: Scene) -> None:
        """The constants of the step from the scene: fluid, momentum terms, walls, sponge, lattice, remeshing."""
        lat, dtype, vec = self.state.lattice, self.dtype, self.state.vec
        fluid = scene.fluid
        self.rho0 = dtype(fluid.density)
        self.c0_sq = dtype(fluid.sound_speed**2)
        self.mu = dtype(fluid.density * fluid.kinematic_viscosity if scene.effects.viscosity else 0.0)
        body_force = self._body_force(scene)
        self.body_force = vec(*(body_force or [0.0] * self.dim))
        bounds = scene.boundaries
        sponge_on = bounds.x == "inflow-outflow" and bounds.sponge_length > 0.0
        reflect = scene.numerics.wall_reflection and scene.effects.viscosity
        self.terms = MomentumTerms(viscosity=scene.effects.viscosity, body_force=body_force is not None,
                                   sponge=sponge_on, wall_reflection=reflect)  # fmt: skip
        self._derive_walls([b for b in scene.bodies if b.kind == "wall"] if reflect else [])
        x_start = scene.domain.lengths[0] - bounds.sponge_length + scene.image_layers * lat.h  # lattice-relative
        self.sponge = wp.types.vector(4, dtype)(
            x_start, 1.0 / bounds.sponge_length if sponge_on else 0.0, bounds.sponge_strength, bounds.inflow_velocity
        )
        self.sponge_ramp = dtype(bounds.ramp_time)
        self.h = dtype(lat.h)
        self.inv_h = dtype(1.0 / lat.h)
        self.inv_eps = dtype(1.0 / scene.eps)
        self.box = vec(*(self.halo.global_lattice if self.halo is not None else lat).lengths)  # the periodic box
        self.n = lat.n
        self.neighbours = scene.numerics.neighbours
        self.tableau = scene.tableau
        self.ghost_remesh = scene.numerics.ghost_remesh  # the band's ghosts remesh with their ghost velocity
        self.filter_every = scene.effects.filter_every
        # the filter's mask (effects.filter_body_band): 0 within band h of a body, rising to 1 over FILTER_MASK_RAMP h
        band = scene.effects.filter_body_band
        self.filter_mask_args = [dtype((band or 0.0) * lat.h), dtype(1.0 / (FILTER_MASK_RAMP * lat.h))]
        # Eq. 17's mask (numerics.remesh_eq17_body_band): the plain finalisation within band h of a body
        eq17_band = scene.numerics.remesh_eq17_body_band
        self.eq17_mask_args = [dtype((eq17_band or 0.0) * lat.h), dtype(1.0 / (FILTER_MASK_RAMP * lat.h))]
        sums = scene.numerics.remesh_sums
        if sums == "auto":  # the faster one as measured (docs/performance.md), where the gather applies
            wide = scene.numerics.remesh.startswith("lambda42")  # Lambda_{4,2}: the scatter only
            sums = ("gather" if wp.get_device(self.device).is_cuda and self.dim == 3 and self.halo is None
                    and not scene.unsafe_reasons() and not wide else "scatter")  # fmt: skip
        self.remesh_sums = sums
        self.remesh_gather = sums == "gather"
        box = TILE_BOX[self.dim]  # the tiled scatter's blocks: boxes of particles covering the lattice
        self.tile_blocks = math.prod(-(-n // b) for n, b in zip(lat.cells[: self.dim], box, strict=False))

    def _body_force(self, scene: Scene) -> list[float] | None:
        """effects.body_force, plus the uniform force by which the fluid balances the free bodies' net weight."""
        body_force = scene.effects.body_force
        if scene.effects.gravity is not None and any(b.motion == "free" for b in scene.bodies):
            counter = fluid_counterweight(scene)
            if counter is not None:
                body_force = [f + c for f, c in zip(body_force or [0.0] * self.dim, counter, strict=True)]
        return body_force

    def _derive_walls(self, walls: list) -> None:
        """The walls the viscous stencil reflects across: (axis, 2 x position in node units, 0) and their velocity."""
        lat, vec, device = self.state.lattice, self.state.vec, self.device
        self.reflect_walls = wp.array([wp.vec3i(w.axis, round(2.0 * (w.position - lat.origin[w.axis]) / lat.h), 0)
                                       for w in walls], dtype=wp.vec3i, device=device)  # fmt: skip
        self.reflect_wall_u = wp.array([vec(*(w.velocity or [0.0] * self.dim)) for w in walls], dtype=vec,
                                       device=device)  # fmt: skip

    def _allocate(self) -> None:
        """The work arrays of the step (none that an effect the scene does not enable would need)."""
        count, dtype, vec, device = self.state.count, self.dtype, self.state.vec, self.device
        stages = self.tableau.stages
        self._empty_points = wp.empty(0, dtype=wp.types.vector(3, dtype), device=device)
        self._empty_scalar = wp.empty(0, dtype=dtype, device=device)
        self.div_u = wp.zeros(count, dtype=dtype, device=device)
        mat = wp.types.matrix((self.dim, self.dim), dtype)
        self.pair_B = wp.zeros(count if self.reuse_sums else 0, dtype=mat, device=device)
        self.rho_pert = wp.zeros(count if self.reuse_sums else 0, dtype=dtype, device=device)
        self.dudt = wp.zeros(count, dtype=vec, device=device)
        self.u0 = wp.zeros(count, dtype=vec, device=device) if stages > 1 else wp.empty(0, dtype=vec, device=device)
        if self.tableau.needs_accumulator:
            self.acc_d = wp.zeros(count, dtype=vec, device=device)
            self.acc_u = wp.zeros(count, dtype=vec, device=device)
            self.acc_e = wp.zeros(count, dtype=dtype, device=device)
        else:
            self.acc_d = self.acc_u = wp.empty(0, dtype=vec, device=device)
            self.acc_e = wp.empty(0, dtype=dtype, device=device)
        self.node_drho = wp.zeros(count, dtype=dtype, device=device)
        self.node_mom = wp.zeros(count, dtype=vec, device=device)
        self.node_dvol = wp.zeros(count if self.remesh_k.eq17 else 0, dtype=dtype, device=device)

    def _build_kernels(self, scene: Scene) -> None:
        """The neighbour search and the kernels of the step."""
        self._build_neighbours(scene)
        dim, dtype = self.dim, self.dtype
        # on the CPU the momentum pass reads the divergence pass's B and density perturbations (measured faster,
        # docs/performance.md); on CUDA it forms them again (not measured there yet: no extra memory traffic)
        self.reuse_sums = wp.get_device(self.device).is_cpu
        self.sph = sph_kernels(dim, dtype, self.neighbours, self.terms, self.reuse_sums)
        # numerics.neighbour_tiles resolved ("auto": where measured faster, docs/performance.md; not where the lanes
        # are asked for); off: nothing tiled is built
        cuda = wp.get_device(self.device).is_cuda
        self.neighbour_tiles_used = neighbour_tiles_chosen(
            scene.numerics.neighbour_tiles, cuda=cuda, dim=dim, precision=wp.types.type_repr(dtype),
            neighbours=self.neighbours, partitioned=self.halo is not None, wall_reflection=self.terms.wall_reflection,
            halo=self.offsets_margin, viscosity=self.terms.viscosity, lanes=scene.numerics.neighbour_lanes is True)
        self.sph_tiles = self._neighbour_tiles(scene) if self.neighbour_tiles_used else None
        # numerics.neighbour_lanes resolved ("auto": small runs on CUDA); off: nothing lane-related is built
        self.neighbour_lanes_used = neighbour_lanes_chosen(scene.numerics.neighbour_lanes, cuda=cuda,
                                                           neighbours=self.neighbours, tiles=self.neighbour_tiles_used,
                                                           count=self.state.count)  # fmt: skip
        self.sph_lanes = (sph_kernels(dim, dtype, self.neighbours, self.terms, self.reuse_sums, lanes=True)
                          if self.neighbour_lanes_used else None)  # fmt: skip
        stages, accumulate = self.tableau.stages, self.tableau.needs_accumulator
        self.stage_kernels = [
            rk_stage_kernel(dim, dtype, first=(s == 0), last=(s == stages - 1), accumulate=accumulate)
            for s in range(stages)
        ]
        fx = scene.effects
        self.remesh_k = remesh_kernels(dim, dtype, scene.numerics.remesh, fx.filter_momentum, fx.filter_order,
                                       fx.filter_body_band is not None,
                                       advance_clock=scene.boundaries.x == "inflow-outflow",
                                       eq17_masked=scene.numerics.remesh_eq17_body_band is not None)  # fmt: skip

    def _neighbour_tiles(self, scene: Scene):
        """numerics.neighbour_tiles: the tiled lattice passes (kernels/sph.py, eval_divergence_tiled,
        eval_momentum_rhs_tiled and their node-stencil forms for the first stage) for the offset table's halo, the
        box whose tile fits NEIGHBOUR_TILE_BYTES, and the blocks that cover the lattice (``tile_box``,
        ``tile_bytes``, ``neighbour_tile_blocks``). Where ``neighbour_tiles_chosen`` chose them: for True the scene has
        already refused 2D, the hash grid and the wall reflection, and the rest is refused here; "auto" chose them
        only where they serve."""
        if self.halo is not None:
            raise SceneError("numerics.neighbour_tiles runs on one rank (a slab's lattice and its halo rows are "
                             "not served by the tiled passes)")  # fmt: skip
        halo = self.offsets_margin
        layout = neighbour_tile_layout(halo, wp.types.type_size_in_bytes(self.dtype), self.terms.viscosity)
        if layout is None:
            raise SceneError(f"numerics.neighbour_tiles: the offset table reaches {halo} nodes (numerics.kernel_width "
                             f"* 2.5 + 2 * numerics.max_displacement = {scene.neighbour_reach:.2f} h), and even a "
                             f"4 x 4 x 4 box's tile with that halo passes {NEIGHBOUR_TILE_BYTES} bytes of shared "
                             f"memory in {wp.types.type_repr(self.dtype)}; switch it off")  # fmt: skip
        box, _, self.tile_bytes = layout
        self.tile_box = box
        self.neighbour_tile_threads = math.prod(box)
        self.neighbour_tile_blocks = math.prod(-(-n // b) for n, b in zip(self.state.lattice.cells, box, strict=True))
        return sph_kernels(self.dim, self.dtype, self.neighbours, self.terms, self.reuse_sums, tile=(box, halo))

    def _build_effects(self, scene: Scene) -> None:
        """The optional effects: nothing here exists unless the scene asks for it."""
        self.bodies = ImmersedBodies(scene, self) if scene.bodies else None
        self.open_x = OpenBoundaryX(scene, self) if scene.boundaries.x == "inflow-outflow" else None
        # the device clock (start of the step) of time-dependent effects; a one-element placeholder otherwise
        self.clock = self.open_x.clock if self.open_x is not None else wp.zeros(1, dtype=wp.float64, device=self.device)

    def _build_neighbours(self, scene: Scene) -> None:
        """The offset table (lattice search) or the hash grid: offsets within the reach (``Scene.neighbour_reach``)."""
        lat, dim, device = self.state.lattice, self.dim, self.device
        support = QUARTIC_SUPPORT * scene.numerics.kernel_width
        reach = scene.neighbour_reach
        if 2.0 * reach >= min(lat.cells):
            raise SceneError(
                f"domain.cells = {list(lat.cells)} is too small for the kernel: the neighbour reach is "
                f"{reach:.2f} h (numerics.kernel_width * 2.5 + 2 * numerics.max_displacement), so every axis "
                f"needs more than {2.0 * reach:.1f} nodes"
            )
        if self.neighbours == "lattice":
            table = lattice_offsets(dim, reach)
            self.offsets = wp.array(table, dtype=wp.vec3i, device=device)
            # the offsets' lattice-index shifts for particles at least `margin` nodes from every face
            n = list(lat.cells) + [1] * (3 - dim)
            self.offsets_margin = int(np.abs(table).max())
            self.offsets_linear = wp.array(table[:, 0] + n[0] * (table[:, 1] + n[1] * table[:, 2]), dtype=int,
                                           device=device)  # fmt: skip
            self.hash_grid = None
        else:
            self.offsets = wp.empty(0, dtype=wp.vec3i, device=device)
            self.offsets_linear, self.offsets_margin = wp.empty(0, dtype=int, device=device), 0
            self.hash_grid = PeriodicHashGrid(
                dim=dim, cells=lat.cells, h=lat.h, radius=support * lat.h, dtype=self.dtype, device=device
            )
        # the ghost density's stencil (bodies): the lattice offsets within the kernel's support
        self.lattice_offsets = self.offsets
        if scene.bodies and self.neighbours != "lattice":
            self.lattice_offsets = wp.array(lattice_offsets(dim, support + 1e-9), dtype=wp.vec3i, device=device)

    # --- plumbing ----------------------------------------------------------------------------------
    def carried_arrays(self) -> dict:
        """Arrays other than the particle state carried from step to step, by name (``state.carried``): the
        open-boundary clock and the bodies' (``open_x.*``, ``bodies.*``). The solver's own work arrays carry
        nothing: each step writes them before it reads them."""
        return carried({"open_x": self.open_x, "bodies": self.bodies})

    def launch(self, kernel, *, dim: int, inputs: list, outputs: list | None = None,
               block_dim: int | None = None) -> None:  # fmt: skip
        """Launch ``kernel``, counted in ``launch_counts``. On the CPU a launch whose arguments are the same arrays,
        the solver's own argument structs and equal values as an earlier one replays that one's packed parameters
        (``wp.Launch``): packing them costs as much as a small kernel at the default run's size. (CUDA steps
        are replayed as a graph.) ``block_dim``: a tiled launch (``wp.launch_tiled``: ``dim`` blocks of that many
        threads; on the CPU one thread each unless ``warp.config.enable_cpu_blocks``)."""
        self.launch_counts[_kernel_name(kernel)] += 1
        outputs = outputs or []
        launch = wp.launch if block_dim is None else partial(wp.launch_tiled, block_dim=block_dim)
        key = self._replay_key(kernel, dim, inputs, outputs) if self._replays is not None else None
        if key is None:
            launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=self.device)
            return
        key = (*key, block_dim, wp.config.enable_cpu_blocks if block_dim is not None else None)
        entry = self._replays.get(key)
        if entry is None:
            if len(self._replays) >= 1024:  # a bound, not expected to be reached: a step holds tens of launches
                self._replays.clear()
            cmd = launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=self.device, record_cmd=True)
            entry = self._replays[key] = (cmd, inputs, outputs)  # holding the arguments keeps their ids unique
        entry[0].launch()

    def _replay_key(self, kernel, dim: int, inputs: list, outputs: list):
        """What identifies a launch's arguments (None where one of them cannot be told apart by identity or value:
        a struct that the solver did not build and keep)."""
        key = [id(kernel), dim]
        for a in (*inputs, *outputs):
            if isinstance(a, wp.array):
                key.append(id(a))
            elif isinstance(a, (bool, int, float)):
                key.append((type(a), a))
            elif wp.types.type_is_scalar(type(a)):
                key.append((type(a), a.value))
            elif wp.types.type_is_vector(type(a)):
                key.append((type(a), tuple(a)))
            elif wp.types.type_is_matrix(type(a)):
                key.append((type(a), tuple(float(x) for row in a for x in row)))
            elif id(a) in self._kept_structs:
                key.append(id(a))
            else:
                return None
        return tuple(key)

    def _kept(self, name: str, build):
        """The argument struct ``name``, built once by ``build()`` and kept (its arrays are the solver's and the
        state's, which are never replaced)."""
        st = self._struct_cache.get(name)
        if st is None:
            st = self._struct_cache[name] = build()
            self._kept_structs.add(id(st))
        return st

    def allocated_bytes(self) -> int:
        """Bytes held by the solver's work arrays (not counting the particle state)."""
        arrays = [self.div_u, self.dudt, self.u0, self.acc_d, self.acc_u, self.acc_e, self.node_drho,
                  self.node_mom, self.node_dvol, self.offsets, self.pair_B, self.rho_pert]  # fmt: skip
        return sum(a.capacity for a in arrays if a is not None)

    # --- the argument structs of the particle passes (kernels/arguments.py) -----------------------------------
    def lattice_args(self):
        """The lattice and its neighbour search (fixed for the solver's life: built once)."""

        def build():
            lat = pass_structs(self.dim, self.dtype).Lattice()
            lat.n, lat.h, lat.inv_h, lat.inv_eps, lat.box = self.n, self.h, self.inv_h, self.inv_eps, self.box
            lat.offsets = self.offsets
            lat.linear, lat.linear_margin = self.offsets_linear, self.offsets_margin
            lat.grid = wp.uint64(0) if self.hash_grid is None else self.hash_grid.id
            lat.points = self._empty_points if self.hash_grid is None else self.hash_grid.points
            return lat

        return self._kept("lattice", build)

    def particle_args(self, u=None):
        """The particle state's arrays (with ``u`` in place of the state's velocity where given)."""
        s = self.state
        u = s.u if u is None else u

        def build():
            parts = pass_structs(self.dim, self.dtype).Particles()
            parts.d, parts.u, parts.drho0, parts.eps_v = s.d, u, s.drho0, s.eps_v
            return parts

        return self._kept(("particles", id(u)), build)

    def work_args(self):
        """The stage's work arrays."""

        def build():
            work = pass_structs(self.dim, self.dtype).StageWork()
            work.div_u, work.dudt, work.u0 = self.div_u, self.dudt, self.u0
            work.acc_d, work.acc_u, work.acc_e = self.acc_d, self.acc_u, self.acc_e
            work.B, work.rho_pert, work.rho0 = self.pair_B, self.rho_pert, self.rho0
            return work

        return self._kept("work", build)

    def momentum_args(self):
        """What eval_momentum_rhs reads beside the particles (kernels/sph.py, Momentum)."""

        def build():
            mom = pass_structs(self.dim, self.dtype).Momentum()
            mom.div_u, mom.dudt, mom.rho0, mom.c0_sq, mom.mu = self.div_u, self.dudt, self.rho0, self.c0_sq, self.mu
            mom.body_force, mom.sponge, mom.sponge_ramp, mom.clock = self.body_force, self.sponge, self.sponge_ramp, \
                self.clock  # fmt: skip
            mom.walls, mom.wall_u = self.reflect_walls, self.reflect_wall_u
            mom.B, mom.rho_pert = self.pair_B, self.rho_pert
            return mom

        return self._kept("momentum", build)

    # --- the algorithm -------------------------------------------------------------------------------
    def build_neighbours(self) -> None:
        """HashGrid path only: the lattice path needs no build (the offset table is fixed)."""
        if self.hash_grid is not None:
            self.launch_counts["hash_grid_build"] += 1
            self.hash_grid.build(self.state.d, self.box)

    def operator_velocity(self):
        """The velocity the SPH operators read: the particles' own, or with the ghost coupling a copy with the ghost
        velocities of the body band filled in (filled by ``fill_ghosts``)."""
        gv = self.bodies.ghost_velocities if self.bodies is not None else None
        return self.state.u if gv is None else gv.u_ops

    def eval_divergence(self, *, on_nodes: bool = False) -> None:
        """div u of the stage; ``on_nodes``: with the node stencil (every particle on its node, ``node_stencil``)."""
        args = [self.lattice_args(), self.particle_args(u=self.operator_velocity()), self.work_args()]
        self._neighbour_pass("eval_divergence", args, on_nodes)

    def eval_momentum_rhs(self, *, on_nodes: bool = False) -> None:
        """du/dt of the stage; ``on_nodes`` as for eval_divergence."""
        args = [self.lattice_args(), self.particle_args(u=self.operator_velocity()), self.momentum_args()]
        self._neighbour_pass("eval_momentum_rhs", args, on_nodes)

    def _neighbour_pass(self, name: str, args: list, on_nodes: bool) -> None:
        """Launch the pass ``name`` (its ``_on_nodes`` form with the node stencil), by shared-memory tiles with
        numerics.neighbour_tiles (``_tiled``: a block per box of particles), by warp lanes with
        numerics.neighbour_lanes (``_lanes``: a block of NEIGHBOUR_LANES threads per particle), else a thread per
        particle."""
        if on_nodes:
            name, args = name + "_on_nodes", [*args, self.node_stencil()]
        if self.sph_tiles is not None:
            self.launch(getattr(self.sph_tiles, name + "_tiled"), dim=self.neighbour_tile_blocks,
                        block_dim=self.neighbour_tile_threads, inputs=args)  # fmt: skip
        elif self.sph_lanes is not None:
            self.launch(getattr(self.sph_lanes, name + "_lanes"), dim=self.state.count, block_dim=NEIGHBOUR_LANES,
                        inputs=args)  # fmt: skip
        else:
            self.launch(getattr(self.sph, name), dim=self.state.count, inputs=args)

    def stage_on_nodes(self, stage: int) -> bool:
        """Whether the stage may use the node stencil: the first stage on the lattice path, the particles on their
        nodes (``state.on_nodes``: after remeshing, or a fresh state)."""
        return stage == 0 and self.hash_grid is None and self.state.on_nodes

    def node_stencil(self):
        """The first stage's pair weights (kernels/sph.py, NodeStencil), made once on the device by
        node_stencil_table (a host read at the first call: Simulation runs a step before it captures one)."""
        if getattr(self, "_node_stencil", None) is None:
            dim, dtype, device = self.dim, self.dtype, self.device
            vec, mat = self.state.vec, wp.types.matrix((dim, dim), dtype)
            k = self.offsets.shape[0]
            g, eta = wp.zeros(k, dtype=vec, device=device), wp.zeros(k, dtype=dtype, device=device)
            within = wp.zeros(k, dtype=int, device=device)
            b_inv, b_inv_t = wp.zeros(1, dtype=mat, device=device), wp.zeros(1, dtype=mat, device=device)
            lap_scale = wp.zeros(1, dtype=dtype, device=device)
            # set-up, not a step's launch: not counted in launch_counts
            wp.launch(self.sph.node_stencil_table, dim=1, device=device,
                      inputs=[self.lattice_args(), wp.zeros(1, dtype=vec, device=device), g, eta, within, b_inv,
                              b_inv_t, lap_scale])  # fmt: skip
            keep = np.flatnonzero(within.numpy())
            st = pass_structs(dim, dtype).NodeStencil()
            st.offsets = wp.array(self.offsets.numpy()[keep], dtype=wp.vec3i, device=device)
            linear = self.offsets_linear.numpy()
            st.linear = wp.array(linear[keep] if linear.size else linear, dtype=int, device=device)
            st.g = wp.array(g.numpy()[keep], dtype=vec, device=device)
            st.eta = wp.array(eta.numpy()[keep], dtype=dtype, device=device)
            st.b_inv, st.b_inv_t = mat(*b_inv.numpy()[0].reshape(-1)), mat(*b_inv_t.numpy()[0].reshape(-1))
            st.lap_scale = dtype(lap_scale.numpy()[0])
            self._node_stencil = st
            self._kept_structs.add(id(st))
        return self._node_stencil

    def rk_stage_update(self, stage: int, dt: float) -> None:
        s = self.state
        tab = self.tableau
        a_next = tab.a[stage] if stage < tab.stages - 1 else 0.0
        self.launch(self.stage_kernels[stage], dim=s.count,
                    inputs=[self.dtype(a_next * dt), self.dtype(dt), self.dtype(tab.b[stage]), self.particle_args(),
                            self.work_args()])  # fmt: skip

    def remesh(self, *, filtered: bool = False, clock_dt: float = 0.0) -> None:
        """Remesh onto the lattice (filtered if asked); the device clock advances by ``clock_dt`` (time-dependent
        effects only: the scatter does it)."""
        k, count = self.remesh_k, self.state.count
        lat, parts, nodes = self.lattice_args(), self.particle_args(), self.node_args()
        inputs = [lat, self.rho0, parts, nodes, self.clock, wp.float64(clock_dt)]
        if self.remesh_sums == "tiled":
            self.launch(k.remesh_scatter_m4p_tiled, dim=self.tile_blocks, inputs=inputs, block_dim=TILE_THREADS)
        else:
            self.launch(k.remesh_gather_m4p if self.remesh_gather else k.remesh_scatter_m4p, dim=count, inputs=inputs)
        if filtered:
            mask = self._body_mask("filter_mask", k.filter_masked, self.filter_mask_args)
            self.launch(k.remesh_finalize_filtered, dim=count, inputs=[lat, self.rho0, nodes, mask, parts])
        else:
            mask = self._body_mask("eq17_mask", k.eq17_masked, self.eq17_mask_args)
            self.launch(k.remesh_finalize, dim=count, inputs=[self.rho0, nodes, mask, parts])
        self.state.on_nodes = True
        if filtered and not self.remesh_gather:  # the filtered finalisation cannot clear as it goes; a gather
            # overwrites the node sums, so it needs no clearing
            self.launch(k.remesh_clear, dim=count, inputs=[nodes])

    def node_args(self):
        """The remeshing's node sums (kernels/remesh.py, NodeSums)."""

        def build():
            nodes = pass_structs(self.dim, self.dtype).NodeSums()
            nodes.drho, nodes.mom, nodes.dvol = self.node_drho, self.node_mom, self.node_dvol
            return nodes

        return self._kept("nodes", build)

    def _body_mask(self, name: str, masked: bool, args):
        """A masked finalisation's mask (kernels/remesh.py, FilterMask; the filter's of effects.filter_body_band,
        Eq. 17's of numerics.remesh_eq17_body_band), built once: the level set of the nodes (one step old: particles
        sit on the nodes after remeshing, and bodies move far less than h per step) where ``masked``, with its
        (lo, inv_width)."""

        def build():
            mask = pass_structs(self.dim, self.dtype).FilterMask()
            mask.phi = self.bodies.phi if masked else self._empty_scalar
            mask.lo, mask.inv_width = args
            return mask

        return self._kept(name, build)

    def exchange_halo(self, arrays) -> None:
        """Several ranks only: fill the halo rows of ``arrays`` from the ranks that own them."""
        self.launch_counts["halo_exchange"] += 1
        self.halo.exchange(arrays)

    def state_arrays(self) -> list:
        return list(self.state.carried_arrays().values())

    def step(self, dt: float, *, filtered: bool = False) -> None:
        """Advance the state by dt: the RK stages, then remeshing onto the lattice (filtered if asked)."""
        tab = self.tableau
        halo = self.halo
        for stage in range(tab.stages):
            if halo is not None:
                self.exchange_halo(self.state_arrays())
            self.build_neighbours()
            if self.bodies is not None and self.bodies.ghost_velocities is not None:
                self.bodies.ghost_velocities.fill()
            on_nodes = self.stage_on_nodes(stage)
            self.eval_divergence(on_nodes=on_nodes)
            if self.bodies is not None and self.bodies.ghost_velocities is not None:
                self.bodies.ghost_velocities.divergence()
            if halo is not None:
                self.exchange_halo([self.div_u])
            self.eval_momentum_rhs(on_nodes=on_nodes)
            if self.bodies is not None:
                self.bodies.apply(stage, dt)
            if self.open_x is not None:  # the stage update and the images in one launch
                self.open_x.stage_update(stage, dt)
            else:
                self.rk_stage_update(stage, dt)
        if halo is not None:  # the halo particles' scatter brings the owned nodes what the neighbours' particles owe
            self.exchange_halo(self.state_arrays())
        if self.ghost_remesh:  # the band's ghosts enter the remeshing with their ghost velocity
            self.bodies.ghost_velocities.remesh_carry(dt)
        # the clock advances to the next step's start in the scatter: the images then take clock + 0, the same
        # float64 value as (start of this step) + dt
        self.remesh(filtered=filtered, clock_dt=dt if self.open_x is not None else 0.0)
        if self.open_x is not None:
            self.open_x.apply(0.0)
        if self.bodies is not None:  # fixed bodies: the level set of prepare() holds (the lattice does not move)
            self.bodies.reset_levelset(geometry=self.bodies.motion is not None, dt=dt)
        if self.ghost_remesh:  # the enclosed nodes the ghost density does not reach: the carry scattered mass there
            self.bodies.ghost_velocities.remesh_density()

    def prepare(self, t: float = 0.0) -> None:
        """Make a freshly initialised state consistent: image layers, level set, ghost density."""
        if self.open_x is not None:
            self.open_x.set_time(t)
            self.open_x.apply(0.0)
        if self.bodies is not None:
            self.bodies.reset_levelset()

    # --- stand-alone operators (tests, post-processing) -----------------------------------------------
    def apply_operators(self, f: np.ndarray, u: np.ndarray):
        """Corrected gradient of f, divergence and PSE Laplacian of u at the current particle positions."""
        s = self.state
        np_dtype = wp.dtype_to_numpy(self.dtype)
        f_arr = wp.array(np.asarray(f, dtype=np_dtype), dtype=self.dtype, device=self.device)
        u_arr = wp.array(np.asarray(u, dtype=np_dtype), dtype=s.vec, device=self.device)
        grad_f = wp.zeros(s.count, dtype=s.vec, device=self.device)
        div_u = wp.zeros(s.count, dtype=self.dtype, device=self.device)
        lap_u = wp.zeros(s.count, dtype=s.vec, device=self.device)
        self.build_neighbours()
        ops = pass_structs(self.dim, self.dtype).Operators()
        ops.f, ops.u, ops.grad_f, ops.div_u, ops.lap_u = f_arr, u_arr, grad_f, div_u, lap_u
        self.launch(self.sph.eval_operators, dim=s.count, inputs=[self.lattice_args(), self.particle_args(), ops])
        return grad_f.numpy(), div_u.numpy(), lap_u.numpy()
