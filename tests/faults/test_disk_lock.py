"""A full disk, a fields.h5 held open by another program, two runs on one folder: refused or stopped with one line,
nothing earlier lost, and the run continues to the same files as an uninterrupted one."""

import os
import shutil
import signal
import subprocess

import h5py
import pytest
from faultlib import (
    assert_prefix_kept,
    assert_same_run,
    cli,
    error_lines,
    frames,
    kill,
    restart_args,
    run_args,
    wait_for,
)


@pytest.mark.parametrize("limit_kib", [150, 300])
def test_full_disk_stops_cleanly_and_restarts(tmp_path, reference, limit_kib):
    """A file size limit (ulimit -f) in the middle of the field frames: exit 1, one line naming the file, no
    temporary file; with room again the run continues to the reference's files."""
    out = tmp_path / "run"
    res = cli(*run_args(out), limit_bytes=limit_kib * 1024)
    assert res.returncode == 1, res.stderr
    assert "Traceback" not in res.stderr and "Exception ignored" not in res.stderr
    (line,) = error_lines(res.stderr)
    assert f"to {out / 'fields.h5'}: the file size limit (ulimit -f) is reached" in line
    assert "--restart" in line
    assert not list(out.rglob("*.tmp*"))
    step = assert_prefix_kept(out, reference, upto_checkpoint=False)
    assert step > 0 and f"latest checkpoint {out / 'checkpoints' / f'step_{step:08d}.h5'}" in line
    res = cli(*restart_args(out))
    assert res.returncode == 0, res.stderr
    assert_same_run(out, reference)


def tmpfs_or_skip(path):
    """A small tmpfs at ``path`` (needs root and mount); skipped where it cannot be made."""
    path.mkdir()
    if not shutil.which("mount") or os.geteuid() != 0:
        pytest.skip("no mount here")
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=400k", "tmpfs", str(path)], capture_output=True)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {res.stderr.decode().strip()}")
    return path


def test_full_tmpfs_stops_cleanly(tmp_path, reference):
    disk = tmpfs_or_skip(tmp_path / "disk")
    try:
        out = disk / "run"
        res = cli(*run_args(out))
        assert res.returncode == 1, res.stderr
        assert "Traceback" not in res.stderr and "Exception ignored" not in res.stderr
        (line,) = error_lines(res.stderr)
        assert "no space left on the device" in line and str(out) in line
        assert not list(out.rglob("*.tmp*"))
        assert assert_prefix_kept(out, reference, upto_checkpoint=False) >= 0
        moved = tmp_path / "moved"
        shutil.copytree(out, moved)
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)
    res = cli(*restart_args(moved))
    assert res.returncode == 0, res.stderr
    assert_same_run(moved, reference)


def test_fields_held_open_elsewhere_is_refused_and_kept(tmp_path, reference):
    """Another program has fields.h5 open (HDF5's file lock): the restart is refused with exit 2 and one line, the
    file keeps every frame and no copy is put aside; once closed, the restart goes on."""
    out = tmp_path / "run"
    proc = cli(*run_args(out), wait=False)
    wait_for(out / "checkpoints" / "latest", proc)
    kill(proc)
    step = assert_prefix_kept(out, reference)
    before = frames(out / "fields.h5")
    with h5py.File(out / "fields.h5", "r"):
        res = cli(*restart_args(out))
        assert res.returncode == 2, res.stderr
        (line,) = error_lines(res.stderr)
        assert line == (f"warp-rsph: error: {out / 'fields.h5'} is open in another program (HDF5 file lock): close "
                        f"it there and run again; nothing was changed")  # fmt: skip
    assert frames(out / "fields.h5") == before
    assert not list(out.glob("fields.h5.*"))
    assert assert_prefix_kept(out, reference) == step
    res = cli(*restart_args(out))
    assert res.returncode == 0, res.stderr
    assert_same_run(out, reference)


def test_second_run_into_a_running_folder_is_refused(tmp_path, reference):
    """Two runs with --overwrite into one folder: the second is refused (exit 2, one line with the first one's pid)
    and the first one's files are those of the reference."""
    out = tmp_path / "run"
    first = cli(*run_args(out), wait=False)
    wait_for(out / "checkpoints" / "latest", first)
    os.kill(first.pid, signal.SIGSTOP)  # it holds the folder while the others try (however fast it would end)
    try:
        res = cli(*run_args(out, "--overwrite"))
        restart = cli(*restart_args(out))
    finally:
        os.kill(first.pid, signal.SIGCONT)
    assert res.returncode == 2, res.stderr
    (line,) = error_lines(res.stderr)
    assert line == (f"warp-rsph: error: output folder {out} is in use by another warp-rsph run (pid {first.pid}); "
                    f"wait for it to end or choose another --out")  # fmt: skip
    assert restart.returncode == 2 and "in use by another warp-rsph run" in restart.stderr
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    assert_same_run(out, reference)


def test_overwrite_keeps_files_that_are_not_the_runs(tmp_path):
    """--overwrite replaces a run's own files only: the user's files in the folder and in plots/, checkpoints/ and
    stage_clips/ stay."""
    out = tmp_path / "run"
    args = ["run", "--device", "cpu", "--set", "domain.cells=[16,16]", "--set", "output.usd_every=10", "--out",
            str(out), "--t-end", "0.01", "--quiet"]  # fmt: skip
    assert cli(*args).returncode == 0
    mine = [out / "notes.txt", out / "plots" / "mine.png", out / "checkpoints" / "keep.h5",
            out / "stage_clips" / "mine.usda"]  # fmt: skip
    for p in mine:
        p.parent.mkdir(exist_ok=True)
        p.write_text("mine")
    old = {p.name for p in (out / "stage_clips").iterdir()}
    res = cli(*args[:-3], "--t-end", "0.005", "--quiet", "--overwrite")
    assert res.returncode == 0, res.stderr
    assert all(p.read_text() == "mine" for p in mine)
    assert sorted(p.name for p in (out / "checkpoints").glob("step_*.h5")) == ["step_00000007.h5"]
    assert {p.name for p in (out / "stage_clips").iterdir()} < old | {"mine.usda"}  # the longer run's clips gone
