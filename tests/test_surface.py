"""Surface diagnostics of bodies: pressure coefficient, wall vorticity, Strouhal number."""

import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

import warp_rsph as wr
from warp_rsph.diagnostics import spectral_peaks, strouhal, surface_drag, surface_fields


def cylinder_sim():
    scene = wr.scene_from_dict({
        "domain": {"dim": 2, "cells": [32, 32]}, "initial": {"kind": "rest"}, "effects": {"ghost_density": False},
        "bodies": [{"kind": "cylinder", "center": [0.5, 0.5], "diameter": 0.3}],
        "time": {"t_end": 0.002}, "output": {"diagnostics_every": 2},
    })  # fmt: skip
    return wr.Simulation(scene, device="cpu", precision="float64")


def test_pressure_coefficient_of_a_linear_pressure_field():
    """rho - rho0 = a (x - x_c): C_p at the boundary points is c0^2 a (x_b - x_c) / (rho0 U^2 / 2) exactly."""
    sim = cylinder_sim()
    x = sim.state.lattice.node_positions()
    a = 1e-3
    sim.state.set(drho0=a * (x[:, 0] - 0.5))
    surf = surface_fields(sim)
    fl = sim.scene.fluid
    expected = fl.sound_speed**2 * a * (surf["x"][:, 0] - 0.5) / (0.5 * fl.density * fl.velocity**2)
    np.testing.assert_allclose(surf["cp"], expected, rtol=0, atol=1e-10 * np.abs(expected).max())


def test_wall_vorticity_of_a_solid_body_rotation():
    """u = Omega (-(y - y_c), x - x_c) has vorticity 2 Omega everywhere; the corrected gradient is exact for it."""
    sim = cylinder_sim()
    x = sim.state.lattice.node_positions()
    omega = 0.7
    sim.state.set(u=np.stack([-omega * (x[:, 1] - 0.5), omega * (x[:, 0] - 0.5)], axis=1))
    surf = surface_fields(sim)
    np.testing.assert_allclose(surf["vorticity"], 2.0 * omega, rtol=1e-10)


@pytest.mark.parametrize("window, tolerance", [(20.0, 1.2e-3), (33.3, 1.5e-4), (60.0, 2e-5)])
def test_strouhal_of_a_sine(window, tolerance):
    """Windows of 3.3, 5.5 and 10 periods (not whole numbers of them), a harmonic, every phase: the refined peak's
    relative error (measured worst over 24 phases: 1.05e-3, 1.2e-4, 1.5e-5) stays within the bound."""
    t = np.arange(0.0, window, 0.1)
    f = 0.1653  # with d = U = 1, St = f
    for phase in np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False):
        lift = 0.3 * np.sin(2 * np.pi * f * t + phase) + 0.03 * np.sin(4 * np.pi * f * t) + 0.01
        assert abs(strouhal(t, lift, 1.0, 1.0) - f) / f < tolerance, phase
    assert np.isnan(strouhal(t, np.zeros_like(t), 1.0, 1.0))


def test_spectral_peaks_of_a_modulated_lift():
    """A slow mode with two faster tones, sampled like the sphere's records (every 0.3 over 75 time units): each
    tone is found within the zero-padded bin spacing plus a quarter of the Hann main lobe, in the right order of
    amplitude, and the dominant one is the slow mode that strouhal() would report."""
    t = np.arange(0.0, 75.0, 0.3)
    tones = [(0.042, 1.0), (0.127, 0.35), (0.17, 0.2)]
    lift = 0.1 + sum(a * np.sin(2 * np.pi * f * t + 0.7 * i) for i, (f, a) in enumerate(tones))
    peaks = spectral_peaks(t, lift, 2.0, 2.0, count=3)  # d / U = 1: St = f
    assert len(peaks) == 3
    for (st, rel), (f, a) in zip(peaks, tones, strict=True):
        assert abs(st - f) < 0.5 / 75.0, (st, f)
        assert abs(rel - a) < 0.1, (rel, a)
    assert abs(strouhal(t, lift, 1.0, 1.0) - 0.042) < 2e-3
    assert spectral_peaks(t, np.zeros_like(t), 1.0, 1.0) == []


