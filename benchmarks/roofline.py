"""Roofline of the step's kernels from Nsight Compute (ncu) counters: for each kernel its time, DRAM bytes moved,
FP32 flops, the achieved fractions of the card's DRAM bandwidth and FP32 peak, and what bounds it.

    python benchmarks/roofline.py --profile tg3d-256        # prints the ncu command line that profiles the case
    python benchmarks/roofline.py --run tg3d-256            # what that command runs: warm-up, then profiled steps
    python benchmarks/roofline.py --parse roofline-tg3d-256.csv [--peak-bandwidth GBS --peak-fp32 TFLOPS]
    python benchmarks/roofline.py --campaign --out DIR --device cuda:0   # both cases: ncu, then the tables

Cases (``--run``): ``tg3d-256`` is the step that ``warp-rsph bench --device cuda:0 --dim 3 --cells 256 --neighbours
lattice --precision float32`` times (3D periodic Taylor-Green, RK2, M4' remeshing by scatter, lattice neighbours,
float32; the scene of ``warp_rsph.bench.taylor_green_scene``); ``tg3d-256-tiles`` the same step with
``numerics.neighbour_tiles`` on (the neighbour passes by blocks reading a shared-memory tile); ``cylinder`` is the
cylinder scene at its own size (``Simulation(load_scene("cylinder"), graph=False)``: 2D, RK4, the immersed
boundary). All run without the CUDA graph, so that each kernel is a launch of its own: a few warm-up steps (which
compile the kernels), then the profiled steps between ``cuProfilerStart`` and ``cuProfilerStop`` (ncu
``--profile-from-start off`` profiles only those). The kernel filter keeps Warp's kernels
(``*_cuda_kernel_forward``: the solver's), not the native helpers (memset, scans).

The ncu command (``--profile``) asks for these metrics (``--page raw --csv``: one row per kernel launch):

- ``gpu__time_duration.sum``: the kernel's duration;
- ``dram__bytes_read.sum``, ``dram__bytes_write.sum``: DRAM bytes moved;
- ``sm__sass_thread_inst_executed_op_{fadd,fmul,ffma}_pred_on.sum``: FP32 thread instructions executed;
  flops = fadd + fmul + 2 ffma;
- the peaks: ``dram__bytes.sum.peak_sustained`` [byte/cycle] x ``dram__cycles_elapsed.avg.per_second`` (the DRAM
  clock) is the DRAM bandwidth; 2 x ``sm__sass_thread_inst_executed_op_ffma_pred_on.sum.peak_sustained``
  [inst/cycle] x ``sm__cycles_elapsed.avg.per_second`` (the SM clock) the FP32 peak;
- ncu's own speed-of-light fractions ``dram__throughput.avg.pct_of_peak_sustained_elapsed`` and
  ``sm__throughput.avg.pct_of_peak_sustained_elapsed`` (a cross-check; the SM one counts every SM pipeline, not
  only FP32).

Sources for the metric names, the peaks and the CSV layout:

- the Nsight Compute CLI manual, https://docs.nvidia.com/nsight-compute/NsightComputeCli, for the options
  (``--csv``, ``--page raw``, ``--print-units base``, ``--metrics``, ``--kernel-name regex:``, ``--launch-skip``,
  ``--launch-count``, ``--target-processes all``, ``--profile-from-start off``, ``--clock-control none``,
  ``--log-file``; public scripts that parse ncu's output use them the same way), and the
  Kernel Profiling Guide, https://docs.nvidia.com/nsight-compute/ProfilingGuide (metric names ``unit__counter``
  with the roll-ups ``.sum``/``.avg`` and the sub-metrics ``.peak_sustained``, ``.per_second``,
  ``.pct_of_peak_sustained_elapsed``; its "Roofline" section);
- Nsight Compute's own roofline, the section file ``SpeedOfLight_RooflineChart.section`` (in the tool's
  ``sections/`` folder): peak work ``sm__sass_thread_inst_executed_op_ffma_pred_on.sum.peak_sustained * 2`` times
  ``sm__cycles_elapsed.avg.per_second``, peak traffic ``dram__bytes.sum.peak_sustained`` times
  ``dram__cycles_elapsed.avg.per_second``, achieved work fadd + fmul + 2 ffma per cycle times the SM clock; and its
  rule ``SOLFPRoofline.py`` (achieved fp32 = fadd + fmul + 2 * ffma). NVIDIA's forum answer
  https://forums.developer.nvidia.com/t/about-the-flops-in-ncu-report/215350 quotes the same expression;
- the raw page's CSV: a header line (``"ID","Process ID","Process Name","Host Name","Kernel Name", ..., then one
  column per metric``), a line of units (empty for the columns that are no metric), then one line per profiled
  launch; every field quoted, so commas inside a field (``"(256, 1, 1)"``, thousands separators ``"1,234"``) stay
  in it. ncu's ``==PROF==`` and ``==WARNING==`` lines may come before the header and after the rows (with
  ``--log-file`` they are in the file): the parser skips every line before the header, every line that is not a
  row of the header's length, and a header or units line repeated further down; a CSV without its units line is
  read in the units of ``--print-units base`` (``BASE_UNITS``).

The table (``--parse``): per kernel (Warp's name without its module prefix and hash suffix: ``sph_kernels__locals
__eval_momentum_rhs_218561a2_cuda_kernel_forward`` is ``eval_momentum_rhs``), the launches, the median time per
launch, the share of the profiled kernels' time, the DRAM bytes per launch, and the rates over all its launches
(total bytes and flops over total time): GB/s and its fraction of the DRAM peak, GFLOP/s and its fraction of the
FP32 peak, the arithmetic intensity (flop per DRAM byte). **Bound**: ``latency`` when both fractions are under
30% (neither roof is near: too few threads in flight, dependent loads, atomics, or cache-served reads that DRAM
counters do not see), or ``SM issue`` when ncu's SM throughput is at least 60% there (busy with instructions other
than FP32 arithmetic); otherwise ``memory`` when the bandwidth fraction is the larger, ``compute`` when the FP32
one is. The peaks come from the metrics when the CSV has them (per launch, at the clocks it ran at), else from
``--peak-bandwidth`` and ``--peak-fp32``.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import math
import re
import shlex
import shutil
import statistics
import subprocess
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

TIME = "gpu__time_duration.sum"
DRAM_READ = "dram__bytes_read.sum"
DRAM_WRITE = "dram__bytes_write.sum"
FADD = "sm__sass_thread_inst_executed_op_fadd_pred_on.sum"
FMUL = "sm__sass_thread_inst_executed_op_fmul_pred_on.sum"
FFMA = "sm__sass_thread_inst_executed_op_ffma_pred_on.sum"
DRAM_PEAK_PER_CYCLE = "dram__bytes.sum.peak_sustained"
DRAM_CLOCK = "dram__cycles_elapsed.avg.per_second"
FFMA_PEAK_PER_CYCLE = "sm__sass_thread_inst_executed_op_ffma_pred_on.sum.peak_sustained"
SM_CLOCK = "sm__cycles_elapsed.avg.per_second"
DRAM_SOL = "dram__throughput.avg.pct_of_peak_sustained_elapsed"
SM_SOL = "sm__throughput.avg.pct_of_peak_sustained_elapsed"

REQUIRED = (TIME, DRAM_READ, DRAM_WRITE, FADD, FMUL, FFMA)
"""The metrics the table cannot do without."""
PEAK_BANDWIDTH_METRICS = (DRAM_PEAK_PER_CYCLE, DRAM_CLOCK)
PEAK_FP32_METRICS = (FFMA_PEAK_PER_CYCLE, SM_CLOCK)
METRICS = (*REQUIRED, *PEAK_BANDWIDTH_METRICS, *PEAK_FP32_METRICS, DRAM_SOL, SM_SOL)
"""What ``--profile`` asks ncu for."""

BASE_UNITS = {TIME: "nsecond", DRAM_READ: "byte", DRAM_WRITE: "byte", FADD: "inst", FMUL: "inst", FFMA: "inst",
              DRAM_PEAK_PER_CYCLE: "byte/cycle", DRAM_CLOCK: "cycle/second", FFMA_PEAK_PER_CYCLE: "inst/cycle",
              SM_CLOCK: "cycle/second", DRAM_SOL: "%", SM_SOL: "%"}  # fmt: skip
"""The metrics' units with ``--print-units base``: what a CSV without its units line is read in."""

