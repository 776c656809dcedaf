"""Level set of the immersed bodies and the ghost density of particles inside them (paper Sec. 4).

phi_p is the signed distance from particle p to the nearest body surface, positive in the fluid. It is
not advected: after every remeshing, when the particles sit on their nodes, it is reset from the known
geometry (analytic for cylinders, spheres and walls), which also serves moving and deforming bodies.

Bodies are described by arrays (one entry per body, lattice-relative coordinates):
    kind   int    0 cylinder/sphere (distance |x - c| - r), 1 wall (unsigned distance |x_axis - position|),
                  2 cylinder/sphere with the fluid inside (r - |x - c|), 3 slab (|k.(x - c)| / |k| - thickness / 2,
                  k.(x - c) wrapped into [-1/2, 1/2): the layer repeats in the periodic box)
    center vec    centre (ball), a point of the mid-plane (slab) [length]
    radius scalar radius (ball), half the thickness (slab) [length]
    axis   int    wall normal axis
    pos    scalar wall coordinate [length]
    normal vec    slab: k = (periods_a / L_a) [1/length]
"""

from functools import cache

import warp as wp

from .arguments import named, pass_structs, rolled_kernel
from .neighbours import lattice_funcs
from .smoothing import QUARTIC_SUPPORT, smoothing_funcs

BODY_BALL = 0
BODY_WALL = 1
BODY_BALL_INSIDE = 2
BODY_SLAB = 3


@cache
def levelset_kernels(dim: int, dtype):
    lf = lattice_funcs(dim, dtype)
    sf = smoothing_funcs(dtype)
    vec = lf.vec
    args = pass_structs(dim, dtype)
    Lattice, BodyShapes = args.Lattice, args.BodyShapes

    @wp.func
    def body_geometry(x: vec, kind: int, center: vec, radius: dtype, axis: int, pos: dtype, k: vec, box: vec):
        """(signed distance of x to the body's surface, positive in the fluid; unit normal there pointing into the
        fluid) for one body. A thin wall's distance is unsigned, its normal points to x's side."""
        nrm = vec()
        if kind == 1:
            s = x[axis] - pos
            nrm[axis] = wp.sign(s)
            return wp.abs(s), nrm
        if kind == 3:
            eta = wp.dot(k, x - center)
            eta = eta - wp.floor(eta + dtype(0.5))
            kk = wp.length(k)
            nrm = k * (wp.sign(eta) / kk)
            return wp.abs(eta) / kk - radius, nrm
        r = lf.min_image(x - center, box)
        dist = wp.length(r)
        if dist > dtype(0.0):
            nrm = r / dist
        if kind == 2:
            return radius - dist, -nrm
        return dist - radius, nrm

    @wp.func
    def shape_geometry(x: vec, shapes: BodyShapes, b: int, box: vec):
        """body_geometry of body b."""
        return body_geometry(x, shapes.kind[b], shapes.center[b], shapes.radius[b], shapes.axis[b], shapes.pos[b],
                             shapes.normal[b], box)  # fmt: skip

    @wp.kernel(module="unique", enable_backward=False)
    def reset_levelset(lat: Lattice, shapes: BodyShapes, phi: wp.array(dtype=dtype), inside: wp.array(dtype=int)):
        """phi[p] = min over bodies of the signed distance of node p (particles sit on nodes after remeshing);
        inside[p] = the body that contains node p, or -1."""
        p = wp.tid()
        x = lf.node_position(lf.lattice_coords(p, lat.n), lat.h)
        best = dtype(1.0e30)
        which = int(-1)
        for b in range(shapes.kind.shape[0]):
            dist, nrm = shape_geometry(x, shapes, b, lat.box)
            if dist < best:
                best = dist
                which = b
        phi[p] = best
        if best >= dtype(0.0):
            which = -1
        inside[p] = which

    @rolled_kernel
    def ghost_density(lat: Lattice, band: dtype, offsets: wp.array(dtype=wp.vec3i), phi: wp.array(dtype=dtype),
                      index: wp.array(dtype=int), drho0: wp.array(dtype=dtype)):  # fmt: skip
        """Particles with -band < phi < 0 take the kernel-weighted mean density of their fluid neighbours.

        Only fluid particles (phi > 0) are read and only ghosts are written, so the update is in place. Launched
        over every particle with an empty ``index``, or over a list of particles (``index``: fixed bodies' band,
        warp_rsph/bodies.py).
        """
        p = wp.tid()
        if index.shape[0] > 0:
            p = index[p]
        ph = phi[p]
        if ph >= dtype(0.0) or ph <= -band:
            return
        cp = lf.lattice_coords(p, lat.n)
        num = dtype(0.0)
        den = dtype(0.0)
        for k in range(offsets.shape[0]):
            o = offsets[k]
            q = lf.neighbour_index(cp, o, lat.n)
            if phi[q] > dtype(0.0):
                s = wp.length(lf.offset_vector(o, lat.h)) * lat.inv_eps
                if s < dtype(QUARTIC_SUPPORT):
                    w = sf.quartic(s)
                    num += w * drho0[q]
                    den += w
        if den > dtype(0.0):
            drho0[p] = num / den

    @rolled_kernel
    def deep_density_sums(index: wp.array(dtype=int), inside: wp.array(dtype=int), drho0: wp.array(dtype=dtype),
                          sums: wp.array(dtype=wp.vec2d)):  # fmt: skip
        """One thread: per body, (sum of drho0, count) over the listed particles deeper than the ghost band, in the
        list's order (the same sums on every device)."""
        for b in range(sums.shape[0]):
            sums[b] = wp.vec2d(0.0, 0.0)
        for i in range(index.shape[0]):
            p = index[i]
            b = inside[p]
            sums[b] = sums[b] + wp.vec2d(wp.float64(drho0[p]), wp.float64(1.0))

    @rolled_kernel
    def deep_density_set(index: wp.array(dtype=int), inside: wp.array(dtype=int), sums: wp.array(dtype=wp.vec2d),
                         drho0: wp.array(dtype=dtype)):  # fmt: skip
        """drho0 of each listed particle deeper than the ghost band = its body's mean over them (the sum kept)."""
        p = index[wp.tid()]
        s = sums[inside[p]]
        drho0[p] = dtype(s[0] / s[1])

    return named(reset_levelset, ghost_density, body_geometry, shape_geometry, deep_density_sums, deep_density_set)
