"""Domain decomposition over several MPI ranks (mpi4py): slabs of the lattice, halo exchange, reductions.

    mpiexec -n 2 warp-rsph run taylor-green --set domain.cells=[64,64]      # or: warp-rsph run --ranks 2 ...

The lattice is cut into slabs along its **slowest axis** (y in 2D, z in 3D). Particles live in lattice order with
x fastest, so a slab is one contiguous range of the particle arrays: a halo is a contiguous block (one memory copy,
later one CUDA-aware MPI message), the gather for the outputs is a concatenation in rank order, and the inflow /
outflow image layers along x stay whole on every rank (``kernels/boundaries.py`` is unchanged).

Every rank holds a local lattice of ``own + 2 G`` rows: ``G`` halo rows below its own rows and ``G`` above, copied
from the neighbouring ranks (periodic: rank 0's lower halo comes from the last rank). The local lattice is an
ordinary :class:`~warp_rsph.state.Lattice` whose origin is shifted by the slab's first row, so every kernel runs
unchanged on the whole local array; the values it computes for owned particles are those of one rank because no
owned particle reads across the local periodic wrap:

* the SPH passes read neighbours up to the reach ``2.5 kernel_width + 2 max_displacement`` (``G >= ceil(reach)``);
* M4' remeshing: a node receives from particles within 2 + max_displacement rows, so with the halo particles brought
  up to date before the scatter, every owned node collects exactly the contributions it gets on one rank (the halo
  particles' scatter stands in for the reverse exchange; ``G >= 3``, and 2 more for the filter's 5-point stencil);
* the immersed boundary's 5^d stencil around a boundary point reaches 2 rows beyond the row of the point.

The exchanges of a step (``Solver.step``): before each RK stage the state (d, u, drho0, eps_v); after the divergence
pass ``div u`` (the momentum pass differentiates it); before remeshing the state. With bodies: each boundary point is
owned by the rank whose rows hold it and is interpolated from that rank's owned and halo particles; its spreading
into halo rows is sent back and added to the owner (:meth:`Partition.reverse_add`), then ``du/dt`` is exchanged
forward. Particles inside a body are forced only by their owner (the level set's ``inside`` is cleared on halo rows),
and forces are summed over ranks with ``allreduce``. Diagnostics totals sum the owned particles, then ``allreduce``.
Moving bodies (prescribed, free; ``rigid.BodyMotion``): every rank holds the body state and all the points; each
placement re-decides the owner of every point (the others get dV_b = 0 there), and a free body's stage force is summed
over the ranks in rank order (:meth:`Partition.sum_in_rank_order`) so that every rank integrates the same state.
Walls and the swimmer stay on one rank (:func:`check_scene`).

On one rank none of this exists: the solver has ``halo = None``, no exchange is counted or called, nothing is
allocated. The step of a partitioned run contains host MPI calls, so it is not graph-captured on CUDA.

The exchange is host staging (``wp.array.numpy()`` of a contiguous slice, ``Sendrecv``, ``assign``), kept in
:meth:`Partition.exchange` / :meth:`Partition.reverse_add` so it can be swapped for device buffers or CUDA-aware MPI.
"""

import math
import os
from pathlib import Path

import numpy as np
import warp as wp

from .scene import Scene, SceneError
from .state import Lattice

_SIZE_VARS = ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE", "MV2_COMM_WORLD_SIZE", "PMIX_SIZE")


def launched_size() -> int:
    """Number of ranks this process was started with by mpiexec / mpirun (1 when not under MPI), from the
    environment, so that a plain run never imports mpi4py."""
    for name in _SIZE_VARS:
        value = os.environ.get(name)
        if value and value.isdigit():
            return int(value)
    return 1


def launched_rank() -> int:
    """This process's rank under mpiexec / mpirun (0 when not under MPI), from the environment."""
    for name in ("PMI_RANK", "OMPI_COMM_WORLD_RANK", "MV2_COMM_WORLD_RANK", "PMIX_RANK"):
        value = os.environ.get(name)
        if value and value.isdigit():
            return int(value)
    return 0


def world():
    """mpi4py's COMM_WORLD (imported only here)."""
    from mpi4py import MPI

    return MPI.COMM_WORLD


def mpiexec_path() -> str:
    """The mpiexec of this Python environment (the ``mpich`` wheel puts it beside python), else the one on PATH."""
    import shutil
    import sys

    here = Path(sys.executable).parent / "mpiexec"
    if here.exists():
        return str(here)
    found = shutil.which("mpiexec") or shutil.which("mpirun")
    if found is None:
        raise SceneError("--ranks needs mpiexec: pip install mpi4py mpich (or the project's [mpi] extra)")
    return found


