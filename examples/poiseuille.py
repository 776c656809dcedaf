# Copyright (c) 2026 warp-rsph developers. Apache-2.0.
"""Plane Poiseuille flow with rSPH-IB (Hieber & Koumoutsakos, J. Comput. Phys. 227 (2008), Sec. 6.1).

The built-in `poiseuille` scene at several resolutions: the wall at y = 0 enters through the immersed boundary
and its periodic image closes the channel at y = 1. Prints the max error of u against the analytic start-up
series at t_end (relative to the steady centre-line velocity) and the observed order.

    python examples/poiseuille.py --device cuda:0 --cells 16 32 64 --t-end 70
    python examples/poiseuille.py --device cpu --cells 16 32 64 --t-end 5
"""

import argparse
import math

import numpy as np
import warp as wp

import warp_rsph as wr
from warp_rsph.outputs import stage_callback
from warp_rsph.scripts import example_device, run_example


def startup_velocity(y: np.ndarray, t: float, G: float, nu: float, H: float = 1.0) -> np.ndarray:
    """u(y, t) of plane Poiseuille flow started from rest between walls at y = 0 and H by the acceleration G."""
    u = G / (2.0 * nu) * y * (H - y)
    for n in range(1, 400, 2):
        decay = math.exp(-((n * math.pi) ** 2) * nu * t / H**2)
        u -= 4.0 * G * H**2 / (nu * math.pi**3 * n**3) * np.sin(n * math.pi * y / H) * decay
    return u


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default=None)
    p.add_argument("--cells", type=int, nargs="+", default=[16, 32, 64])
    p.add_argument("--t-end", type=float, default=70.0)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--stage-path", default=None, help="write a USD stage of the run here (default None: no USD)")
    p.add_argument("--frame-every", type=int, default=500,
                   help="steps between USD frames (with --stage-path; frames fall on the diagnostics records)")
    p.add_argument("--headless", action="store_true", help="accepted for Warp's example convention; opens nothing")
    args = p.parse_args()
    base = wr.load_scene("poiseuille")
    overrides = dict(wr.parse_override(s) for s in args.set)
    rows = []
    with wp.ScopedDevice(example_device(args.device)):
        for n in args.cells:
            scene = base.replace(**{**overrides, "domain.cells": [n, n], "time.t_end": args.t_end})
            sim = wr.Simulation(scene)
            finest = n == args.cells[-1] and args.stage_path
            sim.run(callback=stage_callback(sim, args.stage_path, every=args.frame_every) if finest else None)
            x, u = sim.positions(), sim.velocities()
            G, nu = scene.effects.body_force[0], scene.fluid.kinematic_viscosity
            exact = startup_velocity(x[:, 1], sim.time, G, nu)
            err = float(np.abs(u[:, 0] - exact).max() / (G / (8.0 * nu)))
            rows.append((n, sim.step_count, err, sim.wall_time))
            print(f"  {n}^2: error {err:.4e}, {sim.step_count} steps, {sim.wall_time:.1f} s", flush=True)
        device = wp.get_device()
    print(f"\nPoiseuille, Re = {base.fluid.reynolds:g}, Mach {base.fluid.mach:g}, t = {args.t_end:g}, "
          f"on {device.alias} ({device.name})")  # fmt: skip
    print("| lattice | steps | max error / U | observed order | wall s |")
    print("|---|---|---|---|---|")
    for i, (n, steps, err, wall) in enumerate(rows):
        order = "" if i == 0 else f"{math.log(rows[i - 1][2] / err) / math.log(n / rows[i - 1][0]):.2f}"
        print(f"| {n}^2 | {steps} | {err:.3e} | {order} | {wall:.1f} |")


if __name__ == "__main__":
    run_example(main)
