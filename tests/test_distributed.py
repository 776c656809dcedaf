"""Several MPI ranks (warp_rsph/distributed.py): 2 ranks under mpiexec give the diagnostics of one rank.

The two-rank runs are ``warp-rsph run --ranks 2`` subprocesses (the command re-launches itself under the venv's
mpiexec); the one-rank references run in this process first, which also fills Warp's kernel cache for them.
"""

import subprocess
import sys

import numpy as np
import pytest

from warp_rsph import Simulation, load_scene
from warp_rsph import scene_from_dict as load_scene_dict
from warp_rsph.scene import SceneError

mpi4py = pytest.importorskip("mpi4py", reason="mpi4py is not installed (pip install '.[mpi]')")

TG = ["--set", "domain.cells=[32,32]", "--set", "time.t_end=0.05", "--set", "output.diagnostics_every=15",
      "--set", "output.usd_every=45"]
# a coarse cylinder (d = 8 h) whose centre row is the face between the two slabs, started impulsively
CYLINDER = ["--set", "domain.cells=[96,48]", "--set", "domain.length=[12.0,6.0]", "--set",
            'bodies=[{kind="cylinder",name="cylinder",center=[4.0,3.0],diameter=1.0}]',
            "--set", "boundaries.sponge_length=3.0", "--set", 'initial.kind="uniform"',
            "--set", "initial.velocity=[1.0,0.0]", "--set", "boundaries.ramp_time=0.0", "--set", "time.t_end=0.1",
            "--set", "output.diagnostics_every=20"]  # fmt: skip


# moving bodies: a 48 x 48 periodic unit box, cylinder d = 8 h, RK2; both start just off the slab face y = 0.5 and
# cross it (body centre and boundary points change rank)
PRESCRIBED = {
    "domain": {"dim": 2, "cells": [48, 48]}, "initial": {"kind": "rest"},
    "fluid": {"reynolds": 20.0, "mach": 0.1, "velocity": 0.5, "length": 1.0 / 6.0},
    "time": {"t_end": 30.5 * 0.0008802816901408451, "integrator": "rk2"}, "output": {"diagnostics_every": 1},
    "bodies": [{"kind": "cylinder", "center": [0.43, 0.49], "diameter": 1.0 / 6.0, "motion": "prescribed",
                "velocity": [0.3, 0.5], "angular_velocity": [4.0]}],
}  # fmt: skip
FREE = {
    "domain": {"dim": 2, "cells": [48, 48]}, "initial": {"kind": "rest"}, "effects": {"gravity": [0.0, -20.0]},
    "fluid": {"reynolds": 50.0, "mach": 0.2, "velocity": 1.0, "length": 1.0 / 6.0},
    "time": {"t_end": 30.5 * 0.0008680555555555555, "integrator": "rk2"}, "output": {"diagnostics_every": 1},
    "bodies": [{"kind": "cylinder", "center": [0.47, 0.505], "diameter": 1.0 / 6.0, "motion": "free",
                "density": 1.5, "velocity": [0.0, -0.5], "angular_velocity": [2.0]}],
}  # fmt: skip
# run under mpiexec: every scene of argv[1] (JSON) on the ranks; rank 0 saves the history, the points it owned at the
# start and at the end (each rank's count), and its launch counts of the several-rank body kernels
MOVING_SCRIPT = """
import json, sys
import numpy as np
import warp_rsph as wr
from warp_rsph.distributed import world
comm = world()
out = {}
for i, d in enumerate(json.loads(sys.argv[1])):
    sim = wr.Simulation(wr.scene_from_dict(d), device="cpu", precision="float64", comm=comm)
    owned = [int(np.count_nonzero(sim.solver.bodies.dvb.numpy()))]
    sim.run()
    owned.append(int(np.count_nonzero(sim.solver.bodies.dvb.numpy())))
    owned = comm.gather(owned, root=0)
    c = sim.solver.launch_counts
    for k, v in sim.history_arrays().items():
        out[f"{i}.{k}"] = np.asarray(v)
    out[f"{i}.owned"] = np.asarray(owned)
    out[f"{i}.counts"] = np.array([c["place_points"], c["localize_points"], c["halo_sum"], sim.step_count])
if comm.Get_rank() == 0:
    np.savez(sys.argv[2], **out)
"""