def test_lift_windows_tell_a_damped_mode_from_a_sustained_one():
    """benchmarks/lift_spectrum.py --every: over windows of one period, a lift oscillation decaying as exp(-t / 20)
    shows ranges falling by exp(-W / 20) from window to window (within 5%, the sampling's phase), a sustained one
    ranges constant to 1%; the means are the signal's offset to within its decay over a window."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import lift_spectrum

    t = np.linspace(0.0, 60.0, 265)  # as the sphere's records: every 0.227 time units
    period, tau = 20.0, 20.0
    damped = 0.07 + 0.02 * np.exp(-t / tau) * np.sin(2 * np.pi * t / period)
    sustained = -0.05 + 0.02 * np.sin(2 * np.pi * t / period)
    rows = lift_spectrum.window_stats(t, {"damped": damped, "sustained": sustained}, period)
    assert [t0 for t0, _ in rows] == [0.0, 20.0, 40.0]
    ranges = np.array([stats["damped"][1] for _, stats in rows])
    assert np.allclose(ranges[1:] / ranges[:-1], np.exp(-period / tau), rtol=0.05), ranges
    held = np.array([stats["sustained"][1] for _, stats in rows])
    assert np.allclose(held, 0.04, rtol=0.01), held
    assert all(abs(stats["sustained"][0] + 0.05) < 1e-3 for _, stats in rows)


def test_surface_fields_written_to_diagnostics(tmp_path):
    from warp_rsph.outputs import Outputs

    sim = cylinder_sim()
    outputs = Outputs(sim, tmp_path)
    sim.run(outputs=outputs)
    outputs.finish(sim)
    with h5py.File(tmp_path / "diagnostics.h5") as f:
        g = f["surface"]
        n = sim.solver.bodies.points.count
        assert g["cp"].shape == (n,) and g["vorticity"].shape == (n,) and g["x"].shape == (n, 2)
        np.testing.assert_allclose(g["cp"][()], surface_fields(sim)["cp"])


def test_richardson_order_recovers_a_known_order():
    from warp_rsph.diagnostics import richardson_extrapolate, richardson_order

    exact, c = 2.5, 0.7
    for p in (1.0, 1.82, 2.0):
        q = [exact + c * (0.1 / 1.5**k) ** p for k in range(3)]
        assert abs(richardson_order(*q, ratio=1.5) - p) < 1e-9
        assert abs(richardson_extrapolate(q[1], q[2], 1.5, p) - exact) < 1e-12
    assert np.isnan(richardson_order(1.0, 0.5, 0.7, ratio=2.0))  # not monotone


def test_surface_rms_is_independent_of_point_count():
    from warp_rsph.diagnostics import surface_rms

    for n in (64, 256):
        theta = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
        assert abs(surface_rms(3.0 * np.sin(theta)) - 3.0 / np.sqrt(2.0)) < 1e-12


def test_surface_drag_of_known_wall_distributions():
    """cp = c0 - a cos(theta) gives C_Dp = a pi / 2 and omega = -b sin(theta) + c sin(3 theta) gives C_Df = b pi / Re,
    whatever the mean pressure and the third harmonic, from 400 points at shuffled, uneven angles; mirrored
    distributions (cp even about the axis, omega odd) give no drag from the parts that do not point along x."""
    rng = np.random.default_rng(7)
    angle = np.sort(rng.uniform(0.0, 360.0, 400))
    angle = angle[rng.permutation(len(angle))]
    th = np.radians(angle)
    a, b, c, re = 0.7, 3.1, 1.3, 20.0
    cdp, cdf = surface_drag(angle, 0.4 - a * np.cos(th), -b * np.sin(th) + c * np.sin(3.0 * th), re)
    assert cdp == pytest.approx(a * np.pi / 2.0, rel=2e-3)
    assert cdf == pytest.approx(b * np.pi / re, rel=2e-3)
    cdp0, cdf0 = surface_drag(angle, 1.0 - 4.0 * np.sin(th) ** 2, np.cos(th), re)  # potential flow's cp: no drag
    assert abs(cdp0) < 5e-3 and abs(cdf0) < 5e-4
