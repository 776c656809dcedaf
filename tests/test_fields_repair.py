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
