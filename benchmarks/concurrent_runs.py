"""Eight runs of a Cd(Re) sweep at once on one GPU, in one process (a CUDA stream and graph per run), against one
run alone: the wall time of the eight over the one's (target: at most 2x).

    python benchmarks/concurrent_runs.py --device cuda:0 --scene cylinder --runs 8 --t-end 20

Runs: the scene at Reynolds numbers spread evenly over --re (default 60-200), each to --t-end. After a warm-up that
compiles the kernels: the first of them alone (``Simulation.run``), then all together
(``warp_rsph.concurrent.run_concurrently``). Prints a table (wall seconds including each run's set-up, stepping
seconds of the one alone, the ratio) and each run's mean drag over the last quarter, the lone run's beside its
concurrent twin.
"""

import argparse
import time

import numpy as np

import warp_rsph as wr
from warp_rsph.concurrent import run_concurrently


def mean_cd(sim) -> float:
    t = np.asarray(sim.history["time"])
    cd = np.asarray(sim.history["drag_coefficient"])[:, 0]
    return float(cd[t >= 0.75 * t[-1]].mean())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--scene", default="cylinder")
    p.add_argument("--runs", type=int, default=8)
    p.add_argument("--t-end", type=float, default=20.0)
    p.add_argument("--re", type=float, nargs=2, default=[60.0, 200.0], metavar=("LO", "HI"))
    args = p.parse_args()
    if args.runs < 1 or args.t_end <= 0:
        p.error("--runs must be >= 1 and --t-end > 0")
    base = wr.load_scene(args.scene)
    res = np.linspace(args.re[0], args.re[1], args.runs)
    scenes = [base.replace(**{"fluid.reynolds": float(r), "time.t_end": args.t_end}) for r in res]

    warm = wr.Simulation(scenes[0], device=args.device)  # compiles the kernels, so both timings find them cached
    warm.step(2)
    t0 = time.perf_counter()
    alone = wr.Simulation(scenes[0], device=args.device)
    alone.run()
    wall_alone = time.perf_counter() - t0

    t0 = time.perf_counter()
    together = run_concurrently(scenes, device=args.device)
    wall_together = time.perf_counter() - t0

    print(f"device {alone.device.alias} ({alone.device.name}), scene {args.scene}, {alone.state.count:,} particles, "
          f"{alone.step_count} steps per run, t_end {args.t_end}")
    print("| runs | in one process, streams | wall s (with set-up) | stepping s | wall / one run's |")
    print("|---|---|---|---|---|")
    print(f"| 1 | | {wall_alone:.2f} | {alone.wall_time:.2f} | 1 |")
    print(f"| {args.runs} | yes | {wall_together:.2f} | | {wall_together / wall_alone:.2f}x |")
    print()
    print("| Re | Cd (last quarter), together | Cd alone |")
    print("|---|---|---|")
    for r, sim in zip(res, together, strict=True):
        extra = f"{mean_cd(alone):.5f}" if sim is together[0] else ""
        print(f"| {r:.1f} | {mean_cd(sim):.5f} | {extra} |")


if __name__ == "__main__":
    main()
