"""Run outputs (warp_rsph/outputs.py): HDF5 field frames equal to the solver state, XDMF sidecar, vorticity, USD."""

import json
import math
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

import warp_rsph as wr
from warp_rsph.outputs import Outputs, usd_selection, vorticity


def tg(cells=16, dim=2, **overrides) -> wr.Scene:
    base = wr.load_scene("taylor-green" if dim == 2 else "taylor-green-3d")
    return base.replace(**{"domain.cells": [cells] * dim, "output.diagnostics_every": 5, **overrides})


def test_vorticity_taylor_green_2d_second_order():
    """omega_z = 2 k U cos(kx) cos(ky) for the 2D Taylor-Green field; the corrected gradient converges as h^2."""
    errors = []
    for n in (16, 32):
        sim = wr.Simulation(tg(n), device="cpu")
        x = sim.positions()
        k = 2.0 * math.pi
        exact = 2.0 * k * np.cos(k * x[:, 0]) * np.cos(k * x[:, 1])
        w = vorticity(sim)
        assert w.shape == (n * n,)
        errors.append(np.abs(w - exact).max() / np.abs(exact).max())
    assert errors[1] < 0.02 and errors[0] / errors[1] > 3.5, errors


def test_vorticity_taylor_green_3d_is_the_curl():
    sim = wr.Simulation(tg(12, dim=3), device="cpu")
    x = sim.positions()
    k = 2.0 * math.pi
    c, s = np.cos(k * x), np.sin(k * x)
    # u = (sin x cos y cos z, -cos x sin y cos z, 0): curl u = k (-c0 s1 s2, -s0 c1 s2, 2 s0 s1 c2)
    exact = k * np.stack([-c[:, 0] * s[:, 1] * s[:, 2], -s[:, 0] * c[:, 1] * s[:, 2],
                          2 * s[:, 0] * s[:, 1] * c[:, 2]], axis=1)  # fmt: skip
    w = vorticity(sim)
    assert w.shape == (12**3, 3)
    assert np.abs(w - exact).max() / np.abs(exact).max() < 0.2


@pytest.fixture(scope="module")
def fields_run(tmp_path_factory):
    """16^2 Taylor-Green for 23 steps with field frames every 10 steps (and the final one), no USD."""
    out = tmp_path_factory.mktemp("fields")
    scene = tg(16, **{"output.fields_every": 10, "time.t_end": 23 * 0.2 / 269})
    sim = wr.Simulation(scene, device="cpu")
    outputs = Outputs(sim, out)
    sim.run(outputs=outputs)
    outputs.finish(sim)
    return sim, out


def test_fields_layout(fields_run):
    sim, out = fields_run
    assert sim.step_count == 23
    n = 16 * 16
    with h5py.File(out / "fields.h5") as f:
        assert f.attrs["format"] == "warp-rsph fields"
        assert wr.scene_from_dict(json.loads(f.attrs["scene"])) == sim.scene
        assert f.attrs["precision"] == "float64" and list(f.attrs["cells"]) == [16, 16]
        frames = sorted(f["fields"])
        assert frames == ["step_00000000", "step_00000010", "step_00000020", "step_00000023"]
        for name in frames:
            g = f["fields"][name]
            assert g.attrs["time"] == pytest.approx(g.attrs["step"] * sim.dt, rel=1e-12)
            assert {k: g[k].shape for k in g} == {"position": (n, 3), "velocity": (n, 3), "density": (n,),
                                                   "volume": (n,), "vorticity": (n,)}  # fmt: skip
            assert np.all(g["position"][:, 2] == 0.0) and np.all(g["velocity"][:, 2] == 0.0)
        # the time series rides along, identical to the simulation's history
        hist = sim.history_arrays()
        assert set(f["diagnostics"]) == set(hist)
        for key, values in hist.items():
            np.testing.assert_array_equal(f["diagnostics"][key][()], values)


