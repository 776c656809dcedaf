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

import warp as wp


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
def rk_stage_kernel(dim: int, dtype, *, first: bool, last: bool, accumulate: bool):
    """One stage update, specialised for its place in the scheme (no runtime branch on the stage)."""
    vec = wp.types.vector(dim, dtype)

    @wp.kernel(module="unique", enable_backward=False)
    def rk_stage_update(
        dt_a: dtype,
        dt_b: dtype,
        b: dtype,
        div_u: wp.array(dtype=dtype),
        dudt: wp.array(dtype=vec),
        u0: wp.array(dtype=vec),
        d: wp.array(dtype=vec),
        u: wp.array(dtype=vec),
        eps_v: wp.array(dtype=dtype),
        acc_d: wp.array(dtype=vec),
        acc_u: wp.array(dtype=vec),
        acc_e: wp.array(dtype=dtype),
    ):
        """Advance (d, u, eps_v) of one particle by one stage: dt_a = a_{s+1} dt, dt_b = dt (last stage)."""
        p = wp.tid()
        kd = u[p]
        ku = dudt[p]
        ke = (dtype(1.0) + eps_v[p]) * div_u[p]
        un = kd
        if wp.static(first):
            if wp.static(not last):  # a one-stage scheme keeps no copy
                u0[p] = un
        else:
            un = u0[p]
        if wp.static(last):
            if wp.static(accumulate):
                d[p] = dt_b * (acc_d[p] + b * kd)
                u[p] = un + dt_b * (acc_u[p] + b * ku)
                eps_v[p] = dt_b * (acc_e[p] + b * ke)
            else:
                d[p] = dt_b * kd
                u[p] = un + dt_b * ku
                eps_v[p] = dt_b * ke
        else:
            if wp.static(accumulate):
                if wp.static(first):
                    acc_d[p] = b * kd
                    acc_u[p] = b * ku
                    acc_e[p] = b * ke
                else:
                    acc_d[p] = acc_d[p] + b * kd
                    acc_u[p] = acc_u[p] + b * ku
                    acc_e[p] = acc_e[p] + b * ke
            d[p] = dt_a * kd
            u[p] = un + dt_a * ku
            eps_v[p] = dt_a * ke

    return rk_stage_update