def rank_device(device: str | None, rank: int) -> str | None:
    """One GPU per rank: ``cuda`` (no index) maps rank r to ``cuda:{r % gpu_count}``; anything else is kept."""
    if device == "cuda":
        wp.init()
        count = wp.get_cuda_device_count()
        return f"cuda:{rank % max(count, 1)}"
    return device


def halo_width(scene: Scene) -> int:
    """Halo rows G a slab needs (see the module doc): the neighbour reach, the remeshing and filter stencils."""
    remesh = math.ceil(2.0 + scene.numerics.max_displacement) + (2 if scene.effects.filter_every else 0)
    return max(math.ceil(scene.neighbour_reach), remesh, 3)


def check_scene(scene: Scene) -> None:
    """What a partitioned run does not support yet, as SceneErrors before anything is allocated."""
    if scene.numerics.neighbours != "lattice":
        raise SceneError("numerics.neighbours = 'hashgrid' runs on one rank only; use 'lattice' with several ranks")
    if any(b.kind == "wall" and b.motion != "fixed" for b in scene.bodies):
        raise SceneError("bodies: moving walls run on one rank only (several ranks: fixed walls; cylinders and "
                         "spheres, fixed, prescribed or free)")  # fmt: skip
    if scene.numerics.remesh.startswith("lambda42"):
        raise SceneError(f"numerics.remesh = {scene.numerics.remesh!r} runs on one rank only (its stencil reaches 3 "
                         f"cells; the halo rows and their exchanges are sized for the 2 cells of M4')")  # fmt: skip
    if scene.numerics.wall_reflection:
        raise SceneError("numerics.wall_reflection runs on one rank only (the mirror node may lie beyond the halo)")
    if scene.numerics.neighbour_tiles is True:  # "auto" takes the plain passes on several ranks
        raise SceneError("numerics.neighbour_tiles runs on one rank only (a slab's lattice and its halo rows are not "
                         "served by the tiled passes)")  # fmt: skip
    if any(b.kind == "swimmer" for b in scene.bodies):
        raise SceneError("bodies: a swimmer runs on one rank only (several ranks: cylinders and spheres, fixed, "
                         "prescribed or free)")  # fmt: skip


