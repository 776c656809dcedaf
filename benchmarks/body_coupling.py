"""The body couplings on the analytic body flows (warp_rsph/analytic_flows.py): velocity error, torque and wall
shear, their orders over three resolutions, the Galilean pair's drag difference, and the CPU seconds per step.

    python benchmarks/body_coupling.py [--coupling ghost direct-forcing]
        [--cases couette channel channel-aligned galilean cylinder20] [--retraction 0.1] [--interior-depth 1]
        [--remesh lambda42]
        [--ghost-remesh] [--integrator euler] [--windows 0.25 0.5 0.5 1.0]
    python benchmarks/body_coupling.py --step-cost m4p-eq17 lambda42-eq17 [--cells 64]
    python benchmarks/body_coupling.py --cases cylinder20 --resolutions 8 12 --remesh lambda42-eq17

Prints one JSON line per run and the orders; the table of docs/method.md ("Body coupling") comes from it.
"channel-aligned" is the channel along the lattice's x axis (af.CHANNEL_ALIGNED: the inclined one's shear without
the remeshing's dispersion across the lattice). The Couette rows carry the control-volume torques
(warp_rsph.ghost.control_volume_forces; cv_inner / cv_outer over the inner / outer half of the gap, cv_gap over the
whole), the cylinder rows the control-volume Cd of three shells.
"""

import argparse
import json
import time

import warp as wp

from warp_rsph import analytic_flows as af

RESOLUTIONS = {"couette": (32, 48, 64), "channel": (32, 48, 64), "channel-aligned": (32, 48, 64), "galilean": (32, 48),
               "cylinder20": (8, 12, 16)}  # fmt: skip
CV_SHELLS = ((1.2, 3.0), (1.5, 4.0), (2.0, 5.0))  # the cylinder's control volumes [body radii]


def box_12d_6d(per_d: int) -> dict:
    """Scene overrides of the cylinder scene's small box: 12 d x 6 d at d = per_d h, the centre 4 d from the inlet and
    off the nodes, no inlet perturbation, a 3 d sponge."""
    return {"domain.cells": [12 * per_d, 6 * per_d], "domain.length": [12.0, 6.0], "boundaries.perturbation": 0.0,
            "boundaries.sponge_length": 3.0, "bodies.0.center": [4.0 + 0.31 / per_d, 3.0 + 0.17 / per_d]}


def run_cylinder20(per_d: int, coupling: str, reynolds: float = 20.0, **numerics) -> dict:
    """The built-in cylinder scene at Re = 20 (``reynolds``) in a small box (12 d x 6 d, centre 4 d from the inlet,
    off the nodes), Mach 0.1, no inlet perturbation, to t = 20 d / U: Cd as the mean over t = 18-20 (d = per_d h)."""
    import numpy as np

    from warp_rsph import Simulation, load_scene
    from warp_rsph.diagnostics import surface_drag, surface_fields, surface_rms

    scene = load_scene("cylinder").replace(**{
        **box_12d_6d(per_d), "fluid.reynolds": reynolds, "fluid.mach": 0.1, "time.t_end": 20.0, "time.dt": None,
        "numerics.body_coupling": coupling, "output.diagnostics_every": 20, "output.fields_every": None,
        **{f"numerics.{k}": v for k, v in numerics.items()}})  # fmt: skip
    sim = Simulation(scene, device="cpu", precision="float64")
    sim.run()
    hist = sim.history_arrays()
    t, cd = hist["time"], hist["drag_coefficient"][:, 0]
    late = t > 18.0
    # the momentum balance of smooth shells from a to b radii (steady part: the rate of the shell's momentum is
    # below 1e-4 of 1/2 rho U^2 d at t = 18-20): the flow's drag away from the wall, whatever the coupling reports
    q = 0.5 * scene.fluid.density * scene.fluid.velocity**2 * scene.bodies[0].diameter
    r = 0.5 * scene.bodies[0].diameter
    cv = sim.solver.bodies.control_volume_forces([(0, a * r, b * r) for a, b in CV_SHELLS])[:, 0] / q
    # the wall vorticity at t = 20, RMS over the boundary points, as examples/flow_past_body.py reports it: the cubic
    # fit at the wall, the value interpolated at the points and d/4 into the fluid
    fit, surf = sim.solver.bodies.wall_vorticity(), surface_fields(sim)
    wall = {"wall_vorticity_fit_rms": surface_rms(fit), "wall_vorticity_rms": surface_rms(surf["vorticity"]),
            "vorticity_rms_0.25d": surface_rms(surface_fields(sim, offset=0.5 * r)["vorticity"])}
    # the pressure and viscous drag of the wall fields (cp at the points, the fit's vorticity): what of the drag
    # the fields left at the wall carry
    split = surface_drag(surf["angle_deg"], surf["cp"], fit, scene.fluid.reynolds)
    return {"cells": per_d, "h": 1.0 / per_d, "cd": float(cd[late].mean()), "cd_swing": float(np.ptp(cd[late])),
            "cd_control_volume": [round(float(c), 5) for c in cv], "steps": sim.step_count,
            **{k: round(v, 5) for k, v in wall.items()}, "cd_wall_fields": [round(float(c), 5) for c in split]}


