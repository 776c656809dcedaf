"""The 3D swimmer in a small box (1.5 x 0.75 x 0.5, CPU) at h = 1/n with a given numerics.swimmer_added_mass:
does the explicit body coupling hold at the added-mass ratio m_a / m of a finer lattice?

    python benchmarks/swimmer_added_mass_probe.py 32 0.728 1.5     # m_a = 1.16 m, as h = 1/88 has by default
"""

import argparse
import time

import numpy as np

import warp_rsph as wr
from warp_rsph.guard import BlowUpError


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("n", type=int, help="nodes per body length (h = 1/n)")
    p.add_argument("added_mass", type=float, help="numerics.swimmer_added_mass (m_a / (rho S h))")
    p.add_argument("t_end", type=float)
    p.add_argument("--precision", default="float64")
    args = p.parse_args()
    n, box = args.n, (1.5, 0.75, 0.5)
    scene = wr.load_scene("swimmer-3d").replace(**{
        "domain.cells": [round(b * n) for b in box], "domain.length": list(box), "bodies.0.center": [0.8, 0.375, 0.25],
        "time.t_end": args.t_end, "numerics.swimmer_added_mass": args.added_mass, "output.diagnostics_every": 10,
        "output.fields_every": None})  # fmt: skip
    sim = wr.Simulation(scene, device="cpu", precision=args.precision)
    t0 = time.time()
    try:
        sim.run()
        result = "ran"
    except BlowUpError as err:
        result = f"BLEW UP at step {err.step} t = {err.time:.4f}"
    h = sim.history_arrays()
    sw = sim.solver.bodies.swimmer
    ratio = args.added_mass * sw.table.area.sum() / n / sw.mass
    print(f"h = 1/{n}, m_a = {args.added_mass} rho S h = {ratio:.2f} m: {result}; {sim.step_count} steps, "
          f"u_x {h['swimmer_velocity'][-1, 0]:.4f}, max |yaw rate| {np.abs(h['swimmer_yaw_rate']).max():.3f}, "
          f"{time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
