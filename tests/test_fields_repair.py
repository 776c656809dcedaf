"""fields.h5 on restart: a file whose links a killed write left broken (HDF5 refuses to change them) is rebuilt from
its readable frames up to the checkpoint and kept aside, instead of failing at the next frame."""

import h5py
import numpy as np
import pytest

from warp_rsph.io.hdf5 import FieldsWriter, OutputWarning, frame_index


def fields(value):
    return {"position": np.arange(8.0).reshape(4, 2), "velocity": np.full((4, 2), value)}


def frames_file(path, steps):
    w = FieldsWriter(path)
    for step in steps:
        w.write_frame(step, 0.1 * step, fields(float(step)), {"step": np.arange(step + 1)})
    return w


def test_a_restart_drops_the_history_past_the_checkpoint(tmp_path):
    path = tmp_path / "fields.h5"
    frames_file(path, [10, 20, 30])
    FieldsWriter(path, truncate_after=20)
    assert [f["step"] for f in frame_index(path)] == [10, 20]
    with h5py.File(path, "r") as f:
        assert "diagnostics" not in f  # the next frame writes the restored history
        assert list(f.attrs["restarts"]) == [20]


def test_broken_links_are_rebuilt_from_the_readable_frames(tmp_path, monkeypatch):
    path = tmp_path / "fields.h5"
    frames_file(path, [10, 20, 30])
    real = h5py.Group.__delitem__

    def broken(self, name):  # what HDF5 said of a file a kill -9 left mid-write
        if name == "diagnostics":
            raise KeyError("Couldn't delete link (unknown symbol table entry cache type)")
        return real(self, name)

    monkeypatch.setattr(h5py.Group, "__delitem__", broken)
    with pytest.warns(OutputWarning, match=r"kept aside as fields.h5.broken; 2 frame\(s\) up to step 20"):
        w = FieldsWriter(path, truncate_after=20)
    monkeypatch.setattr(h5py.Group, "__delitem__", real)
    assert (tmp_path / "fields.h5.broken").is_file()
    assert [f["step"] for f in frame_index(path)] == [10, 20]
    w.write_frame(40, 4.0, fields(40.0), {"step": np.arange(3)})
    assert [f["step"] for f in frame_index(path)] == [10, 20, 40]


def _set_superblock_eoa(path, eoa):
    data = bytearray(path.read_bytes())
    assert data[:8] == b"\x89HDF\r\n\x1a\n" and data[8] == 0  # h5py's default: a version 0 superblock
    data[40:48] = int(eoa).to_bytes(8, "little")
    path.write_bytes(bytes(data))


def test_frames_hidden_by_a_superblock_short_of_the_written_end_are_read_and_kept(tmp_path):
    """A kill -9 during a frame's write can leave on disk what HDF5 wrote past the superblock's recorded end of
    allocation, without the end's update (seen: 'Link iteration failed (addr overflow ...)' listing the frames):
    HDF5 alone then cannot list the complete earlier frames. Made here by setting the end back to the file's size
    before the last frame; the reader and the restart find every frame before it, and the restart keeps them."""
    path, steps = tmp_path / "fields.h5", [10 * k for k in range(1, 41)]
    w = FieldsWriter(path)
    unlistable = None
    for i, step in enumerate(steps):
        before = path.stat().st_size
        w.write_frame(step, 0.1 * step, fields(float(step)), {"step": np.arange(step + 1)})
        if i == 0:
            continue  # a kill in the first frame leaves no complete frame to keep
        probe = tmp_path / "probe.h5"
        probe.write_bytes(path.read_bytes())
        _set_superblock_eoa(probe, before)  # the kill: the superblock as it was before this frame
        try:
            with h5py.File(probe, "r") as f:
                list(f["fields"])
        except RuntimeError:
            unlistable = (i, probe)
            break
    assert unlistable is not None, "no frame moved the frames' symbol table past the old end: nothing tested"
    i, probe = unlistable
    assert [f["step"] for f in frame_index(probe)][:i] == steps[:i]  # every complete frame, as the restart reads it
    with pytest.warns(OutputWarning, match=rf"kept aside as probe.h5.broken; {i} frame\(s\) up to step {steps[i - 1]}"):
        FieldsWriter(probe, truncate_after=steps[i - 1])
    assert [f["step"] for f in frame_index(probe)] == steps[:i]
    with h5py.File(probe, "r") as f:  # the rebuilt file: any HDF5 reader lists it
        assert sorted(f["fields"]) == [f"step_{s:08d}" for s in steps[:i]]
        assert np.array_equal(f["fields"][f"step_{steps[i - 1]:08d}"]["velocity"][()], np.full((4, 2), steps[i - 1]))


def test_frames_are_listed_one_by_one_where_iterating_the_group_fails(tmp_path, monkeypatch):
    path = tmp_path / "fields.h5"
    frames_file(path, [10, 20, 30])
    real_iter = h5py.Group.__iter__

    def torn(self):  # what HDF5 said of a frames group a kill -9 left torn mid-write
        if self.name == "/fields":
            raise RuntimeError("Link iteration failed (free block size is zero?)")
        return real_iter(self)

    monkeypatch.setattr(h5py.Group, "__iter__", torn)
    assert [f["step"] for f in frame_index(path)] == [10, 20, 30]
    FieldsWriter(path, truncate_after=20)  # the restart's truncation lists the frames the same way
    monkeypatch.setattr(h5py.Group, "__iter__", real_iter)
    assert [f["step"] for f in frame_index(path)] == [10, 20]
