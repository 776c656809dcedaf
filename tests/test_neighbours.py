"""Neighbour structures (kernels/neighbours.py): the lattice offset table and the periodic HashGrid.

On disordered particles x_p = X_p + d_p (|d| up to 0.3 h, some particles on and across the periodic
faces), both paths of ``sph_kernels(...).list_neighbours`` must return exactly the neighbour sets of
an all-pairs numpy reference with the periodic minimum image.
"""

import itertools
import math

import numpy as np
import pytest
import warp as wp
from warp_rsph.kernels.arguments import pass_structs
from warp_rsph.kernels.neighbours import PeriodicHashGrid, lattice_offsets
from warp_rsph.kernels.sph import sph_kernels

import warp_rsph as wr
from warp_rsph.state import Lattice

JITTER = 0.3  # largest displacement per axis, in h
CAP = 256  # neighbour list capacity per particle


def disordered(dim, cells, h, seed):
    """Lattice-ordered displacements d [length], uniform in [-0.3 h, 0.3 h] per axis, with particles
    placed on and just across the periodic faces (x = 0 exactly, x = -1e-17 and -1e-12 h, which wrap to
    the box length and just below it)."""
    lat = Lattice(dim=dim, cells=tuple(cells), h=h)
    rng = np.random.default_rng(seed)
    d = rng.uniform(-JITTER * h, JITTER * h, (lat.count, dim))
    coords = np.rint(lat.node_positions() / h).astype(int)
    for a in range(dim):
        low = np.flatnonzero(coords[:, a] == 0)
        d[low[0::5], a] = 0.0  # exactly on the face
        d[low[1::5], a] = -1e-17  # wraps to just below the opposite face (rounds onto the box length)
        d[low[2::5], a] = -JITTER * h
        d[low[3::5], a] = -1e-12 * h
        d[low[4::10], a] = JITTER * h
    return lat, d


def reference_neighbours(lat, d, radius):
    """All pairs with |x_p - x_q| < radius under the minimum image, and the pairs within 1e-12 of the radius."""
    box = np.asarray(lat.lengths)
    x = np.mod(lat.node_positions() + d, box)
    sets, ambiguous, crossing = [], set(), 0
    for p in range(lat.count):
        r = x[p] - x
        raw = np.sqrt((r * r).sum(axis=1))
        r -= box * np.rint(r / box)
        dist = np.sqrt((r * r).sum(axis=1))
        dist[p] = np.inf
        near = dist < radius
        sets.append(set(np.flatnonzero(near).tolist()))
        ambiguous |= {(p, q) for q in np.flatnonzero(np.abs(dist - radius) < 1e-12)}
        crossing += int((near & (raw >= radius)).sum())
    return sets, ambiguous, crossing


def list_neighbours(lat, d, radius, path, device, table_radius=None):
    """Neighbour sets from the Warp kernel, through the lattice offset table or the periodic HashGrid."""
    dtype = wp.float64
    vec = wp.types.vector(lat.dim, dtype)
    kernels = sph_kernels(lat.dim, dtype, path)
    d_arr = wp.array(d, dtype=vec, device=device)
    box = vec(*lat.lengths)
    if path == "lattice":
        if table_radius is None:
            table_radius = radius / lat.h + 2.0 * JITTER * math.sqrt(lat.dim)
        offsets = wp.array(lattice_offsets(lat.dim, table_radius), dtype=wp.vec3i, device=device)
        grid, points = wp.uint64(0), wp.empty(0, dtype=wp.types.vector(3, dtype), device=device)
    else:
        offsets = wp.empty(0, dtype=wp.vec3i, device=device)
        hg = PeriodicHashGrid(dim=lat.dim, cells=lat.cells, h=lat.h, radius=radius, dtype=dtype, device=device)
        hg.build(d_arr, box)
        grid, points = hg.id, hg.points
    args = pass_structs(lat.dim, dtype)
    geometry, parts = args.Lattice(), args.Particles()
    geometry.n, geometry.h, geometry.box = lat.n, dtype(lat.h), box
    geometry.offsets, geometry.grid, geometry.points = offsets, grid, points
    parts.d = d_arr
    listing = args.NeighbourList()
    listing.radius = dtype(radius)
    listing.count = wp.zeros(lat.count, dtype=int, device=device)
    listing.neighbours = wp.full((lat.count, CAP), -1, dtype=int, device=device)
    wp.launch(kernels.list_neighbours, dim=lat.count, inputs=[geometry, parts, listing], device=device)
    count, nbrs = listing.count.numpy(), listing.neighbours.numpy()
    assert count.max() <= CAP
    out = []
    for p in range(lat.count):
        row = nbrs[p, : count[p]].tolist()
        assert len(row) == len(set(row)), f"particle {p} lists a neighbour twice"
        out.append(set(row))
    return out


