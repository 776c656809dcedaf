"""Benchmark of one full rSPH step (all RK stages and remeshing) on a periodic Taylor-Green scene.

Prints particle-updates per second (particles / wall seconds per step): the median over repeats of
batches of steps, after a warm-up that compiles the kernels (and captures the CUDA graph).

    warp-rsph bench --device cuda:0 --dim 3 --cells 64 128 256
    python benchmarks/bench_step.py --device cpu --dim 2 --cells 64 128
"""

import argparse
import statistics
import time

import warp as wp

from .scene import load_scene
from .simulation import Simulation


def time_step(*, dim: int, cells: int, device: str, neighbours: str = "lattice", precision: str | None = None,
              integrator: str = "rk2", repeats: int = 5, steps: int = 10) -> dict:  # fmt: skip
    """Median seconds per step of a ``cells^dim`` periodic Taylor-Green scene."""
    base = load_scene("taylor-green" if dim == 2 else "taylor-green-3d")
    scene = base.replace(**{
        "domain.cells": [cells] * dim,
        "numerics.neighbours": neighbours,
        "time.integrator": integrator,
        "numerics.precision": precision,
    })  # fmt: skip
    sim = Simulation(scene, device=device)
    sim.step(2)  # compile, capture
    wp.synchronize_device(sim.device)
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim.step(steps)
        wp.synchronize_device(sim.device)
        samples.append((time.perf_counter() - t0) / steps)
    t = statistics.median(samples)
    count = scene.domain.particle_count
    return {
        "dim": dim,
        "cells": cells,
        "particles": count,
        "neighbours": neighbours,
        "precision": sim.precision,
        "integrator": integrator,
        "offsets": int(sim.solver.offsets.shape[0]),
        "ms_per_step": 1e3 * t,
        "updates_per_s": count / t,
        "spread": (max(samples) - min(samples)) / t,
        "device": str(sim.device),
        "device_name": sim.device.name,
    }


def format_table(rows: list[dict]) -> str:
    head = "| device | dim | lattice | particles | neighbours | precision | RK | ms/step | particle-updates/s |"
    sep = "|---|---|---|---|---|---|---|---|---|"
    lines = [head, sep]
    for r in rows:
        lattice = "x".join([str(r["cells"])] * r["dim"])
        lines.append(
            f"| {r['device']} ({r['device_name']}) | {r['dim']} | {lattice} | {r['particles']:,} | {r['neighbours']} "
            f"| {r['precision']} | {r['integrator']} | {r['ms_per_step']:.3f} | {r['updates_per_s']:.3e} |"
        )
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", default=None, help="cpu or cuda:N (default: Warp's preferred device)")
    p.add_argument("--dim", type=int, nargs="+", default=[2, 3], choices=[2, 3])
    p.add_argument("--cells", type=int, nargs="+", default=None,
                   help="lattice nodes per axis (default: 64 128 in 2D, 16 32 in 3D on CPU; larger on CUDA)")
    p.add_argument("--neighbours", nargs="+", default=["lattice", "hashgrid"], choices=["lattice", "hashgrid"])
    p.add_argument("--precision", default=None, choices=["float32", "float64"])
    p.add_argument("--integrator", default="rk2", choices=["euler", "rk2", "rk4"])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--steps", type=int, default=10, help="steps per timed batch")


def main(args: argparse.Namespace) -> list[dict]:
    wp.init()
    device = wp.get_device(args.device)
    rows = []
    for dim in args.dim:
        cells = args.cells
        if cells is None:
            if device.is_cuda:
                cells = [512, 2048] if dim == 2 else [64, 128, 256]
            else:
                cells = [64, 128] if dim == 2 else [16, 32]
        for n in cells:
            for nb in args.neighbours:
                row = time_step(dim=dim, cells=n, device=str(device), neighbours=nb, precision=args.precision,
                                integrator=args.integrator, repeats=args.repeats, steps=args.steps)  # fmt: skip
                rows.append(row)
                print(f"  {dim}D {n}^{dim} {nb:8s} {row['ms_per_step']:9.3f} ms/step  "
                      f"{row['updates_per_s']:.3e} particle-updates/s", flush=True)  # fmt: skip
    print(format_table(rows))
    return rows
