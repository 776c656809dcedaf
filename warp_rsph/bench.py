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

A body scene at its own setup: ``--scene NAME ...`` (built-in scene names or scene TOML files) times each scene's
step as the scene defines it (its lattice, integrator, bodies, boundaries; ``--precision`` still applies) with the
same method, a row each with the scene's name. Nothing of the scene's outputs is written (its ``output`` settings
are switched off in memory). ``--dim``, ``--cells``, ``--neighbours``, ``--integrator``, ``--remesh-sums``,
``--neighbour-tiles`` and ``--kernels`` belong to the Taylor-Green rows and are refused with it:

    warp-rsph bench --device cuda:0 --scene cylinder sphere --baseline /tmp/rsph-base

With ``--baseline`` the scenes are timed in the checkout's process by its own ``load_scene`` and ``Simulation``
(so a checkout from before ``--scene`` can be the baseline), and compared by workload: scene, lattice, precision, RK.

``--ib-passes lanes threads`` times each scene with both versions of the immersed boundary's boundary-point passes
(``Simulation(ib_lanes=...)``: ``lanes``, each point's stencil spread over a warp, CUDA's default; ``threads``, a
thread per point, the CPU's), one after the other in this process, a row each and their ratio:

    warp-rsph bench --device cuda:0 --scene cylinder sphere --ib-passes threads lanes

``--neighbour-tiles off on`` times the 3D lattice rows with ``numerics.neighbour_tiles`` off and on (the divergence
and momentum passes by blocks of particles reading a shared-memory tile of their neighbours' fields), a row each and
the speed-up of the second over the first:

    warp-rsph bench --device cuda:0 --dim 3 --cells 256 --neighbours lattice --neighbour-tiles off on

Without ``--neighbour-tiles`` the Taylor-Green rows run with the option off (``false``, not the scenes' default
``"auto"``), as they run the scatter and not ``numerics.remesh_sums = "auto"``: each row times the configuration it
names, and a ``--baseline`` checkout from before the option times the same passes. The ``--scene`` rows take the
scene's own setting (``"auto"`` unless the scene sets it), resolved: their neighbours cell reads ``lattice tiles``
where the step ran the tiled passes.

``--neighbour-lanes off on`` times the rows with ``numerics.neighbour_lanes`` off and on (the divergence and momentum
passes by a block of 32 threads per particle sharing its neighbour offsets), a row each and the speed-up of the
second over the first: the Taylor-Green rows (lattice neighbours), and with ``--scene`` each scene (its own step with
the option false, then true):

    warp-rsph bench --device cuda:0 --scene cylinder --neighbour-lanes off on

Without it the Taylor-Green rows run with the lanes off (as with the tiles), and the ``--scene`` rows take the
scene's own setting, resolved: their neighbours cell reads ``lattice lanes`` where the step ran the lane passes.
"""

import argparse
import itertools
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import warp as wp

from .scene import Scene, SceneError, load_scene
from .scripts import example_device
from .simulation import Simulation


def taylor_green_scene(*, dim: int, cells: int, neighbours: str = "lattice", precision: str | None = None,
                       integrator: str = "rk2", remesh_sums: str = "scatter", neighbour_tiles: bool = False,
                       neighbour_lanes: bool = False) -> Scene:  # fmt: skip
    """The ``cells^dim`` periodic Taylor-Green scene that the bench's rows time (benchmarks/roofline.py profiles
    the same one)."""
    base = load_scene("taylor-green" if dim == 2 else "taylor-green-3d")
    return base.replace(**{
        "domain.cells": [cells] * dim,
        "numerics.neighbours": neighbours,
        "time.integrator": integrator,
        "numerics.precision": precision,
        "numerics.remesh_sums": remesh_sums,
        "numerics.neighbour_tiles": neighbour_tiles,
        "numerics.neighbour_lanes": neighbour_lanes,
    })  # fmt: skip


def time_step(*, dim: int, cells: int, device: str, neighbours: str = "lattice", precision: str | None = None,
              integrator: str = "rk2", repeats: int = 5, steps: int = 10,
              remesh_sums: str = "scatter", neighbour_tiles: bool = False,
              neighbour_lanes: bool = False) -> dict:  # fmt: skip
    """Median seconds per step of a ``cells^dim`` periodic Taylor-Green scene (``neighbour_tiles``,
    ``neighbour_lanes``: with numerics.neighbour_tiles, numerics.neighbour_lanes on)."""
    scene = taylor_green_scene(dim=dim, cells=cells, neighbours=neighbours, precision=precision,
                               integrator=integrator, remesh_sums=remesh_sums, neighbour_tiles=neighbour_tiles,
                               neighbour_lanes=neighbour_lanes)  # fmt: skip
    sim = Simulation(scene, device=device)
    samples = step_samples(sim, repeats=repeats, steps=steps)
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
        "neighbour_tiles": bool(sim.solver.neighbour_tiles_used),
        "neighbour_lanes": bool(sim.solver.neighbour_lanes_used),
        "offsets": int(sim.solver.offsets.shape[0]),
        "ms_per_step": 1e3 * t,
        "updates_per_s": count / t,
        "spread": (max(samples) - min(samples)) / t,
        "device": str(sim.device),
        "device_name": sim.device.name,
    }


def step_samples(sim: Simulation, *, repeats: int, steps: int) -> list[float]:
    """Seconds per step of ``repeats`` batches of ``steps`` steps each, after a warm-up of two steps that compiles
    the kernels (and captures the CUDA graph), the device synchronised around every batch."""
    sim.step(2)  # compile, capture
    wp.synchronize_device(sim.device)
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim.step(steps)
        wp.synchronize_device(sim.device)
        samples.append((time.perf_counter() - t0) / steps)
    return samples


SCENE_OUTPUTS_OFF = {"output.fields_every": None, "output.usd_every": None, "output.checkpoint_every": None}
"""The scene's outputs, switched off for the bench (diagnostics, the one output that cannot be None, are written only
by a run with an output folder, which the bench never makes)."""


class BenchError(SceneError):
    """Options of the bench that do not go together; one line, exit status 2."""


def bench_scene(source: str, *, precision: str | None = None) -> Scene:
    """The scene ``source`` (a built-in name or a TOML file) as the bench times it: its own step, ``precision``
    (None: the scene's own, else the device's default) and no outputs. A scene beyond its limits is a SceneError."""
    scene = load_scene(source)
    over = dict(SCENE_OUTPUTS_OFF)
    if precision is not None:
        over["numerics.precision"] = precision
    scene = scene.replace(**over)
    reasons = scene.unsafe_reasons()
    if reasons:
        raise SceneError(f"--scene {source}: {reasons[0]} (the bench times scenes within their limits)")
    scene.time_step()  # a time.dt above its stable limit: a SceneError now, before any baseline runs
    return scene


def time_scene(scene: Scene, *, device: str, repeats: int = 5, steps: int = 10, ib_lanes: bool | None = None,
               ib_fused: bool = False) -> dict:  # fmt: skip
    """Median seconds per step of ``scene``'s own step (its lattice, integrator, bodies and boundaries); a row of
    :func:`format_scene_table`. Give it a scene from :func:`bench_scene` (no outputs). ``ib_lanes``: the boundary
    points' passes (``Simulation``'s option; None: the device's default)."""
    for key, value in SCENE_OUTPUTS_OFF.items():
        if getattr(scene.output, key.split(".")[1]) != value:
            raise ValueError(f"time_scene: {key} must be None (the bench writes no outputs); use bench_scene()")
    sim = Simulation(scene, device=device, ib_fused=ib_fused, **({} if ib_lanes is None else {"ib_lanes": ib_lanes}))
    samples = step_samples(sim, repeats=repeats, steps=steps)
    t = statistics.median(samples)
    count = int(sim.state.count)  # with the particles of an open boundary's buffers
    d = scene.domain
    return {
        "scene": scene.name.replace("|", "/"),  # a table cell
        "dim": d.dim,
        "lattice": "x".join(map(str, d.cells)),
        "particles": count,
        "neighbours": scene.numerics.neighbours,
        "precision": sim.precision,
        "integrator": scene.time.integrator,
        "remesh_sums": sim.solver.remesh_sums,  # "auto" resolved
        "neighbour_tiles": bool(sim.solver.neighbour_tiles_used),  # "auto" resolved
        "neighbour_lanes": bool(sim.solver.neighbour_lanes_used),  # "auto" resolved
        "bodies": len(scene.bodies),
        "ms_per_step": 1e3 * t,
        "updates_per_s": count / t,
        "spread": (max(samples) - min(samples)) / t,
        "device": str(sim.device),
        "device_name": sim.device.name,
    }


