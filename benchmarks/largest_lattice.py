"""Largest 3D periodic lattice that runs on one device: builds the default 3D Taylor-Green scene (RK2, plain
M4', lattice neighbours; the fluid at rest, so that no host arrays are built: the step does the same work) at
each size asked for, in a fresh process each (an out-of-memory failure must not poison the next try), runs two
timed steps and prints particles, device memory in use (Warp's memory pool high-water mark), bytes per
particle and the step time.

    python benchmarks/largest_lattice.py --device cuda:0 --cells 640 800 900 960
"""

import argparse
import json
import subprocess
import sys
import time

CHILD = r"""
import json, sys, time
import warp as wp
import warp_rsph as wr
wp.config.log_level = wp.LOG_WARNING
cells, device, precision = int(sys.argv[1]), sys.argv[2], sys.argv[3]
wp.init()
d = wp.get_device(device)
scene = wr.load_scene("taylor-green-3d").replace(**{"domain.cells": [cells] * 3, "numerics.precision": precision,
                                                    "initial.kind": "rest", "output.fields_every": None,
                                                    "numerics.remesh_sums": "scatter"})  # as in docs/performance.md
t0 = time.perf_counter()
sim = wr.Simulation(scene, device=device, graph=False)
build = time.perf_counter() - t0
sim.step(1)
wp.synchronize_device(d)
t0 = time.perf_counter()
sim.step(2)
wp.synchronize_device(d)
step = (time.perf_counter() - t0) / 2
finite = sim.totals()["nonfinite"] == 0
used = wp.get_mempool_used_mem_high(d) if d.is_cuda else 0
st = sim.state
counted = sum(a.capacity for a in (st.d, st.u, st.drho0, st.eps_v)) + sim.solver.allocated_bytes()
print(json.dumps({"cells": cells, "particles": sim.state.count, "mem_high_bytes": used,
                  "bytes_per_particle": used / sim.state.count, "counted_bytes_per_particle": counted / sim.state.count,
                  "step_s": step, "build_s": build,
                  "updates_per_s": sim.state.count / step, "finite": bool(finite), "device": d.name,
                  "total_mem": getattr(d, "total_memory", 0), "precision": sim.precision}))
"""


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--cells", type=int, nargs="+", default=[640, 800, 900, 960])
    p.add_argument("--precision", default="float32")
    p.add_argument("--timeout", type=float, default=120.0)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    print("| lattice | particles | memory high-water GB | bytes/particle | counted bytes/particle | step s "
          "| particle-updates/s | result |")
    print("|---|---|---|---|---|---|---|---|")
    for n in args.cells:
        t0 = time.perf_counter()
        try:
            r = subprocess.run([sys.executable, "-c", CHILD, str(n), args.device, args.precision],
                               capture_output=True, text=True, timeout=args.timeout)
        except subprocess.TimeoutExpired:
            print(f"| {n}^3 | {n**3:,} | | | | | | timeout after {args.timeout:.0f} s |")
            continue
        lines = [s for s in r.stdout.splitlines() if s.startswith("{")]
        if r.returncode != 0 or not lines:
            err = (r.stderr.strip().splitlines() or ["?"])[-1][:120]
            print(f"| {n}^3 | {n**3:,} | | | | | | failed ({time.perf_counter() - t0:.0f} s): {err} |")
            continue
        res = json.loads(lines[-1])
        print(f"| {n}^3 | {res['particles']:,} | {res['mem_high_bytes'] / 1e9:.1f} | {res['bytes_per_particle']:.1f} "
              f"| {res['counted_bytes_per_particle']:.1f} | {res['step_s']:.3f} | {res['updates_per_s']:.3e} "
              f"| {'ok' if res['finite'] else 'non-finite'} |")
        if args.json:
            with open(args.json, "a") as f:
                f.write(json.dumps(res) + "\n")


if __name__ == "__main__":
    main()