class Partition:
    """One rank's slab of the global lattice and the halo exchanges with its two neighbours.

    global_lattice  the lattice of a one-rank run (image layers included)
    axis            the decomposed axis (the slowest: dim - 1)
    start, stop     this rank's own rows [start, stop) of the global lattice along ``axis``
    halo            G, halo rows on each side
    local           the local lattice: own + 2 G rows, origin shifted to global row start - G
    owned           slice of the local particle arrays holding the own rows
    """

    def __init__(self, scene: Scene, global_lattice: Lattice, comm):
        check_scene(scene)
        self.comm = comm
        self.rank, self.size = comm.Get_rank(), comm.Get_size()
        self.scene = scene
        self.global_lattice = g = global_lattice
        self.axis = axis = g.dim - 1
        rows = g.cells[axis]
        self.halo = G = halo_width(scene)
        if rows // self.size < G:
            raise SceneError(f"domain.cells[{axis}] = {rows} is too small for {self.size} ranks: every rank needs at "
                             f"least {G} rows (the halo width), so at most {rows // G} ranks")  # fmt: skip
        bounds = [rows * r // self.size for r in range(self.size + 1)]
        self.bounds = bounds
        self.start, self.stop = bounds[self.rank], bounds[self.rank + 1]
        self.own = self.stop - self.start
        self.row = math.prod(g.cells[:axis])  # particles per row (a plane in 3D)
        cells = list(g.cells)
        cells[axis] = self.own + 2 * G
        origin = list(g.origin)
        origin[axis] = origin[axis] + (self.start - G) * g.h
        self.local = Lattice(dim=g.dim, cells=tuple(cells), h=g.h, origin=tuple(origin), image_layers=g.image_layers)
        self.owned = slice(G * self.row, (G + self.own) * self.row)
        self.shift = [0.0] * 3  # local lattice-relative = global lattice-relative - shift (moving bodies)
        self.shift[axis] = (self.start - G) * g.h
        self.lower, self.upper = (self.rank - 1) % self.size, (self.rank + 1) % self.size
        r, n = self.row, self.own
        # local particle ranges: what is sent forward (own rows next to a face) and the halo it fills
        self._own_low, self._own_high = slice(G * r, 2 * G * r), slice(n * r, (n + G) * r)
        self._halo_low, self._halo_high = slice(0, G * r), slice((n + G) * r, (n + 2 * G) * r)
        self.exchanges = 0

    # --- halo exchange ------------------------------------------------------------------------------------------
    @staticmethod
    def _pack(arrays, sl: slice) -> np.ndarray:
        parts = [np.ascontiguousarray(a[sl.start : sl.stop].numpy()).reshape(-1).view(np.uint8) for a in arrays]
        return np.concatenate(parts) if len(parts) > 1 else parts[0]

    @staticmethod
    def _unpack(arrays, sl: slice, buf: np.ndarray, add: bool = False) -> None:
        offset = 0
        for a in arrays:
            view = a[sl.start : sl.stop]
            ref = view.numpy()
            nbytes = ref.nbytes
            values = buf[offset : offset + nbytes].view(ref.dtype).reshape(ref.shape)
            offset += nbytes
            view.assign(ref + values if add else values)

    def _swap(self, arrays, send_up: slice, send_down: slice, recv_low: slice, recv_high: slice, add: bool) -> None:
        up, down = self._pack(arrays, send_up), self._pack(arrays, send_down)
        from_low, from_high = np.empty_like(up), np.empty_like(down)
        self.comm.Sendrecv(up, dest=self.upper, sendtag=11, recvbuf=from_low, source=self.lower, recvtag=11)
        self.comm.Sendrecv(down, dest=self.lower, sendtag=12, recvbuf=from_high, source=self.upper, recvtag=12)
        self._unpack(arrays, recv_low, from_low, add)
        self._unpack(arrays, recv_high, from_high, add)
        self.exchanges += 1

    def exchange(self, arrays) -> None:
        """Fill the halo rows of ``arrays`` (particle arrays of the local lattice) from their owners."""
        self._swap(arrays, self._own_high, self._own_low, self._halo_low, self._halo_high, add=False)

    def reverse_add(self, arrays) -> None:
        """Add the halo rows of ``arrays`` into the owners' rows (contributions a rank scattered into its halo)."""
        self._swap(arrays, self._halo_high, self._halo_low, self._own_low, self._own_high, add=True)

    def zero_halo(self, arrays) -> None:
        for a in arrays:
            for sl in (self._halo_low, self._halo_high):
                a[sl.start : sl.stop].zero_()

    def fill_halo(self, a, value) -> None:
        for sl in (self._halo_low, self._halo_high):
            a[sl.start : sl.stop].fill_(value)

    # --- bodies -----------------------------------------------------------------------------------------------
    def own_points(self, x: np.ndarray) -> np.ndarray:
        """Indices of the boundary points (scene coordinates, (count, dim)) whose row is one of this rank's."""
        g = self.global_lattice
        row = np.floor((x[:, self.axis] - g.origin[self.axis]) / g.h).astype(np.int64) % g.cells[self.axis]
        return np.flatnonzero((row >= self.start) & (row < self.stop))

    # --- reductions and gathers -------------------------------------------------------------------------------
    def sum_in_rank_order(self, a: np.ndarray) -> np.ndarray:
        """The sum over ranks of ``a``, added in rank order (0 + 1 + ...) on every rank: bitwise the same result
        everywhere, whatever the MPI library's reduction order (the rigid bodies integrate it on every rank)."""
        a = np.ascontiguousarray(a)
        parts = np.empty((self.size, *a.shape), dtype=a.dtype)
        self.comm.Allgather(a, parts)
        out = parts[0].copy()
        for r in range(1, self.size):
            out += parts[r]
        return out

    def sum_arrays(self, arrays) -> None:
        """Replace each device array by its sum over ranks (:meth:`sum_in_rank_order`), in place."""
        for a in arrays:
            a.assign(self.sum_in_rank_order(a.numpy()))

    def allreduce_totals(self, t: np.ndarray) -> np.ndarray:
        """Totals of ``kernels/diagnostics.py`` over all ranks: sums, and the maximum of |u|^2 (slot 5)."""
        from mpi4py import MPI

        out = np.empty_like(t)
        self.comm.Allreduce(t, out, op=MPI.SUM)
        out[5] = self.comm.allreduce(float(t[5]), op=MPI.MAX)
        return out

    def allreduce(self, a: np.ndarray) -> np.ndarray:
        from mpi4py import MPI

        a = np.ascontiguousarray(a, dtype=np.float64)
        out = np.empty_like(a)
        self.comm.Allreduce(a, out, op=MPI.SUM)
        return out

    def gather_owned(self, a: wp.array) -> np.ndarray | None:
        """The global particle array (lattice order) on rank 0 from every rank's own rows; None elsewhere."""
        mine = np.ascontiguousarray(a[self.owned.start : self.owned.stop].numpy())
        parts = self.comm.gather(mine, root=0)
        return np.concatenate(parts) if self.rank == 0 else None
