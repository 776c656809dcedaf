"""Post-processing diagnostics: the vorticity, and of bodies the surface pressure coefficient, wall vorticity and
Strouhal number.

Surface quantities are interpolated at the boundary points with the IB's own volume-weighted M4' weights,
so they are the values the forcing sees: the pressure coefficient C_p = (p - p_inf) / (rho0 U^2 / 2) with
p - p_inf = c0^2 (rho - rho0), and the vorticity from the corrected SPH velocity gradient.
"""

import numpy as np

from .bodies import interpolate_at
from .state import host_copy


def vorticity(sim) -> np.ndarray:
    """Vorticity of the current state [1/time] from the solver's corrected SPH gradient of each velocity component.

    2D: omega_z = dv/dx - du/dy, shape (N,); 3D: curl u, shape (N, 3). One ``eval_operators`` launch per
    velocity component (``Solver.apply_operators``).
    """
    u = host_copy(sim.state.u)
    dim = u.shape[1]
    grads = [sim.solver.apply_operators(u[:, c], u)[0].astype(np.float64) for c in range(dim)]  # grads[c][:, a]
    if dim == 2:
        return grads[1][:, 0] - grads[0][:, 1]
    return np.stack([grads[2][:, 1] - grads[1][:, 2], grads[0][:, 2] - grads[2][:, 0],
                     grads[1][:, 0] - grads[0][:, 1]], axis=1)  # fmt: skip


def surface_fields(sim, *, offset: float = 0.0) -> dict[str, np.ndarray]:
    """Boundary-point positions, normals, body index, polar angle (2D: from the downstream axis, degrees),
    pressure coefficient and wall vorticity (2D: omega_z; 3D: |omega|) of the current state.

    ``offset`` [length]: sample at x_b + offset n instead, a fixed distance into the fluid. At the wall itself
    (0) the M4' stencil reaches 2 h into the body, where the fluid is held at rest, so the value is a smoothed
    wall value that changes with h. A sampled value reads the field 2 h around the point, and an SPH field such
    as the vorticity reads the particles 2.5 h around each node (the quartic kernel), so from an offset of
    about 4.5 h on it reads only fluid (docs/validation.md, Richardson)."""
    bodies = sim.solver.bodies
    if bodies is None:
        raise ValueError("surface_fields needs a scene with bodies")
    pts = bodies.points
    state = sim.state
    x_rel = pts.x - np.asarray(state.lattice.origin[: state.lattice.dim])
    if bodies.motion is not None:  # moving bodies: the points where they are now (normals: as at the start)
        x_rel = host_copy(bodies.xb).astype(np.float64)
    if offset:
        x_rel = x_rel + offset * np.asarray(pts.normal, dtype=np.float64)
    fl = sim.scene.fluid
    rho = sim.densities()
    cp = interpolate_at(state, x_rel, fl.sound_speed**2 * (rho - fl.density)) / (0.5 * fl.density * fl.velocity**2)
    omega = vorticity(sim)
    if omega.ndim == 2:
        omega = np.linalg.norm(omega, axis=1)
    x = x_rel + np.asarray(state.lattice.origin[: state.lattice.dim])
    out = {"x": x, "normal": pts.normal, "body": pts.body, "cp": cp, "vorticity": interpolate_at(state, x_rel, omega)}
    if state.lattice.dim == 2:
        out["angle_deg"] = np.degrees(np.arctan2(pts.normal[:, 1], pts.normal[:, 0])) % 360.0
    return out


def _hann_spectrum(signal: np.ndarray, pad: int) -> np.ndarray:
    """Amplitude spectrum of the mean-removed, Hann-windowed signal, zero-padded to ``pad`` times its length."""
    return np.abs(np.fft.rfft((signal - signal.mean()) * np.hanning(len(signal)), n=pad * len(signal)))


def strouhal(t: np.ndarray, lift: np.ndarray, diameter: float, velocity: float) -> float:
    """Dominant frequency of a lift signal times d / U: the peak of the FFT of the detrended, Hann-windowed signal,
    zero-padded 64x and refined by a parabola through the log-magnitudes of the three bins at the peak. For a
    sinusoid with a harmonic, over any phase, the relative error is at most 1.1e-3 over 3.3 periods, 1.2e-4 over
    5.5 and 1.5e-5 over 10 (what is left is the leakage of the negative frequency through the window). NaN for a
    signal too short or flat to have one."""
    t, lift = np.asarray(t, dtype=np.float64), np.asarray(lift, dtype=np.float64)
    if len(t) < 16 or np.ptp(lift) < 1e-6:
        return float("nan")
    dt = np.median(np.diff(t))
    n = 64 * len(lift)
    spec = _hann_spectrum(lift, 64)
    k = 1 + int(np.argmax(spec[1:]))
    shift = 0.0
    if k + 1 < len(spec):
        a, b, c = np.log(spec[k - 1 : k + 2] + 1e-300)
        den = a - 2.0 * b + c
        shift = 0.5 * (a - c) / den if den < 0.0 else 0.0
    return float((k + shift) / (n * dt) * diameter / velocity)


