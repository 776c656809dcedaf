"""numerics.neighbour_lanes (kernels/sph.py eval_divergence_lanes, eval_momentum_rhs_lanes and the node-stencil forms
eval_divergence_on_nodes_lanes, eval_momentum_rhs_on_nodes_lanes): the lattice passes by a block of NEIGHBOUR_LANES
threads per particle, lane l summing the pairs of the offsets l, l + block_dim, ... with the thread passes' loop and
pair terms, then one tile sum over the block.

With blocks of one thread (the CPU's default, warp.config.enable_cpu_blocks off) the one lane walks the table in the
thread pass's order, so div u, B, rho - rho0 and du/dt are the thread passes' to the last bit; with blocks of 32
threads (warp.config.enable_cpu_blocks: CUDA's layout) the lanes' partial sums are added in another order, to
1e-12 of the largest value in float64. The lattices are not multiples of anything along any axis, and the
particles are displaced off their nodes (the general passes) or sit on them after a remeshing (the node-stencil
forms of the first stage).
"""

import numpy as np
import pytest
import warp as wp
from warp_rsph.kernels.sph import NEIGHBOUR_LANES, NEIGHBOUR_LANES_MAX_PARTICLES, sph_kernels

import warp_rsph as wr

TOL = 1e-12
CELLS = {2: [23, 17], 3: [11, 9, 10]}


def lanes_scene(dim: int, **over) -> wr.Scene:
    cells = CELLS[dim]
    return wr.load_scene("taylor-green" if dim == 2 else "taylor-green-3d").replace(**{
        "domain.cells": cells, "domain.length": [c / cells[0] for c in cells], "numerics.remesh": "m4p-eq17",
        "numerics.neighbour_lanes": True, "output.usd_every": None, **over,
    })  # fmt: skip


def randomise(sim, seed: int, displaced: bool) -> None:
    """Random velocities and density perturbations; ``displaced``: also displacements within the table's limit
    (|d| <= numerics.max_displacement h) and volume strains (else the particles stay on their nodes)."""
    s = sim.state
    dim, count = s.lattice.dim, s.count
    rng = np.random.default_rng(seed)
    s.set(u=rng.normal(size=(count, dim)), drho0=rng.uniform(-0.05, 0.05, count))
    if displaced:
        direction = rng.normal(size=(count, dim))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        radius = sim.scene.numerics.max_displacement * s.lattice.h * rng.uniform(0.0, 1.0, (count, 1)) ** (1 / dim)
        s.set(d=direction * radius, eps_v=rng.uniform(-0.05, 0.05, count))


def poisoned(*arrays) -> None:
    """NaN in every output before a pass: a particle that the pass does not write shows."""
    for a in arrays:
        a.assign(np.full((a.shape[0], *a.dtype._shape_), np.nan) if hasattr(a.dtype, "_shape_")
                 else np.full(a.shape, np.nan))  # fmt: skip


def run_passes(sim, kernels, lanes: bool, on_nodes: bool) -> dict:
    """div u (and B, rho - rho0 where the sums are reused) and du/dt of the state by the thread or the lane passes
    (or their node-stencil forms); the momentum pass reads the divergence pass's outputs of this call."""
    sv = sim.solver
    lat, parts, work, mom = sv.lattice_args(), sv.particle_args(), sv.work_args(), sv.momentum_args()
    stencil = [sv.node_stencil()] if on_nodes else []
    name = "_on_nodes" if on_nodes else ""
    out = {}
    for pass_name, struct in (("eval_divergence", work), ("eval_momentum_rhs", mom)):
        kernel = getattr(kernels, pass_name + name + ("_lanes" if lanes else ""))
        poisoned(*((sv.div_u, sv.pair_B, sv.rho_pert) if pass_name == "eval_divergence" else (sv.dudt,)))
        inputs = [lat, parts, struct, *stencil]
        if lanes:
            wp.launch_tiled(kernel, dim=sim.state.count, block_dim=NEIGHBOUR_LANES, inputs=inputs, device=sim.device)
        else:
            wp.launch(kernel, dim=sim.state.count, inputs=inputs, device=sim.device)
        if pass_name == "eval_divergence":
            out.update(div_u=sv.div_u.numpy().copy(), B=sv.pair_B.numpy().copy(), rho_pert=sv.rho_pert.numpy().copy())
    out["dudt"] = sv.dudt.numpy().copy()
    return out


def assert_equal_passes(ref: dict, got: dict, keys, exact: bool, what: str) -> None:
    for k in keys:
        assert np.all(np.isfinite(ref[k])) and np.all(np.isfinite(got[k])), f"{what} {k}"
        scale = np.abs(ref[k]).max()
        assert scale > 1e-2, f"{what} {k}"
        if exact:
            np.testing.assert_array_equal(got[k], ref[k], err_msg=f"{what} {k}")
        else:
            np.testing.assert_allclose(got[k], ref[k], rtol=0, atol=TOL * scale, err_msg=f"{what} {k}")


