"""Slip at the boundary points and drag of a small cylinder box on the CPU, for the IB options.

The cylinder scene shrunk to 12 d x 6 d (154 x 77, h = 0.078 d, Re = 100, inflow ramped over 0.5, no perturbation),
run to t = 1.5 in float64; every 500 steps: max and rms of |u(X_b)| / U and the x force (docs/accuracy-cost.md):

    python benchmarks/ib_slip.py m4p 2          # delta, numerics.ib_iterations
    python benchmarks/ib_slip.py peskin4 2 --normalise
"""

import argparse
import time

import numpy as np

import warp_rsph as wr


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("delta", choices=["m4p", "peskin4"])
    p.add_argument("iterations", type=int)
    p.add_argument("--normalise", action="store_true", help="numerics.ib_normalise")
    args = p.parse_args()
    sc = wr.load_scene("cylinder").replace(**{
        "domain.length": [12.0, 6.0], "domain.cells": [154, 77], "bodies.0.center": [4.0, 3.0],
        "boundaries.ramp_time": 0.5, "boundaries.perturbation": 0.0, "boundaries.sponge_length": 2.0,
        "time.t_end": 1.5, "numerics.ib_kernel": args.delta, "numerics.ib_iterations": args.iterations,
        "numerics.ib_normalise": args.normalise, "output.fields_every": None})  # fmt: skip
    sim = wr.Simulation(sc, device="cpu")
    print("| delta | passes | normalised | t | slip max / U | slip rms / U | F_x | ms per step (CPU) |")
    print("|---|---|---|---|---|---|---|---|")
    for _ in range(3):
        t0 = time.perf_counter()
        sim.step(500)
        ms = 1e3 * (time.perf_counter() - t0) / 500
        ub = sim.solver.bodies.interpolate_velocity()
        f = sim.solver.bodies.forces()[0]
        print(f"| {args.delta} | {args.iterations} | {args.normalise} | {sim.time:.2f} | {np.abs(ub).max():.4e} | "
              f"{np.sqrt((ub**2).sum(1).mean()):.4e} | {f[0]:.4f} | {ms:.2f} |", flush=True)


if __name__ == "__main__":
    main()