KERNEL_FILTER = "regex:_cuda_kernel_forward"
"""ncu's kernel filter: Warp's kernels (its CUDA functions are ``<key>_<hash>_cuda_kernel_forward``)."""
LAUNCH_COUNT = 1000
"""ncu's ``--launch-count``: a bound only; the profiled steps launch fewer kernels (about 10 a Taylor-Green RK2 step,
a few tens a cylinder RK4 step)."""
LATENCY_BELOW = 0.30
"""A kernel under this fraction of both the DRAM and the FP32 peak is ``latency`` bound (or ``SM issue``)."""
SM_ISSUE_FROM = 60.0
"""ncu's SM throughput [%] from which a kernel under both roofs is ``SM issue`` bound rather than ``latency``."""


@dataclass(frozen=True)
class Case:
    name: str
    what: str
    warmup: int  # steps before the profiled ones (the first compiles the kernels)
    steps: int  # profiled steps


CASES = {c.name: c for c in (
    Case("tg3d-256", "3D periodic Taylor-Green 256^3, RK2, lattice neighbours, float32 (warp-rsph bench's step)", 2, 2),
    Case("tg3d-256-tiles", "tg3d-256 with numerics.neighbour_tiles on (the neighbour passes through shared-memory "
         "tiles)", 2, 2),
    Case("cylinder", "the cylinder scene at its own size (2D, RK4, immersed boundary)", 2, 2),
)}  # fmt: skip


