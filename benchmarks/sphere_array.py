"""Stokes flow through a simple cubic array of spheres: a sphere of d = 0.4 in the unit periodic box (volume fraction
phi = pi d^3 / 6 = 0.0335), Re = 1 on the box, Mach 0.02, driven from rest by a body force g = 20 along x on every
particle; float64 on the CPU (docs/method.md, "The ghost coupling in 3D: a cubic array of spheres"). ``--dim 2``:
the square array of cylinders of the same d (phi = 0.1257; warp_rsph.analytic_flows, "Square array"), where the
ghost coupling's surface force is also split into its viscous and pressure parts. The control volume's force
(its steady part, over 1.2-2.4 radii) is given beside the coupling's.

At steady state the fluid's body force g V_fluid is the drag on the body, so the coupling's own force must tend to it
(the direct forcing's force also holds the enclosed particles' share g V_body: g V_cell in all). The references give
the force of the equivalent pressure-driven flow, which adds the mean pressure gradient's g V_body: their F is
g V_cell, and F / (6 pi mu a U) (U the cell's mean velocity) is K(phi) of Sangani & Acrivos (1982), 2.152 at this
phi; in 2D, F / (mu U) = 30.30 (analytic_flows.sangani_acrivos_square), U = 0.6601. Before it is steady, U and the
force at a time t of the start-up are the quantities to converge with h.

    python benchmarks/sphere_array.py --cells 15 20 25 --coupling ghost direct-forcing --t-end 0.6
    python benchmarks/sphere_array.py --dim 2 --cells 24 32 48 --coupling ghost direct-forcing --t-end 0.6
    python benchmarks/sphere_array.py --cells 15 20 --coupling ghost --t-end 1.5 --set numerics.remesh=lambda42-eq17
"""

import argparse
import math
import time

import numpy as np
import warp as wp

import warp_rsph as wr
from warp_rsph import analytic_flows as af
from warp_rsph.analytic_flows import ARRAY_D, ARRAY_G, ARRAY_SHELL, sangani_acrivos_cubic
from warp_rsph.scene import parse_override

DIAMETER, BODY_FORCE = ARRAY_D, ARRAY_G


def array_scene(cells: int, coupling: str, t_end: float, dim: int = 3, retraction: float = 0.0,
                interior_depth: float = 0.0, overrides: dict | None = None) -> wr.Scene:
    """The array of warp_rsph.analytic_flows (sphere_array_scene, cylinder_array_scene), with diagnostics every 50
    steps; the direct forcing's numerics.ib_retraction and numerics.ib_interior_depth [h] if nonzero; then the
    scene fields of ``overrides`` (dotted keys, as ``--set``)."""
    make = af.sphere_array_scene if dim == 3 else af.cylinder_array_scene
    numerics = {"ib_retraction": retraction} if retraction else {}
    if interior_depth:
        numerics["ib_interior_depth"] = interior_depth
    scene = make(cells, coupling, t_end=t_end, **numerics)
    return scene.replace(**{"output.diagnostics_every": 50, **(overrides or {})})


def traction_parts(sim) -> tuple[float, float]:
    """The ghost coupling's surface force along x split into its viscous and pressure parts (warp_rsph.ghost)."""
    from warp_rsph.ghost import surface_traction_parts

    viscous, pressure, area = surface_traction_parts(sim.solver.bodies)
    return float((viscous[:, 0] * area).sum()), float((pressure[:, 0] * area).sum())


