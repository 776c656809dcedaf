"""Whole-step tests: Taylor-Green convergence and decay, conservation, effects, devices."""

import math

import numpy as np
import pytest

import warp_rsph as wr


def tg2d(cells: int, **overrides) -> wr.Scene:
    return wr.load_scene("taylor-green").replace(**{"domain.cells": [cells, cells], **overrides})


def decay_rate(sim: wr.Simulation) -> float:
    """Fitted d ln E / dt over the recorded history."""
    h = sim.history_arrays()
    return float(np.polyfit(h["time"], np.log(h["kinetic_energy"]), 1)[0])


@pytest.fixture(scope="module")
def tg_runs():
    """2D Taylor-Green, Re = 100, t = 0.2, at 16^2, 32^2, 64^2 (float64, CPU, plain M4' remeshing).

    Mach 0.05 puts the compressibility error (~M^2 with a small constant, the initial density carrying the
    incompressible pressure) and the RK2 error (dt ~ M h) well below the O(h^2) spatial error at these
    resolutions: test_tg_spatial_error_dominates checks it at the finest one.
    """
    runs = {}
    for n in (16, 32, 64):
        sim = wr.Simulation(tg2d(n), device="cpu", precision="float64")
        sim.run()
        runs[n] = sim
    return runs


def test_tg_converges_second_order(tg_runs):
    ns = sorted(tg_runs)
    errors = [wr.taylor_green_error(tg_runs[n]) for n in ns]
    order = np.polyfit(np.log(ns), -np.log(errors), 1)[0]
    assert order >= 1.8, f"observed order {order:.2f}, errors {errors}"
    assert errors[-1] < 1e-3


def test_tg_spatial_error_dominates(tg_runs):
    """Halving dt or Mach at the finest resolution changes the error by far less than halving h does."""
    base = wr.taylor_green_error(tg_runs[64])
    coarse = wr.taylor_green_error(tg_runs[32])
    sim = wr.Simulation(tg2d(64, **{"fluid.mach": 0.025}), device="cpu", precision="float64")
    sim.run()
    half_mach = wr.taylor_green_error(sim)
    assert abs(half_mach - base) < 0.2 * (coarse - base), (base, half_mach, coarse)


def test_tg_mass_conserved(tg_runs):
    for n, sim in tg_runs.items():
        m = sim.history_arrays()["mass"]
        drift = np.max(np.abs(m - m[0])) / m[0]
        assert drift < 1e-12, f"{n}^2: relative mass drift {drift:.2e}"


def test_tg_energy_decay_rate(tg_runs):
    """Kinetic energy decays within 1% of the exact rate -4 k^2 nu at the finest resolution."""
    sim = tg_runs[64]
    nu = sim.scene.fluid.kinematic_viscosity
    exact = -4.0 * (2.0 * math.pi) ** 2 * nu
    rate = decay_rate(sim)
    assert abs(rate / exact - 1.0) < 0.01, f"rate {rate:.5f}, exact {exact:.5f}"


def test_tg_momentum_stays_zero(tg_runs):
    mom = tg_runs[64].history_arrays()["momentum"]
    assert np.max(np.abs(mom)) < 1e-12


def test_tg3d_low_re_decay_rate():
    """3D Taylor-Green at Re = 5: kinetic energy decays within 2% of the viscous rate -6 k^2 nu."""
    scene = wr.load_scene("taylor-green-3d").replace(
        **{"domain.cells": [24, 24, 24], "fluid.reynolds": 5.0, "fluid.mach": 0.1, "time.t_end": 0.02,
           "output.diagnostics_every": 5}  # fmt: skip
    )
    sim = wr.Simulation(scene, device="cpu", precision="float64")
    sim.run()
    nu = scene.fluid.kinematic_viscosity
    exact = -6.0 * (2.0 * math.pi) ** 2 * nu
    rate = decay_rate(sim)
    assert abs(rate / exact - 1.0) < 0.02, f"rate {rate:.4f}, exact {exact:.4f}"
    m = sim.history_arrays()["mass"]
    assert abs(m[-1] - m[0]) / m[0] < 1e-12


@pytest.mark.parametrize("dim", [2, 3])
def test_uniform_flow_is_preserved(device, dim):
    """Galilean invariance: a uniform flow stays uniform, density stays rho0, mass and momentum are conserved."""
    vel = [0.3, -0.2, 0.1][:dim]
    scene = wr.load_scene("taylor-green" if dim == 2 else "taylor-green-3d").replace(
        **{"domain.cells": [12] * dim, "initial.kind": "uniform", "initial.velocity": vel}
    )
    sim = wr.Simulation(scene, device=device, precision="float64")
    sim.step(5)
    np.testing.assert_allclose(sim.velocities(), np.broadcast_to(vel, (scene.domain.particle_count, dim)),
                               rtol=0, atol=1e-13)  # fmt: skip
    np.testing.assert_allclose(sim.densities(), 1.0, rtol=0, atol=1e-13)


