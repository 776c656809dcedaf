# Copyright (c) 2026 warp-rsph developers. Apache-2.0.
"""Taylor-Green vortex with remeshed SPH (Hieber & Koumoutsakos, J. Comput. Phys. 227 (2008) 8636-8654).

A periodic decaying vortex with an exact solution (2D): runs it at several resolutions and prints the
L1 error of |u| at t_end, the observed order, the kinetic-energy decay rate against the exact one, the
mass drift and the wall time: what accuracy costs in time.

    python examples/taylor_green.py --device cuda:0 --cells 32 64 128 256
    python examples/taylor_green.py --dim 3 --cells 16 24 32 --reynolds 5 --t-end 0.02
    python examples/taylor_green.py --cells 64 --stage-path example_taylor_green.usda   # USD of the particles

With ``--stage-path`` the finest run is written as a USD stage (UsdGeom.Points coloured by vorticity, a frame
every ``--frame-every`` steps; open it with usdview or Omniverse).
"""

import argparse
import math

import numpy as np
import warp as wp

import warp_rsph as wr
from warp_rsph.outputs import stage_callback
from warp_rsph.scripts import example_device, run_example


def run(args) -> list[dict]:
    base = wr.load_scene("taylor-green" if args.dim == 2 else "taylor-green-3d")
    rows = []
    for n in args.cells:
        overrides = {"domain.cells": [n] * args.dim, "time.integrator": args.integrator, "fluid.mach": args.mach,
                     "fluid.reynolds": args.reynolds, "time.t_end": args.t_end, "numerics.remesh": args.remesh,
                     "numerics.kernel_width": args.kernel_width,
                     "output.diagnostics_every": args.frame_every,
                     **dict(wr.parse_override(o) for o in args.set)}  # fmt: skip
        scene = base.replace(**overrides)
        sim = wr.Simulation(scene, device=args.device, precision=args.precision)
        if args.stage_path is not None and n == args.cells[-1]:
            w_max = 2.0 * (2.0 * math.pi) * sim.scene.fluid.velocity  # |omega| of the initial vortex (2D)
            sim.run(callback=stage_callback(sim, args.stage_path, every=args.frame_every, color="vorticity",
                                            color_range=w_max))  # fmt: skip
        else:
            sim.run()
        h = sim.history_arrays()
        nu = scene.fluid.kinematic_viscosity
        k = 2.0 * math.pi
        exact_rate = -(4.0 if args.dim == 2 else 6.0) * k * k * nu
        rate = float(np.polyfit(h["time"], np.log(h["kinetic_energy"]), 1)[0])
        row = {
            "cells": n,
            "particles": scene.domain.particle_count,
            "steps": sim.step_count,
            "dt": sim.dt,
            "error": wr.taylor_green_error(sim) if args.dim == 2 else float("nan"),
            "rate_error": rate / exact_rate - 1.0,
            "mass_drift": float(np.max(np.abs(h["mass"] - h["mass"][0])) / h["mass"][0]),
            "wall": sim.wall_time,
        }
        rows.append(row)
        print(f"  {n}^{args.dim}: error {row['error']:.4e}, decay-rate error {row['rate_error']:+.3e}, "
              f"{row['steps']} steps, {row['wall']:.2f} s", flush=True)  # fmt: skip
    return rows


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default=None)
    p.add_argument("--dim", type=int, default=2, choices=[2, 3])
    p.add_argument("--cells", type=int, nargs="+", default=[16, 32, 64])
    p.add_argument("--integrator", default="rk2", choices=["euler", "rk2", "rk4"])
    p.add_argument("--mach", type=float, default=0.05)
    p.add_argument("--reynolds", type=float, default=100.0)
    p.add_argument("--t-end", type=float, default=0.2)
    p.add_argument("--remesh", default="m4p", choices=["m4p", "m4p-eq17"])
    p.add_argument("--kernel-width", type=float, default=1.0)
    p.add_argument("--precision", default=None, choices=["float32", "float64"])
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any other scene key (TOML value), e.g. --set time.cfl_acoustic=0.1")
    p.add_argument("--stage-path", default=None, help="USD stage of the finest run (default None: no USD)")
    p.add_argument("--frame-every", type=int, default=10, help="steps between USD frames and diagnostics records")
    p.add_argument("--headless", action="store_true")
    args = p.parse_args()
    with wp.ScopedDevice(example_device(args.device)):
        device = wp.get_device()
        rows = run(args)
    print(f"\n{args.dim}D Taylor-Green, Re = {args.reynolds:g}, Mach = {args.mach:g}, {args.integrator}, "
          f"t = {args.t_end:g}, {args.remesh}, eps/h = {args.kernel_width:g}, "
          f"on {device.alias} ({device.name})")  # fmt: skip
    print("| lattice | particles | steps | L1 error of \\|u\\| | observed order | decay-rate error | mass drift "
          "| wall s |")
    print("|---|---|---|---|---|---|---|---|")
    for i, r in enumerate(rows):
        order = ""
        if i > 0:
            order = f"{math.log(rows[i - 1]['error'] / r['error']) / math.log(r['cells'] / rows[i - 1]['cells']):.2f}"
        print(f"| {r['cells']}^{args.dim} | {r['particles']:,} | {r['steps']} | {r['error']:.3e} | {order} "
              f"| {r['rate_error']:+.2e} | {r['mass_drift']:.1e} | {r['wall']:.2f} |")  # fmt: skip


if __name__ == "__main__":
    run_example(main)
