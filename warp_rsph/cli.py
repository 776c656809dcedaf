"""Command line: ``warp-rsph run | scenes | plot | bench | info``.

    warp-rsph run                                  # built-in 2D Taylor-Green vortex, error vs exact
    warp-rsph run taylor-green-3d --device cuda:0 --out runs/tg3d --t-end 0.5
    warp-rsph run my_scene.toml --set domain.cells=[128,128] --set time.integrator=rk4
    warp-rsph run --restart runs/tg3d --t-end 1.0  # continue a run from its latest checkpoint
    warp-rsph plot runs/tg3d                       # PNGs of the diagnostics and the last vorticity frame
"""

import argparse
import json
import sys
import warnings
from pathlib import Path


class CliError(Exception):
    """Bad command-line input; printed as one line, exit status 2."""


def _prepare_out(out: Path, overwrite: bool, *, continuing: bool = False):
    """Take the lock of an output folder that is new, empty, the run being continued, or whose outputs --overwrite
    replaces (only the files a run writes: anything else in it stays); returns the lock
    (:class:`~warp_rsph.io.files.RunLock`), held for the run's life."""
    from .io.files import RunLock
    from .outputs import folder_is_empty, remove_outputs

    if out.exists() and not out.is_dir():
        raise CliError(f"--out {out} exists and is not a folder")
    busy = not continuing and out.is_dir() and not folder_is_empty(out)
    if busy and not overwrite:  # refused before the lock file is made: the folder is left as it was
        raise CliError(f"output folder {out} exists and is not empty; pass --overwrite to replace its outputs or "
                       f"choose another --out")  # fmt: skip
    lock = RunLock(out)  # before anything is removed: a folder another run is writing is refused
    try:
        if busy:
            remove_outputs(out)
    except BaseException:
        lock.release()
        raise
    return lock


def _cmd_run(args: argparse.Namespace) -> int:
    from .scene import StabilityWarning, UnsafeSceneWarning

    previous = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, (UnsafeSceneWarning, StabilityWarning)):  # one line per limit the scene exceeds
            print(f"warp-rsph: warning: {message}", file=sys.stderr)
        else:
            previous(message, category, filename, lineno, file, line)

    with warnings.catch_warnings():
        warnings.simplefilter("always", UnsafeSceneWarning)
        warnings.simplefilter("always", StabilityWarning)
        warnings.showwarning = show
        return _run(args)


def _relaunch(args: argparse.Namespace) -> int:
    """``--ranks N`` outside MPI: run this same command under this environment's ``mpiexec -n N``."""
    import subprocess

    from .distributed import mpiexec_path

    cmd = [mpiexec_path(), "-n", str(args.ranks), sys.executable, "-m", "warp_rsph.cli", *args.argv]
    return subprocess.call(cmd)


def _run(args: argparse.Namespace) -> int:
    from .distributed import launched_size

    size = launched_size()
    if args.ranks is not None and args.ranks < 1:
        raise CliError(f"--ranks must be at least 1, got {args.ranks}")
    if args.ranks is not None and args.ranks > 1 and size == 1:
        return _relaunch(args)
    if args.ranks is not None and size > 1 and args.ranks != size:
        raise CliError(f"--ranks {args.ranks} under an MPI launch of {size} ranks")
    comm = None
    if size > 1:
        from .distributed import rank_device, world

        if args.restart is not None:
            raise CliError("--restart continues a run on one rank only: drop --ranks / mpiexec (the checkpoint of "
                           "a run over several ranks holds the whole lattice)")  # fmt: skip
        comm = world()
        args.device = rank_device(args.device, comm.Get_rank())
    return _run_ranks(args, comm)


