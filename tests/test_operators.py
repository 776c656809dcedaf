"""SPH operators (kernels/sph.py through ``Solver.apply_operators``): exactness and convergence.

* corrected gradient and divergence are exact for linear fields on any particle set (lattice and
  disordered, any volumes), the PSE Laplacian of a linear field vanishes and that of a quadratic one
  is exact on the lattice;
* all three, and grad div (divergence, then gradient), converge at second order for smooth periodic
  fields in 2D and 3D;
* the lattice and HashGrid neighbour paths agree to rounding on the same disordered particles.

A periodic box cannot hold a linear field, so exactness is checked on the particles whose whole
neighbour reach lies inside the box, with the field evaluated at the unwrapped positions X + d.
"""

import math

import numpy as np
import pytest

import warp_rsph as wr

TAU = 2.0 * math.pi
JITTER = 0.3  # largest displacement |d| of the disordered sets, in h


def make_sim(device, dim, n, *, neighbours="lattice", max_displacement=0.1, precision="float64"):
    scene = wr.load_scene("taylor-green" if dim == 2 else "taylor-green-3d").replace(
        **{"domain.cells": [n] * dim, "numerics.neighbours": neighbours, "numerics.max_displacement": max_displacement}
    )
    return wr.Simulation(scene, device=device, precision=precision)


def disorder(sim, seed, np_dtype=np.float64):
    """Random displacements (uniform in the ball |d| < 0.3 h) and volume strains (+-5 %), rounded to
    ``np_dtype``; returns the unwrapped positions x = X + d."""
    lat = sim.state.lattice
    rng = np.random.default_rng(seed)
    e = rng.normal(size=(lat.count, lat.dim))
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    d = (JITTER * lat.h * rng.uniform(0.0, 1.0, (lat.count, 1)) ** (1.0 / lat.dim) * e).astype(np_dtype)
    eps_v = rng.uniform(-0.05, 0.05, lat.count).astype(np_dtype)
    sim.state.set(d=d, eps_v=eps_v)
    return lat.node_positions() + d.astype(np.float64)


def interior(sim, reach):
    """Particles whose home node is more than ``reach`` nodes from every face (no neighbour across the seam)."""
    lat = sim.state.lattice
    c = np.rint(lat.node_positions() / lat.h).astype(int)
    return np.all((c >= reach) & (c <= np.asarray(lat.cells) - 1 - reach), axis=1)


def reach_nodes(max_displacement):
    """Largest lattice offset per axis that the operators visit: support 2.5 h plus 2 max|d|."""
    return int(math.floor(2.5 + 2.0 * max_displacement))


class Trig:
    """A sum of terms amp * prod_a sin(2 pi m_a x_a + phase_a) on the unit box, with exact derivatives."""

    def __init__(self, *terms):
        self.terms = list(terms)

    def __call__(self, x):
        out = np.zeros(len(x))
        for amp, m, ph in self.terms:
            out += amp * np.prod([np.sin(TAU * m[a] * x[:, a] + ph[a]) for a in range(len(m))], axis=0)
        return out

    def d(self, a):
        out = []
        for amp, m, ph in self.terms:
            if m[a] != 0:
                ph = list(ph)
                ph[a] += 0.5 * math.pi
                out.append((amp * TAU * m[a], m, tuple(ph)))
        return Trig(*out)

    def __add__(self, other):
        return Trig(*(self.terms + other.terms))


def smooth_fields(dim):
    """A scalar f and a vector u, periodic on the unit box, with non-zero divergence."""
    if dim == 2:
        f = Trig((1.0, (1, 1), (0.0, 0.5)), (0.4, (2, 1), (1.0, 0.0)))
        u = [Trig((1.0, (1, 2), (0.3, 0.0))), Trig((0.8, (1, 1), (0.0, 1.2)), (0.3, (0, 2), (0.0, 0.7)))]
    else:
        f = Trig((1.0, (1, 1, 1), (0.0, 0.5, 0.2)), (0.4, (1, 0, 1), (1.0, 0.0, 0.3)))
        u = [Trig((1.0, (1, 1, 1), (0.3, 0.0, 0.4))), Trig((0.8, (1, 1, 1), (0.0, 1.2, 0.0))),
             Trig((0.5, (1, 1, 1), (0.6, 0.3, 0.9)))]  # fmt: skip
    return f, u


def rel_max(got, exact):
    return float(np.abs(got - exact).max() / np.abs(exact).max())


def observed_order(ns, errors):
    return float(np.polyfit(np.log(ns), -np.log(errors), 1)[0])


