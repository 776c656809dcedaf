"""The argument structs that the particle passes share (cached per dimension and scalar type).

A pass over the particles (the SPH operators, the immersed boundary, remeshing, the level set) takes the lattice
it runs on, the particle state and the solver's work arrays of the stage as three structs rather than as long
positional lists, so that a launch cannot pair a value with the wrong parameter:

    Lattice     the periodic lattice and its neighbour search (offset table, or hash grid and its points)
    Particles   the particle state (lattice order)
    StageWork   the solver's per-stage work arrays

``Solver.lattice_args``, ``Solver.particle_args`` and ``Solver.work_args`` fill them. ``rolled_kernel`` and
``named`` are the kernel factories' shared plumbing.
"""

from functools import cache
from types import SimpleNamespace

import warp as wp


def rolled_kernel(fn):
    """A kernel of its own module whose loops stay rolled (max_unroll = 1): the neighbour and stencil loops run over
    tens to hundreds of entries, and unrolled nested loops compile for minutes on the CPU."""
    return wp.kernel(fn, module="unique", enable_backward=False, module_options={"max_unroll": 1})


def named(*items, **values) -> SimpleNamespace:
    """The Warp functions, kernels and structs ``items`` under their Python names, plus ``values``."""
    def name(item):
        return item.cls.__name__ if hasattr(item, "cls") else item.func.__name__  # a struct; a function or kernel

    return SimpleNamespace(**{name(item): item for item in items}, **values)


@cache
def pass_structs(dim: int, dtype):
    vec = wp.types.vector(dim, dtype)
    vec3 = wp.types.vector(3, dtype)

    @wp.struct
    class Lattice:
        """n: nodes per axis (1 beyond dim); h, inv_h: spacing and its inverse [length, 1/length]; inv_eps: 1 / the
        kernel width; box: the periodic box [length]; offsets: the neighbour offset table (lattice search; empty
        for the hash grid); grid, points: the hash grid and its points (hash-grid search; 0 and empty otherwise)."""

        n: wp.vec3i
        h: dtype
        inv_h: dtype
        inv_eps: dtype
        box: vec
        offsets: wp.array(dtype=wp.vec3i)
        grid: wp.uint64
        points: wp.array(dtype=vec3)

    @wp.struct
    class Particles:
        """d: displacement from the home node [length]; u: velocity [length/time]; drho0: density perturbation at
        the start of the step [mass/length^dim]; eps_v: volume strain [-]."""

        d: wp.array(dtype=vec)
        u: wp.array(dtype=vec)
        drho0: wp.array(dtype=dtype)
        eps_v: wp.array(dtype=dtype)

    @wp.struct
    class StageWork:
        """div_u: <div u> of the stage [1/time]; dudt: the momentum right-hand side [length/time^2]; u0: the
        velocity at the start of the step (schemes of several stages); acc_d, acc_u, acc_e: the RK accumulators
        sum_s b_s k_s of d, u and eps_v (schemes that need them; empty otherwise)."""

        div_u: wp.array(dtype=dtype)
        dudt: wp.array(dtype=vec)
        u0: wp.array(dtype=vec)
        acc_d: wp.array(dtype=vec)
        acc_u: wp.array(dtype=vec)
        acc_e: wp.array(dtype=dtype)

    return named(Lattice, Particles, StageWork, vec=vec, vec3=vec3)
