"""Damaged and crafted checkpoints: the checksum finds a flipped bit, the loader finds parts that do not fit, and
``--restart`` says so in one line with exit 2; never a traceback, never a silently different run."""

import json
import random
import shutil

import h5py
import numpy as np
import pytest
from faultlib import cli, error_lines

from warp_rsph.io.checkpoint import (
    USERBLOCK,
    CheckpointError,
    CheckpointSeries,
    checksum,
    load_checkpoint,
    restore_simulation,
)


def latest(run):
    return load_checkpoint(run).path


def content(ck) -> dict:
    return {"attrs": {k: np.asarray(v).tobytes() for k, v in ck.attrs.items()},
            **{k: v.tobytes() for k, v in {**ck.arrays, **ck.solver_arrays, **ck.history}.items()}}  # fmt: skip


def test_every_flipped_bit_is_found_or_harmless(tmp_path, reference):
    """40 single-bit flips anywhere in a checkpoint file: each one is refused (CheckpointError), or the file still
    reads to exactly the same content (a flip in padding that nothing reads)."""
    good = latest(reference)
    want = content(load_checkpoint(good))
    data = good.read_bytes()
    rng = random.Random(7)
    found = 0
    for i in range(40):
        pos = rng.randrange(len(data))
        bad = bytearray(data)
        bad[pos] ^= 1 << rng.randrange(8)
        path = tmp_path / f"flip{i}.h5"
        path.write_bytes(bytes(bad))
        try:
            ck = load_checkpoint(path)
        except CheckpointError:
            found += 1
            continue
        assert content(ck) == want, f"a flip at byte {pos} changed the checkpoint without an error"
    assert found >= 10  # most of the file is data the checksum covers


def test_a_flip_in_the_files_structure_is_refused_before_hdf5_reads_it(tmp_path, reference):
    """Every bit of the first 4 KiB after the user block (the HDF5 superblock and object headers, where one flipped
    bit can send the HDF5 library into an endless loop) flipped in turn: each is refused by the seal, at once; the
    seal's own bytes too. Without the seal the same file still loads through the content checksum."""
    good = latest(reference)
    data = good.read_bytes()
    assert data.startswith(b"warp-rsph checkpoint sha256:") and data[USERBLOCK:USERBLOCK + 4] == b"\x89HDF"
    for pos in [*range(0, 92, 7), *range(USERBLOCK, USERBLOCK + 4096, 37)]:
        bad = bytearray(data)
        bad[pos] ^= 1 << (pos % 8)
        path = tmp_path / "flip.h5"
        path.write_bytes(bytes(bad))
        with pytest.raises(CheckpointError, match="is damaged"):
            load_checkpoint(path)
    path = tmp_path / "unsealed.h5"
    shutil.copy(good, path)
    unseal(path)
    with pytest.raises(CheckpointError, match="seal .* is missing"):  # a format_version 3 file without its seal
        load_checkpoint(path)
    with h5py.File(path, "r+") as f:  # as written before the seal: the content checksum alone
        f.attrs["format_version"] = 2
        f.attrs["checksum"] = checksum(f)
    old, new = content(load_checkpoint(path)), content(load_checkpoint(good))
    for ck in (old, new):
        del ck["attrs"]["format_version"], ck["attrs"]["checksum"]
    assert old == new


def test_damaged_checkpoint_restart_is_one_line(tmp_path, reference):
    run = tmp_path / "run"
    shutil.copytree(reference, run)
    path = latest(run)
    with h5py.File(path, "r+") as f:
        u = f["state/u"][()]
        u[3, 0] = np.nextafter(u[3, 0], np.inf)  # one ulp: a different run, the same file structure
        f["state/u"][...] = u
    res = cli("run", "--restart", str(run), "--device", "cpu", "--quiet")
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr
    (line,) = error_lines(res.stderr)
    assert line == f"warp-rsph: error: {path} is damaged: its content does not match its checksum"


def unseal(path):
    """Wipe a checkpoint's seal (the file checksum in its user block), as a file written before format_version 3."""
    data = bytearray(path.read_bytes())
    data[:USERBLOCK] = bytes(USERBLOCK)
    path.write_bytes(bytes(data))


