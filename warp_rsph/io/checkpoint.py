"""Checkpoint and restart (h5py is imported here only, inside the functions).

A checkpoint is one HDF5 file holding everything a run needs to continue bit for bit::

    /                   attrs: format = "warp-rsph checkpoint", format_version, scene (JSON), precision,
                        time, step_count, dt, wall_time, dim, cells, warp_rsph_version, device
    /state/<name>       the particle state (``ParticleState.carried_arrays``: d (N, dim) displacement from the
                        home node, u (N, dim) velocity, drho0 (N,) density perturbation, eps_v (N,) volume
                        strain), in the run's precision (exact bits)
    /solver/<name>      the solver's arrays carried from step to step (``Solver.carried_arrays``: open-boundary
                        clock, bodies' force and motion), if any
    /history/<key>      the diagnostics time series recorded so far (as in diagnostics.h5)

A run writes its checkpoints into ``OUT/checkpoints/`` as ``step_<8 digits>.h5``, each first to
``step_<...>.h5.tmp`` (flushed and fsync'ed) and then renamed; only then is the pointer file
``OUT/checkpoints/latest`` (the file name of the newest checkpoint, itself written to a temporary name and
renamed) moved on, and checkpoints older than the newest ``keep`` are removed. A run killed at any moment
therefore leaves ``latest`` naming a complete checkpoint. ``--restart`` takes a checkpoint file, a checkpoints
folder or a run folder (the last two through ``latest``).
"""

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..scene import SceneError, scene_from_dict
from ..simulation import Simulation
from ..state import ParticleState

FORMAT = "warp-rsph checkpoint"
FORMAT_VERSION = 1
STATE_ARRAYS = ParticleState.CARRIED  # the datasets of /state
LATEST = "latest"


class CheckpointError(RuntimeError):
    """A checkpoint that is missing, unreadable or does not fit the run; the message names the file."""


@dataclass
class Checkpoint:
    """The content of a checkpoint file (host arrays)."""

    path: Path
    scene: dict
    precision: str
    time: float
    step_count: int
    dt: float
    wall_time: float
    arrays: dict[str, np.ndarray]
    history: dict[str, np.ndarray]
    solver_arrays: dict[str, np.ndarray] = field(default_factory=dict)
    attrs: dict = field(default_factory=dict)

    def carried(self) -> dict[str, np.ndarray]:
        """The stored arrays under the names of ``Simulation.carried_arrays`` (their dataset paths)."""
        return {**{f"state/{k}": a for k, a in self.arrays.items()},
                **{f"solver/{k}": a for k, a in self.solver_arrays.items()}}  # fmt: skip


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_arrays(f, sim) -> None:
    """The carried arrays (``Simulation.carried_arrays``, named by their dataset paths) and the history (split out
    so that tests can make a write fail midway)."""
    f.create_group("state")
    f.create_group("solver")
    for name, arr in sim.carried_arrays().items():
        f.create_dataset(name, data=arr.numpy())
    h = f.create_group("history")
    for key, arr in sim.history_arrays().items():
        h.create_dataset(key, data=arr.astype(np.float64) if arr.dtype == object else arr)


def save_checkpoint(path: str | os.PathLike, sim) -> Path:
    """Write the full state of ``sim`` (a :class:`warp_rsph.Simulation`) to ``path``, atomically.

    The file is written as ``path + ".tmp"``, flushed to disk, then renamed over ``path``; if the write fails
    the temporary file is removed and ``path`` is untouched.
    """
    import h5py

    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    lat = sim.state.lattice
    attrs = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "scene": json.dumps(sim.scene.model_dump(mode="json")),
        "precision": sim.precision,
        **sim.carried_scalars(),
        "dim": int(lat.dim),
        "cells": np.asarray(lat.cells, dtype=np.int64),
        "warp_rsph_version": __import__("warp_rsph").__version__,
        "device": str(sim.device),
    }
    try:
        with h5py.File(tmp, "w") as f:
            for key, value in attrs.items():
                f.attrs[key] = value
            _write_arrays(f, sim)
            f.flush()
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path