def neighbours_cell(row: dict) -> str:
    """A row's neighbours cell: the search, and ``tiles`` or ``lanes`` where the step ran those passes."""
    return row["neighbours"] + (" tiles" if row.get("neighbour_tiles") else "") + (
        " lanes" if row.get("neighbour_lanes") else "")


def format_scene_table(rows: list[dict]) -> str:
    head = ("| device | scene | dim | lattice | particles | neighbours | remesh sums | precision | RK | ms/step "
            "| particle-updates/s |")
    lines = [head, "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['device']} ({r['device_name']}) | {r['scene']} | {r['dim']} | {r['lattice']} | {r['particles']:,} "
            f"| {neighbours_cell(r)} | {r['remesh_sums']} | {r['precision']} | {r['integrator']} "
            f"| {r['ms_per_step']:.3f} | {r['updates_per_s']:.3e} |"
        )
    return "\n".join(lines)


def format_table(rows: list[dict]) -> str:
    head = ("| device | dim | lattice | particles | neighbours | remesh sums | precision | RK | ms/step "
            "| particle-updates/s |")
    sep = "|---|---|---|---|---|---|---|---|---|---|"
    lines = [head, sep]
    for r in rows:
        lattice = "x".join([str(r["cells"])] * r["dim"])
        lines.append(
            f"| {r['device']} ({r['device_name']}) | {r['dim']} | {lattice} | {r['particles']:,} "
            f"| {neighbours_cell(r)} | {r.get('remesh_sums', 'scatter')} | {r['precision']} | {r['integrator']} "
            f"| {r['ms_per_step']:.3f} | {r['updates_per_s']:.3e} |"
        )
    return "\n".join(lines)


