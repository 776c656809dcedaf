"""The 2D ghost coupling on coarse lattices: the cylinder at Re = 100 (warp_rsph.hardcases.impulsive_cylinder:
8 d x 4 d, Mach 0.1, RK4, no perturbation) at d = 6-16 h, its centre at (2.5, 2) d or shifted by (0.31, 0.17) h,
started impulsively or ramped over 2 time units; prints a Markdown table (coupling, d / h, U h / nu, centre, start,
t_end, result, the fluid's and the enclosed particles' largest speeds) and writes JSON lines. The scene's
StabilityWarning thresholds (warp_rsph.scene.GHOST_MAX_CELL_RE, GHOST_REMESH_MAX_CELL_RE) come from this table
(docs/stability.md, "The ghost coupling on coarse lattices").

    python benchmarks/ghost_coarse_lattices.py --out ghost-coarse.jsonl             # every row, about 15 CPU min
    python benchmarks/ghost_coarse_lattices.py --couplings ghost-remesh --cells 9 10 --t-end 6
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

COUPLINGS = {
    "ghost": {"body_coupling": "ghost"},
    "ghost-lambda42": {"body_coupling": "ghost", "remesh": "lambda42-eq17"},
    "ghost-remesh": {"body_coupling": "ghost", "remesh": "lambda42-eq17", "ghost_remesh": True},
    "ghost-remesh-body": {"body_coupling": "ghost", "remesh": "lambda42-eq17", "ghost_remesh": True,
                          "ghost_remesh_displacement": "body"},
}
# (coupling, cells per diameter, centre shifted, ramp time, t_end): the runs of docs/stability.md
ROWS = [("ghost", 6, False, 0.0, 3.0), ("ghost", 6, False, 2.0, 8.0), ("ghost", 6, True, 2.0, 6.0),
        ("ghost", 7, False, 2.0, 6.0), ("ghost", 7, True, 2.0, 6.0), ("ghost", 8, False, 2.0, 15.0),
        ("ghost", 8, True, 2.0, 6.0), ("ghost", 10, False, 2.0, 15.0), ("ghost", 12, False, 0.0, 3.0)]
ROWS += [("ghost-remesh", n, off, 2.0, 15.0 if n in (8, 10, 12, 16) and not (n == 8 and off) else 6.0)
         for n in (7, 8, 9, 10, 11, 12, 13, 14, 16) for off in (False, True)]
ROWS += [("ghost-remesh", 9, False, 0.0, 3.0), ("ghost-remesh", 12, False, 0.0, 3.0)]
ROWS += [("ghost-lambda42", n, off, 2.0, 6.0) for n in (7, 8, 9, 10, 11) for off in (False, True)]
ROWS += [("ghost-remesh-body", n, off, 2.0, 6.0) for n in (7, 8, 9, 10, 11) for off in (False, True)]
ROWS += [("ghost-remesh-body", 9, False, 0.0, 3.0)]


def run_row(coupling: str, per_d: int, off: bool, ramp: float, t_end: float, device: str) -> dict:
    h = 1.0 / per_d
    center = (2.5 + 0.31 * h, 2.0 + 0.17 * h) if off else (2.5, 2.0)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the scene's own StabilityWarning: this table is what it is made from
        r = hc.impulsive_cylinder(cells_per_diameter=per_d, center=center, reynolds=100.0, t_end=t_end,
                                  ramp_time=ramp, numerics=COUPLINGS[coupling], device=device,
                                  precision="float64")  # fmt: skip
    # the case's |C_L| / C_D < 1e-6 is left out: the shifted centre is not symmetric on the lattice, and the Re 100
    # wake breaks its symmetry from round-off within 6-15 time units (C_L / C_D 0.24 at d = 10 h by t = 15);
    # boundedness is what this table records
    blew = r.error is not None
    t_stop = float(r.error.split("(t = ")[1].split(")")[0]) if blew else t_end
    return {"coupling": coupling, "cells_per_diameter": per_d, "cell_reynolds": 100.0 * h, "centre_shifted": off,
            "ramp_time": ramp, "t_end": t_end, "blew_up_at": t_stop if blew else None,
            "max_fluid_speed": r.numbers.get("max_fluid_speed"), "enclosed_speed": r.numbers.get("enclosed_speed"),
            "failed_checks": [str(c) for c in r.checks if not c.ok and not c.name.startswith("max |C_L|")],
            "steps": r.steps, "particles": r.particles,
            "wall_s": round(time.perf_counter() - t0, 1), "device": device}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--couplings", nargs="+", default=list(COUPLINGS), choices=list(COUPLINGS))
    ap.add_argument("--cells", type=int, nargs="+", default=None, help="only these cells per diameter")
    ap.add_argument("--t-end", type=float, default=None, help="every row to this time instead of its own")
    ap.add_argument("--out", default=None, help="JSON lines, one per row, written as they come")
    args = ap.parse_args()
    wp.config.quiet = True
    rows = [r for r in ROWS if r[0] in args.couplings and (args.cells is None or r[1] in args.cells)]
    out = open(args.out, "a") if args.out else None
    print("| coupling | d / h | U h / nu | centre | start | t_end | result | max fluid speed / U | "
          "max enclosed speed / U |")
    print("|---|---|---|---|---|---|---|---|---|")
    for coupling, per_d, off, ramp, t_end in rows:
        row = run_row(coupling, per_d, off, ramp, args.t_end or t_end, args.device)
        result = f"blew up at t = {row['blew_up_at']:.2f}" if row["blew_up_at"] is not None else \
            ("held" if not row["failed_checks"] else "ran; failed: " + "; ".join(row["failed_checks"]))  # fmt: skip
        print(f"| {coupling} | {per_d} | {row['cell_reynolds']:.3g} | {'+(0.31, 0.17) h' if off else '(2.5, 2)'} | "
              f"{'ramped' if ramp else 'impulsive'} | {row['t_end']:g} | {result} | {row['max_fluid_speed']:.2f} | "
              f"{row['enclosed_speed']:.2f} |", flush=True)
        if out:
            out.write(json.dumps(row) + "\n")
            out.flush()


if __name__ == "__main__":
    main()