def spectral_peaks(
    t: np.ndarray, signal: np.ndarray, diameter: float, velocity: float, *, count: int = 5, max_strouhal: float = 0.5
) -> list[tuple[float, float]]:
    """The ``count`` largest local maxima of the Hann-windowed, zero-padded (16x) amplitude spectrum of a force
    signal, as (St = f d / U, amplitude relative to the largest), in increasing St, up to ``max_strouhal``. For
    a wake with more than one frequency (a modulated or quasi-periodic lift) the dominant peak that
    :func:`strouhal` returns may not be the shedding frequency: this lists the others. Two tones closer than
    about 2 / (window length) fall into one peak (the Hann main lobe)."""
    t, signal = np.asarray(t, dtype=np.float64), np.asarray(signal, dtype=np.float64)
    if len(t) < 16 or np.ptp(signal) < 1e-12:
        return []
    spec = _hann_spectrum(signal, 16)
    st = np.fft.rfftfreq(16 * len(signal), np.median(np.diff(t))) * diameter / velocity
    inner = np.arange(1, len(spec) - 1)
    peaks = inner[(spec[inner] > spec[inner - 1]) & (spec[inner] >= spec[inner + 1]) & (st[inner] <= max_strouhal)]
    peaks = peaks[np.argsort(spec[peaks])[::-1][:count]]
    top = spec[peaks].max() if len(peaks) else 1.0
    return [(float(st[k]), float(spec[k] / top)) for k in sorted(peaks)]


def surface_rms(values: np.ndarray, weights: np.ndarray | None = None) -> float:
    """Root-mean-square of a surface quantity over the boundary points, sqrt(sum w v^2 / sum w) (w: surface
    elements; uniform by default): a norm that does not depend on how many points the surface carries, so
    it can be compared across resolutions."""
    v = np.asarray(values, dtype=np.float64)
    w = np.ones_like(v) if weights is None else np.asarray(weights, dtype=np.float64)
    return float(np.sqrt(np.sum(w * v * v) / np.sum(w)))


def surface_drag(angle_deg, cp, vorticity, reynolds: float) -> tuple[float, float]:
    """(pressure drag, viscous drag) coefficients of a circular cylinder in a stream along +x from its wall fields:
    C_Dp = -1/2 int cp cos(theta) d theta and C_Df = -(1 / Re) int omega sin(theta) d theta over the closed wall
    (theta the points' polar angle from the downstream axis, degrees, counter-clockwise; omega in U / d; the wall
    shear on the body is -mu omega along the counter-clockwise tangent), by the periodic trapezoidal rule over the
    points sorted by angle. With the wall's exact fields the sum is the drag; set against the force a coupling
    exchanges, it tells how much of that force the fields left at the wall carry."""
    th = np.radians(np.asarray(angle_deg, dtype=np.float64))
    order = np.argsort(th)
    th = th[order]
    cp = np.asarray(cp, dtype=np.float64)[order]
    w = np.asarray(vorticity, dtype=np.float64)[order]
    t = np.concatenate([th, [th[0] + 2.0 * np.pi]])

    def closed(y: np.ndarray) -> float:
        return float(np.trapezoid(np.concatenate([y, [y[0]]]), t))

    return -0.5 * closed(cp * np.cos(th)), -closed(w * np.sin(th)) / reynolds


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

# --- the self-propelled swimmer (history keys swimmer_*, lab frame) ------------------------------------------------


def _last_cycles(t: np.ndarray, period: float, cycles: float) -> np.ndarray:
    """Mask of the samples in the last ``cycles`` periods (t >= t_end - cycles T)."""
    t = np.asarray(t, dtype=np.float64)
    return t >= t[-1] - cycles * period - 1e-12


