"""Where the ghost densities move mass: a cylinder spun up impulsively (Omega R = 3 U, Mach 0.1, Re 100) in a
periodic box of fluid at rest, 32^2, a quarter turn, with and without ``effects.ghost_density``; prints the
relative change of the total mass and of the fluid's (phi > 0), the largest force and the density range
(docs/stability.md, "Ghost densities move mass").

    python benchmarks/ghost_mass.py --device cpu
"""

import argparse

import numpy as np
import warp as wp

import warp_rsph as wr


def masses(sim, fluid: np.ndarray) -> tuple[float, float]:
    """(total mass, mass of the particles in the fluid)."""
    m = sim.densities() * sim.state.volumes()
    return float(m.sum()), float(m[fluid].sum())


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--cells", type=int, default=32)
    args = p.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    diameter, surface_speed = 0.375, 3.0
    print("| ghost_density | steps | total mass drift | fluid mass drift (phi > 0) | max \\|F\\| | density range |")
    print("|---|---|---|---|---|---|")
    for ghost in (False, True):
        data = {"name": "spinning-cylinder", "domain": {"dim": 2, "cells": [args.cells, args.cells]},
                "fluid": {"reynolds": 100.0, "mach": 0.1}, "initial": {"kind": "rest"},
                "bodies": [{"kind": "cylinder", "center": [0.5, 0.5], "diameter": diameter, "motion": "prescribed",
                            "angular_velocity": [surface_speed / (0.5 * diameter)]}],
                "effects": {"ghost_density": ghost}, "time": {"t_end": 0.1}, "numerics": {"remesh": "m4p"},
                "output": {"diagnostics_every": 1}}  # fmt: skip
        sim = wr.Simulation(wr.scene_from_dict(data), device=args.device, precision="float64")
        fluid = np.linalg.norm(sim.state.lattice.node_positions() - 0.5, axis=1) > 0.5 * diameter

        m0 = masses(sim, fluid)
        sim.run()
        m, rho = masses(sim, fluid), sim.densities()
        force = np.abs(sim.history_arrays()["body_force"][:, 0, :2]).max()
        print(f"| {ghost} | {sim.step_count} | {(m[0] - m0[0]) / m0[0]:.2e} | {(m[1] - m0[1]) / m0[0]:.2e} | "
              f"{force:.3e} | {rho.min():.4f}-{rho.max():.4f} |")


if __name__ == "__main__":
    main()
