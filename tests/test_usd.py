"""USD writer (warp_rsph/io/usd.py): frames on disk as they come, bodies as meshes or transforms, restart."""

import math

import numpy as np
import pytest

pxr = pytest.importorskip("pxr", reason="usd-core (a core dependency) is not installed here")
from pxr import Gf, Usd, UsdGeom  # noqa: E402

from warp_rsph.io.usd import UsdWriter, colormap, transform_matrix  # noqa: E402

FACES = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])
TET = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])


def open_stage(path):
    return Usd.Stage.Open(str(path))


def read_particles(path) -> tuple[list, list]:
    """(time codes, points per code) of /World/Particles, read from disk; nothing USD outlives the call, so the
    next call opens the files afresh instead of the layers USD caches while a stage holds them."""
    stage = open_stage(path)
    attr = UsdGeom.Points(stage.GetPrimAtPath("/World/Particles")).GetPointsAttr()
    codes = attr.GetTimeSamples()
    return codes, [np.array(attr.Get(c)) for c in codes]


def test_frames_are_on_disk_as_they_come(tmp_path):
    """After each frame the stage on disk opens with every frame so far (nothing is held until the end)."""
    w = UsdWriter(tmp_path / "stage.usda", time_scale=10.0)
    rng = np.random.default_rng(0)
    frames = []
    for k in range(3):
        x = rng.random((5 + k, 2))
        frames.append(x)
        assert w.write_particle_frame(0.1 * k, x, ids=np.arange(5 + k)) == float(k)
        codes, points = read_particles(tmp_path / "stage.usda")
        assert codes == [float(i) for i in range(k + 1)]
        for i, got in enumerate(points):  # variable point counts, z padded with 0
            np.testing.assert_allclose(got[:, :2], frames[i], rtol=1e-7)
            assert got.shape == (5 + i, 3) and np.all(got[:, 2] == 0)
    assert w.frame_count == 3
    stage = open_stage(tmp_path / "stage.usda")
    assert stage.GetStartTimeCode() == 0.0 and stage.GetEndTimeCode() == 2.0
    assert stage.GetRootLayer().customLayerData["warp_rsph:time_scale"] == 10.0
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    with pytest.raises(ValueError, match="not after the last one"):
        w.write_particle_frame(0.1, frames[0])


def test_body_frames_deforming_and_rigid(tmp_path):
    """A synthetic deforming mesh (points time-sampled) and a rigid one (rest points + time-sampled transform)."""
    w = UsdWriter(tmp_path / "stage.usda", time_scale=1.0)
    angles = [0.0, 0.5, 1.0]
    for k, a in enumerate(angles):
        w.write_particle_frame(k, np.zeros((2, 3)))
        w.write_body_frame("fin", k, points=TET * (1.0 + k), faces=FACES if k == 0 else None)
        quat = (0.0, 0.0, math.sin(a / 2), math.cos(a / 2))  # rotation by a about z, Warp's xyzw order
        w.write_body_frame("disc", k, points=TET if k == 0 else None, faces=FACES if k == 0 else None,
                           transform=((k, 2.0 * k, 0.0), quat))  # fmt: skip

    stage = open_stage(tmp_path / "stage.usda")
    fin = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Bodies/fin"))
    assert fin and list(fin.GetFaceVertexCountsAttr().Get()) == [3, 3, 3, 3]
    assert list(fin.GetFaceVertexIndicesAttr().Get()) == FACES.reshape(-1).tolist()
    assert fin.GetPointsAttr().GetTimeSamples() == [0.0, 1.0, 2.0]
    for k in range(3):
        np.testing.assert_allclose(np.array(fin.GetPointsAttr().Get(k)), TET * (1.0 + k))

    disc = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Bodies/disc"))
    assert disc.GetPointsAttr().GetTimeSamples() == []  # rest geometry, stored once
    np.testing.assert_allclose(np.array(disc.GetPointsAttr().Get()), TET)
    assert disc.GetXformOpOrderAttr().Get() == ["xformOp:transform"]
    op = disc.GetOrderedXformOps()[0]
    assert op.GetTimeSamples() == [0.0, 1.0, 2.0]
    for k, a in enumerate(angles):
        m = disc.ComputeLocalToWorldTransform(k)
        np.testing.assert_allclose(np.array(m.ExtractTranslation()), [k, 2.0 * k, 0.0], atol=1e-12)
        # the body-frame x axis ends up at (cos a, sin a, 0)
        x_axis = np.array(m.TransformDir(Gf.Vec3d(1, 0, 0)))
        np.testing.assert_allclose(x_axis, [math.cos(a), math.sin(a), 0], atol=1e-12)

    with pytest.raises(ValueError, match="rigid"):
        w.write_body_frame("disc", 3.0, points=TET)
    with pytest.raises(ValueError, match="needs faces"):
        w.write_body_frame("blob", 3.0, points=TET)
    with pytest.raises(ValueError, match="topology is fixed"):
        w.write_body_frame("fin", 3.0, points=TET, faces=FACES[::-1])


