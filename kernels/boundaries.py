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
from .integrate import rk_stage_func, rk_stage_store_func, rk_stage_values_func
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
    def inflow_speed(inflow: Inflow, t: dtype):
        """U(t): the inflow speed with its sin^2 ramp."""
        speed = inflow.inflow_u
        if t < inflow.ramp_time:
            s = wp.sin(dtype(0.5 * wp.pi) * t / inflow.ramp_time)
            speed = inflow.inflow_u * s * s
        return speed

    @wp.func
    def inlet_image(inflow: Inflow, t: dtype, drho0_src: dtype, eps_v_src: dtype):
        """(u, drho0) of an inflow image from its row's first fluid node (drho0 and eps_v after the stage)."""
        rho0, c0, inflow_u = inflow.rho0, inflow.c0, inflow.inflow_u
        rho_src = pf.density_pert(drho0_src, eps_v_src, rho0)
        uin = vec()
        uin[0] = inflow_speed(inflow, t) - c0 * rho_src / rho0
        if t < inflow.perturbation_until:
            uin[1] = inflow.perturbation * inflow_u * wp.sin(dtype(2.0 * wp.pi) * t / inflow.perturbation_period)
        return uin, rho_src

    @wp.func
    def outlet_image(inflow: Inflow, t: dtype, u_src: vec):
        """(u, drho0) of an outflow image from its row's last fluid node (u after the stage)."""
        return u_src, inflow.rho0 * (u_src[0] - inflow_speed(inflow, t)) / inflow.c0

    @wp.func
    def reset_image(lat: Lattice, inflow: Inflow, t_offset: wp.float64, clock: wp.array(dtype=wp.float64),
                    parts: Particles, row: int, slot: int):  # fmt: skip
        """Reset image particle ``slot`` (0 .. 2 G - 1: the inflow's, then the outflow's) of lattice row ``row``."""
        layers, nx_fluid = inflow.layers, inflow.nx_fluid
        base = row * lat.n[0]  # index of (0, j, k)
        t = dtype(clock[0] + t_offset)
        p = int(0)
        if slot < layers:
            p = base + slot
            src = base + layers
            ui, rhoi = inlet_image(inflow, t, parts.drho0[src], parts.eps_v[src])
            parts.u[p] = ui
            parts.drho0[p] = rhoi
        else:
            p = base + nx_fluid + slot
            src = base + layers + nx_fluid - 1
            uo, rhoo = outlet_image(inflow, t, parts.u[src])
            parts.u[p] = uo
            parts.drho0[p] = rhoo
        parts.eps_v[p] = dtype(0.0)

    @wp.kernel(module="unique", enable_backward=False)
    def apply_open_boundary(lat: Lattice, inflow: Inflow, t_offset: wp.float64, clock: wp.array(dtype=wp.float64),
                            parts: Particles):  # fmt: skip
        """Reset the image particles (launched over 2 G n_y n_z threads)."""
        tid = wp.tid()
        reset_image(lat, inflow, t_offset, clock, parts, tid // (2 * inflow.layers), tid % (2 * inflow.layers))

    return named(apply_open_boundary, reset_image, inlet_image, outlet_image)


@cache
def open_stage_kernel(dim: int, dtype, *, first: bool, last: bool, accumulate: bool, layers: int):
    """rk_stage_update and apply_open_boundary in one launch (over all particles; ``layers`` = G image layers at each
    end): every interior fluid particle advances itself. The first (last) fluid node of each row is the source of
    its row's G inflow (outflow) images: its thread reads its own and the G images' values and stage work first,
    forms their post-stage values (stage_values, which writes nothing) and the images' reset from its own new
    values, and then writes them all, so that no thread reads what another writes and no load waits on a store (one
    round trip to memory, not one per image). Image threads do nothing. The same operations as the two launches,
    bit for bit."""
    args = pass_structs(dim, dtype)
    Lattice, Particles, StageWork, Inflow = args.Lattice, args.Particles, args.StageWork, args.Inflow
    kw = dict(first=first, last=last, accumulate=accumulate)
    stage_update = rk_stage_func(dim, dtype, **kw)
    stage_values = rk_stage_values_func(dim, dtype, **kw)
    store_work = rk_stage_store_func(dim, dtype, **kw)
    ob = open_boundary_kernels(dim, dtype)
    inlet_image, outlet_image = ob.inlet_image, ob.outlet_image
    G = layers
    rows_t = wp.types.matrix(shape=(G, dim), dtype=dtype)  # one vector per image of a row end
    vals_t = wp.types.vector(G, dtype=dtype)

    @wp.func
    def images_stage(first_image: int, dt_a: dtype, dt_b: dtype, b: dtype, parts: Particles, work: StageWork):
        """The post-stage d, u_n and accumulators of the G images first_image .. first_image + G - 1 (reads only)."""
        D = rows_t()
        U0 = rows_t()
        AD = rows_t()
        AU = rows_t()
        AE = vals_t()
        for k in range(wp.static(G)):
            d, _u, _e, un, acc_d, acc_u, acc_e = stage_values(first_image + k, dt_a, dt_b, b, parts, work)
            D[k] = d
            U0[k] = un
            AD[k] = acc_d
            AU[k] = acc_u
            AE[k] = acc_e
        return D, U0, AD, AU, AE

    @wp.func
    def images_store(first_image: int, D: rows_t, U0: rows_t, AD: rows_t, AU: rows_t, AE: vals_t, u: args.vec,
                     drho0: dtype, parts: Particles, work: StageWork):  # fmt: skip
        """Write the G images' stage values and their reset (u, drho0, eps_v = 0)."""
        for k in range(wp.static(G)):
            q = first_image + k
            store_work(q, U0[k], AD[k], AU[k], AE[k], work)
            parts.d[q] = D[k]
            parts.u[q] = u
            parts.drho0[q] = drho0
            parts.eps_v[q] = dtype(0.0)

    @wp.kernel(module="unique", enable_backward=False)
    def rk_stage_update_open(dt_a: dtype, dt_b: dtype, b: dtype, parts: Particles, work: StageWork, lat: Lattice,
                             inflow: Inflow, t_offset: wp.float64, clock: wp.array(dtype=wp.float64)):  # fmt: skip
        p = wp.tid()
        i = p % lat.n[0]
        nx_fluid = inflow.nx_fluid
        if i < G or i >= G + nx_fluid:
            return  # an image: its row's source node advances and resets it
        inlet = i == G
        outlet = i == G + nx_fluid - 1
        if not inlet and not outlet:
            stage_update(p, dt_a, dt_b, b, parts, work)
            return
        # a row end: every load before any store
        d, u, eps_v, un, acc_d, acc_u, acc_e = stage_values(p, dt_a, dt_b, b, parts, work)
        t = dtype(clock[0] + t_offset)
        row0 = p - i  # index of (0, j, k)
        if inlet:
            D, U0, AD, AU, AE = images_stage(row0, dt_a, dt_b, b, parts, work)
            ui, rhoi = inlet_image(inflow, t, parts.drho0[p], eps_v)
            if outlet:  # one fluid node per row: its outflow images read before the inflow's are written
                Do, U0o, ADo, AUo, AEo = images_stage(p + 1, dt_a, dt_b, b, parts, work)
                uo, rhoo = outlet_image(inflow, t, u)
                images_store(p + 1, Do, U0o, ADo, AUo, AEo, uo, rhoo, parts, work)
            images_store(row0, D, U0, AD, AU, AE, ui, rhoi, parts, work)
        else:
            D, U0, AD, AU, AE = images_stage(p + 1, dt_a, dt_b, b, parts, work)
            uo, rhoo = outlet_image(inflow, t, u)
            images_store(p + 1, D, U0, AD, AU, AE, uo, rhoo, parts, work)
        store_work(p, un, acc_d, acc_u, acc_e, work)
        parts.d[p] = d
        parts.u[p] = u
        parts.eps_v[p] = eps_v

    return rk_stage_update_open
