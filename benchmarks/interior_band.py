"""The band that numerics.ib_interior_depth leaves to the surface forcing, over a run (CPU).

The built-in sphere (3D) or cylinder (2D) scene at h = d / per_d in a small box (inlet 2 d upstream of the centre,
sponge 1.5 d), Re from the scene (100): prints once the enclosed particles by depth with the surface forcing's reach
(ImmersedBodies.surface_reach) and whether the interior forcing lists them, then every ``--every`` steps a JSON line:
the fastest particle (|u|, phi / h, position), the largest |u| of the enclosed particles that the interior forcing
leaves free and of the fluid, and the largest |rho / rho0 - 1| of the free enclosed particles and of the enclosed
particles deeper than the ghost band. Stops at the first non-finite state.

    python benchmarks/interior_band.py --dim 3 --depth 1 --steps 700 --every 25
    python benchmarks/interior_band.py --dim 2 --box 12 8 --depth 1 --steps 6000 --every 250
"""

import argparse
import json
import time

import numpy as np
import warp as wp
from warp_rsph.kernels.smoothing import QUARTIC_SUPPORT

import warp_rsph as wr


def band_scene(dim: int, box, per_d: int, depth: float, retraction: float):
    """The sphere (dim 3) or cylinder (dim 2) scene in a box of ``box`` diameters."""
    cells = [int(round(length * per_d)) for length in box]
    over = {"domain.cells": cells, "domain.length": list(box), "bodies.0.center": [2.0] + [b / 2 for b in box[1:]],
            "boundaries.sponge_length": 1.5, "numerics.ib_interior_depth": depth,
            "numerics.ib_retraction": retraction, "output.diagnostics_every": 10**6, "time.t_end": 100.0}  # fmt: skip
    if dim == 2:
        over.update({"boundaries.perturbation": 0.0, "time.dt": None})
    return wr.load_scene("sphere" if dim == 3 else "cylinder").replace(**over)


def print_layers(sim) -> np.ndarray:
    """The enclosed particles within the depth by phi: count, reach range, how many listed; returns the free ones."""
    ib, h = sim.solver.bodies, sim.state.lattice.h
    phi, enclosed = ib.phi.numpy().astype(np.float64) / h, ib.inside.numpy() >= 0
    reach = ib.surface_reach()
    listed = np.zeros(sim.state.count, dtype=bool)
    listed[ib.interior_index.numpy()] = True
    depth = sim.scene.numerics.ib_interior_depth
    for v in np.unique(np.round(phi[enclosed & (phi >= -depth)], 3)):
        sel = enclosed & (np.abs(phi - v) < 1e-3)
        print(f"phi {v:7.3f} h: {sel.sum():4d} particles, reach {reach[sel].min():7.4f} .. {reach[sel].max():7.4f}, "
              f"{listed[sel].sum()} listed for the interior forcing")  # fmt: skip
    return enclosed & ~listed


def record(sim, free: np.ndarray, t0: float) -> dict:
    ib, h = sim.solver.bodies, sim.state.lattice.h
    phi = ib.phi.numpy().astype(np.float64) / h
    u, rho = sim.velocities(), sim.densities() / sim.scene.fluid.density - 1.0
    speed = np.sqrt((u**2).sum(axis=1))
    core = phi <= -QUARTIC_SUPPORT * sim.scene.numerics.kernel_width
    i = int(np.argmax(np.where(np.isfinite(speed), speed, -1.0)))
    return {"step": sim.step_count, "t": round(sim.time, 4), "finite": bool(np.isfinite(speed).all()),
            "u_max": float(speed[i]), "at_phi": round(float(phi[i]), 3),
            "at_x": [round(float(c), 4) for c in sim.positions()[i]],
            "free_u_max": float(speed[free].max()) if free.any() else 0.0, "fluid_u_max": float(speed[phi > 0].max()),
            "free_drho_max": float(np.abs(rho[free]).max()) if free.any() else 0.0,
            "core_drho_max": float(np.abs(rho[core]).max()) if core.any() else 0.0,
            "wall_s": round(time.time() - t0, 1)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dim", type=int, default=3, choices=(2, 3))
    ap.add_argument("--box", type=float, nargs="+", default=None, help="box in diameters (default 6 4 4 / 12 8)")
    ap.add_argument("--per-d", type=int, default=8, help="cells per diameter")
    ap.add_argument("--depth", type=float, default=1.0, help="numerics.ib_interior_depth [h]")
    ap.add_argument("--retraction", type=float, default=0.0, help="numerics.ib_retraction [h]")
    ap.add_argument("--precision", default="float32")
    ap.add_argument("--steps", type=int, default=700)
    ap.add_argument("--every", type=int, default=25)
    args = ap.parse_args()
    wp.config.quiet = True
    box = args.box or ([6.0, 4.0, 4.0] if args.dim == 3 else [12.0, 8.0])
    sim = wr.Simulation(band_scene(args.dim, box, args.per_d, args.depth, args.retraction), device="cpu",
                        precision=args.precision)  # fmt: skip
    print(f"{sim.state.count} particles, h {sim.state.lattice.h}, dt {sim.dt:.6g}", flush=True)
    free = print_layers(sim)
    t0 = time.time()
    while sim.step_count < args.steps:
        sim.step(args.every)
        row = record(sim, free, t0)
        print(json.dumps(row), flush=True)
        if not row["finite"]:
            break


if __name__ == "__main__":
    main()
