"""M4' remeshing (kernels/remesh.py through ``Solver.remesh``): conservation, interpolation, Eq. 17, float32.

Particle p carries mass m_p = (rho0 + drho0_p) h^d and volume v_p = (1 + eps_v_p) h^d at x_p = X_p + d_p;
after remeshing it sits on its node X_p with the scattered mass and momentum (module docstring).

Moments about the origin are only conserved where the scatter does not wrap across the periodic
faces, so displacements vanish on the particles near the faces: a particle exactly on its node
keeps all of its mass (M4'(0) = 1, M4'(1) = M4'(2) = 0) and those particles add the same terms before
and after. The background rho0 h^d sum_j X_j^a is the same exact number before and after as well, so
the mass moments are compared in perturbation form, which makes the check as strict as the data.
"""

import math
from fractions import Fraction
from functools import cache

import numpy as np
import pytest
import warp as wp
from warp_rsph.kernels.arguments import pass_structs, rolled_kernel
from warp_rsph.kernels.neighbours import lattice_funcs
from warp_rsph.kernels.remesh import TILE_THREADS, remesh_kernels
from warp_rsph.kernels.smoothing import smoothing_funcs

import warp_rsph as wr

RHO0 = 1.0


def make_sim(device, dim, n, scheme="m4p", precision="float64", sums="auto"):
    scene = wr.load_scene("taylor-green" if dim == 2 else "taylor-green-3d").replace(
        **{"domain.cells": [n] * dim, "numerics.remesh": scheme, "numerics.remesh_sums": sums}
    )
    sim = wr.Simulation(scene, device=device, precision=precision)
    assert sim.scene.fluid.density == RHO0
    return sim


def node_coords(lat):
    return np.rint(lat.node_positions() / lat.h).astype(int)


def away_from_faces(lat, margin):
    """Particles whose home node is at least ``margin`` nodes from every face."""
    c = node_coords(lat)
    return np.all((c >= margin) & (c <= np.asarray(lat.cells) - 1 - margin), axis=1)


def read(state):
    return {k: getattr(state, k).numpy().astype(np.float64) for k in ("d", "u", "drho0", "eps_v")}


def mass_moments(X, d, drho, hd):
    """Perturbation parts of sum m x^a (orders 0, 1, 2): sum m x^a - rho0 h^d sum X^a, and their scales."""
    terms = [
        drho[:, None],
        drho[:, None] * (X + d) + RHO0 * d,
        (drho[:, None, None] * np.einsum("pa,pb->pab", X + d, X + d)
         + RHO0 * (np.einsum("pa,pb->pab", X, d) + np.einsum("pa,pb->pab", d, X) + np.einsum("pa,pb->pab", d, d))),
    ]  # fmt: skip
    return [hd * t.sum(axis=0) for t in terms], [hd * np.abs(t).sum(axis=0).max() for t in terms]


def momentum_moments(x, m, u):
    """sum m u (x)^a for orders 0, 1, 2, and their scales."""
    terms = [m[:, None] * u, np.einsum("p,pc,pa->pca", m, u, x), np.einsum("p,pc,pa,pb->pcab", m, u, x, x)]
    return [t.sum(axis=0) for t in terms], [np.abs(t).sum(axis=0).max() for t in terms]


@pytest.mark.parametrize("dim, n, jitter", [(2, 24, 0.5), (3, 14, 0.5), (2, 24, 2.5), (3, 16, 2.5)],
                         ids=["2d", "3d", "2d-far", "3d-far"])  # fmt: skip
@pytest.mark.parametrize("sums", ["default", "tiled"])
def test_plain_m4p_conserves_mass_momentum_and_moments(device, dim, n, jitter, sums):
    """Plain M4': totals of mass and momentum and their first and second moments conserved to rounding, by the
    scene's remeshing sums and by the tiled scatter.

    ``jitter`` is the largest displacement per axis in h; 2.5 h also moves particles off their home
    node's stencil (the remesh must still account for the node they leave).
    """
    # the gather ("auto" on CUDA in 3D) is exact only under one cell of displacement (kernels/remesh.py); beyond
    # it the scatter is the remeshing that must conserve
    default = "scatter" if jitter > 1.0 else "auto"
    sim = make_sim(device, dim, n, "m4p", sums=default if sums == "default" else sums)
    st, lat = sim.state, sim.state.lattice
    h, hd = lat.h, lat.h**dim
    X = lat.node_positions()
    rng = np.random.default_rng(dim + int(jitter * 10))
    d = rng.uniform(-jitter * h, jitter * h, X.shape)
    d[~away_from_faces(lat, int(math.ceil(jitter)) + 2)] = 0.0  # no scatter wraps across a face
    if jitter > 2.0:
        assert np.any(np.abs(d).max(axis=1) > 2.0 * h)
    u = rng.normal(size=X.shape)
    drho = rng.uniform(-0.05, 0.05, lat.count)
    st.set(d=d, u=u, drho0=drho, eps_v=np.zeros(lat.count))

    m_before, m_scale = mass_moments(X, d, drho, hd)
    p_before, p_scale = momentum_moments(X + d, (RHO0 + drho) * hd, u)
    sim.solver.remesh()
    new = read(st)
    assert np.all(new["d"] == 0.0) and np.all(new["eps_v"] == 0.0)
    m_after, _ = mass_moments(X, np.zeros_like(d), new["drho0"], hd)
    p_after, _ = momentum_moments(X, (RHO0 + new["drho0"]) * hd, new["u"])
    for order in range(3):
        np.testing.assert_allclose(m_after[order], m_before[order], rtol=0, atol=1e-12 * m_scale[order],
                                   err_msg=f"mass moment of order {order}")  # fmt: skip
        np.testing.assert_allclose(p_after[order], p_before[order], rtol=0, atol=1e-12 * p_scale[order],
                                   err_msg=f"momentum moment of order {order}")  # fmt: skip
    # and the scatter did move something: the new density differs from the old one
    assert np.abs(new["drho0"] - drho).max() > 1e-3