def _run_ranks(args: argparse.Namespace, comm) -> int:
    from .scene import load_scene, parse_override, scene_from_dict
    from .simulation import Simulation

    root = comm is None or comm.Get_rank() == 0
    overrides = dict(parse_override(s) for s in args.set or [])
    if args.precision:
        overrides["numerics.precision"] = args.precision
    if args.t_end is not None:
        overrides["time.t_end"] = args.t_end
    restart_step = None
    if args.branch and args.restart is None:
        raise CliError("--branch needs --restart CHECKPOINT (the state to start from)")
    if args.restart is not None:
        from .io.checkpoint import load_checkpoint, restore_simulation

        if args.scene is not None:
            raise CliError("give a scene or --restart, not both (a continued run keeps the scene of its checkpoint)")
        ck = load_checkpoint(args.restart)
        if args.precision and args.precision != ck.precision:
            raise CliError(f"--precision {args.precision}: the checkpoint {ck.path} holds a {ck.precision} run")
        overrides.pop("numerics.precision", None)
        run_dir = ck.path.parent.parent if ck.path.parent.name == "checkpoints" else ck.path.parent
        out = Path(args.out) if args.out else run_dir
        continuing = out.resolve() == run_dir.resolve()
        if args.branch and continuing:
            raise CliError(f"--branch starts a different run: give it its own --out (not {run_dir})")
        sim = restore_simulation(ck, device=args.device, overrides=overrides, unsafe=args.unsafe,
                                 branch=args.branch)  # fmt: skip
        scene = sim.scene
        if args.t_end is not None and args.t_end < sim.time:
            raise CliError(f"--t-end {args.t_end:g} is before the checkpoint's time {sim.time:.6g} (step "
                           f"{sim.step_count}): give a later end time")  # fmt: skip
        lock = _prepare_out(out, args.overwrite, continuing=continuing)
        restart_step = sim.step_count if continuing else None
        if args.branch:  # its exact Taylor-Green solution starts from the checkpoint's run at the checkpoint's time
            args.branch_from = (scene_from_dict(ck.scene), ck.time)
    else:
        scene = load_scene(args.scene or "taylor-green")
        if overrides:
            scene = scene.replace(**overrides)
        out = Path(args.out or "warp-rsph-out")
        sim = Simulation(scene, device=args.device, unsafe=args.unsafe, comm=comm)
        failed = None
        lock = None
        if root:  # rank 0 writes the outputs; the other ranks learn whether it could prepare the folder
            try:
                lock = _prepare_out(out, args.overwrite)
            except (CliError, OSError) as err:
                failed = err
        if comm is not None:
            message = comm.bcast(None if failed is None else str(failed), root=0)
            if message is not None and failed is None:
                failed = CliError(message)
        if failed is not None:
            raise failed
    try:
        return _run_in(args, comm, sim, scene, out, restart_step, lock)
    finally:
        if lock is not None:
            lock.release()


def announce_compilation(say) -> None:
    """Say once, before Warp compiles the first kernel that is not in its cache, that the first run compiles (a minute
    or more on the CPU) and later ones load the kernels from the cache; nothing when every kernel is cached."""
    import os

    from warp._src import context  # Warp's module loader

    module = getattr(context, "Module", None)
    real = getattr(module, "_compile", None)
    if real is None or getattr(real, "announces", False):
        return

    def compile_announced(self, device, module_dir, output_name, *rest, **kwargs):
        if not os.path.exists(os.path.join(module_dir, output_name)):
            module._compile = real
            say("warp-rsph: compiling kernels (first run only: Warp caches them, later runs start in seconds)")
        return real(self, device, module_dir, output_name, *rest, **kwargs)

    compile_announced.announces = True
    module._compile = compile_announced


