"""The output files as other programs read them: fields.xdmf with meshio's TimeSeriesReader and VTK's XDMF reader
(where installed), the lattice stored once and the frames compressed."""

import h5py
import numpy as np
import pytest

import warp_rsph as wr
from warp_rsph.outputs import Outputs


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("formats")
    scene = wr.load_scene("taylor-green").replace(**{"domain.cells": [16, 16], "output.fields_every": 5,
                                                     "time.t_end": 12 * 0.2 / 269})  # fmt: skip
    sim = wr.Simulation(scene, device="cpu")
    outputs = Outputs(sim, out)
    sim.run(outputs=outputs)
    outputs.finish(sim)
    return out


def frames(out):
    with h5py.File(out / "fields.h5") as f:
        g = f["fields"]
        return [(float(g[n].attrs["time"]), {k: g[n][k][()] for k in g[n]}) for n in sorted(g)]


def test_meshio_reads_every_frame(run):
    meshio = pytest.importorskip("meshio")
    want = frames(run)
    with meshio.xdmf.TimeSeriesReader(run / "fields.xdmf") as reader:
        points, cells = reader.read_points_cells()
        assert reader.num_steps == len(want) == 4  # steps 0, 5, 10 and the last, 12
        assert cells[0].type == "vertex" and np.array_equal(cells[0].data[:, 0], np.arange(len(points)))
        for k, (time, data) in enumerate(want):
            t, point_data, _ = reader.read_data(k)
            assert t == time
            assert np.array_equal(points, data["position"])
            for name in ("velocity", "density", "volume", "vorticity"):
                assert np.array_equal(point_data[name], data[name]), name


def test_vtk_xdmf_reader_reads_the_last_frame(run):
    pytest.importorskip("vtkmodules.vtkIOXdmf2")
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline
    from vtkmodules.vtkIOXdmf2 import vtkXdmfReader

    reader = vtkXdmfReader()
    reader.SetFileName(str(run / "fields.xdmf"))
    reader.UpdateInformation()
    times = reader.GetOutputInformation(0).Get(vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    want = frames(run)
    assert list(times) == [t for t, _ in want]
    reader.UpdateTimeStep(times[-1])
    grid = reader.GetOutputDataObject(0)
    assert grid.GetNumberOfPoints() == len(want[-1][1]["position"])
    assert np.array_equal(vtk_to_numpy(grid.GetPoints().GetData()), want[-1][1]["position"])
    assert np.array_equal(vtk_to_numpy(grid.GetPointData().GetArray("velocity")), want[-1][1]["velocity"])


def test_lattice_once_and_frames_compressed(run):
    with h5py.File(run / "fields.h5") as f:
        lattice = f["lattice/position"]
        for name, g in f["fields"].items():
            assert isinstance(g.get("position", getlink=True), h5py.SoftLink), name
            assert np.array_equal(g["position"][()], lattice[()])
            for key in ("velocity", "vorticity"):
                assert g[key].compression == "gzip" and g[key].shuffle


def test_plot_colours_by_the_box_and_outlines_the_body(tmp_path):
    """The vorticity plot's colour range is that of the domain's box, not of the image layers beyond it (where an
    open boundary's particles may hold anything), and a body's outline comes from its level set."""
    from warp_rsph.plot import color_range, level_set_image

    img = np.zeros((4, 10))
    img[:, 2:8] = np.linspace(-0.5, 0.3, 6)
    img[:, 0], img[:, -1] = 50.0, np.nan  # image layers at x < 0 and x > L
    assert color_range(img, (-0.2, 0.8, 0.0, 0.4), (0.6, 0.4)) == 0.5
    scene = wr.scene_from_dict({
        "domain": {"dim": 2, "cells": [24, 24]}, "initial": {"kind": "rest"},
        "bodies": [{"kind": "cylinder", "name": "cyl", "center": [0.5, 0.5], "diameter": 0.3}],
        "time": {"t_end": 0.002}, "output": {"fields_every": 1},
    })  # fmt: skip
    sim = wr.Simulation(scene, device="cpu")
    outputs = Outputs(sim, tmp_path)
    sim.run(outputs=outputs)
    outputs.finish(sim)
    phi = level_set_image(tmp_path / "fields.h5")
    x = np.arange(24) / 24  # the lattice nodes
    inside = (x[None, :] - 0.5) ** 2 + (x[:, None] - 0.5) ** 2 < 0.15**2
    assert np.all(phi[inside] < 0) and np.all(phi[~inside] > -1.5 / 24)
