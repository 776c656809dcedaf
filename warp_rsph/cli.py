"""Command line: ``warp-rsph run | scenes | bench | info``.

    warp-rsph run                                  # built-in 2D Taylor-Green vortex, error vs exact
    warp-rsph run taylor-green-3d --device cuda:0 --out runs/tg3d --t-end 0.5
    warp-rsph run my_scene.toml --set domain.cells=[128,128] --set time.integrator=rk4
"""

import argparse
import json
import sys
from pathlib import Path

from .scene import SceneError, builtin_scenes, load_scene, parse_override


def _cmd_run(args: argparse.Namespace) -> int:

    from .io.hdf5 import write_diagnostics
    from .simulation import Simulation, taylor_green_error

    scene = load_scene(args.scene)
    overrides = dict(parse_override(s) for s in args.set or [])
    if args.precision:
        overrides["numerics.precision"] = args.precision
    if args.t_end is not None:
        overrides["time.t_end"] = args.t_end
    if overrides:
        scene = scene.replace(**overrides)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise SceneError(f"--out {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)

    sim = Simulation(scene, device=args.device)
    t_end = scene.time.t_end
    say = (lambda *a: None) if args.quiet else print
    steps = max(0, round(t_end / sim.dt))
    say(f"scene {scene.name}: {scene.domain.dim}D, {scene.domain.particle_count:,} particles, dt = {sim.dt:.4g}, "
        f"{steps} steps to t = {t_end:g} on {sim.device} ({sim.precision}, {scene.time.integrator})")  # fmt: skip
    sim.run(t_end, progress=not args.quiet and sys.stderr.isatty())
    hist = sim.history_arrays()
    attrs = {
        "scene": scene.model_dump(mode="json"),
        "warp_rsph_version": __import__("warp_rsph").__version__,
        "device": str(sim.device),
        "precision": sim.precision,
        "dt": sim.dt,
    }
    path = write_diagnostics(out / "diagnostics.h5", hist, attrs=attrs)
    rate = scene.domain.particle_count * sim.step_count / max(sim.wall_time, 1e-12)
    m0, m1 = hist["mass"][0], hist["mass"][-1]
    say(f"t = {sim.time:.6g} after {sim.step_count} steps in {sim.wall_time:.2f} s ({rate:.3e} particle-updates/s)")
    say(f"mass drift {(m1 - m0) / m0:.3e}; kinetic energy {hist['kinetic_energy'][0]:.6g} -> "
        f"{hist['kinetic_energy'][-1]:.6g}; max |u| {hist['max_speed'][-1]:.6g}")  # fmt: skip
    if scene.initial.kind == "taylor-green":
        err = taylor_green_error(sim)
        print(f"Taylor-Green L1 error of |u| against the exact solution: {err:.4e}")
    say(f"wrote {path}")
    return 0


def _cmd_scenes(args: argparse.Namespace) -> int:
    for name in builtin_scenes():
        s = load_scene(name)
        d = s.domain
        print(f"{name:20s} {d.dim}D {'x'.join(map(str, d.cells))}  Re={s.fluid.reynolds:g} Mach={s.fluid.mach:g} "
              f"t_end={s.time.t_end:g} {s.time.integrator}")  # fmt: skip
        if args.verbose:
            print(json.dumps(s.model_dump(mode="json"), indent=2))
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from . import bench

    bench.main(args)
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    import warp as wp

    wp.init()
    print(f"warp-rsph {__import__('warp_rsph').__version__}, warp {wp.__version__}")
    for d in wp.get_devices():
        print(f"  {d.alias}: {d.name}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="warp-rsph", description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run a scene (default: the built-in 2D Taylor-Green vortex)")
    r.add_argument("scene", nargs="?", default="taylor-green", help="a scene TOML file or a built-in scene name")
    r.add_argument("--device", default=None, help="cpu or cuda:N (default: Warp's preferred device)")
    r.add_argument("--out", default="warp-rsph-out", help="output folder (diagnostics.h5); default ./warp-rsph-out")
    r.add_argument("--t-end", type=float, default=None, help="end time (default: the scene's time.t_end)")
    r.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scene field (TOML value)")
    r.add_argument("--precision", choices=["float32", "float64"], default=None)
    r.add_argument("--quiet", action="store_true")
    r.set_defaults(func=_cmd_run)

    s = sub.add_parser("scenes", help="list the built-in scenes")
    s.add_argument("--verbose", "-v", action="store_true", help="print every field")
    s.set_defaults(func=_cmd_scenes)

    b = sub.add_parser("bench", help="particle-updates per second of a full step")
    from .bench import add_arguments

    add_arguments(b)
    b.set_defaults(func=_cmd_bench)

    i = sub.add_parser("info", help="versions and devices")
    i.set_defaults(func=_cmd_info)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no per-module compile lines on the terminal
    try:
        return args.func(args)
    except SceneError as err:
        print(f"warp-rsph: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("warp-rsph: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
