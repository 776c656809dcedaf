"""Stepping speed of the default run (`warp-rsph run`: the 2D Taylor-Green scene, 64^2, RK2, float64 on the CPU),
this checkout against another one of the code (``--baseline``, e.g. a `git worktree` of an older commit).

Each measurement is a fresh Python process that imports warp_rsph from the given tree, builds the default scene's
Simulation, steps twice (kernels compiled or loaded from the cache: not timed) and then times ``--steps`` steps,
reporting the wall time and the process's CPU time per step. The trees run alternately ``--rounds`` times (the
machine may be shared: interleaving spreads the load over both), and the table gives the medians.

    git worktree add /tmp/rsph-base <commit>
    python benchmarks/cpu_default_speed.py --baseline /tmp/rsph-base --rounds 5 --steps 300
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def measure(steps: int) -> dict:
    """Seconds per step of the default scene in this process (warp_rsph as found on sys.path)."""
    import warp as wp

    wp.config.quiet = True
    import warp_rsph

    sim = warp_rsph.Simulation(warp_rsph.load_scene("taylor-green"), device="cpu")
    sim.step(2)  # compile / load the kernels
    w0, c0 = time.perf_counter(), time.process_time()
    sim.step(steps)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    return {"tree": str(Path(warp_rsph.__file__).resolve().parents[1]), "particles": sim.state.count,
            "precision": sim.precision, "wall_ms": 1e3 * wall / steps, "cpu_ms": 1e3 * cpu / steps,
            "kinetic_energy": sim.totals()["kinetic_energy"]}  # fmt: skip


def run_tree(tree: Path, steps: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, __file__, "--child", "--steps", str(steps)], env=env, check=True,
                         capture_output=True, text=True).stdout  # fmt: skip
    row = json.loads(out.strip().splitlines()[-1])
    if Path(row["tree"]) != tree.resolve():
        raise RuntimeError(f"the child imported warp_rsph from {row['tree']}, not from {tree}")
    return row


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--baseline", type=Path, default=None, help="another checkout of the code, timed alternately")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--steps", type=int, default=300, help="timed steps per measurement")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        print(json.dumps(measure(args.steps)))
        return
    trees = {"this": HERE, **({"baseline": args.baseline} if args.baseline is not None else {})}
    rows: dict[str, list] = {name: [] for name in trees}
    for r in range(args.rounds):
        for name, tree in (trees.items() if r % 2 == 0 else reversed(trees.items())):
            row = run_tree(tree, args.steps)
            rows[name].append(row)
            print(f"round {r + 1} {name:8s} wall {row['wall_ms']:7.3f} ms/step  cpu {row['cpu_ms']:7.3f} ms/step",
                  flush=True)  # fmt: skip
    print("| code | particles | steps timed | rounds | median wall ms/step | median CPU ms/step "
          "| particle-updates/s (CPU time) | particle-updates/s (wall) |")
    print("|---|---|---|---|---|---|---|---|")
    med = {}
    for name, rs in rows.items():
        wall = statistics.median(x["wall_ms"] for x in rs)
        cpu = statistics.median(x["cpu_ms"] for x in rs)
        med[name] = (wall, cpu)
        n = rs[0]["particles"]
        print(f"| {name} ({rs[0]['tree']}) | {n:,} | {args.steps} | {len(rs)} | {wall:.3f} | {cpu:.3f} "
              f"| {n / cpu * 1e3:.3e} | {n / wall * 1e3:.3e} |")  # fmt: skip
    if "baseline" in med:
        print(f"speed-up: {med['baseline'][1] / med['this'][1]:.2f}x (CPU time), "
              f"{med['baseline'][0] / med['this'][0]:.2f}x (wall)")
        ke = {name: rs[0]["kinetic_energy"] for name, rs in rows.items()}
        print(f"kinetic energy after the timed steps: {ke}")


if __name__ == "__main__":
    main()
