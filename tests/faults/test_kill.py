"""kill -9 at random moments of a run with fields, USD and checkpoints, and SIGTERM: nothing earlier is lost and
the run continues from its latest checkpoint to the same files as an uninterrupted run."""

import random
import signal
import subprocess
import sys
import time

import pytest
from faultlib import (
    assert_prefix_kept,
    assert_same_run,
    cli,
    error_lines,
    final_state,
    kill,
    restart_args,
    run_args,
    wait_for,
    wait_for_frames,
)

KILLS = 10
CHECKPOINT_EVERY = FIELDS_EVERY = 20  # as faultlib.SCENE


def test_kill_9_at_random_points_then_restart_is_bit_exact(tmp_path, reference):
    out = tmp_path / "run"
    rng = random.Random(20261216)
    interval = reference.run_seconds * CHECKPOINT_EVERY / final_state(reference)["step"]  # [s] between checkpoints
    proc = cli(*run_args(out), wait=False)
    wait_for(out / "checkpoints" / "latest", proc)  # the first kill comes once a checkpoint exists
    time.sleep(rng.uniform(0.0, 0.3))
    kill(proc)
    steps = [assert_prefix_kept(out, reference)]
    kills = 1
    while kills < KILLS:
        proc = cli(*restart_args(out), wait=False)
        wait_for_frames(out, proc, steps[-1] // FIELDS_EVERY + 1)  # stepping again: a frame after the checkpoint
        time.sleep(rng.uniform(0.0, interval))  # up to about one checkpoint interval further on, at random
        running = proc.poll() is None
        kill(proc)
        steps.append(assert_prefix_kept(out, reference))
        kills += running
        assert running or len(steps) < 3 * KILLS, "the restarts keep ending before their kill"
    assert min(steps) >= 0 and len(set(steps)) >= 4, steps  # kills at many points of the run, not one
    res = cli(*restart_args(out))
    assert res.returncode == 0, res.stderr
    assert_same_run(out, reference)


def test_sigterm_checkpoints_and_says_so(tmp_path, reference):
    out = tmp_path / "run"
    proc = cli(*run_args(out), wait=False)
    wait_for(out / "fields.h5", proc)
    time.sleep(0.3)
    err = kill(proc, signal.SIGTERM)
    assert proc.returncode == 143, err
    (line,) = error_lines(err)[-1:]
    step = assert_prefix_kept(out, reference)
    assert step > 0 and line.startswith(f"warp-rsph: terminated (SIGTERM) at step {step} ") and "--restart" in line
    res = cli(*restart_args(out))
    assert res.returncode == 0, res.stderr
    assert_same_run(out, reference)


@pytest.mark.parametrize("delay", [0.4, 1.0, 2.0])  # from Python's own start-up (site) on
def test_ctrl_c_while_starting_is_one_line(tmp_path, delay):
    """Ctrl-C while the command still imports Warp and builds the run: exit 130 and one line, never a traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "warp_rsph.cli", "run", "--device", "cpu", "--out",
                             str(tmp_path / "o"), "--quiet"], stderr=subprocess.PIPE, text=True)  # fmt: skip
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert error_lines(err)[-1:] and error_lines(err)[-1].startswith(("warp-rsph: interrupted", "warp-rsph: stopped"))