@pytest.mark.parametrize("dim, n", [(2, 20), (3, 12)])
def test_interpolate_m4p_is_exact_for_quadratics(device, dim, n):
    """f_p = sum_j f(X_j) M4'(x_p - X_j) equals f(x_p) for a quadratic f (M4' reproduces moments 0-2)."""
    lat = wr.Lattice(dim=dim, cells=(n,) * dim, h=1.0 / n)
    dtype = wp.float64
    vec = wp.types.vector(dim, dtype)
    rng = np.random.default_rng(20 + dim)
    X = lat.node_positions()
    d = rng.uniform(-1.5 * lat.h, 1.5 * lat.h, X.shape)
    c0, b, Q = rng.normal(), rng.normal(size=dim), rng.normal(size=(dim, dim))
    kernel = remesh_kernels(dim, dtype, "m4p").interpolate_m4p

    def interpolate(node_values):
        out = wp.zeros(lat.count, dtype=dtype, device=device)
        geometry = pass_structs(dim, dtype).Lattice()
        geometry.n, geometry.h, geometry.inv_h = lat.n, dtype(lat.h), dtype(1.0 / lat.h)
        wp.launch(kernel, dim=lat.count,
                  inputs=[geometry, wp.array(d, dtype=vec, device=device), wp.array(node_values, dtype=dtype,
                                                                                      device=device)],
                  outputs=[out], device=device)  # fmt: skip
        return out.numpy()

    inner = away_from_faces(lat, 4)  # the stencil of |d| <= 1.5 h reaches 3 nodes: no wrap
    x = X + d

    def quad(y):
        return c0 + y @ b + np.einsum("pa,ab,pb->p", y, Q, y)

    got = interpolate(quad(X))
    scale = np.abs(quad(x[inner])).max()
    np.testing.assert_allclose(got[inner], quad(x[inner]), rtol=0, atol=1e-12 * scale)
    # M4' is third order: a cubic is not reproduced (the test can tell)
    cubic = interpolate(X[:, 0] ** 3)
    assert np.abs(cubic[inner] - x[inner, 0] ** 3).max() > 1e-3 * lat.h**3


def smooth_map(lat):
    """d = 0.2 h sin(2 pi X_a + phi_a) per axis and eps_v = div d (so the volumes do not tile exactly)."""
    X = lat.node_positions()
    phase = np.array([0.3, 1.1, 2.0])[: lat.dim]
    d = 0.2 * lat.h * np.sin(2.0 * np.pi * X + phase)
    eps_v = (0.2 * lat.h * 2.0 * np.pi * np.cos(2.0 * np.pi * X + phase)).sum(axis=1)
    return d, eps_v


@pytest.mark.parametrize("dim, ns", [(2, (16, 32, 64)), (3, (12, 16, 24))], ids=["2d", "3d"])
def test_eq17_mass_drift_shrinks_with_h(device, dim, ns):
    """Eq. 17 divides by the scattered volume: one remesh of a smooth non-tiling map drifts the total mass
    by an amount that vanishes as h -> 0 (measured ~h^4 with d ~ h); plain M4' conserves it to rounding."""
    drifts = []
    for n in ns:
        for scheme in ("m4p-eq17", "m4p"):
            sim = make_sim(device, dim, n, scheme)
            lat = sim.state.lattice
            d, eps_v = smooth_map(lat)
            sim.state.set(d=d, u=np.zeros_like(d), drho0=np.zeros(lat.count), eps_v=eps_v)
            mass_before = sim.totals()["mass"]
            sim.solver.remesh()
            drift = abs(sim.totals()["mass"] - mass_before) / mass_before
            # the perturbation form of the totals: mass - rho0 L^d, read from drho0 directly
            drift_pert = abs(sim.state.drho0.numpy().sum()) / (RHO0 * lat.count)
            if scheme == "m4p":
                assert drift_pert < 1e-15 and drift < 1e-14
            else:
                np.testing.assert_allclose(drift, drift_pert, rtol=1e-6)
                drifts.append(drift_pert)
    drifts = np.asarray(drifts)
    assert np.all(drifts > 1e-12), f"Eq. 17 drift {drifts} is not measurable: the volumes tile?"
    assert np.all(np.diff(drifts) < 0), f"Eq. 17 drift does not shrink with h: {drifts}"
    order = float(np.polyfit(np.log(ns), -np.log(drifts), 1)[0])
    assert order >= 3.5, f"Eq. 17 drift order {order:.2f}, drifts {drifts}"


@pytest.mark.parametrize("scheme", ["m4p", "m4p-eq17", "lambda42", "lambda42-eq17"])
@pytest.mark.parametrize("dim, n", [(2, 32), (3, 16)])
def test_float32_remesh_keeps_small_density_perturbation(device, dim, n, scheme):
    """Particles near rest with drho0 ~ 1e-4 (M ~ 0.01): float32 drho0 after remeshing within 1e-3 of float64."""
    out = {}
    for precision in ("float64", "float32"):
        sim = make_sim(device, dim, n, scheme, precision)
        lat = sim.state.lattice
        X = lat.node_positions()
        rng = np.random.default_rng(7)
        inputs = dict(
            d=rng.uniform(-0.05 * lat.h, 0.05 * lat.h, X.shape),
            u=1e-3 * np.sin(2.0 * np.pi * X[:, ::-1]),
            drho0=1e-4 * np.cos(2.0 * np.pi * X[:, 0]) * np.sin(2.0 * np.pi * X[:, 1] + 0.3),
            eps_v=rng.uniform(-1e-4, 1e-4, lat.count),
        )
        sim.state.set(**{k: v.astype(np.float32) for k, v in inputs.items()})  # identical inputs in both
        sim.solver.remesh()
        out[precision] = read(sim.state)
    ref, f32 = out["float64"], out["float32"]
    err = np.abs(f32["drho0"] - ref["drho0"]).max() / np.abs(ref["drho0"]).max()
    assert err < 1e-3, f"float32 density perturbation off by {err:.2e} relative"
    u_err = np.abs(f32["u"] - ref["u"]).max() / np.abs(ref["u"]).max()
    assert u_err < 1e-3, f"float32 velocity off by {u_err:.2e} relative"


