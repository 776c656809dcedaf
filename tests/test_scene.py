"""Scene loading and validation: every bad input is an error that names the key."""

import math

import pytest

import warp_rsph as wr
from warp_rsph.scene import SceneError, load_scene, parse_override, scene_from_dict


def test_builtin_scenes_load():
    names = wr.builtin_scenes()
    assert {"taylor-green", "taylor-green-3d"} <= set(names)
    for name in names:
        scene = load_scene(name)
        assert scene.domain.particle_count == math.prod(scene.domain.cells)


def test_toml_file_roundtrip(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('name = "x"\n[domain]\ndim = 3\ncells = [8, 8, 16]\nlength = [1.0, 1.0, 2.0]\n')
    scene = load_scene(path)
    assert scene.domain.dim == 3 and scene.domain.h == pytest.approx(1.0 / 8.0)


@pytest.mark.parametrize(
    "data, key",
    [
        ({"domian": {}}, "domian"),
        ({"domain": {"dim": 2, "cells": [16, 16], "colour": 1}}, "domain.colour"),
        ({"domain": {"dim": 4}}, "domain.dim"),
        ({"domain": {"dim": 2, "cells": [16, -16]}}, "domain.cells"),
        ({"domain": {"dim": 3, "cells": [16, 16]}}, "domain"),
        ({"fluid": {"mach": "fast"}}, "fluid.mach"),
        ({"fluid": {"reynolds": -1.0}}, "fluid.reynolds"),
        ({"fluid": {"mach": 2.0}}, "fluid.mach"),
        ({"time": {"integrator": "rk3"}}, "time.integrator"),
        ({"time": {"dt": 0.0}}, "time.dt"),
        ({"numerics": {"remesh": "m6"}}, "numerics.remesh"),
        ({"effects": {"body_force": [0.0, 0.0, 1.0]}}, "effects.body_force"),
        ({"initial": {"kind": "uniform"}}, "initial"),
    ],
)
def test_bad_values_name_the_key(data, key):
    with pytest.raises(SceneError) as err:
        scene_from_dict(data)
    assert key in str(err.value)


def test_non_cubic_lattice_refused():
    with pytest.raises(SceneError, match="same on every axis"):
        scene_from_dict({"domain": {"dim": 2, "cells": [16, 32], "length": [1.0, 1.0]}})


def test_fixed_dt_beyond_limit_names_the_limit():
    scene = load_scene("taylor-green")
    limits = scene.time_step_limits()
    assert scene.time_step() == pytest.approx(min(limits.values()))
    with pytest.raises(SceneError, match="acoustic limit"):
        scene.replace(**{"time.dt": 2.0 * limits["acoustic"]}).time_step()
    low_re = scene.replace(**{"fluid.reynolds": 0.01, "fluid.mach": 0.9})
    with pytest.raises(SceneError, match="viscous limit"):
        low_re.replace(**{"time.dt": 1.5 * low_re.time_step_limits()["viscous"]}).time_step()
    ok = scene.replace(**{"time.dt": 0.5 * limits["acoustic"]})
    assert ok.time_step() == pytest.approx(0.5 * limits["acoustic"])


def test_viscous_limit_absent_when_inviscid():
    scene = load_scene("taylor-green").replace(**{"effects.viscosity": False})
    assert "viscous" not in scene.time_step_limits()


def test_overrides():
    assert parse_override("domain.cells=[32, 32]") == ("domain.cells", [32, 32])
    assert parse_override("time.integrator=rk4") == ("time.integrator", "rk4")
    assert parse_override("fluid.mach=0.1") == ("fluid.mach", 0.1)
    with pytest.raises(SceneError, match="key=value"):
        parse_override("fluid.mach")
    with pytest.raises(SceneError, match="unknown scene key 'fluid.colour'"):
        load_scene("taylor-green").replace(**{"fluid.colour": 1})


def test_missing_scene_file():
    with pytest.raises(SceneError, match="neither a file nor a built-in scene"):
        load_scene("no-such-scene.toml")


def test_invalid_toml(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[domain\n")
    with pytest.raises(SceneError, match="not valid TOML"):
        load_scene(path)


def test_domain_too_small_for_kernel():
    scene = load_scene("taylor-green").replace(**{"domain.cells": [4, 4]})
    with pytest.raises(SceneError, match="too small for the kernel"):
        wr.Simulation(scene, device="cpu")


def test_override_indexes_the_bodies_list():
    scene = wr.load_scene("cylinder")
    moved = scene.replace(**{"bodies.0.center": [8.0, 15.0], "domain.length": [30.0, 30.0], "domain.cells": [384, 384]})
    assert moved.bodies[0].center == (8.0, 15.0) and scene.bodies[0].center == (8.0, 7.5)
    for bad in ("bodies.1.center", "bodies.x.center", "bodies.0", "bodies.0.colour", "domain.cells.0"):
        with pytest.raises(wr.SceneError, match="unknown scene key"):
            scene.replace(**{bad: 1.0})


@pytest.mark.parametrize("name", ["sphere", "falling-sphere", "cylinder"])
def test_paper_coupling_is_one_option(name):
    """numerics.paper_coupling = true gives the scene with the paper's body coupling: the sphere scenes' interior depth
    and retraction back to 0 and the paper's enclosed-momentum rate, the same numerics as setting the three keys."""
    paper = wr.load_scene(name).replace(**{"numerics.paper_coupling": True}).numerics
    keys = wr.load_scene(name).replace(**{"numerics.ib_interior_depth": 0.0, "numerics.ib_retraction": 0.0,
                                          "numerics.ib_enclosed_rate": "fluid"}).numerics  # fmt: skip
    assert (paper.ib_interior_depth, paper.ib_retraction, paper.ib_enclosed_rate) == (0.0, 0.0, "fluid")
    assert paper.model_dump() == {**keys.model_dump(), "paper_coupling": True}


@pytest.mark.parametrize("name", ["cylinder", "falling-sphere"])
def test_second_order_coupling_is_one_option(name):
    """numerics.second_order_coupling = true gives the same numerics as setting the ghost coupling, Lambda_{4,2} with
    Eq. 17, the carried ghosts, the cubic fit and the control-volume force one by one, over the scene's own values
    and over another override of them; refused with the paper's coupling."""
    flag = {"numerics.second_order_coupling": True}
    one = wr.load_scene(name).replace(**flag).numerics
    keys = wr.load_scene(name).replace(**{"numerics.body_coupling": "ghost", "numerics.remesh": "lambda42-eq17",
                                          "numerics.ghost_remesh": True, "numerics.ghost_stress_fit": "cubic",
                                          "numerics.ghost_force": "control-volume", "numerics.ib_interior_depth": 0.0,
                                          "numerics.ib_retraction": 0.0}).numerics  # fmt: skip
    assert (one.body_coupling, one.remesh, one.ghost_remesh, one.ghost_stress_fit, one.ghost_force) == (
        "ghost", "lambda42-eq17", True, "cubic", "control-volume")
    assert one.model_dump() == {**keys.model_dump(), "second_order_coupling": True}
    later = wr.load_scene(name).replace(**flag).replace(**{"numerics.remesh": "m4p-eq17"}).numerics
    assert later.remesh == "lambda42-eq17"
    with pytest.raises(wr.SceneError, match="two different couplings"):
        wr.load_scene(name).replace(**flag, **{"numerics.paper_coupling": True})


def test_second_order_coupling_warns_below_its_lattice():
    """The option takes the coarse-lattice warning of numerics.ghost_remesh: the cylinder at Re 100 with d = 10 h
    (U h / nu = 10, above 100 / 11) warns, with d = 12 h it does not."""
    for cells, warned in (([80, 40], True), ([96, 48], False)):
        scene = wr.load_scene("cylinder").replace(**{
            "numerics.second_order_coupling": True, "domain.cells": cells, "domain.length": [8.0, 4.0],
            "bodies.0.center": [3.0, 2.0], "boundaries.sponge_length": 2.0})  # fmt: skip
        msgs = [m for m in scene.stability_warnings() if "numerics.ghost_remesh blew up" in m]
        assert bool(msgs) == warned, (cells, scene.domain.h, msgs)


def test_carried_ghosts_warn_in_3d_only():
    """numerics.ghost_remesh blew up the Re 100 sphere at d/8 and d/12 (docs/method.md, 'The ghost coupling in 3D'):
    the sphere scene with numerics.second_order_coupling warns so, with the ghost coupling alone it does not, and
    the cylinder with the option does not."""
    def carried(scene):
        return [m for m in scene.stability_warnings() if "numerics.ghost_remesh in 3D blew up" in m]

    sphere = wr.load_scene("sphere")
    assert carried(sphere.replace(**{"numerics.second_order_coupling": True}))
    assert not carried(sphere.replace(**{"numerics.body_coupling": "ghost", "numerics.ib_interior_depth": 0.0,
                                         "numerics.ib_retraction": 0.0}))  # fmt: skip
    assert not carried(wr.load_scene("cylinder").replace(**{"numerics.second_order_coupling": True}))


def test_sphere_scenes_take_the_interior_depth_and_the_retraction():
    for name in ("sphere", "falling-sphere"):
        n = wr.load_scene(name).numerics
        assert (n.ib_interior_depth, n.ib_retraction, n.paper_coupling) == (0.5, 0.1, False)
    with pytest.raises(wr.SceneError, match="paper_coupling is the paper's direct forcing"):
        wr.load_scene("sphere").replace(**{"numerics.paper_coupling": True, "numerics.body_coupling": "ghost"})


@pytest.mark.parametrize("over, words", [
    ({}, "numerics.ib_deep_density serves numerics.ib_interior_depth"),
    ({"numerics.ib_interior_depth": 1.0, "bodies.0.motion": "prescribed", "bodies.0.velocity": [0.1, 0.0]},
     "numerics.ib_deep_density serves fixed bodies"),
])
def test_deep_density_refused_where_it_does_not_serve(over, words):
    with pytest.raises(wr.SceneError, match=words):
        wr.load_scene("cylinder").replace(**{"numerics.ib_deep_density": True, **over})
