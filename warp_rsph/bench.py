"""Benchmark of one full rSPH step (all RK stages and remeshing) on a periodic Taylor-Green scene.

Prints particle-updates per second (particles / wall seconds per step): the median over repeats of
batches of steps, after a warm-up that compiles the kernels (and captures the CUDA graph).

    warp-rsph bench --device cuda:0 --dim 3 --cells 64 128 256
    warp-rsph bench --device cpu --dim 2 --cells 64 128

Before / after: ``--baseline CHECKOUT`` (another checkout of the code, e.g. ``git worktree add /tmp/rsph-base
<commit>``) runs the same bench with that code first, in its own process on the same device, and adds a table of
both and their ratio. That process runs in the checkout's folder with the checkout first on ``PYTHONPATH`` and
imports only that checkout's warp_rsph; a baseline that fails shows the end of its stderr and one error line, and the
bench goes on without the comparison (exit status 1).
"""

import argparse
import os
import statistics
import subprocess
import sys
import time

import warp as wp

from .scene import SceneError, load_scene
from .scripts import example_device
from .simulation import Simulation


def time_step(*, dim: int, cells: int, device: str, neighbours: str = "lattice", precision: str | None = None,
              integrator: str = "rk2", repeats: int = 5, steps: int = 10,
              remesh_sums: str = "scatter") -> dict:  # fmt: skip
    """Median seconds per step of a ``cells^dim`` periodic Taylor-Green scene."""
    base = load_scene("taylor-green" if dim == 2 else "taylor-green-3d")
    scene = base.replace(**{
        "domain.cells": [cells] * dim,
        "numerics.neighbours": neighbours,
        "time.integrator": integrator,
        "numerics.precision": precision,
        "numerics.remesh_sums": remesh_sums,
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
        "remesh_sums": remesh_sums,
        "offsets": int(sim.solver.offsets.shape[0]),
        "ms_per_step": 1e3 * t,
        "updates_per_s": count / t,
        "spread": (max(samples) - min(samples)) / t,
        "device": str(sim.device),
        "device_name": sim.device.name,
    }


def format_table(rows: list[dict]) -> str:
    head = ("| device | dim | lattice | particles | neighbours | remesh sums | precision | RK | ms/step "
            "| particle-updates/s |")
    sep = "|---|---|---|---|---|---|---|---|---|---|"
    lines = [head, sep]
    for r in rows:
        lattice = "x".join([str(r["cells"])] * r["dim"])
        lines.append(
            f"| {r['device']} ({r['device_name']}) | {r['dim']} | {lattice} | {r['particles']:,} | {r['neighbours']} "
            f"| {r.get('remesh_sums', 'scatter')} | {r['precision']} | {r['integrator']} | {r['ms_per_step']:.3f} "
            f"| {r['updates_per_s']:.3e} |"
        )
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", default=None, help="cpu or cuda:N (default: Warp's preferred device)")
    p.add_argument("--dim", type=int, nargs="+", default=[2, 3], choices=[2, 3],
                   help="space dimensions to time (a row each)")
    p.add_argument("--cells", type=int, nargs="+", default=None,
                   help="lattice nodes per axis (default: 64 128 in 2D, 16 32 in 3D on CPU; larger on CUDA)")
    p.add_argument("--neighbours", nargs="+", default=["lattice", "hashgrid"], choices=["lattice", "hashgrid"],
                   help="neighbour searches to time (a row each)")
    p.add_argument("--precision", default=None, choices=["float32", "float64"],
                   help="default: float64 on the CPU, float32 on CUDA")
    p.add_argument("--integrator", default="rk2", choices=["euler", "rk2", "rk4"], help="the step's time integrator")
    p.add_argument("--remesh-sums", nargs="+", default=["scatter"], choices=["scatter", "gather"],
                   help="remeshing by atomic scatter or by gather (deterministic); both: a side-by-side table")
    p.add_argument("--repeats", type=int, default=5, help="timed batches; the table gives the median")
    p.add_argument("--steps", type=int, default=10, help="steps per timed batch")
    p.add_argument("--baseline", default=None, metavar="CHECKOUT",
                   help="another checkout of the code: the same bench runs with it first, then a before/after table")
    p.add_argument("--kernels", action="store_true",
                   help="time each kernel of the step (and the IB on a sphere/cylinder scene) instead of whole steps")


def copy_bandwidth(device, nbytes: int = 1 << 28, repeats: int = 5) -> float:
    """Measured device copy bandwidth [bytes/s], counting the bytes read and written."""
    n = nbytes // 4
    a = wp.zeros(n, dtype=wp.float32, device=device)
    b = wp.zeros(n, dtype=wp.float32, device=device)
    wp.copy(b, a)
    wp.synchronize_device(device)
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        wp.copy(b, a)
        wp.synchronize_device(device)
        samples.append(time.perf_counter() - t0)
    return 2.0 * n * 4 / statistics.median(samples)


def time_call(fn, device, repeats: int, inner: int = 1) -> float:
    """Median seconds of one call of ``fn`` over ``repeats`` samples of ``inner`` calls each, after one warm-up
    call, the device synchronised around every sample."""
    fn()
    wp.synchronize_device(device)
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        wp.synchronize_device(device)
        samples.append((time.perf_counter() - t0) / inner)
    return statistics.median(samples)


def kernel_table(*, dim: int, cells: int, device: str, precision: str | None, repeats: int, bandwidth: float) -> list:
    """Median time of each kernel of a step on a periodic Taylor-Green lattice and of the IB on a body scene.

    Bytes are the compulsory traffic (each particle's own fields read or written once; the neighbour reads
    that a cache serves are not counted; an atomic add counts as a read and a write).
    """
    base = load_scene("taylor-green" if dim == 2 else "taylor-green-3d")
    scene = base.replace(**{"domain.cells": [cells] * dim, "numerics.precision": precision,
                            "numerics.remesh_sums": "scatter"})  # the rows time the scatter, then the gather
    sim = Simulation(scene, device=device, graph=False)
    sv, st = sim.solver, sim.state
    s = wp.types.type_size_in_bytes(sim.dtype)
    n = st.count
    nodes = 4**dim
    rows = []

    def row(name, fn, nbytes, count=n):
        t = time_call(fn, sim.device, repeats)
        rows.append({"kernel": name, "items": count, "ms": 1e3 * t, "per_s": count / t, "bytes": nbytes,
                     "gbs": nbytes / t / 1e9, "of_copy": nbytes / t / bandwidth})  # fmt: skip

    row("eval_divergence (lattice)", sv.eval_divergence, n * s * (2 * dim + 2))
    row("eval_momentum_rhs (lattice)", sv.eval_momentum_rhs, n * s * (3 * dim + 3))
    row("rk_stage_update", lambda: sv.rk_stage_update(0, 0.0), n * s * (5 * dim + 3))
    row("remesh (scatter + finalize)", sv.remesh, n * s * (2 * dim + 2 + 2 * nodes * (dim + 1) + 4 * dim + 4))
    gs = Simulation(scene.replace(**{"numerics.remesh_sums": "gather"}), device=device, graph=False)
    row("remesh (gather + finalize)", gs.solver.remesh, n * s * (2 * dim + 2 + (dim + 1) + 4 * dim + 4))
    hs = Simulation(scene.replace(**{"numerics.neighbours": "hashgrid"}), device=device, graph=False)
    row("hash_grid_build", hs.solver.build_neighbours, n * s * 3 * 4)
    row("eval_divergence (hashgrid)", hs.solver.eval_divergence, n * s * (2 * dim + 2))
    if dim == 2:
        body = {"kind": "cylinder", "center": [0.5, 0.5], "diameter": 0.25}
    else:
        body = {"kind": "sphere", "center": [0.5, 0.5, 0.5], "diameter": 0.25}
    bsim = Simulation(scene.replace(**{"bodies": [body], "initial.kind": "rest"}), device=device, graph=False)
    ib = bsim.solver.bodies
    nb = ib.points.count
    row("ib forcing (1 stage: interior + 2 x interpolate/spread)", lambda: ib.apply(0, bsim.dt),
        nb * s * 5**dim * (dim + 1) * 2 * 2 + 2 * n * 4, count=nb)  # fmt: skip
    row("reset_levelset + ghost_density", ib.reset_levelset, n * (s + 4 + s))
    return rows


def format_kernel_table(rows: list, *, device, bandwidth: float) -> str:
    lines = [f"device {device.alias} ({device.name}); measured copy bandwidth {bandwidth / 1e9:.1f} GB/s",
             "| kernel | items | ms | items/s | compulsory bytes | GB/s | of copy bandwidth |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        lines.append(f"| {r['kernel']} | {r['items']:,} | {r['ms']:.3f} | {r['per_s']:.3e} | {r['bytes']:,} "
                     f"| {r['gbs']:.2f} | {100 * r['of_copy']:.1f}% |")  # fmt: skip
    return "\n".join(lines)


BASELINE_CHILD = """\
import os, sys
root = os.path.realpath(sys.argv[1])
import warp_rsph
found = os.path.dirname(os.path.realpath(warp_rsph.__file__))
if not found.startswith(root + os.sep):
    print(f"imported warp_rsph from {found}, not from {root}", file=sys.stderr)
    sys.exit(3)
from warp_rsph.cli import main
sys.exit(main(sys.argv[2:]))
"""
"""The baseline's process: imports warp_rsph from the checkout (exit status 3 when another one is found first) and
runs its command line."""

BASELINE_TAIL = 15
"""Lines of a failed baseline's stderr that are shown."""


class BaselineError(SceneError):
    """A ``--baseline`` that is no checkout of the code; one line, exit status 2."""


def baseline_argv(args: argparse.Namespace) -> list[str]:
    """This command's arguments without ``--baseline``: the baseline runs the same bench."""
    argv, skip = [], False
    for a in getattr(args, "argv", None) or sys.argv[1:]:
        if skip or a.startswith("--baseline="):
            skip = False
            continue
        if a == "--baseline":
            skip = True
            continue
        argv.append(a)
    return argv


def baseline_rows(args: argparse.Namespace) -> dict | None:
    """The bench of the checkout ``args.baseline`` with the same arguments, in a process of its own: ms/step by
    (dim, lattice, neighbours, remesh sums, precision, RK), read from the table it prints.

    The process runs in the checkout's folder with the checkout first on ``PYTHONPATH`` (the rest of the caller's
    ``PYTHONPATH`` after it, where Warp may be), and refuses to run another checkout's warp_rsph. A path that holds
    no ``warp_rsph`` package raises :class:`BaselineError`; a baseline that fails or prints no table shows the end
    of its stderr and one line ``warp-rsph: error: ...`` on stderr, and returns None (the bench goes on without the
    comparison).
    """
    root = os.path.realpath(args.baseline)
    if not os.path.isfile(os.path.join(root, "warp_rsph", "__init__.py")):
        raise BaselineError(f"--baseline {args.baseline}: not a checkout of the code (no warp_rsph/__init__.py in "
                            f"{root})")  # fmt: skip
    path = [root] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(path))
    res = subprocess.run([sys.executable, "-c", BASELINE_CHILD, root, *baseline_argv(args)], env=env, cwd=root,
                         capture_output=True, text=True)  # fmt: skip
    err = res.stderr.rstrip().splitlines()
    if res.returncode == 3 and err and err[-1].startswith("imported warp_rsph from"):
        raise BaselineError(f"--baseline {args.baseline}: its process {err[-1]}")
    print(f"baseline {args.baseline}:")
    print(res.stdout.rstrip(), flush=True)
    rows = {}
    for line in res.stdout.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 10 and cells[1].isdigit():
            rows[(int(cells[1]), cells[2], cells[4], cells[5], cells[6], cells[7])] = float(cells[8])
    if res.returncode == 0 and rows:
        return rows
    if err:
        print(f"baseline {args.baseline}: the last lines of its stderr:", file=sys.stderr)
        print("\n".join("    " + ln for ln in err[-BASELINE_TAIL:]), file=sys.stderr)
    why = (f"exited with status {res.returncode}" if res.returncode else "printed no bench table") + (
        f" ({err[-1].strip()})" if err else "")
    print(f"warp-rsph: error: --baseline {args.baseline}: its bench {why}; no before/after table", file=sys.stderr,
          flush=True)  # fmt: skip
    return None


def format_comparison(base: dict, rows: list[dict]) -> str:
    lines = ["| dim | lattice | neighbours | remesh sums | precision | RK | baseline ms/step | ms/step | speed-up |",
             "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        lattice = "x".join([str(r["cells"])] * r["dim"])
        key = (r["dim"], lattice, r["neighbours"], r.get("remesh_sums", "scatter"), r["precision"], r["integrator"])
        b = base.get(key)
        ratio = f"{b / r['ms_per_step']:.2f}x" if b else "-"
        lines.append(f"| {r['dim']} | {lattice} | {r['neighbours']} | {key[3]} | {r['precision']} | {r['integrator']} "
                     f"| {b if b else '-'} | {r['ms_per_step']:.3f} | {ratio} |")  # fmt: skip
    return "\n".join(lines)


def main(args: argparse.Namespace) -> list[dict]:
    device = example_device(args.device)  # a device this machine lacks: a SceneError naming the ones it has
    wanted = bool(getattr(args, "baseline", None)) and not getattr(args, "kernels", False)
    base = baseline_rows(args) if wanted else None
    args.baseline_failed = wanted and base is None  # the command's exit status is then 1
    rows = []
    if getattr(args, "kernels", False):
        bw = copy_bandwidth(device, nbytes=(1 << 28) if device.is_cuda else (1 << 26))
        for dim in args.dim:
            cells = (args.cells or ([1024] if device.is_cuda else [64]) if dim == 2
                     else (args.cells or ([128] if device.is_cuda else [16])))  # fmt: skip
            for n in cells:
                kr = kernel_table(dim=dim, cells=n, device=str(device), precision=args.precision,
                                  repeats=args.repeats, bandwidth=bw)  # fmt: skip
                print(f"{dim}D {n}^{dim}")
                print(format_kernel_table(kr, device=device, bandwidth=bw))
                rows += kr
        return rows
    for dim in args.dim:
        cells = args.cells
        if cells is None:
            if device.is_cuda:
                cells = [512, 2048] if dim == 2 else [64, 128, 256]
            else:
                cells = [64, 128] if dim == 2 else [16, 32]
        for n in cells:
            for nb in args.neighbours:
                for sums in getattr(args, "remesh_sums", ["scatter"]):
                    row = time_step(dim=dim, cells=n, device=str(device), neighbours=nb, precision=args.precision,
                                    integrator=args.integrator, repeats=args.repeats, steps=args.steps,
                                    remesh_sums=sums)  # fmt: skip
                    rows.append(row)
                    print(f"  {dim}D {n}^{dim} {nb:8s} {sums:7s} {row['ms_per_step']:9.3f} ms/step  "
                          f"{row['updates_per_s']:.3e} particle-updates/s", flush=True)  # fmt: skip
    print(format_table(rows))
    if base is not None:
        print("before / after:")
        print(format_comparison(base, rows))
    return rows