def test_last_frame_equals_solver_state(fields_run):
    sim, out = fields_run
    with h5py.File(out / "fields.h5") as f:
        g = f["fields"]["step_00000023"]
        np.testing.assert_array_equal(g["velocity"][:, :2], sim.state.u.numpy())
        np.testing.assert_array_equal(g["position"][:, :2], sim.positions())
        np.testing.assert_array_equal(g["density"][()], sim.densities())
        np.testing.assert_array_equal(g["volume"][()], sim.state.volumes())
        np.testing.assert_array_equal(g["vorticity"][()], vorticity(sim))
        assert np.abs(g["vorticity"][()]).max() > 10.0  # ~ 2 k U e^{-2 k^2 nu t}: not a field of zeros


def test_xdmf_points_at_every_frame(fields_run):
    sim, out = fields_run
    root = ET.parse(out / "fields.xdmf").getroot()
    series = root.find("Domain/Grid")
    assert series.get("CollectionType") == "Temporal"
    grids = series.findall("Grid")
    with h5py.File(out / "fields.h5") as f:
        frames = sorted(f["fields"].values(), key=lambda g: g.attrs["step"])
        assert len(grids) == len(frames) == 4
        for grid, g in zip(grids, frames, strict=True):
            assert float(grid.find("Time").get("Value")) == g.attrs["time"]
            assert grid.find("Topology").get("NumberOfElements") == "256"
            items = grid.findall(".//DataItem")
            paths = {it.text.split(":")[1] for it in items}  # the frame's fields, its lattice nodes, the topology
            assert paths == {f"{g.name}/{k}" for k in g if k != "position"} | {"/lattice/position",
                                                                                 "/lattice/connectivity"}
            for it in items:
                file, path = it.text.split(":")
                assert file == "fields.h5"
                assert tuple(int(d) for d in it.get("Dimensions").split()) == f[path].shape
                assert int(it.get("Precision")) == f[path].dtype.itemsize


def test_diagnostics_h5_stays_compatible(fields_run):
    sim, out = fields_run
    from warp_rsph.io.hdf5 import read_diagnostics

    series, attrs = read_diagnostics(out / "diagnostics.h5")
    assert json.loads(attrs["scene"])["domain"]["cells"] == [16, 16]
    np.testing.assert_array_equal(series["kinetic_energy"], sim.history_arrays()["kinetic_energy"])
    assert series["time"][-1] == pytest.approx(sim.time)


def test_usd_frames_of_a_run(tmp_path):
    """USD every 4 steps of every 3rd particle inside a box: frame count, time codes, points equal to the state."""
    from pxr import Usd, UsdGeom

    region = [[0.2, 0.0], [0.7, 0.5]]
    scene = tg(16, **{"output.fields_every": None, "output.usd_every": 4, "output.usd_stride": 3,
                      "output.usd_region": region, "output.usd_color": "vorticity",
                      "time.t_end": 10 * 0.2 / 269})  # fmt: skip
    sim = wr.Simulation(scene, device="cpu")
    outputs = Outputs(sim, tmp_path)
    sim.run(outputs=outputs)
    outputs.finish(sim)
    assert sim.step_count == 10 and not (tmp_path / "fields.h5").exists()

    idx = usd_selection(sim, 3, region)
    x_nodes = sim.state.lattice.node_positions()
    expect = [p for p in range(0, 256, 3) if 0.2 <= x_nodes[p, 0] <= 0.7 and 0.0 <= x_nodes[p, 1] <= 0.5]
    assert idx.tolist() == expect and 0 < len(expect) < 256 // 3

    stage = Usd.Stage.Open(str(tmp_path / "stage.usda"))
    pts = UsdGeom.Points(stage.GetPrimAtPath("/World/Particles"))
    codes = pts.GetPointsAttr().GetTimeSamples()
    assert codes == [0.0, 1.0, 2.0, 2.5]  # steps 0, 4, 8 and the last one, 10 (codes = step / usd_every)
    assert stage.GetStartTimeCode() == 0.0 and stage.GetEndTimeCode() == 2.5
    for c in codes:
        assert len(pts.GetPointsAttr().Get(c)) == len(expect)
        assert len(pts.GetDisplayColorPrimvar().Get(c)) == len(expect)
        assert list(pts.GetIdsAttr().Get(c)) == expect
    last = np.array(pts.GetPointsAttr().Get(2.5))
    np.testing.assert_allclose(last[:, :2], sim.positions()[idx], atol=1e-6)
    assert np.all(last[:, 2] == 0.0)
    w = np.array(UsdGeom.PrimvarsAPI(pts).GetPrimvar("vorticity").Get(2.5))
    np.testing.assert_allclose(w, vorticity(sim)[idx], rtol=1e-6, atol=1e-5)
    assert pts.GetDisplayColorPrimvar().GetInterpolation() == UsdGeom.Tokens.vertex


