"""Body flows with exact answers, for measuring the body coupling (tests/test_body_coupling.py, docs/method.md).

* Circular Couette flow: fluid between a cylinder of radius R1 spinning at Omega and a fixed outer one of radius R2
  (a cylinder with ``inside = true``), centre off the lattice nodes. u_theta = A r + B / r, A = -Omega R1^2 /
  (R2^2 - R1^2), B = Omega R1^2 R2^2 / (R2^2 - R1^2); torque per unit length 4 pi mu B on each, opposite.
* Inclined channel: plane Poiseuille flow between the faces of a slab at slope 1/2 (periods [-1, 1] in a box 1 x
  1/2), driven by the acceleration G along the channel: u = G s (H - s) / (2 nu), wall shear mu G H / (2 nu).
* Galilean pair: a cylinder moving at U through fluid at rest, and the same cylinder fixed in fluid streaming at -U
  (the same flow in the body's frame), in the same periodic box.
* Square array of cylinders: Stokes flow through the periodic box with one cylinder (volume fraction phi), driven by
  the acceleration g on the fluid. The drag per unit length on the cylinder is the fluid's body force rho g V_fluid;
  the reference's force F of the equivalent pressure-driven flow also holds g V_cylinder from the mean pressure
  gradient (F = rho g V_cell), and F / (mu U) of Sangani & Acrivos' series (1982) gives the mean velocity U over
  the cell (about 0.2% above the exact one at phi = 0.1257).

Steady cases start from the exact field and run a few viscous times of the gap, so the measured error is that of
the discrete steady state.
"""

import math
from collections.abc import Callable

import numpy as np

from .scene import Scene, scene_from_dict
from .simulation import Simulation

# geometry of the Couette case (box of side 1): centre off the nodes at every resolution used
COUETTE_CENTER = (0.5 + 0.0123, 0.5 - 0.0171)
COUETTE_R1, COUETTE_R2 = 0.15, 0.3
COUETTE_NU = 0.1
# the control volumes of the torque (warp_rsph.ghost.control_volume_forces: body, shell from a to b): the inner half
# of the gap for the inner cylinder, the outer half for the outer one (disjoint), and the whole gap
COUETTE_MID = 0.5 * (COUETTE_R1 + COUETTE_R2)
COUETTE_SHELLS = ((0, COUETTE_R1, COUETTE_MID), (1, COUETTE_MID, COUETTE_R2), (0, COUETTE_R1, COUETTE_R2))


def couette_scene(cells: int, coupling: str = "direct-forcing", t_end: float = 0.1, mach: float = 0.1,
                  **numerics) -> Scene:  # fmt: skip
    """Inner cylinder of radius 0.15 at speed Omega R1 = 1, outer radius 0.3, nu = 0.1 (Re = 1.5 on the gap)."""
    omega = 1.0 / COUETTE_R1
    return scene_from_dict({
        "name": "couette",
        "domain": {"dim": 2, "cells": [cells, cells]},
        "fluid": {"reynolds": 1.0 / COUETTE_NU, "mach": mach},
        "initial": {"kind": "rest"},
        "time": {"t_end": t_end},
        "numerics": {"body_coupling": coupling, **numerics},
        "bodies": [
            {"kind": "cylinder", "name": "inner", "center": list(COUETTE_CENTER), "diameter": 2 * COUETTE_R1,
             "motion": "prescribed", "velocity": [0.0, 0.0], "angular_velocity": [omega]},
            {"kind": "cylinder", "name": "outer", "center": list(COUETTE_CENTER), "diameter": 2 * COUETTE_R2,
             "inside": True},
        ],
        "output": {"diagnostics_every": 1000000, "fields_every": None, "guard_every": None},
    })  # fmt: skip