class RooflineError(ValueError):
    """A CSV the table cannot be made from, or options that do not go together; one line, exit status 2."""


# --- the ncu command line -----------------------------------------------------------------------------------------
def profile_argv(case: str, *, csv_file: str | None = None, device: str = "cuda:0", python: str = "python",
                 ncu: str = "ncu") -> list[str]:  # fmt: skip
    """The ncu command line that profiles ``case``'s steps (``--run``), its raw CSV in ``csv_file`` (None: on
    ncu's stdout, among the run's own output)."""
    if case not in CASES:
        raise RooflineError(f"no case {case!r} (cases: {', '.join(CASES)})")
    argv = [ncu, "--target-processes", "all", "--profile-from-start", "off", "--clock-control", "none",
            "--csv", "--page", "raw", "--print-units", "base", "--metrics", ",".join(METRICS),
            "--kernel-name", KERNEL_FILTER, "--launch-skip", "0", "--launch-count", str(LAUNCH_COUNT)]  # fmt: skip
    if csv_file is not None:
        argv += ["--log-file", str(csv_file)]
    return argv + [python, "benchmarks/roofline.py", "--run", case, "--device", device]


# --- the profiled run ---------------------------------------------------------------------------------------------
def build(case: str, device: str, cells: int | None = None):
    """The case's Simulation, without the CUDA graph (``cells``: a smaller Taylor-Green lattice, for a try)."""
    if str(ROOT) not in sys.path:
        sys.path.insert(1, str(ROOT))  # this checkout's warp_rsph, installed or not
    from warp_rsph.scene import load_scene
    from warp_rsph.simulation import Simulation

    if case in ("tg3d-256", "tg3d-256-tiles"):
        from warp_rsph.bench import taylor_green_scene

        scene = taylor_green_scene(dim=3, cells=cells or 256, neighbours="lattice", precision="float32",
                                   integrator="rk2", remesh_sums="scatter",
                                   neighbour_tiles=case == "tg3d-256-tiles")  # fmt: skip
        return Simulation(scene, device=device, graph=False)
    if cells is not None:
        raise RooflineError("--cells is for tg3d-256 and tg3d-256-tiles only")
    return Simulation(load_scene("cylinder"), device=device, graph=False)