# --- exactness --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("neighbours", ["lattice", "hashgrid"])
@pytest.mark.parametrize("dim, n", [(2, 24), (3, 14)])
@pytest.mark.parametrize("ordered", [True, False], ids=["lattice-particles", "disordered"])
def test_linear_fields_are_exact(device, dim, n, neighbours, ordered):
    maxd = JITTER
    sim = make_sim(device, dim, n, neighbours=neighbours, max_displacement=maxd)
    x = sim.state.lattice.node_positions() if ordered else disorder(sim, seed=dim + 7 * len(neighbours))
    h = sim.state.lattice.h
    rng = np.random.default_rng(dim)
    a, A, b = rng.normal(size=dim), rng.normal(size=(dim, dim)), rng.normal(size=dim)
    grad, div, lap = sim.solver.apply_operators(x @ a + 0.7, x @ A.T + b)
    inner = interior(sim, reach_nodes(maxd))
    assert inner.sum() >= (n - 2 * reach_nodes(maxd)) ** dim > 0
    np.testing.assert_allclose(grad[inner], np.broadcast_to(a, grad[inner].shape), rtol=0, atol=1e-10 * np.abs(a).max())
    np.testing.assert_allclose(div[inner], np.trace(A), rtol=0, atol=1e-10 * np.abs(A).max())
    lap_scale = np.abs(A).max() / h  # field differences ~ |A| h over eps^2 = h^2
    if ordered:
        np.testing.assert_allclose(lap[inner], 0.0, rtol=0, atol=1e-10 * lap_scale)
    else:  # PSE is not first-moment corrected: on disordered particles it sees the gradient (the test can fail)
        assert np.abs(lap[inner]).max() > 1e-3 * lap_scale


@pytest.mark.parametrize("neighbours", ["lattice", "hashgrid"])
@pytest.mark.parametrize("dim, n", [(2, 24), (3, 14)])
def test_laplacian_of_quadratic_is_exact_on_the_lattice(device, dim, n, neighbours):
    sim = make_sim(device, dim, n, neighbours=neighbours)
    x = sim.state.lattice.node_positions()
    rng = np.random.default_rng(10 + dim)
    Q = rng.normal(size=(dim, dim, dim))  # u_c = x^T Q_c x + B_c . x
    B = rng.normal(size=(dim, dim))
    u = np.einsum("pa,cab,pb->pc", x, Q, x) + x @ B.T
    f = np.einsum("pa,ab,pb->p", x, Q[0], x)
    grad, _, lap = sim.solver.apply_operators(f, u)
    inner = interior(sim, reach_nodes(0.1))
    expected = 2.0 * np.trace(Q, axis1=1, axis2=2)
    np.testing.assert_allclose(lap[inner], np.broadcast_to(expected, lap[inner].shape), rtol=0,
                               atol=1e-10 * np.abs(expected).max())  # fmt: skip
    # the corrected gradient is second order, hence exact for quadratics on the symmetric lattice too
    np.testing.assert_allclose(grad[inner], x[inner] @ (Q[0] + Q[0].T), rtol=0, atol=1e-10 * np.abs(Q[0]).max())


# --- convergence ------------------------------------------------------------------------------------------------
RESOLUTIONS = {2: (16, 32, 64), 3: (16, 24, 32)}


@pytest.mark.parametrize("dim", [2, 3])
def test_operators_converge_second_order(device, dim):
    """Relative max-norm errors of grad f, div u, lap u and grad div u for smooth periodic fields on the lattice."""
    f, u = smooth_fields(dim)
    div_u = u[0].d(0)
    for a in range(1, dim):
        div_u = div_u + u[a].d(a)
    ns = RESOLUTIONS[dim]
    errors = []
    for n in ns:
        sim = make_sim(device, dim, n)
        x = sim.state.lattice.node_positions()
        grad, div, lap = sim.solver.apply_operators(f(x), np.stack([c(x) for c in u], axis=1))
        grad_div, _, _ = sim.solver.apply_operators(div, np.zeros((len(x), dim)))
        errors.append([
            rel_max(grad, np.stack([f.d(a)(x) for a in range(dim)], axis=1)),
            rel_max(div, div_u(x)),
            rel_max(lap, np.stack([sum(c.d(a).d(a)(x) for a in range(dim)) for c in u], axis=1)),
            rel_max(grad_div, np.stack([div_u.d(a)(x) for a in range(dim)], axis=1)),
        ])  # fmt: skip
    errors = np.asarray(errors)
    orders = {name: observed_order(ns, errors[:, i]) for i, name in enumerate(("grad", "div", "lap", "grad_div"))}
    for name, order in orders.items():
        assert order >= 1.8, f"{dim}D {name}: observed order {order:.2f}, errors {errors[:, list(orders).index(name)]}"
    assert np.all(errors[-1] < 0.05)


