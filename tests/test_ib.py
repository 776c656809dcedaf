"""Immersed boundary, level set and open boundaries."""

import math
from contextlib import contextmanager
from functools import cache

import numpy as np
import pytest
import warp as wp
from warp_rsph.kernels.arguments import pass_structs
from warp_rsph.kernels.ib import ib_stencil_funcs
from warp_rsph.kernels.neighbours import lattice_funcs

import warp_rsph as wr
from warp_rsph.bodies import host_row_sums, interpolate_at
from warp_rsph.scene import StabilityWarning


def body_scene(dim: int, **overrides) -> wr.Scene:
    if dim == 2:
        data = {"domain": {"dim": 2, "cells": [24, 24]},
                "bodies": [{"kind": "cylinder", "center": [0.5, 0.5], "diameter": 0.3}]}  # fmt: skip
    else:
        data = {"domain": {"dim": 3, "cells": [20, 20, 20]},
                "bodies": [{"kind": "sphere", "center": [0.5, 0.5, 0.5], "diameter": 0.4}]}  # fmt: skip
    data["initial"] = {"kind": "rest"}
    scene = wr.scene_from_dict(data)
    return scene.replace(**overrides) if overrides else scene


def run_interpolation(sim: wr.Simulation, u: np.ndarray, dudt: np.ndarray, c: float = 1.0, passes: int = 1):
    """Launch ``passes`` IB interpolation + spreading passes of the first stage; returns (f_b of the last pass,
    dudt after)."""
    sv, s, ib = sim.solver, sim.state, sim.solver.bodies
    s.set(u=u)
    sv.dudt.assign(wp.array(dudt, dtype=s.vec, device=s.device))
    k = ib.stage_kernels[0]
    for _ in range(passes):
        ib.interpolate(k, ib.stage_forcing(c, 1.0, 0.1), first_pass=True)
        f_b = -ib.force_acc.numpy() / (sim.scene.fluid.density * ib.dvb_forcing.numpy()[:, None])
        ib.spread(k)
    return f_b, sv.dudt.numpy().astype(np.float64)


@pytest.mark.parametrize("delta", ["m4p", "peskin4"])
@pytest.mark.parametrize("dim", [2, 3])
def test_interpolation_exact_for_linear_fields(device, dim, delta):
    sim = wr.Simulation(body_scene(dim, **{"numerics.ib_kernel": delta}), device=device, precision="float64")
    rng = np.random.default_rng(1)
    A = rng.normal(size=(dim, dim))
    b = rng.normal(size=dim)
    x = sim.state.lattice.node_positions()
    u = x @ A.T + b  # the body is far from the periodic seam, so the field is linear where it is sampled
    f_b, _ = run_interpolation(sim, u, np.zeros_like(u))
    exact = sim.solver.bodies.points.x @ A.T + b
    np.testing.assert_allclose(-f_b, exact, rtol=0, atol=1e-12 * np.abs(exact).max())
    # the host reference interpolation agrees
    xb = sim.solver.bodies.points.x
    np.testing.assert_allclose(interpolate_at(sim.state, xb, delta=delta), exact, atol=1e-12 * np.abs(exact).max())


def test_ib_kernels_differ_by_delta(device):
    """The two delta functions give different weights off the nodes (the option is not ignored): a quadratic
    field, which neither interpolates exactly, differs between them by their second moments."""
    out = {}
    for delta in ("m4p", "peskin4"):
        sim = wr.Simulation(body_scene(2, **{"numerics.ib_kernel": delta}), device=device, precision="float64")
        x = sim.state.lattice.node_positions()
        u = np.stack([(x[:, 0] - 0.5) ** 2, np.zeros(len(x))], axis=1)
        f_b, _ = run_interpolation(sim, u, np.zeros_like(u))
        out[delta] = -f_b[:, 0] - (sim.solver.bodies.points.x[:, 0] - 0.5) ** 2
    h = 1.0 / 24
    # M4' reproduces quadratics exactly (its second moment vanishes); Peskin's delta has the second moment
    # sum_j (s - j)^2 phi(s - j) in [1/2, 1/2 + (sqrt(2) - 1) / 8 - ...] = [0.5, 0.5429] (0.5 on the nodes and at
    # the half cells), so the error of x^2 at a point is h^2 times that moment
    assert np.abs(out["m4p"]).max() < 1e-12
    assert out["peskin4"].min() >= 0.5 * h**2 * (1.0 - 1e-9)
    assert out["peskin4"].max() <= 0.5429 * h**2


@pytest.mark.parametrize("delta", ["m4p", "peskin4"])
@pytest.mark.parametrize("dim", [2, 3])
def test_normalised_surface_elements(device, dim, delta):
    """numerics.ib_normalise: the device's row sums of interpolation o spreading agree with a host reference, and
    the forcing's surface elements are dV_b / r_b."""
    sim = wr.Simulation(body_scene(dim, **{"numerics.ib_kernel": delta, "numerics.ib_normalise": True}),
                        device=device, precision="float64")  # fmt: skip
    ib = sim.solver.bodies
    ref = host_row_sums(sim)
    np.testing.assert_allclose(ib.row_sum.numpy(), ref, rtol=1e-12)
    np.testing.assert_allclose(ib.dvb_forcing.numpy(), ib.dvb.numpy() / np.maximum(ref, 0.1), rtol=1e-12)
    assert 0.3 < ref.min() and ref.max() < 1.5  # a body thicker than the kernel: no point near 2, none near 0.1