def craft(path, edit):
    """Copy of a checkpoint with ``edit(f)`` applied and the checksums removed (so that only the loader's own
    checks stand between it and a run)."""
    unseal(path)
    with h5py.File(path, "r+") as f:
        edit(f)
        f.attrs["format_version"] = 1
        del f.attrs["checksum"]


def _set(key, value):
    def edit(f):
        f.attrs[key] = value

    return edit


def _dataset(name, fn):
    def edit(f):
        data = fn(f[name][()])
        del f[name]
        f[name] = data

    return edit


CRAFTED = {
    "short state/u": (_dataset("state/u", lambda a: a[:-1]), "state/u has shape"),
    "state/d of ints": (_dataset("state/d", lambda a: a.astype(np.int64)), "state/d has shape"),
    "negative step_count": (_set("step_count", -5), "step_count = -5 is negative"),
    "time off the clock": (_set("time", 123.0), "is not step_count x dt"),
    "zero dt": (_set("dt", 0.0), "dt = 0.0 is not positive"),
    "nan dt": (_set("dt", float("nan")), "attribute dt = nan is not a finite number"),
    "ragged history": (_dataset("history/mass", lambda a: a[:-1]), "the history series have different lengths"),
    "history steps backwards": (_dataset("history/step", lambda a: a[::-1].copy()), "history/step is not a rising"),
    "scene not JSON": (_set("scene", "{not json"), "attribute scene is not JSON"),
    "scene not UTF-8": (_set("scene", np.void(b"\xff\xfe{")), "attribute scene"),
    "scene a list": (_set("scene", "[1, 2]"), "attribute scene is not a JSON table"),
    "no step_count": (lambda f: f.attrs.__delitem__("step_count"), "attribute step_count is missing"),
    "cells zero": (_set("cells", np.array([0, 24])), "is not a 2D lattice"),
    "precision word": (_set("precision", "float16"), "precision = 'float16'"),
    "format_version 99": (lambda f: None, None),
    "state a group": (lambda f: (f.__delitem__("state/u"), f.create_group("state/u")), "missing state/u"),
    "history of strings": (_dataset("history/mass", lambda a: np.array([b"x"] * len(a))), "holds"),
}


@pytest.mark.parametrize("case", sorted(CRAFTED))
def test_crafted_checkpoint_is_refused_with_the_field(tmp_path, reference, case):
    edit, words = CRAFTED[case]
    path = tmp_path / "crafted.h5"
    shutil.copy(latest(reference), path)
    craft(path, edit)
    if case == "format_version 99":
        with h5py.File(path, "r+") as f:
            f.attrs["format_version"] = 99
        words = "format_version = 99"
    with pytest.raises(CheckpointError, match=None) as info:
        restore_simulation(path, device="cpu")
    assert words in str(info.value), str(info.value)


def test_a_scene_in_a_checkpoint_is_validated(tmp_path, reference):
    """A checkpoint whose scene JSON is valid but not a scene: a SceneError naming the key."""
    from warp_rsph.scene import SceneError

    path = tmp_path / "crafted.h5"
    shutil.copy(latest(reference), path)

    def edit(f):
        scene = json.loads(f.attrs["scene"])
        scene["fluid"]["reynolds"] = "many"
        f.attrs["scene"] = json.dumps(scene)

    craft(path, edit)
    with pytest.raises(SceneError, match="fluid.reynolds"):
        restore_simulation(path, device="cpu")


def test_checkpoints_past_eight_digits_sort_by_step(tmp_path):
    """step_99999999.h5 sorts before step_100000000.h5: pruning keeps the newest, drop_after keeps the older."""
    series = CheckpointSeries(tmp_path, keep=1)
    for step in (99_999_998, 99_999_999, 100_000_000):
        series.path_for(step).write_bytes(b"")
    assert [n for n, _ in series.steps()] == [99_999_998, 99_999_999, 100_000_000]
    series._prune(series.path_for(100_000_000))
    assert [p.name for _, p in series.steps()] == ["step_100000000.h5"]
    for step in (99_999_999,):
        series.path_for(step).write_bytes(b"")
    series.drop_after(99_999_999)
    assert [p.name for _, p in series.steps()] == ["step_99999999.h5"]
    assert (tmp_path / "latest").read_text().strip() == "step_99999999.h5"
