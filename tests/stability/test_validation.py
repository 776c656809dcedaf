"""Input validation before the first step: each bad scene is a SceneError naming the field and the limit; the
stability and model limits give way to --unsafe / Simulation(unsafe=True) with a warning."""

import math
import warnings

import pytest

import warp_rsph as wr
from warp_rsph.scene import MAX_MACH, StabilityWarning, UnsafeSceneWarning, scene_from_dict


def tg(**overrides) -> wr.Scene:
    return wr.load_scene("taylor-green").replace(**{"domain.cells": [16, 16], **overrides})


def cylinder(**body) -> dict:
    return {"domain": {"dim": 2, "cells": [32, 32]}, "initial": {"kind": "rest"},
            "bodies": [{"kind": "cylinder", "center": [0.5, 0.5], "diameter": 0.25, **body}]}  # fmt: skip


@pytest.mark.parametrize(
    "data, words",
    [
        ({"initial": {"kind": "uniform", "velocity": [math.nan, 0.0]}}, "initial.velocity must be finite"),
        ({"effects": {"body_force": [0.0, math.inf]}}, "effects.body_force must be finite"),
        ({"domain": {"dim": 2, "cells": [4, 2**21]}, "time": {}}, "<= 1048576 lattice nodes"),
        ({"domain": {"dim": 3, "cells": [2048, 2048, 1024], "length": [2.0, 2.0, 1.0]}}, "32-bit particle indices"),
        ({"fluid": {"velocity": 1e300, "mach": 1e-10}}, "speed of sound"),
        ({"output": {"usd_region": [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]}}, "output.usd_region has 3 components"),
        ({"boundaries": {"x": "inflow-outflow", "inflow_velocity": -1.0}}, "boundaries.inflow_velocity = -1.0"),
        ({"boundaries": {"x": "inflow-outflow", "sponge_length": 2.0}}, "boundaries.sponge_length = 2.0"),
        ({**cylinder(center=[0.5, 1.5])}, "bodies.0.center[1] = 1.5 is outside the domain [0, 1.0]"),
        ({**cylinder(diameter=0.1)}, "bodies.0 (cylinder): diameter 0.1 is under 4 lattice spacings"),
        ({**cylinder(velocity=[math.nan, 0.0])}, "bodies.0.velocity must be finite"),
        ({"domain": {"dim": 2, "cells": [32, 32]}, "bodies": [{"kind": "cylinder", "center": [0.5, 0.5],
          "diameter": 0.25, "name": "c"}, {"kind": "cylinder", "center": [0.2, 0.2], "diameter": 0.25, "name": "c"}]},
         "bodies.1: name 'c' is also the name of bodies.0"),
        ({"domain": {"dim": 2, "cells": [32, 16], "length": [2.0, 1.0]}, "boundaries": {"x": "inflow-outflow"},
          "bodies": [{"kind": "cylinder", "center": [0.1, 0.5], "diameter": 0.25}]}, "cut by the domain along axis 0"),
    ],
)  # fmt: skip
def test_bad_scene_names_field_and_limit(data, words):
    with pytest.raises(wr.SceneError) as err:
        scene_from_dict(data)
    assert words in str(err.value)


def test_mach_above_the_weakly_compressible_limit_needs_unsafe():
    scene = tg(**{"fluid.mach": 0.7})
    with pytest.raises(wr.SceneError) as err:
        wr.Simulation(scene, device="cpu")
    msg = str(err.value)
    assert f"fluid.mach = 0.7 exceeds {MAX_MACH}" in msg and "--unsafe" in msg
    with pytest.warns(UnsafeSceneWarning, match="fluid.mach = 0.7"):
        sim = wr.Simulation(scene, device="cpu", unsafe=True)
    assert sim.unsafe
    wr.Simulation(tg(**{"fluid.mach": MAX_MACH}), device="cpu")  # the limit itself is allowed


def test_flow_mach_counts_the_fastest_prescribed_speed():
    """A body moving at 6 U with Mach 0.1: flow Mach 0.6, refused; it also sets the advective and acoustic dt."""
    slow = scene_from_dict(cylinder(velocity=[0.5, 0.0]))
    fast = scene_from_dict(cylinder(velocity=[6.0, 0.0])).replace(**{"fluid.mach": 0.1})
    assert fast.max_speed == 6.0 and slow.max_speed == 1.0
    assert fast.time_step_limits()["advective"] == pytest.approx(slow.time_step_limits()["advective"] / 6.0)
    reasons = fast.unsafe_reasons()
    assert len(reasons) == 1 and "bodies.0.velocity" in reasons[0] and "flow Mach number of 0.6" in reasons[0]
    with pytest.raises(wr.SceneError, match="bodies.0.velocity"):
        wr.Simulation(fast, device="cpu")


def test_fixed_dt_above_the_limit_needs_unsafe():
    scene = tg()
    dt = 2.0 * scene.time_step_limits()["acoustic"]
    bad = scene.replace(**{"time.dt": dt})
    with pytest.raises(wr.SceneError, match="time.dt = .* exceeds the acoustic limit .*--unsafe"):
        wr.Simulation(bad, device="cpu")
    with pytest.warns(UnsafeSceneWarning, match="unsafe: time.dt"):
        sim = wr.Simulation(bad, device="cpu", unsafe=True)
    assert sim.dt == dt


def test_m4p_stability_warning_follows_the_acoustic_cell_reynolds_number():
    """Warned above c0 h / nu = 62.5 (measured: 90 and 125 blew up, 62.5 did not), silent at or below it."""
    with pytest.warns(StabilityWarning, match="c0 h / nu = 125"):
        wr.Simulation(tg(), device="cpu")  # 16^2, Re 100, Mach 0.05
    with warnings.catch_warnings():
        warnings.simplefilter("error", StabilityWarning)
        wr.Simulation(tg(**{"domain.cells": [32, 32]}), device="cpu")  # 62.5
        wr.Simulation(tg(**{"numerics.remesh": "m4p-eq17"}), device="cpu")
    with pytest.warns(StabilityWarning, match="effects.viscosity = false"):
        wr.Simulation(tg(**{"numerics.remesh": "m4p-eq17", "effects.viscosity": False}), device="cpu")


def test_every_builtin_scene_is_within_the_limits():
    for name in wr.builtin_scenes():
        assert wr.load_scene(name).unsafe_reasons() == [], name


def test_guard_settings_validated():
    with pytest.raises(wr.SceneError, match="output.guard_every"):
        tg(**{"output.guard_every": 0})
    with pytest.raises(wr.SceneError, match="output.guard_energy"):
        tg(**{"output.guard_energy": 0.5})