def test_normalisation_keeps_the_forcing_passes_convergent(device):
    """Four wall layers within half a cell (a plate thinner than h, as at the 3D swimmer's tail): the passes of the
    direct forcing multiply the slip at the points by (I - A), and A's largest eigenvalue is 3.15 here (M4', the
    wall-normal factor sum_j W(s_i - j) W(s_k - j)), so plain passes amplify a random slip (x48 in 6 passes,
    measured); with numerics.ib_normalise they do not (0.82: the scaled operator's eigenvalues lie in (0, ~1], and
    the small ones of four coincident layers converge slowly)."""
    walls = [{"kind": "wall", "axis": 1, "position": 0.5 + f / 24} for f in (0.1, 0.2, 0.3, 0.4)]
    out = {}
    for normalise in (False, True):
        scene = wr.scene_from_dict({"domain": {"dim": 2, "cells": [24, 24]}, "initial": {"kind": "rest"},
                                    "bodies": walls, "numerics": {"ib_normalise": normalise}})  # fmt: skip
        sim = wr.Simulation(scene, device=device, precision="float64")
        ib = sim.solver.bodies
        rng = np.random.default_rng(5)
        ub = rng.normal(size=(ib.points.count, 2))
        ib.ub.assign(wp.array(ub, dtype=sim.state.vec, device=sim.state.device))
        zero = np.zeros((sim.state.count, 2))
        f_b, _ = run_interpolation(sim, zero, zero, passes=7)  # the 7th pass's force = the slip left by 6
        out[normalise] = np.linalg.norm(f_b) / np.linalg.norm(ub)
    assert out[False] > 5.0, out
    assert out[True] < 1.0, out


@pytest.mark.parametrize("delta", ["m4p", "peskin4"])
@pytest.mark.parametrize("dim", [2, 3])
def test_spreading_conserves_the_total_force(device, dim, delta):
    """sum_p v_p f_p = sum_b dV_b f_b to rounding, on disordered particles with non-uniform volumes."""
    sim = wr.Simulation(body_scene(dim, **{"numerics.ib_kernel": delta}), device=device, precision="float64")
    s = sim.state
    rng = np.random.default_rng(2)
    h = s.lattice.h
    s.set(d=rng.uniform(-0.2, 0.2, (s.count, dim)) * h, eps_v=rng.uniform(-0.05, 0.05, s.count))
    u = rng.normal(size=(s.count, dim))
    f_b, dudt = run_interpolation(sim, u, np.zeros_like(u))
    vol = s.volumes()
    spread = (vol[:, None] * dudt).sum(axis=0)
    on_points = (sim.solver.bodies.dvb_forcing.numpy()[:, None] * f_b).sum(axis=0)
    np.testing.assert_allclose(spread, on_points, rtol=1e-12, atol=1e-14 * np.abs(on_points).max())


@cache
def block_walk_kernels(dim: int, dtype):
    """The IB passes' walk of a boundary point's 5^d block as its kernels take it (rows of five) and in
    lattice_funcs.block_node's order (node k = x + 5 y + 25 z, one loop over the block), recording the particle and
    the weight of every node in the order visited; and the spreading pass walked in block_node's order."""
    lf, sf, args = lattice_funcs(dim, dtype), ib_stencil_funcs(dim, dtype), pass_structs(dim, dtype)
    Lattice, Particles, vec = args.Lattice, args.Particles, args.vec
    nodes = 5**dim

    @wp.kernel(module="unique", enable_backward=False)
    def walk_rows(lat: Lattice, parts: Particles, xb: wp.array(dtype=vec), q_out: wp.array2d(dtype=int),
                  w_out: wp.array2d(dtype=dtype)):  # fmt: skip
        b = wp.tid()
        x = xb[b]
        base = sf.stencil_base(x, lat.inv_h)
        j = int(0)
        for row in range(sf.rows):
            for i in range(5):
                cq, q = sf.stencil_node(base, row, i, lat.n)
                q_out[b, j] = q
                w_out[b, j] = sf.weight(x, cq, parts.d[q], lat.h, lat.inv_h)
                j += 1

    @wp.kernel(module="unique", enable_backward=False)
    def walk_block(lat: Lattice, parts: Particles, xb: wp.array(dtype=vec), q_out: wp.array2d(dtype=int),
                   w_out: wp.array2d(dtype=dtype)):  # fmt: skip
        b = wp.tid()
        x = xb[b]
        base = sf.stencil_base(x, lat.inv_h)
        for k in range(nodes):
            cq = base + lf.block_node(k, 5)
            q = lf.neighbour_index_any(cq, wp.vec3i(0, 0, 0), lat.n)
            q_out[b, k] = q
            w_out[b, k] = sf.weight(x, cq, parts.d[q], lat.h, lat.inv_h)

    @wp.kernel(module="unique", enable_backward=False)
    def spread_block(lat: Lattice, parts: Particles, xb: wp.array(dtype=vec), strength: wp.array(dtype=vec),
                     dudt: wp.array(dtype=vec)):  # fmt: skip
        b = wp.tid()
        x = xb[b]
        base = sf.stencil_base(x, lat.inv_h)
        s = strength[b]
        for k in range(nodes):
            cq = base + lf.block_node(k, 5)
            q = lf.neighbour_index_any(cq, wp.vec3i(0, 0, 0), lat.n)
            w = sf.weight(x, cq, parts.d[q], lat.h, lat.inv_h)
            if w != dtype(0.0):
                wp.atomic_add(dudt, q, w * s)

    return walk_rows, walk_block, spread_block


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("dim", [2, 3])
def test_ib_passes_walk_the_block_in_block_node_order(dim, precision):
    """The passes walk a point's block row by row (a loop of five per row, which the CUDA compiler unrolls): the
    same particles with the same weights in the same order as one loop over block_node(k, 5), so every sum of the
    passes is the same to the last bit (CPU, one thread: the spreading's atomic adds too). Points anywhere in the
    box, across the periodic seams, on displaced particles."""
    sim = wr.Simulation(body_scene(dim), device="cpu", precision=precision)
    s, sv, ib = sim.state, sim.solver, sim.solver.bodies
    rng = np.random.default_rng(7)
    s.set(d=rng.uniform(-0.3, 0.3, (s.count, dim)) * s.lattice.h, eps_v=rng.uniform(-0.05, 0.05, s.count))
    walk_rows, walk_block, spread_block = block_walk_kernels(dim, sim.dtype)
    npts = 64
    xb = wp.array(rng.uniform(0.0, 1.0, (npts, dim)), dtype=s.vec, device="cpu")
    out = {}
    for name, kernel in (("rows", walk_rows), ("block", walk_block)):
        q = wp.full((npts, 5**dim), -1, dtype=int, device="cpu")
        w = wp.zeros((npts, 5**dim), dtype=sim.dtype, device="cpu")
        wp.launch(kernel, dim=npts, inputs=[sv.lattice_args(), sv.particle_args(), xb, q, w], device="cpu")
        out[name] = (q.numpy(), w.numpy())
    assert (out["rows"][0] >= 0).all() and np.array_equal(out["rows"][0], out["block"][0])
    assert out["rows"][1].tobytes() == out["block"][1].tobytes()
    assert np.count_nonzero(out["rows"][1]) > npts * 4**dim // 2  # the weights are not all zero
    # the spreading pass against the same pass walked in block_node's order
    u = rng.normal(size=(s.count, dim))
    _, dudt = run_interpolation(sim, u, np.zeros_like(u))  # one interpolation and spreading from dudt = 0
    ref = wp.zeros(s.count, dtype=s.vec, device="cpu")
    wp.launch(spread_block, dim=ib.points.count, inputs=[sv.lattice_args(), sv.particle_args(), ib.xb, ib.strength,
                                                          ref], device="cpu")  # fmt: skip
    assert np.count_nonzero(dudt) > 0
    assert sv.dudt.numpy().tobytes() == ref.numpy().tobytes()


