"""The drag of the Re 100 cylinder with numerics.ib_interior_depth over a long run, against the enclosed particles'
density (CPU).

The built-in cylinder scene in a 16 d x 8 d box (centre 5 d from the inlet, off the nodes, sponge 3 d), Mach 0.1,
h = d / per_d, the interior forcing beyond ``--depth`` h and the points ``--retraction`` h inside. Every
``--every`` steps a JSON line: t, Cd, Cl, the enclosed particles' smallest and largest density over rho0, the level
set of the densest (over h), their mass, and the mean density perturbation of the enclosed particles deeper than the
ghost band. With ``--deep-density`` the scene sets numerics.ib_deep_density. At the end, the least-squares slope of
Cd over ``--slope-from``-t_end.

    python benchmarks/deep_density.py --per-d 8 --t-end 90                  # the drag drifts, the density grows
    python benchmarks/deep_density.py --per-d 8 --t-end 90 --deep-density   # the same with the deep interior held
"""

import argparse
import json

import numpy as np
import warp as wp

import warp_rsph as wr


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--per-d", type=int, default=8)
    p.add_argument("--t-end", type=float, default=90.0)
    p.add_argument("--depth", type=float, default=1.0)
    p.add_argument("--retraction", type=float, default=0.1)
    p.add_argument("--deep-density", action="store_true")
    p.add_argument("--every", type=int, default=250)
    p.add_argument("--slope-from", type=float, default=30.0)
    p.add_argument("--device", default="cpu")
    args = p.parse_args()
    wp.config.quiet = True
    n = args.per_d
    scene = wr.load_scene("cylinder").replace(**{
        "domain.cells": [16 * n, 8 * n], "domain.length": [16.0, 8.0], "fluid.reynolds": 100.0, "fluid.mach": 0.1,
        "boundaries.sponge_length": 3.0, "bodies.0.center": [5.0 + 0.31 / n, 4.0 + 0.17 / n],
        "time.t_end": args.t_end, "time.dt": None, "output.diagnostics_every": args.every,
        "output.fields_every": None, "output.usd_every": None, "numerics.ib_interior_depth": args.depth,
        "numerics.ib_retraction": args.retraction, "numerics.ib_deep_density": args.deep_density})  # fmt: skip
    sim = wr.Simulation(scene, device=args.device, precision="float64")
    ib = sim.solver.bodies
    inside = ib.inside.numpy() >= 0
    deep = inside & (ib.phi.numpy() <= -float(ib.ghost_band))
    rows = []
    while sim.time < args.t_end - 1e-9:
        sim.step(min(args.every, sim.steps_to(args.t_end) - sim.step_count))
        sim.record()
        h = sim.history
        rho = sim.densities()
        mass = rho * sim.state.volumes()
        densest = np.flatnonzero(inside)[np.argmax(rho[inside])]
        row = {"t": sim.time, "cd": float(h["drag_coefficient"][-1][0]), "cl": float(h["lift_coefficient"][-1][0]),
               "rho_enclosed_min": float(rho[inside].min() / scene.fluid.density),
               "rho_enclosed_max": float(rho[inside].max() / scene.fluid.density),
               "phi_of_densest_over_h": float(ib.phi.numpy()[densest] / scene.domain.h),
               "mass_enclosed": float(mass[inside].sum()),
               "drho_deep_mean": float(sim.state.drho0.numpy()[deep].mean()) if deep.any() else None}  # fmt: skip
        rows.append(row)
        print(json.dumps(row), flush=True)
    t, cd = np.array([r["t"] for r in rows]), np.array([r["cd"] for r in rows])
    sel = t >= args.slope_from
    print(f"Cd slope over t = {args.slope_from:g}-{args.t_end:g}: {np.polyfit(t[sel], cd[sel], 1)[0]:+.5f} per time "
          f"unit; mean {cd[sel].mean():.4f}; largest enclosed density {max(r['rho_enclosed_max'] for r in rows):.4f}")


if __name__ == "__main__":
    main()
