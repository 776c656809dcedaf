"""The body couplings on the analytic body flows (warp_rsph/analytic_flows.py): velocity error, torque and wall
shear, their orders over three resolutions, the Galilean pair's drag difference, and the CPU seconds per step.

    python benchmarks/body_coupling.py [--coupling ghost direct-forcing] [--cases couette channel galilean]

Prints one JSON line per run and the orders; the table of docs/method.md ("Body coupling") comes from it.
"""

import argparse
import json
import time

import warp as wp

from warp_rsph import analytic_flows as af

RESOLUTIONS = {"couette": (32, 48, 64), "channel": (32, 48, 64), "galilean": (32, 48)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--coupling", nargs="+", default=["ghost", "direct-forcing"])
    ap.add_argument("--cases", nargs="+", default=list(RESOLUTIONS))
    ap.add_argument("--extension", default=None, help="numerics.ghost_extension (ghost coupling)")
    args = ap.parse_args()
    wp.config.quiet = True
    for coupling in args.coupling:
        kw = {"ghost_extension": args.extension} if (args.extension and coupling == "ghost") else {}
        for case in args.cases:
            rows = []
            for n in RESOLUTIONS[case]:
                t0 = time.process_time()
                row = getattr(af, "run_" + case)(n, coupling, **kw)
                row.update(case=case, coupling=coupling, cpu_s=round(time.process_time() - t0, 2), **kw)
                rows.append(row)
                print(json.dumps(row), flush=True)
            if case == "galilean":
                continue
            hs = [r["h"] for r in rows]
            orders = {"velocity": af.observed_order(hs, [r["error"] for r in rows])}
            if case == "couette":
                ex = rows[0]["torque_exact"]
                orders["torque_inner"] = af.observed_order(hs, [abs(-r["torque_inner"] - ex) for r in rows])
                orders["torque_outer"] = af.observed_order(hs, [abs(r["torque_outer"] - ex) for r in rows])
                orders["torque_mismatch"] = [abs(r["torque_inner"] + r["torque_outer"]) / ex for r in rows]
            else:
                ex = rows[0]["wall_shear_exact"]
                orders["wall_shear"] = af.observed_order(hs, [abs(r["wall_shear"] - ex) for r in rows])
            print(json.dumps({"case": case, "coupling": coupling, "orders": orders}), flush=True)


if __name__ == "__main__":
    main()
