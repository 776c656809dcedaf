"""Weak and strong scaling over MPI ranks (warp_rsph/distributed.py): time per step against the rank count.

    python benchmarks/scaling_mpi.py --ranks 1 2 --cells 128 128 --steps 20             # CPU ranks, one machine
    python benchmarks/scaling_mpi.py --ranks 1 2 4 8 --device cuda --cells 512 512      # one GPU per rank

The driver starts ``mpiexec -n R`` (this environment's, from the mpich wheel) for every rank count R and mode:

* strong: the same lattice (``--cells``) over R ranks;
* weak:   ``--cells`` per rank, stacked along the decomposed (last) axis: R times the particles.

Each run compiles and warms up, then times ``--steps`` steps (the slowest rank's wall time, median of
``--repeats``). ``--device cuda`` maps rank r to ``cuda:{r % gpu_count}``. The table gives ranks, particles,
ms per step, particle-updates/s and the efficiency per doubling of the ranks: strong t(R/2) / (2 t(R)), weak
t(R/2) / t(R) (1 is perfect). ``--json`` appends one line per run.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time


def worker(args) -> None:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    import warp_rsph as wr
    from warp_rsph.distributed import launched_size, rank_device, world

    comm = world() if launched_size() > 1 else None
    rank, size = (comm.Get_rank(), comm.Get_size()) if comm is not None else (0, 1)
    base = wr.load_scene(args.scene).replace(**{"domain.cells": list(args.cells)})
    cells, lengths = list(args.cells), list(base.domain.lengths)
    if args.mode == "weak":  # stack the per-rank lattice along the decomposed axis (same spacing)
        cells[-1] *= size
        lengths[-1] *= size
    scene = base.replace(**{"domain.cells": cells, "domain.length": lengths, "output.guard_every": None})
    device = rank_device(args.device, rank)
    sim = wr.Simulation(scene, device=device, precision=args.precision, comm=comm)
    sim.step(2)  # compile and warm up
    samples = []
    for _ in range(args.repeats):
        if comm is not None:
            comm.Barrier()
        t0 = time.perf_counter()
        sim.step(args.steps)
        if comm is not None:
            comm.Barrier()
        elapsed = (time.perf_counter() - t0) / args.steps
        if comm is not None:
            elapsed = comm.allreduce(elapsed, op=__import__("mpi4py").MPI.MAX)
        samples.append(elapsed)
    if rank == 0:
        row = {"mode": args.mode, "ranks": size, "cells": cells, "particles": scene.domain.particle_count,
               "device": str(sim.device), "precision": sim.precision, "steps": args.steps,
               "s_per_step": statistics.median(samples)}  # fmt: skip
        print("RESULT " + json.dumps(row), flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--modes", nargs="+", choices=["strong", "weak"], default=["strong", "weak"])
    p.add_argument("--scene", default="taylor-green")
    p.add_argument("--cells", type=int, nargs="+", default=[128, 128], help="strong: the lattice; weak: per rank")
    p.add_argument("--device", default="cpu", help="cpu, or cuda (rank r on cuda:{r %% gpu_count})")
    p.add_argument("--precision", default=None)
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--json", default=None, help="append the rows to this JSON-lines file")
    p.add_argument("--mode", default="strong", help=argparse.SUPPRESS)  # worker only
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        worker(args)
        return

    from warp_rsph.distributed import mpiexec_path

    mpiexec = mpiexec_path()
    rows = []
    for mode in args.modes:
        for r in args.ranks:
            cmd = [mpiexec, "-n", str(r), sys.executable, os.path.abspath(__file__), "--worker", "--mode", mode,
                   "--scene", args.scene, "--cells", *map(str, args.cells), "--device", args.device,
                   "--steps", str(args.steps), "--repeats", str(args.repeats)]  # fmt: skip
            if args.precision:
                cmd += ["--precision", args.precision]
            res = subprocess.run(cmd, capture_output=True, text=True)
            lines = [ln for ln in res.stdout.splitlines() if ln.startswith("RESULT ")]
            if res.returncode != 0 or not lines:
                sys.exit(f"{mode} with {r} ranks failed:\n{res.stderr[-3000:]}")
            rows.append(json.loads(lines[-1][len("RESULT ") :]))
            print(f"  {mode} {r} ranks: {rows[-1]['s_per_step'] * 1e3:.2f} ms/step", file=sys.stderr)
    print(f"{'mode':6s} {'ranks':>5s} {'particles':>10s} {'ms/step':>9s} {'updates/s':>10s} {'eff/doubling':>12s}")
    for row in rows:
        prev = next((q for q in rows if q["mode"] == row["mode"] and 2 * q["ranks"] == row["ranks"]), None)
        eff = ""
        if prev is not None:
            ratio = prev["s_per_step"] / row["s_per_step"]
            eff = f"{(ratio / 2.0 if row['mode'] == 'strong' else ratio):.2f}"
        rate = row["particles"] / row["s_per_step"]
        print(f"{row['mode']:6s} {row['ranks']:5d} {row['particles']:10,d} {row['s_per_step'] * 1e3:9.2f} "
              f"{rate:10.3e} {eff:>12s}")  # fmt: skip
    if args.json:
        with open(args.json, "a") as f:
            for row in rows:
                f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
