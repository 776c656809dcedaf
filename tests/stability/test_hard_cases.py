"""Small CPU versions of the hard cases (warp_rsph/hardcases.py). Each case returns its measurements with bounds
derived from the case's physics (see each function's docstring); a test fails if any bound fails or the blow-up
guard stopped the run. benchmarks/stability_gpu.py runs the same cases finer and longer."""

import warnings

import pytest

from warp_rsph import hardcases as hc
from warp_rsph import load_scene
from warp_rsph.scene import StabilityWarning


def assert_case(result: hc.CaseResult) -> None:
    assert result.error is None, result.report()
    assert result.checks, "a case must check something"
    failed = [str(c) for c in result.checks if not c.ok]
    assert not failed, result.report()


def test_impulsively_started_cylinder():
    """Re = 100 cylinder, 6 points per diameter, 8 x 4 box, the stream switched on at t = 0 without a ramp, to t = 3:
    speed < 3 U, |rho - rho0| < 2 Mach rho0, enclosed fluid at rest, 0 < mean C_D < 3 (1 - d/H)^-2, C_L ~ 0."""
    r = hc.impulsive_cylinder(cells_per_diameter=6, reynolds=100.0, t_end=3.0, device="cpu")
    assert_case(r)
    assert r.numbers["cd_max"] > r.numbers["cd_mean"]  # the impulsive start shows as a drag peak


@pytest.mark.parametrize("mach", [0.3, 0.5])
def test_taylor_green_at_high_mach(mach):
    """Mach 0.3 and 0.5 on 32^2 to t = 1: energy never grows, density within rho0 (1 +- Mach^2), mass exact."""
    assert_case(hc.taylor_green_mach(mach=mach, cells=32, t_end=1.0, device="cpu"))


def test_strong_pressure_pulse_at_mach_04():
    """A 20% density pulse at Mach 0.4 (32^2, t = 1, four transits of the box): energy never grows, speed below the
    simple-wave bound c0 ln(1 + A), momentum zero and mass exact to rounding."""
    assert_case(hc.pressure_pulse(mach=0.4, amplitude=0.2, cells=32, t_end=1.0, device="cpu"))


@pytest.mark.parametrize("integrator", ["rk2", "rk4"])
def test_very_low_reynolds(integrator):
    """Re = 0.01 on 16^2 and 32^2: the viscous limit sets dt, the energy decays monotonically, and the decay rate
    converges at second order."""
    assert_case(hc.low_reynolds(reynolds=0.01, cells=(16, 32), integrator=integrator, device="cpu"))


def test_viscous_limit_is_real():
    """A fixed dt 4x the viscous limit (allowed only with unsafe) blows up and the guard stops it; the limit itself
    runs the same steps without."""
    over = hc.viscous_limit_probe(factor=4.0, steps=400, device="cpu")
    assert over.error is not None and "runaway energy" in over.error, over.report()
    at = hc.viscous_limit_probe(factor=1.0, steps=400, device="cpu")
    assert at.error is None, at.report()


def test_rapidly_translating_body():
    """A cylinder (d = 8 h) started impulsively at U_b = 3 U (flow Mach 0.3) through fluid at rest, over half the
    box: interior moves with the body, momentum balance, density and speed bounded, force finite."""
    r = hc.translating_body(cells=32, body_speed=3.0, t_end=0.15, device="cpu")
    assert_case(r)


def test_long_periodic_run():
    """15000 steps of the 16^2 Taylor-Green vortex (Re = 100, Mach 0.2, m4p, acoustic cell Reynolds number 31, t = 39):
    the kinetic energy never grows (beyond round-off noise), mass exact, momentum zero."""
    r = hc.long_periodic(steps=15000, cells=16, reynolds=100.0, mach=0.2, device="cpu")
    assert_case(r)
    assert r.steps == 15000
    assert r.numbers["kinetic_energy_ratio"] < 1e-20  # it really decayed, through 20 orders of magnitude