@pytest.mark.parametrize("dim, viscosity, reuse_sums", [
    (2, True, True),  # the CPU solver's: the momentum pass reads the divergence pass's B and rho - rho0
    (2, True, False),  # CUDA's: the momentum pass forms them itself (its lanes sum B too)
    (2, False, False),  # no viscosity: the momentum lanes sum the pressure gradient only
    (3, True, True),
    (3, True, False),
], ids=["2d-reuse", "2d", "2d-inviscid", "3d-reuse", "3d"])  # fmt: skip
@pytest.mark.parametrize("cpu_blocks", [False, True], ids=["one-thread-blocks", "blocks-of-32"])
def test_lane_passes_equal_the_thread_passes(device, dim, viscosity, reuse_sums, cpu_blocks):
    """The lane passes' div u, B, rho - rho0 and du/dt against the thread passes' (module docstring): after a step
    (remeshed: every particle on its node, the node-stencil forms) and with the particles displaced and of
    non-uniform volumes (the general forms). In 3D with blocks of 32 some value does come out in other last bits
    (the 80 offsets split over the lanes), so the blocks did run 32 lanes."""
    if device != "cpu" and (not cpu_blocks or reuse_sums):
        pytest.skip("CUDA blocks are always 32 lanes, and the CUDA solver forms the sums in each pass")
    exact = device == "cpu" and not cpu_blocks
    saved = wp.config.enable_cpu_blocks
    wp.config.enable_cpu_blocks = cpu_blocks
    try:
        sim = wr.Simulation(lanes_scene(dim, **{"effects.viscosity": viscosity}), device=device, precision="float64",
                            graph=False)  # fmt: skip
        sv = sim.solver
        assert sv.neighbour_lanes_used is True and sv.sph_lanes is not None
        sim.step(1)
        assert sim.state.on_nodes
        threads = sph_kernels(dim, sv.dtype, "lattice", sv.terms, reuse_sums)
        lanes = sph_kernels(dim, sv.dtype, "lattice", sv.terms, reuse_sums, lanes=True)
        randomise(sim, seed=5, displaced=False)
        nodes = [run_passes(sim, k, lanes=on, on_nodes=True) for k, on in ((threads, False), (lanes, True))]
        randomise(sim, seed=7, displaced=True)
        general = [run_passes(sim, k, lanes=on, on_nodes=False) for k, on in ((threads, False), (lanes, True))]
    finally:
        wp.config.enable_cpu_blocks = saved
    keys = ("div_u", "B", "rho_pert", "dudt") if reuse_sums else ("div_u", "dudt")
    assert_equal_passes(*general, keys, exact=exact, what="displaced")
    assert_equal_passes(*nodes, ("div_u", "dudt"), exact=exact, what="on nodes")
    if not exact and dim == 3:
        assert any(not np.array_equal(general[0][k], general[1][k]) for k in keys)


def channel_cylinder(coupling: str) -> wr.Scene:
    """A cylinder in an inflow-outflow channel (RK4, the IB, image layers, a sponge, the level set and ghost
    density) on a lattice that is no multiple of anything."""
    return wr.load_scene("cylinder").replace(**{
        "domain.cells": [67, 37], "domain.length": [67 / 37 * 3.0, 3.0], "bodies.0.center": [1.6, 1.5],
        "bodies.0.diameter": 0.6, "boundaries.sponge_length": 1.0, "boundaries.ramp_time": 0.0,
        "numerics.body_coupling": coupling, "output.usd_every": None, "output.fields_every": None,
    })  # fmt: skip


@pytest.mark.parametrize("coupling", ["direct-forcing", "ghost"])
def test_a_cylinder_step_with_lanes_equals_one_without(device, coupling):
    """The lane passes read what the thread passes read with a body and an inflow-outflow boundary too (the
    operators' velocity with the ghost coupling's band filled in, the image layers, the sponge): two RK4 steps of a
    cylinder in a channel give the same velocities and densities with numerics.neighbour_lanes on (blocks of 32
    lanes) and off, and every thread pass is replaced by its lane pass one for one (the same launch counts
    otherwise)."""
    out = {}
    saved = wp.config.enable_cpu_blocks
    try:
        for on in (False, True):
            wp.config.enable_cpu_blocks = on
            sim = wr.Simulation(channel_cylinder(coupling).replace(**{"numerics.neighbour_lanes": on}), device=device,
                                precision="float64", graph=False)  # fmt: skip
            sim.step(2)
            out[on] = {"u": sim.state.u.numpy(), "drho0": sim.state.drho0.numpy(),
                       "counts": dict(sim.solver.launch_counts)}  # fmt: skip
    finally:
        wp.config.enable_cpu_blocks = saved
    on, off = out[True]["counts"], out[False]["counts"]
    assert on["eval_divergence_lanes"] == on["eval_momentum_rhs_lanes"] == 2 * 3
    assert on["eval_divergence_on_nodes_lanes"] == on["eval_momentum_rhs_on_nodes_lanes"] == 2
    assert not any(name.startswith("eval_") and not name.endswith("_lanes") for name in on), on
    # the IB's own boundary-point passes are lane passes on CUDA either way (ib_interpolate_lanes, ib_spread_lanes)
    assert not any(name.startswith("eval_") and name.endswith("_lanes") for name in off), off
    assert {(name.removesuffix("_lanes") if name.startswith("eval_") else name): n for name, n in on.items()} == off
    for k in ("u", "drho0"):
        scale = np.abs(out[False][k]).max()
        assert scale > 1e-3, k
        np.testing.assert_allclose(out[True][k], out[False][k], rtol=0, atol=TOL * scale, err_msg=k)


