"""The first RK stage on the node stencil (kernels/sph.py, NodeStencil) against the general passes, and the launches
of one step.

Right after remeshing every particle sits on its node with volume h^d, so the pair weights, the correction matrix
and the PSE moment are constants of the offset table. The stencil is made by the general pass's own functions and
sums (same operations, same order), and every term the passes add is the general one's: w_q = 1 + eps_v = 1
multiplies exactly, a neighbour's density perturbation (drho0 - rho0 eps_v) / (1 + eps_v) is drho0 exactly, and the
offsets beyond the support that the stencil skips add exact zeros. So on the CPU the asserted difference is none at
all (bit for bit), in float64 and float32.
"""

import numpy as np
import pytest
import warp as wp
from warp_rsph.kernels.sph import sph_kernels

import warp_rsph as wr


def tg(dim: int, n: int, **changes) -> wr.Scene:
    scene = wr.load_scene("taylor-green" if dim == 2 else "taylor-green-3d")
    return scene.replace(**{"domain.cells": [n] * dim, **changes})


def cylinder() -> wr.Scene:
    """Inflow / outflow image layers, a sponge and a body with its level set and ghost density."""
    return wr.load_scene("cylinder").replace(**{"domain.cells": [96, 48], "domain.length": [7.5, 3.75],
                                                "bodies.0.center": [2.0, 1.875], "bodies.0.diameter": 0.5})  # fmt: skip


def walls() -> wr.Scene:
    """The viscous stencil reflected across lattice-aligned walls."""
    return wr.load_scene("poiseuille").replace(**{"numerics.wall_reflection": True})


SCENES = {
    "2d": lambda: tg(2, 24),
    "3d": lambda: tg(3, 12),
    "2d wide kernel": lambda: tg(2, 24, **{"numerics.kernel_width": 1.2}),  # offsets beyond the support skipped
    "cylinder": cylinder,
    "walls": walls,
}


def stage_one(sim: wr.Simulation, on_nodes: bool):
    sv = sim.solver
    sv.eval_divergence(on_nodes=on_nodes)
    sv.eval_momentum_rhs(on_nodes=on_nodes)
    return sv.div_u.numpy().copy(), sv.dudt.numpy().copy()


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("name", list(SCENES))
def test_node_stencil_gives_the_general_passes_bit_for_bit(name, precision):
    """After a step (remeshed: the images reset, the level set and ghost density made) and with a random velocity
    and density perturbation, the first stage's div u and du/dt are the general passes' to the last bit."""
    sim = wr.Simulation(SCENES[name](), device="cpu", precision=precision, unsafe=True)
    sim.step(1)
    s = sim.state
    assert s.on_nodes and np.all(s.d.numpy() == 0.0) and np.all(s.eps_v.numpy() == 0.0)
    rng = np.random.default_rng(3)
    s.set(u=rng.normal(size=(s.count, s.lattice.dim)), drho0=1e-2 * rng.normal(size=s.count))
    general, stencil = stage_one(sim, False), stage_one(sim, True)
    assert np.abs(general[1]).max() > 0.0
    for a, b in zip(general, stencil, strict=True):
        np.testing.assert_array_equal(a, b)
    st = sim.solver.node_stencil()
    if name == "2d wide kernel":  # |o| = 3 lies on the support's edge (s = 2.5): zero weight, skipped
        assert st.offsets.shape[0] < sim.solver.offsets.shape[0]


def test_a_displaced_state_steps_on_the_general_passes():
    """state.set with a displacement clears on_nodes: the step then runs the general passes in both stages, with
    the same result as a solver that never uses the stencil; the remeshing sets on_nodes again."""
    runs = []
    for stencil in (True, False):
        sim = wr.Simulation(tg(2, 24), device="cpu", precision="float64")
        rng = np.random.default_rng(5)
        sim.state.set(d=0.1 * sim.state.lattice.h * rng.uniform(-1, 1, (sim.state.count, 2)))
        if not stencil:
            sim.solver.stage_on_nodes = lambda stage: False
        assert not sim.state.on_nodes
        sim.step(1)
        runs.append(sim.state.u.numpy())
        assert sim.state.on_nodes
        counts = sim.solver.launch_counts
        assert counts["eval_divergence"] == 2 and "eval_divergence_on_nodes" not in counts
    np.testing.assert_array_equal(runs[0], runs[1])


