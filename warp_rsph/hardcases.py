"""Hard cases of the stability suite: each runs a scene that stresses the method and returns what it
measured together with the bounds that must hold, each bound derived from the physics of the case.

``tests/stability/`` runs small versions on the CPU and asserts every check; ``benchmarks/stability_gpu.py`` runs
the full versions (finer, longer, Re = 1000) and prints a table. A case never raises for a blow-up: the guard's
:class:`~warp_rsph.guard.BlowUpError` is kept in ``CaseResult.error`` and fails the case.

    r = impulsive_cylinder(cells_per_diameter=6, t_end=3.0, device="cpu")
    assert r.ok, r.report()
"""

import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

from .guard import BlowUpError
from .scene import Body, load_scene, scene_from_dict
from .simulation import Simulation, taylor_green_error
from .swimmer import SwimmerShape, SwimmerTable

EPS = {"float32": 2.0**-24, "float64": 2.0**-53}  # unit roundoff


@dataclass
class Check:
    """``value`` must be ``<=`` (or ``>=``) ``bound``; ``why`` says where the bound comes from. NaN fails."""

    name: str
    value: float
    bound: float
    kind: str = "<="
    why: str = ""

    @property
    def ok(self) -> bool:
        v, b = float(self.value), float(self.bound)
        return bool(v <= b) if self.kind == "<=" else bool(v >= b)

    def __str__(self) -> str:
        mark = "ok" if self.ok else "FAILED"
        return f"{self.name}: {self.value:.4g} {self.kind} {self.bound:.4g} [{mark}] ({self.why})"


@dataclass
class CaseResult:
    case: str
    params: dict
    steps: int = 0
    particles: int = 0
    wall: float = 0.0
    device: str = ""
    precision: str = ""
    checks: list[Check] = field(default_factory=list)
    numbers: dict = field(default_factory=dict)
    error: str | None = None  # the guard's message if the run blew up

    @property
    def ok(self) -> bool:
        return self.error is None and all(c.ok for c in self.checks)

    def check(self, name: str) -> Check:
        return next(c for c in self.checks if c.name == name)

    def report(self) -> str:
        head = f"{self.case} {self.params}: {self.steps} steps, {self.particles} particles, {self.wall:.1f} s"
        lines = [head] + ([f"  BLEW UP: {self.error}"] if self.error else []) + [f"  {c}" for c in self.checks]
        return "\n".join(lines)


def _new(scene_data: dict, *, device, precision, unsafe: bool = False) -> Simulation:
    return Simulation(scene_from_dict(scene_data), device=device, precision=precision, unsafe=unsafe)


def _run(sim: Simulation, result: CaseResult, callback=None, t_end: float | None = None) -> bool:
    """Run to the end; False (and result.error set) if the guard stopped it."""
    t0 = _time.perf_counter()
    try:
        sim.run(t_end, callback=callback)
        ok = True
    except BlowUpError as err:
        result.error = str(err)
        ok = False
    result.wall += _time.perf_counter() - t0
    result.steps += sim.step_count
    result.particles = sim.state.count
    result.device, result.precision = str(sim.device), sim.precision
    return ok


def _taylor_green(cells: int, **fields) -> dict:
    data = {"name": "taylor-green", "domain": {"dim": 2, "cells": [cells, cells]},
            "fluid": {"reynolds": 100.0, "mach": 0.05}, "initial": {"kind": "taylor-green"},
            "numerics": {"remesh": "m4p"}, "output": {"diagnostics_every": 10}}  # fmt: skip
    for key, value in fields.items():
        section, name = key.split(".")
        data.setdefault(section, {})[name] = value
    return data


def _relative_mass_drift(h: dict) -> float:
    m = h["mass"]
    return float(np.max(np.abs(m - m[0])) / m[0])


