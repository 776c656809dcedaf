"""Several simulations at once on one GPU, in one process: a CUDA stream and a CUDA graph per run.

A small run (the cylinder scene: 75,648 particles) leaves most of a GPU idle: its launches are few-thread and
latency bound (docs/performance.md, "Roofline"). Runs on separate streams of one device can execute at the same
time, without the CUDA MPS daemon that separate processes need. :func:`run_concurrently` builds each scene's
:class:`~warp_rsph.simulation.Simulation` on a stream of its own (so its arrays, its captured graph and every
launch of its step and diagnostics go to that stream) and runs them together from one host thread, round robin:
each run in turn takes its diagnostics record (waiting for its own stream only: the others keep the GPU busy) and
enqueues its steps up to the next record without waiting (``Simulation.step(wait=False)``). A record's reads of
the device (totals, body forces, the guard's checks) go through :func:`~warp_rsph.state.host_copy`, which copies on
the run's own stream and waits for it alone: ``wp.array.numpy()`` copies on the CUDA default stream, which waits for
every run's enqueued steps, and eight cylinder runs read that way took 8.29x one run's time on an H200, no
overlap; with these reads 3.23x on the same card (docs/performance.md, "Several runs at once on one GPU").

Every run executes the same kernels with the same arguments in the same order as alone, so a run's results are the
same as alone (bit for bit where its kernels are deterministic; with the atomic scatter or the IB's spreading the
order of the additions on a GPU varies from run to run in any case). Warp's current stream is a property of the
device, not of a host thread, so the runs share one host thread rather than one each.

On the CPU (no streams) the same round robin runs each chunk to its end before the next run's.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from contextlib import nullcontext

import warp as wp

from .guard import MIN_CHECKS, BlowUpError
from .scene import Scene, SceneError
from .simulation import Simulation


def _stream_scope(stream):
    """The stream as the device's current one (CUDA), or nothing (the CPU)."""
    return wp.ScopedStream(stream, sync_enter=False) if stream is not None else nullcontext()


class _Run:
    """One simulation of :func:`run_concurrently`: its stream and its place in the run."""

    def __init__(self, sim: Simulation, stream, t_end: float):
        self.sim, self.stream = sim, stream
        self.total = max(0, sim.steps_to(t_end) - sim.step_count)
        self.done = 0
        self.every = sim.scene.output.diagnostics_every
        guard = sim.guard
        self.guard_every = None if guard is None else min(guard.every, max(1, self.total // MIN_CHECKS))
        self.cadences = (self.every, *((self.guard_every,) if guard is not None else ()))

    def scope(self):
        return _stream_scope(self.stream)

    def next_chunk(self) -> int:
        sim = self.sim
        return min(min(c - sim.step_count % c for c in self.cadences), self.total - self.done)


def run_concurrently(scenes: Sequence[Scene], *, device: str | None = None, t_end: float | None = None,
                     precision: str | None = None, callback: Callable[[int, Simulation], None] | None = None,
                     errors: str = "raise", **simulation_options) -> list[Simulation | BlowUpError]:  # fmt: skip
    """Run ``scenes`` to ``t_end`` (default: each scene's own) together on ``device``, each on a CUDA stream and graph
    of its own; return their simulations (histories recorded every ``output.diagnostics_every`` steps, as
    :meth:`Simulation.run` records them; the blow-up guard checks as there). ``callback(i, sim)`` after each record
    of run i. ``simulation_options``: passed to every :class:`Simulation` (``graph``, ``unsafe``, ...). On the CPU
    each chunk runs to its end before the next run's. Wall time: the caller's clock around the call (a run's
    ``wall_time`` counts its enqueueing and waiting only).

    ``errors``: what a run that blows up (:class:`~warp_rsph.guard.BlowUpError`) does to the others. "raise": the
    error is raised at once (the other runs are left where they are). "keep": that run stops, the others go on, and
    its place in the returned list holds the error, whose ``simulation`` attribute is the run (put back to its last
    good state where the guard is on), so a sweep keeps every configuration that ran through."""
    scenes = list(scenes)
    if not scenes:
        raise SceneError("run_concurrently: no scenes")
    for s in scenes:
        if not isinstance(s, Scene):
            raise TypeError(f"run_concurrently needs Scenes (warp_rsph.load_scene(name)), got {type(s).__name__}")
    if errors not in ("raise", "keep"):
        raise SceneError(f"run_concurrently: errors must be 'raise' or 'keep', got {errors!r}")
    if t_end is not None and not t_end > 0.0:
        raise SceneError(f"run_concurrently: t_end must be > 0, got {t_end!r}")
    dev = wp.get_device(device)
    runs = []
    for scene in scenes:
        stream = wp.Stream(dev) if dev.is_cuda else None  # the CPU: the same round robin, each step synchronous
        with _stream_scope(stream):
            sim = Simulation(scene, device=str(dev), precision=precision, **simulation_options)
        runs.append(_Run(sim, stream, scene.time.t_end if t_end is None else t_end))
    for r in runs:  # each run's first steps, enqueued before any run waits
        with r.scope():
            if r.sim.guard is not None:
                r.sim.guard.check()
            r.pending = r.next_chunk() if r.total else 0
            r.sim.step(r.pending, wait=False)
    active = [(i, r) for i, r in enumerate(runs) if r.pending]
    failed: dict[int, BlowUpError] = {}
    while active:
        still = []
        for i, r in active:
            sim = r.sim
            try:
                if _advance(r, i, callback):
                    still.append((i, r))
            except BlowUpError as err:
                if errors == "raise":
                    raise
                err.simulation = sim
                failed[i] = err
        active = still
    return [failed.get(i, r.sim) for i, r in enumerate(runs)]


def _advance(r: _Run, i: int, callback) -> bool:
    """Run ``r``'s turn: wait for its stream, check and record, enqueue its next steps; whether it goes on."""
    sim = r.sim
    with r.scope():
        if r.stream is not None:
            t0 = time.perf_counter()
            wp.synchronize_stream(r.stream)
            sim.wall_time += time.perf_counter() - t0
        r.done += r.pending
        tot = None
        if sim.guard is not None:
            tot = sim.totals()
            sim.guard.check(tot)
        if sim.step_count % r.every == 0 or r.done == r.total:
            sim.record(tot)
            sim.raise_if_nonfinite()
            if callback is not None:
                callback(i, sim)
        if r.done < r.total:
            r.pending = r.next_chunk()
            sim.step(r.pending, wait=False)
            return True
    return False