def mean_forward_velocity(t, velocity, period: float, cycles: float = 2.0, direction=(-1.0, 0.0, 0.0)) -> float:
    """U = mean over the last ``cycles`` periods of u . e (e: the swimming direction, the head's: -x)."""
    u = np.asarray(velocity, dtype=np.float64)
    e = np.asarray(direction, dtype=np.float64)[: u.shape[1]]
    return float((u[_last_cycles(t, period, cycles)] @ e).mean())


def lateral_velocity_amplitude(t, velocity, period: float, cycles: float = 2.0, axis: int = 1) -> float:
    """Half the peak-to-peak of the lateral velocity u_axis over the last ``cycles`` periods."""
    u = np.asarray(velocity, dtype=np.float64)[_last_cycles(t, period, cycles), axis]
    return float(0.5 * np.ptp(u))


def tail_beat_amplitude(t, tail_tip, period: float, cycles: float = 2.0, axis: int = 1) -> float:
    """A = half the peak-to-peak of the tail tip's lateral position over the last ``cycles`` periods, after removing
    a linear drift of the lateral path: y ~ c0 + c1 t + a sin(2 pi t / T) + b cos(2 pi t / T) by least squares over
    the window, and c0 + c1 t subtracted (fitting the drift together with the beat keeps the beat out of it)."""
    sel = _last_cycles(t, period, cycles)
    tt = np.asarray(t, dtype=np.float64)[sel]
    y = np.asarray(tail_tip, dtype=np.float64)[sel, axis]
    if len(tt) > 4:
        w = 2.0 * np.pi / period
        basis = np.stack([np.ones_like(tt), tt - tt[0], np.sin(w * tt), np.cos(w * tt)], axis=1)
        coef = np.linalg.lstsq(basis, y, rcond=None)[0]
        y = y - basis[:, :2] @ coef[:2]
    return float(0.5 * np.ptp(y))


def swimmer_strouhal(frequency: float, amplitude: float, velocity: float) -> float:
    """St = f (2 A) / U with A the tail-beat half amplitude (the paper's St = 0.59 = 2 x 0.16 / 0.54)."""
    return float(2.0 * frequency * amplitude / velocity)


def swimmer_slip(velocity: float, frequency: float, wavelength: float) -> float:
    """Slip = U / (lambda f), the swimming speed over the speed of the body wave (Eq. 34: lambda = L in arc
    length). Note: the paper's slip values (0.74 at U = 0.54, 0.61 at U = 0.448) imply lambda f = 0.73 L/T."""
    return float(velocity / (wavelength * frequency))


def swimmer_summary(history: dict, period: float, length: float = 1.0, cycles: float = 2.0,
                    wavelength: float | None = None) -> dict:
    """Mean forward velocity, lateral velocity amplitude, tail-beat amplitude A, Strouhal number and slip from a
    Simulation's history (``swimmer_velocity``, ``swimmer_tail_tip``), over the last ``cycles`` periods.

    Slip U / (lambda f) with the body wave's ``wavelength`` lambda (default ``length``: Eq. 34's wave has one
    wavelength per body length). The paper's slips (0.74 at U = 0.54, 0.61 at U = 0.448) imply lambda f = 0.73 L/T,
    so they compare with ``wavelength=0.73 * length``, not with the default."""
    t = np.asarray(history["time"], dtype=np.float64)
    u = np.asarray(history["swimmer_velocity"], dtype=np.float64)
    tip = np.asarray(history["swimmer_tail_tip"], dtype=np.float64)
    f = 1.0 / period
    U = mean_forward_velocity(t, u, period, cycles)
    A = tail_beat_amplitude(t, tip, period, cycles)
    return {"forward_velocity": U, "lateral_velocity_amplitude": lateral_velocity_amplitude(t, u, period, cycles),
            "tail_beat_amplitude": A, "strouhal": swimmer_strouhal(f, A, U) if U != 0.0 else float("nan"),
            "slip": swimmer_slip(U, f, length if wavelength is None else wavelength),
            "window": [float(t[-1] - cycles * period), float(t[-1])]}  # fmt: skip


