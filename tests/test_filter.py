"""The remeshing filter of mass and momentum (kernels/remesh.py, ``effects.filter_every``) and its body-masked form
(``effects.filter_body_band``): its formula against numpy, conservation, what it changes and where, and the drag
it leaves continuous."""

import warnings

import numpy as np
import pytest
import warp as wp
from warp_rsph.kernels.remesh import FILTER_MASK_RAMP

import warp_rsph as wr
from warp_rsph.scene import StabilityWarning

BAND = 2.0  # [h] the band a Peskin or M4' forcing reaches (its support radius)


def body_scene(dim: int, scheme: str = "m4p", **effects) -> wr.Scene:
    if dim == 2:
        data = {"domain": {"dim": 2, "cells": [32, 32]},
                "bodies": [{"kind": "cylinder", "center": [0.5, 0.5], "diameter": 0.3}]}  # fmt: skip
    else:
        data = {"domain": {"dim": 3, "cells": [20, 20, 20]},
                "bodies": [{"kind": "sphere", "center": [0.5, 0.5, 0.5], "diameter": 0.3}]}  # fmt: skip
    data["initial"] = {"kind": "rest"}
    data["numerics"] = {"remesh": scheme}  # m4p: exactly conservative, so the filter's own conservation shows
    data["effects"] = effects
    return wr.scene_from_dict(data)


def remesh_from(sim, state: dict, filtered: bool) -> dict:
    sim.state.set(**state)
    sim.solver.remesh(filtered=filtered)
    return {k: getattr(sim.state, k).numpy().astype(np.float64) for k in ("u", "drho0")}


def random_state(lat, seed: int, volume: bool = False) -> dict:
    rng = np.random.default_rng(seed)
    X = lat.node_positions()
    return {"d": rng.uniform(-0.4 * lat.h, 0.4 * lat.h, X.shape), "u": rng.normal(size=X.shape),
            "drho0": rng.uniform(-0.05, 0.05, lat.count),
            "eps_v": rng.uniform(-0.05, 0.05, lat.count) if volume else np.zeros(lat.count)}  # fmt: skip


def exchange_filter_reference(f: np.ndarray, m: np.ndarray, cells, order: int) -> np.ndarray:
    """f'_j = f_j + m_j sum_o w_o m_(j+o) (f_(j+o) - f_j) on the periodic lattice (node index x fastest), in numpy."""
    w1 = np.array([0.0, 0.25, 0.5, 0.25, 0.0]) if order == 2 else np.array([-1.0, 4.0, 10.0, 4.0, -1.0]) / 16.0
    shape = tuple(reversed(cells))  # (ny, nx) or (nz, ny, nx)
    fg = f.reshape(shape + f.shape[1:])
    mg = m.reshape(shape)
    acc = np.zeros_like(fg)
    for offs in np.ndindex(*([5] * len(cells))):
        w = np.prod([w1[o] for o in offs])
        if w == 0.0:
            continue
        shift = tuple(-(o - 2) for o in offs)  # the value of node j + o at j
        axes = tuple(range(len(cells)))
        fq, mq = np.roll(fg, shift, axis=axes), np.roll(mg, shift, axis=axes)
        acc += w * (mq[..., None] if f.ndim > 1 else mq) * (fq - fg)
    out = fg + (mg[..., None] if f.ndim > 1 else mg) * acc
    return out.reshape(f.shape)


