"""Inflow and outflow along x through layers of image particles (paper Sec. 5).

The lattice holds ``G`` image layers before the fluid (i < G) and ``G`` after it (i >= G + nx_fluid);
G exceeds the neighbour reach, so fluid particles never see across the periodic wrap of the lattice.
Image particles move with the flow like any other (their mass enters the fluid through remeshing), but
after every stage and every remeshing their values are reset:

    inflow  (i < G):          rho = rho of the first fluid node (zero gradient),
                              u = (U(t) - c0 (rho - rho0) / rho0) e_x + v_pert(t) e_y
                              (the incoming characteristic u + c0 rho'/rho0 is prescribed, so an acoustic wave
                              that reaches the inlet leaves instead of reflecting)
    outflow (i >= G + nx):    u = u of the last fluid node (zero gradient),
                              rho = rho0 (1 + (u_x - U(t)) / c0)
                              (the pressure is held at rho0 c0^2 up to the incoming characteristic
                              u - c0 rho'/rho0 = U(t): a plain rho = rho0 reflects every pressure wave back)

with eps_v = 0, so an image's density is its drho0. U(t) = U sin^2(pi t / (2 T_ramp)) for t < T_ramp.
The time is read from a device clock (``clock[0]``, the start of the step; the remeshing's scatter advances it to the
next step's start, so the images after remeshing take offset 0) plus the stage offset, so the
step can be graph-captured.
"""

from functools import cache

import warp as wp

from .arguments import named, pass_structs
from .integrate import rk_stage_func
from .neighbours import lattice_funcs
from .sph import pair_funcs


@cache
def open_boundary_kernels(dim: int, dtype):
    lf = lattice_funcs(dim, dtype)
    pf = pair_funcs(dim, dtype)
    vec = lf.vec
    args = pass_structs(dim, dtype)
    Lattice, Particles, Inflow = args.Lattice, args.Particles, args.Inflow

    @wp.func
    def reset_image(lat: Lattice, inflow: Inflow, t_offset: wp.float64, clock: wp.array(dtype=wp.float64),
                    parts: Particles, row: int, slot: int):  # fmt: skip
        """Reset image particle ``slot`` (0 .. 2 G - 1: the inflow's, then the outflow's) of lattice row ``row``."""
        n = lat.n
        layers, nx_fluid, inflow_u, ramp_time = inflow.layers, inflow.nx_fluid, inflow.inflow_u, inflow.ramp_time
        perturbation, perturbation_period = inflow.perturbation, inflow.perturbation_period
        rho0, c0 = inflow.rho0, inflow.c0
        u, drho0, eps_v = parts.u, parts.drho0, parts.eps_v
        base = row * n[0]  # index of (0, j, k)
        t = dtype(clock[0] + t_offset)
        speed = inflow_u
        if t < ramp_time:
            s = wp.sin(dtype(0.5 * wp.pi) * t / ramp_time)
            speed = inflow_u * s * s
        p = int(0)
        if slot < layers:
            p = base + slot
            src = base + layers
            rho_src = pf.density_pert(drho0[src], eps_v[src], rho0)
            uin = vec()
            uin[0] = speed - c0 * rho_src / rho0
            if t < inflow.perturbation_until:
                uin[1] = perturbation * inflow_u * wp.sin(dtype(2.0 * wp.pi) * t / perturbation_period)
            u[p] = uin
            drho0[p] = rho_src
        else:
            p = base + nx_fluid + slot
            src = base + layers + nx_fluid - 1
            us = u[src]
            u[p] = us
            drho0[p] = rho0 * (us[0] - speed) / c0
        eps_v[p] = dtype(0.0)

    @wp.kernel(module="unique", enable_backward=False)
    def apply_open_boundary(lat: Lattice, inflow: Inflow, t_offset: wp.float64, clock: wp.array(dtype=wp.float64),
                            parts: Particles):  # fmt: skip
        """Reset the image particles (launched over 2 G n_y n_z threads)."""
        tid = wp.tid()
        reset_image(lat, inflow, t_offset, clock, parts, tid // (2 * inflow.layers), tid % (2 * inflow.layers))

    return named(apply_open_boundary, reset_image)


@cache
def open_stage_kernel(dim: int, dtype, *, first: bool, last: bool, accumulate: bool):
    """rk_stage_update and apply_open_boundary in one launch (over all particles): every fluid particle advances
    itself, and the first and last fluid node of each row also advance their row's image particles and then reset
    them from their own new values, so that no thread reads what another writes; the same operations as the two
    launches."""
    args = pass_structs(dim, dtype)
    Lattice, Particles, StageWork, Inflow = args.Lattice, args.Particles, args.StageWork, args.Inflow
    stage_update = rk_stage_func(dim, dtype, first=first, last=last, accumulate=accumulate)
    reset_image = open_boundary_kernels(dim, dtype).reset_image

    @wp.kernel(module="unique", enable_backward=False)
    def rk_stage_update_open(dt_a: dtype, dt_b: dtype, b: dtype, parts: Particles, work: StageWork, lat: Lattice,
                             inflow: Inflow, t_offset: wp.float64, clock: wp.array(dtype=wp.float64)):  # fmt: skip
        p = wp.tid()
        nx = lat.n[0]
        i = p % nx
        layers, nx_fluid = inflow.layers, inflow.nx_fluid
        if i >= layers and i < layers + nx_fluid:
            stage_update(p, dt_a, dt_b, b, parts, work)
            row = p // nx
            if i == layers:
                for slot in range(layers):
                    stage_update(row * nx + slot, dt_a, dt_b, b, parts, work)
                for slot in range(layers):
                    reset_image(lat, inflow, t_offset, clock, parts, row, slot)
            if i == layers + nx_fluid - 1:
                for slot in range(layers, 2 * layers):
                    stage_update(row * nx + nx_fluid + slot, dt_a, dt_b, b, parts, work)
                for slot in range(layers, 2 * layers):
                    reset_image(lat, inflow, t_offset, clock, parts, row, slot)

    return rk_stage_update_open