def test_a_wall_reflected_step_with_lanes_equals_one_without():
    """The viscous wall reflection (the mirrored neighbour velocity) in the lane passes: a Poiseuille step with
    numerics.wall_reflection gives the thread passes' flow bit for bit (one-thread blocks)."""
    out = {}
    for on in (False, True):
        scene = wr.load_scene("poiseuille").replace(**{"numerics.wall_reflection": True,
                                                       "numerics.neighbour_lanes": on})  # fmt: skip
        sim = wr.Simulation(scene, device="cpu", precision="float64", graph=False)
        assert sim.solver.terms.wall_reflection
        sim.state.set(u=np.random.default_rng(2).normal(size=(sim.state.count, 2)))
        sim.step(2)
        out[on] = sim.state.u.numpy()
    assert np.abs(out[False]).max() > 1e-2
    np.testing.assert_array_equal(out[True], out[False])


# (option, cuda, neighbours, tiles, count)
CUDA_SMALL = dict(cuda=True, neighbours="lattice", tiles=False, count=75_648)
AUTO_CASES = [
    ({}, 75_648 <= NEIGHBOUR_LANES_MAX_PARTICLES),  # the cylinder's size: none since the lanes measured slower
    ({"count": max(NEIGHBOUR_LANES_MAX_PARTICLES, 1)}, NEIGHBOUR_LANES_MAX_PARTICLES >= 1),
    ({"count": NEIGHBOUR_LANES_MAX_PARTICLES + 1}, False),
    ({"cuda": False}, False),
    ({"neighbours": "hashgrid"}, False),
    ({"tiles": True}, False),
]


@pytest.mark.parametrize("over, expected", AUTO_CASES,
                         ids=["cuda-small", "at-the-limit", "above-the-limit", "cpu", "hashgrid", "tiles"])  # fmt: skip
def test_neighbour_lanes_auto_rule(over, expected):
    """numerics.neighbour_lanes = "auto" takes the lanes on a CUDA device with lattice neighbours, the tiles not
    chosen and at most NEIGHBOUR_LANES_MAX_PARTICLES particles, a thread per particle if any one of these fails;
    true and false are taken as given (their refusals are the scene's)."""
    from warp_rsph.solver import neighbour_lanes_chosen

    case = {**CUDA_SMALL, **over}
    assert neighbour_lanes_chosen("auto", **case) is expected
    assert neighbour_lanes_chosen(True, **case) is True
    assert neighbour_lanes_chosen(False, **case) is False


def test_neighbour_tiles_auto_gives_way_to_lanes_asked_for():
    """Where "auto" would take the tiles (CUDA, 3D, float32, lattice neighbours, one rank), numerics.neighbour_lanes
    = true takes the lanes instead: the tiles' "auto" resolves off, and the lanes' choice then holds."""
    from warp_rsph.solver import neighbour_lanes_chosen, neighbour_tiles_chosen

    case = dict(cuda=True, dim=3, precision="float32", neighbours="lattice", partitioned=False, wall_reflection=False,
                halo=2, viscosity=True)  # fmt: skip
    assert neighbour_tiles_chosen("auto", **case) is True
    assert neighbour_tiles_chosen("auto", **case, lanes=True) is False
    assert neighbour_tiles_chosen(True, **case, lanes=True) is True  # the scene refuses both true
    assert neighbour_lanes_chosen(True, cuda=True, neighbours="lattice", tiles=False, count=75_648) is True