def step_cost(schemes, cells: int, coupling: str = "ghost", steps: int = 100, rounds: int = 5) -> None:
    """CPU ms per step and per remeshing of the inclined channel (``cells``, ``coupling``) for each numerics.remesh in
    ``schemes``: one Simulation each, the first steps (compilation) left out, then ``rounds`` interleaved rounds of
    ``steps`` steps and of ``steps`` remeshings (Solver.remesh on the state), the median of the rounds."""
    import statistics

    from warp_rsph import Simulation

    sims = {r: Simulation(af.channel_scene(cells, coupling, t_end=10.0, remesh=r), device="cpu", precision="float64")
            for r in schemes}  # fmt: skip
    for sim in sims.values():
        sim.step(2)
    per_step = {r: [] for r in schemes}
    per_remesh = {r: [] for r in schemes}
    for _ in range(rounds):
        for r, sim in sims.items():
            t0 = time.process_time()
            sim.step(steps)
            per_step[r].append(1e3 * (time.process_time() - t0) / steps)
            t0 = time.process_time()
            for _ in range(steps):
                sim.solver.remesh()
            per_remesh[r].append(1e3 * (time.process_time() - t0) / steps)
    for r in schemes:
        print(json.dumps({"step_cost": r, "cells": cells, "coupling": coupling, "particles": sims[r].state.count,
                          "ms_per_step": round(statistics.median(per_step[r]), 3),
                          "ms_per_remesh": round(statistics.median(per_remesh[r]), 3),
                          "ms_per_step_rounds": [round(t, 3) for t in per_step[r]]}), flush=True)  # fmt: skip


# the couplings the cylinder series of docs/validation.md compare, as numerics keys ("label": {key: value})
CYLINDER_COUPLINGS = {
    "direct forcing": {"body_coupling": "direct-forcing"},
    "ghost": {"body_coupling": "ghost"},
    "ghost, control-volume force": {"body_coupling": "ghost", "ghost_force": "control-volume"},
    "ghost, Lambda42, ghost_remesh, cubic fit, control-volume force": {
        "body_coupling": "ghost", "ghost_force": "control-volume", "remesh": "lambda42-eq17", "ghost_remesh": True,
        "ghost_stress_fit": "cubic"},
}