def test_body_force_accelerates_uniformly(device):
    """A fluid at rest under a constant body force g has u = g t exactly and unchanged density."""
    g = [0.5, -1.0]
    scene = tg2d(12, **{"initial.kind": "rest", "effects.body_force": g})
    sim = wr.Simulation(scene, device=device, precision="float64")
    sim.step(4)
    np.testing.assert_allclose(sim.velocities(), np.broadcast_to(np.multiply(g, sim.time), (144, 2)), atol=1e-13)
    tot = sim.totals()
    np.testing.assert_allclose(tot["momentum"], np.multiply(g, sim.time) * tot["mass"], rtol=1e-12)


def test_viscous_energy_decays_monotonically(tg_runs):
    for n, sim in tg_runs.items():
        h = sim.history_arrays()
        e = h["kinetic_energy"] + h["acoustic_energy"]
        assert np.all(np.diff(e) < 0.0), f"{n}^2: total energy grew in a viscous run"


def test_inviscid_energy_drift_is_small_and_converges():
    """Without viscosity the total energy (kinetic + acoustic) should stay constant. It drifts upwards by a
    truncation error that shrinks faster than h^2 (see docs/method.md, known limits). Assert the drift at
    t = 0.1 is below 2e-4 relative at 32^2 and shrinks at
    least fourfold at 64^2."""
    drifts = []
    for n in (32, 64):
        scene = tg2d(n, **{"effects.viscosity": False, "time.t_end": 0.1, "time.integrator": "rk4",
                           "output.diagnostics_every": 1000})  # fmt: skip
        sim = wr.Simulation(scene, device="cpu", precision="float64")
        sim.run()
        h = sim.history_arrays()
        e = h["kinetic_energy"] + h["acoustic_energy"]
        drifts.append(abs(e[-1] - e[0]) / e[0])
    assert drifts[0] < 2e-4, drifts
    assert drifts[1] < drifts[0] / 4.0, drifts


def test_effects_off_launch_and_allocate_nothing(generated_code):
    """An inviscid scene without body force: neither term is in the compiled code, no extra launch, and
    hashgrid / stage-accumulator / Eq. 17 arrays exist only when the scene asks for them."""
    sim = wr.Simulation(tg2d(16, **{"effects.viscosity": False}), device="cpu")
    sim.step(1)
    counts = dict(sim.solver.launch_counts)
    assert counts == {"eval_divergence_on_nodes": 1, "eval_momentum_rhs_on_nodes": 1, "eval_divergence": 1,
                      "eval_momentum_rhs": 1, "rk_stage_update": 2, "remesh_scatter_m4p": 1,
                      "remesh_finalize": 1}, counts  # fmt: skip
    src, body = generated_code(sim.solver.sph.eval_momentum_rhs)
    assert not any("eta_profile" in ln for ln in src)
    assert [ln for ln in src if ").body_force" in ln] == []  # the struct's field is never read
    # the variants with the effects on do contain them
    full = wr.Simulation(tg2d(16, **{"effects.body_force": [0.0, -1.0]}), device="cpu")
    full.step(1)
    src, body = generated_code(full.solver.sph.eval_momentum_rhs)
    assert any("eta_profile" in ln for ln in src)
    assert any(").body_force" in ln for ln in src)
    assert dict(full.solver.launch_counts) == counts  # fused: no launch of their own either
    # RK2 (midpoint) needs no stage accumulator, m4p no volume buffer, lattice path no hash grid
    s = sim.solver
    assert s.acc_d.capacity == 0 and s.acc_u.capacity == 0 and s.node_dvol.capacity == 0 and s.hash_grid is None
    rk4 = wr.Simulation(tg2d(16, **{"time.integrator": "rk4", "numerics.remesh": "m4p-eq17"}), device="cpu")
    assert rk4.solver.acc_u.capacity > 0 and rk4.solver.node_dvol.capacity > 0
    assert rk4.solver.allocated_bytes() > s.allocated_bytes()
    rk4.step(1)
    assert rk4.solver.launch_counts["rk_stage_update"] == 4 and rk4.solver.launch_counts["eval_divergence"] == 3
    hg = wr.Simulation(tg2d(16, **{"numerics.neighbours": "hashgrid"}), device="cpu")
    hg.step(1)
    assert hg.solver.launch_counts["hash_grid_build"] == 2