class _Default(list):
    """A list default that the command line did not give (``--scene`` refuses only the options given)."""


class _DefaultStr(str):
    """A string default that the command line did not give."""


def _given(value) -> bool:
    return value is not None and value is not False and not isinstance(value, _Default | _DefaultStr)


TAYLOR_GREEN_OPTIONS = ("dim", "cells", "neighbours", "integrator", "remesh_sums", "neighbour_tiles", "kernels")
"""The options of the Taylor-Green rows, refused with ``--scene`` (the scene sets its own)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", default=None, help="cpu or cuda:N (default: Warp's preferred device)")
    p.add_argument("--dim", type=int, nargs="+", default=_Default([2, 3]), choices=[2, 3],
                   help="space dimensions to time (a row each)")
    p.add_argument("--cells", type=int, nargs="+", default=None,
                   help="lattice nodes per axis (default: 64 128 in 2D, 16 32 in 3D on CPU; larger on CUDA)")
    p.add_argument("--neighbours", nargs="+", default=_Default(["lattice", "hashgrid"]),
                   choices=["lattice", "hashgrid"], help="neighbour searches to time (a row each)")
    p.add_argument("--precision", default=None, choices=["float32", "float64"],
                   help="default: float64 on the CPU, float32 on CUDA (with --scene: the scene's own, if it sets one)")
    p.add_argument("--integrator", default=_DefaultStr("rk2"), choices=["euler", "rk2", "rk4"],
                   help="the step's time integrator")
    p.add_argument("--remesh-sums", nargs="+", default=_Default(["scatter"]), choices=["scatter", "gather", "tiled"],
                   help="remeshing by atomic scatter, by gather (deterministic) or by the tiled scatter (blocks of "
                        "particles into shared memory); several: a row each")
    p.add_argument("--neighbour-tiles", nargs="+", choices=["off", "on"], default=None,
                   help="3D lattice rows with numerics.neighbour_tiles off and/or on (the divergence and momentum "
                        "passes by blocks of particles reading a shared-memory tile), a row each and the speed-up "
                        "of on over off; needs --dim 3 --neighbours lattice; not with --baseline or --kernels. "
                        "Default: off (the plain passes, not the scenes' default 'auto', so that a --baseline "
                        "times the same passes); --scene rows take the scene's own setting")
    p.add_argument("--neighbour-lanes", nargs="+", choices=["off", "on"], default=None,
                   help="rows with numerics.neighbour_lanes off and/or on (the divergence and momentum passes by a "
                        "block of 32 threads per particle sharing its neighbour offsets), a row each and the "
                        "speed-up of on over off: the Taylor-Green rows (on needs --neighbours lattice) and, with "
                        "--scene, each scene; not with --baseline, --kernels or --neighbour-tiles. Default: off for "
                        "the Taylor-Green rows, the scene's own setting for --scene rows")
    p.add_argument("--scene", nargs="+", action="extend", default=None, metavar="NAME",
                   help="instead of the Taylor-Green rows, time these scenes (built-in names or scene TOML files; a "
                        "row each) at their own setup: lattice, integrator, bodies, boundaries; no outputs written. "
                        "Not with --dim, --cells, --neighbours, --integrator, --remesh-sums, --neighbour-tiles or "
                        "--kernels")
    p.add_argument("--repeats", type=int, default=5, help="timed batches; the table gives the median")
    p.add_argument("--steps", type=int, default=10, help="steps per timed batch")
    p.add_argument("--baseline", default=None, metavar="CHECKOUT",
                   help="another checkout of the code: the same bench runs with it first, then a before/after table")
    p.add_argument("--kernels", action="store_true",
                   help="time each kernel of the step (and the IB on a sphere/cylinder scene) instead of whole steps")
    p.add_argument("--ib-passes", nargs="+", choices=["lanes", "threads", "fused"], default=None,
                   help="with --scene: time each scene with these versions of the immersed boundary's boundary-point "
                        "passes (lanes: a warp per point, CUDA's default; threads: a thread per point, the CPU's; "
                        "fused: a stage's whole forcing of fixed bodies in one launch), a row each and their ratios; "
                        "not with --baseline")  # fmt: skip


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
                            "numerics.remesh_sums": "scatter",  # the rows time the scatter, then the gather
                            # a thread per particle, then the lanes and (3D) the tiles
                            "numerics.neighbour_tiles": False, "numerics.neighbour_lanes": False})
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
    # numerics.neighbour_lanes: the same passes by a block of lanes per particle
    lanes = Simulation(scene.replace(**{"numerics.neighbour_lanes": True}), device=device, graph=False).solver
    row("eval_divergence (lattice lanes)", lanes.eval_divergence, n * s * (2 * dim + 2))
    row("eval_momentum_rhs (lattice lanes)", lanes.eval_momentum_rhs, n * s * (3 * dim + 3))
    if dim == 3:  # numerics.neighbour_tiles: the same passes by blocks reading a shared tile
        tiled = Simulation(scene.replace(**{"numerics.neighbour_tiles": True}), device=device, graph=False).solver
        row("eval_divergence (lattice tiles)", tiled.eval_divergence, n * s * (2 * dim + 2))
        row("eval_momentum_rhs (lattice tiles)", tiled.eval_momentum_rhs, n * s * (3 * dim + 3))
    row("rk_stage_update", lambda: sv.rk_stage_update(0, 0.0), n * s * (5 * dim + 3))
    row("remesh (scatter + finalize)", sv.remesh, n * s * (2 * dim + 2 + 2 * nodes * (dim + 1) + 4 * dim + 4))
    gs = Simulation(scene.replace(**{"numerics.remesh_sums": "gather"}), device=device, graph=False)
    row("remesh (gather + finalize)", gs.solver.remesh, n * s * (2 * dim + 2 + (dim + 1) + 4 * dim + 4))
    ts = Simulation(scene.replace(**{"numerics.remesh_sums": "tiled"}), device=device, graph=False)
    row("remesh (tiled scatter + finalize)", ts.solver.remesh, n * s * (2 * dim + 2 + (dim + 1) + 4 * dim + 4))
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

SCENE_CHILD = BASELINE_CHILD.split("from warp_rsph.cli")[0] + """\
import json, statistics, time
import warp as wp
wp.init()
from warp_rsph.scene import load_scene
from warp_rsph.simulation import Simulation
device, precision, repeats, steps = sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5])
for source in sys.argv[6:]:
    scene = load_scene(source)
    for key in ("output.fields_every", "output.usd_every", "output.checkpoint_every"):
        try:
            scene = scene.replace(**{key: None})
        except Exception:  # an output the checkout's scenes do not have
            pass
    if precision != "-":
        scene = scene.replace(**{"numerics.precision": precision})
    sim = Simulation(scene, device=device)
    sim.step(2)
    wp.synchronize_device(sim.device)
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim.step(steps)
        wp.synchronize_device(sim.device)
        samples.append((time.perf_counter() - t0) / steps)
    d = scene.domain
    print(json.dumps({"scene": scene.name.replace("|", "/"), "dim": d.dim, "lattice": "x".join(map(str, d.cells)),
                      "precision": getattr(sim, "precision", scene.numerics.precision),
                      "integrator": scene.time.integrator, "ms_per_step": 1e3 * statistics.median(samples)}),
          flush=True)