def cylinder_step_cost(per_d: int, steps: int = 100, rounds: int = 5) -> None:
    """CPU ms per step of the cylinder scene (its Re 100, Mach 0.05, RK4, diagnostics every 100 steps) in the box of
    run_cylinder20 (box_12d_6d) at d = per_d h, for each coupling of CYLINDER_COUPLINGS: one Simulation each, past
    the inflow's first 20 steps (compilation), then ``rounds`` interleaved rounds of ``steps`` steps (100: one
    diagnostics step, with the control volume's host sums, in each), the median of the rounds."""
    import statistics

    from warp_rsph import Simulation, load_scene

    sims = {}
    for label, numerics in CYLINDER_COUPLINGS.items():
        scene = load_scene("cylinder").replace(**{
            **box_12d_6d(per_d), "time.t_end": 100.0, "output.fields_every": None, "output.usd_every": None,
            **{f"numerics.{k}": v for k, v in numerics.items()}})  # fmt: skip
        sims[label] = Simulation(scene, device="cpu", precision="float64")
        sims[label].step(20)
    per_step = {label: [] for label in sims}
    for _ in range(rounds):
        for label, sim in sims.items():
            t0 = time.process_time()
            sim.step(steps)
            per_step[label].append(1e3 * (time.process_time() - t0) / steps)
    base = statistics.median(per_step["direct forcing"])
    for label, sim in sims.items():
        ms = statistics.median(per_step[label])
        print(json.dumps({"cylinder_step_cost": label, "cells_per_d": per_d, "particles": sim.state.count,
                          "ms_per_step": round(ms, 3), "against_direct_forcing": round(ms / base, 3),
                          "ms_per_step_rounds": [round(t, 3) for t in per_step[label]]}), flush=True)  # fmt: skip