def test_transform_conventions_agree():
    """A wp.transform-style 7-vector and the equivalent column-vector 4x4 matrix give the same USD matrix."""
    a = 0.3
    p, q = (1.0, -2.0, 0.5), (math.sin(a / 2), 0.0, 0.0, math.cos(a / 2))  # about x
    col = np.eye(4)
    col[:3, :3] = [[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]]
    col[:3, 3] = p
    np.testing.assert_allclose(transform_matrix([*p, *q]), transform_matrix(col), atol=1e-15)
    np.testing.assert_allclose(transform_matrix((p, q)), transform_matrix(col), atol=1e-15)


def test_restart_drops_later_frames(tmp_path):
    w = UsdWriter(tmp_path / "stage.usda", time_scale=1.0)
    for k in range(4):
        w.write_particle_frame(k, np.full((3, 3), k, dtype=float))
        w.write_body_frame("fin", k, points=TET + k, faces=FACES if k == 0 else None)
    w2 = UsdWriter(tmp_path / "stage.usda", time_scale=123.0, truncate_after=1.0)  # keeps its own time scale
    assert w2.time_scale == 1.0
    w2.write_particle_frame(2, np.full((7, 3), 9.0))
    stage = open_stage(tmp_path / "stage.usda")
    pts = UsdGeom.Points(stage.GetPrimAtPath("/World/Particles")).GetPointsAttr()
    assert pts.GetTimeSamples() == [0.0, 1.0, 2.0]
    assert len(pts.Get(2.0)) == 7 and np.all(np.array(pts.Get(1.0)) == 1.0)
    fin = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Bodies/fin")).GetPointsAttr()
    assert fin.GetTimeSamples() == [0.0, 1.0]
    clips = sorted(p.name for p in (tmp_path / "stage_clips").glob("*.usdc"))
    assert clips == ["Bodies_fin.000000.usdc", "Bodies_fin.000001.usdc", "Particles.000000.usdc",
                     "Particles.000001.usdc", "Particles.000002.usdc"]  # fmt: skip


def test_colormap_ends():
    c = colormap(np.array([-1.0, 0.0, 0.5, 1.0, 2.0, np.nan]), 0.0, 1.0)
    assert c.shape == (6, 3) and c.dtype == np.float32
    np.testing.assert_allclose(c[0], c[1])  # clipped below
    np.testing.assert_allclose(c[3], c[4])  # clipped above
    assert not np.allclose(c[1], c[3]) and np.all((c >= 0) & (c <= 1))


