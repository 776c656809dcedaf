"""The drag of a filtered run by the phase of the remeshing filter (steps since the last filter), from diagnostics.h5.

A filter that disturbs the flow at the body shows as a drag that depends on the phase: the plain filter of mass and
momentum at Re = 1000 threw C_D from 0.7 to 2.3 twenty steps after every filter (docs/stability.md). Prints, per
phase, the median C_D over the window, then the window's median, mean and largest speed.

    python benchmarks/filter_drag_phase.py RUN/diagnostics.h5 [MORE.h5 ...] --every 100 --from 22.4 --to 25
"""

import argparse

import h5py
import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("files", nargs="+")
    p.add_argument("--every", type=int, default=100, help="steps between filters (effects.filter_every)")
    p.add_argument("--from", dest="t_from", type=float, default=0.0, help="window start (time)")
    p.add_argument("--to", dest="t_to", type=float, default=np.inf, help="window end (time)")
    p.add_argument("--body", type=int, default=0)
    a = p.parse_args()
    for path in a.files:
        with h5py.File(path, "r") as f:
            g = f["diagnostics"]
            t, step = g["time"][:], g["step"][:]
            cd, speed = g["drag_coefficient"][:, a.body], g["max_speed"][:]
        w = (t >= a.t_from) & (t <= a.t_to)
        if not w.any():
            print(f"{path}: no record in t = {a.t_from}-{a.t_to}")
            continue
        phase = step % a.every
        print(f"{path}: t = {t[w][0]:.3f}-{t[w][-1]:.3f}, {w.sum()} records")
        print("| steps since filter | records | median C_D |\n|---:|---:|---:|")
        for ph in np.unique(phase[w]):
            sel = w & (phase == ph)
            print(f"| {ph} | {sel.sum()} | {np.median(cd[sel]):.3f} |")
        print(f"window: C_D median {np.median(cd[w]):.3f}, mean {cd[w].mean():.3f}, range {cd[w].min():.3f}-"
              f"{cd[w].max():.3f}; max speed {speed[w].max():.3f} (first {speed[w][0]:.3f}, last {speed[w][-1]:.3f})")


if __name__ == "__main__":
    main()