def _run(out, scene, overrides, ranks=None):
    args = ["run", scene, "--device", "cpu", "--out", str(out), "--quiet", *overrides]
    if ranks is None:
        from warp_rsph.cli import main

        assert main(args) == 0
        return
    res = subprocess.run([sys.executable, "-m", "warp_rsph.cli", *args, "--ranks", str(ranks)], capture_output=True,
                         text=True, timeout=240)  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]


def _results(out):
    from warp_rsph.io.checkpoint import load_checkpoint
    from warp_rsph.io.hdf5 import read_diagnostics

    hist, _ = read_diagnostics(out / "diagnostics.h5")
    return hist, load_checkpoint(out).arrays


def test_two_ranks_taylor_green_match_one_rank_to_rounding(tmp_path):
    _run(tmp_path / "one", "taylor-green", TG)
    _run(tmp_path / "two", "taylor-green", TG, ranks=2)
    h1, s1 = _results(tmp_path / "one")
    h2, s2 = _results(tmp_path / "two")
    assert len(h1["time"]) == len(h2["time"]) > 3
    np.testing.assert_array_equal(h1["step"], h2["step"])
    for key in ("mass", "kinetic_energy", "acoustic_energy", "max_speed"):
        np.testing.assert_allclose(h2[key], h1[key], rtol=1e-13, atol=0, err_msg=key)
    # momentum is zero up to rounding: compare against the scale of sum |m u| (~ 0.6)
    np.testing.assert_allclose(h2["momentum"], h1["momentum"], rtol=0, atol=1e-15)
    # the gathered state of rank 0's checkpoint is the one-rank state, node by node
    for name in ("u", "drho0"):
        np.testing.assert_allclose(s2[name], s1[name], rtol=0, atol=1e-14, err_msg=name)
    # one HDF5 field file and one USD stage, written by rank 0 from the gathered state
    from warp_rsph.io.hdf5 import read_fields

    f1, m1 = read_fields(tmp_path / "one" / "fields.h5")
    f2, m2 = read_fields(tmp_path / "two" / "fields.h5")
    assert m2["step"] == m1["step"] > 0
    for name in ("position", "velocity", "density", "vorticity"):
        np.testing.assert_allclose(f2[name], f1[name], rtol=0, atol=1e-12, err_msg=name)
    clips = sorted(p.name for p in (tmp_path / "one" / "stage_clips").iterdir())
    assert len(clips) > 0 and sorted(p.name for p in (tmp_path / "two" / "stage_clips").iterdir()) == clips
    assert (tmp_path / "two" / "stage.usda").exists()


MASKED_FILTER = ["--set", "effects.filter_every=10", "--set", "effects.filter_body_band=2.0"]


@pytest.mark.parametrize("extra", [[], MASKED_FILTER], ids=["plain", "masked-filter"])
def test_two_ranks_cylinder_forces_match_one_rank(tmp_path, extra):
    """The cylinder's boundary points are split between the ranks (its centre row is the slab face), so the spread
    forcing of a particle near the face is summed in another order (own points, then the neighbour's added
    contributions): agreement to float64 rounding amplified over the run. Measured on CPU: relative difference of
    the force 7e-15 after 200 steps, of the totals 2e-15 (plain); the bound allows a factor of ~1000. With the
    body-masked filter every 10 steps the filter's stencil and its mask read the halo rows across the face, through
    the body."""
    _run(tmp_path / "one", "cylinder", CYLINDER + extra)
    _run(tmp_path / "two", "cylinder", CYLINDER + extra, ranks=2)
    h1, s1 = _results(tmp_path / "one")
    h2, s2 = _results(tmp_path / "two")
    assert len(h1["time"]) == len(h2["time"]) > 3
    f1, f2 = h1["body_force"], h2["body_force"]
    scale = np.abs(f1[-1]).max()
    assert scale > 0.05  # the drag of an impulsively started cylinder: a force to compare, not rounding noise
    assert np.abs(f2 - f1).max() < 1e-11 * scale, (f1[-1], f2[-1])
    for key in ("mass", "kinetic_energy", "acoustic_energy", "max_speed"):
        np.testing.assert_allclose(h2[key], h1[key], rtol=1e-12, atol=0, err_msg=key)
    np.testing.assert_allclose(s2["u"], s1["u"], rtol=0, atol=1e-11)