"""
"""The baseline's process for ``--scene``: the scenes timed with the checkout's own ``load_scene`` and
``Simulation`` (which every checkout has, also one from before ``--scene``), by :func:`step_samples`' method, one
JSON line each."""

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


def _baseline_process(args: argparse.Namespace, child: str, argv: list[str]):
    """Run ``child`` (a script) in a process of the checkout ``args.baseline``: in its folder, the checkout first on
    ``PYTHONPATH`` (the rest of the caller's ``PYTHONPATH`` after it, where Warp may be). A path that holds no
    ``warp_rsph`` package, or a process that imported another checkout's, raises :class:`BaselineError`."""
    root = os.path.realpath(args.baseline)
    if not os.path.isfile(os.path.join(root, "warp_rsph", "__init__.py")):
        raise BaselineError(f"--baseline {args.baseline}: not a checkout of the code (no warp_rsph/__init__.py in "
                            f"{root})")  # fmt: skip
    path = [root] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(path))
    res = subprocess.run([sys.executable, "-c", child, root, *argv], env=env, cwd=root, capture_output=True,
                         text=True)  # fmt: skip
    err = res.stderr.rstrip().splitlines()
    if res.returncode == 3 and err and err[-1].startswith("imported warp_rsph from"):
        raise BaselineError(f"--baseline {args.baseline}: its process {err[-1]}")
    return res, err


