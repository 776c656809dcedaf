"""The carried-state protocol (``warp_rsph.state.carried``): the arrays each part of a run declares are exactly what
a checkpoint holds and restores, what the guard keeps, and all that the next step needs from the past."""

import h5py
import pytest

import warp_rsph as wr
from warp_rsph.io.checkpoint import restore_simulation, save_checkpoint
from warp_rsph.outputs import gather_rule

RIGID = {"state", "xb", "ub", "center", "pos", "body_u", "body_w", "interior_dp", "phi", "inside"}
BODY_RATE = {"prev_inside", "prev_u"}  # numerics.ib_enclosed_rate = "body"
VOLUME_RATE = {"prev_inside", "volume_sums"}  # numerics.ib_enclosed_rate = "volume", the default
SWIMMER = {"state", "base", "acc", "xb", "ub", "center", "body_u", "mid_x", "mid_u", "interior_dp", "phi", "inside"}


def scene_2d(cells=(24, 24), length=(1.0, 1.0), **parts) -> wr.Scene:
    data = {"domain": {"dim": 2, "cells": list(cells), "length": list(length)},
            "fluid": {"reynolds": 20.0, "mach": 0.1, "velocity": 0.5, "length": 0.25},
            "initial": {"kind": "uniform", "velocity": [0.2, 0.1]}, "time": {"integrator": "rk2"},
            "output": {"diagnostics_every": 1, "guard_every": 1}, **parts}  # fmt: skip
    return wr.scene_from_dict(data)


def cylinder(**body) -> dict:
    return {"bodies": [{"kind": "cylinder", "center": [0.5, 0.5], "diameter": 0.25, **body}]}


def swimmer(name: str) -> wr.Scene:
    small = {"swimmer-2d": {"domain.cells": [64, 32], "domain.length": [2.0, 1.0], "bodies.0.center": [1.0, 0.5]},
             "swimmer-3d": {"domain.cells": [36, 12, 12], "domain.length": [1.5, 0.5, 0.5],
                            "bodies.0.center": [0.75, 0.25, 0.25]}}[name]  # fmt: skip
    return wr.load_scene(name).replace(**small, **{"output.diagnostics_every": 1, "output.guard_every": 1})


# every kind of scene, tiny, with the solver arrays its checkpoint holds (the datasets /solver/<name>, unchanged
# names: checkpoints written before must still load)
KINDS = {
    "periodic": (lambda: wr.load_scene("taylor-green").replace(**{"domain.cells": [16, 16],
                                                                   "output.guard_every": 1}), set()),  # fmt: skip
    "walls": (lambda: scene_2d(bodies=[{"kind": "wall", "axis": 1, "position": 0.0},
                                       {"kind": "wall", "axis": 1, "position": 0.5, "motion": "prescribed",
                                        "velocity": [0.1, 0.0]}]),  # fmt: skip
              {"bodies.force_acc"} | {f"bodies.motion.{k}" for k in RIGID}),
    "inflow-outflow": (lambda: scene_2d(cells=(32, 16), length=(4.0, 2.0), initial={"kind": "rest"},
                                        boundaries={"x": "inflow-outflow", "ramp_time": 0.05}), {"open_x.clock"}),
    "fixed": (lambda: scene_2d(**cylinder()), {"bodies.force_acc"}),
    "prescribed": (lambda: scene_2d(**cylinder(motion="prescribed", velocity=[0.3, 0.0], angular_velocity=[2.0])),
                   {"bodies.force_acc"} | {f"bodies.motion.{k}" for k in RIGID | VOLUME_RATE}),
    "free": (lambda: scene_2d(effects={"gravity": [0.0, -1.0]}, **cylinder(motion="free", density=1.5)),
             {"bodies.force_acc"} | {f"bodies.motion.{k}" for k in RIGID | VOLUME_RATE}),
    "free-paper-rate": (lambda: scene_2d(effects={"gravity": [0.0, -1.0]}, numerics={"ib_enclosed_rate": "fluid"},
                                         **cylinder(motion="free", density=1.5)),  # fmt: skip
                        {"bodies.force_acc"} | {f"bodies.motion.{k}" for k in RIGID}),
    "free-band": (lambda: scene_2d(effects={"gravity": [0.0, -1.0]},
                                   numerics={"ib_interior_depth": 1.0, "ib_enclosed_rate": "body"},
                                   **cylinder(motion="free", density=1.5)),  # fmt: skip
                  {"bodies.force_acc", "bodies.free_band"} | {f"bodies.motion.{k}" for k in RIGID | BODY_RATE}),
    "swimmer-2d": (lambda: swimmer("swimmer-2d"), {"bodies.force_acc"} | {f"bodies.swimmer.{k}" for k in SWIMMER}),
    "swimmer-3d": (lambda: swimmer("swimmer-3d"), {"bodies.force_acc"} | {f"bodies.swimmer.{k}" for k in SWIMMER}),
}