def _profiler(device, start: bool) -> None:
    """``cuProfilerStart`` / ``cuProfilerStop`` on the device's context (nothing on the CPU)."""
    import warp as wp

    if not device.is_cuda:
        return
    fn = getattr(wp, "cuda_profiler_start" if start else "cuda_profiler_stop", None)
    if fn is not None:
        fn(device)
        return
    import ctypes  # a Warp without the profiler calls: the driver's, with the device's context current

    cuda = ctypes.CDLL("libcuda.so.1")
    popped = ctypes.c_void_p()
    if cuda.cuCtxPushCurrent_v2(ctypes.c_void_p(device.context)) != 0:
        raise RuntimeError("cuCtxPushCurrent failed")
    try:
        rc = cuda.cuProfilerStart() if start else cuda.cuProfilerStop()
    finally:
        cuda.cuCtxPopCurrent_v2(ctypes.byref(popped))
    if rc != 0:
        raise RuntimeError(f"cuProfiler{'Start' if start else 'Stop'} failed (CUresult {rc})")


def run(case: str, device: str, *, warmup: int | None = None, steps: int | None = None,
        cells: int | None = None) -> dict:  # fmt: skip
    """Build the case, step its warm-up, then its profiled steps between profiler start and stop."""
    import warp as wp

    c = CASES[case]
    warmup = c.warmup if warmup is None else warmup
    steps = c.steps if steps is None else steps
    if warmup < 1 or steps < 1:
        raise RooflineError("--warmup and --steps must be at least 1 (the first step compiles the kernels)")
    sim = build(case, device, cells)
    sim.step(warmup)
    wp.synchronize_device(sim.device)
    counts = getattr(sim.solver, "launch_counts", None)
    before = dict(counts) if counts is not None else {}
    print(f"roofline --run {case}: {int(sim.state.count):,} particles, {sim.precision}, on {sim.device.alias} "
          f"({sim.device.name}); warm-up steps: {warmup}, profiled steps: {steps}", flush=True)  # fmt: skip
    _profiler(sim.device, True)
    sim.step(steps)
    wp.synchronize_device(sim.device)
    _profiler(sim.device, False)
    launched = {k: v - before.get(k, 0) for k, v in (counts or {}).items() if v - before.get(k, 0)}
    print(f"roofline --run {case}: {sum(launched.values())} solver launches in the profiled steps: "
          + ", ".join(f"{k} x{v}" for k, v in sorted(launched.items())), flush=True)  # fmt: skip
    return launched


# --- reading ncu's raw CSV ----------------------------------------------------------------------------------------
_PREFIX = {"": 1.0, "K": 1e3, "M": 1e6, "G": 1e9, "T": 1e12, "P": 1e15, "m": 1e-3, "u": 1e-6, "n": 1e-9}
_SECOND_ABBREVIATIONS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
_BASE_UNITS = ("second", "byte", "cycle", "instruction", "inst", "hz", "warp", "thread", "sector", "request",
               "wavefront")


def unit_scale(unit: str) -> float:
    """The factor to base units of ncu's ``unit``: ``byte`` 1, ``Mbyte`` 1e6, ``nsecond`` and ``ns`` 1e-9,
    ``cycle/nsecond`` 1e9, ``Ghz`` 1e9, ``%`` and empty 1. An unknown unit raises ValueError."""

    def one(part: str) -> float:
        p = part.strip()
        if p in ("", "%"):
            return 1.0
        if p in _SECOND_ABBREVIATIONS:  # ncu 2025.3 writes gpu__time_duration in "ns" even with base units
            return _SECOND_ABBREVIATIONS[p]
        for base in _BASE_UNITS:
            if p.lower().endswith(base) and p[: len(p) - len(base)] in _PREFIX:
                return _PREFIX[p[: len(p) - len(base)]]
        raise ValueError(f"unknown unit {unit!r}")

    num, _, den = unit.partition("/")
    return one(num) / (one(den) if den else 1.0)


_THOUSANDS = re.compile(r"-?\d{1,3}(,\d{3})+(\.\d*)?")