def test_run_writes_body_prims(tmp_path):
    """A scene with a fixed body writes it at /World/Bodies/<name> as a mesh once: no transform, no time samples,
    beside the particles' frames; the stage passes the USD validators (defaultPrim, metersPerUnit, ...)."""
    from pxr import Usd, UsdGeom

    import warp_rsph as wr
    from warp_rsph.outputs import Outputs

    scene = wr.scene_from_dict({
        "domain": {"dim": 2, "cells": [24, 24]}, "initial": {"kind": "rest"},
        "bodies": [{"kind": "cylinder", "name": "cyl", "center": [0.5, 0.5], "diameter": 0.3}],
        "time": {"t_end": 0.004}, "output": {"usd_every": 2, "diagnostics_every": 2},
    })  # fmt: skip
    sim = wr.Simulation(scene, device="cpu")
    outputs = Outputs(sim, tmp_path)
    sim.run(outputs=outputs)
    outputs.finish(sim)
    stage = Usd.Stage.Open(str(tmp_path / "stage.usda"))
    prim = stage.GetPrimAtPath("/World/Bodies/cyl")
    assert prim and prim.IsA(UsdGeom.Mesh)
    pts = np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get())
    np.testing.assert_allclose(np.linalg.norm(pts[:, :2] - 0.5, axis=1), 0.15, atol=1e-6)
    assert not prim.GetAttribute("xformOp:transform") and not UsdGeom.Mesh(prim).GetPointsAttr().GetTimeSamples()
    assert not (tmp_path / "stage_clips" / "Bodies_cyl.000000.usdc").exists()
    particles = [p for p in stage.Traverse() if p.IsA(UsdGeom.Points)]
    assert len(particles) == 1 and len(particles[0].GetAttribute("points").GetTimeSamples()) >= 3
    assert usd_validation_errors(tmp_path / "stage.usda") == []


def usd_validation_errors(path) -> list[str]:
    """The errors of every validator usd-core registers (UsdValidation), on the stage at ``path``."""
    from pxr import Usd, UsdValidation

    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = UsdValidation.ValidationContext(validators).Validate(Usd.Stage.Open(str(path)))
    return [f"{e.GetName()}: {e.GetMessage()}" for e in errors]


@pytest.mark.parametrize("name", ["taylor-green", "cylinder", "swimmer-2d", "falling-sphere"])
def test_builtin_scenes_write_stages_the_validators_pass(tmp_path, name):
    """The built-in scenes write a USD stage by default (about 50 frames over the scene's run); a few steps of each,
    on a small lattice, pass every USD validator."""
    from warp_rsph.cli import main

    small = {"taylor-green": [], "cylinder": ["--set", "domain.cells=[96,48]", "--set", "domain.length=[7.5,3.75]",
             "--set", "bodies.0.center=[2.0,1.875]", "--set", "bodies.0.diameter=0.5"],
             "swimmer-2d": ["--set", "domain.cells=[64,32]"],
             "falling-sphere": ["--set", "domain.cells=[24,80,24]"]}[name]  # fmt: skip
    import warp_rsph as wr

    scene = wr.load_scene(name)
    steps = math.ceil(scene.time.t_end / scene.time_step(unsafe=True) - 1e-9)
    assert 40 <= steps / scene.output.usd_every <= 60
    out = tmp_path / "run"
    dt = scene.replace(**dict(wr.parse_override(s) for s in small[1::2])).time_step(unsafe=True)
    every = scene.output.usd_every
    t_end = str(2 * every * dt if name == "taylor-green" else 3 * dt)
    assert main(["run", name, *small, "--set", "output.usd_every=1" if name != "taylor-green" else "name=tg",
                 "--device", "cpu", "--out", str(out), "--t-end", t_end, "--quiet"]) == 0  # fmt: skip
    assert usd_validation_errors(out / "stage.usda") == []