# --- impulsively started cylinder ---------------------------------------------------------------------------------
def impulsive_cylinder(*, cells_per_diameter: int = 6, length: float = 8.0, height: float = 4.0,
                       center: tuple[float, float] = (2.5, 2.0), reynolds: float = 100.0, mach: float = 0.1,
                       t_end: float = 3.0, perturbation: float = 0.0, sponge_length: float = 2.0,
                       integrator: str = "rk4", diagnostics_every: int = 10, numerics: dict | None = None,
                       ramp_time: float = 0.0, device=None, precision=None) -> CaseResult:  # fmt: skip
    """A cylinder (d = 1) in a uniform stream switched on at t = 0 (initial.kind = "uniform", no ramp), with
    characteristic inflow/outflow and an outflow sponge; ``ramp_time`` > 0 starts from rest with the inflow ramped
    up over that time instead.

    Checks: the fluid's speed stays below 3 U (potential flow peaks at 2 U on the shoulders); the density stays
    within rho0 (1 +- 2 Mach) (an impulsive start sends a water-hammer pulse dp = rho0 c0 U, i.e. drho / rho0 =
    Mach, which doubles where it reflects from the inflow, whose prescribed velocity acts as a wall for it);
    the fluid enclosed by the body stays at rest (within 1% of U); the mean drag coefficient of the second half is
    positive and below 3 / (1 - d/H)^2 (2D cylinders measure 1.3-1.6 for Re 100-1000; blockage d/H raises the
    drag as (1 - d/H)^-2). Without a perturbation the flow is symmetric: |C_L| stays below 1e-6 C_D.
    ``numerics``: scene numerics keys (e.g. the ghost coupling). With ``ghost_remesh`` the enclosed particles carry
    the fluid's continuation into the body (up to about 10 U at Re 100 and d = 8-16 h), not the body's velocity,
    so the enclosed-rest check is left out and ``enclosed_speed`` reports their largest speed.
    """
    params = dict(cells_per_diameter=cells_per_diameter, reynolds=reynolds, mach=mach, t_end=t_end,
                  box=(length, height), perturbation=perturbation, ramp_time=ramp_time)  # fmt: skip
    res = CaseResult("impulsive cylinder", params)
    h = 1.0 / cells_per_diameter
    data = {
        "name": "impulsive-cylinder",
        "domain": {"dim": 2, "cells": [round(length / h), round(height / h)], "length": [length, height]},
        "fluid": {"reynolds": reynolds, "mach": mach},
        "initial": {"kind": "uniform", "velocity": [1.0, 0.0]} if ramp_time == 0.0 else {"kind": "rest"},
        "boundaries": {"x": "inflow-outflow", "ramp_time": ramp_time, "sponge_length": sponge_length,
                       "perturbation": perturbation, "perturbation_period": 6.0,
                       "perturbation_until": 12.0 if perturbation > 0.0 else 0.0},  # fmt: skip
        "bodies": [{"kind": "cylinder", "name": "cylinder", "center": list(center), "diameter": 1.0}],
        "time": {"t_end": t_end, "integrator": integrator},
        "numerics": dict(numerics or {}),
        "output": {"diagnostics_every": diagnostics_every},
    }
    sim = _new(data, device=device, precision=precision)
    lat = sim.state.lattice
    g = lat.image_layers
    x = sim.state.lattice.node_positions()
    r = np.linalg.norm(x - np.asarray(center), axis=1)
    ix = np.arange(lat.count) % lat.cells[0]
    fluid = (ix >= g) & (ix < lat.cells[0] - g) & (r > 0.5)
    enclosed = r < 0.5 - 2.0 * h  # beyond the reach of the regularised delta (2 h)
    track = {"drho": 0.0, "enclosed": 0.0, "fluid_speed": 0.0}

    def watch(s):
        rho = s.densities()
        u = s.velocities()
        track["drho"] = max(track["drho"], float(np.max(np.abs(rho[fluid] - 1.0))))
        track["enclosed"] = max(track["enclosed"], float(np.max(np.linalg.norm(u[enclosed], axis=1), initial=0.0)))
        track["fluid_speed"] = max(track["fluid_speed"], float(np.max(np.linalg.norm(u[fluid], axis=1))))

    _run(sim, res, watch)
    hist = sim.history_arrays()
    t = hist["time"]
    late = t >= 0.5 * t[-1]
    cd = hist["drag_coefficient"][:, 0]
    cl = hist["lift_coefficient"][:, 0]
    cd_mean = float(np.mean(cd[late])) if late.any() else math.nan
    blockage = 1.0 / height
    res.numbers.update(cd_mean=cd_mean, cd_max=float(np.max(cd)), cl_max=float(np.max(np.abs(cl))),
                       max_speed=float(np.max(hist["max_speed"])), max_fluid_speed=track["fluid_speed"],
                       max_drho=track["drho"], enclosed_speed=track["enclosed"])  # fmt: skip
    res.checks += [
        Check("max fluid speed / U", track["fluid_speed"], 3.0, why="potential flow: 2 U on the shoulders"),
        Check("max |rho - rho0| / rho0", track["drho"], 2.0 * mach, why="water-hammer pulse Mach, reflected"),
        Check("mean C_D (second half)", cd_mean, 0.0, ">=", why="the stream pushes the body downstream"),
        Check("mean C_D (second half) ", cd_mean, 3.0 / (1.0 - blockage) ** 2,
              why="measured 1.3-1.6, blockage (1 - d/H)^-2"),  # fmt: skip
    ]
    if not sim.scene.numerics.ghost_remesh:
        res.checks.append(Check("enclosed fluid speed / U", track["enclosed"], 0.01,
                                why="interior held at the body's velocity"))  # fmt: skip
    if perturbation == 0.0:
        res.checks.append(Check("max |C_L| / mean C_D", res.numbers["cl_max"] / max(abs(cd_mean), 1e-300), 1e-6,
                                why="symmetric set-up"))  # fmt: skip
    return res


# --- compressible cases -------------------------------------------------------------------------------------------
def taylor_green_mach(*, mach: float = 0.4, cells: int = 32, t_end: float = 1.0, remesh: str = "m4p",
                      reynolds: float = 100.0, device=None, precision=None) -> CaseResult:  # fmt: skip
    """The 2D Taylor-Green vortex at a high Mach number (0.3-0.5).

    Checks: kinetic + acoustic energy never grows between records (viscosity only removes it); with m4p the mass is
    exact (drift <= steps x unit roundoff); the density stays within rho0 (1 +- Mach^2): the incompressible pressure
    of the vortex is rho0 U^2 / 2 at most, i.e. drho / rho0 = Mach^2 / 2, and twice that covers the acoustic
    transients of a weakly compressible start.
    """
    res = CaseResult("Taylor-Green, high Mach", dict(mach=mach, cells=cells, t_end=t_end, remesh=remesh))
    data = _taylor_green(cells, **{"fluid.mach": mach, "fluid.reynolds": reynolds, "time.t_end": t_end,
                                   "numerics.remesh": remesh, "output.diagnostics_every": 5})  # fmt: skip
    sim = _new(data, device=device, precision=precision)
    track = {"drho": 0.0}

    def watch(s):
        track["drho"] = max(track["drho"], float(np.max(np.abs(s.densities() - 1.0))))

    _run(sim, res, watch)
    hist = sim.history_arrays()
    e = hist["kinetic_energy"] + hist["acoustic_energy"]
    res.numbers.update(energy_ratio=float(e[-1] / e[0]), max_drho=track["drho"],
                       tg_error=taylor_green_error(sim))  # fmt: skip
    res.checks += [
        Check("largest energy increase / E(0)", float(np.max(np.diff(e)) / e[0]), 0.0, why="viscous: E decreases"),
        Check("max |rho - rho0| / rho0", track["drho"], mach**2, why="incompressible pressure Mach^2 / 2, x 2"),
    ]
    if remesh == "m4p":
        res.checks.append(Check("relative mass drift", _relative_mass_drift(hist), res.steps * EPS[sim.precision],
                                why="M4' conserves mass: rounding only"))  # fmt: skip
    return res


