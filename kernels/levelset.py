"""Level set of the immersed bodies and the ghost density of particles inside them (paper Sec. 4).

phi_p is the signed distance from particle p to the nearest body surface, positive in the fluid. It is
not advected: after every remeshing, when the particles sit on their nodes, it is reset from the known
geometry (analytic for cylinders, spheres and walls), which also serves moving and deforming bodies.

Bodies are described by arrays (one entry per body, lattice-relative coordinates):
    kind   int    0 cylinder/sphere (distance |x - c| - r), 1 wall (unsigned distance |x_axis - position|)
    center vec    centre (ball) [length]
    radius scalar radius (ball) [length]
    axis   int    wall normal axis
    pos    scalar wall coordinate [length]
"""

from functools import cache

import warp as wp

from .neighbours import lattice_funcs
from .smoothing import QUARTIC_SUPPORT, smoothing_funcs

BODY_BALL = 0
BODY_WALL = 1


@cache
def levelset_kernels(dim: int, dtype):
    lf = lattice_funcs(dim, dtype)
    sf = smoothing_funcs(dtype)
    vec = lf.vec

    @wp.func
    def body_distance(x: vec, kind: int, center: vec, radius: dtype, axis: int, pos: dtype, box: vec) -> dtype:
        if kind == 1:
            return wp.abs(x[axis] - pos)
        r = lf.min_image(x - center, box)
        return wp.length(r) - radius

    @wp.kernel(module="unique", enable_backward=False)
    def reset_levelset(
        n: wp.vec3i,
        h: dtype,
        box: vec,
        kind: wp.array(dtype=int),
        center: wp.array(dtype=vec),
        radius: wp.array(dtype=dtype),
        axis: wp.array(dtype=int),
        pos: wp.array(dtype=dtype),
        phi: wp.array(dtype=dtype),
        inside: wp.array(dtype=int),
    ):
        """phi[p] = min over bodies of the signed distance of node p (particles sit on nodes after remeshing);
        inside[p] = the body that contains node p, or -1."""
        p = wp.tid()
        x = lf.node_position(lf.lattice_coords(p, n), h)
        best = dtype(1.0e30)
        which = int(-1)
        for b in range(kind.shape[0]):
            dist = body_distance(x, kind[b], center[b], radius[b], axis[b], pos[b], box)
            if dist < best:
                best = dist
                which = b
        phi[p] = best
        if best >= dtype(0.0):
            which = -1
        inside[p] = which

    @wp.kernel(module="unique", enable_backward=False, module_options={"max_unroll": 1})
    def ghost_density(
        n: wp.vec3i,
        h: dtype,
        inv_eps: dtype,
        band: dtype,
        offsets: wp.array(dtype=wp.vec3i),
        phi: wp.array(dtype=dtype),
        drho0: wp.array(dtype=dtype),
    ):
        """Particles with -band < phi < 0 take the kernel-weighted mean density of their fluid neighbours.

        Only fluid particles (phi > 0) are read and only ghosts are written, so the update is in place.
        """
        p = wp.tid()
        ph = phi[p]
        if ph >= dtype(0.0) or ph <= -band:
            return
        cp = lf.lattice_coords(p, n)
        num = dtype(0.0)
        den = dtype(0.0)
        for k in range(offsets.shape[0]):
            o = offsets[k]
            q = lf.neighbour_index(cp, o, n)
            if phi[q] > dtype(0.0):
                s = wp.length(lf.offset_vector(o, h)) * inv_eps
                if s < dtype(QUARTIC_SUPPORT):
                    w = sf.quartic(s)
                    num += w * drho0[q]
                    den += w
        if den > dtype(0.0):
            drho0[p] = num / den

    class Kernels:
        pass

    k = Kernels()
    k.reset_levelset, k.ghost_density = reset_levelset, ghost_density
    return k