@pytest.mark.parametrize("dim, n", [(2, 20), (3, 10)])
@pytest.mark.parametrize("scheme", ["m4p", "m4p-eq17"])
@pytest.mark.parametrize("filtered", [False, True], ids=["plain", "filtered"])
def test_gather_equals_scatter(device, dim, n, scheme, filtered):
    """``numerics.remesh_sums = "gather"`` forms the same sums per node (no atomics) as the scatter per particle:
    equal to float64 rounding, with displacements up to the scene's largest (0.5 h), across the periodic faces,
    with volume strain (Eq. 17) and with the filter."""
    sims = {}
    rng = np.random.default_rng(7 + dim)
    for sums in ("scatter", "gather"):
        scene = wr.load_scene("taylor-green" if dim == 2 else "taylor-green-3d").replace(
            **{"domain.cells": [n] * dim, "numerics.remesh": scheme, "numerics.remesh_sums": sums}
        )
        sims[sums] = wr.Simulation(scene, device=device, precision="float64")
    lat = sims["scatter"].state.lattice
    X = lat.node_positions()
    d = rng.uniform(-0.5 * lat.h, 0.5 * lat.h, X.shape)
    u = rng.normal(size=X.shape)
    drho = rng.uniform(-0.05, 0.05, lat.count)
    eps = rng.uniform(-0.05, 0.05, lat.count)
    out = {}
    for sums, sim in sims.items():
        sim.state.set(d=d, u=u, drho0=drho, eps_v=eps)
        sim.solver.remesh(filtered=filtered)
        out[sums] = read(sim.state)
        assert sim.solver.launch_counts[f"remesh_{sums}_m4p"] == 1
    assert np.abs(out["scatter"]["drho0"] - drho).max() > 1e-3  # the remesh moved something
    # order-of-summation rounding (on CUDA the scatter's atomic additions come in any order), relative to the
    # largest value
    scale = np.abs(out["scatter"]["drho0"]).max()
    np.testing.assert_allclose(out["gather"]["drho0"], out["scatter"]["drho0"], rtol=0, atol=1e-13 * scale)
    scale = np.abs(out["scatter"]["u"]).max()
    np.testing.assert_allclose(out["gather"]["u"], out["scatter"]["u"], rtol=0, atol=1e-13 * scale)
    assert np.all(out["gather"]["d"] == 0.0) and np.all(out["gather"]["eps_v"] == 0.0)


def scatter_node_sums(sim, sums: str) -> dict:
    """The node sums (drho, mom, dvol) of one scatter of the state, by the plain or the tiled scatter."""
    sv = sim.solver
    inputs = [sv.lattice_args(), sv.rho0, sv.particle_args(), sv.node_args(), sv.clock, wp.float64(0.0)]
    if sums == "tiled":
        sv.launch(sv.remesh_k.remesh_scatter_m4p_tiled, dim=sv.tile_blocks, inputs=inputs, block_dim=TILE_THREADS)
    else:
        sv.launch(sv.remesh_k.remesh_scatter_m4p, dim=sim.state.count, inputs=inputs)
    return {k: getattr(sv, f"node_{k}").numpy().astype(np.float64) for k in ("drho", "mom", "dvol")}


@pytest.mark.parametrize("dim, n", [(2, 19), (3, 10), (3, 13)])  # 19, 13: the blocks overhang the lattice
@pytest.mark.parametrize("scheme", ["m4p", "m4p-eq17"])
@pytest.mark.parametrize("jitter", [0.5, 2.5], ids=["near", "far"])
@pytest.mark.parametrize("cpu_blocks", [False, True], ids=["one-thread-blocks", "128-thread-blocks"])
def test_tiled_scatter_equals_scatter(device, dim, n, scheme, jitter, cpu_blocks):
    """``numerics.remesh_sums = "tiled"`` (blocks of particles into a shared-memory tile of their nodes, the tile to
    the lattice) forms the scatter's node sums in another order: equal to float64 rounding, with volume strain,
    across the periodic faces, where the blocks overhang the lattice, and with particles displaced beyond one cell
    (which add to the lattice directly). On the CPU both with blocks of one thread (Warp's default: one thread walks
    the block's particles) and of 128 (warp.config.enable_cpu_blocks: the CUDA layout). (The node sums, not the
    finalised particles: where a node gets little mass or volume the finalisation's division magnifies any
    rounding.)"""
    if cpu_blocks and device != "cpu":
        pytest.skip("CUDA blocks are always the full block")
    saved = wp.config.enable_cpu_blocks
    wp.config.enable_cpu_blocks = cpu_blocks
    try:
        sim = make_sim(device, dim, n, scheme)
        lat = sim.state.lattice
        X = lat.node_positions()
        rng = np.random.default_rng(11 + dim)
        sim.state.set(d=rng.uniform(-jitter * lat.h, jitter * lat.h, X.shape), u=rng.normal(size=X.shape),
                      drho0=rng.uniform(-0.05, 0.05, lat.count), eps_v=rng.uniform(-0.05, 0.05, lat.count))  # fmt: skip
        out = {sums: scatter_node_sums(sim, sums) for sums in ("scatter", "tiled")}
        # the nodes are not cleared in between: the tiled sums come on top of the scatter's
        tiled = {k: out["tiled"][k] - out["scatter"][k] for k in out["tiled"]}
    finally:
        wp.config.enable_cpu_blocks = saved
    keys = ("drho", "mom", "dvol") if scheme == "m4p-eq17" else ("drho", "mom")
    for k in keys:
        scale = np.abs(out["scatter"][k]).max()
        assert scale > 1e-3, k
        np.testing.assert_allclose(tiled[k], out["scatter"][k], rtol=0, atol=1e-13 * scale, err_msg=k)


def test_tiled_remeshing_is_the_solver_choice():
    """A scene with numerics.remesh_sums = "tiled" remeshes with the tiled scatter only (one launch per remesh)."""
    sim = make_sim("cpu", 3, 10, "m4p-eq17", sums="tiled")
    sim.step(2)
    counts = sim.solver.launch_counts
    assert counts["remesh_scatter_m4p_tiled"] == 2 and "remesh_scatter_m4p" not in counts
    assert "remesh_gather_m4p" not in counts