def pressure_pulse(*, mach: float = 0.4, amplitude: float = 0.2, width: float = 0.1, cells: int = 32,
                   t_end: float = 1.0, reynolds: float = 100.0, remesh: str = "m4p", device=None,
                   precision=None) -> CaseResult:  # fmt: skip
    """A Gaussian density pulse drho = A rho0 exp(-r^2 / 2 w^2) in a fluid at rest (periodic box, c0 = U / Mach).

    Checks: kinetic + acoustic energy never grows; mass exact with m4p; total momentum stays zero (to rounding of
    the momentum scale sum m |u|); the flow speed stays below c0 ln(1 + A), the largest speed a simple isothermal
    wave from densities in [rho0, rho0 (1 + A)] carries (Riemann invariant u = c0 ln(rho / rho0)).
    """
    res = CaseResult("pressure pulse", dict(mach=mach, amplitude=amplitude, cells=cells, t_end=t_end, remesh=remesh))
    data = {"name": "pressure-pulse", "domain": {"dim": 2, "cells": [cells, cells]},
            "fluid": {"reynolds": reynolds, "mach": mach}, "initial": {"kind": "rest"},
            "time": {"t_end": t_end}, "numerics": {"remesh": remesh}, "output": {"diagnostics_every": 5}}  # fmt: skip
    sim = _new(data, device=device, precision=precision)
    x = sim.state.lattice.node_positions()
    r2 = np.sum((x - 0.5) ** 2, axis=1)
    sim.state.set(drho0=amplitude * sim.scene.fluid.density * np.exp(-r2 / (2.0 * width**2)))
    sim.history = {k: [] for k in sim.history}
    sim.record()
    track = {"rho_max": float(np.max(sim.densities())), "impulse": 0.0}

    def watch(s):
        track["rho_max"] = max(track["rho_max"], float(np.max(s.densities())))
        m = s.state.masses(s.scene.fluid.density)
        track["impulse"] = max(track["impulse"], float(np.sum(m * np.linalg.norm(s.velocities(), axis=1))))

    _run(sim, res, watch)
    hist = sim.history_arrays()
    e = hist["kinetic_energy"] + hist["acoustic_energy"]
    c0 = sim.scene.fluid.sound_speed
    res.numbers.update(energy_ratio=float(e[-1] / e[0]), max_speed=float(np.max(hist["max_speed"])),
                       rho_max=track["rho_max"])  # fmt: skip
    res.checks += [
        Check("largest energy increase / E(0)", float(np.max(np.diff(e)) / e[0]), 0.0, why="viscous: E decreases"),
        Check("max speed", res.numbers["max_speed"], c0 * math.log1p(amplitude), why="simple wave c0 ln(1 + A)"),
        Check("|momentum|", float(np.max(np.abs(hist["momentum"]))), 16 * res.steps * EPS[sim.precision]
              * max(track["impulse"], 1e-300), why="conserved: rounding of sum m |u| per step and node"),  # fmt: skip
    ]
    if remesh == "m4p":
        res.checks.append(Check("relative mass drift", _relative_mass_drift(hist), res.steps * EPS[sim.precision],
                                why="M4' conserves mass: rounding only"))  # fmt: skip
    return res


# --- viscous limit --------------------------------------------------------------------------------------------------
def low_reynolds(*, reynolds: float = 0.01, cells: tuple[int, ...] = (16, 32), decay: float = 3.0,
                 integrator: str = "rk2", device=None, precision=None) -> CaseResult:  # fmt: skip
    """The Taylor-Green vortex at very low Reynolds number, where the viscous limit cfl_viscous h^2 / nu sets dt,
    run until the velocity has decayed by exp(-decay), at each lattice of ``cells``.

    Checks (each lattice): the viscous limit is the one in force and dt is within one step of it; the kinetic
    energy falls at every record; mass exact (m4p). Across the lattices: the decay rate converges to -4 k^2 nu at
    second order at least 1.8 (the scheme's design order 2).
    """
    res = CaseResult("very low Re", dict(reynolds=reynolds, cells=list(cells), integrator=integrator))
    errors = []
    for n in cells:
        nu = 1.0 / reynolds
        t_end = decay / (2.0 * (2.0 * math.pi) ** 2 * nu)
        data = _taylor_green(n, **{"fluid.reynolds": reynolds, "time.t_end": t_end, "time.integrator": integrator,
                                   "output.diagnostics_every": 2})  # fmt: skip
        sim = _new(data, device=device, precision=precision)
        limits = sim.scene.time_step_limits()
        steps_before = res.steps
        _run(sim, res)
        hist = sim.history_arrays()
        k = hist["kinetic_energy"]
        rate = float(np.polyfit(hist["time"], np.log(k), 1)[0])
        exact = -4.0 * (2.0 * math.pi) ** 2 * nu
        errors.append(abs(rate / exact - 1.0))
        res.numbers[f"rate error {n}"] = errors[-1]
        res.checks += [
            Check(f"{n}: viscous limit / smallest other limit", limits["viscous"] / min(
                v for key, v in limits.items() if key != "viscous"), 1.0, why="the viscous limit is active"),
            Check(f"{n}: dt / viscous limit", sim.dt / limits["viscous"], 1.0 - 1.0 / max(res.steps - steps_before, 1),
                  ">=", why="dt is the limit, shortened to land on t_end"),
            Check(f"{n}: largest kinetic energy increase", float(np.max(np.diff(k))), 0.0, why="decays monotonically"),
            Check(f"{n}: relative mass drift", _relative_mass_drift(hist), (res.steps - steps_before)
                  * EPS[sim.precision], why="M4' conserves mass"),
        ]  # fmt: skip
    if len(cells) > 1:
        order = float(np.polyfit(np.log(cells), -np.log(errors), 1)[0])
        res.numbers["order"] = order
        res.checks.append(Check("decay-rate convergence order", order, 1.8, ">=", why="second-order scheme"))
    return res


