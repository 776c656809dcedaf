"""Stokes flow through a simple cubic array of spheres: a sphere of d = 0.4 in the unit periodic box (volume fraction
phi = pi d^3 / 6 = 0.0335), Re = 1 on the box, Mach 0.02, driven from rest by a body force g = 20 along x on every
particle; float64 on the CPU (docs/method.md, "The ghost coupling in 3D: a cubic array of spheres"). ``--dim 2``:
the square array of cylinders of the same d (phi = 0.1257), where the ghost coupling's surface force is also split
into its viscous and pressure parts.

At steady state the fluid's body force g V_fluid is the drag, so the coupling's own force must tend to it (the
direct forcing's force also holds the enclosed particles' share g V_sphere: g V_cell in all), and the drag over
6 pi mu a U (U the cell's mean velocity) is K(phi) of Sangani & Acrivos (1982), 2.152 at this phi. Before it is
steady, U and the force at a time t of the start-up are the quantities to converge with h.

    python benchmarks/sphere_array.py --cells 15 20 25 --coupling ghost direct-forcing --t-end 0.6
"""

import argparse
import math
import time

import numpy as np
import warp as wp

import warp_rsph as wr

DIAMETER, BODY_FORCE = 0.4, 20.0


def sangani_acrivos_k(phi: float) -> float:
    """Drag factor K = F / (6 pi mu a U) of a simple cubic array of spheres in Stokes flow (Sangani & Acrivos 1982,
    Int. J. Multiphase Flow 8, 343; the series in phi^(1/3), good to well under 1% at phi = 0.03)."""
    c = phi ** (1.0 / 3.0)
    return 1.0 / (1.0 - 1.7601 * c + phi - 1.5593 * phi**2 + 3.9799 * c**8 - 3.0734 * c**10)


def array_scene(cells: int, coupling: str, t_end: float, dim: int = 3) -> wr.Scene:
    return wr.scene_from_dict({
        "name": "sphere-array" if dim == 3 else "cylinder-array",
        "domain": {"dim": dim, "cells": [cells] * dim},
        "fluid": {"reynolds": 1.0, "mach": 0.02},
        "initial": {"kind": "rest"},
        "effects": {"body_force": [BODY_FORCE] + [0.0] * (dim - 1)},
        "time": {"t_end": t_end},
        "numerics": {"body_coupling": coupling},
        # off the nodes by 0.13 h along each axis
        "bodies": [{"kind": "sphere" if dim == 3 else "cylinder", "center": [0.5 + 0.13 / cells] * dim,
                    "diameter": DIAMETER}],
        "output": {"diagnostics_every": 50},
    })  # fmt: skip


def traction_parts(sim) -> tuple[float, float]:
    """The ghost coupling's surface force along x split into its viscous and pressure parts (warp_rsph.ghost)."""
    from warp_rsph.ghost import surface_traction_parts

    viscous, pressure, area = surface_traction_parts(sim.solver.bodies)
    return float((viscous[:, 0] * area).sum()), float((pressure[:, 0] * area).sum())


def run(cells: int, coupling: str, t_end: float, dim: int = 3) -> dict:
    scene = array_scene(cells, coupling, t_end, dim)
    sim = wr.Simulation(scene, device="cpu", precision="float64")
    start = time.process_time()
    sim.run()
    hist = sim.history_arrays()
    mu = scene.fluid.density * scene.fluid.kinematic_viscosity
    phi = math.pi * DIAMETER**3 / 6.0 if dim == 3 else math.pi * DIAMETER**2 / 4.0
    u_mean = float(sim.velocities()[:, 0].mean())
    drag = BODY_FORCE * (1.0 - phi)  # the steady drag (unit cell, rho = 1)
    momentum = np.asarray(hist["momentum"])[:, 0]
    out = {"cells": cells, "d_over_h": DIAMETER * cells, "coupling": coupling, "t": sim.time, "steps": sim.step_count,
           "u_mean": u_mean, "force_over_g_cell": float(hist["body_force"][-1][0][0] / BODY_FORCE),
           "bound": 1.0 - phi, "momentum_change_last_record": float(momentum[-1] / momentum[-2] - 1.0),
           "k_from_u": drag / (6.0 * math.pi * mu * 0.5 * DIAMETER * u_mean) if dim == 3 else float("nan"),
           "k_reference": sangani_acrivos_k(phi) if dim == 3 else float("nan"), "cpu_s": time.process_time() - start}
    if coupling == "ghost" and dim == 2:
        viscous, pressure = traction_parts(sim)
        out["viscous_over_g_cell"], out["pressure_over_g_cell"] = viscous / BODY_FORCE, pressure / BODY_FORCE
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cells", type=int, nargs="+", default=[15, 20, 25])
    p.add_argument("--coupling", nargs="+", default=["ghost", "direct-forcing"])
    p.add_argument("--t-end", type=float, default=0.6)
    p.add_argument("--dim", type=int, choices=(2, 3), default=3)
    args = p.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    print("| coupling | cells | d / h | t | steps | U | force / (g V_cell) | bound g V_fluid / (g V_cell) | momentum "
          "change over the last 50 steps | K from U (steady) | Sangani & Acrivos | viscous / pressure part | CPU s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for coupling in args.coupling:
        for cells in args.cells:
            r = run(cells, coupling, args.t_end, args.dim)
            parts = (f"{r['viscous_over_g_cell']:.4f} / {r['pressure_over_g_cell']:.4f}"
                     if "viscous_over_g_cell" in r else "")  # fmt: skip
            print(f"| {coupling} | {cells} | {r['d_over_h']:.1f} | {r['t']:.3g} | {r['steps']} | {r['u_mean']:.4f} | "
                  f"{r['force_over_g_cell']:.4f} | {r['bound']:.4f} | {r['momentum_change_last_record']:.1e} | "
                  f"{r['k_from_u']:.3f} | {r['k_reference']:.3f} | {parts} | {r['cpu_s']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
