"""The spectrum of a body's force coefficients from a flow_past_body.py summary (one JSON line with its history):
the largest peaks of the lift and the drag, as St = f d / U, over one or more averaging windows, as a table.

For a wake with more than one frequency (the sphere at Re = 300 here: docs/validation.md) the dominant peak that
the summary's ``strouhal`` reports is not necessarily the shedding frequency; this shows all of them.

    python benchmarks/lift_spectrum.py docs/data/sphere-re300-h12-h100-2026-12-14.jsonl --from 20 40 55
    python benchmarks/lift_spectrum.py docs/data/sphere-re300-h16-h200-2026-12-25.jsonl --from 20 40 --every 5

``--every W`` adds each signal's mean and range (largest - smallest) over consecutive windows of W time units: whether
an oscillation grows, holds or dies out.
"""

import argparse
import json

import numpy as np

from warp_rsph.diagnostics import spectral_peaks


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("summary", help="a JSON-lines file written by examples/flow_past_body.py --json")
    p.add_argument("--line", type=int, default=-1, help="which line of the file (default: the last)")
    p.add_argument("--from", dest="starts", type=float, nargs="+", default=None,
                   help="window starts, each to the end of the run (default: the second half of the run)")  # fmt: skip
    p.add_argument("--count", type=int, default=5)
    p.add_argument("--diameter", type=float, default=1.0)
    p.add_argument("--velocity", type=float, default=1.0)
    p.add_argument("--every", type=float, default=None, help="also each signal's mean and range over consecutive "
                   "windows of this many time units")
    args = p.parse_args()
    if args.every is not None and args.every <= 0.0:
        p.error("--every must be positive")
    with open(args.summary) as f:
        run = json.loads(f.readlines()[args.line])
    h = run["history"]
    t = np.asarray(h["time"])
    signals = {"C_D": np.asarray(h["cd"]), "C_y": np.asarray(h["cl"])}
    if "cl_z" in h:
        signals["C_z"] = np.asarray(h["cl_z"])
    starts = args.starts or [0.5 * t[-1]]
    print(f"{run['scene']} Re = {run['reynolds']:g}, h/d = {run['h_over_d']:.4f}, t up to {t[-1]:.2f}, {run['device']}")
    print("| window | signal | mean | std | peaks: St (amplitude relative to the largest) |")
    print("|---|---|---|---|---|")
    for a in starts:
        sel = t >= a
        for name, y in signals.items():
            peaks = spectral_peaks(t[sel], y[sel], args.diameter, args.velocity, count=args.count)
            text = ", ".join(f"{st:.4f} ({rel:.2f})" for st, rel in peaks)
            print(f"| {a:g}-{t[-1]:.1f} | {name} | {y[sel].mean():.4f} | {y[sel].std():.4f} | {text} |")
    if args.every is not None:
        print_windows(t, signals, args.every)


def window_stats(t: np.ndarray, signals: dict, width: float) -> list[tuple[float, dict]]:
    """Mean and range (largest - smallest) of each signal over consecutive windows [t0, t0 + width) from the run's
    start, as (t0, {name: (mean, range)}); a window with fewer than two records is left out."""
    rows, t0 = [], float(t[0])
    while t0 + width <= t[-1] + 1e-9:
        sel = (t >= t0) & (t < t0 + width)
        if sel.sum() >= 2:
            rows.append((t0, {n: (float(y[sel].mean()), float(np.ptp(y[sel]))) for n, y in signals.items()}))
        t0 += width
    return rows


def print_windows(t: np.ndarray, signals: dict, width: float) -> None:
    names = list(signals)
    print()
    print("| window | " + " | ".join(f"{n} mean | {n} range" for n in names) + " |")
    print("|---|" + "---|---|" * len(names))
    for t0, stats in window_stats(t, signals, width):
        cells = " | ".join(f"{stats[n][0]:.4f} | {stats[n][1]:.4f}" for n in names)
        print(f"| {t0:g}-{t0 + width:g} | {cells} |")


if __name__ == "__main__":
    main()