def step_counts(scene: wr.Scene) -> dict:
    sim = wr.Simulation(scene, device="cpu", unsafe=True)
    sim.step(1)
    sim.solver.launch_counts.clear()
    sim.step(1)
    return dict(sim.solver.launch_counts)


def test_launches_per_step():
    """The launches of one step: the first stage on the node stencil (one launch each, like the general passes),
    nothing an effect the scene does not enable would need."""
    periodic = step_counts(tg(2, 24))
    assert periodic == {"eval_divergence_on_nodes": 1, "eval_momentum_rhs_on_nodes": 1, "eval_divergence": 1,
                        "eval_momentum_rhs": 1, "rk_stage_update": 2, "remesh_scatter_m4p": 1,
                        "remesh_finalize": 1}, periodic  # fmt: skip
    assert sum(periodic.values()) == 8
    # RK4, inflow / outflow images after every stage (in the stage update's launch) and the remeshing, a fixed
    # cylinder (2 IB passes per stage); the scatter advances the clock
    body_open = step_counts(cylinder())
    assert body_open == {"eval_divergence_on_nodes": 1, "eval_momentum_rhs_on_nodes": 1, "eval_divergence": 3,
                         "eval_momentum_rhs": 3, "ib_interior": 8, "ib_interpolate": 8, "ib_spread": 8,
                         "rk_stage_update_open": 4, "apply_open_boundary": 1, "remesh_scatter_m4p": 1,
                         "remesh_finalize": 1, "ghost_density": 1}, body_open  # fmt: skip
    assert sum(body_open.values()) == 40
    # a body in the periodic box, RK2: no image layers, no clock
    body = step_counts(tg(2, 32, **{"bodies": [{"kind": "cylinder", "center": [0.5, 0.5], "diameter": 0.25}],
                                     "initial.kind": "rest"}))  # fmt: skip
    assert body == {"eval_divergence_on_nodes": 1, "eval_momentum_rhs_on_nodes": 1, "eval_divergence": 1,
                    "eval_momentum_rhs": 1, "ib_interior": 4, "ib_interpolate": 4, "ib_spread": 4,
                    "rk_stage_update": 2, "remesh_scatter_m4p": 1, "remesh_finalize": 1,
                    "ghost_density": 1}, body  # fmt: skip
    assert sum(body.values()) == 21


