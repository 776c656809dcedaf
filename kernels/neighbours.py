"""Neighbour structures: the periodic lattice (particles in lattice order) and a periodic wp.HashGrid.

Lattice path (docs/method.md, 'State and data layout'): between two remeshings particle p stays within a small
displacement d_p of its home node X_p, so its neighbours are the particles whose home nodes lie
in a precomputed table of integer offsets (a ball of radius support + 2 max|d| in lattice units).
The pair displacement is formed as r = x_p - x_q = d_p - d_q - o h: no periodic rounding, and no
loss of precision from large absolute coordinates.

HashGrid path: the general one, for disordered particles and as the reference in tests. The grid's
cell width is chosen so that the domain is an integer number of cells along every axis; Warp's
hash grid wraps cell coordinates modulo its dimensions, so a query near one face of the periodic
box visits the cells at the opposite face, and the minimum image is taken on the pair displacement.
"""

import math
from functools import cache

import numpy as np
import warp as wp

from .arguments import named


def lattice_offsets(dim: int, radius: float) -> np.ndarray:
    """Integer offsets o != 0 with |o| < radius (lattice units), as an (n, 3) int32 array (z = 0 in 2D).

    Sorted by distance, so nearer neighbours come first in memory order.
    """
    if radius <= 0.0:
        raise ValueError(f"offset radius must be positive, got {radius}")
    k = int(math.ceil(radius))
    axes = [np.arange(-k, k + 1)] * dim + [np.zeros(1, dtype=int)] * (3 - dim)
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    r2 = (grid.astype(np.float64) ** 2).sum(axis=1)
    keep = (r2 > 0) & (r2 < radius * radius)
    grid, r2 = grid[keep], r2[keep]
    order = np.lexsort((grid[:, 0], grid[:, 1], grid[:, 2], r2))
    return np.ascontiguousarray(grid[order].astype(np.int32))


