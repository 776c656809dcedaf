"""Vorticity and density near a 2D body at chosen steps of a run's fields.h5, and the near-wake numbers.

Used for the Re = 1000 cylinder's blow-up (docs/stability.md):

    warp-rsph run cylinder --device cpu --out /tmp/re1000 --t-end 6.2 --set fluid.reynolds=1000 \\
        --set output.fields_every=200 --set output.diagnostics_every=20
    python benchmarks/plot_near_wake.py /tmp/re1000/fields.h5 --steps 4000 5200 5600 5800 \\
        --center 8.0 7.5 --out docs/images/re1000-near-wake.png
"""

import argparse

import h5py
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("fields")
    p.add_argument("--steps", type=int, nargs="+", required=True)
    p.add_argument("--center", type=float, nargs=2, default=(8.0, 7.5))
    p.add_argument("--diameter", type=float, default=1.0)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    f = h5py.File(args.fields, "r")["fields"]
    x = f[sorted(f.keys())[0]]["position"][:, :2]
    cx, cy = args.center
    d = args.diameter
    box = (x[:, 0] > cx - 1.5 * d) & (x[:, 0] < cx + 2.5 * d) & (np.abs(x[:, 1] - cy) < 1.5 * d)
    wake = (x[:, 0] > cx + 0.5 * d) & (x[:, 0] < cx + 4.0 * d) & (np.abs(x[:, 1] - cy) < 0.6 * d)
    print("| step | max speed | at | min u_x in the near wake | max \\|rho/rho0 - 1\\| | max \\|vorticity\\| |")
    print("|---|---|---|---|---|---|")
    fig, ax = plt.subplots(2, len(args.steps), figsize=(4 * len(args.steps), 6.5), squeeze=False)
    for k, step in enumerate(args.steps):
        g = f[f"step_{step:08d}"]
        u, rho, w = g["velocity"][:, :2], g["density"][:], g["vorticity"][:]
        speed = np.linalg.norm(u, axis=1)
        i = int(np.argmax(speed))
        print(f"| {step} | {speed[i]:.3f} | ({x[i, 0]:.2f}, {x[i, 1]:.2f}) | {u[wake, 0].min():.3f} | "
              f"{np.abs(rho - 1.0).max():.4f} | {np.abs(w).max():.1f} |")
        for row, (field, lim, name) in enumerate(((w, 30.0, "vorticity"), (rho - 1.0, 0.05, "rho/rho0 - 1"))):
            a = ax[row, k]
            a.scatter(x[box, 0], x[box, 1], c=field[box], s=5, cmap="RdBu_r", vmin=-lim, vmax=lim)
            a.add_patch(plt.Circle((cx, cy), d / 2, fill=False, color="k", lw=0.8))
            a.set_aspect("equal")
            a.set_title(f"{name}, step {step}", fontsize=9)
    fig.tight_layout()
    if args.out:
        fig.savefig(args.out, dpi=80)


if __name__ == "__main__":
    main()