def _baseline_failed(args: argparse.Namespace, res, err: list[str], subject: str, missing: str) -> None:
    """The end of a failed baseline's stderr, then one line ``warp-rsph: error: ...``."""
    if err:
        print(f"baseline {args.baseline}: the last lines of its stderr:", file=sys.stderr)
        print("\n".join("    " + ln for ln in err[-BASELINE_TAIL:]), file=sys.stderr)
    why = (f"exited with status {res.returncode}" if res.returncode else f"printed no {missing}") + (
        f" ({err[-1].strip()})" if err else "")
    print(f"warp-rsph: error: --baseline {args.baseline}: its {subject} {why}; no before/after table", file=sys.stderr,
          flush=True)  # fmt: skip


def baseline_rows(args: argparse.Namespace) -> dict | None:
    """The bench of the checkout ``args.baseline`` with the same arguments, in a process of its own
    (:func:`_baseline_process`): ms/step by (dim, lattice, neighbours, remesh sums, precision, RK), read from the
    table it prints. A baseline that fails or prints no table shows the end of its stderr and one line
    ``warp-rsph: error: ...`` on stderr, and returns None (the bench goes on without the comparison)."""
    res, err = _baseline_process(args, BASELINE_CHILD, baseline_argv(args))
    print(f"baseline {args.baseline}:")
    print(res.stdout.rstrip(), flush=True)
    rows = {}
    for line in res.stdout.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 10 and cells[1].isdigit():
            rows[(int(cells[1]), cells[2], cells[4], cells[5], cells[6], cells[7])] = float(cells[8])
    if res.returncode == 0 and rows:
        return rows
    _baseline_failed(args, res, err, "bench", "bench table")
    return None


