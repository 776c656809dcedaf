"""numerics.neighbour_tiles (kernels/sph.py eval_divergence_tiled, eval_momentum_rhs_tiled and the node-stencil forms
eval_divergence_on_nodes_tiled, eval_momentum_rhs_on_nodes_tiled): the 3D lattice passes by blocks of particles that
first copy their neighbours' fields into a shared-memory tile, then sum from it.

They form the lattice passes' sums over the same offsets in the same order from the same values, so they
give the same div u, correction matrices, density perturbations and du/dt: to 1e-12 of the largest value in float64
and 1e-5 in float32 (the CPU gives identical numbers). The lattices are not multiples of either box
(8 x 4 x 4 or 4 x 4 x 4) along any axis, so blocks overhang the lattice on every axis, and their halos wrap across
every periodic face.
"""

import numpy as np
import pytest
import warp as wp
from warp_rsph.kernels.sph import neighbour_tile_layout, sph_kernels

import warp_rsph as wr

CELLS = [14, 10, 9]  # 14 % 8, 14 % 4, 10 % 4 and 9 % 4 are not 0
TOL = {"float64": 1e-12, "float32": 1e-5}


def tiles_scene(cells=CELLS, **over) -> wr.Scene:
    return wr.load_scene("taylor-green-3d").replace(**{
        "domain.cells": list(cells), "domain.length": [c / cells[0] for c in cells],
        "numerics.neighbour_tiles": True, "output.usd_every": None, **over,
    })  # fmt: skip