def couette_exact(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u exact (n, 2), r, mask of the fluid) at the points x (scene coordinates)."""
    omega = 1.0 / COUETTE_R1
    r1, r2 = COUETTE_R1, COUETTE_R2
    a = -omega * r1**2 / (r2**2 - r1**2)
    b = omega * r1**2 * r2**2 / (r2**2 - r1**2)
    rel = x - np.asarray(COUETTE_CENTER)
    r = np.linalg.norm(rel, axis=1)
    ut = a * r + b / np.maximum(r, 1e-12)
    u = np.stack([-rel[:, 1], rel[:, 0]], axis=1) / np.maximum(r, 1e-12)[:, None] * ut[:, None]
    return u, r, (r > r1) & (r < r2)


def couette_vorticity_exact() -> float:
    """The vorticity of the Couette field, 2 A, the same everywhere in the gap (on both walls too)."""
    omega = 1.0 / COUETTE_R1
    return -2.0 * omega * COUETTE_R1**2 / (COUETTE_R2**2 - COUETTE_R1**2)


def boundary_layer_exact(x: np.ndarray, center, radius: float, thickness: float,
                         edge_speed: float = 1.5) -> tuple[np.ndarray, Callable[[np.ndarray], np.ndarray]]:
    """A wall layer around a fixed cylinder, for the wall fits (not a solution of the flow equations): outside the
    cylinder u = U_e(theta) (1 - exp(-y / delta)) e_theta, y = r - R, U_e = ``edge_speed`` sin(theta); inside 0.
    Its wall vorticity is U_e(theta) / delta, returned as a function of the points' offsets from the centre.
    ``x``: (n, 2) in the frame of ``center``. With delta = d / 10 it has about the wall layer of the cylinder at
    Re = 40 (peak wall vorticity 15 U / d against the simulated 12.4-13.7; docs/method.md, "The wall vorticity")."""
    rel = x - np.asarray(center)
    r = np.linalg.norm(rel, axis=1)
    th = np.arctan2(rel[:, 1], rel[:, 0])
    ut = np.where(r > radius, edge_speed * np.sin(th) * (1.0 - np.exp(-(r - radius) / thickness)), 0.0)

    def wall_vorticity(offsets: np.ndarray) -> np.ndarray:
        return edge_speed * np.sin(np.arctan2(offsets[:, 1], offsets[:, 0])) / thickness

    return np.stack([-np.sin(th) * ut, np.cos(th) * ut], axis=1), wall_vorticity


def couette_torque_exact(mu: float) -> float:
    omega = 1.0 / COUETTE_R1
    r1, r2 = COUETTE_R1, COUETTE_R2
    return 4.0 * math.pi * mu * omega * r1**2 * r2**2 / (r2**2 - r1**2)


# the inclined channel: slab at slope 1/2 in the box 1 x 1/2; the channel (fluid) is H wide
CHANNEL_WIDTH = 0.2
CHANNEL_NU = 0.1
CHANNEL_CENTER = (0.5 + 0.0117, 0.25 + 0.0063)  # a point of the slab's mid-line, off the nodes
CHANNEL_PERIODS = (-1, 1)
# the same channel along the lattice's x axis (a slab with periods [0, 1]), both faces off the lattice lines at
# h = 1/32, 1/48, 1/64: the shear of the inclined one without its inclination (the remeshing's dispersion, below)
CHANNEL_ALIGNED = {"periods": (0, 1), "center": (0.5 + 0.0117, 0.25 + 0.0134)}


def channel_geometry(periods=CHANNEL_PERIODS) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(unit normal n, unit tangent t, spacing of the slab's repeats, slab thickness)."""
    k = np.array([periods[0] / 1.0, periods[1] / 0.5])
    n = k / np.linalg.norm(k)
    t = np.array([n[1], -n[0]])
    if t[0] < 0:
        t = -t
    spacing = 1.0 / np.linalg.norm(k)
    return n, t, spacing, spacing - CHANNEL_WIDTH


