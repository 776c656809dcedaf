"""What writing outputs adds to the run time of a scene (default: the built-in taylor-green, 64^2, t = 0.2).

    python benchmarks/output_overhead.py --device cpu [--repeats 3] [--scene taylor-green] [--set KEY=VALUE ...]

Times the same run three ways, interleaved, each after an untimed warm-up (kernels compiled, modules imported):

    none      Simulation.run() and diagnostics.h5 at the end (the run without output)
    default   the outputs at the scene's default cadence (warp_rsph.outputs.Outputs: fields.h5 + fields.xdmf every
              output.fields_every steps and at the end, diagnostics.h5, the final checkpoint)
    +usd      default plus USD frames of every particle every --usd-every steps

Prints the median wall seconds of each run (stepping and writing, not the construction of the Simulation), its
difference to ``none``, and the seconds spent inside the writers against the seconds spent stepping, measured
within the same run: on a shared machine the run-to-run noise of the wall time can exceed the overhead itself.
"""

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import warp as wp

import warp_rsph as wr
from warp_rsph.io.hdf5 import write_diagnostics
from warp_rsph.outputs import Outputs, run_attrs


def one_run(scene: wr.Scene, device: str, mode: str, folder: Path) -> tuple[float, float, float, float]:
    """(wall seconds of the run with its writing, seconds stepping, seconds writing outputs, CPU seconds of this
    process for the run: less sensitive than wall time to other processes on a shared CPU)."""
    sim = wr.Simulation(scene, device=device)
    folder.mkdir(parents=True)
    wp.synchronize_device(sim.device)
    t0, c0 = time.perf_counter(), time.process_time()
    if mode == "none":
        sim.run()
        t1 = time.perf_counter()
        write_diagnostics(folder / "diagnostics.h5", sim.history_arrays(), attrs=run_attrs(sim))
        writing = time.perf_counter() - t1
    else:
        outputs = Outputs(sim, folder)
        sim.run(outputs=outputs)
        outputs.finish(sim)
        writing = outputs.output_time
    wp.synchronize_device(sim.device)
    return time.perf_counter() - t0, sim.wall_time, writing, time.process_time() - c0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--scene", default="taylor-green")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--usd-every", type=int, default=100)
    args = p.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    scene = wr.load_scene(args.scene)
    if args.set:
        scene = scene.replace(**dict(wr.parse_override(s) for s in args.set))
    modes = {"none": scene, "default": scene, "+usd": scene.replace(**{"output.usd_every": args.usd_every})}
    samples = {m: [] for m in modes}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats + 1):
            order = list(modes.items()) if r % 2 else list(modes.items())[::-1]  # alternate, against drifts
            for mode, sc in order:
                folder = Path(tmp) / f"{mode}-{r}"
                t = one_run(sc, args.device, mode, folder)
                if r > 0:  # r = 0 warms up
                    samples[mode].append(t)
                    print(f"  repeat {r} {mode:8s} {t[0]:.3f} s (stepping {t[1]:.3f} s, writing {t[2]:.3f} s, "
                          f"CPU {t[3]:.3f} s)", flush=True)  # fmt: skip
    sim = wr.Simulation(scene, device=args.device)
    o = scene.output
    print(f"\n{args.scene} {'x'.join(map(str, scene.domain.cells))}, t_end = {scene.time.t_end:g}, "
          f"{round(scene.time.t_end / sim.dt)} steps, on {sim.device} ({sim.device.name}, {sim.precision}); "
          f"fields_every = {o.fields_every}, diagnostics_every = {o.diagnostics_every}, "
          f"checkpoint at the end; +usd: usd_every = {args.usd_every}; median of {args.repeats}")  # fmt: skip
    print("| outputs | run wall s (median, min-max) | vs none | run CPU s (median) | vs none | writing s (median) "
          "| writing / stepping |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    base = statistics.median(t[0] for t in samples["none"])
    base_cpu = statistics.median(t[3] for t in samples["none"])
    for mode, ts in samples.items():
        wall = [t[0] for t in ts]
        med = statistics.median(wall)
        cpu = statistics.median(t[3] for t in ts)
        write = statistics.median(t[2] for t in ts)
        share = statistics.median(t[2] / t[1] for t in ts)
        print(f"| {mode} | {med:.3f} ({min(wall):.3f}-{max(wall):.3f}) | {100.0 * (med / base - 1.0):+.1f}% "
              f"| {cpu:.3f} | {100.0 * (cpu / base_cpu - 1.0):+.1f}% | {write:.3f} | {100.0 * share:.1f}% |")


if __name__ == "__main__":
    main()