def assert_same_sets(got, ref, ambiguous, label):
    bad = []
    for p, (g, r) in enumerate(zip(got, ref, strict=True)):
        diff = {q for q in g ^ r if (p, q) not in ambiguous}
        if diff:
            bad.append((p, sorted(g - r), sorted(r - g)))
    assert not bad, f"{label}: {len(bad)} particles differ, first (p, extra, missing): {bad[:3]}"


CASES = [
    (2, (16, 16), 2.5),
    (2, (16, 24), 3.25),
    (3, (10, 10, 10), 2.5),
    (3, (10, 10, 12), 3.25),
]


@pytest.mark.parametrize("dim, cells, width", CASES, ids=[f"{c[0]}d-{'x'.join(map(str, c[1]))}-r{c[2]}" for c in CASES])
def test_lattice_and_hashgrid_match_all_pairs(device, dim, cells, width):
    h = 0.1
    lat, d = disordered(dim, cells, h, seed=10 + dim + len(cells) + int(10 * width))
    radius = width * h
    ref, ambiguous, crossing = reference_neighbours(lat, d, radius)
    x = np.mod(lat.node_positions() + d, np.asarray(lat.lengths))
    assert np.any(x < 1e-3 * h) and np.any(x > np.asarray(lat.lengths) - 1e-3 * h)  # particles on both faces
    assert crossing > 0  # pairs that only the minimum image finds
    mean = np.mean([len(s) for s in ref])
    ball = (math.pi * width**2) if dim == 2 else (4.0 / 3.0 * math.pi * width**3)
    assert 0.8 * ball < mean < 1.2 * ball  # about one particle per h^d
    for path in ("lattice", "hashgrid"):
        assert_same_sets(list_neighbours(lat, d, radius, path, device), ref, ambiguous, path)


@pytest.mark.parametrize("dim", [2, 3])
def test_lattice_table_without_displacement_margin_misses_pairs(device, dim):
    """The offset table must reach support + 2 max|d|: a table of the support alone loses pairs."""
    h = 0.1
    cells = (16, 16) if dim == 2 else (10, 10, 10)
    lat, d = disordered(dim, cells, h, seed=3)
    ref, ambiguous, _ = reference_neighbours(lat, d, 2.5 * h)
    short = list_neighbours(lat, d, 2.5 * h, "lattice", device, table_radius=2.5)
    missing = sum(len(r - s) for r, s in zip(ref, short, strict=True))
    assert missing > 0
    assert all(s <= r for r, s in zip(ref, short, strict=True))  # it only misses, never invents


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("radius", [1.0, 2.5, 2.7, 3.1, 3.5])
def test_lattice_offsets_are_the_integer_ball(dim, radius):
    off = lattice_offsets(dim, radius)
    assert off.dtype == np.int32 and off.shape[1] == 3
    assert np.all(off[:, dim:] == 0)
    k = int(math.ceil(radius))
    ball = {o for o in itertools.product(range(-k, k + 1), repeat=dim) if 0 < sum(c * c for c in o) < radius**2}
    got = [tuple(o[:dim]) for o in off.tolist()]
    assert len(got) == len(set(got)) and set(got) == ball
    r2 = (off.astype(np.int64) ** 2).sum(axis=1)
    assert np.all(np.diff(r2) >= 0)  # nearest first
    with pytest.raises(ValueError):
        lattice_offsets(dim, 0.0)


@pytest.mark.parametrize("dim", [2, 3])
def test_index_shortcut_away_from_the_faces_gives_the_same_steps(device, dim):
    """Away from the faces the lattice passes take q = p + linear[k] (Lattice.linear, NodeStencil.linear) instead of
    wrapping the three coordinates: three RK2 steps (the node-stencil first stage and the general later one) with the
    shortcut and without it (empty tables: every particle wraps) are the same to the last bit, on a lattice where
    both kinds of particle are many."""
    cells = [16] * dim if dim == 2 else [12] * dim
    scene = wr.load_scene("taylor-green" if dim == 2 else "taylor-green-3d").replace(**{"domain.cells": cells})
    out = []
    for shortcut in (True, False):
        sim = wr.Simulation(scene, device=device, precision="float64")
        sv = sim.solver
        if not shortcut:  # before the first step packs them
            sv.offsets_linear = wp.empty(0, dtype=int, device=device)
            sv.lattice_args().linear = sv.offsets_linear
        margin = sv.offsets_margin
        away = np.all([(c >= margin) & (c < n - margin) for c, n in
                       zip(np.rint(sim.state.lattice.node_positions() / sim.state.lattice.h).T, cells, strict=True)],
                      axis=0)  # fmt: skip
        assert 0.2 < away.mean() < 0.8  # both kinds
        assert (sv.lattice_args().linear.shape[0] > 0) == shortcut
        sim.step(3)
        assert sv.node_stencil().linear.shape[0] == (sv.node_stencil().offsets.shape[0] if shortcut else 0)
        out.append({k: getattr(sim.state, k).numpy().tobytes() for k in ("u", "d", "drho0", "eps_v")})
    assert out[0] == out[1]