def test_usd_region_must_match_dim():
    """Refused with the scene (before any output folder exists), not only when the USD writer starts."""
    with pytest.raises(wr.SceneError, match="output.usd_region has 3 components but domain.dim = 2"):
        tg(16, **{"output.usd_every": 2, "output.usd_region": [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]})


def test_output_options_validated():
    with pytest.raises(wr.SceneError, match="output.usd_region"):
        tg(16, **{"output.usd_region": [[0.5, 0.0], [0.4, 1.0]]})
    with pytest.raises(wr.SceneError, match="output.fields_every"):
        tg(16, **{"output.fields_every": 0})
    with pytest.raises(wr.SceneError, match="output.usd_color"):
        tg(16, **{"output.usd_color": "pressure"})
    defaults = wr.Scene().output
    assert (defaults.fields_every, defaults.usd_every, defaults.checkpoint_every) == (100, None, None)


def test_progress_bar_shows_time_rate_and_eta():
    import io

    from warp_rsph.outputs import Progress

    sim = wr.Simulation(tg(16), device="cpu")
    buf = io.StringIO()
    bar = Progress(sim, total=20, file=buf)
    sim.step(10)
    bar.update(sim)
    text = buf.getvalue().replace("\r", "\n").strip().splitlines()[-1]
    bar.close()
    assert "10/20 steps" in text and f"t={sim.time:.5g}/{20 * sim.dt:.5g}" in text
    assert "step/s" in text and "<" in text  # rate, and elapsed<remaining (the ETA)


def test_fields_of_a_body_scene_carry_phi(tmp_path):
    """With a body the frames hold the level set, equal to the solver's, and cover the image layers too."""
    scene = wr.scene_from_dict({
        "domain": {"dim": 2, "cells": [32, 16], "length": [4.0, 2.0]},
        "fluid": {"reynolds": 50.0, "mach": 0.1},
        "initial": {"kind": "rest"},
        "boundaries": {"x": "inflow-outflow", "ramp_time": 0.5},
        "bodies": [{"kind": "cylinder", "center": [1.5, 1.0], "diameter": 0.5}],
        "output": {"diagnostics_every": 5, "fields_every": 5},
    })  # fmt: skip
    sim = wr.Simulation(scene, device="cpu")
    outputs = Outputs(sim, tmp_path)
    sim.run(t_end=5 * sim.dt, outputs=outputs)
    outputs.finish(sim)
    n = sim.state.count
    assert n > 32 * 16  # image layers
    with h5py.File(tmp_path / "fields.h5") as f:
        g = f["fields/step_00000005"]
        assert g["phi"].shape == (n,)
        np.testing.assert_array_equal(g["phi"][()], sim.solver.bodies.phi.numpy())
        phi = g["phi"][()]
        x = g["position"][:, :2]
        r = np.linalg.norm(x - np.array([1.5, 1.0]), axis=1)
        near = np.abs(r - 0.25) < 0.3
        np.testing.assert_allclose(phi[near], (r - 0.25)[near], atol=1e-6)  # signed distance to the circle
        assert "drag_coefficient" in f["diagnostics"]


def test_wall_clock_stops_the_run_at_its_cadence():
    """A WallClock limit already exceeded stops the run at the first step of its cadence, and the run ends
    normally (time and step count consistent, history recorded) instead of running to t_end."""
    from warp_rsph.outputs import WallClock

    scene = tg(8, **{"time.t_end": 1.0})
    sim = wr.Simulation(scene, device="cpu")
    sim.run(outputs=WallClock(1e-9, every=4))
    assert sim.step_count == 4, sim.step_count
    assert sim.time < scene.time.t_end
    assert np.isfinite(sim.history_arrays()["kinetic_energy"]).all()
    with pytest.raises(ValueError, match="limit"):
        WallClock(0.0)
