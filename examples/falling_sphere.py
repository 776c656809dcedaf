# Copyright (c) 2026 warp-rsph developers. Apache-2.0.
"""A sphere falling under gravity in a periodic box, coupled to the fluid through the immersed boundary
(rSPH-IB, Hieber & Koumoutsakos, J. Comput. Phys. 227 (2008), Sec. 4.4).

Runs the built-in ``falling-sphere`` scene (rho_s / rho_f = 1.041, Re = 100, Mach 0.25, g = 20, d = 1, box
6 x 20 x 6, RK2, dt = 1e-3) and prints the falling velocity in time; the paper reports 1.02, 0.95, 0.93 at
t = 10 for h = 1/8, 1/16, 1/32 (reference 1.00).

    python examples/falling_sphere.py --device cuda:0                                  # h = 1/16
    python examples/falling_sphere.py --device cuda:0 --set domain.cells=[48,160,48]   # h = 1/8

A run longer than one sitting (h = 1/32: 23.6 million particles) goes in legs, as in flow_past_body.py:
``--checkpoint FILE`` writes the state at the end of a leg (its end, ``--max-wall``, SIGTERM or Ctrl-C: then the
run stops at its next check, within 100 steps, and exits with 143 or 130 after the checkpoint and the summary, with
``t_end`` the time reached), ``--restart FILE`` continues from it bit for bit with the whole velocity history, so
the summary of the last leg covers the whole run (``wall_s``: the stepping time of all legs):

    python examples/falling_sphere.py --device cuda:0 --set domain.cells=[192,640,192] --max-wall 480 \
        --checkpoint leg.h5 --json h32.jsonl
    python examples/falling_sphere.py --device cuda:0 --restart leg.h5 --max-wall 480 --checkpoint leg.h5 \
        --json h32.jsonl                                                               # again until t = 10
"""

import argparse
import json

import numpy as np
import warp as wp

import warp_rsph as wr
from warp_rsph.legs import Leg, add_leg_arguments, append_json_line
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
    add_leg_arguments(p)
    p.add_argument("--headless", action="store_true", help="accepted for Warp's example convention; opens nothing")
    args = p.parse_args()
    if args.restart is not None and args.set:
        p.error("--restart continues the checkpoint's scene: drop --set (only --t-end may change)")
    overrides = dict(wr.parse_override(s) for s in args.set)
    overrides["output.fields_every"] = None
    if args.t_end is not None:
        overrides["time.t_end"] = args.t_end
    with Leg(args) as leg:
        with wp.ScopedDevice(example_device(args.device)):
            sim = leg.simulation(lambda: wr.Simulation(wr.load_scene("falling-sphere").replace(**overrides)),
                                 overrides)  # fmt: skip
            leg.run(sim, callback=stage_callback(sim, args.stage_path, every=args.frame_every) if args.stage_path
                    else None)  # fmt: skip
        leg.report(sim)
        res = summarise(sim)
        print(json.dumps({k: val for k, val in res.items() if k != "history"}))
        print(f"falling sphere h = {res['h']:.4f}: U(t = {res['t_end']:g}) = {res['velocity_end']:.4f}; "
              f"{res['particles']:,} particles, {res['steps']} steps, {res['wall_s']:.1f} s on {res['device']}")
        if args.json:
            append_json_line(args.json, res)
    if leg.status:  # stopped by a signal: the summary is of the run so far
        raise SystemExit(leg.status)
    if not np.isfinite(res["velocity_end"]):
        raise SystemExit(1)


def summarise(sim: wr.Simulation) -> dict:
    """The falling velocity in time (of the whole run, over its legs) and the run's size and cost."""
    scene = sim.scene
    h = sim.history_arrays()
    t = h["time"]
    g = np.asarray(scene.effects.gravity, dtype=np.float64)
    down = g / np.linalg.norm(g)
    v = h["body_velocity"][:, 0, :3] @ down  # falling speed of body 0
    mass = h["mass"]
    flow = fluid_around_body(sim, down)
    force = h["body_force"][:, 0, :3] @ down  # the fluid's force on body 0 along the fall (negative: drag)
    return {
        "scene": scene.name,
        "h": scene.domain.h,
        "particles": sim.state.count,
        "steps": sim.step_count,
        "t_end": sim.time,
        "t_requested": scene.time.t_end,
        "velocity_end": float(v[-1]),
        "velocity_at": {f"{tt:g}": float(np.interp(tt, t, v)) for tt in (2.0, 4.0, 6.0, 8.0, 10.0) if tt <= t[-1]},
        "mass_drift": float((mass[-1] - mass[0]) / mass[0]),
        "max_lateral_velocity": float(np.max(np.linalg.norm(h["body_velocity"][:, 0, :3] - np.outer(v, down),
                                                            axis=1))),
        "fluid_velocity_ahead": flow["ahead"],
        "fluid_velocity_mean": flow["mean"],
        "relative_velocity_end": float(v[-1] - flow["ahead"]),
        "drag_end": float(-force[-1]),
        "drag_last_quarter": float(-force[t >= 0.75 * t[-1]].mean()),  # a moving body's drag jitters step to step
        "wall_s": sim.wall_time,
        "device": f"{sim.device.alias} ({sim.device.name})",
        "precision": sim.precision,
        "history": {"time": t.tolist(), "velocity": v.tolist()},
    }


def fluid_around_body(sim: wr.Simulation, down: np.ndarray) -> dict:
    """The fluid's falling-direction velocity at the end: its mean over the box outside the sphere, and its mean
    ahead of the sphere (within one diameter of the axis of the fall, 2 to 4 diameters ahead of the centre).

    The mean outside is the box's momentum less the sphere's exact volume at its enclosed particles' mean velocity,
    over the box's volume less the sphere's: the fluid outside as the body's force counts it with the default
    numerics.ib_enclosed_rate = "volume" (docs/method.md). It was the plain mean over the particles outside the
    sphere before; the two differ by the enclosed particles' volume defect (by 6.5% of the balance at d = 6 h).

    In the periodic box the fluid carries the opposite of the sphere's weight less buoyancy, spread uniformly, while
    the drag puts the same momentum into the wake: the fluid the sphere has not yet reached rises, so the sphere's
    speed relative to it is the falling speed less this (negative) ahead velocity."""
    scene = sim.scene
    body = scene.bodies[0]
    d = float(body.diameter)
    centre = sim.history_arrays()["body_position"][-1, 0, : scene.domain.dim]
    box = np.asarray(scene.domain.length, dtype=np.float64)
    r = sim.state.positions() - centre
    r -= box * np.round(r / box)  # minimum image from the centre
    u = sim.state.velocities() @ down
    along = r @ down
    lateral = np.linalg.norm(r - np.outer(along, down), axis=1)
    inside = np.linalg.norm(r, axis=1) <= 0.5 * d
    ahead = (along > 2.0 * d) & (along < 4.0 * d) & (lateral < d)
    vol = sim.state.volumes()
    v_body = np.pi * d**3 / 6.0
    mean_inside = float((vol[inside] * u[inside]).sum() / vol[inside].sum())
    mean = ((vol * u).sum() - v_body * mean_inside) / (float(np.prod(box)) - v_body)
    return {"ahead": float(u[ahead].mean()) if ahead.any() else float("nan"), "mean": float(mean)}


if __name__ == "__main__":
    run_example(main)