def test_lattice_and_hashgrid_steps_agree():
    """The two neighbour paths give the same step to rounding."""
    sims = []
    for nb in ("lattice", "hashgrid"):
        sim = wr.Simulation(tg2d(16, **{"numerics.neighbours": nb}), device="cpu", precision="float64")
        sim.step(3)
        sims.append(sim)
    np.testing.assert_allclose(sims[0].velocities(), sims[1].velocities(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(sims[0].densities(), sims[1].densities(), rtol=0, atol=1e-12)


def test_devices_and_precisions_agree(device):
    """float32 on this device matches a float64 CPU reference to float32 tolerance (diagnostics and fields)."""
    scene = tg2d(32, **{"time.t_end": 0.05})
    ref = wr.Simulation(scene, device="cpu", precision="float64")
    ref.run()
    sim = wr.Simulation(scene, device=device, precision="float32")
    sim.run()
    a, b = ref.history_arrays(), sim.history_arrays()
    np.testing.assert_allclose(b["kinetic_energy"], a["kinetic_energy"], rtol=2e-5)
    np.testing.assert_allclose(b["mass"], a["mass"], rtol=1e-6)
    np.testing.assert_allclose(sim.velocities(), ref.velocities(), rtol=0, atol=2e-5)
    # the density perturbation (~M^2) keeps its relative precision in float32
    dr_ref, dr = ref.densities() - 1.0, sim.densities() - 1.0
    assert np.max(np.abs(dr - dr_ref)) < 1e-3 * np.max(np.abs(dr_ref))


@pytest.mark.parametrize("integrator", ["euler", "rk2", "rk4"])
def test_rk_stage_updates_have_their_order(integrator):
    """The stage kernels integrate du/dt = -lam u, dx/dt = u and d eps/dt = (1 + eps) div at the scheme's order.

    The right-hand sides are set from the host between stages, so this isolates the tableau and its kernels
    from the spatial operators and from remeshing (which adds an O(dt) error of its own, see docs/method.md).
    """
    import warp as wp

    lam, div, t_end = 1.3, 0.7, 0.5
    sim = wr.Simulation(tg2d(8, **{"time.integrator": integrator, "initial.kind": "rest"}), device="cpu")
    solver, state = sim.solver, sim.state
    errors = []
    for steps in (8, 16, 32):
        dt = t_end / steps
        u0 = np.linspace(0.5, 1.5, state.count)
        u, x, e = u0.copy(), np.zeros_like(u0), np.zeros_like(u0)
        for _ in range(steps):
            state.set(u=np.stack([u, u], axis=1), d=np.zeros((state.count, 2)), eps_v=np.zeros(state.count))
            for stage in range(solver.tableau.stages):
                us = state.u.numpy()[:, 0]
                solver.dudt.assign(wp.array(np.stack([-lam * us, -lam * us], axis=1), dtype=state.vec))
                solver.div_u.fill_(div)
                solver.rk_stage_update(stage, dt)
            u = state.u.numpy()[:, 0]
            x = x + state.d.numpy()[:, 0]
            e = (1.0 + e) * (1.0 + state.eps_v.numpy()) - 1.0  # volume strains compose multiplicatively
        x_exact = u0 * (1.0 - np.exp(-lam * t_end)) / lam
        errors.append(max(np.abs(u - u0 * np.exp(-lam * t_end)).max(), np.abs(x - x_exact).max(),
                          np.abs(e - (np.exp(div * t_end) - 1.0)).max()))  # fmt: skip
    order = np.polyfit(np.log([8, 16, 32]), -np.log(errors), 1)[0]
    expected = solver.tableau.order
    assert abs(order - expected) < 0.25, f"{integrator}: observed order {order:.2f}, errors {errors}"


@pytest.mark.parametrize("amplitude", [1e-5, 9e-4, 1.1e-3, 0.2, 0.5, -0.3])
def test_acoustic_energy_is_the_exact_isothermal_energy(amplitude):
    """Simulation.totals' acoustic energy = c0^2 sum_p V_p rho0 ((1 + x) ln(1 + x) - x), x = rho_p / rho0 - 1, the
    internal energy of p = c0^2 (rho - rho0), on both sides of the kernel's switch to the series at |x| = 1e-3
    (the earlier x^2/2 - x^3/6 was 0.7% short at x = 0.2)."""
    sim = wr.Simulation(tg2d(16), device="cpu", precision="float64")
    n = sim.state.count
    rng = np.random.default_rng(3)
    x = amplitude * rng.uniform(0.5, 1.0, n)
    rho0 = sim.scene.fluid.density
    ev = rng.uniform(-0.05, 0.05, n)  # volumes off h^d: the density is the mass over the particle's volume
    sim.state.set(drho0=rho0 * ((1.0 + x) * (1.0 + ev) - 1.0), eps_v=ev)
    exact = sim.scene.fluid.sound_speed**2 * sim.state.lattice.h**2 * np.sum(
        (1.0 + ev) * rho0 * ((1.0 + x) * np.log1p(x) - x))
    assert sim.totals()["acoustic_energy"] == pytest.approx(exact, rel=1e-11)


def test_acoustic_energy_stays_finite_without_density():
    """A particle with no density left (rho <= 0, a blown-up state) keeps the total finite (the limit 1 at rho = 0,
    continued), so the guard reads a runaway energy rather than NaN."""
    sim = wr.Simulation(tg2d(16), device="cpu", precision="float64")
    drho = np.zeros(sim.state.count)
    drho[[3, 7]] = [-1.0, -1.5]  # rho = 0 and rho = -0.5 rho0
    sim.state.set(drho0=drho * sim.scene.fluid.density, eps_v=np.zeros(sim.state.count))
    e = sim.totals()["acoustic_energy"]
    unit = sim.scene.fluid.sound_speed**2 * sim.scene.fluid.density * sim.state.lattice.h**2
    assert e == pytest.approx(unit * (1.0 + 1.5), rel=1e-12)
