"""Step cost of ``numerics.wall_reflection``: the `poiseuille` scene at 64^2, 200 steps with and without, three
times each, interleaved in one process; prints the median ms per step and the ratio (docs/accuracy-cost.md).

    python benchmarks/wall_reflection_cost.py --device cpu
"""

import argparse
import time

import numpy as np
import warp as wp

import warp_rsph as wr


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--cells", type=int, default=64)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    times = {False: [], True: []}
    for _ in range(args.repeats):
        for reflect in (False, True):
            scene = wr.load_scene("poiseuille").replace(**{
                "domain.cells": [args.cells, args.cells], "numerics.wall_reflection": reflect,
                "time.t_end": 1e3, "output.diagnostics_every": 10**6})  # fmt: skip
            sim = wr.Simulation(scene, device=args.device)
            sim.step(5)  # warm-up: kernel loading, graph capture
            wp.synchronize_device(sim.device)
            t0 = time.perf_counter()
            sim.step(args.steps)
            wp.synchronize_device(sim.device)
            times[reflect].append((time.perf_counter() - t0) / args.steps)
    off, on = (float(np.median(times[k])) for k in (False, True))
    print(f"{args.cells}^2 on {args.device}: off {1e3 * off:.3f} ms/step, on {1e3 * on:.3f} ms/step, "
          f"ratio {on / off:.3f} (median of {args.repeats} x {args.steps} steps)")


if __name__ == "__main__":
    main()