def declared(sim) -> dict:
    """The sum of what each part declares: particles, open boundary, bodies (their own and their motion's)."""
    found = {f"state/{k}": a for k, a in sim.state.carried_arrays().items()}
    sv = sim.solver
    if sv.open_x is not None:
        found.update({f"solver/open_x.{k}": a for k, a in sv.open_x.carried_arrays().items()})
    if sv.bodies is not None:
        found["solver/bodies.force_acc"] = sv.bodies.force_acc
        if sv.bodies.motion is not None:
            prefix = f"solver/bodies.{sv.bodies.motion_name}."
            found.update({prefix + k: a for k, a in sv.bodies.motion.carried_arrays().items()})
        if sv.bodies.free_band is not None:  # numerics.ib_interior_depth on a moving body
            found["solver/bodies.free_band"] = sv.bodies.free_band
    return found


def host(arrays: dict) -> dict:
    return {k: a.numpy().copy() for k, a in arrays.items()}


def assert_same(a: dict, b: dict, what: str) -> None:
    assert set(a) == set(b), what
    for k in a:
        assert a[k].dtype == b[k].dtype and a[k].tobytes() == b[k].tobytes(), f"{what}: {k} differs"


@pytest.mark.parametrize("kind", list(KINDS))
def test_checkpoint_round_trip_restores_what_the_parts_declare(kind, tmp_path):
    make, solver_names = KINDS[kind]
    a = wr.Simulation(make(), device="cpu", precision="float64")
    a.run(t_end=2 * a.dt)
    parts = declared(a)
    assert list(a.carried_arrays()) == list(parts)  # the run's carried state is the sum of the parts, nothing else
    assert {k.removeprefix("solver/") for k in parts if k.startswith("solver/")} == solver_names
    assert set(a.guard._copies) == set(parts)  # the guard's last good state: the same arrays

    path = save_checkpoint(tmp_path / "c.h5", a)
    with h5py.File(path) as f:
        stored = {f"{g}/{k}": f[g][k][()] for g in ("state", "solver") for k in f[g]}
        assert set(f) == {"state", "solver", "history"}  # no /control_volume without numerics.ghost_force
    assert_same(stored, host(parts), "checkpoint")
    b = restore_simulation(path, device="cpu")
    assert_same(host(b.carried_arrays()), host(parts), "restored")
    assert b.carried_scalars() == a.carried_scalars()

    # nothing else carries: two more steps from the restored state repeat the original run bit for bit
    before = host(parts)
    a.step(2)
    b.step(2)
    after = host(a.carried_arrays())
    assert_same(host(b.carried_arrays()), after, "two steps on")
    moved = [k for k in before if before[k].tobytes() != after[k].tobytes()]
    assert "state/u" in moved and (not solver_names or any(k.startswith("solver/") for k in moved))

    if not kind.startswith("swimmer") and kind != "walls":  # scenes that run over several ranks
        rules = {gather_rule(k) for k in parts}  # every carried array has a rule for the gather onto rank 0
        assert "owned" in rules


def test_snapshot_restores_every_carried_array():
    """The warm-up step before a CUDA graph capture (Simulation._load_modules) leaves every carried array as it was."""
    sim = wr.Simulation(KINDS["free"][0](), device="cpu", precision="float64")
    sim.step(1)
    before = host(sim.carried_arrays())
    sim._load_modules()
    assert_same(host(sim.carried_arrays()), before, "after the warm-up")


def test_gather_rule_refuses_an_undeclared_array():
    with pytest.raises(RuntimeError, match="no rule for the carried array 'solver/new_effect.x'"):
        gather_rule("solver/new_effect.x")
    assert all(gather_rule(f"state/{k}") == "owned" for k in wr.ParticleState.CARRIED)