def viscous_limit_probe(*, factor: float, reynolds: float = 0.01, cells: int = 16, steps: int = 400,
                        integrator: str = "rk2", device=None, precision=None) -> CaseResult:  # fmt: skip
    """Where the viscous limit really is: a fixed dt = factor x the viscous limit (with ``unsafe``), ``steps`` steps.
    No checks; ``error`` tells whether it blew up (the guard's message)."""
    res = CaseResult("viscous limit probe", dict(factor=factor, reynolds=reynolds, cells=cells, integrator=integrator))
    data = _taylor_green(cells, **{"fluid.reynolds": reynolds, "time.integrator": integrator,
                                   "output.guard_every": 5})  # fmt: skip
    limit = scene_from_dict(data).time_step_limits()["viscous"]
    data["time"] = {"dt": factor * limit, "t_end": steps * factor * limit, "integrator": integrator}
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = _new(data, device=device, precision=precision, unsafe=factor > 1.0)
    _run(sim, res)
    return res


# --- bodies ---------------------------------------------------------------------------------------------------------
def _momentum_checks(res: CaseResult, sim: Simulation, hist: dict, forces: np.ndarray, carried: float,
                     enclosed: float) -> list:  # fmt: skip
    """translating_body's two momentum balances: the enclosed momentum its force counted (``enclosed``, sum of the
    enclosed-momentum rate dt) against the carried rho0 V_b U_b, and the flow's gain against the forcing's impulse."""
    impulse = np.cumsum(forces, axis=0)[-1] * sim.dt  # each record holds the force of its step
    gained = hist["momentum"][-1, :2] - hist["momentum"][0, :2]
    forcing = float(-impulse[0]) + enclosed  # -sum forcing dt, the momentum the forcing put into the fluid
    res.numbers.update(momentum_gained=float(gained[0]), impulse=float(-impulse[0]), carried=carried,
                       enclosed_counted=enclosed, forcing_impulse=forcing)  # fmt: skip
    return [
        Check("enclosed momentum counted / rho0 V_b U_b - 1", abs(enclosed / carried - 1.0), 5e-3,
              why="the volume rate integrates to the carried momentum"),
        Check("(P gained - forcing impulse) / P", abs(gained[0] - forcing) / max(abs(gained[0]), 1e-300), 0.05,
              why="the start's density pulse, the SPH momentum error on moving particles"),
    ]


