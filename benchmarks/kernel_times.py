"""Per-kernel GPU times of a scene's step: each kernel's launches per step, microseconds per launch and per step.

The step runs without the CUDA graph (``Simulation(..., graph=False)``), so that every kernel is a launch of its own
that Warp's activity timing sees (``wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)``); a kernel compiled in several
variants (the RK stages) is one row. The sum is above the graph's step time (launch gaps are not in it, but neither
is the graph's saving on them), so use it for where the time goes, and ``warp-rsph bench --scene`` for the step.

    python benchmarks/kernel_times.py cylinder benchmarks/scenes/cylinder-second-order.toml --device cuda:0
"""

import argparse
import collections
import re

import warp as wp

import warp_rsph as wr


def kernel_times(scene: str, device: str, warmup: int, steps: int) -> tuple[collections.Counter, collections.Counter]:
    """(microseconds, launches) per kernel name over ``steps`` steps after ``warmup``."""
    sim = wr.Simulation(wr.load_scene(scene), device=device, graph=False)
    sim.step(warmup)
    wp.synchronize_device(sim.device)
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
    sim.step(steps)
    times, counts = collections.Counter(), collections.Counter()
    for r in wp.timing_end():
        name = re.sub(r"_[0-9a-f]{6,}.*$", "", r.name.replace("forward kernel ", "")).split("__locals__")[-1]
        times[name] += 1e3 * r.elapsed
        counts[name] += 1
    return times, counts


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenes", nargs="+", help="built-in scene names or scene TOML files")
    p.add_argument("--device", default="cuda:0", help="a CUDA device (the timing sees CUDA kernels only)")
    p.add_argument("--warmup", type=int, default=50)
    p.add_argument("--steps", type=int, default=200)
    args = p.parse_args()
    if not wp.get_device(args.device).is_cuda:
        p.error("the kernel timing needs a CUDA device")
    for scene in args.scenes:
        times, counts = kernel_times(scene, args.device, args.warmup, args.steps)
        total = sum(times.values())
        print(f"\n{scene}: {total / args.steps:.1f} us of kernels per step, {sum(counts.values()) / args.steps:.0f} "
              f"launches per step ({args.steps} steps after {args.warmup}, no CUDA graph)")
        print("| kernel | launches per step | us per launch | us per step | share |")
        print("|---|---|---|---|---|")
        for name, t in times.most_common():
            print(f"| `{name}` | {counts[name] / args.steps:.1f} | {t / counts[name]:.2f} | {t / args.steps:.2f} | "
                  f"{t / total:.0%} |")


if __name__ == "__main__":
    main()