def remesh_cost_3d(schemes, cells: int = 24, calls: int = 20, rounds: int = 5) -> None:
    """CPU ms per remeshing (Solver.remesh) of the 3D Taylor-Green scene at ``cells``^3 for each numerics.remesh in
    ``schemes``: interleaved rounds of ``calls`` remeshings after one step, the median of the rounds."""
    import statistics

    from warp_rsph import Simulation, load_scene

    sims = {r: Simulation(load_scene("taylor-green-3d").replace(**{"domain.cells": [cells] * 3, "numerics.remesh": r}),
                          device="cpu", precision="float64") for r in schemes}  # fmt: skip
    for sim in sims.values():
        sim.step(1)
    times = {r: [] for r in schemes}
    for _ in range(rounds):
        for r, sim in sims.items():
            t0 = time.process_time()
            for _ in range(calls):
                sim.solver.remesh()
            times[r].append(1e3 * (time.process_time() - t0) / calls)
    for r in schemes:
        print(json.dumps({"remesh_cost_3d": r, "cells": cells, "ms_per_remesh": round(statistics.median(times[r]), 3),
                          "rounds": [round(t, 3) for t in times[r]]}), flush=True)  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--coupling", nargs="+", default=["ghost", "direct-forcing"])
    ap.add_argument("--cases", nargs="+", default=["couette", "channel", "galilean"], choices=list(RESOLUTIONS))
    ap.add_argument("--extension", default=None, help="numerics.ghost_extension (ghost coupling)")
    ap.add_argument("--retraction", type=float, default=None, help="numerics.ib_retraction [h] (direct forcing)")
    ap.add_argument("--interior-depth", type=float, default=None,
                    help="numerics.ib_interior_depth [h] (direct forcing, fixed bodies: cylinder20)")
    ap.add_argument("--remesh", default=None, help="numerics.remesh (m4p, m4p-eq17, lambda42; both couplings)")
    ap.add_argument("--ghost-remesh", action="store_true",
                    help="numerics.ghost_remesh (ghost coupling, lambda42 remeshing)")
    ap.add_argument("--integrator", default=None, help="time.integrator of the couette, channel and galilean cases")
    ap.add_argument("--windows", type=float, nargs="+", default=None, metavar="T",
                    help="the Galilean pair's drag windows, pairs t0 t1 (default 0.125 0.25; the run ends at the "
                    "last t1)")
    ap.add_argument("--step-cost", nargs="+", default=None, metavar="REMESH",
                    help="only the CPU ms per step and per remeshing of the channel for these numerics.remesh, and "
                    "per remeshing of the 3D Taylor-Green scene at 24^3")
    ap.add_argument("--cells", type=int, default=64, help="the lattice of --step-cost")
    ap.add_argument("--rounds", type=int, default=5, help="the interleaved rounds of --cylinder-cost")
    ap.add_argument("--cylinder-cost", action="store_true",
                    help="only the CPU ms per step of the cylinder (12 d x 6 d) with each coupling of the cylinder "
                    "series, at each of --resolutions cells per diameter (default 8)")
    ap.add_argument("--cylinder-reynolds", type=float, default=20.0, help="the Reynolds number of the cylinder20 case")
    ap.add_argument("--resolutions", type=int, nargs="+", default=None,
                    help="the resolutions of every case (cells, or cells per diameter for cylinder20)")
    args = ap.parse_args()
    wp.config.quiet = True
    if args.cylinder_cost:
        for per_d in args.resolutions or [8]:
            cylinder_step_cost(per_d, rounds=args.rounds)
        return
    if args.step_cost:
        for coupling in args.coupling:
            step_cost(args.step_cost, args.cells, coupling)
        remesh_cost_3d(args.step_cost)
        return
    for coupling in args.coupling:
        kw = {"ghost_extension": args.extension} if (args.extension and coupling == "ghost") else {}
        if args.retraction is not None and coupling == "direct-forcing":
            kw["ib_retraction"] = args.retraction
        if args.interior_depth is not None and coupling == "direct-forcing":
            kw["ib_interior_depth"] = args.interior_depth
        if args.remesh is not None:
            kw["remesh"] = args.remesh
        if args.ghost_remesh and coupling == "ghost":
            kw["ghost_remesh"] = True
        steady = {"scene_set": {"time.integrator": args.integrator}} if args.integrator else {}
        for case in args.cases:
            rows = []
            for n in args.resolutions or RESOLUTIONS[case]:
                t0 = time.process_time()
                if case == "cylinder20":
                    row = run_cylinder20(n, coupling, args.cylinder_reynolds, **kw)
                elif case == "channel-aligned":
                    row = af.run_channel(n, coupling, **af.CHANNEL_ALIGNED, **kw, **steady)
                elif case == "galilean":
                    windows = {"windows": tuple(zip(args.windows[::2], args.windows[1::2], strict=True))} \
                        if args.windows else {}  # fmt: skip
                    row = af.run_galilean(n, coupling, **kw, **steady, **windows)
                else:
                    row = getattr(af, "run_" + case)(n, coupling, **kw, **steady)
                row.pop("history", None)
                cpu_s = time.process_time() - t0
                row.update(case=case, coupling=coupling, cpu_s=round(cpu_s, 2),
                           cpu_ms_per_step=round(1e3 * cpu_s / row["steps"], 3), **kw, **steady)  # fmt: skip
                rows.append(row)
                print(json.dumps(row), flush=True)
            if case == "cylinder20" and len(rows) == 3:
                from validation_summary import observed_order  # Richardson over three spacings of any ratios

                hs = [r["h"] for r in rows]
                orders = {k: observed_order([r[k] for r in rows], hs)
                          for k in ("cd", "wall_vorticity_fit_rms", "wall_vorticity_rms", "vorticity_rms_0.25d")}
                print(json.dumps({"case": case, "coupling": coupling, "orders": orders, **kw}), flush=True)
            if case in ("galilean", "cylinder20"):
                continue
            hs = [r["h"] for r in rows]
            orders = {"velocity": af.observed_order(hs, [r["error"] for r in rows])}
            if case == "couette":
                ex = rows[0]["torque_exact"]
                orders["torque_inner"] = af.observed_order(hs, [abs(-r["torque_inner"] - ex) for r in rows])
                orders["torque_outer"] = af.observed_order(hs, [abs(r["torque_outer"] - ex) for r in rows])
                orders["torque_mismatch"] = [abs(r["torque_inner"] + r["torque_outer"]) / ex for r in rows]
                orders["cv_torque_gap"] = af.observed_order(hs, [abs(-r["cv_gap"] - ex) for r in rows])
                orders["cv_torque_mismatch"] = [abs(r["cv_inner"] + r["cv_outer"]) / ex for r in rows]
            else:
                ex = rows[0]["wall_shear_exact"]
                orders["wall_shear"] = af.observed_order(hs, [abs(r["wall_shear"] - ex) for r in rows])
                orders["wall_shear_faces"] = af.observed_order(
                    hs, [max(abs(f - ex) for f in r["wall_shear_faces"]) for r in rows])  # the worse face's
            print(json.dumps({"case": case, "coupling": coupling, "orders": orders}), flush=True)


if __name__ == "__main__":
    main()