def assert_same_remeshing(got, ref, device, eps=np.finfo(np.float64).eps):
    """Two remeshings' values at the same nodes: bit for bit on the CPU; on CUDA to rounding of the node sums, whose
    atomic additions come in another order in each (a few units in the last place of the largest value)."""
    if device == "cpu":
        np.testing.assert_array_equal(got, ref)
    else:
        np.testing.assert_allclose(got, ref, rtol=0, atol=8 * eps * np.abs(ref).max())


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("order", [2, 4])
@pytest.mark.parametrize("momentum", [True, False], ids=["mass+momentum", "density"])
def test_masked_filter_is_the_exchange_formula_and_conserves(device, dim, order, momentum):
    """From one random particle state: the masked filter equals a numpy evaluation of the exchange formula with the
    mask m = clamp((phi - band h) / (ramp h), 0, 1) over the whole lattice (ramp included), conserves total mass and
    momentum to rounding (the density-only filter: the mass, and it keeps the velocity), leaves the nodes within
    BAND h of the body exactly as unfiltered remeshing does, and changes the rest."""
    fx = {"filter_every": 10, "filter_order": order, "filter_momentum": momentum}
    plain = wr.Simulation(body_scene(dim, **fx), device=device, precision="float64")
    masked = wr.Simulation(body_scene(dim, **fx, filter_body_band=BAND), device=device, precision="float64")
    lat, rho0 = plain.state.lattice, float(plain.solver.rho0)
    state = random_state(lat, 11 + dim + order)
    unf = remesh_from(plain, state, filtered=False)
    got = remesh_from(masked, state, filtered=True)
    phi = masked.solver.bodies.phi.numpy().astype(np.float64)
    m = np.clip((phi - BAND * lat.h) / (FILTER_MASK_RAMP * lat.h), 0.0, 1.0)
    assert np.count_nonzero((m > 0.0) & (m < 1.0)) > 10  # the ramp is sampled
    # with m4p the unfiltered remeshing gives the node sums: drho, and momentum (rho0 + drho) u
    mom = (rho0 + unf["drho0"])[:, None] * unf["u"]
    drho_ref = exchange_filter_reference(unf["drho0"], m, lat.cells[:dim], order)
    u_ref = exchange_filter_reference(mom, m, lat.cells[:dim], order) / (rho0 + drho_ref)[:, None]
    if not momentum:
        u_ref = unf["u"]
    np.testing.assert_allclose(got["drho0"], drho_ref, rtol=0, atol=1e-14)
    np.testing.assert_allclose(got["u"], u_ref, rtol=0, atol=1e-13 * np.abs(u_ref).max())

    def totals(r):
        return r["drho0"].sum(), ((rho0 + r["drho0"])[:, None] * r["u"]).sum(axis=0)

    m0, p0 = totals(unf)
    m1, p1 = totals(got)
    assert abs(m1 - m0) < 1e-12 * np.abs(unf["drho0"]).sum()
    if momentum:
        assert np.abs(p1 - p0).max() < 1e-12 * np.abs(mom).sum()
    spared = phi < BAND * lat.h
    assert spared.sum() > 10
    for k in ("u", "drho0"):
        assert_same_remeshing(got[k][spared], unf[k][spared], device)
    assert np.abs(got["drho0"][~spared] - unf["drho0"][~spared]).max() > 1e-3


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("scheme", ["m4p", "m4p-eq17"])
def test_masked_filter_spares_the_body_and_is_the_plain_filter_away_from_it(device, dim, scheme):
    """With volume strain (Eq. 17: density and velocity are normalised by the filtered volume) too: the nodes within
    BAND h of the body are exactly as unfiltered remeshing leaves them, and where the mask is 1 over the whole
    stencil the result is the plain filter's."""
    fx = {"filter_every": 10}
    plain = wr.Simulation(body_scene(dim, scheme, **fx), device=device, precision="float64")
    masked = wr.Simulation(body_scene(dim, scheme, **fx, filter_body_band=BAND), device=device, precision="float64")
    lat = plain.state.lattice
    state = random_state(lat, 5 + dim, volume=True)
    unf = remesh_from(plain, state, filtered=False)
    plain_f = remesh_from(plain, state, filtered=True)
    got = remesh_from(masked, state, filtered=True)
    phi = masked.solver.bodies.phi.numpy().astype(np.float64)
    spared = phi < BAND * lat.h
    for k in ("u", "drho0"):
        np.testing.assert_allclose(got[k][spared], unf[k][spared], rtol=0, atol=1e-15 * np.abs(unf[k]).max())
    free = phi > (BAND + FILTER_MASK_RAMP + np.sqrt(dim)) * lat.h  # beyond the farthest stencil node, a corner
    assert free.sum() > 0.3 * lat.count
    for k in ("u", "drho0"):
        np.testing.assert_allclose(got[k][free], plain_f[k][free], rtol=0, atol=1e-13 * np.abs(plain_f[k]).max())
    assert np.abs(plain_f["drho0"] - unf["drho0"]).max() > 1e-3  # the filter did something