# --- the two neighbour paths --------------------------------------------------------------------------------------
@pytest.mark.parametrize("dim, n", [(2, 20), (3, 12)])
def test_lattice_and_hashgrid_operators_agree(device, dim, n):
    maxd = JITTER
    f, u = smooth_fields(dim)
    out = {}
    for neighbours in ("lattice", "hashgrid"):
        sim = make_sim(device, dim, n, neighbours=neighbours, max_displacement=maxd)
        x = np.mod(disorder(sim, seed=42), 1.0)
        out[neighbours] = sim.solver.apply_operators(f(x), np.stack([c(x) for c in u], axis=1))
    for a, b, name in zip(out["lattice"], out["hashgrid"], ("grad", "div", "lap"), strict=True):
        assert np.abs(a).max() > 1.0
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.abs(a).max(), err_msg=name)


def test_float32_operators_track_float64(device):
    """float32 (the GPU default) on disordered particles: within 2e-6 (~30 ulp) of float64, relative to the scale."""
    dim, n = 2, 32
    f, u = smooth_fields(dim)
    out = {}
    for precision in ("float64", "float32"):
        sim = make_sim(device, dim, n, max_displacement=JITTER, precision=precision)
        x = np.mod(disorder(sim, seed=5, np_dtype=np.float32), 1.0)
        out[precision] = sim.solver.apply_operators(f(x), np.stack([c(x) for c in u], axis=1))
    for a, b, name in zip(out["float64"], out["float32"], ("grad", "div", "lap"), strict=True):
        err = np.abs(a - b).max() / np.abs(a).max()
        assert err < 2e-6, f"{name}: float32 deviates by {err:.2e} relative"


@pytest.mark.parametrize("dim, cells", [(2, (32, 64)), (3, (16, 24))])
def test_momentum_rhs_against_analytic_fields(dim, cells):
    """eval_momentum_rhs on a compressible shear-free field u = (a sin kx, 0, ..) with a density perturbation
    drho0 = b sin(2 pi y): the viscous term is (mu / rho) (lap u + grad div u / 3) = -(4/3) (mu / rho) k^2 u_x (the
    grad-div part, which divergence-free tests cannot see, is a third of it), the pressure term -c0^2 grad rho / rho.
    Both converge at second order; the finer lattice is within 0.3% (2D) or 2% (3D) of the exact fields."""
    errors = []
    for n in cells:
        scene = wr.load_scene("taylor-green" if dim == 2 else "taylor-green-3d").replace(**{"domain.cells": [n] * dim})
        sim = wr.Simulation(scene, device="cpu", precision="float64")
        sv, lat = sim.solver, sim.state.lattice
        x = lat.node_positions()
        k = 2.0 * math.pi / lat.lengths[0]
        ky = 2.0 * math.pi / lat.lengths[1]
        a, b = 0.01, 1e-4
        u = np.zeros((lat.count, dim))
        u[:, 0] = a * np.sin(k * x[:, 0])
        drho = b * np.sin(ky * x[:, 1])
        sim.state.set(u=u, drho0=drho)
        sv.build_neighbours()
        sv.eval_divergence()
        sv.eval_momentum_rhs()
        got = sv.dudt.numpy().astype(np.float64)
        mu, rho0, c2 = float(sv.mu), float(sv.rho0), float(sv.c0_sq)
        rho = rho0 + drho
        exact = np.zeros_like(got)
        exact[:, 0] = -(4.0 / 3.0) * mu * k * k * a * np.sin(k * x[:, 0]) / rho
        exact[:, 1] = -c2 * b * ky * np.cos(ky * x[:, 1]) / rho
        errors.append(np.abs(got - exact).max(axis=0)[:2] / np.abs(exact).max(axis=0)[:2])
        factor = np.median(got[:, 0] * rho / (-mu * k * k * a * np.sin(k * x[:, 0]) + 1e-300))
    coarse, fine = errors
    order = np.log(coarse / fine) / np.log(cells[1] / cells[0])
    assert np.all(order >= 1.8), (order, errors)
    assert np.all(fine < (3e-3 if dim == 2 else 2e-2)), fine
    assert abs(factor - 4.0 / 3.0) < (0.005 if dim == 2 else 0.02) * 4.0 / 3.0, factor