def test_cpu_launch_replay_matches_plain_launches():
    """Solver.launch replays packed CPU launches (the same arguments as an earlier launch): a run with replays off
    gives the same state bit for bit, and a changed time step is a new launch, not a stale replay."""
    out = []
    for replay in (True, False):
        sim = wr.Simulation(tg(2, 24), device="cpu", precision="float64")
        if not replay:
            sim.solver._replays = None
        sim.step(3)
        sim.dt *= 0.5
        sim.step(2)
        out.append((sim.state.u.numpy(), sim.state.drho0.numpy()))
        if replay:
            assert len(sim.solver._replays) > 0
    for a, b in zip(*out, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("name", ["2d", "3d", "cylinder", "walls"])
def test_momentum_pass_reusing_the_divergence_sums_is_bit_identical(name):
    """On the CPU eval_momentum_rhs reads the B and density perturbations that eval_divergence kept (reuse_sums):
    on displaced particles with non-uniform volumes du/dt is, to the last bit, that of the pass forming them again."""
    sim = wr.Simulation(SCENES[name](), device="cpu", precision="float64", unsafe=True)
    sim.step(1)
    sv, s = sim.solver, sim.state
    assert sv.reuse_sums and sv.pair_B.shape[0] == s.count
    rng = np.random.default_rng(7)
    s.set(d=0.1 * s.lattice.h * rng.uniform(-1, 1, (s.count, s.lattice.dim)), eps_v=rng.uniform(-0.05, 0.05, s.count),
          u=rng.normal(size=(s.count, s.lattice.dim)), drho0=1e-2 * rng.normal(size=s.count))  # fmt: skip
    sv.eval_divergence()
    sv.eval_momentum_rhs()
    reused = sv.dudt.numpy().copy()
    formed = sph_kernels(s.lattice.dim, sv.dtype, sv.neighbours, sv.terms, False)
    args = [sv.lattice_args(), sv.particle_args(u=sv.operator_velocity()), sv.momentum_args()]
    wp.launch(formed.eval_momentum_rhs, dim=s.count, inputs=args, device="cpu")
    assert np.abs(reused).max() > 0.0
    np.testing.assert_array_equal(reused, sv.dudt.numpy())


@pytest.mark.parametrize("integrator", ["rk2", "rk4", "euler"])
def test_fused_stage_update_with_the_images_is_bit_identical(integrator):
    """With inflow / outflow the stage update and the image reset are one launch (rk_stage_update_open): two steps
    from a perturbed state give, to the last bit, the state of rk_stage_update followed by apply_open_boundary."""
    runs = []
    for fused in (True, False):
        sim = wr.Simulation(cylinder().replace(**{"time.integrator": integrator}), device="cpu", precision="float64",
                            unsafe=True)  # fmt: skip
        sv, s = sim.solver, sim.state
        rng = np.random.default_rng(11)
        s.set(u=0.1 * rng.normal(size=(s.count, 2)) + [1.0, 0.0], drho0=1e-3 * rng.normal(size=s.count))
        if not fused:
            tab = sv.tableau

            def separate(stage, dt, sv=sv, tab=tab):
                sv.rk_stage_update(stage, dt)
                sv.open_x.apply((tab.a[stage] if stage < tab.stages - 1 else 1.0) * dt)

            sv.open_x.stage_update = separate
        sim.step(2)
        counts = sv.launch_counts
        assert (counts["rk_stage_update_open"] > 0) == fused and (counts["rk_stage_update"] > 0) != fused
        runs.append([a.numpy() for a in sim.carried_arrays().values()])
    assert np.abs(runs[0][1]).max() > 0.0
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)