def number(text: str) -> float | None:
    """A metric value: ``"1,234.5"`` (thousands separators) is 1234.5; ``""`` and ``"n/a"`` are None."""
    s = text.strip()
    if _THOUSANDS.fullmatch(s):
        s = s.replace(",", "")
    try:
        return float(s)
    except ValueError:
        return None


def read_launches(path: str | Path) -> list[dict]:
    """The launches of ncu's ``--page raw --csv`` output in ``path``: one dict per row, ``"id"``, ``"kernel"`` (ncu's
    kernel name) and every metric column in base units (seconds, bytes, per second; None where ncu printed no
    number). A file without the header or without one of :data:`REQUIRED` raises RooflineError naming what is
    missing; one without the units line after the header is read in :data:`BASE_UNITS`."""
    path = Path(path)
    rows = list(csv.reader(path.read_text(errors="replace").splitlines()))
    start = next((i for i, r in enumerate(rows) if r and r[0].strip() == "ID" and "Kernel Name" in r), None)
    if start is None:
        raise RooflineError(f"{path}: no header line of ncu's raw CSV (\"ID\",...,\"Kernel Name\",...); profile with "
                            "the command of --profile (ncu --csv --page raw)")  # fmt: skip
    header = [h.strip() for h in rows[start]]
    missing = [m for m in REQUIRED if m not in header]
    if missing:
        raise RooflineError(f"{path}: no column {', '.join(missing)} in ncu's CSV (profile with the metrics of "
                            "python benchmarks/roofline.py --profile CASE)")  # fmt: skip
    id_col, kernel_col = header.index("ID"), header.index("Kernel Name")
    units = rows[start + 1] if start + 1 < len(rows) else []
    first = start + 2
    if len(units) != len(header) or units[id_col].strip():  # no units line: those of --print-units base
        units, first = [BASE_UNITS.get(h, "") for h in header], start + 1
    metrics = [(i, h) for i, h in enumerate(header) if "__" in h]  # ncu's metric names: unit__counter...
    scales = {}
    for i, h in metrics:
        try:
            scales[h] = unit_scale(units[i])
        except ValueError as e:
            if h in METRICS:  # a column the table reads
                raise RooflineError(f"{path}: column {h}: {e} (profile with --print-units base)") from None
    launches = []
    for r in rows[first:]:
        if len(r) != len(header) or r[0].startswith("==") or r[id_col].strip() in ("", "ID"):
            continue  # ncu's own lines (==PROF==, ==WARNING==), blank lines, a header or units line again
        launch = {"id": r[id_col].strip(), "kernel": r[kernel_col].strip()}
        for i, h in metrics:
            v = number(r[i])
            launch[h] = None if v is None or h not in scales else v * scales[h]
        for m in REQUIRED:
            if launch[m] is None:
                raise RooflineError(f"{path}: launch {launch['id']} ({launch['kernel']}): no value of {m} "
                                    f"({r[header.index(m)]!r})")  # fmt: skip
        launches.append(launch)
    if not launches:
        raise RooflineError(f"{path}: no profiled launch after the header (did the kernel filter match?)")
    return launches


def kernel_key(name: str) -> str:
    """Warp's kernel key of an ncu kernel name: without the ``_cuda_kernel_forward`` suffix, the 8-hex-digit hash
    and any parameter list (``sph_kernels__locals__eval_momentum_rhs_218561a2_cuda_kernel_forward`` is
    ``sph_kernels__locals__eval_momentum_rhs``)."""
    base = name.split("(")[0].strip()
    base = re.sub(r"_cuda_kernel_(forward|backward)$", "", base)
    return re.sub(r"_[0-9a-f]{8}$", "", base)


def kernel_label(name: str) -> str:
    """The kernel's own name: its key without the module prefix (``eval_momentum_rhs``)."""
    return kernel_key(name).rsplit("__", 1)[-1]