@cache
def block_node_walks(dim: int, dtype, scheme: str, filter_order: int, filter_masked: bool):
    """The gather's and the filter's passes as one loop over the 5^d block, node k = lattice_funcs.block_node(k, 5)
    (x fastest, then y, then z) with lattice_funcs.neighbour_index_any per node: the references of the kernels'
    rows of five. The same node sums' functions (remesh_kernels'), the same operations in the same order."""
    rk = remesh_kernels(dim, dtype, scheme, True, filter_order, filter_masked)
    lf, sf, args = lattice_funcs(dim, dtype), smoothing_funcs(dtype), pass_structs(dim, dtype)
    Lattice, Particles, NodeSums, FilterMask, vec = args.Lattice, args.Particles, args.NodeSums, args.FilterMask, lf.vec
    eq17, nodes5, centre = rk.eq17, 5**dim, wp.vec3i(2, 2, 2 if dim == 3 else 0)

    @rolled_kernel
    def gather_block(lat: Lattice, rho0: dtype, parts: Particles, nodes: NodeSums):
        j = wp.tid()
        cj = lf.lattice_coords(j, lat.n)
        acc_drho = dtype(0.0)
        acc_dvol = dtype(0.0)
        acc_mom = vec()
        for k in range(nodes5):
            o = lf.block_node(k, 5) - centre
            p = lf.neighbour_index_any(cj, o, lat.n)
            dp = parts.d[p] * lat.inv_h
            w = rk.gather_weight(-o[0], dp[0]) * rk.gather_weight(-o[1], dp[1])
            if wp.static(dim == 3):
                w = w * rk.gather_weight(-o[2], dp[2])
            w_minus_delta = w
            if o[0] == 0 and o[1] == 0 and o[2] == 0:
                ez = dtype(0.0)
                if wp.static(dim == 3):
                    ez = sf.m4p_defect0(dp[2])
                w_minus_delta = rk.home_defect(sf.m4p_defect0(dp[0]), sf.m4p_defect0(dp[1]), ez)
            if w != dtype(0.0) or w_minus_delta != dtype(0.0):
                dr = parts.drho0[p]
                ev = dtype(0.0)
                if wp.static(eq17):
                    ev = parts.eps_v[p]
                to_drho, to_mom, to_dvol = rk.node_share(w, w_minus_delta, dr, ev, (rho0 + dr) * parts.u[p], rho0)
                acc_mom += to_mom
                acc_drho += to_drho
                if wp.static(eq17):
                    acc_dvol += to_dvol
        nodes.drho[j] = acc_drho
        nodes.mom[j] = acc_mom
        if wp.static(eq17):
            nodes.dvol[j] = acc_dvol

    @rolled_kernel
    def filter_block(lat: Lattice, rho0: dtype, nodes: NodeSums, mask: FilterMask, parts: Particles):
        j = wp.tid()
        cj = lf.lattice_coords(j, lat.n)
        dr_plain = nodes.drho[j]
        mom_plain = nodes.mom[j]
        dv_plain = dtype(0.0)
        if wp.static(eq17):
            dv_plain = nodes.dvol[j]
        dr = dtype(0.0)
        dv = dtype(0.0)
        mom = vec()
        for k in range(nodes5):
            c = lf.block_node(k, 5)
            w = rk.filter_weight(c[0]) * rk.filter_weight(c[1])
            if wp.static(dim == 3):
                w = w * rk.filter_weight(c[2])
            q = lf.neighbour_index_any(cj, c - centre, lat.n)
            if wp.static(filter_masked):
                w = w * rk.filter_mask(mask.phi[q], mask.lo, mask.inv_width)
                dr += w * (nodes.drho[q] - dr_plain)
                mom += w * (nodes.mom[q] - mom_plain)
                if wp.static(eq17):
                    dv += w * (nodes.dvol[q] - dv_plain)
            else:
                dr += w * nodes.drho[q]
                mom += w * nodes.mom[q]
                if wp.static(eq17):
                    dv += w * nodes.dvol[q]
        if wp.static(filter_masked):
            m_j = rk.filter_mask(mask.phi[j], mask.lo, mask.inv_width)
            dr = dr_plain + m_j * dr
            mom = mom_plain + m_j * mom
            dv = dv_plain + m_j * dv
        if wp.static(eq17):
            u_new = mom / ((rho0 + dr / (dtype(1.0) + dv)) * (dtype(1.0) + dv))
            rk.new_particle(parts, j, u_new, dr / (dtype(1.0) + dv))
        else:
            rk.new_particle(parts, j, mom / (rho0 + dr), dr)

    return rk, gather_block, filter_block


def block_walk_args(dim, dtype, cells, rng):
    """Lattice, particles (displaced up to 0.9 h, a tenth of them on their nodes), node sums and a filter mask
    (0, ramping and 1) on a periodic lattice of ``cells`` nodes, random; and a fresh Particles and NodeSums."""
    args, vec = pass_structs(dim, dtype), wp.types.vector(dim, dtype)
    count, h = int(np.prod(cells)), 0.1
    lat = args.Lattice()
    lat.n, lat.h, lat.inv_h = wp.vec3i(*cells, *([1] * (3 - dim))), dtype(h), dtype(1.0 / h)

    def scalars(a):
        return wp.array(a, dtype=dtype, device="cpu")

    def vectors(a):
        return wp.array(a, dtype=vec, device="cpu")

    def particles(d, u, drho0, eps_v):
        parts = args.Particles()
        parts.d, parts.u, parts.drho0, parts.eps_v = vectors(d), vectors(u), scalars(drho0), scalars(eps_v)
        return parts

    def node_sums(drho, mom, dvol):
        nodes = args.NodeSums()
        nodes.drho, nodes.mom, nodes.dvol = scalars(drho), vectors(mom), scalars(dvol)
        return nodes

    d = rng.uniform(-0.9 * h, 0.9 * h, (count, dim))
    d[rng.random(count) < 0.1] = 0.0
    small = rng.uniform(-0.05, 0.05, (4, count))
    parts = particles(d, rng.normal(size=(count, dim)), small[0], small[1])
    nodes = node_sums(small[2], rng.normal(size=(count, dim)), small[3])
    mask = args.FilterMask()
    mask.phi, mask.lo, mask.inv_width = scalars(rng.uniform(-h, 5.0 * h, count)), dtype(h), dtype(1.0 / (2.0 * h))
    zeros = np.zeros((count, dim))
    return lat, parts, nodes, mask, lambda: particles(zeros, zeros, zeros[:, 0], zeros[:, 0]), \
        lambda: node_sums(zeros[:, 0], zeros, zeros[:, 0])  # fmt: skip