def _run_in(args: argparse.Namespace, comm, sim, scene, out: Path, restart_step: int | None, lock) -> int:
    """The run itself, in its prepared and locked folder ``out``; returns the exit status."""
    from .guard import BlowUpError
    from .io.files import OutputError
    from .outputs import GatheredOutputs, Outputs, StopOnInterrupt
    from .simulation import taylor_green_error

    root = comm is None or comm.Get_rank() == 0
    t_end = scene.time.t_end
    say = (lambda *a, **k: None) if args.quiet or not root else print
    steps = max(0, sim.steps_to(t_end) - sim.step_count)
    start = f"from step {sim.step_count} (t = {sim.time:.6g}) " if args.restart else ""
    where = f"{comm.Get_size()} ranks ({sim.device} on rank 0)" if comm is not None else str(sim.device)
    say(f"scene {scene.name}: {scene.domain.dim}D, {scene.domain.particle_count:,} particles, dt = {sim.dt:.4g}, "
        f"{start}{steps} steps to t = {t_end:g} on {where} "
        f"({sim.precision}, {scene.time.integrator})")  # fmt: skip
    show_bar = not args.quiet and sys.stderr.isatty() and root
    if not args.quiet and root:
        announce_compilation(lambda msg: print(msg, file=sys.stderr, flush=True))
    try:
        with StopOnInterrupt(lambda msg: print(msg, file=sys.stderr)) as interrupt:
            # a fresh folder (also for a restart elsewhere) starts its files with a frame of the current state
            if comm is not None:  # rank 0 writes one set of files from the gathered state
                outputs = GatheredOutputs(sim, out, restart_step=restart_step, progress=show_bar, interrupt=interrupt,
                                          lock=lock)  # fmt: skip
            else:
                outputs = Outputs(sim, out, restart_step=restart_step, progress=show_bar, interrupt=interrupt,
                                  lock=lock)  # fmt: skip
            sim.run(t_end, outputs=outputs)
    except OutputError as err:  # a full disk: stop, keep what is written, try to checkpoint the current state
        if "outputs" not in locals():
            raise
        try:
            path = outputs.finish(sim)
        except OutputError:
            path = outputs.checkpoints.latest if outputs.checkpoints is not None else None
        print(f"warp-rsph: error: {err}; stopped at step {sim.step_count} (t = {sim.time:.6g}); latest checkpoint "
              f"{path}; make room, then continue with warp-rsph run --restart {out}", file=sys.stderr)  # fmt: skip
        return 1
    except BlowUpError as err:  # the simulation holds the last good state: write it as a checkpoint
        if "outputs" not in locals():  # the starting state fails the guard: nothing is written
            print(f"warp-rsph: error: {err}", file=sys.stderr)
            return 3
        err.checkpoint = outputs.finish(sim, checkpoint=err.last_good_step is not None)
        if err.checkpoint is None:
            latest = outputs.checkpoints.latest if outputs.checkpoints is not None else None
            print(f"warp-rsph: error: {err}; latest checkpoint (not checked): {latest}", file=sys.stderr)
        else:
            print(f"warp-rsph: error: {err}", file=sys.stderr)
        return 3
    if outputs.stop_requested:
        import signal

        path = outputs.finish(sim)
        how = "terminated (SIGTERM)" if interrupt.signal == signal.SIGTERM else "stopped"
        print(f"warp-rsph: {how} at step {sim.step_count} (t = {sim.time:.6g}); checkpoint {path}; continue with "
              f"warp-rsph run --restart {out}", file=sys.stderr)  # fmt: skip
        return 143 if interrupt.signal == signal.SIGTERM else 130
    path = outputs.finish(sim)
    if not root:
        return 0
    if comm is not None:
        sim = outputs.view  # the whole lattice, gathered on rank 0
    hist = sim.history_arrays()
    rate = scene.domain.particle_count * sim.step_count / max(sim.wall_time, 1e-12)
    m0, m1 = hist["mass"][0], hist["mass"][-1]
    say(f"t = {sim.time:.6g} after {sim.step_count} steps in {sim.wall_time:.2f} s ({rate:.3e} particle-updates/s); "
        f"outputs {outputs.output_time:.2f} s")  # fmt: skip
    say(f"mass drift {(m1 - m0) / m0:.3e}; kinetic energy {hist['kinetic_energy'][0]:.6g} -> "
        f"{hist['kinetic_energy'][-1]:.6g}; max |u| {hist['max_speed'][-1]:.6g}")  # fmt: skip
    if scene.initial.kind == "taylor-green" and not scene.bodies and scene.boundaries.x == "periodic":
        err = taylor_green_error(sim, start=getattr(args, "branch_from", None))
        say(f"Taylor-Green L1 error of |u| against the exact solution: {err:.4e}")
    say(f"wrote {out / 'diagnostics.h5'}" + (f", {out / 'fields.h5'}" if outputs.fields else "")
        + (f", {out / 'stage.usda'}" if outputs.usd else "") + f"; checkpoint {path}")  # fmt: skip
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from .plot import PlotError, plot_run

    try:
        written = plot_run(Path(args.out), Path(args.to) if args.to else None)
    except PlotError as err:
        raise CliError(str(err)) from None
    for p in written:
        print(f"wrote {p}")
    return 0


def _cmd_scenes(args: argparse.Namespace) -> int:
    from .scene import builtin_scenes, load_scene

    if args.dump is not None:  # a template to edit: the built-in file as shipped, comments and all
        from .scene import _builtin_text

        if args.dump not in builtin_scenes():
            raise CliError(f"--dump {args.dump}: not a built-in scene ({', '.join(builtin_scenes())})")
        sys.stdout.write(_builtin_text(args.dump))
        return 0
    for name in builtin_scenes():
        s = load_scene(name)
        d = s.domain
        print(f"{name:20s} {d.dim}D {'x'.join(map(str, d.cells))}  Re={s.fluid.reynolds:g} Mach={s.fluid.mach:g} "
              f"t_end={s.time.t_end:g} {s.time.integrator}")  # fmt: skip
        for line in _scene_description(name):
            print(f"    {line}")
        if args.verbose:
            print(json.dumps(s.model_dump(mode="json"), indent=2))
    return 0


def _scene_description(name: str) -> list[str]:
    """The leading comment lines of a built-in scene's TOML file."""
    from .scene import _builtin_text

    lines = []
    for line in _builtin_text(name).splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("#").strip())
    return lines


def _cmd_bench(args: argparse.Namespace) -> int:
    from . import bench

    bench.main(args)
    return 1 if getattr(args, "baseline_failed", False) else 0