def displace(sim, seed: int) -> None:
    """Random displacements within the table's limit (|d| <= numerics.max_displacement h), velocities, density
    perturbations and volume strains."""
    lat = sim.state.lattice
    rng = np.random.default_rng(seed)
    count = lat.count
    direction = rng.normal(size=(count, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    radius = sim.scene.numerics.max_displacement * lat.h * rng.uniform(0.0, 1.0, (count, 1)) ** (1.0 / 3.0)
    sim.state.set(d=direction * radius, u=rng.normal(size=(count, 3)), drho0=rng.uniform(-0.05, 0.05, count),
                  eps_v=rng.uniform(-0.05, 0.05, count))  # fmt: skip


def poisoned(*arrays) -> None:
    """NaN in every output before a pass: a particle that the pass does not write shows."""
    for a in arrays:
        a.assign(np.full((a.shape[0], *a.dtype._shape_), np.nan) if hasattr(a.dtype, "_shape_")
                 else np.full(a.shape, np.nan))  # fmt: skip


def run_passes(sim, kernels, tiled: bool, on_nodes: bool = False) -> dict:
    """div u (and B, rho - rho0 where the sums are reused) and du/dt of the state by the general or tiled passes, or
    by their node-stencil forms; the momentum pass reads the divergence pass's outputs of this call."""
    sv = sim.solver
    lat, parts, work, mom = sv.lattice_args(), sv.particle_args(), sv.work_args(), sv.momentum_args()
    launch = (dict(dim=sv.neighbour_tile_blocks, block_dim=sv.neighbour_tile_threads) if tiled
              else dict(dim=sim.state.count))  # fmt: skip
    run = wp.launch_tiled if tiled else wp.launch
    name = ("_on_nodes" if on_nodes else "") + ("_tiled" if tiled else "")
    stencil = [sv.node_stencil()] if on_nodes else []
    poisoned(sv.div_u, sv.pair_B, sv.rho_pert)
    run(getattr(kernels, "eval_divergence" + name), inputs=[lat, parts, work, *stencil], device=sim.device, **launch)
    out = {"div_u": sv.div_u.numpy().copy(), "B": sv.pair_B.numpy().copy(), "rho_pert": sv.rho_pert.numpy().copy()}
    poisoned(sv.dudt)
    run(getattr(kernels, "eval_momentum_rhs" + name), inputs=[lat, parts, mom, *stencil], device=sim.device,
        **launch)  # fmt: skip
    out["dudt"] = sv.dudt.numpy().copy()
    return out


@pytest.mark.parametrize("precision, kernel_width, viscosity, reuse_sums, box", [
    ("float64", 1.0, True, True, (4, 4, 4)),  # 8 x 4 x 4 would pass 48 KB in float64
    ("float64", 1.0, True, False, (4, 4, 4)),  # CUDA's: the momentum pass forms B and rho - rho0 itself
    ("float32", 1.0, True, True, (8, 4, 4)),
    ("float32", 1.0, True, False, (8, 4, 4)),
    ("float32", 1.2, True, False, (4, 4, 4)),  # a table of halo 3
    ("float64", 1.0, False, False, (8, 4, 4)),  # no viscosity: the momentum tile holds d, w, rho - rho0 only
], ids=["f64-reuse", "f64", "f32-reuse", "f32", "f32-halo3", "f64-inviscid"])  # fmt: skip
@pytest.mark.parametrize("cpu_blocks", [False, True], ids=["one-thread-blocks", "full-blocks"])
def test_tiled_passes_equal_the_lattice_passes(device, precision, kernel_width, viscosity, reuse_sums, box,
                                               cpu_blocks):  # fmt: skip
    """The tiled passes' div u, B, rho - rho0 and du/dt equal the general lattice passes' (module docstring) with
    particles displaced up to the table's limit, with volume strain, on the CPU both with blocks of one thread
    (one thread walks the box's particles) and of the full box (warp.config.enable_cpu_blocks: CUDA's layout)."""
    if device != "cpu" and (cpu_blocks or reuse_sums):
        pytest.skip("CUDA blocks are always the full box, and the CUDA solver forms the sums in each pass")
    saved = wp.config.enable_cpu_blocks
    wp.config.enable_cpu_blocks = cpu_blocks
    try:
        sim = wr.Simulation(tiles_scene(**{"numerics.kernel_width": kernel_width, "effects.viscosity": viscosity}),
                            device=device, precision=precision)  # fmt: skip
        sv = sim.solver
        assert sv.tile_box == box and sv.neighbour_tile_threads == np.prod(box)
        assert sv.offsets_margin == (3 if kernel_width > 1.0 else 2)
        displace(sim, seed=7)
        general = sph_kernels(3, sv.dtype, "lattice", sv.terms, reuse_sums)
        tiled = sph_kernels(3, sv.dtype, "lattice", sv.terms, reuse_sums, tile=(sv.tile_box, sv.offsets_margin))
        ref = run_passes(sim, general, tiled=False)
        got = run_passes(sim, tiled, tiled=True)
        # the first stage's: every particle on its node with volume h^3 (after remeshing)
        sim.state.set(d=np.zeros((sim.state.count, 3)), eps_v=np.zeros(sim.state.count))
        ref_nodes = run_passes(sim, general, tiled=False, on_nodes=True)
        got_nodes = run_passes(sim, tiled, tiled=True, on_nodes=True)
    finally:
        wp.config.enable_cpu_blocks = saved
    keys = ("div_u", "B", "rho_pert", "dudt") if reuse_sums else ("div_u", "dudt")
    for k in keys:
        assert np.all(np.isfinite(ref[k])) and np.all(np.isfinite(got[k])), k
        scale = np.abs(ref[k]).max()
        assert scale > 1e-2, k
        np.testing.assert_allclose(got[k], ref[k], rtol=0, atol=TOL[precision] * scale, err_msg=k)
    for k in ("div_u", "dudt"):
        assert np.all(np.isfinite(ref_nodes[k])) and np.all(np.isfinite(got_nodes[k])), k
        scale = np.abs(ref_nodes[k]).max()
        assert scale > 1e-2, k
        np.testing.assert_allclose(got_nodes[k], ref_nodes[k], rtol=0, atol=TOL[precision] * scale,
                                   err_msg=f"{k} on nodes")  # fmt: skip


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_a_run_with_neighbour_tiles_equals_one_without(device, precision):
    """Three RK2 steps of the 3D Taylor-Green vortex on 13^3 with numerics.neighbour_tiles on give the run's
    velocities and densities without it to rounding; every stage runs the tiled passes in place of the general ones
    (the first, every particle on its node, their node-stencil forms), and with the option off nothing tiled is
    built or launched. "auto" (the default) takes the tiles on CUDA in float32 only: elsewhere its run is the one
    without, bit for bit on the CPU."""
    out = {}
    auto_on = device.startswith("cuda") and precision == "float32"
    for on in (False, True, "auto"):
        scene = wr.load_scene("taylor-green-3d").replace(**{"domain.cells": [13] * 3, "numerics.neighbour_tiles": on,
                                                            "output.usd_every": None})  # fmt: skip
        sim = wr.Simulation(scene, device=device, precision=precision, graph=False)  # every launch counted
        used = auto_on if on == "auto" else on
        assert (sim.solver.sph_tiles is not None) == used and sim.solver.neighbour_tiles_used is used
        sim.step(3)
        out[on] = {"u": sim.state.u.numpy().astype(np.float64), "drho0": sim.state.drho0.numpy().astype(np.float64),
                   "counts": dict(sim.solver.launch_counts)}  # fmt: skip
    assert out["auto"]["counts"] == out[auto_on]["counts"]
    for k in ("u", "drho0"):
        if device == "cpu":
            np.testing.assert_array_equal(out["auto"][k], out[False][k], err_msg=k)
        else:  # CUDA's atomics may order the sums differently from run to run
            scale = np.abs(out[False][k]).max()
            np.testing.assert_allclose(out["auto"][k], out[False][k], rtol=0, atol=TOL[precision] * scale, err_msg=k)
    on, off = out[True]["counts"], out[False]["counts"]
    assert on["eval_divergence_tiled"] == on["eval_momentum_rhs_tiled"] == 3
    assert on["eval_divergence_on_nodes_tiled"] == on["eval_momentum_rhs_on_nodes_tiled"] == 3
    assert not any(name.startswith("eval_") and not name.endswith("_tiled") for name in on), on
    assert off["eval_divergence"] == off["eval_momentum_rhs"] == 3
    assert off["eval_divergence_on_nodes"] == off["eval_momentum_rhs_on_nodes"] == 3
    assert not any("tiled" in name for name in off)
    for k in ("u", "drho0"):
        scale = np.abs(out[False][k]).max()
        assert scale > 1e-4, k
        np.testing.assert_allclose(out[True][k], out[False][k], rtol=0, atol=TOL[precision] * scale, err_msg=k)


@pytest.mark.parametrize("over, words", [
    ({"domain.dim": 2, "domain.cells": [16, 16], "domain.length": None}, "needs domain.dim = 3"),
    ({"numerics.neighbours": "hashgrid"}, "needs numerics.neighbours = 'lattice'"),
    ({"numerics.wall_reflection": True, "initial.kind": "rest",
      "bodies": [{"kind": "wall", "axis": 1, "position": 0.25}, {"kind": "wall", "axis": 1, "position": 0.75}]},
     "cannot go with numerics.wall_reflection"),
], ids=["2d", "hashgrid", "wall-reflection"])  # fmt: skip
def test_neighbour_tiles_refused_where_the_tile_does_not_serve(over, words):
    """The scene refuses numerics.neighbour_tiles = true where the tiled passes do not apply, naming the key and why;
    "auto" is not refused there (it takes the plain passes)."""
    with pytest.raises(wr.SceneError, match="numerics.neighbour_tiles") as err:
        tiles_scene(cells=[16, 16, 16], **over)
    assert words in str(err.value)
    assert tiles_scene(cells=[16, 16, 16], **{**over, "numerics.neighbour_tiles": "auto"}).numerics.neighbour_tiles \
        == "auto"


# (option, cuda, dim, precision, neighbours, partitioned, wall reflection, halo): the default table reaches 2 nodes,
# kernel_width 3 reaches 7 (no 4 x 4 x 4 tile fits 48 KB)
CUDA_3D = dict(cuda=True, dim=3, precision="float32", neighbours="lattice", partitioned=False, wall_reflection=False,
               halo=2)  # fmt: skip
AUTO_CASES = [
    ({}, True),
    ({"halo": 3}, True),  # a wider table: the 4 x 4 x 4 box
    ({"cuda": False}, False),
    ({"dim": 2}, False),
    ({"precision": "float64"}, False),
    ({"neighbours": "hashgrid"}, False),
    ({"partitioned": True}, False),
    ({"wall_reflection": True}, False),
    ({"halo": 7}, False),
    ({"cuda": False, "dim": 2, "precision": "float64"}, False),
    ({"cuda": False, "precision": "float64", "halo": 7}, False),
]


@pytest.mark.parametrize("over, expected", AUTO_CASES,
                         ids=["cuda-3d-f32", "halo3", "cpu", "2d", "f64", "hashgrid", "ranks", "wall-reflection",
                              "layout-too-big", "cpu-2d-f64", "cpu-f64-halo7"])  # fmt: skip
@pytest.mark.parametrize("viscosity", [True, False])
def test_neighbour_tiles_auto_rule(over, expected, viscosity):
    """numerics.neighbour_tiles = "auto" takes the tiles on a CUDA device, 3D, float32, lattice neighbours, one
    rank, no viscous wall reflection, the tile within 48 KB, and the plain passes if any one of these fails; true and
    false are taken as given (their refusals are the scene's and the solver's)."""
    from warp_rsph.solver import neighbour_tiles_chosen

    case = {**CUDA_3D, **over, "viscosity": viscosity}
    assert neighbour_tiles_chosen("auto", **case) is expected
    assert neighbour_tiles_chosen(True, **case) is True
    assert neighbour_tiles_chosen(False, **case) is False
    if over.get("halo") == 7:
        assert neighbour_tile_layout(7, 4, viscosity) is None


def test_neighbour_tiles_default_auto_builds_nothing_tiled_on_the_cpu(monkeypatch):
    """The default is "auto"; on the CPU it builds no tiled kernels (sph_kernels is never asked for a tile), launches
    none, and the run's attributes record the plain passes; a table too wide for any tile is no error with "auto"."""
    import warp_rsph.solver as solver_module
    from warp_rsph.outputs import run_attrs

    tiles_asked = []
    built = solver_module.sph_kernels

    def recording(*args, **kwargs):
        tiles_asked.append(kwargs.get("tile", args[5] if len(args) > 5 else None))
        return built(*args, **kwargs)

    monkeypatch.setattr(solver_module, "sph_kernels", recording)
    scene = tiles_scene(cells=[16, 16, 16], **{"numerics.neighbour_tiles": "auto"})
    assert wr.load_scene("taylor-green-3d").numerics.neighbour_tiles == "auto"
    for precision in ("float32", "float64"):
        sim = wr.Simulation(scene, device="cpu", precision=precision, graph=False)
        assert sim.solver.neighbour_tiles_used is False and sim.solver.sph_tiles is None
        assert not any(name.endswith("_tiled") for name in vars(sim.solver.sph))
        assert run_attrs(sim)["neighbour_tiles"] is False
    sim.step(1)
    assert not any("tiled" in name for name in sim.solver.launch_counts), sim.solver.launch_counts
    wide = wr.Simulation(scene.replace(**{"numerics.kernel_width": 3.0}), device="cpu", precision="float32")
    assert wide.solver.sph_tiles is None
    assert tiles_asked and all(t is None for t in tiles_asked), tiles_asked
    on = wr.Simulation(tiles_scene(cells=[16, 16, 16]), device="cpu", precision="float32")
    assert on.solver.neighbour_tiles_used is True and run_attrs(on)["neighbour_tiles"] is True
    assert tiles_asked[-1] == ((8, 4, 4), 2)


@pytest.mark.parametrize("value", ["yes", "on", "true", 1])
def test_neighbour_tiles_takes_true_false_or_auto_only(value):
    with pytest.raises(wr.SceneError, match="numerics.neighbour_tiles"):
        tiles_scene(**{"numerics.neighbour_tiles": value})


def test_neighbour_tiles_refused_beyond_the_shared_memory():
    """A table too wide for a 4 x 4 x 4 box's tile within 48 KB (kernel_width 3: halo 7) is refused at set-up."""
    assert neighbour_tile_layout(7, 4, True) is None
    assert neighbour_tile_layout(2, 4, True) == ((8, 4, 4), 768, 768 * 9 * 4)
    assert neighbour_tile_layout(2, 4, False) == ((8, 4, 4), 768, 768 * 7 * 4)  # the divergence tile, the larger
    with pytest.raises(wr.SceneError, match="numerics.neighbour_tiles: the offset table reaches 7 nodes"):
        wr.Simulation(tiles_scene(cells=[16, 16, 16], **{"numerics.kernel_width": 3.0}), device="cpu",
                      precision="float32")  # fmt: skip


def test_bench_times_neighbour_tiles_off_and_on(capsys):
    """bench --neighbour-tiles off on: a 3D lattice row each (the second's neighbours 'lattice tiles'), then the
    speed-up of on over off from those rows."""
    from warp_rsph.cli import main

    code = main(["bench", "--device", "cpu", "--dim", "3", "--cells", "12", "--neighbours", "lattice", "--repeats",
                 "1", "--steps", "1", "--neighbour-tiles", "off", "on"])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0, err
    rows = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in out.splitlines() if ln.startswith("| cpu")]
    assert [r[4] for r in rows] == ["lattice", "lattice tiles"]
    ms = [float(r[8]) for r in rows]
    table = out.split("neighbour tiles, against the first given:")[1]
    line = next(ln for ln in table.splitlines() if ln.startswith("| 3 |"))
    cells = [c.strip() for c in line.strip().strip("|").split("|")]
    assert cells[:5] == ["3", "12x12x12", "scatter", "float64", "rk2"]
    assert [float(c) for c in cells[5:7]] == ms
    assert float(cells[7].rstrip("x")) == pytest.approx(ms[0] / ms[1], abs=0.01)


@pytest.mark.parametrize("argv, line", [
    (["--neighbour-tiles", "on"], "warp-rsph: error: --neighbour-tiles on needs --dim 3 --neighbours lattice"),
    (["--dim", "3", "--neighbours", "lattice", "--neighbour-tiles", "off", "on", "--baseline", "."],
     "warp-rsph: error: --neighbour-tiles compares"),
    (["--scene", "sphere", "--neighbour-tiles", "on"], "warp-rsph: error: --scene times each scene at its own"),
])  # fmt: skip
def test_bench_neighbour_tiles_refused_where_it_does_not_apply(tmp_path, monkeypatch, capsys, argv, line):
    from warp_rsph.cli import main

    monkeypatch.chdir(tmp_path)
    code = main(["bench", "--device", "cpu", *argv])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and err.startswith(line), err


def test_neighbour_tiles_refused_on_several_ranks():
    """A partitioned run (warp_rsph/distributed.py) refuses numerics.neighbour_tiles before anything is allocated."""
    from warp_rsph.distributed import check_scene

    check_scene(tiles_scene(**{"numerics.neighbour_tiles": False}))
    check_scene(tiles_scene(**{"numerics.neighbour_tiles": "auto"}))  # the plain passes on several ranks
    with pytest.raises(wr.SceneError, match="numerics.neighbour_tiles runs on one rank only"):
        check_scene(tiles_scene())


@pytest.mark.parametrize("coupling", ["direct-forcing", "ghost"])
def test_a_sphere_in_an_open_channel_with_neighbour_tiles_equals_one_without(coupling):
    """The tiled passes read what the general ones read with bodies and an inflow-outflow boundary too (the operators'
    velocity with the ghost coupling's band filled in, the image layers, the sponge from the particle's own
    displacement): one RK4 step of a sphere in a 46 x 24 x 24 channel (image layers included) gives the same
    velocities and densities with numerics.neighbour_tiles on and off."""
    base = wr.load_scene("sphere").replace(**{
        "domain.cells": [36, 24, 24], "domain.length": [6.0, 4.0, 4.0], "boundaries.sponge_length": 1.5,
        "boundaries.ramp_time": 0.0, "bodies.0.center": [2.0, 2.0, 2.0], "numerics.body_coupling": coupling,
        "output.usd_every": None, "output.fields_every": None,
        **({"numerics.ib_interior_depth": 0.0, "numerics.ib_retraction": 0.0} if coupling == "ghost" else {}),
    })  # fmt: skip
    out = {}
    for on in (False, True):
        sim = wr.Simulation(base.replace(**{"numerics.neighbour_tiles": on}), device="cpu", precision="float64",
                            graph=False)  # fmt: skip
        sim.step(1)
        out[on] = {"u": sim.state.u.numpy(), "drho0": sim.state.drho0.numpy(), "counts": sim.solver.launch_counts}
    assert out[True]["counts"]["eval_divergence_tiled"] == out[True]["counts"]["eval_momentum_rhs_tiled"] == 3
    assert out[True]["counts"]["eval_divergence_on_nodes_tiled"] == 1 and "eval_divergence" not in out[True]["counts"]
    for k in ("u", "drho0"):
        scale = np.abs(out[False][k]).max()
        assert scale > 1e-2, k
        np.testing.assert_allclose(out[True][k], out[False][k], rtol=0, atol=TOL["float64"] * scale, err_msg=k)