def struct_bytes(s, fields) -> list[bytes]:
    return [getattr(s, f).numpy().tobytes() for f in fields]


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("dim", [2, 3])
def test_gather_and_filter_walk_the_block_in_block_node_order(dim, precision):
    """The gather and the filter walk a node's 5^d block row by row (a loop of five along x per row; the x index
    stepped, the rows' y and z wrapped once per row): the same nodes with the same weights in the same order as one
    loop over block_node(k, 5), so their sums are the same to the last bit (CPU). Plain M4' and Eq. 17, the filter
    of order 2 and masked of order 4, on lattices with seams in every stencil and with fewer than 5 nodes on an axis
    (the block wraps onto itself)."""
    dtype = wp.float32 if precision == "float32" else wp.float64
    rng = np.random.default_rng(11 + dim)
    shapes = [(9, 7), (2, 3), (1, 4)] if dim == 2 else [(6, 5, 7), (4, 2, 3), (1, 3, 2)]
    configs = [("m4p", 2, False), ("m4p-eq17", 4, True)]
    for cells in shapes:
        lat, parts, nodes, mask, new_parts, new_nodes = block_walk_args(dim, dtype, cells, rng)
        count, rho0 = int(np.prod(cells)), dtype(1.0)
        for scheme, order, masked in configs:
            rk, gather_block, filter_block = block_node_walks(dim, dtype, scheme, order, masked)
            sums = {}
            for name, kernel in (("rows", rk.remesh_gather_m4p), ("block", gather_block)):
                out = new_nodes()
                inputs = [lat, rho0, parts, out] + ([wp.zeros(1, dtype=wp.float64, device="cpu"), wp.float64(0.0)]
                                                    if name == "rows" else [])  # fmt: skip
                wp.launch(kernel, dim=count, inputs=inputs, device="cpu")
                sums[name] = struct_bytes(out, ("drho", "mom", "dvol"))
            assert sums["rows"] == sums["block"], (cells, scheme)
            assert np.count_nonzero(np.frombuffer(sums["rows"][0], dtype=parts.drho0.dtype)) == count
            new = {}
            for name, kernel in (("rows", rk.remesh_finalize_filtered), ("block", filter_block)):
                out = new_parts()
                wp.launch(kernel, dim=count, inputs=[lat, rho0, nodes, mask, out], device="cpu")
                new[name] = struct_bytes(out, ("u", "drho0"))
            assert new["rows"] == new["block"], (cells, scheme, order, masked)
            assert new["rows"][1] != nodes.drho.numpy().tobytes()  # the filter changed the sums


def test_gather_runs_are_bit_identical_and_match_scatter(device):
    """A Taylor-Green run with gathered remeshing: bit-identical on repeat (on CUDA too: no atomics in the step of
    a body-free scene), and within float32 rounding of the scattered run."""
    def run(sums):
        scene = wr.load_scene("taylor-green").replace(
            **{"domain.cells": [32, 32], "numerics.remesh_sums": sums, "time.t_end": 0.02, "output.fields_every": None}
        )
        sim = wr.Simulation(scene, device=device, precision="float32")
        sim.run()
        return sim.velocities(), sim.densities()

    u1, r1 = run("gather")
    u2, r2 = run("gather")
    assert np.array_equal(u1, u2) and np.array_equal(r1, r2)
    u3, _ = run("scatter")
    assert np.abs(u1 - u3).max() < 1e-5 * np.abs(u3).max()


def test_gather_matches_scatter_with_a_body_and_open_boundaries():
    """A cylinder between inflow and outflow image layers (IB forcing, level set, ghost densities, the filter): 20
    RK4 steps with gathered and with scattered remeshing agree to float64 rounding amplified over the steps."""
    def run(sums):
        scene = wr.load_scene("cylinder").replace(**{
            "domain.cells": [96, 48], "domain.length": [12.0, 6.0], "bodies.0.center": [4.0, 3.0],
            "bodies.0.diameter": 1.0, "time.dt": None, "effects.filter_every": 5, "boundaries.ramp_time": 0.0,
            "numerics.remesh_sums": sums, "output.diagnostics_every": 5,
        })  # fmt: skip
        sim = wr.Simulation(scene, device="cpu", precision="float64")
        sim.step(20)
        return sim.velocities(), sim.densities(), sim.solver.bodies.forces()

    ug, rg, fg = run("gather")
    us, rs, fs = run("scatter")
    assert np.abs(us).max() > 0.1  # the inflow has started
    assert np.abs(ug - us).max() < 1e-11 * np.abs(us).max()
    assert np.abs(rg - rs).max() < 1e-11
    assert np.abs(fg - fs).max() < 1e-10 * max(np.abs(fs).max(), 1e-300)


def test_remesh_sums_auto_picks_the_scatter_on_the_cpu():
    """The default "auto" takes the faster sums as measured: the scatter on the CPU (the gather costs 1.2-1.3x there),
    also for 3D; it is recorded in the run's attributes. (On CUDA it takes the gather for 3D within the limits.)"""
    from warp_rsph.outputs import run_attrs

    for name in ("taylor-green", "taylor-green-3d"):
        scene = wr.load_scene(name).replace(**{"domain.cells": [16] * (2 if name == "taylor-green" else 3)})
        assert scene.numerics.remesh_sums == "auto"
        sim = wr.Simulation(scene, device="cpu")
        assert sim.solver.remesh_sums == "scatter" and not sim.solver.remesh_gather
        assert run_attrs(sim)["remesh_sums"] == "scatter"
    gathered = wr.Simulation(scene.replace(**{"numerics.remesh_sums": "gather"}), device="cpu")
    assert gathered.solver.remesh_gather
    if wp.is_cuda_available():  # 3D on CUDA: the gather (faster there); 2D: the scatter
        assert wr.Simulation(scene, device="cuda:0").solver.remesh_sums == "gather"
        flat = wr.load_scene("taylor-green").replace(**{"domain.cells": [16, 16]})
        assert wr.Simulation(flat, device="cuda:0").solver.remesh_sums == "scatter"


