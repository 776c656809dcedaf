"""Post-processing diagnostics of bodies: surface pressure coefficient, wall vorticity, Strouhal number.

Surface quantities are interpolated at the boundary points with the IB's own volume-weighted M4' weights,
so they are the values the forcing sees: the pressure coefficient C_p = (p - p_inf) / (rho0 U^2 / 2) with
p - p_inf = c0^2 (rho - rho0), and the vorticity from the corrected SPH velocity gradient.
"""

import numpy as np


def surface_fields(sim) -> dict[str, np.ndarray]:
    """Boundary-point positions, normals, body index, polar angle (2D: from the downstream axis, degrees),
    pressure coefficient and wall vorticity (2D: omega_z; 3D: |omega|) of the current state."""
    from .bodies import interpolate_at
    from .outputs import vorticity

    bodies = sim.solver.bodies
    if bodies is None:
        raise ValueError("surface_fields needs a scene with bodies")
    pts = bodies.points
    state = sim.state
    x_rel = pts.x - np.asarray(state.lattice.origin[: state.lattice.dim])
    fl = sim.scene.fluid
    rho = sim.densities()
    cp = interpolate_at(state, x_rel, fl.sound_speed**2 * (rho - fl.density)) / (0.5 * fl.density * fl.velocity**2)
    omega = vorticity(sim)
    if omega.ndim == 2:
        omega = np.linalg.norm(omega, axis=1)
    out = {"x": pts.x, "normal": pts.normal, "body": pts.body, "cp": cp, "vorticity": interpolate_at(state, x_rel,
           omega)}  # fmt: skip
    if state.lattice.dim == 2:
        out["angle_deg"] = np.degrees(np.arctan2(pts.normal[:, 1], pts.normal[:, 0])) % 360.0
    return out


def strouhal(t: np.ndarray, lift: np.ndarray, diameter: float, velocity: float) -> float:
    """Dominant frequency of a lift signal times d / U (FFT of the detrended, Hann-windowed signal, zero-padded
    8x); NaN for a signal too short or flat to have one."""
    t, lift = np.asarray(t, dtype=np.float64), np.asarray(lift, dtype=np.float64)
    if len(t) < 16 or np.ptp(lift) < 1e-6:
        return float("nan")
    dt = np.median(np.diff(t))
    sig = (lift - lift.mean()) * np.hanning(len(lift))
    spec = np.abs(np.fft.rfft(sig, n=8 * len(sig)))
    freq = np.fft.rfftfreq(8 * len(sig), dt)
    return float(freq[1:][np.argmax(spec[1:])] * diameter / velocity)


def surface_rms(values: np.ndarray, weights: np.ndarray | None = None) -> float:
    """Root-mean-square of a surface quantity over the boundary points, sqrt(sum w v^2 / sum w) (w: surface
    elements; uniform by default): a norm that does not depend on how many points the surface carries, so
    it can be compared across resolutions."""
    v = np.asarray(values, dtype=np.float64)
    w = np.ones_like(v) if weights is None else np.asarray(weights, dtype=np.float64)
    return float(np.sqrt(np.sum(w * v * v) / np.sum(w)))


def richardson_order(coarse: float, medium: float, fine: float, ratio: float) -> float:
    """Observed order p of a quantity computed at h, h / r, h / r^2 (Richardson):
    p = log(|q_h - q_{h/r}| / |q_{h/r} - q_{h/r^2}|) / log r. NaN when the differences do not shrink
    monotonically (no asymptotic range)."""
    d1, d2 = coarse - medium, medium - fine
    if d2 == 0.0 or d1 * d2 <= 0.0:
        return float("nan")
    return float(np.log(abs(d1) / abs(d2)) / np.log(ratio))


def richardson_extrapolate(medium: float, fine: float, ratio: float, order: float) -> float:
    """The h -> 0 estimate q_{h/r^2} + (q_{h/r^2} - q_{h/r}) / (r^p - 1)."""
    return float(fine + (fine - medium) / (ratio**order - 1.0))
