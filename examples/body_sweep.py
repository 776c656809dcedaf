# Copyright (c) 2026 warp-rsph developers. Apache-2.0.
"""A sweep of flow past a body, every configuration at once, with rSPH-IB (Hieber & Koumoutsakos, J. Comput. Phys.
227 (2008)): on a GPU each run has a CUDA stream and graph of its own in this one process
(``warp_rsph.concurrent.run_concurrently``), so small runs that would each leave the card mostly idle share it.

    python examples/body_sweep.py --scene cylinder --device cuda:0 \
        --sweep fluid.reynolds 60 80 100 120 140 160 180 200 --t-end 20 --json cd-re.jsonl
    python examples/body_sweep.py --scene cylinder --sweep fluid.reynolds 20 40 --sweep fluid.mach 0.05 0.1 --t-end 40

Every combination of the ``--sweep`` values (each ``--sweep KEY VALUE [VALUE ...]`` a scene key and its values; several
give their product) runs from the scene with the ``--set`` overrides; each run prints, and appends to ``--json``, the
summary ``examples/flow_past_body.py`` gives for it (the same numbers: the same steps in the same order), with its
``sweep`` values. A run that blows up stops alone; the others go on and the command exits with status 1. The
summaries' ``wall_s`` is each run's own enqueueing and waiting, not a time of its own on the card; the sweep's wall
time is printed at the end.
"""

import argparse
import itertools
import json
import math
import time

import warp_rsph as wr
from warp_rsph.concurrent import run_concurrently
from warp_rsph.diagnostics import flow_past_body_summary
from warp_rsph.legs import append_json_line
from warp_rsph.scripts import example_device, run_example


def sweep_scenes(base: wr.Scene, sweeps: list[list[str]]) -> tuple[list[wr.Scene], list[dict]]:
    """The scenes of every combination of the sweeps ([KEY, VALUE, ...] each) and their values by key."""
    axes = []
    for key, *values in sweeps:
        if not values:
            raise wr.SceneError(f"--sweep {key}: give it at least one value")
        axes.append([wr.parse_override(f"{key}={v}") for v in values])
    keys = [a[0][0] for a in axes]
    if len(set(keys)) < len(keys):
        raise wr.SceneError(f"--sweep: a key given twice ({', '.join(keys)})")
    scenes, labels = [], []
    for combo in itertools.product(*axes):
        values = dict(combo)
        scenes.append(base.replace(**values))
        labels.append(values)
    return scenes, labels


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", default="cylinder", help="a built-in body scene or a scene TOML file (default: cylinder)")
    p.add_argument("--device", default=None)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="an override of every run")
    p.add_argument("--sweep", action="append", nargs="+", default=[], metavar="KEY VALUE",
                   help="a scene key and its values (several --sweep: every combination)")
    p.add_argument("--t-end", type=float, default=None)
    p.add_argument("--average-from", type=float, default=None, help="start of the averaging window (default: t_end/2)")
    p.add_argument("--json", default=None, help="append each run's summary as a JSON line to this file")
    p.add_argument("--headless", action="store_true", help="accepted for Warp's example convention; opens nothing")
    args = p.parse_args()
    device = example_device(args.device)  # a device this machine lacks: one line, before anything else
    if not args.sweep:
        p.error("give at least one --sweep KEY VALUE [VALUE ...]")
    overrides = dict(wr.parse_override(s) for s in args.set)
    if args.t_end is not None:
        overrides["time.t_end"] = args.t_end
    base = wr.load_scene(args.scene).replace(**overrides)
    if not base.bodies:
        p.error(f"--scene {args.scene}: a scene with a body (its drag and lift are what the sweep reports)")
    scenes, labels = sweep_scenes(base, args.sweep)
    t0 = time.perf_counter()
    sims = run_concurrently(scenes, device=str(device), errors="keep")
    wall = time.perf_counter() - t0
    failed = 0
    for scene, values, sim in zip(scenes, labels, sims, strict=True):
        tag = ", ".join(f"{k}={v}" for k, v in values.items())
        if not isinstance(sim, wr.Simulation):
            failed += 1
            print(f"{tag}: {sim}")
            continue
        avg = args.average_from if args.average_from is not None else 0.5 * scene.time.t_end
        res = {**flow_past_body_summary(sim, avg), "sweep": values}
        print(f"{tag}: Cd = {res['cd_mean']:.4f} (std {res['cd_std']:.3f}), Cl amplitude {res['cl_amplitude']:.4f}, "
              f"St = {res['strouhal']:.4f}; {res['particles']:,} particles, {res['steps']} steps")  # fmt: skip
        print(json.dumps({k: v for k, v in res.items() if k not in ("history", "surface")}))
        if args.json:
            append_json_line(args.json, res)
        if not math.isfinite(res["cd_mean"]):
            failed += 1
    print(f"{len(sims)} runs on {device.alias} ({device.name}) in {wall:.1f} s, together; {failed} failed")
    if failed:
        raise SystemExit(1)


if __name__ == "__main__":
    run_example(main)