def resolve_checkpoint(path: str | os.PathLike) -> Path:
    """The checkpoint file that ``path`` names: a file, a checkpoints folder or a run folder (via ``latest``)."""
    path = Path(path)
    if path.is_file():
        return path
    if path.is_dir():
        for folder in (path, path / "checkpoints"):
            pointer = folder / LATEST
            if pointer.is_file():
                target = folder / pointer.read_text().strip()
                if not target.is_file():
                    raise CheckpointError(f"{pointer} names {target.name}, which does not exist")
                return target
        raise CheckpointError(f"no checkpoint in {path} (no {LATEST} pointer in it or in {path / 'checkpoints'})")
    raise CheckpointError(f"restart file {path} does not exist")


def load_checkpoint(path: str | os.PathLike) -> Checkpoint:
    """Read a checkpoint (file, checkpoints folder or run folder); CheckpointError if it is not a valid one."""
    import h5py

    path = resolve_checkpoint(path)
    try:
        with h5py.File(path, "r") as f:
            attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
            if attrs.get("format") != FORMAT:
                raise CheckpointError(f"{path} is not a warp-rsph checkpoint (no format = '{FORMAT}' attribute)")
            missing = [f"state/{n}" for n in STATE_ARRAYS if f"state/{n}" not in f]
            if missing:
                raise CheckpointError(f"{path} is incomplete: missing {', '.join(missing)}")
            arrays = {n: f["state"][n][()] for n in STATE_ARRAYS}
            solver = {k: f["solver"][k][()] for k in f.get("solver", {})}
            history = {k: f["history"][k][()] for k in f.get("history", {})}
    except OSError as err:
        raise CheckpointError(f"{path} is not a readable checkpoint ({err})") from None
    return Checkpoint(
        path=path,
        scene=json.loads(attrs["scene"]),
        precision=str(attrs["precision"]),
        time=float(attrs["time"]),
        step_count=int(attrs["step_count"]),
        dt=float(attrs["dt"]),
        wall_time=float(attrs.get("wall_time", 0.0)),
        arrays=arrays,
        history=history,
        solver_arrays=solver,
        attrs=attrs,
    )


def apply_checkpoint(sim, ck: Checkpoint) -> None:
    """Put the state, clock and history of ``ck`` into ``sim`` (built from the checkpoint's scene)."""
    lat = sim.state.lattice
    if sim.precision != ck.precision:
        raise CheckpointError(f"{ck.path} holds a {ck.precision} run; it cannot continue in {sim.precision}")
    cells = tuple(int(c) for c in ck.attrs.get("cells", lat.cells))
    if cells != tuple(lat.cells) or ck.arrays["d"].shape[0] != lat.count:
        raise CheckpointError(f"{ck.path} holds a {list(cells)} lattice; the scene has {list(lat.cells)}")
    arrays, stored = sim.carried_arrays(), ck.carried()
    if set(arrays) != set(stored):
        theirs, ours = ([k.removeprefix("solver/") for k in sorted(d) if k.startswith("solver/")]
                        for d in (stored, arrays))  # fmt: skip
        raise CheckpointError(f"{ck.path} holds solver arrays {theirs}; this run has {ours}")
    for name, arr in arrays.items():
        arr.assign(stored[name])
    for name in sim.carried_scalars():
        setattr(sim, name, getattr(ck, name))
    sim.history = {k: list(ck.history.get(k, [])) for k in {**sim.history, **ck.history}}


# scene keys a continued run may change: anything else would make it a different run
RESTART_OVERRIDABLE = ("name", "time.t_end", "output.")
# scene keys even a branch may not change: the state's lattice, number type and clock (steps of dt)
BRANCH_FIXED = ("domain.", "numerics.precision", "time.dt")