def translating_body(*, cells: int = 32, diameter: float = 0.25, body_speed: float = 3.0, mach: float = 0.1,
                     reynolds: float = 100.0, t_end: float = 0.15, motion: str | None = None,
                     enclosed_rate: str | None = None, device=None, precision=None) -> CaseResult:  # fmt: skip
    """A cylinder translating at a large prescribed velocity U_b e_x through a periodic box of fluid at rest
    (``motion = "prescribed"``: its boundary points and level set move with it), started impulsively. The reference
    velocity is U = 1, so the flow Mach number is U_b Mach (0.3 by default). ``motion = "fixed"`` (the default
    where the solver has no moving bodies) keeps the body in place with U_b as its surface velocity: then only the
    checks that hold for it are made. ``enclosed_rate``: numerics.ib_enclosed_rate (None: the scene's default).

    Checks: the enclosed fluid (farther than 2 h inside the surface) moves with the body, |u - U_b| <= 1e-6 U_b (the
    interior forcing sets it every stage); with prescribed motion, two momentum balances, each of one error: the
    force's enclosed-momentum part, sum (F - forcing) dt, is the momentum of the fluid the body carries along,
    rho0 V_b U_b, within 0.5% (numerics.ib_enclosed_rate = "volume", the default: measured -0.08%; the paper's
    "fluid" -14.6%, "body" -4.2%), and the fluid's momentum gain is the forcing's impulse, P(t) - P(0) = -sum
    forcing dt, within 5% of P (measured 3.4%, the same for every rate: the start's density pulse reaches 0.37 rho0
    and the forcing counts rho0 v f where P weighs the momentum by the density, 1.9% with rho0 weights; the
    corrected SPH gradients do not conserve momentum exactly on moving particles). The former single check of
    both, P(t) - P(0) = -sum F dt + rho0 V_b U_b within 1%, held with the paper's rate only because its -14.6%
    cancels the 3.4% (docs/method.md, "The enclosed momentum's rate on moving bodies"). The density stays within
    rho0 (1 +- 2 U_b / c0) (water-hammer pulse of the start, doubled on reflection); no fluid moves faster than
    2 U_b (potential flow reaches U_b, the boundary layer adds at most the body's velocity jump); the force is
    finite at every step.
    """
    if motion is None:
        motion = "prescribed" if "motion" in Body.model_fields else "fixed"
    res = CaseResult("translating body", dict(cells=cells, body_speed=body_speed, mach=mach, t_end=t_end,
                                              motion=motion))  # fmt: skip
    c0_x = 0.3
    body = {"kind": "cylinder", "center": [c0_x, 0.5], "diameter": diameter, "velocity": [body_speed, 0.0]}
    if motion != "fixed":
        body["motion"] = motion
    data = {"name": "translating-body", "domain": {"dim": 2, "cells": [cells, cells]},
            "fluid": {"reynolds": reynolds, "mach": mach}, "initial": {"kind": "rest"}, "bodies": [body],
            "time": {"t_end": t_end}, "numerics": {"remesh": "m4p"},
            "output": {"diagnostics_every": 1}}  # fmt: skip
    if enclosed_rate is not None:
        data["numerics"]["ib_enclosed_rate"] = enclosed_rate
    sim = _new(data, device=device, precision=precision)
    h = sim.scene.domain.h
    x = sim.state.lattice.node_positions()
    moving = motion != "fixed"
    track = {"slip": 0.0, "drho": 0.0, "enclosed_momentum": 0.0}
    motion_state = sim.solver.bodies.motion if moving else None

    def watch(s):
        c = np.array([c0_x + (body_speed * s.time if moving else 0.0), 0.5])
        r = x - c
        r -= np.round(r)  # periodic unit box
        enclosed = np.linalg.norm(r, axis=1) < 0.5 * diameter - 2.0 * h
        u = s.velocities()
        slip = np.linalg.norm(u[enclosed] - [body_speed, 0.0], axis=1)
        track["slip"] = max(track["slip"], float(np.max(slip, initial=0.0)))
        track["drho"] = max(track["drho"], float(np.max(np.abs(s.densities() - 1.0))))
        if motion_state is not None and s.step_count > 0:  # the step's enclosed-momentum rate (part of F)
            track["enclosed_momentum"] += float(motion_state.interior_dp.numpy()[0, 0]) * s.dt

    _run(sim, res, watch)
    hist = sim.history_arrays()
    c0 = sim.scene.fluid.sound_speed
    forces = hist["body_force"][:, 0, :2]
    res.numbers.update(max_speed=float(np.max(hist["max_speed"])), slip=track["slip"], max_drho=track["drho"],
                       final_force=float(np.linalg.norm(forces[-1])))  # fmt: skip
    res.checks += [
        Check("enclosed slip / U_b", track["slip"] / body_speed, 1e-6, why="interior forcing sets it each stage"),
        Check("force finite at every step", float(np.all(np.isfinite(forces))), 1.0, ">=", why="no blow-up"),
    ]
    if moving:
        carried = sim.scene.fluid.density * math.pi * (0.5 * diameter) ** 2 * body_speed
        res.checks += _momentum_checks(res, sim, hist, forces, carried, track["enclosed_momentum"])
        res.checks += [
            Check("max |rho - rho0| / rho0", track["drho"], 2.0 * body_speed / c0, why="water hammer U_b / c0, x 2"),
            Check("max speed / U_b", res.numbers["max_speed"] / body_speed, 2.0, why="potential flow U_b + jump U_b"),
        ]  # fmt: skip
    return res


def rotating_body(*, cells: int = 32, diameter: float = 0.375, surface_speed: float = 3.0, mach: float = 0.1,
                  reynolds: float = 100.0, t_end: float = 0.1, ghost_density: bool = False, device=None,
                  precision=None) -> CaseResult:
    """A cylinder spun up impulsively about its axis (``motion = "prescribed"``, angular velocity Omega with
    Omega R = ``surface_speed`` U) in a periodic box of fluid at rest.

    Checks: the enclosed fluid (farther than 2 h inside) turns rigidly to within 2 Omega dt of Omega R (the interior
    forcing sets Omega x r at every stage, but a step moves the particles along straight lines through the angle
    Omega dt, and the remeshing of that chord instead of the arc leaves an O(Omega dt) error); the net force on the
    body stays below 5% of the scale rho (Omega R)^2 d (a spinning cylinder in fluid at rest feels a torque but, by
    symmetry, no force: what remains is the lattice's asymmetry at d = 12 h); with ``ghost_density`` off mass is
    conserved to rounding, steps x unit roundoff (plain M4'; the ghost densities re-assign the density inside the
    body every step and drift the mass, measured 3.2e-3 over t = 0.1 here, so the check runs without them); the
    density stays within
    rho0 (1 +- 2 Omega R / c0) and no fluid moves faster than 1.5 Omega R (the wall speed plus the overshoot of an
    impulsive start); all finite.
    """
    res = CaseResult("rotating body", dict(cells=cells, surface_speed=surface_speed, mach=mach, t_end=t_end,
                                           ghost_density=ghost_density))  # fmt: skip
    radius = 0.5 * diameter
    omega = surface_speed / radius
    data = {"name": "rotating-body", "domain": {"dim": 2, "cells": [cells, cells]},
            "fluid": {"reynolds": reynolds, "mach": mach}, "initial": {"kind": "rest"},
            "bodies": [{"kind": "cylinder", "center": [0.5, 0.5], "diameter": diameter, "motion": "prescribed",
                        "angular_velocity": [omega]}],
            "effects": {"ghost_density": ghost_density},
            "time": {"t_end": t_end}, "numerics": {"remesh": "m4p"}, "output": {"diagnostics_every": 1}}  # fmt: skip
    sim = _new(data, device=device, precision=precision)
    h = sim.scene.domain.h
    r = sim.state.lattice.node_positions() - 0.5
    enclosed = np.linalg.norm(r, axis=1) < radius - 2.0 * h
    rigid = omega * np.stack([-r[:, 1], r[:, 0]], axis=1)
    track = {"slip": 0.0, "drho": 0.0}

    def watch(s):
        u = s.velocities()
        track["slip"] = max(track["slip"], float(np.max(np.linalg.norm(u[enclosed] - rigid[enclosed], axis=1))))
        track["drho"] = max(track["drho"], float(np.max(np.abs(s.densities() - 1.0))))

    _run(sim, res, watch)
    hist = sim.history_arrays()
    c0 = sim.scene.fluid.sound_speed
    forces = hist["body_force"][:, 0, :2]
    scale = sim.scene.fluid.density * surface_speed**2 * diameter
    res.numbers.update(max_speed=float(np.max(hist["max_speed"])), slip=track["slip"], max_drho=track["drho"],
                       max_force=float(np.max(np.linalg.norm(forces, axis=1))))  # fmt: skip
    res.checks += [
        Check("enclosed slip / (Omega R)", track["slip"] / surface_speed, 2.0 * omega * sim.dt,
              why="straight-line step through the angle Omega dt"),
        Check("max |F| / (rho (Omega R)^2 d)", res.numbers["max_force"] / scale, 0.05, why="no net force by symmetry"),
        Check("max |rho - rho0| / rho0", track["drho"], 2.0 * surface_speed / c0, why="start-up pulse, x 2"),
        Check("max speed / (Omega R)", res.numbers["max_speed"] / surface_speed, 1.5, why="wall speed + overshoot"),
        Check("force finite at every step", float(np.all(np.isfinite(forces))), 1.0, ">=", why="no blow-up"),
    ]
    res.numbers["mass_drift"] = _relative_mass_drift(hist)
    if not ghost_density:  # rounding only: at most one unit roundoff per step (float32 on the GPU: 2.5e-8 measured)
        res.checks.append(Check("mass drift", res.numbers["mass_drift"], res.steps * EPS[sim.precision],
                                why="plain M4' conserves mass; steps x unit roundoff"))  # fmt: skip
    return res