def test_m4p_dispersion_of_a_shear_across_the_lattice():
    """A shear wave u = sin(K s) t at slope 1/2 (no bodies, warp_rsph.analytic_flows.run_shear_wave): M4' remeshing
    conserves moments only up to the second, so each step adds -(h^2 / 6) sum_a d_a^3 (delta_a rho u) with
    delta = u dt, a sin(2 K s) harmonic that a flow along a lattice axis never gets. Measured at a quarter of the
    stable dt against its analytic amplitude: 2.510e-3 / 2.720e-3 (h = 1/32), 6.496e-4 / 6.799e-4 (1/64), within
    10% and order 2; the cos(2 K s) part and the aligned wave's harmonic are rounding. The inclined channel's
    antisymmetric error (docs/method.md, "Body coupling") is this source."""
    from warp_rsph import analytic_flows as af

    rows = [af.run_shear_wave(n, dt_factor=0.25) for n in (32, 64)]
    for r in rows:
        assert abs(r["harmonic"] / r["predicted"] - 1.0) < 0.1, r
        assert abs(r["harmonic_cos"]) < 1e-12, r
    assert math.log(rows[0]["harmonic"] / rows[1]["harmonic"]) / math.log(2.0) > 1.9, rows
    aligned = af.run_shear_wave(32, periods=(0, 1), dt_factor=0.25)
    assert aligned["predicted"] == 0.0 and abs(aligned["harmonic"]) < 1e-12, aligned


def test_lambda42_kernel_moments_and_smoothness():
    """Lambda_{4,2} (kernels/smoothing.py; Cottet, Etancelin, Perret & Weynans 2014): sum_j W(a - j) (j - a)^k =
    delta_k0 for k = 0..4 at any a (the fifth moment is not zero), interpolating (W(0) = 1, W(1) = W(2) = 0),
    support 3, continuous with a continuous first and second derivative at the knots 1, 2, 3. M4' misses the
    third moment (the dispersion of a shear across the lattice, test below)."""
    from warp_rsph.kernels.smoothing import lambda42_numpy, m4p_numpy

    j = np.arange(-8, 9)
    for a in (0.0, 0.13, 0.37, 0.5, -0.29, 0.9, 2.61):
        w = lambda42_numpy(a - j)
        moments = [np.sum(w * (j - a) ** k) for k in range(6)]
        np.testing.assert_allclose(moments[:5], [1.0, 0.0, 0.0, 0.0, 0.0], rtol=0, atol=1e-13)
        if a % 0.5 != 0.0:
            assert abs(moments[5]) > 0.1, (a, moments)
        assert abs(np.sum(m4p_numpy(a - j) * (j - a) ** 3)) > 1e-2 or a % 0.5 == 0.0
    assert lambda42_numpy(np.array([0.0, 1.0, 2.0, 3.0, 3.5])).tolist() == [1.0, 0.0, 0.0, 0.0, 0.0]
    e = 1e-5
    for knot in (1.0, 2.0, 3.0):
        left, mid, right = lambda42_numpy(np.array([knot - 2 * e, knot - e, knot])), lambda42_numpy(
            np.array([knot])), lambda42_numpy(np.array([knot, knot + e, knot + 2 * e]))  # fmt: skip
        assert abs(left[-1] - mid[0]) == 0.0 and abs(right[0] - mid[0]) == 0.0
        d1_left, d1_right = (left[2] - left[1]) / e, (right[1] - right[0]) / e
        assert abs(d1_left - d1_right) < 1e-3, knot  # C1 (one-sided differences agree to O(e))
        d2_left = (left[2] - 2 * left[1] + left[0]) / e**2
        d2_right = (right[2] - 2 * right[1] + right[0]) / e**2
        assert abs(d2_left - d2_right) < 1e-2 * max(1.0, abs(d2_left)), knot  # C2


def lambda42_exact(s):
    """Lambda_{4,2} in the arithmetic of its argument (a Fraction: exact)."""
    x = abs(s)
    if x < 1:
        return -(x - 1) * (25 * x**4 - 38 * x**3 - 3 * x**2 + 12 * x + 12) / 12
    if x < 2:
        return (x - 1) * (x - 2) * (25 * x**3 - 114 * x**2 + 153 * x - 48) / 24
    if x < 3:
        return -(x - 2) * (x - 3) ** 3 * (5 * x - 8) / 24
    return 0 * x


@pytest.mark.parametrize("dtype", [wp.float64, wp.float32], ids=["float64", "float32"])
def test_lambda42_offset_and_defect_keep_relative_precision(dtype):
    """smoothing_funcs' lambda42_offset (the weight of the node o steps from home, the knots' distances formed from
    delta) and lambda42_defect0 (the home node's W - 1) against the float64 host formula: relative to the weight
    itself, also for tiny weights near the knots and tiny defects near delta = 0 (float32: 1e-5; float64: 1e-12)."""
    from warp_rsph.kernels.smoothing import lambda42_numpy, offset_kernel

    deltas = np.array([1e-6, -3e-5, 2e-3, -0.01, 0.1, -0.25, 0.49, 0.5, -0.5, 0.9])
    o = np.repeat(np.arange(-3, 4), deltas.size)
    delta = np.tile(deltas, 7)
    out = wp.zeros((o.size, 2), dtype=dtype, device="cpu")
    np_dtype = np.float32 if dtype == wp.float32 else np.float64
    delta_t = delta.astype(np_dtype)
    wp.launch(offset_kernel(dtype, "lambda42"), dim=o.size, device="cpu",
              inputs=[wp.array(o.astype(np.int32), dtype=int, device="cpu"), wp.array(delta_t, dtype=dtype,
                                                                                          device="cpu")],
              outputs=[out])  # fmt: skip
    got = out.numpy().astype(np.float64)
    # the exact values at the very inputs (rational arithmetic: the host formula's x - k would cancel)
    exact = [lambda42_exact(Fraction(int(oi)) - Fraction(float(di))) for oi, di in zip(o, delta_t, strict=True)]
    exact_w = np.array([float(w) for w in exact])
    exact_defect = np.array([float(lambda42_exact(Fraction(float(di))) - 1) for di in delta_t])
    assert np.abs(exact_w - lambda42_numpy(o - delta_t.astype(np.float64))).max() < 1e-15
    rtol = 1e-5 if dtype == wp.float32 else 1e-12
    nonzero = exact_w != 0.0
    assert nonzero.sum() > 50
    np.testing.assert_allclose(got[nonzero, 0], exact_w[nonzero], rtol=rtol, atol=0)
    assert np.all(got[~nonzero, 0] == 0.0)
    np.testing.assert_allclose(got[:, 1], exact_defect, rtol=rtol, atol=0)
    assert abs(exact_defect[0]) < 1e-11  # delta = 1e-6: 1 + defect would lose it in float32


