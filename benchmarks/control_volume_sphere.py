"""The control volume's force on a sphere in a stream, shell by shell, against the coupling's own force (CPU).

A sphere (d = 1, d / h = --per-d) 3 d behind the inlet of an 8 d x 4 d x 4 d box (the `sphere` scene's inflow and
outflow, a 2 d sponge, no perturbation), started impulsively and run to --t. Then the force of
warp_rsph.ghost.control_volume_forces over several shells [body radii], with the rate of each shell's momentum from
two more samples 20 steps apart (the centred difference over 40 steps), against the coupling's force at the same
state: whether the shells agree with each other and with the surface force while the wake grows.

    python benchmarks/control_volume_sphere.py --per-d 6 --coupling ghost --reynolds 20 100 --t 2.0
"""

import argparse

import numpy as np
import warp as wp

from warp_rsph import Simulation, load_scene
from warp_rsph.ghost import control_volume_forces

SHELLS = ((1.2, 2.0), (1.2, 3.0), (1.5, 3.5), (2.0, 4.0))  # [body radii]; the outer 4 radii stay 1 d off the inlet


def run(per_d: int, coupling: str, reynolds: float, t: float) -> dict:
    scene = load_scene("sphere").replace(**{
        "domain.cells": [8 * per_d, 4 * per_d, 4 * per_d], "domain.length": [8.0, 4.0, 4.0],
        "fluid.reynolds": reynolds, "boundaries.perturbation": 0.0, "boundaries.sponge_length": 2.0,
        "bodies.0.center": [3.0 + 0.31 / per_d, 2.0 + 0.17 / per_d, 2.0 + 0.07 / per_d], "time.t_end": t + 1.0,
        "time.dt": None, "numerics.body_coupling": coupling, "output.diagnostics_every": 20,
        "output.fields_every": None, "numerics.ib_interior_depth": 0.0, "numerics.ib_retraction": 0.0})  # fmt: skip
    sim = Simulation(scene, device="cpu", precision="float64")
    sim.step(sim.steps_to(t))
    q = 0.5 * scene.fluid.density * scene.fluid.velocity**2 * np.pi * 0.25
    shells = [(0, a * 0.5, b * 0.5) for a, b in SHELLS]
    samples = []
    for k in range(3):
        force, _, momentum = control_volume_forces(sim.solver.bodies, shells)
        samples.append((sim.time, force[:, 0] / q, momentum[:, 0] / q))
        if k == 1:
            own = float(sim.solver.bodies.forces()[0, 0] / q)
        if k < 2:
            sim.step(20)
    (t0, _, p0), (t1, steady, _), (t2, _, p2) = samples
    rate = (p2 - p0) / (t2 - t0)
    return {"t": t1, "steps": sim.step_count, "steady": steady, "rate": rate, "cv": steady - rate, "own": own}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--per-d", type=int, default=6)
    p.add_argument("--coupling", default="ghost")
    p.add_argument("--reynolds", type=float, nargs="+", default=[20.0, 100.0])
    p.add_argument("--t", type=float, default=2.0)
    args = p.parse_args()
    wp.config.quiet = True
    names = " | ".join(f"{a:g}-{b:g}" for a, b in SHELLS)
    print(f"| Re | coupling | d / h | t | quantity (Cd) | {names} | the coupling's own |")
    print("|---|---|---|---|---|" + "---|" * len(SHELLS) + "---|")
    for re in args.reynolds:
        r = run(args.per_d, args.coupling, re, args.t)
        for label, key in (("steady part", "steady"), ("rate of the momentum", "rate"), ("force", "cv")):
            own = f"{r['own']:.4f}" if key == "cv" else ""
            print(f"| {re:g} | {args.coupling} | {args.per_d} | {r['t']:.3f} | {label} | "
                  + " | ".join(f"{v:.4f}" for v in r[key]) + f" | {own} |", flush=True)


if __name__ == "__main__":
    main()