def _cmd_study(args: argparse.Namespace) -> int:
    from . import study

    return study.main(args)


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
    r.add_argument("scene", nargs="?", default=None,
                   help="a scene TOML file or a built-in scene name (default: taylor-green)")  # fmt: skip
    r.add_argument("--device", default=None, help="cpu or cuda:N (default: Warp's preferred device)")
    r.add_argument("--out", default=None,
                   help="output folder (default: ./warp-rsph-out, or the run folder of --restart)")  # fmt: skip
    r.add_argument("--overwrite", action="store_true", help="replace the outputs in an existing output folder")
    r.add_argument("--restart", metavar="CHECKPOINT", default=None,
                   help="continue from a checkpoint file, or the latest one of a run folder")  # fmt: skip
    r.add_argument("--branch", action="store_true",
                   help="with --restart: start a different run from the checkpoint's state, where --set may change "
                        "any key but domain.*, numerics.precision and time.dt (e.g. switch on a filter); needs its "
                        "own --out")  # fmt: skip
    r.add_argument("--t-end", type=float, default=None, help="end time (default: the scene's time.t_end)")
    r.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scene field (TOML value)")
    r.add_argument("--precision", choices=["float32", "float64"], default=None)
    r.add_argument("--quiet", action="store_true", help="no progress bar and no report (errors still print)")
    r.add_argument("--ranks", type=int, default=None, metavar="N",
                   help="run over N MPI ranks (slabs of the lattice): re-launches itself under this environment's "
                        "mpiexec -n N; 'mpiexec -n N warp-rsph run ...' does the same. With --device cuda, rank r "
                        "uses cuda:{r %% gpu_count}")  # fmt: skip
    r.add_argument("--unsafe", action="store_true",
                   help="run a scene beyond its stability or model limits (Mach > 0.5, dt above the stable limit, "
                        "...) with a warning for each, instead of refusing it")  # fmt: skip
    r.set_defaults(func=_cmd_run)

    pl = sub.add_parser("plot", help="PNGs of energy, mass, force coefficients and the last vorticity frame")
    pl.add_argument("out", help="a run's output folder")
    pl.add_argument("--to", default=None, help="folder for the PNGs (default: OUT/plots)")
    pl.set_defaults(func=_cmd_plot)

    s = sub.add_parser("scenes", help="list and describe the built-in scenes")
    s.add_argument("--verbose", "-v", action="store_true", help="print every field")
    s.add_argument("--dump", metavar="NAME", default=None,
                   help="print the built-in scene NAME as TOML, a template to edit: "
                        "warp-rsph scenes --dump cylinder > my.toml; warp-rsph run my.toml")  # fmt: skip
    s.set_defaults(func=_cmd_scenes)

    b = sub.add_parser("bench", help="particle-updates per second of a full step (periodic Taylor-Green, or "
                                     "--scene NAME)")
    from .bench import add_arguments

    add_arguments(b)
    b.set_defaults(func=_cmd_bench)

    st = sub.add_parser("study", help="accuracy against cost: error and wall time of sweeps of the accuracy knobs")
    from .study import add_arguments as add_study_arguments

    add_study_arguments(st)
    st.set_defaults(func=_cmd_study)

    i = sub.add_parser("info", help="versions and devices")
    i.set_defaults(func=_cmd_info)
    return p


def main(argv: list[str] | None = None) -> int:
    """The command line; returns the exit status: 0 done, 1 an output could not be written (full disk), 2 bad
    input or a refusal (one line naming the field or file), 3 a blow-up, 130 Ctrl-C, 143 SIGTERM."""
    try:
        args = build_parser().parse_args(argv)
        args.argv = list(sys.argv[1:] if argv is None else argv)  # for --ranks, which re-launches the command
        from .scripts import init_warp

        init_warp()  # no banner, per-module compile lines or notice of a missing CUDA driver on the terminal
        from .io.checkpoint import CheckpointError
        from .io.files import OutputError, OutputInUse
        from .scene import SceneError

        try:
            return args.func(args)
        except (SceneError, CliError, CheckpointError, OutputInUse) as err:
            from .distributed import launched_rank

            if launched_rank() == 0:  # every rank of an MPI launch finds the same bad input: one line, from rank 0
                print(f"warp-rsph: error: {err}", file=sys.stderr)
            return 2
        except OutputError as err:
            print(f"warp-rsph: error: {err}", file=sys.stderr)
            return 1
        except OSError as err:
            where = f" ({err.filename})" if err.filename and str(err.filename) not in str(err) else ""
            print(f"warp-rsph: error: {err}{where}", file=sys.stderr)
            return 1
    except KeyboardInterrupt:
        import signal

        signal.signal(signal.SIGINT, signal.SIG_IGN)  # the exit status stays 130 while the interpreter shuts down
        print("warp-rsph: interrupted", file=sys.stderr)
        return 130


def console() -> None:
    """The ``warp-rsph`` command: exit with :func:`main`'s status. After a Ctrl-C (status 130: every file is
    written and closed by then) it exits at once, so that the interpreter's shutdown cannot turn an interrupt
    that arrived while a module was loading into a death by SIGINT."""
    code = main()
    if code == 130:
        import os

        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    sys.exit(code)


if __name__ == "__main__":
    console()
