# Copyright (c) 2026 warp-rsph developers. Apache-2.0.
"""A sphere falling under gravity in a periodic box, coupled to the fluid through the immersed boundary
(rSPH-IB, Hieber & Koumoutsakos, J. Comput. Phys. 227 (2008), Sec. 4.4).

Runs the built-in ``falling-sphere`` scene (rho_s / rho_f = 1.041, Re = 100, Mach 0.25, g = 20, d = 1, box
6 x 20 x 6, RK2, dt = 1e-3) and prints the falling velocity in time; the paper reports 1.02, 0.95, 0.93 at
t = 10 for h = 1/8, 1/16, 1/32 (reference 1.00).

    python examples/falling_sphere.py --device cuda:0                                  # h = 1/16
    python examples/falling_sphere.py --device cuda:0 --set domain.cells=[48,160,48]   # h = 1/8
"""

import argparse
import json

import numpy as np
import warp as wp

import warp_rsph as wr
from warp_rsph.outputs import stage_callback
from warp_rsph.scripts import example_device, run_example


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default=None)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--t-end", type=float, default=None)
    p.add_argument("--json", default=None, help="append the summary as a JSON line to this file")
    p.add_argument("--stage-path", default=None, help="write a USD stage of the run here (default None: no USD)")
    p.add_argument("--frame-every", type=int, default=500,
                   help="steps between USD frames (with --stage-path; frames fall on the diagnostics records)")
    p.add_argument("--headless", action="store_true", help="accepted for Warp's example convention; opens nothing")
    args = p.parse_args()
    overrides = dict(wr.parse_override(s) for s in args.set)
    overrides["output.fields_every"] = None
    if args.t_end is not None:
        overrides["time.t_end"] = args.t_end
    scene = wr.load_scene("falling-sphere").replace(**overrides)
    with wp.ScopedDevice(example_device(args.device)):
        sim = wr.Simulation(scene)
        sim.run(callback=stage_callback(sim, args.stage_path, every=args.frame_every) if args.stage_path else None)
    h = sim.history_arrays()
    t = h["time"]
    g = np.asarray(scene.effects.gravity, dtype=np.float64)
    down = g / np.linalg.norm(g)
    v = h["body_velocity"][:, 0, :3] @ down  # falling speed of body 0
    mass = h["mass"]
    res = {
        "scene": scene.name,
        "h": scene.domain.h,
        "particles": sim.state.count,
        "steps": sim.step_count,
        "t_end": sim.time,
        "velocity_end": float(v[-1]),
        "velocity_at": {f"{tt:g}": float(np.interp(tt, t, v)) for tt in (2.0, 4.0, 6.0, 8.0, 10.0) if tt <= t[-1]},
        "mass_drift": float((mass[-1] - mass[0]) / mass[0]),
        "max_lateral_velocity": float(np.max(np.linalg.norm(h["body_velocity"][:, 0, :3] - np.outer(v, down),
                                                            axis=1))),
        "wall_s": sim.wall_time,
        "device": f"{sim.device.alias} ({sim.device.name})",
        "precision": sim.precision,
        "history": {"time": t.tolist(), "velocity": v.tolist()},
    }
    print(json.dumps({k: val for k, val in res.items() if k != "history"}))
    print(f"falling sphere h = {res['h']:.4f}: U(t = {res['t_end']:g}) = {res['velocity_end']:.4f}; "
          f"{res['particles']:,} particles, {res['steps']} steps, {res['wall_s']:.1f} s on {res['device']}")
    if args.json:
        with open(args.json, "a") as f:
            f.write(json.dumps(res) + "\n")
    if not np.isfinite(res["velocity_end"]):
        raise SystemExit(1)


if __name__ == "__main__":
    run_example(main)
