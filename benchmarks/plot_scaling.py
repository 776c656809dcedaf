"""Time per step against particle count (the paper's Fig. 8): CPU measured here, GPU rows read from a log.

    python benchmarks/plot_scaling.py --gpu-log docs/data/gpu-tests-devices-bench-h100-2026-12-13.log \
        --out docs/images/scaling.png

Runs `warp-rsph bench` rows on the CPU (lattice path), reads the GPU rows of an earlier bench log, fits the
exponent of time against particle count per device and dimension (1 = linear) and plots both.
"""

import argparse
import re

import numpy as np
import warp as wp

from warp_rsph.bench import time_step


def read_log(path):
    rows = []
    pat = re.compile(
        r"^\|\s*cuda:\d+ \((.+?)\)\s*\|\s*(\d)\s*\|\s*[\dx]+\s*\|\s*([\d,]+)\s*\|\s*lattice\s*\|"
        r".*?\|\s*([\d.]+)\s*\|\s*[\d.e+]+\s*\|$"
    )
    for line in open(path):
        m = pat.match(line.strip())
        if m:
            rows.append((m.group(1), int(m.group(2)), int(m.group(3).replace(",", "")), float(m.group(4))))
    return rows


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--gpu-log", default=None)
    p.add_argument("--out", default="docs/images/scaling.png")
    args = p.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    series = {}
    for dim, sizes in ((2, [32, 64, 128, 256]), (3, [8, 16, 24, 32])):
        for n in sizes:
            r = time_step(dim=dim, cells=n, device="cpu", repeats=3, steps=3)
            series.setdefault((f"CPU ({r['precision']})", dim), []).append((r["particles"], r["ms_per_step"]))
    if args.gpu_log:
        for name, dim, count, ms in read_log(args.gpu_log):
            series.setdefault((f"{name} (float32)", dim), []).append((count, ms))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    print("| device | dim | particles | ms/step | fitted exponent |")
    print("|---|---|---|---|---|")
    for (name, dim), pts in sorted(series.items()):
        pts = sorted(pts)
        x, y = np.array([q[0] for q in pts], float), np.array([q[1] for q in pts], float)
        slope = np.polyfit(np.log(x), np.log(y), 1)[0] if len(x) > 1 else float("nan")
        ax.loglog(x, y, "o-" if dim == 3 else "s--", label=f"{name}, {dim}D (exponent {slope:.2f})")
        for c, t in pts:
            print(f"| {name} | {dim} | {int(c):,} | {t:.3f} | {slope:.2f} |")
    ax.set_xlabel("particles")
    ax.set_ylabel("wall time per RK2 step with remeshing [ms]")
    ax.set_title("warp-rsph: cost per step against particle count")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