@pytest.mark.parametrize("remesh, neighbours", [("m4p", "lattice"), ("m4p-eq17", "lattice"), ("m4p", "hashgrid")])
def test_strongly_disordered_start(remesh, neighbours):
    """Particles displaced by up to 0.35 h per axis before the first step: one remeshing restores the lattice with
    mass and momentum conserved (m4p), and the run stays within the disorder's sampling error of the ordered run."""
    assert_case(hc.disordered_start(cells=16, amplitude=0.35, remesh=remesh, neighbours=neighbours, device="cpu"))


def test_disordered_lattice_and_hashgrid_agree():
    """The lattice offset table covers the disordered pairs: both neighbour paths give the same run to rounding."""
    a = hc.disordered_start(cells=16, amplitude=0.35, neighbours="lattice", t_end=0.02, device="cpu")
    b = hc.disordered_start(cells=16, amplitude=0.35, neighbours="hashgrid", t_end=0.02, device="cpu")
    assert abs(a.numbers["diff_to_ordered"] - b.numbers["diff_to_ordered"]) < 1e-12


def test_float32_drift_is_bounded_at_low_mach():
    """float32 against float64 at Mach 0.01 (16^2, Eq. 17 remeshing, 1616 steps): velocity, density and mass drifts
    stay below the coherent accumulation of one rounding per operation and step, i.e. float32 rounding is not
    amplified (the low-Mach trap of differencing full densities would exceed it tens of times)."""
    r = hc.precision_drift(cells=16, mach=0.01, t_end=0.25, device="cpu")
    assert_case(r)
    assert r.numbers["du_final"] > 0.0  # the two precisions do differ: the check is not vacuous


def test_a_check_can_fail():
    """The checks are live: a bound that the measurement exceeds fails, and NaN fails."""
    assert not hc.Check("x", 2.0, 1.0).ok and not hc.Check("x", float("nan"), 1.0).ok
    assert not hc.Check("x", float("nan"), 1.0, ">=").ok and hc.Check("x", 1.0, 1.0).ok
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = hc.taylor_green_mach(mach=0.5, cells=16, t_end=0.05, device="cpu")
    r.checks.append(hc.Check("impossible", 1.0, 0.0))
    assert not r.ok


def test_rapidly_rotating_body():
    """A cylinder (d = 12 h) spun up impulsively to a surface speed of 3 U (flow Mach 0.3) in fluid at rest: the
    interior turns rigidly, no net force, mass exact, density and speed bounded."""
    r = hc.rotating_body(cells=32, surface_speed=3.0, t_end=0.1, device="cpu")
    assert_case(r)


def test_swimmer_at_twice_the_tail_beat_frequency():
    """The coupled 2D swimmer at T / 2 (h = 1/64): finite, mass conserved, speeds bounded by its deformation."""
    r = hc.fast_swimmer(period=0.5, t_end=0.1, device="cpu")
    assert_case(r)


def test_swimmer_needs_a_filter_and_the_body_masked_one_suffices():
    """The coarse 2D swimmer (h = 1/32 in a 2 x 1 box, the paper's kinematics): without a filter it blows up
    (measured at t = 1.89); with the filter masked off the body's band (effects.filter_body_band = 2, every 100 steps)
    it stays finite to t = 2.5, its mass within 5e-3 (measured 1.7e-3; Eq. 17 remeshing is not exactly conservative)
    and its fastest particle below twice the tail's peak speed 2 pi A / T (A = 0.125 L; measured 1.27 against 1.57)."""
    import numpy as np

    import warp_rsph as wr
    from warp_rsph.guard import BlowUpError

    base = wr.load_scene("swimmer-2d").replace(**{
        "domain.cells": [64, 32], "domain.length": [2.0, 1.0], "bodies.0.center": [1.0, 0.5], "time.t_end": 2.5,
        "output.diagnostics_every": 50,
    })  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(BlowUpError):
            wr.Simulation(base.replace(**{"effects.filter_every": None}), device="cpu").run()
        sim = wr.Simulation(base.replace(**{"effects.filter_body_band": 2.0}), device="cpu")
        sim.run()
    h = sim.history_arrays()
    assert sim.time >= 2.5 - 1e-9 and h["nonfinite"].max() == 0
    m = h["mass"]
    assert np.abs(m / m[0] - 1.0).max() < 5e-3
    tail_speed = 2.0 * np.pi * 1.0 * 0.125
    assert h["max_speed"].max() < 2.0 * tail_speed, h["max_speed"].max()


