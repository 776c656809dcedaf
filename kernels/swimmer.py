"""Level set of a deforming 2D body given by its outline: the signed distance to a closed polygon.

The outline is the polygon through the body's boundary points (counter-clockwise, warp_rsph/swimmer.py), so the
level set is zero at the boundary points and deviates from the exact outline by at most the sagitta of each
segment, R - sqrt(R^2 - delta^2 / 4) for a chord delta on an arc of curvature <= 1 / R. The sign comes from the
even-odd crossing test (negative inside). Cost: one pass over the vertices per evaluation point.
"""

from functools import cache

import warp as wp

from .neighbours import lattice_funcs


@cache
def polygon_levelset_kernels(dtype):
    vec2 = wp.types.vector(2, dtype)
    lf = lattice_funcs(2, dtype)

    @wp.func
    def polygon_distance(x: vec2, verts: wp.array(dtype=vec2), start: int, end: int) -> dtype:
        """Signed distance from x to the closed polygon verts[start:end] (negative inside)."""
        best = dtype(1.0e30)
        inside = int(0)
        for i in range(start, end):
            j = i + 1
            if j == end:
                j = start
            a = verts[i]
            b = verts[j]
            ab = b - a
            ap = x - a
            t = wp.clamp(wp.dot(ap, ab) / wp.dot(ab, ab), dtype(0.0), dtype(1.0))
            best = wp.min(best, wp.length_sq(ap - t * ab))
            if (a[1] > x[1]) != (b[1] > x[1]):
                xc = a[0] + (x[1] - a[1]) * ab[0] / ab[1]
                if x[0] < xc:
                    inside = 1 - inside
        d = wp.sqrt(best)
        if inside == 1:
            d = -d
        return d

    @wp.kernel(module="unique", enable_backward=False)
    def polygon_distance_at(points: wp.array(dtype=vec2), verts: wp.array(dtype=vec2), phi: wp.array(dtype=dtype)):
        """phi[p] = signed distance from points[p] to the polygon (tests, diagnostics)."""
        p = wp.tid()
        phi[p] = polygon_distance(points[p], verts, 0, verts.shape[0])

    @wp.kernel(module="unique", enable_backward=False)
    def polygon_levelset(
        n: wp.vec3i,
        h: dtype,
        lo: vec2,
        hi: vec2,
        far: dtype,
        body: int,
        verts: wp.array(dtype=vec2),
        phi: wp.array(dtype=dtype),
        inside: wp.array(dtype=int),
    ):
        """Lattice node p: phi = signed distance to the outline where the node is within the box [lo, hi] (the
        outline's bounding box grown by the band that needs phi), else ``far``; inside = body where phi < 0."""
        p = wp.tid()
        x = lf.node_position(lf.lattice_coords(p, n), h)
        d = far
        if x[0] >= lo[0] and x[0] <= hi[0] and x[1] >= lo[1] and x[1] <= hi[1]:
            d = polygon_distance(x, verts, 0, verts.shape[0])
        phi[p] = d
        which = int(-1)
        if d < dtype(0.0):
            which = body
        inside[p] = which

    class Kernels:
        pass

    k = Kernels()
    k.polygon_distance, k.polygon_distance_at, k.polygon_levelset = polygon_distance, polygon_distance_at, \
        polygon_levelset  # fmt: skip
    return k