def fast_swimmer(*, period: float = 0.5, cells: tuple[int, int] = (128, 64), t_end: float = 0.1, device=None,
                 precision=None) -> CaseResult:
    """The coupled 2D swimmer at twice the paper's tail-beat frequency (``period`` = T / 2 by default) on a coarse
    lattice (h = 1/64 in a 2 x 1 box), from rest, with the moving frame: the deformation velocities and the start-up
    transient are twice the paper's.

    Checks: finite; mass drift under 1e-3 (Eq. 17 remeshing with ghost densities; the coupled runs measured 6e-5 at
    the paper's period); the fastest fluid particle under 3 times the fastest point of the body's deformation (the
    fluid is driven by the body; the deformation's peak speed is taken from the swimmer's own table); the swimmer's
    speed under the same bound; the density within rho0 (1 +- 2 V_max / c0)."""
    res = CaseResult("fast swimmer", dict(period=period, cells=list(cells), t_end=t_end))
    scene = load_scene("swimmer-2d").replace(**{
        "domain.cells": list(cells), "domain.length": [2.0, 1.0], "bodies.0.center": [1.0, 0.5],
        "bodies.0.period": period, "output.diagnostics_every": 5, "time.t_end": t_end, "output.fields_every": None,
    })  # fmt: skip
    sim = Simulation(scene, device=device, precision=precision)
    tab = SwimmerTable(SwimmerShape(length=scene.bodies[0].length, period=period), 2, scene.domain.h)
    v_max = max(float(np.max(np.linalg.norm(tab.interpolate(t)[1], axis=1))) for t in np.linspace(0, period, 33))
    track = {"drho": 0.0}

    def watch(s):
        track["drho"] = max(track["drho"], float(np.max(np.abs(s.densities() - 1.0))))

    _run(sim, res, watch)
    hist = sim.history_arrays()
    c0 = scene.fluid.sound_speed
    swim_speed = float(np.max(np.linalg.norm(hist["swimmer_velocity"], axis=1)))
    res.numbers.update(v_max=v_max, max_speed=float(np.max(hist["max_speed"])), swimmer_speed=swim_speed,
                       max_drho=track["drho"])  # fmt: skip
    res.checks += [
        Check("non-finite values", float(np.max(hist["nonfinite"])), 0.0, why="no blow-up"),
        Check("mass drift", _relative_mass_drift(hist), 1e-3, why="Eq. 17 + ghost densities, measured 6e-5 at T"),
        Check("max fluid speed / V_max", res.numbers["max_speed"] / v_max, 3.0, why="driven by the body"),
        Check("swimmer speed / V_max", swim_speed / v_max, 3.0, why="driven by its own deformation"),
        Check("max |rho - rho0| / rho0", track["drho"], 2.0 * v_max / c0, why="pulse of the start, x 2"),
    ]
    return res


def thin_swimmer_3d(*, cells: tuple[int, int, int] = (264, 176, 176), t_end: float = 1.6, normalise: bool = True,
                    device=None, precision=None) -> CaseResult:
    """The 3D swimmer scene at a lattice where the body is thinner than 2 h over much of its length (h = 1/88 by
    default: with plain M4' forcing the largest eigenvalue of interpolation o spreading is 2.1-2.45 and the run blew
    up at t = 1.40, float32 and float64 alike; ``normalise`` = numerics.ib_normalise, the scene's default). A GPU
    case (8.2M particles); t_end = 1.6 passes the old failure.

    Checks: finite; mass drift under 1e-4 (measured -4.9e-6 to t = 2.12 with the normalisation); the fastest fluid
    particle under 3 times the fastest point of the body's deformation."""
    res = CaseResult("thin 3D swimmer", dict(cells=list(cells), t_end=t_end, normalise=normalise))
    scene = load_scene("swimmer-3d").replace(**{
        "domain.cells": list(cells), "numerics.ib_normalise": normalise, "output.diagnostics_every": 10,
        "time.t_end": t_end, "output.fields_every": None,
    })  # fmt: skip
    sim = Simulation(scene, device=device, precision=precision)
    b = scene.bodies[0]
    tab = SwimmerTable(SwimmerShape(length=b.length, period=b.period), 3, scene.domain.h)
    v_max = max(float(np.max(np.linalg.norm(tab.interpolate(t)[1], axis=1))) for t in np.linspace(0, b.period, 33))
    _run(sim, res)
    hist = sim.history_arrays()
    res.numbers.update(v_max=v_max, max_speed=float(np.max(hist["max_speed"])),
                       forcing_gain=sim.solver.bodies.forcing_gain)  # fmt: skip
    res.checks += [
        Check("non-finite values", float(np.max(hist["nonfinite"])), 0.0, why="no blow-up"),
        Check("mass drift", _relative_mass_drift(hist), 1e-4, why="measured -4.9e-6 to t = 2.12 (H100)"),
        Check("max fluid speed / V_max", res.numbers["max_speed"] / v_max, 3.0, why="driven by the body"),
    ]
    return res