# --- the table ----------------------------------------------------------------------------------------------------
def bound(bandwidth_fraction: float, fp32_fraction: float, sm_sol_pct: float | None = None) -> str:
    """When both fractions are under :data:`LATENCY_BELOW`: ``SM issue`` if ncu's SM throughput (the busiest SM
    pipeline's share of its peak) is at least :data:`SM_ISSUE_FROM` percent (the kernel is busy, but with
    instructions other than FP32 arithmetic: integer index math, loads through the caches, conversions), else
    ``latency``. Otherwise ``memory`` when the bandwidth fraction is the larger (or equal), ``compute`` when the
    FP32 one is."""
    if max(bandwidth_fraction, fp32_fraction) < LATENCY_BELOW:
        return "SM issue" if sm_sol_pct is not None and sm_sol_pct >= SM_ISSUE_FROM else "latency"
    return "memory" if bandwidth_fraction >= fp32_fraction else "compute"


def _peak(launch: dict, metrics: tuple[str, str], factor: float, option: float | None, option_name: str,
          path) -> tuple[float, str]:  # fmt: skip
    a, b = (launch.get(m) for m in metrics)
    if a is not None and b is not None and a > 0 and b > 0:
        return factor * a * b, "ncu metrics"
    if option is not None:
        return option, option_name
    raise RooflineError(f"{path}: no peak: the CSV has no value of {' and '.join(metrics)} for launch "
                        f"{launch['id']}; give {option_name}")  # fmt: skip


def kernel_rows(launches: list[dict], *, peak_bandwidth: float | None = None, peak_fp32: float | None = None,
                path="CSV") -> list[dict]:  # fmt: skip
    """One row per kernel (by :func:`kernel_key`), the most time first. ``peak_bandwidth`` [byte/s] and
    ``peak_fp32`` [flop/s]: the peaks where the CSV has no peak metrics."""
    groups: dict[str, list[dict]] = defaultdict(list)
    for launch in launches:
        groups[kernel_key(launch["kernel"])].append(launch)
    labels = {k: k.rsplit("__", 1)[-1] for k in groups}
    clash = {v for v in labels.values() if list(labels.values()).count(v) > 1}
    total_time = sum(la[TIME] for la in launches)
    rows = []
    for key, group in groups.items():
        t = sum(la[TIME] for la in group)
        nbytes = sum(la[DRAM_READ] + la[DRAM_WRITE] for la in group)
        flops = sum(la[FADD] + la[FMUL] + 2.0 * la[FFMA] for la in group)
        bw = [_peak(la, PEAK_BANDWIDTH_METRICS, 1.0, peak_bandwidth, "--peak-bandwidth", path) for la in group]
        fp = [_peak(la, PEAK_FP32_METRICS, 2.0, peak_fp32, "--peak-fp32", path) for la in group]
        peak_bw, peak_fp = statistics.median(p for p, _ in bw), statistics.median(p for p, _ in fp)
        gbs, flops_s = nbytes / t, flops / t
        sol = {m: [la[m] for la in group if la.get(m) is not None] for m in (DRAM_SOL, SM_SOL)}
        rows.append({
            "kernel": labels[key] if labels[key] not in clash else key,
            "launches": len(group),
            "median_s": statistics.median(la[TIME] for la in group),
            "share": t / total_time if total_time > 0 else math.nan,
            "bytes_per_launch": nbytes / len(group),
            "bytes_per_s": gbs,
            "bandwidth_fraction": gbs / peak_bw,
            "flops_per_s": flops_s,
            "fp32_fraction": flops_s / peak_fp,
            "intensity": flops / nbytes if nbytes > 0 else math.inf,
            "bound": bound(gbs / peak_bw, flops_s / peak_fp,
                           statistics.median(sol[SM_SOL]) if sol[SM_SOL] else None),
            "peak_bandwidth": peak_bw, "peak_bandwidth_from": bw[0][1],
            "peak_fp32": peak_fp, "peak_fp32_from": fp[0][1],
            "dram_sol_pct": statistics.median(sol[DRAM_SOL]) if sol[DRAM_SOL] else None,
            "sm_sol_pct": statistics.median(sol[SM_SOL]) if sol[SM_SOL] else None,
        })  # fmt: skip
    return sorted(rows, key=lambda r: -r["share"])


