"""Full versions of the hard cases (warp_rsph/hardcases.py) for a GPU: finer, longer, Re = 1000; prints a
Markdown table (case, parameters, steps, particles, wall, result, the checks that failed) and writes JSON lines.

    python benchmarks/stability_gpu.py --device cuda:0 --out hardcases.jsonl
    python benchmarks/stability_gpu.py --device cuda:0 --cases cylinder-re1000 long-periodic

The CPU tests in tests/stability/ run the same functions at small sizes. Each case is independent; a blow-up is a
result (the guard's message is recorded), not a crash. On one H100 (2026-12-14) the cases took 1-38 s each,
the Re = 100 cylinder (168,768 particles, 60,480 RK4 steps) the longest (docs/stability.md).
"""

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from warp_rsph import hardcases as hc  # noqa: E402

# name -> (function, keyword arguments); the paper's cylinder box 30 d x 15 d at h = 0.052 d (19.2 per diameter)
CASES = {
    "cylinder-re100": (hc.impulsive_cylinder, dict(cells_per_diameter=19.2, length=30.0, height=15.0, center=(8.0, 7.5),
                                                   reynolds=100.0, mach=0.05, t_end=60.0, sponge_length=5.0,
                                                   perturbation=0.1, diagnostics_every=100)),
    "cylinder-re1000": (hc.impulsive_cylinder, dict(cells_per_diameter=19.2, length=30.0, height=15.0,
                                                    center=(8.0, 7.5), reynolds=1000.0, mach=0.05, t_end=60.0,
                                                    sponge_length=5.0, perturbation=0.1, diagnostics_every=100)),
    # the symmetry is the method's property: float64 (float32 rounding alone reaches 1.8e-5 C_D by t = 10,
    # docs/stability.md), whatever --precision says
    "cylinder-impulsive-symmetric": (hc.impulsive_cylinder, dict(cells_per_diameter=12, length=16.0, height=8.0,
                                                                 center=(5.0, 4.0), reynolds=100.0, t_end=10.0,
                                                                 precision="float64")),
    "tg-mach0.3": (hc.taylor_green_mach, dict(mach=0.3, cells=256, t_end=2.0)),
    "tg-mach0.5": (hc.taylor_green_mach, dict(mach=0.5, cells=256, t_end=2.0)),
    "pulse-mach0.4": (hc.pressure_pulse, dict(mach=0.4, amplitude=0.2, cells=256, t_end=2.0)),
    "pulse-mach0.4-strong": (hc.pressure_pulse, dict(mach=0.4, amplitude=0.5, cells=256, t_end=2.0)),
    "low-re": (hc.low_reynolds, dict(reynolds=0.01, cells=(32, 64, 128))),
    "translating-body": (hc.translating_body, dict(cells=256, diameter=0.25, body_speed=3.0, t_end=0.3)),
    "long-periodic": (hc.long_periodic, dict(steps=100_000, cells=64, reynolds=100.0, mach=0.2, every=1000)),
    "long-periodic-eq17": (hc.long_periodic, dict(steps=100_000, cells=64, reynolds=1000.0, mach=0.1,
                                                  remesh="m4p-eq17", every=1000)),
    "rotating-body": (hc.rotating_body, dict(cells=256, diameter=0.375, surface_speed=3.0, t_end=0.3)),
    "fast-swimmer": (hc.fast_swimmer, dict(period=0.5, cells=(512, 256), t_end=2.0)),
    "thin-swimmer-3d": (hc.thin_swimmer_3d, dict(cells=(264, 176, 176), t_end=1.6)),
    "disordered": (hc.disordered_start, dict(cells=256, amplitude=0.35, t_end=0.5)),
    "float32-mach0.01": (hc.precision_drift, dict(cells=256, mach=0.01, t_end=0.5)),
    "float32-mach0.05": (hc.precision_drift, dict(cells=256, mach=0.05, t_end=1.0, remesh="m4p")),
}


def row(name: str, r: hc.CaseResult) -> str:
    failed = [c.name for c in r.checks if not c.ok]
    result = "blew up" if r.error else ("pass" if r.ok else "FAIL: " + "; ".join(failed))
    return (f"| {name} | {r.steps} | {r.particles} | {r.wall:.1f} | {r.device} ({r.precision}) | {result} | "
            + "; ".join(f"{c.name} {c.value:.3g} {c.kind} {c.bound:.3g}" for c in r.checks) + " |")  # fmt: skip


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--precision", default=None, help="default: float32 on CUDA (float64 for --precision float64)")
    p.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES))
    p.add_argument("--out", default=None, help="JSON lines of every result")
    args = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    device = wp.get_device(args.device)
    print(f"warp {wp.__version__} on {device} ({device.name})")
    print("| case | steps | particles | wall [s] | device | result | checks |\n|---|---|---|---|---|---|---|")
    out = open(args.out, "a") if args.out else None
    failures = 0
    for name in args.cases:
        fn, kwargs = CASES[name]
        kw = dict(kwargs, device=args.device)
        if fn is not hc.precision_drift and "precision" not in kwargs:
            kw["precision"] = args.precision
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = fn(**kw)
        print(row(name, r), flush=True)
        failures += not r.ok
        if out:
            out.write(json.dumps({"case": name, "params": {k: v for k, v in kwargs.items()}, "ok": r.ok,
                                  "error": r.error, "steps": r.steps, "particles": r.particles, "wall": r.wall,
                                  "total_wall": time.perf_counter() - t0, "device": f"{device} ({device.name})",
                                  "precision": r.precision, "numbers": r.numbers,
                                  "checks": [dict(name=c.name, value=c.value, bound=c.bound, kind=c.kind, ok=c.ok)
                                             for c in r.checks]}, default=float) + "\n")  # fmt: skip
            out.flush()
    if out:
        out.close()
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