def test_moving_body_and_swimmer_poses_follow_the_motion(tmp_path):
    """A prescribed rotating and translating cylinder: its world-space mesh at each USD frame is the body turned by
    Omega t about its centre moved by U t. The swimmer: its boundary points every frame (a deforming mesh), equal to
    the IB's points at the last frame, and a 3D swimmer's surface is a closed triangle mesh."""
    from pxr import Usd, UsdGeom

    import warp_rsph as wr
    from warp_rsph.outputs import Outputs, swimmer_faces
    from warp_rsph.swimmer import SwimmerShape, SwimmerTable

    omega, speed = 4.0, 0.5
    scene = wr.scene_from_dict({
        "domain": {"dim": 2, "cells": [24, 24]}, "initial": {"kind": "rest"},
        "bodies": [{"kind": "cylinder", "name": "cyl", "center": [0.4, 0.5], "diameter": 0.3, "motion": "prescribed",
                    "velocity": [speed, 0.0], "angular_velocity": [omega]}],
        "time": {"t_end": 0.02}, "output": {"usd_every": 5, "diagnostics_every": 5},
    })  # fmt: skip
    sim = wr.Simulation(scene, device="cpu")
    outputs = Outputs(sim, tmp_path / "cyl")
    sim.run(outputs=outputs)
    outputs.finish(sim)
    stage = Usd.Stage.Open(str(tmp_path / "cyl" / "stage.usda"))
    prim = stage.GetPrimAtPath("/World/Bodies/cyl")
    rest = np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get(), dtype=np.float64)  # body frame
    codes = prim.GetAttribute("xformOp:transform").GetTimeSamples()
    assert len(codes) >= 3
    scale = stage.GetRootLayer().customLayerData["warp_rsph:time_scale"]
    for code in codes:
        t = code / scale
        m = np.asarray(prim.GetAttribute("xformOp:transform").Get(code))  # row-vector convention
        world = np.c_[rest, np.ones(len(rest))] @ m
        c, s = np.cos(omega * t), np.sin(omega * t)
        expect = rest[:, :2] @ np.array([[c, s], [-s, c]]) + [0.4 + speed * t, 0.5]
        np.testing.assert_allclose(world[:, :2], expect, atol=1e-6)

    swim = wr.load_scene("swimmer-2d").replace(**{
        "domain.cells": [64, 32], "domain.length": [2.0, 1.0], "bodies.0.center": [1.0, 0.5], "time.t_end": 0.01,
        "output.usd_every": 4, "output.diagnostics_every": 4, "numerics.precision": "float64",
    })  # fmt: skip
    sim = wr.Simulation(swim, device="cpu")
    outputs = Outputs(sim, tmp_path / "swim")
    sim.run(outputs=outputs)
    outputs.finish(sim)
    stage = Usd.Stage.Open(str(tmp_path / "swim" / "stage.usda"))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Bodies/swimmer"))
    codes = mesh.GetPointsAttr().GetTimeSamples()
    assert len(codes) >= 2
    first, last = (np.asarray(mesh.GetPointsAttr().Get(c), dtype=np.float64) for c in (codes[0], codes[-1]))
    assert np.abs(last - first).max() > 1e-4  # it deforms
    xb = sim.solver.bodies.xb.numpy()[: sim.solver.bodies.swimmer.n_points]
    np.testing.assert_allclose(last[:, :2], xb[:, :2], atol=1e-6)
    assert list(mesh.GetFaceVertexCountsAttr().Get()) == [len(xb)]  # the outline polygon

    tab = SwimmerTable(SwimmerShape(), 3, 1.0 / 24.0)
    tris = swimmer_faces(tab, 3)
    assert tris.min() == 0 and tris.max() == tab.point_count - 1
    assert np.all([len(set(t)) == 3 for t in tris.tolist()])
    edges = {}
    for t in tris.tolist():
        for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
            key = (min(a, b), max(a, b))
            edges[key] = edges.get(key, 0) + 1
    assert set(edges.values()) == {2}  # closed surface: every edge shared by two triangles


def test_stage_callback_writes_particles_and_bodies_at_its_cadence(tmp_path):
    """The examples' --stage-path: frames at step 0, at the records on multiples of ``every``, and at the end."""
    import warp_rsph as wr
    from warp_rsph.io.usd import read_stage_summary
    from warp_rsph.outputs import stage_callback

    scene = wr.scene_from_dict({
        "domain": {"dim": 2, "cells": [16, 16]}, "initial": {"kind": "rest"}, "effects": {"body_force": [1.0, 0.0]},
        "bodies": [{"kind": "cylinder", "name": "cyl", "center": [0.5, 0.5], "diameter": 0.3}],
        "time": {"t_end": 0.00525, "dt": 5e-4}, "output": {"diagnostics_every": 2},
    })  # fmt: skip
    sim = wr.Simulation(scene, device="cpu")
    sim.run(callback=stage_callback(sim, tmp_path / "s.usda", every=4))
    summary = read_stage_summary(tmp_path / "s.usda")
    assert sim.step_count == 11
    assert summary["/World/Particles"]["codes"] == [0.0, 1.0, 2.0, 2.75]  # steps 0, 4, 8 and the last (11)
    assert summary["/World/Particles"]["counts"] == [256] * 4
    assert "/World/Bodies/cyl" in summary
    with pytest.raises(ValueError, match="color"):
        stage_callback(sim, tmp_path / "t.usda", every=4, color="pressure")