@contextmanager
def cpu_blocks(on: bool):
    """CPU launches with blocks of several threads (Warp's cooperative fibers, warp.config.enable_cpu_blocks) inside,
    or of one thread (Warp's default)."""
    saved = wp.config.enable_cpu_blocks
    wp.config.enable_cpu_blocks = on
    try:
        yield
    finally:
        wp.config.enable_cpu_blocks = saved


def free_body_scene(dim: int) -> wr.Scene:
    """body_scene's body, free (the passes then also write the stage's force per point, stage_acc), RK4."""
    scene = body_scene(dim)
    data = {"domain": {"dim": dim, "cells": scene.domain.cells}, "initial": {"kind": "rest"},
            "time": {"integrator": "rk4"},
            "bodies": [{"kind": scene.bodies[0].kind, "center": scene.bodies[0].center,
                        "diameter": scene.bodies[0].diameter, "motion": "free", "density": 1.5}]}  # fmt: skip
    return wr.scene_from_dict(data)


LANE_PASSES = ((0, True), (0, False), (3, True), (3, False))  # (RK4 stage, first pass of the stage)


def forcing_passes(sim: wr.Simulation, lanes: bool, fibers: bool, start: dict) -> list[dict]:
    """From the arrays ``start``, the forcing passes LANE_PASSES (interpolation and spreading), with the boundary-point
    passes of either form (``fibers``: the lanes' interpolation in CPU blocks of LANES threads); the arrays after
    each pass."""
    sv, ib = sim.solver, sim.solver.bodies
    arrays = {"dudt": sv.dudt, "strength": ib.strength, "force_acc": ib.force_acc, "stage_acc": ib.motion.stage_acc}
    for name, a in arrays.items():
        a.assign(wp.array(start[name], dtype=a.dtype, device=a.device))
    ib.lanes = lanes
    out = []
    for stage, first_pass in LANE_PASSES:
        k = ib.stage_kernels[stage]
        with cpu_blocks(fibers):
            ib.interpolate(k, ib.stage_forcing(0.05, 1.0 / 6.0, 0.1), first_pass=first_pass)
        ib.spread(k)
        out.append({name: a.numpy().copy() for name, a in arrays.items()})
    return out


