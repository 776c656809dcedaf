"""Several runs in one process (warp_rsph.concurrent.run_concurrently): each run's final state is that of the same
scene run alone, bit for bit, and its history too (on CUDA its float64 totals to the rounding of their atomic sums),
with diagnostics at the same steps; on CUDA each on a stream of its own."""

import numpy as np
import pytest
import warp as wp

import warp_rsph as wr
from warp_rsph.concurrent import run_concurrently


def scenes():
    """Two small periodic runs of different lengths and record cadences; the gather makes the remeshing's sums (the
    only atomics of this step; the diagnostics' totals are atomic sums too) deterministic on CUDA too, so alone and
    together must agree bit for bit in the state."""
    base = wr.load_scene("taylor-green").replace(**{"domain.cells": [16, 16], "numerics.remesh_sums": "gather"})
    return [base.replace(**{"time.t_end": 0.05, "output.diagnostics_every": 5}),
            base.replace(**{"time.t_end": 0.08, "output.diagnostics_every": 7, "fluid.reynolds": 50.0})]


def test_runs_together_give_the_runs_alone(device):
    together = run_concurrently(scenes(), device=device, precision="float64")
    for scene, sim in zip(scenes(), together, strict=True):
        alone = wr.Simulation(scene, device=device, precision="float64")
        alone.run()
        assert sim.step_count == alone.step_count == alone.steps_to() and sim.step_count > 10
        assert sim.history["step"] == alone.history["step"]  # records at the same steps
        assert np.array_equal(sim.state.u.numpy(), alone.state.u.numpy())
        assert np.array_equal(sim.state.drho0.numpy(), alone.state.drho0.numpy())
        for key in ("kinetic_energy", "mass", "max_speed"):
            together_k, alone_k = np.asarray(sim.history[key]), np.asarray(alone.history[key])
            if wp.get_device(device).is_cpu or key == "max_speed":
                assert np.array_equal(together_k, alone_k), key
            else:
                # on CUDA the sums are float64 atomic additions, whose order varies between any two launches, alone
                # or together (the first record, of the same initial state, differed by 1.8e-15 relative on an
                # H200); the maximum is exact in any order
                scale = np.max(np.abs(alone_k)) + (1.0 if key == "mass" else 0.0)
                assert np.max(np.abs(together_k - alone_k)) <= 1e-13 * scale, key
    # the two runs differ (different Reynolds numbers and lengths): nothing was shared between them
    assert together[0].history["kinetic_energy"][-1] != together[1].history["kinetic_energy"][-1]


def test_callback_sees_each_record_of_each_run():
    seen = []
    sims = run_concurrently(scenes(), device="cpu", callback=lambda i, sim: seen.append((i, sim.step_count)))
    for i, sim in enumerate(sims):
        assert [s for j, s in seen if j == i] == sim.history["step"][1:]  # the first record is the initial state


def test_bad_input_is_refused():
    with pytest.raises(wr.SceneError, match="no scenes"):
        run_concurrently([], device="cpu")
    with pytest.raises(TypeError, match="Scenes"):
        run_concurrently(["taylor-green"], device="cpu")
    with pytest.raises(wr.SceneError, match="t_end"):
        run_concurrently(scenes(), device="cpu", t_end=-1.0)


@pytest.mark.skipif(not wp.is_cuda_available(), reason="CUDA streams")
def test_on_cuda_each_run_steps_by_its_own_graph():
    sims = run_concurrently(scenes(), device="cuda:0")
    assert all(s.use_graph and s._graphs for s in sims)
    assert len({id(g) for s in sims for g in s._graphs.values()}) == len(sims)


def test_a_run_that_blows_up_stops_alone_or_stops_all():
    """A NaN put into run 0's velocity at its second record: with errors="keep" that run ends in a BlowUpError (its
    simulation attached, stopped before its end) and run 1 runs through to the same state as alone; with the default
    "raise" the error comes out of the call."""
    from warp_rsph.guard import BlowUpError

    def inject(i, sim):
        if i == 0 and len(sim.history["step"]) == 3:
            u = sim.state.u.numpy().copy()
            u[7, 0] = np.nan
            sim.state.u.assign(u)

    out = run_concurrently(scenes(), device="cpu", precision="float64", callback=inject, errors="keep")
    assert isinstance(out[0], BlowUpError) and out[0].simulation.step_count < out[0].simulation.steps_to()
    alone = wr.Simulation(scenes()[1], device="cpu", precision="float64")
    alone.run()
    assert isinstance(out[1], wr.Simulation) and out[1].step_count == alone.step_count
    assert np.array_equal(out[1].state.u.numpy(), alone.state.u.numpy())
    with pytest.raises(BlowUpError):
        run_concurrently(scenes(), device="cpu", precision="float64", callback=inject)
    with pytest.raises(wr.SceneError, match="errors"):
        run_concurrently(scenes(), device="cpu", errors="ignore")


@wp.kernel
def _spin_then_flag(iterations: int, x: wp.array(dtype=float), flag: wp.array(dtype=int)):
    v = x[0]
    for _ in range(iterations):  # a long dependent chain on one thread: the stream stays busy for a while
        v = v * 0.9999999 + 1.0e-7
    x[0] = v
    flag[0] = 1


@pytest.mark.skipif(not wp.is_cuda_available(), reason="CUDA streams")
def test_on_cuda_host_copy_waits_for_its_own_stream_only():
    """A diagnostics read of one run (warp_rsph.state.host_copy, on the run's stream) must not wait for a busy kernel
    on another run's stream; ``wp.array.numpy()``, on the CUDA default stream, does."""
    from warp_rsph.state import host_copy

    busy, mine = wp.Stream("cuda:0"), wp.Stream("cuda:0")
    with wp.ScopedDevice("cuda:0"):
        x, flag = wp.zeros(1, dtype=float), wp.zeros(1, dtype=int)
        value = wp.array(np.arange(5, dtype=np.float32))
        wp.synchronize_device()
        wp.launch(_spin_then_flag, dim=1, inputs=[50_000_000, x, flag], stream=busy)
        with wp.ScopedStream(mine, sync_enter=False):
            got = host_copy(value)
            flag_seen = host_copy(flag)[0]  # a racy read of the other stream's flag, on this stream
        assert np.array_equal(got, np.arange(5, dtype=np.float32))
        assert flag_seen == 0, "host_copy waited for the busy stream"
        assert flag.numpy()[0] == 1  # the default stream's read waits for every stream: the kernel has ended