def test_two_ranks_moving_and_free_cylinders_match_one_rank(tmp_path):
    """A prescribed cylinder (translating and rotating) and a free one falling under gravity (density 1.5), each
    crossing the face between the 2 slabs during 31 RK2 steps, follow the same trajectory with the same forces and
    totals as on one rank. The body equations see the same global force on every rank (each boundary point's force
    from its one owner, the interior sums added in rank order); what differs from one rank is only the order of float64
    sums (spreading near the face, the interior and the totals' sums), amplified over the steps.

    Measured on CPU (max over the run, relative to the quantity's largest value): the prescribed body's state is
    identical (0: it does not depend on the fluid), the free body's 5.6e-16; the forces 4.3e-15; the totals 4.6e-14
    (kinetic energy of the free case; the others <= 4.5e-15). Allowed: ~100x those."""
    import json

    from warp_rsph.distributed import mpiexec_path

    scenes = [PRESCRIBED, FREE]
    res = subprocess.run([mpiexec_path(), "-n", "2", sys.executable, "-c", MOVING_SCRIPT, json.dumps(scenes),
                          str(tmp_path / "two.npz")], capture_output=True, text=True, timeout=240)  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    two = np.load(tmp_path / "two.npz")
    for i, d in enumerate(scenes):
        one = Simulation(load_scene_dict(d), device="cpu", precision="float64")
        one.run()
        h1 = one.history_arrays()
        h2 = {k: two[f"{i}.{k}"] for k in h1}
        steps = one.step_count
        assert steps == 31 and len(h1["time"]) == 32
        np.testing.assert_array_equal(h2["step"], h1["step"])
        # the several-rank kernels ran on the ranks only: a placement and a localisation per stage (and at set-up),
        # the force summed over the ranks before each stage of a free body's equations
        free = d["bodies"][0]["motion"] == "free"
        np.testing.assert_array_equal(two[f"{i}.counts"], [2 * steps + 1, 2 * steps + 1, 2 * steps if free else 0,
                                                           steps])  # fmt: skip
        counts = one.solver.launch_counts
        assert counts["place_points"] == 2 * steps + 1 and "localize_points" not in counts and "halo_sum" not in counts
        # the body crossed the face y = 0.5 and boundary points changed rank (every point has one owner)
        y = h1["body_position"][:, 0, 1]
        assert (y[0] - 0.5) * (y[-1] - 0.5) < 0, y[[0, -1]]
        owned = two[f"{i}.owned"]
        assert np.all(owned.sum(axis=0) == one.solver.bodies.points.count)
        assert not np.array_equal(owned[:, 0], owned[:, 1]), owned
        for key, tol in (("body_position", 1e-13), ("body_velocity", 1e-13), ("body_angular_velocity", 1e-13),
                         ("body_angle", 1e-13), ("body_force", 5e-13), ("mass", 5e-13), ("momentum", 5e-13),
                         ("kinetic_energy", 5e-12), ("acoustic_energy", 5e-13), ("max_speed", 5e-13)):  # fmt: skip
            scale = np.abs(h1[key]).max()
            assert scale > 0, key
            diff = np.abs(h2[key] - h1[key]).max()
            assert diff <= tol * scale, (key, diff / scale)
        assert np.abs(h1["body_force"][-1]).max() > 0.1  # a force to compare, not rounding noise
        if free:  # it fell faster under gravity than the fluid let it keep its start velocity, and turned
            assert h1["body_velocity"][-1, 0, 1] != h1["body_velocity"][0, 0, 1]
            assert h1["body_angle"][-1, 0, 2] > 0.01