def baseline_scene_rows(args: argparse.Namespace, device) -> dict | None:
    """``--scene`` with ``--baseline``: each scene's step timed in the checkout's process with its own
    ``load_scene`` and ``Simulation`` (:data:`SCENE_CHILD`; a scene file's path made absolute, since that process
    runs in the checkout's folder): ms/step by (scene, dim, lattice, precision, RK), the workload; the neighbour
    search and the remeshing sums are the code's own choice in each tree. None, with one error line, when it fails."""
    sources = [str(Path(n).resolve()) if Path(n).exists() else n for n in args.scene]
    argv = [str(device), args.precision or "-", str(args.repeats), str(args.steps), *sources]
    res, err = _baseline_process(args, SCENE_CHILD, argv)
    rows = {}
    for line in res.stdout.splitlines():
        if line.startswith("{"):
            r = json.loads(line)
            rows[(r["scene"], r["dim"], r["lattice"], r["precision"], r["integrator"])] = r["ms_per_step"]
            print(f"  baseline {r['scene']} {r['dim']}D {r['lattice']} {r['integrator']} {r['ms_per_step']:9.3f} "
                  f"ms/step", flush=True)  # fmt: skip
    if res.returncode == 0 and len(rows) == len(sources):
        return rows
    _baseline_failed(args, res, err, "scene timing", "row for every scene")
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