GHOST_REMESH = {"body_coupling": "ghost", "remesh": "lambda42-eq17", "ghost_remesh": True}


GHOST_REMESH_BODY = {**GHOST_REMESH, "ghost_remesh_displacement": "body"}


@pytest.mark.parametrize("numerics, cells", [(GHOST_REMESH, 12), (GHOST_REMESH_BODY, 9)],
                         ids=["ghost-d12h", "body-d9h"])  # fmt: skip
def test_impulsively_started_cylinder_with_the_ghost_remesh_configuration(numerics, cells):
    """The impulsive cylinder of the first test with the ghost coupling, Lambda_{4,2} remeshing and the carried ghosts
    at d = 12 h (U h / nu = 8.3, below the warning's 9.1): the same bounds on the fluid (measured: speed 1.94 U,
    |drho| 0.125 rho0, C_D 1.59), no warning; the enclosed particles carry the fluid's continuation (10.9 U). With
    the carried ghosts moved with the body (numerics.ghost_remesh_displacement = "body") the same holds at d = 9 h
    (11.1, the warning's limit for it), where the ghost displacement blew up at t = 0.61 (fluid speed 2.21 U)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", StabilityWarning)
        r = hc.impulsive_cylinder(cells_per_diameter=cells, reynolds=100.0, t_end=3.0, numerics=numerics, device="cpu")
    assert_case(r)
    assert r.numbers["max_fluid_speed"] < 2.5 and r.numbers["enclosed_speed"] > 2.0, r.numbers


@pytest.mark.parametrize("numerics, cells, cell_re",
                         [({"body_coupling": "ghost"}, 6, "16.7"), (GHOST_REMESH, 9, "11.1")],
                         ids=["ghost-d6h", "ghost-remesh-d9h"])  # fmt: skip
def test_the_ghost_couplings_coarse_lattice_warning_is_real(numerics, cells, cell_re):
    """Where the scene warns for the ghost coupling's cell Reynolds number (warp_rsph.scene.GHOST_MAX_CELL_RE,
    GHOST_REMESH_MAX_CELL_RE), the impulsive cylinder at Re 100 blows up and the guard stops it (measured: t = 1.94
    at d = 6 h, t = 0.61 at d = 9 h with the carried ghosts; benchmarks/ghost_coarse_lattices.py)."""
    with pytest.warns(StabilityWarning, match=f"U h / nu = {cell_re}"):
        r = hc.impulsive_cylinder(cells_per_diameter=cells, reynolds=100.0, t_end=3.0, numerics=numerics,
                                  device="cpu")  # fmt: skip
    assert r.error is not None and "blow-up" in r.error, r.report()


def test_the_ghost_couplings_warning_starts_above_the_cell_reynolds_numbers_that_held():
    """The cylinder scene at Re 100 with the ghost coupling: no warning at d = 7 h (U h / nu 14.3) and one at 6 h
    (16.7); with Lambda_{4,2} remeshing none at 9 h (11.1) and one at 8 h (12.5); with numerics.ghost_remesh too
    none at 11 h (9.09) and one at 10 h (10), and with its displacement "body" none at 9 h and one at 8 h. The direct
    forcing gets none."""
    def warned(per_d, **numerics):
        scene = load_scene("cylinder").replace(**{"domain.cells": [30 * per_d, 15 * per_d],
                                                  **{f"numerics.{k}": v for k, v in numerics.items()}})  # fmt: skip
        return any("cell Reynolds number" in w for w in scene.stability_warnings())

    assert not warned(7, body_coupling="ghost") and warned(6, body_coupling="ghost")
    lambda42 = {"body_coupling": "ghost", "remesh": "lambda42-eq17"}
    assert not warned(9, **lambda42) and warned(8, **lambda42)
    assert not warned(11, **GHOST_REMESH) and warned(10, **GHOST_REMESH)
    assert not warned(9, **GHOST_REMESH_BODY) and warned(8, **GHOST_REMESH_BODY)
    assert not warned(4)