def test_two_ranks_free_cylinder_outputs_are_the_one_rank_ones(tmp_path):
    """``warp-rsph run --ranks 2`` with a free cylinder in the stream: rank 0's checkpoint, gathered from the ranks,
    holds the body state, the moved geometry and the step's force as one rank's (each point's force summed over the
    ranks that owned it during the step). Measured: body state <= 2.2e-16, forces and enclosed momentum rate <=
    1.1e-14 (of ~0.8), u 2.9e-15; allowed ~100x."""
    free = ["--set", 'bodies=[{kind="cylinder",name="cylinder",center=[4.0,2.95],diameter=1.0,motion="free",'
            'density=1.5,velocity=[0.0,0.5],angular_velocity=[1.0]}]', *CYLINDER[:4], *CYLINDER[6:], "--set",
            "time.t_end=0.03", "--set", "output.diagnostics_every=10"]  # fmt: skip
    _run(tmp_path / "one", "cylinder", free)
    _run(tmp_path / "two", "cylinder", free, ranks=2)
    from warp_rsph.io.checkpoint import load_checkpoint

    c1, c2 = load_checkpoint(tmp_path / "one"), load_checkpoint(tmp_path / "two")
    assert sorted(c2.solver_arrays) == sorted(c1.solver_arrays) and "bodies.motion.xb" in c1.solver_arrays
    for name, a in c1.solver_arrays.items():
        b = c2.solver_arrays[name]
        fields = a.dtype.names or (None,)
        for f in fields:
            x, y = (a, b) if f is None else (a[f], b[f])
            np.testing.assert_allclose(y.astype(float), x.astype(float), rtol=0, atol=1e-12, err_msg=f"{name} {f}")
    assert np.abs(c1.solver_arrays["bodies.force_acc"]).max() > 0.1
    np.testing.assert_allclose(c2.arrays["u"], c1.arrays["u"], rtol=0, atol=1e-12)
    h1, h2 = c1.history, c2.history
    np.testing.assert_allclose(h2["body_position"], h1["body_position"], rtol=0, atol=1e-13)
    np.testing.assert_allclose(h2["body_force"], h1["body_force"], rtol=0, atol=1e-12)


def test_partition_on_one_rank_is_the_plain_run():
    """The partitioned path on a single rank (its halo is its own far rows) reproduces the plain run; the plain run
    has no halo, exchanges nothing and holds no partition."""
    from mpi4py import MPI

    scene = load_scene("taylor-green").replace(**{"domain.cells": [16, 16]})
    plain = Simulation(scene, device="cpu")
    part = Simulation(scene, device="cpu", comm=MPI.COMM_SELF)
    plain.step(10)
    part.step(10)
    assert plain.partition is None and plain.solver.halo is None
    assert "halo_exchange" not in plain.solver.launch_counts
    assert part.solver.launch_counts["halo_exchange"] == 10 * (2 * 2 + 1)  # RK2: state + div u per stage, + remesh
    assert part.state.count == 16 * (16 + 2 * part.partition.halo)
    t1, t2 = plain.totals(), part.totals()
    for key in ("mass", "kinetic_energy", "acoustic_energy", "max_speed"):
        assert t2[key] == pytest.approx(t1[key], rel=1e-14, abs=0), key
    owned = part.partition.owned
    np.testing.assert_allclose(part.state.u.numpy()[owned], plain.state.u.numpy(), rtol=0, atol=1e-14)
    assert part.guard.flow_energy == plain.guard.flow_energy  # the blow-up guard's reference is the whole lattice's


class FakeComm:
    def __init__(self, rank, size):
        self.rank, self.size = rank, size

    def Get_rank(self):
        return self.rank

    def Get_size(self):
        return self.size