def reference_open_stage(dim: int, dtype, *, first: bool, last: bool, accumulate: bool):
    """The open-boundary stage update as it was written first: the first (last) fluid node of each row advances
    itself, then its row's images one after another, then resets them one after another from its stored values."""
    from warp_rsph.kernels.arguments import pass_structs
    from warp_rsph.kernels.integrate import rk_increment_func
    from warp_rsph.kernels.sph import pair_funcs

    args = pass_structs(dim, dtype)
    Lattice, Particles, StageWork, Inflow, vec = args.Lattice, args.Particles, args.StageWork, args.Inflow, args.vec
    rk = rk_increment_func(first=first, last=last, accumulate=accumulate)
    reads_acc = accumulate and not (first and not last)
    pf = pair_funcs(dim, dtype)

    @wp.func
    def stage_update(p: int, dt_a: dtype, dt_b: dtype, b: dtype, parts: Particles, work: StageWork):
        kd = parts.u[p]
        ku = work.dudt[p]
        ke = (dtype(1.0) + parts.eps_v[p]) * work.div_u[p]
        un = kd
        if wp.static(first):
            if wp.static(not last):
                work.u0[p] = un
        else:
            un = work.u0[p]
        acc_d = vec()
        acc_u = vec()
        acc_e = dtype(0.0)
        if wp.static(reads_acc):
            acc_d = work.acc_d[p]
            acc_u = work.acc_u[p]
            acc_e = work.acc_e[p]
        inc_d, acc_d = rk(acc_d, kd, b, dt_b, dt_a)
        inc_u, acc_u = rk(acc_u, ku, b, dt_b, dt_a)
        inc_e, acc_e = rk(acc_e, ke, b, dt_b, dt_a)
        if wp.static(accumulate and not last):
            work.acc_d[p] = acc_d
            work.acc_u[p] = acc_u
            work.acc_e[p] = acc_e
        parts.d[p] = inc_d
        parts.u[p] = un + inc_u
        parts.eps_v[p] = inc_e

    @wp.func
    def reset_image(lat: Lattice, inflow: Inflow, t_offset: wp.float64, clock: wp.array(dtype=wp.float64),
                    parts: Particles, row: int, slot: int):  # fmt: skip
        n = lat.n
        layers, nx_fluid, inflow_u, ramp_time = inflow.layers, inflow.nx_fluid, inflow.inflow_u, inflow.ramp_time
        perturbation, perturbation_period = inflow.perturbation, inflow.perturbation_period
        rho0, c0 = inflow.rho0, inflow.c0
        u, drho0, eps_v = parts.u, parts.drho0, parts.eps_v
        base = row * n[0]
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
    def reference_stage_open(dt_a: dtype, dt_b: dtype, b: dtype, parts: Particles, work: StageWork, lat: Lattice,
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

    return reference_stage_open


@pytest.mark.parametrize("precision", ["float64", "float32"])
@pytest.mark.parametrize("integrator", ["rk4", "rk2"])
def test_open_stage_update_gives_the_serial_image_chain_bit_for_bit(integrator, precision):
    """rk_stage_update_open (each row end reads its own and its images' values first, then writes them all) against
    the kernel it replaced (the row end advancing and resetting its images one after another): from one random
    state and stage work, inside the inflow's ramp and perturbation, every stage gives the same particles and stage
    work to the last bit."""
    sim = wr.Simulation(cylinder().replace(**{"time.integrator": integrator}), device="cpu", precision=precision,
                        unsafe=True)  # fmt: skip
    sv, s, ob = sim.solver, sim.state, sim.solver.open_x
    tab, n, dim = sv.tableau, s.count, s.lattice.dim
    b = sim.scene.boundaries
    t0 = 0.3 * b.ramp_time
    assert ob.layers >= 2 and t0 < b.ramp_time and t0 < b.perturbation_until
    ob.set_time(t0)
    rng = np.random.default_rng(5)
    arrays = {"d": s.d, "u": s.u, "drho0": s.drho0, "eps_v": s.eps_v, "div_u": sv.div_u, "dudt": sv.dudt,
              "u0": sv.u0, "acc_d": sv.acc_d, "acc_u": sv.acc_u, "acc_e": sv.acc_e}  # fmt: skip
    for name, a in arrays.items():
        if a.shape[0] == n:
            shape = (n, dim) if a.dtype != sv.dtype else (n,)
            a.assign((1.0 if name == "u" else 1e-2) * rng.normal(size=shape).astype(a.numpy().dtype))
    dt = sim.dt
    for stage in range(tab.stages):
        last = stage == tab.stages - 1
        before = {k: a.numpy().copy() for k, a in arrays.items()}
        ob.stage_update(stage, dt)
        new = {k: a.numpy().copy() for k, a in arrays.items()}
        for k, a in arrays.items():
            a.assign(before[k])
        ref = reference_open_stage(dim, sv.dtype, first=stage == 0, last=last, accumulate=tab.needs_accumulator)
        wp.launch(ref, dim=n, device="cpu",
                  inputs=[sv.dtype((0.0 if last else tab.a[stage]) * dt), sv.dtype(dt), sv.dtype(tab.b[stage]),
                          sv.particle_args(), sv.work_args(), sv.lattice_args(), ob.inflow,
                          wp.float64((1.0 if last else tab.a[stage]) * dt), ob.clock])  # fmt: skip
        for k, a in arrays.items():
            np.testing.assert_array_equal(new[k], a.numpy(), err_msg=f"{k} after stage {stage}")
        assert np.any(new["u"] != before["u"]) and np.any(new["d"] != before["d"])
    g, nx = ob.layers, s.lattice.cells[0]
    u = s.u.numpy().reshape(-1, nx, dim)
    assert np.all(u[:, :g, 1] != 0.0)  # the inlet's perturbation is on
    np.testing.assert_array_equal(u[:, -g:], np.repeat(u[:, -g - 1:-g], g, axis=1))  # outflow: the last node's u