def format_table(rows: list[dict]) -> str:
    def pct(v):
        return "-" if v is None else f"{v:.1f}%"

    bw = sorted({r["peak_bandwidth"] for r in rows})
    fp = sorted({r["peak_fp32"] for r in rows})

    def span(values, scale, unit, source):
        lo, hi = values[0] / scale, values[-1] / scale
        return (f"{lo:.1f}" if hi - lo < 0.05 else f"{lo:.1f}-{hi:.1f}") + f" {unit} ({source})"

    lines = [f"peaks: DRAM {span(bw, 1e9, 'GB/s', rows[0]['peak_bandwidth_from'])}, FP32 "
             f"{span(fp, 1e12, 'TFLOP/s', rows[0]['peak_fp32_from'])}; bound: latency when both "
             f"fractions are under {100 * LATENCY_BELOW:.0f}% (SM issue where ncu's SM throughput is at least "
             f"{SM_ISSUE_FROM:.0f}%), else the larger fraction's roof",
             "",
             "| kernel | launches | median time us | share of time | DRAM GB per launch | GB/s | % of peak BW "
             "| GFLOP/s | % of FP32 peak | flop/byte | bound | ncu DRAM SOL | ncu SM SOL |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|"]  # fmt: skip
    for r in rows:
        lines.append(f"| {r['kernel']} | {r['launches']} | {1e6 * r['median_s']:.1f} | {100 * r['share']:.1f}% "
                     f"| {r['bytes_per_launch'] / 1e9:.3f} | {r['bytes_per_s'] / 1e9:.1f} "
                     f"| {100 * r['bandwidth_fraction']:.1f}% | {r['flops_per_s'] / 1e9:.1f} "
                     f"| {100 * r['fp32_fraction']:.1f}% | {r['intensity']:.2f} | {r['bound']} "
                     f"| {pct(r['dram_sol_pct'])} | {pct(r['sm_sol_pct'])} |")  # fmt: skip
    return "\n".join(lines)


def parse(path, *, peak_bandwidth_gbs: float | None = None, peak_fp32_tflops: float | None = None) -> str:
    """The markdown table of ncu's raw CSV ``path`` (peaks in GB/s and TFLOP/s where the CSV has none)."""
    rows = kernel_rows(read_launches(path), path=path,
                       peak_bandwidth=None if peak_bandwidth_gbs is None else 1e9 * peak_bandwidth_gbs,
                       peak_fp32=None if peak_fp32_tflops is None else 1e12 * peak_fp32_tflops)  # fmt: skip
    return format_table(rows)


# --- both cases at once (the campaign's roofline-ncu) -------------------------------------------------------------
def find_ncu() -> str | None:
    """ncu on PATH, else the newest of /usr/local/cuda*/bin/ncu and /opt/nvidia/nsight-compute/*/ncu."""
    found = sorted([*Path("/usr/local").glob("cuda*/bin/ncu"), *Path("/opt/nvidia").glob("nsight-compute/*/ncu")])
    return shutil.which("ncu") or (str(found[-1]) if found else None)


def _first_line(argv: list[str]) -> str:
    try:
        out = subprocess.run(argv, capture_output=True, text=True, timeout=60)
        return (out.stdout.strip().splitlines() or ["?"])[-1] if out.returncode == 0 else "?"
    except (OSError, subprocess.SubprocessError):
        return "?"


