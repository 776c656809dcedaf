"""Explicit Runge-Kutta stage updates for the particle ODEs (paper Eq. 26-28).

    dx/dt = u,   d eps_v / dt = (1 + eps_v) <div u>,   du/dt = (momentum right-hand side)

with v = h^d (1 + eps_v). Every scheme used here has a Butcher tableau whose stage s+1 depends on
stage s only (midpoint RK2, classic RK4, Euler), so a stage is

    y_{s+1} = y_n + a_{s+1} dt k_s,      and at the end  y_{n+1} = y_n + dt sum_s b_s k_s.

A step starts from the remeshed state, where every particle sits on its node with v = h^d, so
y_n = (d = 0, u_n, eps_v = 0) and only u_n needs a copy (written by the first stage).
"""

from dataclasses import dataclass
from functools import cache
from typing import Any

import warp as wp

from .arguments import pass_structs


@dataclass(frozen=True)
class Tableau:
    """A Runge-Kutta scheme with a sub-diagonal-only Butcher matrix."""

    name: str
    a: tuple[float, ...]  # a_{s+1}: coefficient of k_s in stage s+1 (len = stages - 1)
    b: tuple[float, ...]  # weights (len = stages)
    order: int

    @property
    def stages(self) -> int:
        return len(self.b)

    @property
    def needs_accumulator(self) -> bool:
        """Whether more than the last stage carries weight (then sum_s b_s k_s must be stored)."""
        return any(bi != 0.0 for bi in self.b[:-1])


INTEGRATORS = {
    "euler": Tableau("euler", (), (1.0,), 1),
    "rk2": Tableau("rk2", (0.5,), (0.0, 1.0), 2),  # explicit midpoint
    "rk4": Tableau("rk4", (0.5, 0.5, 1.0), (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0), 4),
}


@cache
def rk_increment_func(*, first: bool, last: bool, accumulate: bool):
    """The stage's Runge-Kutta combination of one quantity y with rate k (the fluid's particles, the rigid bodies,
    the swimmer): rk_increment(acc, k, b, dt, dt_a) -> (y_{s+1} - y_n, the accumulator of sum_s b_s k_s after the
    stage), with dt_a = a_{s+1} dt. ``acc`` is read only where the scheme keeps an accumulator (and not by its
    first stage); the returned one is meant to be stored only then."""

    @wp.func
    def rk_increment(acc: Any, k: Any, b: Any, dt: Any, dt_a: Any):
        a = acc
        if wp.static(last):
            if wp.static(accumulate):
                inc = dt * (acc + b * k)
            else:
                inc = dt * k
        else:
            if wp.static(accumulate):
                if wp.static(first):
                    a = b * k
                else:
                    a = acc + b * k
            inc = dt_a * k
        return inc, a

    return rk_increment


@cache
def rk_stage_values_func(dim: int, dtype, *, first: bool, last: bool, accumulate: bool):
    """The stage update of particle p without its writes: stage_values(p, ...) -> (d, u, eps_v, u_n, acc_d, acc_u,
    acc_e), the values rk_stage_update stores (u_n is the copy of u_n the first of several stages keeps; the
    accumulators are the ones stored where the scheme keeps them, and not before its last stage). It reads p's values
    and stage work only, so a thread may form the post-stage values of a particle whose own thread writes them in
    the same launch only if it reads nothing that thread writes first (kernels/boundaries.py)."""
    args = pass_structs(dim, dtype)
    Particles, StageWork, vec = args.Particles, args.StageWork, args.vec
    rk = rk_increment_func(first=first, last=last, accumulate=accumulate)
    reads_acc = accumulate and not (first and not last)  # the first stage of several starts the sums

    @wp.func
    def stage_values(p: int, dt_a: dtype, dt_b: dtype, b: dtype, parts: Particles, work: StageWork):
        kd = parts.u[p]
        ku = work.dudt[p]
        ke = (dtype(1.0) + parts.eps_v[p]) * work.div_u[p]
        un = kd
        if wp.static(not first):
            un = work.u0[p]
        acc_d = vec()
        acc_u = vec()
        acc_e = dtype(0.0)
        if wp.static(reads_acc):
            acc_d = work.acc_d[p]
            acc_u = work.acc_u[p]
            acc_e = work.acc_e[p]
        inc_d, acc_d = rk(acc_d, kd, b, dt_b, dt_a)
        inc_u, acc_u = rk(acc_u, ku, b, dt_b, dt_a)
        inc_e, acc_e = rk(acc_e, ke, b, dt_b, dt_a)
        return inc_d, un + inc_u, inc_e, un, acc_d, acc_u, acc_e

    return stage_values


@cache
def rk_stage_store_func(dim: int, dtype, *, first: bool, last: bool, accumulate: bool):
    """The stage work that stage_values' u_n and accumulators go to (where the scheme keeps them)."""
    args = pass_structs(dim, dtype)
    StageWork, vec = args.StageWork, args.vec

    @wp.func
    def store_work(p: int, un: vec, acc_d: vec, acc_u: vec, acc_e: dtype, work: StageWork):
        if wp.static(first and not last):  # a one-stage scheme keeps no copy
            work.u0[p] = un
        if wp.static(accumulate and not last):
            work.acc_d[p] = acc_d
            work.acc_u[p] = acc_u
            work.acc_e[p] = acc_e

    return store_work


@cache
def rk_stage_func(dim: int, dtype, *, first: bool, last: bool, accumulate: bool):
    """The stage update of particle p: rk_stage_update's body (stage_values and their writes)."""
    args = pass_structs(dim, dtype)
    Particles, StageWork = args.Particles, args.StageWork
    stage_values = rk_stage_values_func(dim, dtype, first=first, last=last, accumulate=accumulate)
    store_work = rk_stage_store_func(dim, dtype, first=first, last=last, accumulate=accumulate)

    @wp.func
    def stage_update(p: int, dt_a: dtype, dt_b: dtype, b: dtype, parts: Particles, work: StageWork):
        d, u, eps_v, un, acc_d, acc_u, acc_e = stage_values(p, dt_a, dt_b, b, parts, work)
        store_work(p, un, acc_d, acc_u, acc_e, work)
        parts.d[p] = d
        parts.u[p] = u
        parts.eps_v[p] = eps_v

    return stage_update


@cache
def rk_stage_kernel(dim: int, dtype, *, first: bool, last: bool, accumulate: bool):
    """One stage update, specialised for its place in the scheme (no runtime branch on the stage)."""
    args = pass_structs(dim, dtype)
    Particles, StageWork = args.Particles, args.StageWork
    stage_update = rk_stage_func(dim, dtype, first=first, last=last, accumulate=accumulate)

    @wp.kernel(module="unique", enable_backward=False)
    def rk_stage_update(dt_a: dtype, dt_b: dtype, b: dtype, parts: Particles, work: StageWork):
        """Advance (d, u, eps_v) of one particle by one stage: dt_a = a_{s+1} dt, dt_b = dt (last stage)."""
        stage_update(wp.tid(), dt_a, dt_b, b, parts, work)

    return rk_stage_update
