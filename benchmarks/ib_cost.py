"""Cost of the immersed boundary: step time of a body scene against the same lattice without the body.

    python benchmarks/ib_cost.py --device cuda:0 --scene sphere --cells 180 120 120

Prints ms per step (median of repeats) with and without the body and the ratio.
"""

import argparse
import statistics
import time

import warp as wp

import warp_rsph as wr


def step_time(scene, device, steps, repeats):
    sim = wr.Simulation(scene, device=device)
    sim.step(2)
    samples = []
    for _ in range(repeats):
        wp.synchronize_device(sim.device)
        t0 = time.perf_counter()
        sim.step(steps)
        wp.synchronize_device(sim.device)
        samples.append((time.perf_counter() - t0) / steps)
    return statistics.median(samples), sim


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--device", default=None)
    p.add_argument("--scene", default="sphere")
    p.add_argument("--cells", type=int, nargs="+", default=None)
    p.add_argument("--integrator", default=None)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scene override, repeatable")
    args = p.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    scene = wr.load_scene(args.scene)
    if args.cells:
        scene = scene.replace(**{"domain.cells": args.cells})
    if args.integrator:
        scene = scene.replace(**{"time.integrator": args.integrator})
    if args.set:
        scene = scene.replace(**dict(wr.parse_override(s) for s in args.set))
    t_body, sim = step_time(scene, args.device, args.steps, args.repeats)
    t_none, _ = step_time(scene.replace(**{"bodies": []}), args.device, args.steps, args.repeats)
    n = sim.state.count
    print(f"| {sim.device.alias} ({sim.device.name}) | {args.scene} | {'x'.join(map(str, scene.domain.cells))} "
          f"| {n:,} | {sim.solver.bodies.points.count:,} | {scene.time.integrator} | {1e3 * t_none:.3f} "
          f"| {1e3 * t_body:.3f} | {t_body / t_none:.3f} | {n / t_body:.3e} |")  # fmt: skip


if __name__ == "__main__":
    main()
