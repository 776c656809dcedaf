"""Where a run's total mass changes: the change across each solver phase, summed over a number of steps.

Wraps the solver's phases (RK stage updates, IB forcing, unfiltered and filtered remeshing, the level-set reset
with its ghost densities, the carried ghosts of numerics.ghost_remesh, the open boundaries) and adds up the change of
the total mass across each, relative to the initial mass. The phases' sum equals the run's drift, so the table says
which phase drifts.

    python benchmarks/mass_budget.py --scene swimmer-2d --steps 1000 --set domain.cells=[128,64] \
        --set domain.length=[2.0,1.0] --set bodies.0.center=[1.0,0.5] [--set effects.filter_body_band=2.0]

It reads the totals after every phase (a device reduction and a host read each), so it is a CPU/diagnostic
tool, not a timing.
"""

import argparse
import collections

import warp_rsph as wr
from warp_rsph.scene import load_scene, parse_override


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="swimmer-2d")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    scene = load_scene(args.scene).replace(**dict(parse_override(s) for s in args.set))
    sim = wr.Simulation(scene, device=args.device, graph=False)
    sv = sim.solver
    change = collections.defaultdict(float)

    def mass() -> float:
        return sim.totals()["mass"]

    def wrap(obj, name: str, key_of=lambda kw: None) -> None:
        inner = getattr(obj, name)

        def wrapped(*a, **kw):
            m0 = mass()
            r = inner(*a, **kw)
            change[key_of(kw) or name] += mass() - m0
            return r

        setattr(obj, name, wrapped)

    wrap(sv, "rk_stage_update")
    wrap(sv, "remesh", lambda kw: "remesh (filtered)" if kw.get("filtered") else "remesh")
    if sv.bodies is not None:
        wrap(sv.bodies, "apply", lambda kw: "ib forcing")
        wrap(sv.bodies, "reset_levelset", lambda kw: "reset_levelset + ghost density")
        if sv.ghost_remesh:  # the band's ghosts carried into the remeshing, and the enclosed nodes' density after it
            wrap(sv.bodies.ghost_velocities, "remesh_carry", lambda kw: "ghost_remesh carry")
            wrap(sv.bodies.ghost_velocities, "remesh_density", lambda kw: "ghost_remesh density")
    if sv.open_x is not None:
        wrap(sv.open_x, "apply", lambda kw: "open boundaries")
    m_start = mass()
    sim.step(args.steps)
    drift = (mass() - m_start) / m_start
    print(f"{scene.name}, {args.steps} steps, {sim.precision}, remesh {scene.numerics.remesh}, "
          f"filter every {scene.effects.filter_every}, body band {scene.effects.filter_body_band}, "
          f"Eq. 17 body band {scene.numerics.remesh_eq17_body_band}")
    print("| phase | relative mass change |\n|---|---|")
    for key, value in change.items():
        print(f"| {key} | {value / m_start:+.3e} |")
    print(f"| sum of the phases | {sum(change.values()) / m_start:+.3e} |\n| run (end - start) | {drift:+.3e} |")


if __name__ == "__main__":
    main()
