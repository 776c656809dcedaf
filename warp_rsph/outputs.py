"""Outputs of a run, written at their own cadences (``scene.output``): HDF5 fields, USD frames, checkpoints.

    OUT/diagnostics.h5     the diagnostics time series (rewritten with every field frame, checkpoint and at the end)
    OUT/fields.h5          field frames + the time series (layout: warp_rsph/io/hdf5.py), every fields_every steps
    OUT/fields.xdmf        XDMF sidecar of fields.h5 for ParaView
    OUT/stage.usda         USD stage (+ OUT/stage_clips/), every usd_every steps (layout: warp_rsph/io/usd.py)
    OUT/checkpoints/       step_<n>.h5 and the pointer ``latest``, every checkpoint_every steps and at the end

A run over several ranks writes the same files from rank 0 (``GatheredOutputs``).

    sim = Simulation(scene)
    outputs = Outputs(sim, "out")
    sim.run(outputs=outputs)       # outputs(sim, final) at every cadence boundary
    outputs.finish(sim)

A continued run (``restart_step``) writes into the same folder: it drops what the interrupted run wrote after
that step (field frames, USD frames, newer checkpoints) and appends from there, so the files end up as those of
an uninterrupted run.
"""

import os
import re
import signal
import sys
import time as _time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import warp as wp

from .bodies import body_mesh
from .diagnostics import surface_fields, vorticity
from .io.checkpoint import CheckpointSeries
from .io.files import LOCK_NAME, RunLock
from .io.hdf5 import FieldsWriter, write_diagnostics
from .io.usd import CLIP_FILES, UsdWriter, colormap
from .scene import SceneError, StabilityWarning, UnsafeSceneWarning
from .simulation import Simulation

OUTPUT_NAMES = ("diagnostics.h5", "fields.h5", "fields.xdmf", "stage.usda", "stage_clips", "checkpoints", "plots")
# the files a run (and ``warp-rsph plot``) writes into each of those folders: --overwrite removes these only
OUTPUT_FILES = {
    # stage.tmp.XXXXXX: USD's own temporary of stage.tmp.usda (its save writes "<stem>.<6 random>", then renames)
    ".": r"(diagnostics\.h5|fields\.h5|fields\.xdmf|stage\.usda|stage\.tmp\.usda|stage\.tmp\.[A-Za-z0-9_]{6})(\.tmp)?",
    "checkpoints": r"(step_\d+\.h5|latest)(\.tmp)?",
    "stage_clips": CLIP_FILES,
    "plots": r"(energy|mass|forces|vorticity)\.png",
}


def remove_outputs(out: str | os.PathLike) -> list[Path]:
    """Remove the files a run wrote into ``out`` (``OUTPUT_FILES``) and the folders they leave empty; any other
    file (the user's, in ``out`` or in ``plots/``, ``checkpoints/``, ...) stays. Returns what was removed."""
    out = Path(out)
    removed = []
    for sub, pattern in OUTPUT_FILES.items():
        folder = out if sub == "." else out / sub
        if not folder.is_dir() or folder.is_symlink():
            continue
        ours = re.compile(pattern)
        for p in sorted(folder.iterdir()):
            if ours.fullmatch(p.name) and (p.is_file() or p.is_symlink()):
                p.unlink()
                removed.append(p)
        if sub != "." and not any(folder.iterdir()):
            folder.rmdir()
    return removed


def remove_stale_temporaries(out: str | os.PathLike) -> list[Path]:
    """Remove the temporary files of a run's own writes (``*.tmp``: written, then renamed into place) that a run
    killed in the middle of a write left in ``out``; called with the folder's lock held, so no writer owns them.
    Returns what was removed."""
    out = Path(out)
    removed = []
    for sub, pattern in OUTPUT_FILES.items():
        folder = out if sub == "." else out / sub
        if not folder.is_dir() or folder.is_symlink():
            continue
        ours = re.compile(pattern)
        for p in sorted(folder.iterdir()):
            # a prefix match: a library's own temporary of our file (USD writes through "<name>.XXXXXX") counts too
            if ".tmp" in p.name and ours.match(p.name) and p.is_file():
                p.unlink()
                removed.append(p)
    return removed


