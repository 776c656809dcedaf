"""Drag spikes of a moving body: the Galilean pair of warp_rsph.analytic_flows (a cylinder at Re 20, Mach 0.2, moving
at U through fluid at rest, against the same cylinder fixed in a stream of -U; drag at every step, CPU, float64) with
the configuration of numerics.second_order_coupling (the ghost coupling, Lambda_{4,2}, the carried ghosts, the cubic
surface fit; RK2 with the time step falling as h^2, as in its analytic targets), by its surface force (what moves a
free body) and by its control-volume force taken at every step (what the option reports, at its records), against
the direct forcing at the same time step and at its own. The spike of a drag history is its largest
|D_k - (D_k-1 + D_k+1) / 2| over a window: for the moving body, the particles it uncovers; the fixed body's is the
floor. Prints a Markdown table and writes JSON lines (docs/method.md, "Moving bodies: drag spikes and momentum").

    python benchmarks/galilean_spikes.py --cells 32 48 64 --out spikes.jsonl     # about 4 CPU min
"""

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from warp_rsph import analytic_flows as af  # noqa: E402

WINDOWS = ((0.25, 0.5), (0.5, 1.0))


def variants(cells: int) -> list[tuple[str, str, dict]]:
    """(label, coupling, run_galilean keywords): the time step of the configuration's targets falls as h^2
    (time.cfl_acoustic = 0.25 x 32 / cells), the scene's own as h."""
    step = {"time.cfl_acoustic": 0.25 * 32 / cells}
    second = {"remesh": "lambda42-eq17", "ghost_remesh": True,
              "scene_set": {"numerics.ghost_stress_fit": "cubic", **step}}
    control = {**second, "scene_set": {**second["scene_set"], "numerics.ghost_force": "control-volume"}}
    return [
        ("second-order coupling, its surface force (the cubic fit: what moves a free body)", "ghost", second),
        ("second-order coupling, its control-volume force (what it reports), every step", "ghost", control),
        ("second-order coupling, its control-volume force over 10 steps (as between records)", "ghost",
         {**control, "every": 10}),
        ("direct forcing, the same time step", "direct-forcing", {"scene_set": step}),
        ("direct forcing, its own time step", "direct-forcing", {}),
    ]  # fmt: skip


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cells", type=int, nargs="+", default=[32, 48, 64], help="lattice per side (d = cells / 4 h)")
    p.add_argument("--out", default=None, help="JSON lines, one per run")
    args = p.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    out = open(args.out, "w") if args.out else None
    print("| coupling | d / h | steps | moving spike, t = 0.25-0.5 / 0.5-1 | fixed spike | (moving - fixed) / fixed, "
          "mean drags, t = 0.25-0.5 / 0.5-1 | CPU s |")
    print("|---|---|---|---|---|---|---|")
    for cells in args.cells:
        for label, coupling, kw in variants(cells):
            t0 = time.process_time()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the coarsest lattice's StabilityWarning: measured here
                r = af.run_galilean(cells, coupling, windows=WINDOWS, **kw)
            r.pop("history")
            r.update(label=label, d_over_h=cells * af.GALILEAN_D, cpu_s=time.process_time() - t0)
            print(f"| {label} | {r['d_over_h']:g} | {r['steps']} | {r['moving_spike']:.5f} / "
                  f"{r['moving_spike_1']:.5f} | {r['fixed_spike']:.5f} / {r['fixed_spike_1']:.5f} | "
                  f"{r['change']:+.2%} / {r['change_1']:+.2%} | {r['cpu_s']:.0f} |", flush=True)
            if out:
                out.write(json.dumps(r) + "\n")
                out.flush()


if __name__ == "__main__":
    main()
