"""Run-to-run spread on CUDA: the same scene run several times from the same state; prints how far the runs drift
apart (max |difference| of u and rho - rho0 over the runs, relative to the field's scale), per precision, with
Warp's default atomics, with ``wp.config.deterministic = wp.DeterministicMode.RUN_TO_RUN``, and with the remeshing
sums gathered per node (``numerics.remesh_sums = "gather"``: no atomics in the remesh; the IB spreading of a body
scene still adds with atomics).

On the CPU every launch is serial, so runs are bit for bit identical (tests/stability/test_determinism.py). On a GPU
the M4' remeshing scatter, the IB spreading and the totals reduction add floats with ``wp.atomic_add`` in an order
that varies from run to run; the differences start at one rounding and then grow as the flow amplifies them.

    python benchmarks/determinism_gpu.py --device cuda:0 --runs 5 --steps 1000
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import warp_rsph as wr  # noqa: E402

SCENES = {
    "taylor-green 256^2": {"name": "tg", "domain": {"dim": 2, "cells": [256, 256]}, "numerics": {"remesh": "m4p"}},
    "cylinder Re=1000 (576x288)": {
        "name": "cylinder", "domain": {"dim": 2, "cells": [576, 288], "length": [30.0, 15.0]},
        "fluid": {"reynolds": 1000.0}, "initial": {"kind": "uniform", "velocity": [1.0, 0.0]},
        "boundaries": {"x": "inflow-outflow", "sponge_length": 5.0, "perturbation": 0.1, "perturbation_until": 12.0,
                       "perturbation_period": 6.0},
        "bodies": [{"kind": "cylinder", "center": [8.0, 7.5], "diameter": 1.0}], "time": {"integrator": "rk4"},
    },
    "taylor-green-3d 64^3": {"name": "tg3d", "domain": {"dim": 3, "cells": [64, 64, 64]}, "fluid": {"reynolds": 20.0},
                             "numerics": {"remesh": "m4p"}},
}  # fmt: skip


def spread(data: dict, *, device: str, precision: str, runs: int, steps: int) -> dict:
    finals, walls = [], []
    for _ in range(runs):
        sim = wr.Simulation(wr.scene_from_dict(data), device=device, precision=precision)
        sim.step(1)  # compile and capture outside the timing
        t0 = time.perf_counter()
        sim.step(steps - 1)
        walls.append(time.perf_counter() - t0)
        finals.append((sim.velocities(), sim.densities() - 1.0))
    u0, r0 = finals[0]
    du = max(float(np.max(np.abs(u - u0))) for u, _ in finals[1:])
    dr = max(float(np.max(np.abs(r - r0))) for _, r in finals[1:])
    identical = all(np.array_equal(u, u0) and np.array_equal(r, r0) for u, r in finals[1:])
    return dict(du=du, du_rel=du / max(float(np.max(np.abs(u0))), 1e-300), drho=dr,
                drho_rel=dr / max(float(np.max(np.abs(r0))), 1e-300), identical=identical, wall=min(walls))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--scenes", nargs="*", default=list(SCENES), choices=list(SCENES))
    args = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    dev = wp.get_device(args.device)
    print(f"warp {wp.__version__} on {dev} ({dev.name}); {args.runs} runs x {args.steps} steps")
    print("| scene | precision | atomics | bit-identical | max du | du / max|u| | max drho | drho / max|drho| | "
          "wall [s] |\n|---|---|---|---|---|---|---|---|---|")  # fmt: skip
    for name in args.scenes:
        for precision in ("float32", "float64"):
            for mode in ("default", "RUN_TO_RUN", "gather"):
                # the mode applies to modules created after it is set: each run builds its kernels anew only if
                # their hash changes, so the module option is set per mode through the global config
                wp.config.deterministic = (wp.DeterministicMode.RUN_TO_RUN if mode == "RUN_TO_RUN"
                                           else wp.DeterministicMode.NOT_GUARANTEED)  # fmt: skip
                data = SCENES[name]
                # the atomic scatter for default / RUN_TO_RUN (the "auto" default would gather in 3D on CUDA)
                sums = "gather" if mode == "gather" else "scatter"
                data = {**data, "numerics": {**data.get("numerics", {}), "remesh_sums": sums}}
                try:
                    r = spread(data, device=args.device, precision=precision, runs=args.runs,
                               steps=args.steps)  # fmt: skip
                except Exception as err:  # a mode Warp cannot apply to some kernel: report it, go on
                    print(f"| {name} | {precision} | {mode} | error: {type(err).__name__}: {err} |||||||")
                    continue
                print(f"| {name} | {precision} | {mode} | {r['identical']} | {r['du']:.3e} | {r['du_rel']:.3e} | "
                      f"{r['drho']:.3e} | {r['drho_rel']:.3e} | {r['wall']:.2f} |", flush=True)  # fmt: skip
    wp.config.deterministic = wp.DeterministicMode.NOT_GUARANTEED
    return 0


if __name__ == "__main__":
    sys.exit(main())
