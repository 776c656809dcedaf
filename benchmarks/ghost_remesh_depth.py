"""How deep the carried ghosts of ``numerics.ghost_remesh`` reach (``numerics.ghost_remesh_depth``): the analytic
flows' errors and a small sphere at Re 100 (CPU, float64).

``--analytic``: the inclined channel and circular Couette flow of docs/method.md ("Which configuration meets which
target") with Lambda_{4,2} and Eq. 17, the carried ghosts and Euler, at h = 1/32, 1/48, 1/64, for each depth
(``none``: the whole band, the neighbour reach): the velocity error and its order, the wall shear's, the torques'.

``--sphere``: the fixed sphere at Re 100 with ``numerics.second_order_coupling`` at d = 8 h in a box small enough
for the CPU (6 d x 4 d x 4 d, the inlet 1.5 d ahead of it, a 1.5 d sponge; 48 x 32 x 32 cells, 61,440 particles
with the inflow/outflow image layers; the scene's Mach 0.1 and RK4), for each depth: every ``--every`` steps the
largest speed of the fluid, of the band within 3 h below the surface and of the deeper interior, the depth of the
fastest particle, and the wall seconds so far. This box is not the scene's: it
shows whether the carried ghosts run away, not the drag.

    python benchmarks/ghost_remesh_depth.py --analytic --depths none 1.5 2
    python benchmarks/ghost_remesh_depth.py --sphere --depths none 2 --t-end 8
    python benchmarks/ghost_remesh_depth.py --sphere --depths none --set numerics.ghost_remesh_displacement=body
"""

import argparse
import time
import warnings

import numpy as np
import warp as wp

import warp_rsph as wr
from warp_rsph import analytic_flows as af
from warp_rsph.scene import parse_override

CELLS = (32, 48, 64)
SPHERE_BOX = {"domain.cells": [48, 32, 32], "domain.length": [6.0, 4.0, 4.0], "bodies.0.center": [2.0, 2.0, 2.0],
              "boundaries.sponge_length": 1.5, "numerics.second_order_coupling": True, "output.guard_every": None,
              "output.diagnostics_every": 10, "output.usd_every": None}  # fmt: skip


def depth_set(depth: float | None) -> dict:
    return {} if depth is None else {"numerics.ghost_remesh_depth": depth}


def analytic(depth: float | None) -> None:
    scene_set = {"time.integrator": "euler", **depth_set(depth)}
    opts = {"remesh": "lambda42-eq17", "ghost_remesh": True, "scene_set": scene_set}
    rows = [af.run_channel(n, "ghost", **opts) for n in CELLS]
    hs = [r["h"] for r in rows]
    err = [r["error"] for r in rows]
    exact = rows[0]["wall_shear_exact"]
    shear = [abs(r["wall_shear"] - exact) / exact for r in rows]
    couette = [af.run_couette(n, "ghost", **opts) for n in CELLS]
    cerr = [r["error"] for r in couette]
    texact = couette[0]["torque_exact"]
    inner = [abs(-r["torque_inner"] - texact) / texact for r in couette]
    outer = [abs(r["torque_outer"] - texact) / texact for r in couette]

    def cells(values):
        return ", ".join(f"{v:.3e}" for v in values) + f" ({af.observed_order(hs, values):.2f})"

    print(f"| {depth} | {cells(err)} | {cells(shear)} | {cells(cerr)} | {cells(inner)} / {cells(outer)} |", flush=True)


def sphere(depth: float | None, t_end: float, every: int, overrides: dict) -> None:
    scene = wr.load_scene("sphere").replace(**{**SPHERE_BOX, **depth_set(depth), **overrides})
    sim = wr.Simulation(scene, device="cpu", precision="float64")
    lat = sim.state.lattice
    center, radius, h = np.asarray(SPHERE_BOX["bodies.0.center"]), 0.5, lat.h
    t0, steps = time.time(), 0
    print(f"## depth {depth}{''.join(f', {k} = {v}' for k, v in overrides.items())}: {lat.count:,} particles, "
          f"h = d/{1.0 / h:g}")
    print("| t | steps | fluid max \\|u\\| | band (0-3 h deep) max \\|u\\| | deeper max \\|u\\| | fastest's depth [h] "
          "| wall s |\n|---|---|---|---|---|---|---|")
    while sim.time < t_end:
        sim.step(every)
        steps += every
        u = sim.state.u.numpy()
        speed = np.linalg.norm(u, axis=1)
        r = np.linalg.norm(lat.node_positions() + sim.state.d.numpy() - center, axis=1)
        inside, deep = r < radius, r < radius - 3.0 * h
        i = int(np.argmax(speed))
        print(f"| {sim.time:.3f} | {steps} | {speed[~inside].max():.4g} | {speed[inside & ~deep].max():.4g} | "
              f"{speed[deep].max():.4g} | {(radius - r[i]) / h:+.2f} | {time.time() - t0:.0f} |", flush=True)
        if not np.isfinite(speed).all():
            print("non-finite")
            return


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--analytic", action="store_true")
    p.add_argument("--sphere", action="store_true")
    p.add_argument("--depths", nargs="+", default=["none", "2"], help="numerics.ghost_remesh_depth values [h]")
    p.add_argument("--t-end", type=float, default=8.0)
    p.add_argument("--every", type=int, default=50)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="--sphere: another scene field")
    args = p.parse_args()
    wp.config.quiet = True
    warnings.simplefilter("ignore")  # the 3D ghost coupling's StabilityWarning: what this measures
    depths = [None if d == "none" else float(d) for d in args.depths]
    if args.analytic:
        print("| depth [h] | channel velocity error (order) | wall shear error (order) | Couette velocity error "
              "(order) | torque error inner / outer (orders) |\n|---|---|---|---|---|")
        for d in depths:
            analytic(d)
    if args.sphere:
        for d in depths:
            sphere(d, args.t_end, args.every, dict(parse_override(o) for o in args.set))


if __name__ == "__main__":
    main()