def flow_past_body_summary(sim, average_from: float) -> dict:
    """The force coefficients of a flow past one body (``cylinder`` or ``sphere`` scenes) from ``average_from`` on:
    mean and spread of the drag, lift amplitude and rms, the Strouhal number of the lift (3D: of the lateral force
    along its mean direction, with its spectral peaks), with the run's size and cost, the force history and, in 2D,
    the surface Cp and wall vorticity at the last step (``examples/flow_past_body.py``, ``warp-rsph study``)."""
    h = sim.history_arrays()
    t = h["time"]
    sel = t >= average_from
    cd = h["drag_coefficient"][:, 0]
    cl = h["lift_coefficient"][:, 0]
    body = sim.scene.bodies[0]
    out = {
        "scene": sim.scene.name,
        "reynolds": sim.scene.fluid.reynolds,
        "mach": sim.scene.fluid.mach,
        "h_over_d": sim.scene.domain.h / body.diameter,
        "particles": sim.state.count,
        "steps": sim.step_count,
        "t_end": sim.time,
        "cd_mean": float(cd[sel].mean()),
        "cd_std": float(cd[sel].std()),
        "cl_amplitude": float(0.5 * np.ptp(cl[sel])),
        "cl_rms": float(np.sqrt(np.mean((cl[sel] - cl[sel].mean()) ** 2))),
        "strouhal": strouhal(t[sel], cl[sel], body.diameter, sim.scene.fluid.velocity),
        "wall_s": sim.wall_time,
        "t_requested": sim.scene.time.t_end,
        "history": {"time": t.tolist(), "cd": cd.tolist(), "cl": cl.tolist()},
        "device": f"{sim.device.alias} ({sim.device.name})",
        "precision": sim.precision,
    }
    if sim.state.lattice.dim == 3:
        # The lift of an oblique wake (sphere, Re > 210) lies in a plane of no preferred orientation: the lift
        # coefficient is the magnitude of the mean lateral force, St is from that force's component along its mean.
        lat = sim.force_coefficients(h["body_force"])[:, 0, 1:]  # (records, 2): C_y, C_z of the first body
        mean = lat[sel].mean(axis=0)
        mag = float(np.linalg.norm(mean))
        along = lat[sel] @ (mean / mag) if mag > 0.0 else lat[sel, 0]
        out.update(cl_mean=mag, cl_angle_deg=float(np.degrees(np.arctan2(mean[1], mean[0]))),
                   cl_amplitude=float(0.5 * np.ptp(along)), cl_rms=float(np.sqrt(np.mean((along - along.mean()) ** 2))),
                   strouhal=strouhal(t[sel], along, body.diameter, sim.scene.fluid.velocity),
                   spectral_peaks=spectral_peaks(t[sel], along, body.diameter, sim.scene.fluid.velocity))
        out["history"]["cl_z"] = lat[:, 1].tolist()
    if sim.state.lattice.dim == 2:  # the surface at the last step: Cp and wall vorticity against the angle
        surf = surface_fields(sim)
        order = np.argsort(surf["angle_deg"])
        out["surface"] = {k: surf[k][order].tolist() for k in ("angle_deg", "cp", "vorticity")}
        out["wall_vorticity_rms"] = surface_rms(surf["vorticity"])
        # at the wall from a cubic fit within 3.5 h with the wall value exact (no smoothing over the IB's stencil)
        fit = sim.solver.bodies.wall_vorticity()
        out["surface"]["vorticity_fit"] = fit[order].tolist()
        out["wall_vorticity_fit_rms"] = surface_rms(fit)
        # the wall value is smoothed over the +-2 h of the stencil, half of it inside the body; sampled a fixed
        # distance off the wall the value's reach into the body shrinks with h: the Richardson study uses both
        out["vorticity_rms_off_wall"] = {
            f"{f:g}d": surface_rms(surface_fields(sim, offset=f * body.diameter)["vorticity"]) for f in (0.25, 0.5)
        }
        out["cd_last_step_stress_fits"] = last_step_stress_drag(sim)
    return out


def last_step_stress_drag(sim) -> dict[str, float]:
    """2D: Cd of the first body at the current state by the surface integral of the stress with the quadratic 2.5 h
    fit (the ghost coupling's default traction) and the cubic 3.5 h fit (numerics.ghost_stress_fit = "cubic"), host
    (warp_rsph.ghost.surface_forces_torques), whatever the coupling: an instantaneous value, not a time average."""
    from .ghost import surface_forces_torques

    fluid, body = sim.scene.fluid, sim.scene.bodies[0]
    q = 0.5 * fluid.density * fluid.velocity**2 * body.diameter
    fits = {"quadratic_2.5h": {"order": 2, "radius": 2.5}, "cubic_3.5h": {"order": 3, "radius": 3.5}}
    return {name: float(surface_forces_torques(sim.solver.bodies, **fit)[0][0, 0]) / q for name, fit in fits.items()}