def test_slabs_tile_the_lattice_and_split_the_cylinder_points():
    from warp_rsph.bodies import boundary_points
    from warp_rsph.distributed import Partition
    from warp_rsph.simulation import scene_lattice

    scene = load_scene("cylinder").replace(**{"domain.cells": [96, 48], "domain.length": [12.0, 6.0],
                                              "bodies": [{"kind": "cylinder", "name": "cylinder",
                                                          "center": [4.0, 3.0], "diameter": 1.0}]})  # fmt: skip
    lattice = scene_lattice(scene)
    x = boundary_points(scene).x
    parts = [Partition(scene, lattice, FakeComm(r, 3)) for r in range(3)]
    assert [(p.start, p.stop) for p in parts] == [(0, 16), (16, 32), (32, 48)]
    assert all(p.local.cells == (lattice.cells[0], 16 + 2 * p.halo) for p in parts)
    assert parts[1].local.origin[1] == pytest.approx((16 - parts[1].halo) * lattice.h)
    owned = [p.own_points(x) for p in parts]
    assert sorted(np.concatenate(owned).tolist()) == list(range(len(x)))  # every point has exactly one owner
    two = [Partition(scene, lattice, FakeComm(r, 2)).own_points(x) for r in range(2)]
    assert len(two[0]) > 0 and len(two[1]) > 0  # the test scene's cylinder straddles the face of the 2 slabs


def test_partition_refuses_too_many_ranks_and_unsupported_scenes():
    from mpi4py import MPI

    from warp_rsph.distributed import Partition, halo_width
    from warp_rsph.simulation import scene_lattice

    scene = load_scene("taylor-green").replace(**{"domain.cells": [16, 16]})
    assert halo_width(scene) == 3  # reach 2.5 * 1.0 + 2 * 0.1 = 2.7 cells; remeshing 3 rows
    assert halo_width(scene.replace(**{"effects.filter_every": 10})) == 5

    with pytest.raises(SceneError, match="too small for 8 ranks"):  # 16 rows are 2 per rank, under the halo width
        Partition(scene, scene_lattice(scene), FakeComm(1, 8))
    with pytest.raises(SceneError, match="hashgrid"):
        Simulation(scene.replace(**{"numerics.neighbours": "hashgrid"}), device="cpu", comm=MPI.COMM_SELF)
    wall = {"kind": "wall", "axis": 1, "position": 0.5, "motion": "prescribed", "velocity": [0.1, 0.0]}
    with pytest.raises(SceneError, match="walls run on one rank only"):
        Partition(scene.replace(bodies=[wall]), scene_lattice(scene), FakeComm(0, 2))
    swimmer = load_scene("swimmer-2d")
    with pytest.raises(SceneError, match="swimmer runs on one rank only"):
        Partition(swimmer, scene_lattice(swimmer), FakeComm(0, 2))


def test_two_ranks_bad_input_is_one_line_from_rank_0(tmp_path):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    res = subprocess.run([sys.executable, "-m", "warp_rsph.cli", "run", "--ranks", "2", "--device", "cpu", "--out",
                          str(out), "--set", "domain.cells=[16,16]", "--t-end", "0.001"], capture_output=True,
                         text=True, timeout=120)  # fmt: skip
    assert res.returncode == 2, res.stderr[-2000:]
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("warp-rsph: error")]
    assert len(lines) == 1 and "not empty" in lines[0], res.stderr
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