# --- long runs, disorder, precision ---------------------------------------------------------------------------------
def long_periodic(*, steps: int = 15000, cells: int = 16, reynolds: float = 100.0, mach: float = 0.2,
                  remesh: str = "m4p", every: int = 100, device=None, precision=None) -> CaseResult:  # fmt: skip
    """A long run of the periodic Taylor-Green vortex with viscosity (``steps`` steps, records every ``every``).

    Checks: the kinetic energy never grows between records beyond the energy of round-off velocity noise,
    rho0 V (eps U)^2 / 2; with m4p the mass is exact (drift <= steps x unit roundoff) and the momentum stays zero
    (to steps x unit roundoff of the momentum scale rho0 U V).
    """
    res = CaseResult("long periodic run", dict(steps=steps, cells=cells, reynolds=reynolds, mach=mach, remesh=remesh))
    data = _taylor_green(cells, **{"fluid.reynolds": reynolds, "fluid.mach": mach, "numerics.remesh": remesh,
                                   "output.diagnostics_every": every})  # fmt: skip
    dt = scene_from_dict(data).time_step()
    data["time"] = {"t_end": steps * dt}
    sim = _new(data, device=device, precision=precision)
    _run(sim, res)
    hist = sim.history_arrays()
    k = hist["kinetic_energy"]
    eps = EPS[sim.precision]
    floor = 0.5 * (eps * 1.0) ** 2  # rho0 = U = V = 1
    res.numbers.update(kinetic_energy_ratio=float(k[-1] / k[0]), t_end=sim.time)
    res.checks.append(Check("largest kinetic energy increase", float(np.max(np.diff(k))), floor,
                            why="viscous decay; round-off noise floor"))  # fmt: skip
    if remesh == "m4p":
        res.checks += [
            Check("relative mass drift", _relative_mass_drift(hist), res.steps * eps, why="M4' conserves mass"),
            Check("|momentum|", float(np.max(np.abs(hist["momentum"]))), res.steps * eps, why="conserved, zero"),
        ]
    return res


def disordered_start(*, cells: int = 16, amplitude: float = 0.35, remesh: str = "m4p", t_end: float = 0.15,
                     neighbours: str = "lattice", seed: int = 0, device=None,
                     precision=None) -> CaseResult:  # fmt: skip
    """The Taylor-Green vortex started from particles displaced by up to ``amplitude`` h on each axis (uniformly at
    random), with numerics.max_displacement = 0.5 so that the lattice neighbour table covers every pair:
    |d_p - d_q| <= 2 sqrt(dim) amplitude h <= 2 max_displacement h.

    Checks: one remeshing of the disordered particles puts every particle back on its node (d = 0, v = h^d) and,
    with m4p, conserves mass and momentum to rounding (16 additions per node); the run from the disordered start
    never gains kinetic energy, keeps its mass (m4p), and stays within the disorder's sampling error of the run from
    ordered particles: the velocities u(X) now sit at X + d, an error of at most max |grad u| max |d| =
    k U sqrt(dim) amplitude h, which a stable scheme does not amplify.
    """
    params = dict(cells=cells, amplitude=amplitude, remesh=remesh, neighbours=neighbours)
    res = CaseResult("disordered start", params)
    if 2.0 * amplitude > 1.0:  # per axis; the pair bound below needs sqrt(dim) amplitude <= max_displacement
        raise ValueError(f"amplitude {amplitude} h: the lattice neighbour table covers displacements up to 0.5 h")
    data = _taylor_green(cells, **{"numerics.remesh": remesh, "numerics.neighbours": neighbours,
                                   "numerics.max_displacement": 0.5, "time.t_end": t_end})  # fmt: skip
    sims = [_new(data, device=device, precision=precision) for _ in range(3)]  # ordered, disordered, remesh probe
    ordered, sim, probe = sims
    dim, hh = sim.scene.domain.dim, sim.scene.domain.h
    disp = np.random.default_rng(seed).uniform(-amplitude, amplitude, (sim.state.count, dim)) * hh
    for s in (sim, probe):
        s.state.set(d=disp)
        s.history = {k: [] for k in s.history}
        s.record()
    eps = EPS[sim.precision]
    before = probe.totals()
    probe.solver.remesh()
    after = probe.totals()
    d_max = float(np.max(np.abs(probe.state.d.numpy())))
    ev_max = float(np.max(np.abs(probe.state.eps_v.numpy())))
    _run(sim, res)
    ordered.run()
    hist = sim.history_arrays()
    diff = float(np.max(np.abs(sim.velocities() - ordered.velocities())))
    sampling = 2.0 * math.pi * sim.scene.fluid.velocity * math.sqrt(dim) * amplitude * hh
    momentum_scale = before["mass"] * sim.scene.fluid.velocity
    remesh_dp = float(np.max(np.abs(after["momentum"] - before["momentum"])))
    res.numbers.update(diff_to_ordered=diff, sampling_error=sampling, tg_error=taylor_green_error(sim),
                       tg_error_ordered=taylor_green_error(ordered), remesh_momentum_change=remesh_dp)  # fmt: skip
    res.checks += [
        Check("max |d| after one remeshing", d_max, 0.0, why="order restored"),
        Check("max |v / h^d - 1| after one remeshing", ev_max, 0.0, why="order restored"),
        Check("largest kinetic energy increase", float(np.max(np.diff(hist["kinetic_energy"]))), 0.0,
              why="viscous decay"),  # fmt: skip
        Check("max |u - u_ordered|", diff, sampling, why="sampling error of the disorder, not amplified"),
    ]
    if remesh == "m4p":
        res.checks += [
            Check("remeshing: relative mass change", abs(after["mass"] / before["mass"] - 1.0), 4**dim * eps,
                  why="M4' conserves mass"),
            Check("remeshing: momentum change / (M U)", res.numbers["remesh_momentum_change"] / momentum_scale,
                  4**dim * eps, why="M4' conserves momentum"),
            Check("relative mass drift of the run", _relative_mass_drift(hist), res.steps * eps,
                  why="M4' conserves mass"),
        ]  # fmt: skip
    return res