def test_neighbour_lanes_default_auto_builds_nothing_on_the_cpu(monkeypatch):
    """The default is false (not yet timed on a GPU); "auto" on the CPU builds no lane kernels (sph_kernels is
    never asked for them), launches none, and the run's attributes record the thread passes; true builds and records
    them."""
    import warp_rsph.solver as solver_module
    from warp_rsph.outputs import run_attrs

    asked = []
    built = solver_module.sph_kernels

    def recording(*args, **kwargs):
        asked.append(kwargs.get("lanes", False))
        return built(*args, **kwargs)

    monkeypatch.setattr(solver_module, "sph_kernels", recording)
    assert wr.load_scene("cylinder").numerics.neighbour_lanes is False
    scene = lanes_scene(2, **{"numerics.neighbour_lanes": "auto"})
    sim = wr.Simulation(scene, device="cpu", graph=False)
    assert sim.solver.neighbour_lanes_used is False and sim.solver.sph_lanes is None
    assert not any(name.endswith("_lanes") for name in vars(sim.solver.sph))
    assert run_attrs(sim)["neighbour_lanes"] is False
    sim.step(1)
    assert not any("lanes" in name for name in sim.solver.launch_counts), sim.solver.launch_counts
    assert asked and not any(asked), asked
    on = wr.Simulation(lanes_scene(2), device="cpu", graph=False)
    assert on.solver.neighbour_lanes_used is True and run_attrs(on)["neighbour_lanes"] is True
    assert asked[-1] is True


@pytest.mark.parametrize("over, words", [
    ({"numerics.neighbours": "hashgrid"}, "numerics.neighbour_lanes needs numerics.neighbours = 'lattice'"),
    ({"numerics.neighbour_tiles": True}, "numerics.neighbour_lanes and numerics.neighbour_tiles cannot both be true"),
], ids=["hashgrid", "tiles"])  # fmt: skip
def test_neighbour_lanes_refused_where_they_do_not_serve(over, words):
    """The scene refuses numerics.neighbour_lanes = true with the hash grid (no offset table to share) and with
    numerics.neighbour_tiles = true; "auto" and false are not refused there."""
    with pytest.raises(wr.SceneError, match=words):
        lanes_scene(3, **over)
    for choice in ("auto", False):
        assert lanes_scene(3, **{**over, "numerics.neighbour_lanes": choice}).numerics.neighbour_lanes == choice


@pytest.mark.parametrize("value", ["yes", "on", "true", 1])
def test_neighbour_lanes_takes_true_false_or_auto_only(value):
    with pytest.raises(wr.SceneError, match="numerics.neighbour_lanes"):
        lanes_scene(2, **{"numerics.neighbour_lanes": value})


def test_lane_kernels_refuse_the_hash_grid():
    with pytest.raises(ValueError, match="lattice neighbours only"):
        sph_kernels(2, wp.float64, "hashgrid", lanes=True)


def test_bench_times_neighbour_lanes_off_and_on(capsys):
    """bench --neighbour-lanes off on: a lattice row each (the second's neighbours 'lattice lanes'), then the
    speed-up of on over off from those rows."""
    from warp_rsph.cli import main

    code = main(["bench", "--device", "cpu", "--dim", "2", "--cells", "16", "--neighbours", "lattice", "--repeats",
                 "1", "--steps", "1", "--neighbour-lanes", "off", "on"])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0, err
    rows = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in out.splitlines() if ln.startswith("| cpu")]
    assert [r[4] for r in rows] == ["lattice", "lattice lanes"]
    ms = [float(r[8]) for r in rows]
    table = out.split("neighbour lanes, against the first given:")[1]
    line = next(ln for ln in table.splitlines() if ln.startswith("| 2 |"))
    cells = [c.strip() for c in line.strip().strip("|").split("|")]
    assert cells[:5] == ["2", "16x16", "scatter", "float64", "rk2"]
    assert [float(c) for c in cells[5:7]] == ms
    assert float(cells[7].rstrip("x")) == pytest.approx(ms[0] / ms[1], abs=0.01)


@pytest.mark.parametrize("argv, line", [
    (["--neighbour-lanes", "on"], "warp-rsph: error: --neighbour-lanes on needs --neighbours lattice"),
    (["--neighbours", "lattice", "--neighbour-lanes", "off", "on", "--baseline", "."],
     "warp-rsph: error: --neighbour-lanes compares"),
    (["--neighbour-lanes", "off", "on", "--kernels"], "warp-rsph: error: --neighbour-lanes compares"),
    (["--dim", "3", "--neighbours", "lattice", "--neighbour-lanes", "on", "--neighbour-tiles", "on"],
     "warp-rsph: error: --neighbour-lanes cannot go with --neighbour-tiles"),
    (["--scene", "cylinder", "--neighbour-lanes", "off", "on", "--baseline", "."],
     "warp-rsph: error: --neighbour-lanes compares"),
])  # fmt: skip
def test_bench_neighbour_lanes_refused_where_it_does_not_apply(tmp_path, monkeypatch, capsys, argv, line):
    from warp_rsph.cli import main

    monkeypatch.chdir(tmp_path)
    code = main(["bench", "--device", "cpu", *argv])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and err.startswith(line), err