def channel_scene(cells: int, coupling: str = "direct-forcing", t_end: float = 0.15, mach: float = 0.1,
                  periods=CHANNEL_PERIODS, center=CHANNEL_CENTER, **numerics) -> Scene:  # fmt: skip
    """Box 1 x 1/2 of cells x cells/2 nodes; channel width 0.2, nu = 0.1, peak speed 1 (G = 8 nu / H^2).
    ``periods`` / ``center``: another slab (CHANNEL_ALIGNED: the same channel along the lattice's x axis)."""
    n, t, spacing, thickness = channel_geometry(periods)
    g = 8.0 * CHANNEL_NU / CHANNEL_WIDTH**2
    return scene_from_dict({
        "name": "inclined-channel",
        "domain": {"dim": 2, "cells": [cells, cells // 2], "length": [1.0, 0.5]},
        "fluid": {"reynolds": 1.0 / CHANNEL_NU, "mach": mach},
        "initial": {"kind": "rest"},
        "effects": {"body_force": list(g * t)},
        "time": {"t_end": t_end},
        "numerics": {"body_coupling": coupling, **numerics},
        "bodies": [{"kind": "slab", "center": list(center), "thickness": thickness, "periods": list(periods)}],
        "output": {"diagnostics_every": 1000000, "fields_every": None, "guard_every": None},
    })  # fmt: skip


def channel_exact(x: np.ndarray, periods=CHANNEL_PERIODS, center=CHANNEL_CENTER) -> tuple[np.ndarray, np.ndarray]:
    """(u exact (n, 2), mask of the fluid) at the points x: s is the distance from the face below the channel."""
    n, t, spacing, thickness = channel_geometry(periods)
    eta = (x - np.asarray(center)) @ n / spacing
    eta = eta - np.floor(eta)  # in [0, 1): the slab is within thickness / 2 of 0 and of 1
    s = eta * spacing - 0.5 * thickness
    fluid = (s > 0.0) & (s < CHANNEL_WIDTH)
    g = 8.0 * CHANNEL_NU / CHANNEL_WIDTH**2
    speed = np.where(fluid, g * s * (CHANNEL_WIDTH - s) / (2.0 * CHANNEL_NU), 0.0)
    return speed[:, None] * t[None, :], fluid


def channel_wall_shear_exact(mu: float) -> float:
    g = 8.0 * CHANNEL_NU / CHANNEL_WIDTH**2
    return mu * g * CHANNEL_WIDTH / (2.0 * CHANNEL_NU)


def start_from(sim: Simulation, u: np.ndarray) -> Simulation:
    """Set the initial velocity of the fluid (host array over all particles) and make the state consistent."""
    sim.state.set(u=u)
    sim.solver.prepare(sim.time)
    return sim


def run_couette(cells: int, coupling: str = "direct-forcing", scene_set: dict | None = None, **kw) -> dict:
    """Run the Couette case from the exact field; returns the velocity error (L-inf over the fluid / Omega R1), the
    torques on both cylinders (surface traction) and their exact magnitude. ``scene_set``: dotted scene keys to
    replace (as run_channel's)."""
    scene = couette_scene(cells, coupling, **kw)
    if scene_set:
        scene = scene.replace(**scene_set)
    sim = Simulation(scene, device="cpu", precision="float64")
    x = sim.state.lattice.node_positions()
    u0, _, fluid = couette_exact(x)
    start_from(sim, np.where(fluid[:, None], u0, 0.0))
    sim.run()
    x = sim.state.lattice.node_positions() + sim.state.d.numpy()
    exact, _, fluid = couette_exact(x)
    err = float(np.abs(sim.velocities()[fluid] - exact[fluid]).max())
    torques = sim.solver.bodies.surface_torques()
    mu = scene.fluid.density * scene.fluid.kinematic_viscosity
    cv = sim.solver.bodies.control_volume_torques(COUETTE_SHELLS)
    # the wall vorticity of the surface fit (warp_rsph.ghost.wall_vorticity) against 2 A: RMS over each cylinder's
    # points, relative
    wall, body, exact_w = sim.solver.bodies.wall_vorticity(), sim.solver.bodies.points.body, couette_vorticity_exact()
    wall_err = [float(np.sqrt(np.mean((wall[body == b] - exact_w) ** 2)) / abs(exact_w)) for b in (0, 1)]
    return {"cells": cells, "h": scene.domain.h, "error": err, "torque_inner": float(torques[0]),
            "torque_outer": float(torques[1]), "torque_exact": couette_torque_exact(mu), "cv_inner": float(cv[0]),
            "cv_outer": float(cv[1]), "cv_gap": float(cv[2]), "wall_vorticity_error": wall_err,
            "steps": sim.step_count}


def run_channel(cells: int, coupling: str = "direct-forcing", periods=CHANNEL_PERIODS, center=CHANNEL_CENTER,
                scene_set: dict | None = None, **kw) -> dict:  # fmt: skip
    """Run the inclined channel from the exact field; returns the velocity error (L-inf over the fluid / peak) and
    the mean wall shear along the channel on the two faces (surface traction; ``wall_shear_faces``: each face's)
    against the exact one. ``scene_set``: dotted scene keys to replace (e.g. {"time.integrator": "euler"})."""
    scene = channel_scene(cells, coupling, periods=periods, center=center, **kw)
    if scene_set:
        scene = scene.replace(**scene_set)
    sim = Simulation(scene, device="cpu", precision="float64")
    x = sim.state.lattice.node_positions()
    u0, fluid = channel_exact(x, periods, center)
    start_from(sim, u0)
    sim.run()
    x = sim.state.lattice.node_positions() + sim.state.d.numpy()
    exact, fluid = channel_exact(x, periods, center)
    err = float(np.abs(sim.velocities()[fluid] - exact[fluid]).max())
    traction, area = sim.solver.bodies.surface_tractions()
    n, t, spacing, thickness = channel_geometry(periods)
    shear = float((traction @ t * area).sum() / area.sum())
    # each face's mean: the antisymmetric part of the error (the shear's dispersion, docs/method.md) cancels in the
    # mean over both, and is what each face's shows
    face = sim.solver.bodies.points.normal @ n > 0.0
    faces = [float((traction[f] @ t * area[f]).sum() / area[f].sum()) for f in (face, ~face)]
    mu = scene.fluid.density * scene.fluid.kinematic_viscosity
    return {"cells": cells, "h": scene.domain.h, "error": err, "wall_shear": shear, "wall_shear_faces": faces,
            "wall_shear_exact": channel_wall_shear_exact(mu), "steps": sim.step_count}


def run_shear_wave(cells: int, periods=CHANNEL_PERIODS, t_end: float = 0.02, dt_factor: float = 1.0,
                   remesh: str | None = None) -> dict:  # fmt: skip
    """The remeshing's dispersion on a shear flow across the lattice, no bodies: the decaying wave u = sin(K s) t
    (s along the normal of the slab with ``periods`` in the channel's 1 x 1/2 box, K = 2 pi |k|, t the tangent; nu =
    0.1, Mach 0.1), an exact Navier-Stokes solution. Remeshing particles displaced by delta = u dt, M4' conserves the
    moments up to the second but not the third (sum_j M4'(a - j) (j - a)^3 = a + O(a^2)), so every step adds
    -(h^2 / 6) sum_a d_a^3 (delta_a rho u), zero for a flow along a lattice axis; for the wave a source
    (2/3) h^2 c K^3 sin(2 K s) t per unit time, c = sum_a n_a^3 t_a (6/25 at slope 1/2), whose mode decays at
    4 nu K^2. Returns the sin(2 K s) and cos(2 K s) harmonics of u . t at t_end and that prediction
    (``dt_factor`` scales the stable time step: the prediction is its limit dt -> 0; ``remesh``: numerics.remesh,
    the default M4' with Eq. 17 if None; the prediction is the one for M4': "lambda42" conserves the third moment
    too)."""
    nu = 0.1
    h = 1.0 / cells
    scene = scene_from_dict({
        "name": "shear-wave",
        "domain": {"dim": 2, "cells": [cells, cells // 2], "length": [1.0, 0.5]},
        "fluid": {"reynolds": 1.0 / nu, "mach": 0.1},
        "initial": {"kind": "rest"},
        "time": {"t_end": t_end},
        "output": {"diagnostics_every": 1000000, "fields_every": None, "guard_every": None},
    })  # fmt: skip
    if dt_factor != 1.0:
        scene = scene.replace(**{"time.dt": dt_factor * scene.time_step()})
    if remesh is not None:
        scene = scene.replace(**{"numerics.remesh": remesh})
    n, t, spacing, thickness = channel_geometry(periods)
    big_k = 2.0 * math.pi / spacing
    sim = Simulation(scene, device="cpu", precision="float64")
    x = sim.state.lattice.node_positions()
    start_from(sim, np.sin(big_k * (x @ n))[:, None] * t[None, :])
    sim.run()
    x = sim.state.lattice.node_positions() + sim.state.d.numpy()
    s, ut = x @ n, sim.velocities() @ t
    c = float(np.sum(n**3 * t))
    rate = nu * big_k**2
    tt = sim.time
    growth = math.exp(-4.0 * rate * tt) * math.expm1(2.0 * rate * tt) / (2.0 * rate)  # int_0^t e^-4r(t-t') e^-2rt'
    predicted = (2.0 / 3.0) * h**2 * c * big_k**3 * growth
    return {"cells": cells, "h": h, "harmonic": float(2.0 * np.mean(ut * np.sin(2.0 * big_k * s))),
            "harmonic_cos": float(2.0 * np.mean(ut * np.cos(2.0 * big_k * s))), "predicted": float(predicted),
            "mode": float(2.0 * np.mean(ut * np.sin(big_k * s))), "mode_exact": math.exp(-rate * tt),
            "steps": sim.step_count}


GALILEAN_D = 0.25
GALILEAN_CENTER = (0.5 + 0.0123, 0.5 - 0.0171)
GALILEAN_CENTER_Z = 0.5 + 0.0089  # the sphere's (dim = 3)


def galilean_scene(cells: int, moving: bool, coupling: str = "direct-forcing", t_end: float = 0.25,
                   mach: float = 0.2, reynolds: float = 20.0, *, dim: int = 2, diameter: float = GALILEAN_D,
                   **numerics) -> Scene:  # fmt: skip
    """A cylinder (``dim`` 2) or sphere (3) of d = 0.25 (``diameter``) in the unit periodic box at Re = U d / nu = 20:
    moving at U = 1 through fluid at rest, or fixed in fluid starting at -U."""
    zero = [0.0] * (dim - 1)
    center = list(GALILEAN_CENTER) + ([GALILEAN_CENTER_Z] if dim == 3 else [])
    body = {"kind": "cylinder" if dim == 2 else "sphere", "center": center, "diameter": diameter}
    if moving:
        body.update(motion="prescribed", velocity=[1.0] + zero)
    initial = {"kind": "rest"} if moving else {"kind": "uniform", "velocity": [-1.0] + zero}
    return scene_from_dict({
        "name": "galilean",
        "domain": {"dim": dim, "cells": [cells] * dim},
        "fluid": {"reynolds": reynolds, "mach": mach, "length": diameter},
        "initial": initial,
        "time": {"t_end": t_end},
        "numerics": {"body_coupling": coupling, **numerics},
        "bodies": [body],
        "output": {"diagnostics_every": 1000000, "fields_every": None, "guard_every": None},
    })  # fmt: skip


def run_galilean(cells: int, coupling: str = "direct-forcing", windows=((0.125, 0.25),), scene_set: dict | None = None,
                 device: str = "cpu", *, every: int = 1, **kw) -> dict:  # fmt: skip
    """Drag (the force along -x) history of both; returns for each window (t0, t1) the mean drags, their relative
    difference (``change``: (moving - fixed) / fixed; ``difference``: its size), the largest step-to-step jump of
    each drag in it and its largest spike |D_k - (D_k-1 + D_k+1) / 2| (for the moving body: with the particles it
    uncovers); keys suffixed by the window's index (none for the first). The drag is the coupling's force every
    ``every`` steps (``forces(time)``: a control volume's rate is then taken over those steps, as between a run's
    records). ``scene_set``: dotted scene keys to replace (e.g. {"time.integrator": "euler"}); ``device``: where
    both run (float64)."""
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"every must be a whole number of steps >= 1, got {every!r}")
    t_end = max(w[1] for w in windows)
    hist = {}
    for moving in (True, False):
        scene = galilean_scene(cells, moving, coupling, t_end=t_end, **kw)
        sim = Simulation(scene.replace(**scene_set) if scene_set else scene, device=device, precision="float64")
        drag = []
        while sim.time < t_end - 1e-12:
            sim.step(every)
            drag.append((sim.time, -sim.solver.bodies.forces(sim.time)[0, 0]))  # the time: a control volume's rate
        hist["moving" if moving else "fixed"] = np.asarray(drag)
    out = {"cells": cells, "steps": sim.step_count, "records": len(hist["fixed"])}
    for i, (t0, t1) in enumerate(windows):
        tag = "" if i == 0 else f"_{i}"
        for key, drag in hist.items():
            sel = (drag[:, 0] > t0) & (drag[:, 0] <= t1 + 1e-12)
            out[key + tag] = float(drag[sel, 1].mean())
            out[key + "_jump" + tag] = float(np.abs(np.diff(drag[sel, 1])).max())
            d = drag[sel, 1]
            out[key + "_spike" + tag] = float(np.abs(d[1:-1] - 0.5 * (d[:-2] + d[2:])).max())
        out["change" + tag] = (out["moving" + tag] - out["fixed" + tag]) / abs(out["fixed" + tag])
        out["difference" + tag] = abs(out["change" + tag])
    out["history"] = {k: v.tolist() for k, v in hist.items()}
    return out


ARRAY_D = 0.4  # volume fraction pi d^2 / 4 = 0.1257 in the unit box
ARRAY_G = 20.0
ARRAY_OFFSET = 0.13  # [h] the centre off the nodes along each axis
ARRAY_SHELL = (1.2, 2.4)  # [radii] the control volume of the force


def sangani_acrivos_square(phi: float) -> float:
    """F / (mu U) per unit length of a square array of cylinders in Stokes flow, U the mean velocity over the cell
    and F the drag with the mean pressure gradient's part (Sangani & Acrivos 1982, Int. J. Multiphase Flow 8, 193:
    their series for the square array, 24.81 at phi = 0.1 against their multipole table's 24.83)."""
    return 4.0 * math.pi / (-0.5 * math.log(phi) - 0.738 + phi - 0.887 * phi**2 + 2.039 * phi**3)


def sangani_acrivos_cubic(phi: float) -> float:
    """Drag factor K = F / (6 pi mu a U) of a simple cubic array of spheres in Stokes flow (Sangani & Acrivos 1982,
    Int. J. Multiphase Flow 8, 343; the series in phi^(1/3), good to well under 1% at phi = 0.03)."""
    c = phi ** (1.0 / 3.0)
    return 1.0 / (1.0 - 1.7601 * c + phi - 1.5593 * phi**2 + 3.9799 * c**8 - 3.0734 * c**10)


def cylinder_array_scene(cells: int, coupling: str = "direct-forcing", t_end: float = 0.6, mach: float = 0.02,
                         **numerics) -> Scene:  # fmt: skip
    """The square array: a cylinder of d = 0.4 in the unit periodic box, off the nodes by 0.13 h, nu = 1 (Re = 1 on
    the box, U d / nu = 0.26 at the steady U), from rest under g = 20 along x; by t = 0.6 U is steady to 0.02% with
    the direct forcing (t = 0.6-1.2), while the ghost coupling's wanders by 0.2%."""
    return _array_scene(2, cells, coupling, t_end, mach, numerics)


def sphere_array_scene(cells: int, coupling: str = "direct-forcing", t_end: float = 1.5, mach: float = 0.02,
                       **numerics) -> Scene:  # fmt: skip
    """The simple cubic array: a sphere of d = 0.4 in the unit periodic box (phi = 0.0335), off the nodes by 0.13 h
    along each axis, nu = 1, from rest under g = 20 along x (benchmarks/sphere_array.py; steady by about t = 1.5;
    15 cells at least, for the kernel's margin)."""
    return _array_scene(3, cells, coupling, t_end, mach, numerics)


def _array_scene(dim: int, cells: int, coupling: str, t_end: float, mach: float, numerics: dict) -> Scene:
    return scene_from_dict({
        "name": "cylinder-array" if dim == 2 else "sphere-array",
        "domain": {"dim": dim, "cells": [cells] * dim},
        "fluid": {"reynolds": 1.0, "mach": mach},
        "initial": {"kind": "rest"},
        "effects": {"body_force": [ARRAY_G] + [0.0] * (dim - 1)},
        "time": {"t_end": t_end},
        "numerics": {"body_coupling": coupling, **numerics},
        "bodies": [{"kind": "cylinder" if dim == 2 else "sphere", "center": [0.5 + ARRAY_OFFSET / cells] * dim,
                    "diameter": ARRAY_D}],
        "output": {"diagnostics_every": 1000000, "fields_every": None, "guard_every": None},
    })  # fmt: skip


def array_reference_u(dim: int, fluid) -> float:
    """The mean velocity over the cell that Sangani & Acrivos' series gives for the array (``dim`` 2: the cylinders',
    3: the spheres'), the reference's force being rho g V_cell (unit cell)."""
    force = fluid.density * ARRAY_G
    mu = fluid.density * fluid.kinematic_viscosity
    if dim == 2:
        return force / (mu * sangani_acrivos_square(math.pi * ARRAY_D**2 / 4.0))
    return force / (6.0 * math.pi * mu * 0.5 * ARRAY_D * sangani_acrivos_cubic(math.pi * ARRAY_D**3 / 6.0))


def run_cylinder_array(cells: int, coupling: str = "direct-forcing", scene_set: dict | None = None, **kw) -> dict:
    """Run the square array to its steady state; returns U (the mean velocity over all particles, the enclosed ones
    at rest), the U of Sangani & Acrivos' series and the relative error, and the drag along x over rho g V_fluid (the
    steady drag of the fluid on the cylinder) by the coupling's own force (the direct forcing's also holds the
    enclosed particles: rho g V_cell in all; the ghost coupling's is the surface stress) and by the control volume
    over ARRAY_SHELL."""
    scene = cylinder_array_scene(cells, coupling, **kw)
    if scene_set:
        scene = scene.replace(**scene_set)
    sim = Simulation(scene, device="cpu", precision="float64")
    sim.run()
    fluid = scene.fluid
    phi = math.pi * ARRAY_D**2 / 4.0
    u_exact = array_reference_u(2, fluid)
    u_mean = float(sim.velocities()[:, 0].mean())
    bound = fluid.density * ARRAY_G * (1.0 - phi)
    ib = sim.solver.bodies
    a = 0.5 * ARRAY_D
    out = {"cells": cells, "h": scene.domain.h, "steps": sim.step_count, "u": u_mean, "u_exact": u_exact,
           "error": u_mean / u_exact - 1.0, "force": float(ib.forces(sim.time)[0, 0]) / bound,
           "cv_force": float(ib.control_volume_forces([(0, ARRAY_SHELL[0] * a, ARRAY_SHELL[1] * a)])[0, 0]) / bound}
    return out


def observed_order(hs, errors) -> float:
    return float(np.polyfit(np.log(hs), np.log(np.abs(errors)), 1)[0])
