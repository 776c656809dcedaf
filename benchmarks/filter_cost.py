"""Cost of the remeshing filter (effects.filter_every) and of its body-masked form (effects.filter_body_band).

Times, on the Re = 100 cylinder scene's lattice, the remeshing alone (scatter + finalisation) unfiltered, with the
plain filter and with the masked one (orders 2 and 4), and one full step, each the median of repeats in one process;
prints milliseconds, particle-updates per second and the ratio to the unfiltered remeshing, and what a filter every
N steps adds to the step.

    python benchmarks/filter_cost.py --device cuda:0 --cells 384 192 --every 100
"""

import argparse

import warp as wp

import warp_rsph as wr
from warp_rsph.bench import time_call


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default=None)
    p.add_argument("--cells", type=int, nargs=2, default=[384, 192])
    p.add_argument("--every", type=int, default=100, help="steps between filters, for the amortised cost")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--inner", type=int, default=5)
    p.add_argument("--precision", default="float32")
    a = p.parse_args()
    wp.config.quiet = True
    rows = []
    base = None
    for name, fx in (("unfiltered", {}), ("filter, order 2", {}), ("masked, order 2", {"filter_body_band": 2.0}),
                     ("filter, order 4", {"filter_order": 4}),
                     ("masked, order 4", {"filter_order": 4, "filter_body_band": 2.0})):  # fmt: skip
        over = {"domain.cells": a.cells, "time.dt": None, "effects.filter_every": a.every}
        over.update({f"effects.{k}": v for k, v in fx.items()})
        sim = wr.Simulation(wr.load_scene("cylinder").replace(**over), device=a.device, precision=a.precision)
        sim.step(2)
        filtered = name != "unfiltered"
        t = time_call(lambda s=sim, f=filtered: s.solver.remesh(filtered=f), sim.device, a.repeats, a.inner)
        if base is None:
            base = t
            step = time_call(lambda s=sim: s.solver.step(s.dt), sim.device, a.repeats, 1)
        rows.append((name, t))
        count = sim.state.count
    print(f"device {wp.get_device(a.device)} ({wp.get_device(a.device).name}), {a.precision}, "
          f"{count:,} particles; one unfiltered step {1e3 * step:.2f} ms")
    print(f"| remeshing | ms | particle-updates/s | vs unfiltered | + per step at every {a.every} |")
    print("|---|---:|---:|---:|---:|")
    for name, t in rows:
        extra = (t - base) / a.every / step
        print(f"| {name} | {1e3 * t:.3f} | {count / t:.3e} | {t / base:.2f} | {100 * extra:+.2f}% |")


if __name__ == "__main__":
    main()