def precision_drift(*, cells: int = 16, mach: float = 0.01, t_end: float = 0.25, remesh: str = "m4p-eq17",
                    chunks: int = 8, device=None) -> CaseResult:  # fmt: skip
    """The same Taylor-Green run in float32 and float64 on one device: how far float32 drifts.

    A stable scheme does not amplify rounding, so after N steps the float32 velocity differs by at most every
    rounding of u added coherently: N (s + 4^d + 1) eps32 U (s stage updates, 4^d M4' scatter additions and one
    division per step). The density perturbation inherits it through the acoustic impedance, plus its own
    rounding: N (s + 4^d + 1) eps32 (rho0 U / c0 + max |drho|); mass likewise, relative to max |drho| / rho0. Were
    the pressure formed from full densities (the low-Mach float32 trap), the error per step would be
    c0 CFL eps32 rho0, which at Mach 0.01 is tens of times the bound.
    """
    res = CaseResult("float32 vs float64", dict(cells=cells, mach=mach, t_end=t_end, remesh=remesh))
    data = _taylor_green(cells, **{"fluid.mach": mach, "numerics.remesh": remesh, "time.t_end": t_end,
                                   "output.diagnostics_every": 1000})  # fmt: skip
    a = _new(data, device=device, precision="float64")
    b = _new(data, device=device, precision="float32")
    total = int(round(t_end / a.dt))
    per = max(1, total // chunks)
    du_ratio = drho_ratio = mass_ratio = 0.0
    dim = a.scene.domain.dim
    n_round = a.scene.tableau.stages + 4**dim + 1
    c0 = a.scene.fluid.sound_speed
    t0 = _time.perf_counter()
    while a.step_count < total:
        n = min(per, total - a.step_count)
        a.step(n)
        b.step(n)
        bound = a.step_count * n_round * EPS["float32"]
        ua = float(np.max(np.abs(a.velocities())))
        dr_a = a.densities() - 1.0
        du = float(np.max(np.abs(a.velocities() - b.velocities())))
        drho = float(np.max(np.abs(dr_a - (b.densities() - 1.0))))
        ta, tb = a.totals(), b.totals()
        du_ratio = max(du_ratio, du / (bound * max(ua, 1e-300)))
        drho_ratio = max(drho_ratio, drho / (bound * (ua / c0 + float(np.max(np.abs(dr_a))))))
        mass_ratio = max(mass_ratio, abs(tb["mass"] - ta["mass"]) / ta["mass"] / (bound * np.max(np.abs(dr_a))))
    res.wall = _time.perf_counter() - t0
    res.steps, res.particles, res.device, res.precision = a.step_count, a.state.count, str(a.device), "32 vs 64"
    res.numbers.update(du_final=du, drho_final=drho, du_over_bound=du_ratio)
    why = "coherent rounding, not amplified"
    res.checks += [
        Check("velocity drift / (N n eps32 U)", du_ratio, 1.0, why=why),
        Check("density drift / (N n eps32 (rho0 U / c0 + |drho|))", drho_ratio, 1.0, why=why),
        Check("mass drift / (N n eps32 |drho| / rho0)", mass_ratio, 1.0, why=why),
    ]
    return res


def bitwise_repeat(*, scene: dict | None = None, steps: int = 50, device=None, precision=None) -> CaseResult:
    """Two identical runs: the largest difference of their final states (0 on the CPU, where every launch is
    serial; on CUDA atomic float additions land in varying order)."""
    data = scene or _taylor_green(16)
    res = CaseResult("run-to-run repeat", dict(steps=steps))
    states = []
    for _ in range(2):
        sim = _new(data, device=device, precision=precision)
        t0 = _time.perf_counter()
        sim.step(steps)
        res.wall += _time.perf_counter() - t0
        states.append({k: a.numpy().copy() for k, a in sim.state.carried_arrays().items()})
    res.steps, res.particles, res.device, res.precision = steps, sim.state.count, str(sim.device), sim.precision
    diff = {k: float(np.max(np.abs(states[0][k].astype(np.float64) - states[1][k]))) for k in states[0]}
    same = all(states[0][k].tobytes() == states[1][k].tobytes() for k in states[0])
    res.numbers.update(bit_identical=same, **{f"max diff {k}": v for k, v in diff.items()})
    return res