def campaign(out: Path, device: str, cases: list[str], *, peak_bandwidth_gbs=None, peak_fp32_tflops=None) -> int:
    """Profile every case under ncu (``out/<case>.csv``, the run's output in ``out/<case>.log``), then write the
    tables to ``out/roofline.md`` and stdout. 0 when every case gave a table."""
    ncu = find_ncu()
    if ncu is None:
        print("roofline: no ncu (Nsight Compute CLI) on PATH, in /usr/local/cuda*/bin or /opt/nvidia/nsight-compute/*",
              file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    card = _first_line(["nvidia-smi", "--query-gpu=name", "--format=csv,noheader"])
    version = _first_line([ncu, "--version"])
    when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    report = [f"# Roofline of the step's kernels, {card}, {when}", "", f"ncu: {version}", ""]
    failed = []
    for case in cases:
        csv_file = out / f"{case}.csv"
        csv_file.unlink(missing_ok=True)
        argv = profile_argv(case, csv_file=str(csv_file), device=device, python=sys.executable, ncu=ncu)
        print(f"== {case}: {shlex.join(argv)}", flush=True)
        with open(out / f"{case}.log", "w") as log:
            rc = subprocess.run(argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT).returncode
        log_text = (out / f"{case}.log").read_text(errors="replace")
        shown = shlex.join(profile_argv(case, csv_file=f"{case}.csv", device=device))
        report += [f"## {case}: {CASES[case].what}", "", "```", shown, "```", ""]
        try:
            if rc != 0:
                raise RooflineError(f"ncu exited with status {rc}; see {case}.log and {case}.csv")
            table = parse(csv_file, peak_bandwidth_gbs=peak_bandwidth_gbs, peak_fp32_tflops=peak_fp32_tflops)
        except (RooflineError, OSError) as e:
            failed.append(case)
            text = log_text + (csv_file.read_text(errors="replace") if csv_file.exists() else "")
            errors = [ln.strip() for ln in text.splitlines() if ln.startswith("==ERROR==")][:5]
            table = "\n".join([f"no table: {e}", *errors])  # ncu's errors (ERR_NVGPUCTRPERM: no counter access)
        report += [table, ""]
        print(table + "\n", flush=True)
    (out / "roofline.md").write_text("\n".join(report))
    if failed:
        print(f"roofline: no table for {' '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--profile", metavar="CASE", choices=list(CASES),
                      help=f"print the ncu command line that profiles CASE ({', '.join(CASES)})")
    mode.add_argument("--run", metavar="CASE", choices=list(CASES),
                      help="build CASE, step its warm-up, then its profiled steps (what the ncu command runs)")
    mode.add_argument("--parse", metavar="FILE.csv", help="print the table of ncu's raw CSV (--page raw --csv)")
    mode.add_argument("--campaign", action="store_true",
                      help="profile every case under ncu, then write the tables to --out DIR/roofline.md")
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--csv", default=None, metavar="FILE",
                   help="--profile: ncu writes its CSV there (--log-file; default roofline-CASE.csv)")
    p.add_argument("--out", default=None, help="--campaign: the output folder")
    p.add_argument("--case", nargs="+", default=list(CASES), choices=list(CASES), help="--campaign: the cases")
    p.add_argument("--warmup", type=int, default=None, help="--run: steps before the profiled ones (default 2)")
    p.add_argument("--steps", type=int, default=None, help="--run: profiled steps (default 2)")
    p.add_argument("--cells", type=int, default=None,
                   help="--run tg3d-256 (or tg3d-256-tiles): another lattice (a try on the CPU: --device cpu "
                        "--cells 16)")
    p.add_argument("--peak-bandwidth", type=float, default=None, metavar="GBS",
                   help="the card's DRAM bandwidth [GB/s] where the CSV has no peak metrics; NVIDIA's datasheets: "
                        "H100 SXM 3350, H200 4800")
    p.add_argument("--peak-fp32", type=float, default=None, metavar="TFLOPS",
                   help="the card's FP32 peak [TFLOP/s] where the CSV has no peak metrics; NVIDIA's datasheets: "
                        "H100 SXM 67, H200 67")
    args = p.parse_args(argv)
    try:
        if args.profile:
            print(shlex.join(profile_argv(args.profile, csv_file=args.csv or f"roofline-{args.profile}.csv",
                                          device=args.device)))  # fmt: skip
            return 0
        if args.run:
            run(args.run, args.device, warmup=args.warmup, steps=args.steps, cells=args.cells)
            return 0
        if args.parse:
            print(parse(args.parse, peak_bandwidth_gbs=args.peak_bandwidth, peak_fp32_tflops=args.peak_fp32))
            return 0
        if args.out is None:
            p.error("--campaign needs --out DIR")
        return campaign(Path(args.out), args.device, args.case, peak_bandwidth_gbs=args.peak_bandwidth,
                        peak_fp32_tflops=args.peak_fp32)  # fmt: skip
    except (RooflineError, OSError) as e:
        print(f"roofline: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