@cache
def lattice_funcs(dim: int, dtype):
    """``@wp.func`` helpers for lattice indexing in ``dim`` dimensions (cached per dim and dtype)."""
    vec = wp.types.vector(dim, dtype)

    @wp.func
    def lattice_coords(p: int, n: wp.vec3i) -> wp.vec3i:
        """(i, j, k) of lattice index p = i + n_x (j + n_y k)."""
        i = p % n[0]
        t = p // n[0]
        return wp.vec3i(i, t % n[1], t // n[1])

    @wp.func
    def wrap(i: int, n: int) -> int:
        if i < 0:
            return i + n
        if i >= n:
            return i - n
        return i

    @wp.func
    def neighbour_index(c: wp.vec3i, o: wp.vec3i, n: wp.vec3i) -> int:
        """Lattice index of the node c + o, wrapped periodically (requires |o| < n)."""
        i = wrap(c[0] + o[0], n[0])
        j = wrap(c[1] + o[1], n[1])
        k = wrap(c[2] + o[2], n[2])
        return i + n[0] * (j + n[1] * k)

    @wp.func
    def away_from_faces(c: wp.vec3i, n: wp.vec3i, margin: int) -> bool:
        """Node c is at least ``margin`` nodes from every face of the lattice (along the dim axes)."""
        inside = c[0] >= margin and c[0] < n[0] - margin and c[1] >= margin and c[1] < n[1] - margin
        if wp.static(dim == 3):
            inside = inside and c[2] >= margin and c[2] < n[2] - margin
        return inside

    @wp.func
    def wrap_any(i: int, n: int) -> int:
        r = i % n
        if r < 0:
            r += n
        return r

    @wp.func
    def neighbour_index_any(c: wp.vec3i, o: wp.vec3i, n: wp.vec3i) -> int:
        """Lattice index of the node c + o for any offset (remeshing of far-displaced particles)."""
        return wrap_any(c[0] + o[0], n[0]) + n[0] * (wrap_any(c[1] + o[1], n[1]) + n[1] * wrap_any(c[2] + o[2], n[2]))

    @wp.func
    def block_node(k: int, width: int) -> wp.vec3i:
        """Node k of a block of width^dim nodes, x fastest (z = 0 in 2D, where k < width^2)."""
        return wp.vec3i(k % width, (k // width) % width, k // (width * width))

    @wp.func
    def offset_vector(o: wp.vec3i, h: dtype) -> vec:
        if wp.static(dim == 2):
            return vec(dtype(o[0]) * h, dtype(o[1]) * h)
        else:
            return vec(dtype(o[0]) * h, dtype(o[1]) * h, dtype(o[2]) * h)

    @wp.func
    def node_position(c: wp.vec3i, h: dtype) -> vec:
        """Position of lattice node c: X = c h (the lattice starts at the origin)."""
        return offset_vector(c, h)

    @wp.func
    def min_image(r: vec, box: vec) -> vec:
        """Periodic minimum image of a displacement."""
        out = r
        for a in range(dim):
            if out[a] > dtype(0.5) * box[a]:
                out[a] = out[a] - box[a]
            elif out[a] < -dtype(0.5) * box[a]:
                out[a] = out[a] + box[a]
        return out

    @wp.func
    def pair_displacement_wrapped(cp: wp.vec3i, cq: wp.vec3i, dp: vec, dq: vec, h: dtype, box: vec) -> vec:
        """x_p - x_q for particles at nodes cp, cq with displacements dp, dq, minimum image."""
        dc = cp - cq
        return min_image(offset_vector(dc, h) + dp - dq, box)

    vec3 = wp.types.vector(3, dtype)
    zero = dtype(0.0)

    @wp.func
    def to_vec3(x: vec) -> vec3:
        if wp.static(dim == 2):
            return vec3(x[0], x[1], zero)
        else:
            return vec3(x[0], x[1], x[2])

    return named(lattice_coords, wrap, wrap_any, neighbour_index, neighbour_index_any, offset_vector, node_position,
                 min_image, pair_displacement_wrapped, to_vec3, block_node, away_from_faces, vec=vec)


@cache
def hash_position_kernel(dim: int, dtype):
    """Kernel writing x = X + d, wrapped into the periodic box, as vec3 points for wp.HashGrid."""
    lf = lattice_funcs(dim, dtype)
    vec = lf.vec
    vec3 = wp.types.vector(3, dtype)

    @wp.kernel(module="unique", enable_backward=False)
    def hash_points(n: wp.vec3i, h: dtype, box: vec, d: wp.array(dtype=vec), points: wp.array(dtype=vec3)):
        p = wp.tid()
        x = lf.node_position(lf.lattice_coords(p, n), h) + d[p]
        for a in range(dim):
            x[a] = x[a] - box[a] * wp.floor(x[a] / box[a])
            if x[a] >= box[a]:  # floor of a value just below box rounds up
                x[a] = x[a] - box[a]
        points[p] = lf.to_vec3(x)

    return hash_points


class PeriodicHashGrid:
    """A wp.HashGrid over the periodic box whose cell queries wrap across the faces.

    The cell width is ``g h`` with g the largest divisor of every lattice size that keeps the cell at
    most the query radius; the grid has n_a / g cells along axis a (and 2D gets enough empty cells
    along z that a query never visits one twice).
    """

    def __init__(self, *, dim: int, cells: tuple[int, ...], h: float, radius: float, dtype, device):
        self.dim, self.cells, self.h, self.radius, self.dtype = dim, tuple(cells), float(h), float(radius), dtype
        g_common = math.gcd(*cells)
        divisors = [g for g in range(1, g_common + 1) if g_common % g == 0 and g * h <= radius + 1e-12]
        g = max(divisors) if divisors else 1
        self.cell_width = g * h
        dims = [c // g for c in cells]
        span = int(math.floor(2.0 * radius / self.cell_width)) + 2  # cells one query can touch per axis
        for a, dcount in enumerate(dims):
            if dcount < span:
                raise ValueError(
                    f"lattice axis {a} has {cells[a]} nodes: too few for a periodic neighbour query of radius "
                    f"{radius / h:.2f} h (need at least {span * g} nodes)"
                )
        if dim == 2:
            dims.append(span + 1)
        self.grid = wp.HashGrid(*dims, device=device, dtype=dtype)
        self.points = wp.zeros(int(np.prod(cells)), dtype=wp.types.vector(3, dtype), device=device)
        self.grid.reserve(self.points.shape[0])
        self._kernel = hash_position_kernel(dim, dtype)

    def build(self, d: wp.array, box, launch=None) -> None:
        """Rebuild the grid from particle displacements d (lattice order)."""
        n = wp.vec3i(*(list(self.cells) + [1] * (3 - self.dim)))
        args = dict(
            dim=self.points.shape[0],
            inputs=[n, self.dtype(self.h), box, d],
            outputs=[self.points],
            device=self.points.device,
        )
        (launch or wp.launch)(self._kernel, **args)
        self.grid.build(self.points, self.cell_width)

    @property
    def id(self):
        return self.grid.id
