"""Same scene on the CPU (float64 and float32) and on CUDA (float32): do the diagnostics agree?

    python benchmarks/compare_devices.py [--cells 64] [--t-end 0.2]

Prints the largest relative difference of each diagnostic against the CPU float64 run, and the
Taylor-Green error of each run.
"""

import argparse

import numpy as np
import warp as wp

import warp_rsph as wr


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--cells", type=int, default=64)
    p.add_argument("--t-end", type=float, default=0.2)
    args = p.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    scene = wr.load_scene("taylor-green").replace(**{"domain.cells": [args.cells] * 2, "time.t_end": args.t_end})
    runs = [("cpu", "float64"), ("cpu", "float32")] + [(d.alias, "float32") for d in wp.get_cuda_devices()[:1]]
    runs += [(d.alias, "float64") for d in wp.get_cuda_devices()[:1]]
    results = {}
    for device, precision in runs:
        sim = wr.Simulation(scene, device=device, precision=precision)
        sim.run()
        results[(device, precision)] = sim
    ref = results[("cpu", "float64")].history_arrays()
    print(f"2D Taylor-Green {args.cells}^2, t = {args.t_end}, {len(ref['time'])} records")
    print("| device | precision | TG L1 error | max rel diff KE | max rel diff mass | max abs diff max|u| |")
    print("|---|---|---|---|---|---|")
    for (device, precision), sim in results.items():
        h = sim.history_arrays()
        dke = np.max(np.abs(h["kinetic_energy"] - ref["kinetic_energy"]) / ref["kinetic_energy"])
        dm = np.max(np.abs(h["mass"] - ref["mass"]) / ref["mass"])
        du = np.max(np.abs(h["max_speed"] - ref["max_speed"]))
        name = wp.get_device(device).name
        err = wr.taylor_green_error(sim)
        print(f"| {device} ({name}) | {precision} | {err:.4e} | {dke:.2e} | {dm:.2e} | {du:.2e} |")


if __name__ == "__main__":
    main()