@pytest.mark.parametrize("dim", [2, 3])
def test_lane_passes_match_the_thread_passes(device, dim):
    """ib_interpolate_lanes / ib_spread_lanes (the stencil's nodes spread over threads) against ib_interpolate /
    ib_spread (a thread per point): strength, force accumulator, stage force and du/dt after two passes of the first
    RK4 stage and two of the last (u0 and the accumulator), on displaced particles of non-uniform volumes, half of
    the points packed several to a cell across the periodic corner. To rounding with blocks of LANES threads (on
    the CPU: Warp's fibers; the sums' order differs); bit for bit on the CPU with one thread per block (one lane
    walks the nodes in the thread pass's order, and the spreading's threads run in order)."""
    sim = wr.Simulation(free_body_scene(dim), device=device, precision="float64")
    s, sv, ib = sim.state, sim.solver, sim.solver.bodies
    rng = np.random.default_rng(11)
    h, n = s.lattice.h, ib.points.count
    s.set(d=rng.uniform(-0.3, 0.3, (s.count, dim)) * h, eps_v=rng.uniform(-0.05, 0.05, s.count),
          u=rng.normal(size=(s.count, dim)))  # fmt: skip
    for a in (sv.u0, sv.acc_u):
        a.assign(wp.array(rng.normal(size=(s.count, dim)), dtype=s.vec, device=s.device))
    xb = ib.xb.numpy()
    xb[n // 2 :] = np.mod(rng.uniform(-h, h, (n - n // 2, dim)), 1.0)  # 2^dim cells around the corner, wrapped
    ib.xb.assign(wp.array(xb, dtype=s.vec, device=s.device))
    ib.ub.assign(wp.array(rng.normal(size=(n, dim)), dtype=s.vec, device=s.device))
    start = {"dudt": rng.normal(size=(s.count, dim)), "strength": np.zeros((n, dim)),
             "force_acc": rng.normal(size=(n, dim)), "stage_acc": rng.normal(size=(n, dim))}  # fmt: skip
    cpu = wp.get_device(device).is_cpu
    ref = forcing_passes(sim, False, False, start)
    runs = {"lanes": forcing_passes(sim, True, False, start)}
    if cpu:
        runs["fibers"] = forcing_passes(sim, True, True, start)
    assert sv.launch_counts["ib_interpolate_lanes"] == len(LANE_PASSES) * len(runs)
    for name, run in runs.items():
        for r, x in zip(ref, run, strict=True):
            for key in r:
                scale = np.abs(r[key]).max()
                assert scale > 0.0, key
                if name == "lanes" and cpu:
                    assert r[key].tobytes() == x[key].tobytes(), key
                else:
                    np.testing.assert_allclose(x[key], r[key], rtol=1e-12, atol=1e-14 * scale, err_msg=f"{name} {key}")
    if cpu and dim == 3:  # the fibers did split the blocks: lane l first adds nodes l, l + 32, ..., so some sum
        # comes out in other last bits (in 2D a lane holds one node, and the CPU's tile sum adds the lanes in order)
        assert any(r[key].tobytes() != x[key].tobytes() for r, x in zip(ref, runs["fibers"], strict=True) for key in r)


@pytest.mark.parametrize("lanes", [False, True])
def test_steps_with_either_boundary_point_pass(device, lanes):
    """Three steps of a free cylinder (RK4) with the boundary-point passes of either form (Simulation(ib_lanes=))
    against the default selection: the same flow and body motion to rounding; the launches are the chosen form's."""
    runs = {}
    for choice in (None, lanes):
        # no CUDA graph: its replays launch without counting, and the counts are part of the check
        sim = wr.Simulation(free_body_scene(2), device=device, precision="float64", ib_lanes=choice, graph=False)
        rng = np.random.default_rng(3)
        sim.state.set(u=0.05 * rng.normal(size=(sim.state.count, 2)))
        sim.step(3)
        runs[choice] = (sim.state.u.numpy(), sim.state.d.numpy(), sim.solver.bodies.motion.state_numpy(),
                        dict(sim.solver.launch_counts))  # fmt: skip
    (u0, d0, body0, _), (u1, d1, body1, counts) = runs[None], runs[lanes]
    np.testing.assert_allclose(u1, u0, rtol=1e-12, atol=1e-14 * np.abs(u0).max())
    np.testing.assert_allclose(d1, d0, rtol=1e-12, atol=1e-14 * np.abs(d0).max())
    assert np.abs(body0["u"]).max() > 0.0  # the fluid pushed the body
    for key in ("x", "u", "w", "ang"):
        np.testing.assert_allclose(body1[key], body0[key], rtol=1e-12, atol=1e-14 * np.abs(body0[key]).max() + 1e-300)
    steps = 3 * 4 * 2  # steps x RK4 stages x forcing passes
    chosen, other = ("ib_interpolate_lanes", "ib_interpolate") if lanes else ("ib_interpolate", "ib_interpolate_lanes")
    assert counts[chosen] == steps and counts[chosen.replace("interpolate", "spread")] == steps
    assert other not in counts and other.replace("interpolate", "spread") not in counts


def test_no_bodies_no_ib_launches():
    sim = wr.Simulation(wr.load_scene("taylor-green").replace(**{"domain.cells": [16, 16]}), device="cpu")
    sim.step(1)
    assert sim.solver.bodies is None and sim.solver.open_x is None
    assert not any(k.startswith(("ib_", "reset_levelset", "ghost", "apply_open")) for k in sim.solver.launch_counts)
    body = wr.Simulation(body_scene(2), device="cpu")
    body.step(1)
    assert body.solver.launch_counts["ib_interpolate"] == 2 * 2  # 2 stages x 2 passes
    assert body.solver.launch_counts["reset_levelset"] == 1  # at start only: a fixed body's level set holds
    assert body.solver.launch_counts["ib_interior"] == 2 * 2  # before and after the surface passes


def channel_cylinder(**changes) -> wr.Scene:
    """A fixed cylinder between inflow and outflow image layers: interior forcing, ghost density, RK4."""
    return wr.load_scene("cylinder").replace(**{"domain.cells": [96, 48], "domain.length": [7.5, 3.75],
                                                "bodies.0.center": [2.0, 1.875], "bodies.0.diameter": 0.5,
                                                **changes})  # fmt: skip


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_fixed_body_index_lists_give_the_full_launches_bit_for_bit(precision):
    """Fixed bodies launch ib_interior over their enclosed particles and ghost_density over their ghost band
    (ImmersedBodies.set_index_lists, made with the level set): three steps from a perturbed state give, to the last
    bit, the state, forces and launches of the full launches over every particle."""
    runs = []
    for listed in (True, False):
        sim = wr.Simulation(channel_cylinder(), device="cpu", precision=precision, unsafe=True)
        sv, s, ib = sim.solver, sim.state, sim.solver.bodies
        if not listed:
            ib.index_lists = False
            ib.set_index_lists(False)
        assert (ib.index_store is not None) == listed
        rng = np.random.default_rng(3)
        s.set(u=0.1 * rng.normal(size=(s.count, 2)) + [1.0, 0.0], drho0=1e-3 * rng.normal(size=s.count))
        sim.step(3)
        runs.append(([a.numpy() for a in sim.carried_arrays().values()], ib.forces(), dict(sv.launch_counts)))
        if listed:
            inside, phi = ib.inside.numpy(), ib.phi.numpy()
            interior, ghosts = ib.interior_index.numpy(), ib.ghost_index.numpy()
            band = 2.5 * sim.scene.eps  # QUARTIC_SUPPORT
            np.testing.assert_array_equal(interior, np.flatnonzero(inside >= 0))
            assert set(np.flatnonzero((phi < 0) & (phi > -0.999 * band))) <= set(ghosts.tolist())
            assert np.all(phi[ghosts] < 0) and 0 < ghosts.size < interior.size < s.count // 50
            assert ib.index_store.shape[0] == interior.size + ghosts.size
    (arrays, forces, counts), (full_arrays, full_forces, full_counts) = runs
    assert counts == full_counts and counts["ib_interior"] == 3 * 8 and counts["ghost_density"] == 3 + 1
    assert np.abs(forces).max() > 0.0
    np.testing.assert_array_equal(forces, full_forces)
    for a, b in zip(arrays, full_arrays, strict=True):
        np.testing.assert_array_equal(a, b)


def test_moving_bodies_launch_over_every_particle():
    """A prescribed (moving) body's level set changes every step: no index lists, full launches."""
    sim = wr.Simulation(body_scene(2, **{"bodies.0.motion": "prescribed", "bodies.0.velocity": [0.3, 0.0]}),
                        device="cpu")  # fmt: skip
    sim.step(1)
    assert sim.solver.bodies.index_store is None and sim.solver.bodies.interior_index.shape[0] == 0


def test_levelset_is_signed_distance():
    sim = wr.Simulation(body_scene(2), device="cpu", precision="float64")
    x = sim.state.lattice.node_positions()
    phi = sim.solver.bodies.phi.numpy()
    np.testing.assert_allclose(phi, np.linalg.norm(x - 0.5, axis=1) - 0.15, atol=1e-12)
    inside = sim.solver.bodies.inside.numpy()
    assert np.all((inside == 0) == (phi < 0)) and np.all(inside[phi >= 0] == -1)


def poiseuille_analytic(y, t, G, nu, H):
    """Start-up plane Poiseuille flow between walls at y = 0 and H driven by the acceleration G."""
    u = G / (2 * nu) * y * (H - y)
    for n in range(1, 400, 2):
        decay = math.exp(-((n * math.pi) ** 2) * nu * t / H**2)
        u -= 4 * G * H**2 / (nu * math.pi**3 * n**3) * np.sin(n * math.pi * y / H) * decay
    return u


def poiseuille_error(cells: int, wall_offset: float = 0.0, t_end: float = 0.05) -> float:
    h = 1.0 / cells
    y0, y1 = 0.25 + wall_offset * h, 0.75 + wall_offset * h
    scene = wr.scene_from_dict({
        "domain": {"dim": 2, "cells": [8, cells], "length": [8.0 / cells, 1.0]},
        "fluid": {"reynolds": 10.0, "mach": 0.1},
        "initial": {"kind": "rest"},
        "effects": {"body_force": [1.0, 0.0]},
        "time": {"t_end": t_end},
        "bodies": [{"kind": "wall", "axis": 1, "position": y0}, {"kind": "wall", "axis": 1, "position": y1}],
        "output": {"diagnostics_every": 100000},
    })  # fmt: skip
    sim = wr.Simulation(scene, device="cpu", precision="float64")
    sim.run()
    x, u = sim.state.lattice.node_positions(), sim.velocities()
    sel = (x[:, 1] > y0) & (x[:, 1] < y1)
    exact = poiseuille_analytic(x[sel, 1] - y0, sim.time, 1.0, scene.fluid.kinematic_viscosity, y1 - y0)
    return float(np.abs(u[sel, 0] - exact).max() / np.abs(exact).max())


def test_poiseuille_start_up_second_order():
    """Walls through the IB on lattice lines (as in the paper's unit-square setup): observed order >= 1.7
    against the analytic start-up series at t = 0.05 (Re = 10, Mach 0.1; 16, 32, 64 nodes across)."""
    cells = [16, 32, 64]
    errors = [poiseuille_error(n) for n in cells]
    order = np.polyfit(np.log(cells), -np.log(errors), 1)[0]
    assert order >= 1.7, f"order {order:.2f}, errors {errors}"
    assert errors[-1] < 2e-3


def test_poiseuille_off_lattice_walls_first_order():
    """Walls half-way between lattice lines: the regularised delta shifts the effective wall by a fraction of h,
    so the error is first order (measured 0.18, 0.089, 0.043 at t = 0.5). A known limit of smoothed direct forcing."""
    cells = [16, 32, 64]
    errors = [poiseuille_error(n, wall_offset=0.5, t_end=0.5) for n in cells]
    order = np.polyfit(np.log(cells), -np.log(errors), 1)[0]
    assert 0.9 <= order < 1.5, f"order {order:.2f}, errors {errors}"


def test_poiseuille_steady_state_is_first_order():
    """The same lattice-aligned walls at steady state (t = 2): the velocity has a kink at each wall (fluid on both
    sides); the viscous stencil straddles it and shifts the whole profile by O(h du/dy), so the error is first
    order (measured 2.86e-3, 1.43e-3, 7.17e-4: orders 1.00, 1.00). A known limit of smoothed immersed boundaries
    (docs/validation.md)."""
    cells = [16, 32, 64]
    errors = [poiseuille_error(n, t_end=2.0) for n in cells]
    order = np.polyfit(np.log(cells), -np.log(errors), 1)[0]
    assert 0.9 <= order <= 1.15, f"order {order:.2f}, errors {errors}"
    assert errors[-1] < 1e-3


def poiseuille_wall_scene(cells: int, t_end: float, **numerics) -> wr.Scene:
    return wr.scene_from_dict({
        "domain": {"dim": 2, "cells": [8, cells], "length": [8.0 / cells, 1.0]},
        "fluid": {"reynolds": 10.0, "mach": 0.1},
        "initial": {"kind": "rest"},
        "effects": {"body_force": [1.0, 0.0]},
        "time": {"t_end": t_end},
        "numerics": numerics,
        "bodies": [{"kind": "wall", "axis": 1, "position": 0.25}, {"kind": "wall", "axis": 1, "position": 0.75}],
        "output": {"diagnostics_every": 100000},
    })  # fmt: skip


def test_wall_reflection_poiseuille_steady_state_second_order():
    """numerics.wall_reflection: a viscous pair that straddles a wall sees the odd reflection of its own side, so
    the stencil no longer reaches across the kink; the steady channel becomes second order (measured 3.49e-4,
    8.85e-5, 2.22e-5 at 16-64: orders 1.98, 1.99), 8-32x below the plain walls (2.86e-3, 1.43e-3, 7.17e-4)."""
    cells = [16, 32, 64]
    errors = []
    for n in cells:
        sim = wr.Simulation(poiseuille_wall_scene(n, 2.0, wall_reflection=True), device="cpu", precision="float64")
        sim.run()
        x, u = sim.state.lattice.node_positions(), sim.velocities()
        sel = (x[:, 1] > 0.25) & (x[:, 1] < 0.75)
        exact = poiseuille_analytic(x[sel, 1] - 0.25, sim.time, 1.0, sim.scene.fluid.kinematic_viscosity, 0.5)
        errors.append(float(np.abs(u[sel, 0] - exact).max() / np.abs(exact).max()))
    order = np.polyfit(np.log(cells), -np.log(errors), 1)[0]
    assert order >= 1.9, f"order {order:.2f}, errors {errors}"
    assert errors[-1] < 5e-5, errors


def kinked_viscous_error(n: int, reflect: bool, dim: int = 2, axis: int = 1, wall_speed: float = 0.0) -> float:
    """max |nu <lap u> - nu lap u_smooth| / (nu k^2) over the nodes off the walls, for the tangential velocity
    u_t = wall_speed + |sin(k (x_axis - 1/4))| and walls at x_axis = 1/4, 3/4 sliding at wall_speed along t (the box
    is 8 nodes wide across the other axes)."""
    cells = [8] * dim
    cells[axis] = n
    lengths = [c / n for c in cells]
    t = (axis + 1) % dim  # a tangential component
    slide = [0.0] * dim
    slide[t] = wall_speed
    scene = wr.scene_from_dict({
        "domain": {"dim": dim, "cells": cells, "length": lengths},
        "fluid": {"reynolds": 10.0, "mach": 0.1},
        "initial": {"kind": "rest"},
        "numerics": {"wall_reflection": reflect},
        "bodies": [{"kind": "wall", "axis": axis, "position": p, "velocity": slide} for p in (0.25, 0.75)],
    })  # fmt: skip
    sim = wr.Simulation(scene, device="cpu", precision="float64")
    sv, lat = sim.solver, sim.state.lattice
    x = lat.node_positions()
    k = 2.0 * math.pi
    u = np.zeros((lat.count, dim))
    u[:, t] = wall_speed + np.abs(np.sin(k * (x[:, axis] - 0.25)))
    sim.state.set(u=u)
    sv.build_neighbours()
    sv.eval_divergence()
    sv.eval_momentum_rhs()
    got = sv.dudt.numpy()[:, t]
    nu = sim.scene.fluid.kinematic_viscosity
    off_wall = np.minimum(np.abs(x[:, axis] - 0.25), np.abs(x[:, axis] - 0.75)) > 0.5 / n
    exact = -nu * k * k * (u[:, t] - wall_speed)
    return float(np.abs(got - exact)[off_wall].max() / (nu * k * k))


@pytest.mark.parametrize("reflect", [False, True])
def test_wall_reflection_viscous_term_of_a_kinked_field(reflect):
    """u_x = |sin(2 pi (y - 1/4))| has kinks exactly at the walls y = 1/4, 3/4 and is smooth elsewhere. With the
    reflection every node off the walls sees the smooth sin extension: the viscous term converges at second order
    (measured 3.3e-3, 8.3e-4 of nu k^2 at 32, 64). Without it the nodes within the stencil's reach of a wall are
    off by O(1 / h) (2.9e-2, 5.8e-2: doubling with each refinement), what makes the plain walls first order."""
    coarse, fine = kinked_viscous_error(32, reflect), kinked_viscous_error(64, reflect)
    if reflect:
        assert np.log2(coarse / fine) >= 1.9 and fine < 1.5e-3, (coarse, fine)
    else:
        assert fine / coarse > 1.8 and fine > 0.03, (coarse, fine)


@pytest.mark.parametrize("dim, axis", [(2, 0), (3, 2), (3, 0)])
def test_wall_reflection_on_every_axis(dim, axis):
    """The same kinked field across walls normal to x (2D, 3D) and z (3D): the reflection gives the smooth
    field's Laplacian to the same accuracy as the 2D walls normal to y (measured 3.3e-3 / 3.4e-3 of nu k^2 at 32
    nodes, against 2.9e-2 / 4.4e-2 without it)."""
    assert kinked_viscous_error(32, True, dim, axis) < 4e-3
    assert kinked_viscous_error(32, False, dim, axis) > 0.025


def test_wall_reflection_of_sliding_walls():
    """Walls sliding at U_w: the reflection is about the wall's velocity (2 U_w - u_mirror), so the field
    U_w + |sin| again gives the smooth field's Laplacian (a reflection about zero would be off by 2 U_w / h^2)."""
    assert kinked_viscous_error(32, True, wall_speed=0.7) < 4e-3


def test_wall_reflection_off_is_not_compiled_in(generated_code):
    """Off (the default) the reflection is not in the momentum kernel's code at all; on, it is, with no launch of
    its own."""
    plain = wr.Simulation(poiseuille_wall_scene(16, 1.0), device="cpu")
    src, _ = generated_code(plain.solver.sph.eval_momentum_rhs)
    assert not any("reflected_velocity" in ln for ln in src)
    on = wr.Simulation(poiseuille_wall_scene(16, 1.0, wall_reflection=True), device="cpu")
    src, _ = generated_code(on.solver.sph.eval_momentum_rhs)
    assert any("reflected_velocity" in ln for ln in src)
    plain.step(1)
    on.step(1)
    assert dict(plain.solver.launch_counts) == dict(on.solver.launch_counts)


def test_wall_reflection_refuses_what_it_cannot_do():
    base = {"domain": {"dim": 2, "cells": [8, 32], "length": [0.25, 1.0]}, "fluid": {"reynolds": 10.0, "mach": 0.1},
            "numerics": {"wall_reflection": True}}  # fmt: skip
    with pytest.raises(wr.SceneError, match="at least one body of kind 'wall'"):
        wr.scene_from_dict(base)
    off = dict(base, bodies=[{"kind": "wall", "axis": 1, "position": 0.26}])
    with pytest.raises(wr.SceneError, match="on a lattice line"):
        wr.scene_from_dict(off)
    hashed = dict(base, bodies=[{"kind": "wall", "axis": 1, "position": 0.25}],
                  numerics={"wall_reflection": True, "neighbours": "hashgrid"})  # fmt: skip
    with pytest.raises(wr.SceneError, match="neighbours = 'lattice'"):
        wr.scene_from_dict(hashed)


def test_cylinder_array_drag_matches_hasimoto():
    """Steady Stokes flow through a square array of cylinders (the periodic box, d = l/4, Re_d = 0.3), driven by
    a body force: the drag F / (mu U) is within 10% of Hasimoto (1959), and the enclosed fluid is at rest."""
    n, d, g = 32, 0.25, 20.0
    scene = wr.scene_from_dict({
        "domain": {"dim": 2, "cells": [n, n]},
        "fluid": {"reynolds": 1.0, "mach": 0.02},
        "initial": {"kind": "rest"},
        "effects": {"body_force": [g, 0.0]},
        "time": {"t_end": 0.5},
        "bodies": [{"kind": "cylinder", "center": [0.5, 0.5], "diameter": d}],
        "output": {"diagnostics_every": 256},
    })  # fmt: skip
    sim = wr.Simulation(scene, device="cpu", precision="float64")
    sim.run()
    x, u = sim.state.lattice.node_positions(), sim.velocities()
    U = u[:, 0].mean()  # superficial velocity
    hist = sim.history_arrays()
    assert abs(hist["momentum"][-1][0] / hist["momentum"][-2][0] - 1.0) < 0.01, "not steady yet"
    F = hist["body_force"][-1][0][0]
    mu = scene.fluid.density * scene.fluid.kinematic_viscosity
    c = math.pi * (d / 2) ** 2
    hasimoto = 4 * math.pi / (-0.5 * math.log(c) - 0.738 + c - 0.887 * c**2 + 2.039 * c**3)
    assert abs(F / (mu * U) / hasimoto - 1.0) < 0.10, (F / (mu * U), hasimoto)
    assert abs(F / (g * 1.0) - 1.0) < 0.02, "force on the body must balance the body force on the cell"
    enclosed = np.linalg.norm(x - 0.5, axis=1) < 0.5 * d
    assert np.abs(u[enclosed]).max() < 0.01 * U


@pytest.mark.parametrize("remesh", ["m4p-eq17", "lambda42-eq17", "lambda42"])
def test_open_channel_stays_uniform(remesh):
    """Inflow/outflow with no body: after the ramp the flow is uniform U and the density stays near rho0; also with
    Lambda_{4,2} remeshing, whose 3-cell stencil takes one image layer more (6 instead of 5 here)."""
    scene = wr.scene_from_dict({
        "domain": {"dim": 2, "cells": [48, 16], "length": [6.0, 2.0]},
        "fluid": {"reynolds": 100.0, "mach": 0.1},
        "initial": {"kind": "rest"},
        "boundaries": {"x": "inflow-outflow", "ramp_time": 1.0, "sponge_length": 1.5},
        "effects": {"filter_every": 50},
        "time": {"t_end": 4.0},
        "numerics": {"remesh": remesh},
        "output": {"diagnostics_every": 50},
    })  # fmt: skip
    sim = wr.Simulation(scene, device="cpu", precision="float64")
    sim.run()
    lat = sim.state.lattice
    g = lat.image_layers
    assert g == (6 if remesh.startswith("lambda42") else 5)
    u = sim.velocities().reshape(lat.cells[1], lat.cells[0], 2)[:, g:-g]
    rho = sim.densities().reshape(lat.cells[1], lat.cells[0])[:, g:-g]
    assert np.abs(u[..., 0] - 1.0).max() < 0.02 and np.abs(u[..., 1]).max() < 0.02
    assert np.abs(rho - 1.0).max() < 0.01


def test_amplifying_forcing_is_reported(device):
    """A Simulation warns when the forcing passes would amplify the slip (the four wall layers above: lambda_max
    3.15), not for a body thicker than the kernel or with numerics.ib_normalise."""
    walls = [{"kind": "wall", "axis": 1, "position": 0.5 + f / 24} for f in (0.1, 0.2, 0.3, 0.4)]
    data = {"domain": {"dim": 2, "cells": [24, 24]}, "initial": {"kind": "rest"}, "bodies": walls}
    with pytest.warns(StabilityWarning, match="ib_normalise"):
        sim = wr.Simulation(wr.scene_from_dict(data), device=device, precision="float64")
    assert sim.solver.bodies.forcing_gain == pytest.approx(3.15, abs=0.02)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", StabilityWarning)
        wr.Simulation(wr.scene_from_dict({**data, "numerics": {"ib_normalise": True}}), device=device)
        sim = wr.Simulation(body_scene(2), device=device)
    assert sim.solver.bodies.forcing_gain < 1.2


@pytest.mark.parametrize("fibers", [False, True], ids=["one-thread-block", "256-thread-block"])
def test_fused_stage_forcing_matches_the_separate_launches(fibers):
    """Simulation(ib_fused=True): each RK stage's forcing of a fixed body (interior forcing, two passes of
    interpolation and spreading, interior forcing again) in one launch of ib_stage_fused. Three steps from a
    perturbed state give the separate launches' state and forces to rounding (the same sums in another order), on
    the CPU with blocks of one thread (one thread walks every phase) and of 256 (Warp's CPU fibers: the CUDA
    layout, the phases ordered by the block's barriers); one launch per stage, none of the separate kernels."""
    runs = {}
    for fused in (False, True):
        with cpu_blocks(fibers and fused):
            sim = wr.Simulation(channel_cylinder(), device="cpu", precision="float64", unsafe=True, ib_fused=fused)
            ib = sim.solver.bodies
            assert ib.fused == fused
            rng = np.random.default_rng(5)
            s = sim.state
            s.set(u=0.1 * rng.normal(size=(s.count, 2)) + [1.0, 0.0], drho0=1e-3 * rng.normal(size=s.count))
            sim.step(3)
        runs[fused] = (s.u.numpy().copy(), s.d.numpy().copy(), ib.forces(), dict(sim.solver.launch_counts))
    (u0, d0, f0, c0), (u1, d1, f1, c1) = runs[False], runs[True]
    assert np.abs(f0).max() > 0.0
    np.testing.assert_allclose(f1, f0, rtol=1e-10, atol=1e-12 * np.abs(f0).max())
    np.testing.assert_allclose(u1, u0, rtol=0, atol=1e-11 * np.abs(u0).max())
    np.testing.assert_allclose(d1, d0, rtol=0, atol=1e-11 * np.abs(d0).max())
    assert c1["ib_stage_fused"] == 3 * 4
    for name in ("ib_interior", "ib_interpolate", "ib_spread", "ib_interpolate_lanes", "ib_spread_lanes"):
        assert name not in c1, name
    assert c0["ib_interior"] == 3 * 8 and "ib_stage_fused" not in c0


def test_fused_forcing_is_left_out_where_it_does_not_apply():
    """ib_fused=True leaves the separate launches where one block would not do: more than FUSED_PAIRS (point, node)
    pairs (a sphere of 78 points, 9,750 pairs) and moving bodies."""
    from warp_rsph.kernels.ib import FUSED_PAIRS

    sphere = wr.load_scene("sphere").replace(**{"domain.cells": [40, 24, 24], "domain.length": [8.0, 4.8, 4.8],
                                                "bodies.0.center": [2.5, 2.4, 2.4]})  # fmt: skip
    ib = wr.Simulation(sphere, device="cpu", ib_fused=True).solver.bodies
    assert ib.points.count * 125 > FUSED_PAIRS and not ib.fused
    moving = channel_cylinder(**{"bodies.0.motion": "prescribed", "bodies.0.velocity": [0.1, 0.0]})
    assert not wr.Simulation(moving, device="cpu", unsafe=True, ib_fused=True).solver.bodies.fused
    assert wr.Simulation(channel_cylinder(), device="cpu", unsafe=True, ib_fused=True).solver.bodies.fused