def impulsive_cylinder_drag(band, filter_every=10, steps=40) -> np.ndarray:
    """Drag over the first steps of a cylinder started impulsively in a channel (h = d / 8, Re 100, Mach 0.05)."""
    scene = wr.load_scene("cylinder").replace(**{
        "domain.cells": [96, 48], "domain.length": [12.0, 6.0], "bodies.0.center": [4.0, 3.0],
        "time.dt": None, "boundaries.ramp_time": 0.0, "boundaries.perturbation": 0.0, "initial.kind": "uniform",
        "initial.velocity": [1.0, 0.0], "effects.filter_every": filter_every, "effects.filter_body_band": band,
        "output.diagnostics_every": 1,
    })  # fmt: skip
    sim = wr.Simulation(scene, device="cpu", precision="float64")
    drag = []
    for _ in range(steps):
        sim.step(1)
        drag.append(sim.solver.bodies.forces()[0][0])
    return np.asarray(drag)


def kinks(force: np.ndarray, every: int = 10) -> tuple[float, float]:
    """|F_i - (F_(i-1) + F_(i+1)) / 2| in the steps just after a filter (the every-th step's remeshing is filtered;
    force[i] is that of step i + 1), largest, and the largest in the steps two or more away, past the start."""
    kink = np.abs(force[1:-1] - 0.5 * (force[:-2] + force[2:]))
    i = np.arange(1, len(force) - 1)
    after = i % every == 0
    away = (np.abs((i + every // 2) % every - every // 2) >= 2) & (i > 5)
    return kink[after].max(), kink[away].max()


def test_masked_filter_leaves_the_drag_continuous():
    """The plain filter smooths the velocity across the body's surface, which the forcing then restores in one
    step: the drag jumps at every filtered step (the Re = 1000 runs: C_D 2.0 twenty steps after a filter against a
    median of 1.0). Masked by the level set the drag's second difference at a filtered step is like that at any
    other step (measured: 53 and 0.65 times the largest elsewhere)."""
    wp.config.quiet = True

    at_filter, elsewhere = kinks(impulsive_cylinder_drag(None))
    assert at_filter > 10.0 * elsewhere, (at_filter, elsewhere)
    at_filter, elsewhere = kinks(impulsive_cylinder_drag(BAND))
    assert at_filter < 2.0 * elsewhere, (at_filter, elsewhere)


def test_filter_band_needs_a_filter_and_a_body():
    with pytest.raises(wr.SceneError, match="filter_body_band"):
        wr.load_scene("cylinder").replace(**{"effects.filter_body_band": 2.0})
    with pytest.raises(wr.SceneError, match="filter_body_band"):
        wr.load_scene("taylor-green").replace(**{"effects.filter_every": 10, "effects.filter_body_band": 2.0})
    with pytest.raises(wr.SceneError):
        wr.load_scene("cylinder").replace(**{"effects.filter_every": 10, "effects.filter_body_band": -1.0})


def test_unmasked_filter_reads_no_level_set(generated_code):
    """Without filter_body_band the filtered finalisation's code never touches phi or the mask (no branch, no
    load), and the launches are the same as with the mask."""
    counts = {}
    for name, extra in (("plain", {}), ("masked", {"filter_body_band": BAND})):
        sim = wr.Simulation(body_scene(2, filter_every=1, **extra), device="cpu", precision="float64")
        sim.step(1)
        counts[name] = dict(sim.solver.launch_counts)
        _, body = generated_code(sim.solver.remesh_k.remesh_finalize_filtered)
        uses = [ln for ln in body if (".phi" in ln or ".lo" in ln) and "_wp_args" not in ln]
        assert (len(uses) > 0) == (name == "masked"), uses
    assert counts["plain"] == counts["masked"] and counts["plain"]["remesh_finalize_filtered"] == 1


def test_masked_filter_leaves_a_deforming_swimmer_force_continuous():
    """The swimmer scenes filter every 100 steps (the paper's); on the coarse 2D swimmer (h = 1/64) filtered every
    10 steps the thrust jumps after every plain filter (7.7 times the step-to-step kink elsewhere, measured), and
    with the mask, on a body that deforms and moves, it does not (0.5 times)."""
    wp.config.quiet = True

    def thrust(band):
        scene = wr.load_scene("swimmer-2d").replace(**{
            "domain.cells": [128, 64], "domain.length": [2.0, 1.0], "bodies.0.center": [1.0, 0.5],
            "effects.filter_every": 10, "effects.filter_body_band": band,
        })  # fmt: skip
        sim = wr.Simulation(scene, device="cpu", precision="float64")
        force = []
        for _ in range(50):
            sim.step(1)
            force.append(sim.solver.bodies.forces()[0][0])
        return np.asarray(force)

    at_filter, elsewhere = kinks(thrust(None))
    assert at_filter > 4.0 * elsewhere, (at_filter, elsewhere)
    at_filter, elsewhere = kinks(thrust(BAND))
    assert at_filter < 2.0 * elsewhere, (at_filter, elsewhere)


def test_masked_filter_in_float32_follows_float64(device):
    """float32 (the GPU runs' precision): the masked filter from the same state is within float32 rounding of the
    float64 one, and the spared band is still left exactly as unfiltered remeshing leaves it."""
    fx = {"filter_every": 10, "filter_order": 4, "filter_body_band": BAND}
    out = {}
    for precision in ("float32", "float64"):
        sim = wr.Simulation(body_scene(2, **fx), device=device, precision=precision)
        state = random_state(sim.state.lattice, 3)
        out[precision] = (remesh_from(sim, state, filtered=False), remesh_from(sim, state, filtered=True))
        if precision == "float32":  # the mask as this precision evaluates it
            spared = sim.solver.bodies.phi.numpy() < np.float32(BAND * sim.state.lattice.h)
    unf32, got32 = out["float32"]
    _, got64 = out["float64"]
    for k in ("u", "drho0"):
        assert_same_remeshing(got32[k][spared], unf32[k][spared], device, eps=np.finfo(np.float32).eps)
    assert np.abs(got32["u"] - got64["u"]).max() < 1e-5 * np.abs(got64["u"]).max()
    assert np.abs(got32["drho0"] - got64["drho0"]).max() < 1e-6


@pytest.mark.parametrize("order", [2, 4])
def test_filter_damps_the_taylor_green_vortex_by_its_transfer_function(order):
    """The filter's transfer for the vortex's mode k = 2 pi is (1 - sin^(order)(k h / 2))^2 per application (the
    tensor product of the 1D filters), so after n applications the velocity's relative L1 error against the exact
    vortex is 1 - G^n, on top of the unfiltered run's error: 46% (order 2) and 2.3% (order 4) at 16^2 after 8."""
    every, steps = 5, 40
    errors = {}
    for filtered in (False, True):
        effects = {"effects.filter_every": every, "effects.filter_order": order} if filtered else {}
        scene = wr.load_scene("taylor-green").replace(**{"domain.cells": [16, 16], "output.fields_every": None},
                                                      **effects)  # fmt: skip
        with warnings.catch_warnings():  # plain M4' at 16^2: a short run, far from the blow-up it warns of
            warnings.simplefilter("ignore", StabilityWarning)
            sim = wr.Simulation(scene, device="cpu")
        sim.step(steps)
        errors[filtered] = wr.taylor_green_error(sim)
    gain = (1.0 - np.sin(np.pi / 16) ** order) ** 2
    predicted = 1.0 - gain ** (steps // every)
    assert abs(errors[True] - predicted) <= 2.0 * errors[False] + 0.01 * predicted, (errors, predicted)


def eq17_scene(dim: int, scheme: str, band: float | None) -> wr.Scene:
    scene = body_scene(dim, scheme)
    return scene if band is None else scene.replace(**{"numerics.remesh_eq17_body_band": band})


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("scheme", ["m4p-eq17", "lambda42-eq17"])
def test_masked_eq17_is_the_plain_finalisation_near_bodies_and_eq17_away(device, dim, scheme):
    """numerics.remesh_eq17_body_band: from one random state with volume strain, every node's density and velocity
    are the blend of the two finalisations' formulas with m = clamp((phi - band h) / (ramp h), 0, 1) (the node's
    volume strain recovered from the two unmasked remeshings); the nodes within the band are the plain scheme's and
    those beyond the ramp Eq. 17's, and the remeshing's mass change is the plain one's share of the band."""
    plain_scheme = scheme.removesuffix("-eq17")
    plain = wr.Simulation(body_scene(dim, plain_scheme), device=device, precision="float64")
    eq17 = wr.Simulation(eq17_scene(dim, scheme, None), device=device, precision="float64")
    masked = wr.Simulation(eq17_scene(dim, scheme, BAND), device=device, precision="float64")
    lat, rho0 = plain.state.lattice, float(plain.solver.rho0)
    state = random_state(lat, 23 + dim, volume=True)
    p, e, got = (remesh_from(s, state, filtered=False) for s in (plain, eq17, masked))
    phi = masked.solver.bodies.phi.numpy().astype(np.float64)
    m = np.clip((phi - BAND * lat.h) / (FILTER_MASK_RAMP * lat.h), 0.0, 1.0)
    assert np.count_nonzero((m > 0.0) & (m < 1.0)) > 10 and np.count_nonzero(m == 0.0) > 10
    # plain: rho - rho0 = S + rho0 V; Eq. 17: (rho - rho0) = S / (1 + V), with S, V the node sums of Eq. 17's scatter
    dvol = (p["drho0"] - e["drho0"]) / (e["drho0"] + rho0)
    assert np.abs(dvol).max() > 1e-3  # the volume strain is there to be normalised
    sums = e["drho0"] * (1.0 + dvol)
    drho_ref = (sums + (1.0 - m) * rho0 * dvol) / (1.0 + m * dvol)
    mom = (rho0 + p["drho0"])[:, None] * p["u"]
    u_ref = mom / ((rho0 + drho_ref) * (1.0 + m * dvol))[:, None]
    np.testing.assert_allclose(got["drho0"], drho_ref, rtol=0, atol=1e-13)
    np.testing.assert_allclose(got["u"], u_ref, rtol=0, atol=1e-12 * np.abs(u_ref).max())
    for ref, nodes in ((p, m == 0.0), (e, m == 1.0)):
        for k in ("u", "drho0"):
            np.testing.assert_allclose(got[k][nodes], ref[k][nodes], rtol=0, atol=1e-12 * np.abs(ref[k]).max())
    mass = {name: (r["drho0"] - state["drho0"]).sum() for name, r in (("plain", p), ("eq17", e), ("masked", got))}
    assert abs(mass["plain"]) < 1e-12 * np.abs(state["drho0"]).sum()
    assert abs(mass["masked"] - mass["eq17"]) > 1e-6 * abs(mass["eq17"])


def test_eq17_body_band_needs_eq17_a_body_and_no_filter(generated_code):
    """The option's refusals; without it the finalisation reads no level set (no load, no branch)."""
    with pytest.raises(wr.SceneError, match="remesh_eq17_body_band"):
        body_scene(2, "m4p").replace(**{"numerics.remesh_eq17_body_band": 1.0})
    with pytest.raises(wr.SceneError, match="remesh_eq17_body_band"):
        wr.load_scene("taylor-green").replace(**{"numerics.remesh_eq17_body_band": 1.0})
    with pytest.raises(wr.SceneError, match="remesh_eq17_body_band"):
        eq17_scene(2, "m4p-eq17", 1.0).replace(**{"effects.filter_every": 10})
    for band in (None, BAND):
        sim = wr.Simulation(eq17_scene(2, "m4p-eq17", band), device="cpu", precision="float64")
        _, body = generated_code(sim.solver.remesh_k.remesh_finalize)
        uses = [ln for ln in body if (".phi" in ln or ".lo" in ln) and "_wp_args" not in ln]
        assert (len(uses) > 0) == (band is not None), uses