def restore_simulation(checkpoint: str | os.PathLike | Checkpoint, *, device: str | None = None,
                       overrides: dict | None = None, unsafe: bool = False, branch: bool = False):  # fmt: skip
    """A :class:`warp_rsph.Simulation` that continues the run of ``checkpoint`` (it keeps the checkpoint's dt).

    ``overrides`` (dotted scene keys) may change only the name, ``time.t_end`` and ``output.*``; ``unsafe`` as for
    the Simulation (a run started with ``--unsafe`` continues only with it).

    ``branch=True`` starts a different run from the checkpoint's state instead (switch on a filter at t = 14, change
    the Reynolds number, ...): ``overrides`` may then change any key but ``domain.*``, ``numerics.precision`` and
    ``time.dt`` (the clock counts steps of the checkpoint's dt); a branch whose own stable step is smaller than that
    dt is refused unless ``unsafe``. A setting that needs solver arrays the checkpoint lacks (or drops some it has)
    is refused by :func:`apply_checkpoint`.
    """
    def matches(key, prefixes):
        return any(key == k or (k.endswith(".") and key.startswith(k)) for k in prefixes)

    ck = checkpoint if isinstance(checkpoint, Checkpoint) else load_checkpoint(checkpoint)
    scene = scene_from_dict(ck.scene)
    overrides = dict(overrides or {})
    for key in overrides:
        if branch and matches(key, BRANCH_FIXED):
            raise SceneError(f"scene key '{key}' cannot change in a branch of a checkpoint: the state keeps its "
                             f"lattice, precision and time step")  # fmt: skip
        if not branch and not matches(key, RESTART_OVERRIDABLE):
            raise SceneError(
                f"scene key '{key}' cannot change when a run continues from a checkpoint "
                f"(only name, time.t_end and output.* can; a branch (--branch) may change more)"
            )
    if overrides:
        scene = scene.replace(**overrides)
    # a fixed time.dt is checked against the branch's limits by the Simulation; a derived one is compared with the
    # limit itself (not the step rounded to land on t_end), before anything is built
    if branch and not unsafe and scene.time.dt is None and ck.dt > scene.time_step() * (1.0 + 1e-9):
        raise SceneError(f"the checkpoint's dt = {ck.dt:.6g} is above this branch's stable step "
                         f"{scene.time_step():.6g}; pass unsafe=True / --unsafe to run it anyway")  # fmt: skip
    sim = Simulation(scene, device=device, precision=ck.precision, unsafe=unsafe)
    apply_checkpoint(sim, ck)
    return sim


class CheckpointSeries:
    """The checkpoints of one run in ``folder``: writes ``step_<n>.h5``, moves ``latest``, keeps the newest ``keep``."""

    def __init__(self, folder: str | os.PathLike, keep: int = 2):
        self.folder = Path(folder)
        self.keep = max(1, int(keep))
        self.folder.mkdir(parents=True, exist_ok=True)

    def path_for(self, step: int) -> Path:
        return self.folder / f"step_{int(step):08d}.h5"

    @property
    def latest(self) -> Path | None:
        pointer = self.folder / LATEST
        return self.folder / pointer.read_text().strip() if pointer.is_file() else None

    def write(self, sim) -> Path:
        path = save_checkpoint(self.path_for(sim.step_count), sim)
        self._point_to(path)
        self._prune(path)
        return path

    def drop_after(self, step: int) -> None:
        """Remove the checkpoints after ``step`` (a run continued from it rewrites them) and point ``latest`` at
        the newest one left."""
        for p in self.folder.glob("step_*.h5"):
            try:
                later = int(p.stem.removeprefix("step_")) > step
            except ValueError:
                continue
            if later:
                p.unlink()
        left = sorted(p for p in self.folder.glob("step_*.h5") if p.is_file())
        if left:
            self._point_to(left[-1])
        else:
            (self.folder / LATEST).unlink(missing_ok=True)

    def _point_to(self, path: Path) -> None:
        tmp = self.folder / (LATEST + ".tmp")
        with open(tmp, "w") as fh:
            fh.write(path.name + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.folder / LATEST)
        _fsync_dir(self.folder)

    def _prune(self, newest: Path) -> None:
        done = sorted(p for p in self.folder.glob("step_*.h5") if p.is_file())
        for p in done[: max(0, len(done) - self.keep)]:
            if p != newest:
                p.unlink(missing_ok=True)