def format_scene_comparison(base: dict, rows: list[dict]) -> str:
    lines = ["| scene | dim | lattice | neighbours | remesh sums | precision | RK | baseline ms/step | ms/step "
             "| speed-up |", "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        key = (r["scene"], r["dim"], r["lattice"], r["precision"], r["integrator"])
        b = base.get(key)
        ratio = f"{b / r['ms_per_step']:.2f}x" if b else "-"
        lines.append(f"| {r['scene']} | {r['dim']} | {r['lattice']} | {neighbours_cell(r)} | {r['remesh_sums']} "
                     f"| {r['precision']} | {r['integrator']} | {f'{b:.3f}' if b else '-'} | {r['ms_per_step']:.3f} "
                     f"| {ratio} |")  # fmt: skip
    return "\n".join(lines)


def scene_main(args: argparse.Namespace, device) -> list[dict]:
    """``--scene``: a row each, timed after the baseline's (when asked for) in this process."""
    given = [o for o in TAYLOR_GREEN_OPTIONS if _given(getattr(args, o, None))]
    if given:
        names = ", ".join("--" + o.replace("_", "-") for o in given)
        raise BenchError(f"--scene times each scene at its own setup: {names} cannot go with it (options of the "
                         "Taylor-Green rows; change a scene in its TOML file: warp-rsph scenes --dump NAME)")
    passes = getattr(args, "ib_passes", None)
    if passes and getattr(args, "baseline", None):
        raise BenchError("--ib-passes compares two versions of this code in one process: it cannot go with "
                         "--baseline (run the two commands one after the other)")  # fmt: skip
    lanes = lanes_choices(args)
    scenes = [bench_scene(n, precision=args.precision) for n in args.scene]  # bad names: one line, before anything
    if lanes:  # each scene with numerics.neighbour_lanes off, then on (a refusal: one line, before anything)
        scenes = [lanes_scene(scene, name, lane) for scene, name in zip(scenes, args.scene, strict=True)
                  for lane in lanes]  # fmt: skip
    base = baseline_scene_rows(args, device) if getattr(args, "baseline", None) else None
    args.baseline_failed = bool(getattr(args, "baseline", None)) and base is None
    rows = []
    for scene in scenes:
        for choice in list(dict.fromkeys(passes)) if passes else [None]:
            row = time_scene(scene, device=str(device), repeats=args.repeats, steps=args.steps,
                             ib_lanes=None if choice in (None, "fused") else choice == "lanes",
                             ib_fused=choice == "fused")  # fmt: skip
            if choice is not None:
                row["scene"] += f" [ib {choice}]"
                row["ib_passes"] = choice
            rows.append(row)
            searched = f" {neighbours_cell(row)}" if lanes else ""
            print(f"  {row['scene']} {row['dim']}D {row['lattice']}{searched} {row['integrator']} "
                  f"{row['ms_per_step']:9.3f} ms/step  {row['updates_per_s']:.3e} particle-updates/s",
                  flush=True)  # fmt: skip
    print(format_scene_table(rows))
    if base is not None:
        print("before / after:")
        print(format_scene_comparison(base, rows))
    if passes and len(set(passes)) >= 2:
        print("ib passes, against the first given:")
        print(format_ib_passes_comparison(rows, list(dict.fromkeys(passes))))
    if len(lanes) >= 2:
        print("neighbour lanes, against the first given:")
        print(format_neighbour_lanes_scene_comparison(rows, lanes))
    return rows


def lanes_scene(scene: Scene, source: str, lane: str) -> Scene:
    """``scene`` with numerics.neighbour_lanes off or on (``lane``); a scene that refuses it: a BenchError."""
    try:
        return scene.replace(**{"numerics.neighbour_lanes": lane == "on"})
    except SceneError as err:
        raise BenchError(f"--scene {source} --neighbour-lanes {lane}: {err}") from None


def format_ib_passes_comparison(rows: list[dict], choices: list[str] | None = None) -> str:
    """Per scene: ms per step with each version of the boundary-point passes (``choices``, in order; default threads,
    lanes) and each one's speed-up over the first."""
    choices = choices or ["threads", "lanes"]
    lines = ["| scene | lattice | precision | " + " | ".join(f"{c} ms/step" for c in choices) + " | "
             + " | ".join(f"{c} speed-up" for c in choices[1:]) + " |",
             "|---|---|---|" + "---|" * (2 * len(choices) - 1)]  # fmt: skip
    by = {}
    for r in rows:
        by.setdefault((r["scene"].rsplit(" [ib ", 1)[0], r["lattice"], r["precision"]), {})[r["ib_passes"]] = r
    for (scene, lattice, precision), got in by.items():
        ms = [got[c]["ms_per_step"] for c in choices]
        lines.append(f"| {scene} | {lattice} | {precision} | " + " | ".join(f"{m:.3f}" for m in ms) + " | "
                     + " | ".join(f"{ms[0] / m:.2f}x" for m in ms[1:]) + " |")  # fmt: skip
    return "\n".join(lines)


def format_neighbour_tiles_comparison(rows: list[dict], choices: list[str], option: str = "tiles") -> str:
    """Per lattice, remeshing and precision: ms per step with numerics.neighbour_tiles (``option`` "lanes":
    numerics.neighbour_lanes) as in ``choices`` ("off", "on", in order) and the speed-up of the second over the
    first."""
    lines = ["| dim | lattice | remesh sums | precision | RK | " + " | ".join(f"{option} {c} ms/step" for c in choices)
             + " | speed-up |", "|---|---|---|---|---|" + "---|" * (len(choices) + 1)]  # fmt: skip
    by = {}
    for r in rows:
        key = (r["dim"], "x".join([str(r["cells"])] * r["dim"]), r["remesh_sums"], r["precision"], r["integrator"])
        by.setdefault(key, {})["on" if r.get(f"neighbour_{option}") else "off"] = r["ms_per_step"]
    for (dim, lattice, sums, precision, rk), got in by.items():
        ms = [got[c] for c in choices]
        lines.append(f"| {dim} | {lattice} | {sums} | {precision} | {rk} | " + " | ".join(f"{m:.3f}" for m in ms)
                     + f" | {ms[0] / ms[1]:.2f}x |")  # fmt: skip
    return "\n".join(lines)


def format_neighbour_lanes_scene_comparison(rows: list[dict], choices: list[str]) -> str:
    """Per scene (and boundary-point passes), lattice and precision: ms per step with numerics.neighbour_lanes as in
    ``choices`` ("off", "on", in order) and the speed-up of the second over the first."""
    lines = ["| scene | lattice | precision | RK | " + " | ".join(f"lanes {c} ms/step" for c in choices)
             + " | speed-up |", "|---|---|---|---|" + "---|" * (len(choices) + 1)]  # fmt: skip
    by = {}
    for r in rows:
        key = (r["scene"], r["lattice"], r["precision"], r["integrator"])
        by.setdefault(key, {})["on" if r.get("neighbour_lanes") else "off"] = r["ms_per_step"]
    for (scene, lattice, precision, rk), got in by.items():
        ms = [got[c] for c in choices]
        lines.append(f"| {scene} | {lattice} | {precision} | {rk} | " + " | ".join(f"{m:.3f}" for m in ms)
                     + f" | {ms[0] / ms[1]:.2f}x |")  # fmt: skip
    return "\n".join(lines)


def lanes_choices(args: argparse.Namespace) -> list[str]:
    """``--neighbour-lanes`` as given (each once, in order; empty: not given), refused where it does not apply."""
    lanes = list(dict.fromkeys(getattr(args, "neighbour_lanes", None) or []))
    if not lanes:
        return lanes
    if getattr(args, "baseline", None) or getattr(args, "kernels", False):
        raise BenchError("--neighbour-lanes compares the two passes in one process: it cannot go with --baseline "
                         "or --kernels (--kernels times the lane passes anyway)")  # fmt: skip
    if getattr(args, "neighbour_tiles", None):
        raise BenchError("--neighbour-lanes cannot go with --neighbour-tiles (each replaces the thread passes; time "
                         "one against the thread passes at a time)")  # fmt: skip
    if "on" in lanes and not getattr(args, "scene", None) and list(args.neighbours) != ["lattice"]:
        raise BenchError("--neighbour-lanes on needs --neighbours lattice (the lanes share the offset table's "
                         "entries)")  # fmt: skip
    return lanes


def main(args: argparse.Namespace) -> list[dict]:
    device = example_device(args.device)  # a device this machine lacks: a SceneError naming the ones it has
    if getattr(args, "ib_passes", None) and not getattr(args, "scene", None):
        raise BenchError("--ib-passes times body scenes: give it with --scene NAME ...")
    if getattr(args, "scene", None):
        return scene_main(args, device)
    lanes = lanes_choices(args)
    tiles = list(dict.fromkeys(getattr(args, "neighbour_tiles", None) or []))
    if tiles:
        if getattr(args, "baseline", None) or getattr(args, "kernels", False):
            raise BenchError("--neighbour-tiles compares the two passes in one process: it cannot go with --baseline "
                             "or --kernels (--kernels times the tiled passes in 3D anyway)")  # fmt: skip
        if "on" in tiles and (list(args.dim) != [3] or list(args.neighbours) != ["lattice"]):
            raise BenchError("--neighbour-tiles on needs --dim 3 --neighbours lattice (the tiled passes are 3D "
                             "lattice ones)")  # fmt: skip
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
                for sums, tile, lane in itertools.product(getattr(args, "remesh_sums", ["scatter"]), tiles or ["off"],
                                                          lanes or ["off"]):  # fmt: skip
                    row = time_step(dim=dim, cells=n, device=str(device), neighbours=nb, precision=args.precision,
                                    integrator=str(args.integrator), repeats=args.repeats, steps=args.steps,
                                    remesh_sums=str(sums), neighbour_tiles=tile == "on",
                                    neighbour_lanes=lane == "on")  # fmt: skip
                    rows.append(row)
                    label = neighbours_cell(row)
                    print(f"  {dim}D {n}^{dim} {label:8s} {sums:7s} {row['ms_per_step']:9.3f} ms/step  "
                          f"{row['updates_per_s']:.3e} particle-updates/s", flush=True)  # fmt: skip
    print(format_table(rows))
    if len(tiles) >= 2:
        print("neighbour tiles, against the first given:")
        print(format_neighbour_tiles_comparison(rows, tiles))
    if len(lanes) >= 2:
        print("neighbour lanes, against the first given:")
        print(format_neighbour_tiles_comparison(rows, lanes, option="lanes"))
    if base is not None:
        print("before / after:")
        print(format_comparison(base, rows))
    return rows