def folder_is_empty(out: str | os.PathLike) -> bool:
    """True when ``out`` holds nothing but a run lock (a run that ended leaves its unlocked lock file)."""
    return all(p.name == LOCK_NAME for p in Path(out).iterdir())


def level_set(sim) -> np.ndarray | None:
    """The level set phi [length] of the state, when the scene has one (immersed bodies), else None."""
    phi = getattr(sim.state, "phi", None)
    if phi is None:
        phi = getattr(getattr(sim.solver, "bodies", None), "phi", None)
    return None if phi is None else phi.numpy()


def _pad3(a: np.ndarray) -> np.ndarray:
    if a.shape[1] == 3:
        return a
    return np.concatenate([a, np.zeros((len(a), 3 - a.shape[1]), dtype=a.dtype)], axis=1)


def field_arrays(sim, omega: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The fields of one HDF5 frame (see warp_rsph/io/hdf5.py), in the run's precision."""
    np_dtype = wp.dtype_to_numpy(sim.dtype)
    s = sim.state
    rho0 = sim.scene.fluid.density
    omega = vorticity(sim) if omega is None else omega
    fields = {
        "position": _pad3(s.positions()).astype(np_dtype),
        "velocity": _pad3(s.velocities()).astype(np_dtype),
        "density": s.densities(rho0).astype(np_dtype),
        "volume": s.volumes().astype(np_dtype),
        "vorticity": omega.astype(np_dtype),
    }
    phi = level_set(sim)
    if phi is not None:
        fields["phi"] = phi.astype(np_dtype)
    return fields


def usd_selection(sim, stride: int = 1, region=None) -> np.ndarray:
    """Indices of the particles a USD frame shows: every ``stride``-th in lattice order inside ``region``."""
    x = sim.state.positions()
    idx = np.arange(0, len(x), stride)
    if region is not None:
        lo, hi = (np.asarray(c, dtype=np.float64) for c in region)
        if len(lo) != x.shape[1]:
            raise SceneError(f"output.usd_region has {len(lo)} components but domain.dim = {x.shape[1]}")
        xs = x[idx]
        idx = idx[np.all((xs >= lo) & (xs <= hi), axis=1)]
    return idx


def write_bodies_usd(sim, usd) -> None:
    """Each body at /World/Bodies/<name>. A fixed body: its mesh once, without time samples. A moving rigid body
    (prescribed or free): its mesh once in the body frame and its pose (position, quaternion) every frame. The
    swimmer: its boundary points every frame as a deforming mesh (2D: the outline polygon; 3D: the surface rings
    stitched into triangles)."""
    bodies = sim.solver.bodies
    motion = bodies.motion if bodies is not None else None
    rigid = motion.state_numpy() if motion is not None and hasattr(motion, "rigid") else None
    for i, body in enumerate(sim.scene.bodies):
        name = body.name or f"{body.kind}{i}"
        if body.kind == "swimmer":
            sw = bodies.swimmer
            origin = np.asarray(sim.state.lattice.origin[: sim.state.lattice.dim])
            points = bodies.xb.numpy().astype(np.float64)[: sw.n_points] + origin
            faces = None if usd.has_body(name) else swimmer_faces(sw.table, sim.scene.domain.dim)
            usd.write_body_frame(name, sim.time, points=points, faces=faces)
            continue
        if rigid is not None and body.motion != "fixed":
            pose = (rigid["x"][i], rigid["q"][i])
            if usd.has_body(name):
                usd.write_body_frame(name, sim.time, transform=pose)
            else:
                points, faces = body_mesh(body, sim.scene.domain, sim.scene.domain.h)
                x0 = np.zeros(3)
                if body.kind == "wall":
                    x0[body.axis] = body.position
                else:
                    x0[: len(body.center)] = body.center
                usd.write_body_frame(name, sim.time, points=points - x0, faces=faces, transform=pose)
            continue
        if not usd.has_body(name):  # a fixed body: written once
            points, faces = body_mesh(body, sim.scene.domain, sim.scene.domain.h)
            usd.write_fixed_body(name, points, faces)


def swimmer_faces(table, dim: int):
    """Faces over the swimmer's boundary points (``SwimmerTable`` order). 2D: one polygon, the outline in its
    counter-clockwise order. 3D: the points come in rings of equal s (nose to tail), each ordered by angle; the
    band between two rings is stitched into triangles by walking both rings in angle."""
    n = table.point_count
    if dim == 2:
        return np.arange(n)[None, :]
    s = np.asarray(table.s[:n])
    starts = np.flatnonzero(np.r_[True, s[1:] != s[:-1]])
    rings = [np.arange(a, b) for a, b in zip(starts, np.r_[starts[1:], n], strict=True)]
    tris = []
    for ra, rb in zip(rings[:-1], rings[1:], strict=True):
        na, nb = len(ra), len(rb)
        i = j = 0
        while i < na or j < nb:
            # advance the ring whose next point comes first in angle (angles (k + 1/2) / n of a turn)
            if j >= nb or (i < na and (i + 1.0) / na <= (j + 1.0) / nb):
                tri = [ra[i % na], ra[(i + 1) % na], rb[j % nb]]
                i += 1
            else:
                tri = [ra[i % na], rb[(j + 1) % nb], rb[j % nb]]
                j += 1
            if len(set(tri)) == 3:  # a one-point ring (nose, tail tip) makes a fan, not degenerate triangles
                tris.append(tri)
    return np.asarray(tris, dtype=np.int64)


def run_attrs(sim) -> dict:
    """File attributes that say how a run was made."""
    lat = sim.state.lattice
    return {
        "scene": sim.scene.model_dump(mode="json"),
        "warp_rsph_version": __import__("warp_rsph").__version__,
        "device": str(sim.device),
        "precision": sim.precision,
        "dt": sim.dt,
        "dim": lat.dim,
        "cells": np.asarray(lat.cells, dtype=np.int64),
        "h": lat.h,
        "remesh_sums": sim.solver.remesh_sums,  # what numerics.remesh_sums = "auto" chose on this device
        "neighbour_tiles": bool(sim.solver.neighbour_tiles_used),  # what numerics.neighbour_tiles = "auto" chose
        "neighbour_lanes": bool(sim.solver.neighbour_lanes_used),  # what numerics.neighbour_lanes = "auto" chose
    }


class Progress:
    """A tqdm bar over steps with the simulated time, steps per second and the ETA."""

    def __init__(self, sim, total: int, file=None, **kwargs):
        from tqdm import tqdm

        self.bar = tqdm(total=total, unit="step", file=file or sys.stderr, dynamic_ncols=True,
                        bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} steps [{elapsed}<{remaining}, "
                                   "{rate_fmt}{postfix}]", **kwargs)  # fmt: skip
        self.start = sim.step_count
        self.t_end = sim.dt * (sim.step_count + total)

    def update(self, sim) -> None:
        self.bar.n = sim.step_count - self.start
        self.bar.set_postfix_str(f"t={sim.time:.5g}/{self.t_end:.5g}", refresh=False)
        self.bar.refresh()

    def close(self) -> None:
        self.bar.close()


class Outputs:
    """Writes the outputs of ``sim`` into ``out`` at the cadences of ``sim.scene.output``.

    Args:
        sim: the simulation (already restored from its checkpoint when ``restart_step`` is given).
        out: the output folder (created if needed).
        restart_step: continue the outputs of an interrupted run in ``out`` from this step (see the module doc).
        progress: show a progress bar (tqdm) on stderr.
        interrupt: a :class:`StopOnInterrupt` whose Ctrl-C or SIGTERM stops the run.
        lock: the :class:`~warp_rsph.io.files.RunLock` of ``out`` if the caller holds it already; else it is taken
            here (a folder another run is writing is refused with ``OutputInUse``) and released by :meth:`finish`.

    ``usd_frame_hooks``: callables ``hook(sim, usd_writer)`` run after the particles of each USD frame, e.g. to
    write bodies with ``usd_writer.write_body_frame(name, sim.time, ...)``.
    """

    def __init__(self, sim, out: str | os.PathLike, *, restart_step: int | None = None, progress: bool = False,
                 interrupt: "StopOnInterrupt | None" = None, lock=None):  # fmt: skip
        self.sim = sim
        self.out = Path(out)
        self.progress = None
        self.lock = lock if lock is not None else RunLock(self.out)
        try:
            remove_stale_temporaries(self.out)
            self._open(sim, restart_step, progress, interrupt)
        except BaseException:
            self.close()
            raise

    def _open(self, sim, restart_step, progress, interrupt) -> None:
        if sim.guard is not None:  # no file of a state that fails the guard (a checkpoint of a blown-up run)
            sim.guard.check()
        o = sim.scene.output
        self.cfg = o
        self.cadences = tuple(c for c in (o.fields_every, o.usd_every, o.checkpoint_every) if c)
        self.attrs = run_attrs(sim)
        self.usd_frame_hooks: list[Callable] = []
        if sim.scene.bodies and o.usd_every:
            self.usd_frame_hooks.append(write_bodies_usd)
        self._stop = False
        self.interrupt = interrupt
        self.output_time = 0.0  # wall seconds spent writing outputs (the initial frames, the run, finish)
        self._omega_step = None
        self._omega = None
        self._color_range = o.usd_color_range
        self._last = {"fields": None, "usd": None, "checkpoint": None}
        self.usd_selection = usd_selection(sim, o.usd_stride, o.usd_region) if o.usd_every else None
        self.checkpoints = CheckpointSeries(self.out / "checkpoints", keep=o.checkpoint_keep)
        if restart_step is not None:
            self.checkpoints.drop_after(restart_step)
            self._last["checkpoint"] = restart_step
        self.fields = None
        if o.fields_every:
            self.fields = FieldsWriter(self.out / "fields.h5", attrs=self.attrs, truncate_after=restart_step)
        self.usd = None
        if o.usd_every:
            scale = 1.0 / (sim.dt * o.usd_every)
            truncate = None if restart_step is None else restart_step / o.usd_every + 1e-6
            self.usd = UsdWriter(self.out / "stage.usda", time_scale=scale, truncate_after=truncate)
        if progress:
            total = max(0, sim.steps_to() - sim.step_count)
            self.progress = Progress(sim, total)
        if restart_step is None:  # the initial frames
            self._write(sim, step0=True)
        else:  # frames due at the restart step that the interrupted run did not write (a full disk stopped it)
            self._fill_missing(sim, restart_step)

    def _fill_missing(self, sim, step: int) -> None:
        o = self.cfg
        if self.fields is not None and step % o.fields_every == 0 and all(
                fr["step"] != step for fr in self.fields.frames):  # fmt: skip
            self.write_fields(sim)
        if self.usd is not None and step % o.usd_every == 0 and self.usd.frame_count < step // o.usd_every + 1:
            self.write_usd(sim)
        self._last["fields"] = self._last["usd"] = step

    def close(self) -> None:
        """Release the folder's lock (and close the progress bar) without writing anything more."""
        if self.progress is not None:
            self.progress.close()
            self.progress = None
        if getattr(self, "lock", None) is not None:
            self.lock.release()

    @property
    def stop_requested(self) -> bool:
        return self._stop or (self.interrupt is not None and self.interrupt.requested)

    def request_stop(self) -> None:
        """Stop the run at the next batch boundary (as Ctrl-C does)."""
        self._stop = True

    # --- the run hook -----------------------------------------------------------------------------------------
    def __call__(self, sim, final: bool = False) -> bool:
        """Write what is due at this step (everything at ``final``); True when the run should stop."""
        self._write(sim, final=final)
        if self.progress is not None:
            self.progress.update(sim)
        return self.stop_requested

    def _due(self, kind: str, every: int | None, step: int, final: bool) -> bool:
        return bool(every) and self._last[kind] != step and (step % every == 0 or final)

    def due(self, step: int, final: bool = False, step0: bool = False) -> list[str]:
        """The outputs ("fields", "usd", "checkpoint") that a call at ``step`` writes."""
        o = self.cfg
        kinds = [k for k, every in (("fields", o.fields_every), ("usd", o.usd_every))
                 if self._due(k, every, step, final or step0)]  # fmt: skip
        if o.checkpoint_every and not step0 and self._last["checkpoint"] != step and step % o.checkpoint_every == 0:
            kinds.append("checkpoint")
        return kinds

    def _write(self, sim, *, final: bool = False, step0: bool = False) -> None:
        t0 = _time.perf_counter()
        writers = {"fields": self.write_fields, "usd": self.write_usd, "checkpoint": self.write_checkpoint}
        for kind in self.due(sim.step_count, final, step0):
            writers[kind](sim)
        self.output_time += _time.perf_counter() - t0

    # --- writers --------------------------------------------------------------------------------------------
    def _vorticity(self, sim) -> np.ndarray:
        if self._omega_step != sim.step_count:
            self._omega, self._omega_step = vorticity(sim), sim.step_count
        return self._omega

    def write_fields(self, sim) -> None:
        self.fields.write_frame(sim.step_count, sim.time, field_arrays(sim, self._vorticity(sim)),
                                sim.history_arrays())  # fmt: skip
        write_diagnostics(self.out / "diagnostics.h5", sim.history_arrays(), attrs=self.attrs)
        self._last["fields"] = sim.step_count

    def write_usd(self, sim) -> None:
        o = self.cfg
        idx = self.usd_selection
        x = sim.state.positions()[idx]
        if o.usd_color == "speed":
            values = np.linalg.norm(sim.state.velocities()[idx], axis=1)
        else:
            w = self._vorticity(sim)[idx]
            values = w if w.ndim == 1 else np.linalg.norm(w, axis=1)
        if self._color_range is None:
            self._color_range = float(np.max(np.abs(values))) if len(values) and np.any(values) else 1.0
        r = self._color_range
        colors = colormap(values, 0.0, r, "viridis") if o.usd_color == "speed" else colormap(values, -r, r, "coolwarm")
        h = sim.state.lattice.h
        width = h * o.usd_stride ** (1.0 / sim.state.lattice.dim)
        self.usd.write_particle_frame(sim.time, x, ids=idx, colors=colors, values=values, value_name=o.usd_color,
                                      width=width)  # fmt: skip
        for hook in self.usd_frame_hooks:
            hook(sim, self.usd)
        self._last["usd"] = sim.step_count

    def write_checkpoint(self, sim) -> Path:
        path = self.checkpoints.write(sim)
        write_diagnostics(self.out / "diagnostics.h5", sim.history_arrays(), attrs=self.attrs)
        if self.fields is not None:
            self.fields.write_history(sim.history_arrays())
        self._last["checkpoint"] = sim.step_count
        return path

    # --- the end ------------------------------------------------------------------------------------------
    def finish(self, sim, *, checkpoint: bool = True) -> Path | None:
        """Write the last checkpoint (unless one is already there for this step) and the diagnostics."""
        t0 = _time.perf_counter()
        if self.progress is not None:
            self.progress.close()
            self.progress = None
        path = None
        if checkpoint:
            path = self.checkpoints.latest if self._last["checkpoint"] == sim.step_count else None
            if path is None or not path.exists():
                path = self.write_checkpoint(sim)
        surface = None
        if sim.solver.bodies is not None and np.all(np.isfinite(sim.state.u.numpy())):
            surface = surface_fields(sim)
        write_diagnostics(self.out / "diagnostics.h5", sim.history_arrays(), attrs=self.attrs, surface=surface)
        if self.fields is not None:
            self.fields.write_history(sim.history_arrays())
        if self.usd is not None:
            self.usd.close()
        self.output_time += _time.perf_counter() - t0
        self.close()
        return path


class WallClock:
    """``Simulation.run(outputs=...)`` hook: stop once the stepping wall time exceeds ``limit`` seconds, checked
    every ``every`` steps, so that a bounded run still ends normally and writes its summary (an external
    ``timeout`` would kill it first).

    ``since`` [s]: the value of ``sim.wall_time`` the limit counts from. A run continued from a checkpoint
    carries the earlier legs' wall time in ``sim.wall_time``; pass it here so the limit bounds this leg."""

    def __init__(self, limit: float, every: int = 100, *, since: float = 0.0):
        if not limit > 0.0:
            raise ValueError(f"WallClock: limit must be > 0 seconds, got {limit}")
        self.limit, self.since, self.cadences = float(limit), float(since), (int(every),)

    def __call__(self, sim, final: bool = False) -> bool:
        return sim.wall_time - self.since > self.limit


class LegStop:
    """``Simulation.run(outputs=...)`` hook of a run in legs (the examples' ``--max-wall``, ``--checkpoint``,
    ``--restart``): stop at the next check (every ``every`` steps and every diagnostics record) once this leg's
    stepping took ``max_wall`` seconds (:class:`WallClock`, counted from ``since``) or once ``interrupt`` (a
    :class:`StopOnInterrupt`) has caught SIGTERM or Ctrl-C. ``reason`` says which stopped the run: None (it ran to
    its end), ``"--max-wall"``, ``"SIGTERM"`` or ``"SIGINT"``. A stop falls between two steps, so a checkpoint
    written there continues bit for bit."""

    def __init__(self, max_wall: float | None = None, interrupt: "StopOnInterrupt | None" = None, *,
                 every: int = 100, since: float = 0.0):  # fmt: skip
        self.clock = WallClock(max_wall, every, since=since) if max_wall is not None else None
        self.interrupt = interrupt
        self.cadences = (int(every),)
        self.reason = None

    def __call__(self, sim, final: bool = False) -> bool:
        if final:  # the run has reached its end: nothing is left to stop
            return False
        if self.interrupt is not None and self.interrupt.requested:
            self.reason = signal.Signals(self.interrupt.signal).name
        elif self.clock is not None and self.clock(sim):
            self.reason = "--max-wall"
        return self.reason is not None


class StopOnInterrupt:
    """A context manager for a run's Ctrl-C and SIGTERM (what a batch scheduler sends before it kills a job): the
    first one sets ``requested`` and ``signal`` (the run stops at the next batch boundary, never mid-step, and
    writes a checkpoint); a second one raises KeyboardInterrupt at once. ``then``: what the notice of the first one
    says happens next."""

    NAMES = {signal.SIGINT: "interrupted (Ctrl-C)", signal.SIGTERM: "terminated (SIGTERM)"}

    def __init__(self, say: Callable[[str], None] = print, *,
                 then: str = "stopping after this step and writing a checkpoint"):  # fmt: skip
        self.say = say
        self.then = then
        self.requested = False
        self.signal = None

    def _handler(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        self.signal = signum
        again = "Ctrl-C" if signum == signal.SIGINT else "the signal"
        self.say(f"warp-rsph: {self.NAMES.get(signum, 'stopped')}: {self.then} ({again} again to quit without "
                 f"one)")  # fmt: skip

    def __enter__(self):
        self._previous = {sig: signal.signal(sig, self._handler) for sig in self.NAMES}
        return self

    def __exit__(self, *exc):
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)


def stage_callback(sim, path, *, every: int, color: str = "speed", color_range: float | None = None):
    """A ``Simulation.run`` callback that writes a USD stage to ``path`` (the ``--stage-path`` of the examples):
    the particles coloured by ``color`` ("speed" or "vorticity") and the bodies (:func:`write_bodies_usd`), at step 0,
    then whenever a diagnostics record falls on a multiple of ``every`` steps, and at the end. Returns the callback
    (already called once for step 0); its ``writer`` attribute is the :class:`~warp_rsph.io.usd.UsdWriter`."""
    if color not in ("speed", "vorticity"):
        raise ValueError(f"color must be 'speed' or 'vorticity', got {color!r}")
    if every < 1:
        raise ValueError(f"every must be a positive number of steps, got {every}")
    writer = UsdWriter(path, time_scale=1.0 / (sim.dt * every))
    h = sim.state.lattice.h
    state = {"range": color_range}

    def write(s) -> None:
        final = s.step_count >= s.steps_to()  # the last step of Simulation.run
        if s.step_count % every and not final:
            return
        if color == "speed":
            values = np.linalg.norm(s.velocities(), axis=1)
        else:
            w = vorticity(s)
            values = w if w.ndim == 1 else np.linalg.norm(w, axis=1)
        if state["range"] is None:  # the first frame's largest value; a fluid at rest: the reference speed
            state["range"] = float(np.max(np.abs(values))) if np.any(values) else float(s.scene.fluid.velocity)
        r = state["range"]
        colors = colormap(values, 0.0, r, "viridis") if color == "speed" else colormap(values, -r, r, "coolwarm")
        writer.write_particle_frame(s.time, s.positions(), ids=np.arange(s.state.count), colors=colors,
                                    values=values, value_name=color, width=h)  # fmt: skip
        write_bodies_usd(s, writer)

    write.writer = writer
    write(sim)
    return write


def gather_rule(name: str) -> str:
    """How the gather for the outputs brings a carried array (``Simulation.carried_arrays``) of the ranks into rank
    0's one-rank view: "owned" (particle rows: each rank's own, in rank order), "points" (each boundary point's
    value, summed over the ranks that hold it), "sum" (summed in rank order), "same" (identical on every rank) or
    "placed" (rebuilt in the view from the body state). A carried array without a rule is an error, not a silent
    gap in the outputs."""
    if name.startswith("state/"):
        return "owned"
    if name == "solver/bodies.force_acc":
        return "points"
    if name == "solver/bodies.motion.interior_dp":
        return "sum"
    if name in ("solver/open_x.clock", "solver/bodies.motion.state", "solver/bodies.motion.volume_sums"):
        return "same"  # volume_sums: numerics.ib_enclosed_rate = "volume" runs on one rank
    if name in ("solver/bodies.free_band", "solver/bodies.motion.prev_inside", "solver/bodies.motion.prev_u"):
        return "owned"  # per particle, not placed from the body state: they hold the last step's
    if name.startswith("solver/bodies.motion."):
        return "placed"
    raise RuntimeError(f"the gather over ranks has no rule for the carried array {name!r}")


class GatheredOutputs:
    """Outputs of a partitioned run: rank 0 writes one HDF5 file set and one USD stage from the gathered state.

    Rank 0 keeps a one-rank :class:`~warp_rsph.simulation.Simulation` of the whole lattice (never stepped) as the
    ``view`` the writers read; before every write each rank sends its own rows (``Partition.gather_owned``) and rank
    0 copies them, the time, the step and the history into the view (only when a field frame, USD frame or
    checkpoint is due: rank 0 decides and broadcasts). Called by ``Simulation.run`` like
    :class:`Outputs` (collectively: every rank calls it at the same steps). The view lives on the
    CPU: rank 0 holds the whole lattice once more, and computes the vorticity of a field frame there.
    """

    def __init__(self, sim, out, **kwargs):
        self.sim = sim
        self.part = sim.partition
        self.view = None
        self.outputs = None
        cadences = None
        if self.part.rank == 0:
            with warnings.catch_warnings():  # the rank's own Simulation has warned already
                warnings.simplefilter("ignore", (StabilityWarning, UnsafeSceneWarning))
                self.view = Simulation(sim.scene, device="cpu", precision=sim.precision, unsafe=sim.unsafe,
                                       graph=False)  # fmt: skip
        self.sync()
        if self.part.rank == 0:
            self.outputs = Outputs(self.view, out, **kwargs)
            cadences = self.outputs.cadences
        self.cadences = self.part.comm.bcast(cadences, root=0)

    @property
    def output_time(self) -> float:
        return self.outputs.output_time if self.outputs is not None else 0.0

    @property
    def fields(self):
        return self.outputs.fields if self.outputs is not None else None

    @property
    def usd(self):
        return self.outputs.usd if self.outputs is not None else None

    @property
    def stop_requested(self) -> bool:
        return bool(self.part.comm.bcast(self.outputs.stop_requested if self.outputs is not None else False, root=0))

    def sync(self, state: bool = True) -> None:
        """Gather the carried arrays (``Simulation.carried_arrays``: the state, the bodies' step force and motion, the
        open-boundary clock) into rank 0's view, by ``gather_rule``; with ``state`` False only the time, step and
        history (collective either way: every rank passes the same ``state``)."""
        sim, view = self.sim, self.view
        if state:
            self._gather_carried()
        if view is not None:
            view.time, view.step_count, view.wall_time, view.history = sim.time, sim.step_count, sim.wall_time, \
                sim.history  # fmt: skip

    def _gather_carried(self) -> None:
        view = self.view
        targets = view.carried_arrays() if view is not None else {}
        rules = {name: gather_rule(name) for name in self.sim.carried_arrays()}
        for name, a in self.sim.carried_arrays().items():  # the same names in the same order on every rank
            full = self._gathered(rules[name], a, targets.get(name))
            if view is not None and full is not None:
                targets[name].assign(full)
        if view is not None and "placed" in rules.values():  # the geometry placed from the body state
            view.solver.bodies.motion.place(update_positions=True)
            view.solver.bodies.levelset()

    def _gathered(self, rule: str, a: wp.array, target: wp.array | None) -> np.ndarray | None:
        """The view's value of one carried array on rank 0 (None elsewhere, and for "placed"); collective."""
        part = self.part
        if rule == "owned":
            return part.gather_owned(a)
        if rule == "points":  # each point's force: its owner's (fixed), the sum of its owners' stages (moving)
            parts = part.comm.gather((self.sim.solver.bodies.point_index, a.numpy()), root=0)
            if target is None:
                return None
            full = np.zeros_like(target.numpy())
            for idx, f in parts:
                full[idx] += f
            return full
        if rule == "sum":
            return part.sum_in_rank_order(a.numpy())
        return a.numpy() if rule == "same" else None

    def __call__(self, sim, final: bool = False) -> bool:
        due = self.outputs.due(sim.step_count, final) if self.outputs is not None else None
        self.sync(state=bool(self.part.comm.bcast(bool(due), root=0)))  # gather only for a write
        stop = self.outputs(self.view, final) if self.outputs is not None else None
        return bool(self.part.comm.bcast(stop, root=0))

    def finish(self, sim, *, checkpoint: bool = True):
        self.sync()
        path = self.outputs.finish(self.view, checkpoint=checkpoint) if self.outputs is not None else None
        return self.part.comm.bcast(path, root=0)

    @property
    def checkpoints(self):
        return self.outputs.checkpoints if self.outputs is not None else None