def test_two_ranks_free_sphere_matches_one_rank(tmp_path):
    """3D: a free sphere (density 1.5, gravity along -z, the slab axis) in a 24^3 periodic box, its centre just above
    the face z = 0.5 between the 2 slabs, a few RK2 steps: the same body state and forces as one rank (measured by hand
    9e-16 and 6.7e-15 relative; allowed ~100x)."""
    import json

    from warp_rsph.distributed import mpiexec_path

    sphere = {
        "domain": {"dim": 3, "cells": [24, 24, 24]}, "initial": {"kind": "rest"},
        "effects": {"gravity": [0.0, 0.0, -20.0]}, "fluid": {"reynolds": 50.0, "mach": 0.2, "length": 1.0 / 3.0},
        "time": {"t_end": 5.5 * 0.0014467592592592592, "integrator": "rk2"}, "output": {"diagnostics_every": 1},
        "bodies": [{"kind": "sphere", "center": [0.5, 0.5, 0.51], "diameter": 1.0 / 3.0, "motion": "free",
                    "density": 1.5, "velocity": [0.0, 0.0, -0.5]}],
    }  # fmt: skip
    one = Simulation(load_scene_dict(sphere), device="cpu", precision="float64")
    one.run()
    res = subprocess.run([mpiexec_path(), "-n", "2", sys.executable, "-c", MOVING_SCRIPT, json.dumps([sphere]),
                          str(tmp_path / "two.npz")], capture_output=True, text=True, timeout=240)  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    two = np.load(tmp_path / "two.npz")
    h1 = one.history_arrays()
    assert one.step_count == int(two["0.counts"][3]) >= 5
    owned = two["0.owned"]
    assert np.all(owned.sum(axis=0) == one.solver.bodies.points.count) and np.all(owned > 0)  # both ranks own points
    for key, tol in (("body_position", 1e-13), ("body_velocity", 1e-13), ("body_force", 5e-13), ("mass", 5e-13),
                     ("kinetic_energy", 5e-12)):  # fmt: skip
        scale = np.abs(h1[key]).max()
        assert scale > 0, key
        assert np.abs(two[f"0.{key}"] - h1[key]).max() <= tol * scale, key


WALLS_SCRIPT = """
import json, sys
import numpy as np
import warp_rsph as wr
from warp_rsph.distributed import world
comm = world()
sim = wr.Simulation(wr.scene_from_dict(json.loads(sys.argv[1])), device="cpu", precision="float64", comm=comm)
sim.run()
if comm.Get_rank() == 0:
    np.savez(sys.argv[2], **{k: np.asarray(v) for k, v in sim.history_arrays().items()})
"""


def test_two_ranks_fixed_walls_match_one_rank(tmp_path):
    """Fixed walls on 2 ranks: two walls normal to x (their points span both slabs) drive a channel along y, and a
    sliding wall lies on the face y = 0.5 between the slabs (its points on one rank, its forcing spread into the
    other's rows through the halo). Totals and wall forces as on one rank (measured: 0 for the mass, 4e-16 of the
    force, 2e-15 of the momentum; allowed ~100x)."""
    import json

    from warp_rsph.distributed import mpiexec_path

    walls = {
        "domain": {"dim": 2, "cells": [32, 32]}, "fluid": {"reynolds": 10.0, "mach": 0.1}, "initial": {"kind": "rest"},
        "effects": {"body_force": [0.0, 1.0]}, "time": {"t_end": 0.2}, "output": {"diagnostics_every": 50},
        "bodies": [{"kind": "wall", "axis": 0, "position": 0.25}, {"kind": "wall", "axis": 0, "position": 0.75},
                   {"kind": "wall", "axis": 1, "position": 0.5, "velocity": [0.2, 0.0]}],
    }  # fmt: skip
    one = Simulation(load_scene_dict(walls), device="cpu", precision="float64")
    one.run()
    res = subprocess.run([mpiexec_path(), "-n", "2", sys.executable, "-c", WALLS_SCRIPT, json.dumps(walls),
                          str(tmp_path / "two.npz")], capture_output=True, text=True, timeout=240)  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    two = np.load(tmp_path / "two.npz")
    h1 = one.history_arrays()
    assert np.abs(h1["body_force"]).max() > 0.5  # the walls hold a driven channel: forces to compare
    for key in ("mass", "momentum", "kinetic_energy", "body_force", "max_speed"):
        scale = np.abs(h1[key]).max()
        assert np.abs(two[key] - h1[key]).max() <= 2e-13 * scale, key