def all_nodes_scatter(lat, d, u, drho, eps_v, weight, eq17):
    """The remeshing's sums from every particle to every node (host, float64, periodic distances), per unit volume
    h^d: (numerator, denominator) of the new density perturbation, plain rho_j - rho0 = sum_p m_p W(x_p - X_j) -
    rho0 over 1, Eq. 17 sum_p (m_p / v_p - rho0) v_p W over sum_p v_p W; and (numerator, denominator) of the new
    velocity, u_j = sum_p m_p u_p W / sum_p m_p W (with Lambda_{4,2}'s negative lobes a denominator can come near
    0 for random displacements, so the test compares numerators)."""
    coords = node_coords(lat)
    n = np.asarray(lat.cells)
    rel = coords[None, :, :] - coords[:, None, :] - d[:, None, :] / lat.h  # (particle, node, axis) in h
    rel = (rel + n / 2) % n - n / 2
    w = np.prod(weight(rel), axis=2)
    m = RHO0 + drho
    mass = m @ w
    mom = ((m[:, None] * u).T @ w).T
    if not eq17:
        return mass - RHO0, np.ones_like(mass), mom, mass
    v = 1.0 + eps_v
    return ((m / v - RHO0) * v) @ w, v @ w, mom, mass


@pytest.mark.parametrize("scheme", ["m4p", "lambda42", "m4p-eq17", "lambda42-eq17"])
@pytest.mark.parametrize("dim, n, jitter", [(2, 12, 0.5), (2, 12, 3.5), (3, 8, 0.5)], ids=["2d", "2d-far", "3d"])
def test_scatter_against_the_all_nodes_reference(dim, n, jitter, scheme):
    """The solver's scatter and finalisation against the host sum over all particles and nodes (periodic), with M4'
    and with Lambda_{4,2} (6^d nodes), plain and Eq. 17: the same density and velocity to 1e-13 (3.5 h of
    displacement moves particles off their home node's stencil); the plain ones conserve total mass and momentum
    to rounding."""
    from warp_rsph.kernels.smoothing import lambda42_numpy, m4p_numpy

    sim = make_sim("cpu", dim, n, scheme, sums="scatter")
    lat = sim.state.lattice
    X = lat.node_positions()
    rng = np.random.default_rng(3 * dim + int(jitter))
    d = rng.uniform(-jitter * lat.h, jitter * lat.h, X.shape)
    u = rng.normal(size=X.shape)
    drho = rng.uniform(-0.05, 0.05, lat.count)
    eps_v = rng.uniform(-0.05, 0.05, lat.count)
    sim.state.set(d=d, u=u, drho0=drho, eps_v=eps_v)
    sim.solver.remesh()
    new = read(sim.state)
    wide, eq17 = scheme.startswith("lambda42"), scheme.endswith("eq17")
    num, den, mom, mass = all_nodes_scatter(lat, d, u, drho, eps_v, lambda42_numpy if wide else m4p_numpy, eq17)
    assert np.abs(num / den - drho).max() > 1e-3  # the remesh moves something
    np.testing.assert_allclose(new["drho0"] * den, num, rtol=0, atol=1e-13 * max(1.0, np.abs(num).max()))
    np.testing.assert_allclose(new["u"] * mass[:, None], mom, rtol=0, atol=1e-13 * np.abs(mom).max())
    assert sim.solver.remesh_k.wide == wide and sim.solver.remesh_k.eq17 == eq17
    assert sim.solver.launch_counts["remesh_scatter_m4p"] == 1
    if not eq17:
        assert abs(new["drho0"].sum() - drho.sum()) < 1e-12 * lat.count
        mom = ((RHO0 + new["drho0"])[:, None] * new["u"]).sum(axis=0)
        np.testing.assert_allclose(mom, ((RHO0 + drho)[:, None] * u).sum(axis=0), rtol=0, atol=1e-12 * lat.count)


@pytest.mark.parametrize("dim, n", [(2, 24), (3, 14)])
def test_lambda42_reproduces_cubics_and_conserves_moments(dim, n):
    """Lambda_{4,2} remeshing (plain) conserves the moments of mass up to the fourth per axis: for particles with
    random displacements (none near the faces: no wrap) sum_j m_j X_j^k = sum_p m_p x_p^k for every monomial of
    degree <= 4 in 2D (<= 3 in 3D), to 1e-12 of its terms; and particles all displaced by one delta carrying a cubic
    give the cubic's values at the nodes. M4' (moments up to the second) fails both at degree 3."""
    powers = [k for k in np.ndindex(*(5,) * dim) if sum(k) <= (4 if dim == 2 else 3)]
    errors = {}
    for scheme in ("lambda42", "m4p"):
        sim = make_sim("cpu", dim, n, scheme, sums="scatter")
        lat = sim.state.lattice
        hd = lat.h**dim
        X = lat.node_positions() - 0.5  # moments about the box's centre
        rng = np.random.default_rng(40 + dim)
        d = rng.uniform(-0.5 * lat.h, 0.5 * lat.h, X.shape)
        d[~away_from_faces(lat, 4)] = 0.0
        drho = rng.uniform(-0.05, 0.05, lat.count)
        sim.state.set(d=d, u=np.zeros_like(X), drho0=drho, eps_v=np.zeros(lat.count))
        sim.solver.remesh()
        after = read(sim.state)["drho0"]
        worst = 0.0
        for k in powers:
            xk, Xk = np.prod((X + d) ** k, axis=1), np.prod(X**k, axis=1)
            before = drho * xk + RHO0 * (xk - Xk)  # perturbation form: the background rho0 sum X^k cancels
            scale = hd * np.abs(before).sum()
            worst = max(worst, abs(hd * (after * Xk).sum() - hd * before.sum()) / scale)
        # one delta for all: the cubic's values at the nodes away from the faces (no wrap)
        delta = np.array([0.31, -0.17, 0.23])[:dim] * lat.h
        x = X + delta

        def cubic(y):
            return 0.01 * (y[:, 0] ** 3 + 0.3 * y[:, 0] ** 2 * y[:, 1] + 0.2 * y[:, 1] - 0.1)

        sim.state.set(d=np.broadcast_to(delta, X.shape).copy(), u=np.zeros_like(X), drho0=cubic(x),
                      eps_v=np.zeros(lat.count))  # fmt: skip
        sim.solver.remesh()
        inner = away_from_faces(lat, 4)
        got = read(sim.state)["drho0"]
        errors[scheme] = (worst, np.abs(got[inner] - cubic(X[inner])).max() / np.abs(cubic(X[inner])).max())
    assert errors["lambda42"][0] < 1e-12 and errors["lambda42"][1] < 1e-12, errors
    assert errors["m4p"][0] > 1e-6 and errors["m4p"][1] > 1e-6, errors


