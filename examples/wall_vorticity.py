# Copyright (c) 2026 warp-rsph developers. Apache-2.0.
"""Wall vorticity at three resolutions and its Richardson order (rSPH-IB, Hieber & Koumoutsakos,
J. Comput. Phys. 227 (2008), Sec. 4.2, where the order of the wall vorticity's Euclidean norm is 1.82).

Steady Stokes flow through a square array of cylinders (the periodic unit cell, d = l/4, driven by a body force;
the Hasimoto case of tests/test_ib.py) at 32^2, 48^2, 72^2 (ratio 1.5; d = 8, 12, 18 h), on the CPU in float64.
The vorticity is sampled at the boundary points (offset 0: what the IB sees, smoothed over +-2 h across the
wall) and at fixed distances into the fluid (offsets in units of d); the RMS over the surface of each is
extrapolated with Richardson's formula.

    python examples/wall_vorticity.py --device cpu
    python examples/wall_vorticity.py --device cuda:0 --cells 64 96 144
"""

import argparse
import json
import math

import numpy as np

import warp_rsph as wr
from warp_rsph.diagnostics import richardson_extrapolate, richardson_order, surface_fields, surface_rms
from warp_rsph.scripts import example_device, run_example


def steady_array(cells: int, device, *, diameter: float = 0.25, force: float = 20.0, t_end: float = 0.5):
    scene = wr.scene_from_dict({
        "domain": {"dim": 2, "cells": [cells, cells]},
        "fluid": {"reynolds": 1.0, "mach": 0.02},
        "initial": {"kind": "rest"},
        "effects": {"body_force": [force, 0.0]},
        "time": {"t_end": t_end},
        "bodies": [{"kind": "cylinder", "center": [0.5, 0.5], "diameter": diameter}],
        "output": {"diagnostics_every": 256},
    })  # fmt: skip
    sim = wr.Simulation(scene, device=device, precision="float64")
    sim.run()
    return sim


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--cells", type=int, nargs=3, default=[32, 48, 72])
    p.add_argument("--offsets", type=float, nargs="+", default=[0.0, 0.25, 0.5], help="in units of d")
    p.add_argument("--t-end", type=float, default=0.5, help="end time of each run (steady by about 0.5)")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    device = example_device(args.device)
    ratio = args.cells[1] / args.cells[0]
    if not math.isclose(args.cells[2] / args.cells[1], ratio):
        raise SystemExit("--cells must have a constant ratio")
    d = 0.25
    rows = []
    for n in args.cells:
        sim = steady_array(n, device, diameter=d, t_end=args.t_end)
        hist = sim.history_arrays()
        u = sim.velocities()[:, 0].mean()
        row = {"cells": n, "h_over_d": 1.0 / n / d, "steps": sim.step_count, "wall_s": sim.wall_time,
               "drag_over_mu_u": float(hist["body_force"][-1][0][0] / (sim.scene.fluid.kinematic_viscosity * u)),
               "steady": float(abs(hist["momentum"][-1][0] / hist["momentum"][-2][0] - 1.0))}  # fmt: skip
        for off in args.offsets:
            surf = surface_fields(sim, offset=off * d)
            row[f"rms_vorticity_{off:g}d"] = surface_rms(surf["vorticity"] / u)  # in units of U / l
        rows.append(row)
        print(json.dumps(row), flush=True)
    print(f"\nStokes array (d = l/4), t = {args.t_end:g}, device {device.alias}, float64; vorticity RMS over the "
          "surface in U/l")
    print("| quantity | " + " | ".join(f"{n}^2 (d = {n * d:g} h)" for n in args.cells) + " | order | extrapolated |")
    print("|---|" + "---|" * (len(args.cells) + 2))
    keys = ["drag_over_mu_u"] + [f"rms_vorticity_{off:g}d" for off in args.offsets]
    for k in keys:
        q = [r[k] for r in rows]
        order = richardson_order(*q, ratio=ratio)
        ext = richardson_extrapolate(q[1], q[2], ratio, order) if math.isfinite(order) else float("nan")
        print(f"| {k} | " + " | ".join(f"{v:.5g}" for v in q) + f" | {order:.2f} | {ext:.5g} |")
    if args.json:
        with open(args.json, "a") as f:
            f.write(json.dumps({"device": device.alias, "t_end": args.t_end, "rows": rows}) + "\n")
    if not np.all([math.isfinite(r["drag_over_mu_u"]) for r in rows]):
        raise SystemExit(1)


if __name__ == "__main__":
    run_example(main)