def run(cells: int, coupling: str, t_end: float, dim: int = 3, retraction: float = 0.0,
        interior_depth: float = 0.0, overrides: dict | None = None) -> dict:
    scene = array_scene(cells, coupling, t_end, dim, retraction, interior_depth, overrides)
    sim = wr.Simulation(scene, device="cpu", precision="float64")
    start = time.process_time()
    sim.run()
    hist = sim.history_arrays()
    mu = scene.fluid.density * scene.fluid.kinematic_viscosity
    phi = math.pi * DIAMETER**3 / 6.0 if dim == 3 else math.pi * DIAMETER**2 / 4.0
    u_mean = float(sim.velocities()[:, 0].mean())
    drag = BODY_FORCE  # the reference's steady force: g V_cell (unit cell, rho = 1)
    u_exact = af.array_reference_u(dim, scene.fluid)
    momentum = np.asarray(hist["momentum"])[:, 0]
    out = {"cells": cells, "d_over_h": DIAMETER * cells, "coupling": coupling, "retraction": retraction,
           "interior_depth": interior_depth,
           "t": sim.time, "steps": sim.step_count, "u_mean": u_mean, "u_exact": u_exact,
           "force_over_g_cell": float(hist["body_force"][-1][0][0] / BODY_FORCE),
           "bound": 1.0 - phi, "momentum_change_last_record": float(momentum[-1] / momentum[-2] - 1.0),
           "k_from_u": drag / (6.0 * math.pi * mu * 0.5 * DIAMETER * u_mean) if dim == 3 else float("nan"),
           "k_reference": sangani_acrivos_cubic(phi) if dim == 3 else float("nan"),
           "cpu_s": time.process_time() - start}
    a = 0.5 * DIAMETER
    cv = sim.solver.bodies.control_volume_forces([(0, ARRAY_SHELL[0] * a, ARRAY_SHELL[1] * a)])
    out["cv_over_g_cell"] = float(cv[0, 0] / BODY_FORCE)  # the steady part: no rate of the shell's momentum
    if dim == 2:
        if coupling == "ghost":
            viscous, pressure = traction_parts(sim)
            out["viscous_over_g_cell"], out["pressure_over_g_cell"] = viscous / BODY_FORCE, pressure / BODY_FORCE
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cells", type=int, nargs="+", default=[15, 20, 25])
    p.add_argument("--coupling", nargs="+", default=["ghost", "direct-forcing"])
    p.add_argument("--t-end", type=float, default=0.6)
    p.add_argument("--dim", type=int, choices=(2, 3), default=3)
    p.add_argument("--retraction", type=float, nargs="+", default=[0.0],
                   help="direct forcing: numerics.ib_retraction values [h], a row each")
    p.add_argument("--interior-depth", type=float, default=0.0,
                   help="direct forcing: numerics.ib_interior_depth [h] (every direct-forcing row)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a scene field of every run (TOML value), e.g. numerics.remesh=lambda42-eq17")
    args = p.parse_args()
    overrides = dict(parse_override(text) for text in args.set)
    wp.config.log_level = wp.LOG_WARNING
    print("| coupling | retraction [h] | interior depth [h] | cells | d / h | t | steps | U | U exact | U error | "
          "force / (g V_cell) | "
          "bound g V_fluid / (g V_cell) | control volume, steady part | momentum change over the last 50 steps | "
          "K from U | Sangani & Acrivos | viscous / pressure part | CPU s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for coupling in args.coupling:
        for retraction in args.retraction if coupling == "direct-forcing" else [0.0]:
            for cells in args.cells:
                depth = args.interior_depth if coupling == "direct-forcing" else 0.0
                r = run(cells, coupling, args.t_end, args.dim, retraction, depth, overrides)
                parts = (f"{r['viscous_over_g_cell']:.4f} / {r['pressure_over_g_cell']:.4f}"
                         if "viscous_over_g_cell" in r else "")  # fmt: skip
                print(f"| {coupling} | {retraction:g} | {depth:g} | {cells} | {r['d_over_h']:.1f} | {r['t']:.3g} | "
                      f"{r['steps']} | "
                      f"{r['u_mean']:.4f} | {r['u_exact']:.4f} | {r['u_mean'] / r['u_exact'] - 1.0:+.2%} | "
                      f"{r['force_over_g_cell']:.4f} | {r['bound']:.4f} | {r['cv_over_g_cell']:.4f} | "
                      f"{r['momentum_change_last_record']:.1e} | {r['k_from_u']:.3f} | {r['k_reference']:.3f} | "
                      f"{parts} | {r['cpu_s']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