def test_lambda42_takes_the_dispersion_of_a_shear_across_the_lattice_down():
    """The shear wave of test_m4p_dispersion_of_a_shear_across_the_lattice (h = 1/32, a quarter of the stable dt)
    with Lambda_{4,2}, which conserves the third moment too: the sin(2 K s) harmonic falls from 2.510e-3 (M4', Eq.
    17) to 5.196e-4 (Eq. 17) and 5.096e-4 (plain), 4.8x (at h = 1/64: 6.496e-4 to 7.96e-5); what is left is the
    O(dt) part of the later Runge-Kutta stages (docs/method.md, "Why the inclined channel stays below order 1.8").
    The decaying mode itself is unchanged (to 3e-5)."""
    from warp_rsph import analytic_flows as af

    m4p = af.run_shear_wave(32, dt_factor=0.25)
    for scheme in ("lambda42-eq17", "lambda42"):
        r = af.run_shear_wave(32, dt_factor=0.25, remesh=scheme)
        assert r["harmonic"] < m4p["harmonic"] / 4.0, (scheme, r["harmonic"], m4p["harmonic"])
        assert abs(r["harmonic_cos"]) < 1e-12 and abs(r["mode"] / m4p["mode"] - 1.0) < 1e-3, r


@pytest.mark.parametrize("key, value, message", [
    ("numerics.remesh_sums", "gather", "scatter only"),
    ("numerics.remesh_sums", "tiled", "scatter only"),
])  # fmt: skip
@pytest.mark.parametrize("scheme", ["lambda42", "lambda42-eq17"])
def test_lambda42_refuses_what_reaches_two_cells_only(key, value, message, scheme):
    """The gathered and tiled sums (the 5^d block, the tile of the nodes within two cells) are built for M4'
    remeshing's 2-cell reach: a scene asking for them with Lambda_{4,2} is a SceneError; numerics.remesh_sums =
    "auto" takes the scatter. (The inflow/outflow image layers take one more layer: test_ib.py,
    test_open_channel_stays_uniform.)"""
    base = wr.load_scene("taylor-green").replace(**{"domain.cells": [16, 16], "numerics.remesh": scheme})
    with pytest.raises(wr.SceneError, match=message):
        base.replace(**{key: value})
    assert wr.Simulation(base, device="cpu").solver.remesh_sums == "scatter"


def test_lambda42_refuses_several_ranks():
    """A slab's halo rows are sized for M4' remeshing's reach: warp_rsph.distributed refuses Lambda_{4,2}."""
    from warp_rsph.distributed import check_scene

    scene = wr.load_scene("taylor-green").replace(**{"numerics.remesh": "lambda42-eq17"})
    with pytest.raises(wr.SceneError, match="one rank only"):
        check_scene(scene)
    check_scene(scene.replace(**{"numerics.remesh": "m4p-eq17"}))


def test_m4p_remeshing_builds_nothing_of_lambda42(generated_code):
    """Without numerics.remesh = 'lambda42' nothing of it is compiled or launched: the M4' scatter's generated code
    calls no Lambda_{4,2} function and walks 4 nodes per axis, Lambda_{4,2}'s 6; the remeshing launches the same
    kernels either way (one scatter, one finalisation)."""
    for scheme in ("m4p", "m4p-eq17", "lambda42"):
        k = remesh_kernels(2, wp.float64, scheme)
        code, _ = generated_code(k.remesh_scatter_m4p)
        text = "\n".join(code)
        assert ("lambda42" in text) == (scheme == "lambda42"), scheme
        assert (k.remesh_gather_m4p is None) == (scheme == "lambda42")
    counts = {}
    for scheme in ("m4p", "lambda42"):
        sim = make_sim("cpu", 2, 16, scheme)
        sim.solver.remesh()
        counts[scheme] = dict(sim.solver.launch_counts)
        assert sim.solver.node_dvol.shape[0] == 0
    assert counts["m4p"] == counts["lambda42"]


def test_plain_lambda42_warns_from_its_own_acoustic_cell_reynolds_number():
    """Plain Lambda_{4,2} amplifies acoustic modes at a lower c0 h / nu than plain M4' (16^2 Taylor-Green, Mach
    0.05: bounded for 2e4 steps at 12.5 and 25, energy growing at 37.5, blown up at 50, 62.5 and 125; M4' is bounded
    to 62.5, docs/stability.md): a StabilityWarning above LAMBDA42_MAX_ACOUSTIC_CELL_RE = 25, where M4' has none;
    the Eq. 17 form (bounded at 125 and 1250) has none either."""
    from warp_rsph.scene import LAMBDA42_MAX_ACOUSTIC_CELL_RE, M4P_MAX_ACOUSTIC_CELL_RE

    assert LAMBDA42_MAX_ACOUSTIC_CELL_RE < M4P_MAX_ACOUSTIC_CELL_RE
    scene = wr.load_scene("taylor-green").replace(**{"domain.cells": [16, 16], "fluid.reynolds": 50.0,
                                                     "fluid.mach": 0.05})  # fmt: skip  c0 h / nu = 62.5
    assert scene.numerics.remesh == "m4p" and scene.stability_warnings() == []
    (warning,) = scene.replace(**{"numerics.remesh": "lambda42"}).stability_warnings()
    assert "c0 h / nu = 62.5 (above 25.0)" in warning and "'lambda42-eq17'" in warning
    assert scene.replace(**{"numerics.remesh": "lambda42-eq17"}).stability_warnings() == []
    assert scene.replace(**{"numerics.remesh": "lambda42", "fluid.reynolds": 20.0}).stability_warnings() == []
