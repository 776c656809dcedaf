"""Blow-up guard: a device-side check of a running simulation, and the last good state it keeps.

``Simulation.run`` calls :meth:`Guard.check` at every multiple of ``output.guard_every`` steps and at every other
stop of its loop (each diagnostics record and output), so no output is written from a state that has not passed.
A check is one launch of the totals reduction and one read of its eight float64: there is no host synchronisation
between checks. It fails on

* a non-finite particle value (displacement, velocity, density or volume), or
* runaway energy: kinetic + acoustic energy above ``output.guard_energy`` times the reference energy

      E_ref = max(E(0), 1/2 rho0 U^2 V) + max(W, 0),

  with U the scene's largest prescribed speed (``Scene.max_speed``), V the volume of all particles and W the work
  of the constant body force so far, the integral of g . P dt over the momentum P seen by the checks (trapezoidal).
  A physical run stays near or below E_ref (viscosity, remeshing and the sponge remove energy; the inflow holds
  the flow near U); a numerical instability grows through any multiple of it;
* exponential growth of max |u| below that bound: by at least ``output.guard_growth`` per step over
  ``GROWTH_CHECKS`` checks in a row, up to at least half the reference speed U_ref = max(U, sqrt(2 E_ref / (rho0
  V))). A flow that starts from rest or is switched on grows like a power of time, whose growth per step falls
  below 1.25 within a few steps; an instability keeps its rate until it overflows. ``Simulation.run`` checks at
  least ``MIN_CHECKS`` times per run so that a short run has the checks to see it.

After each check that passes the guard copies the arrays a checkpoint holds (``Simulation.carried_arrays``: the
particle state and the solver's carried arrays) into device buffers: the last good state. On failure it finds where
(the first non-finite particle in lattice order, or the fastest one), puts the last good state back into the simulation
(state, step, time and the diagnostics recorded up to it) and raises :class:`BlowUpError`, which names the step,
time, quantity and location. ``warp-rsph run`` then writes that state as a checkpoint and exits with status 3.
"""

import math

import numpy as np
import warp as wp

from .state import host_copy


class BlowUpError(RuntimeError):
    """A run that blew up: where and when, and the last good state (restored into the simulation).

    Attributes: ``step``, ``time`` (of the failed check), ``quantity`` ("non-finite" or "energy"), ``detail`` (what
    was found), ``particle`` (lattice index), ``position`` (its position, or its lattice node if that is not
    finite), ``last_good_step`` and ``last_good_time`` (None when the guard was off), and ``checkpoint`` (the path
    of the last good checkpoint, once a writer has set it).
    """

    def __init__(self, *, step: int, time: float, quantity: str, detail: str, particle: int, position,
                 last_good_step: int | None, last_good_time: float | None, guard_on: bool = False):  # fmt: skip
        self.step, self.time, self.quantity, self.detail = step, time, quantity, detail
        self.particle, self.position = particle, tuple(float(c) for c in position)
        self.last_good_step, self.last_good_time = last_good_step, last_good_time
        self.guard_on = guard_on
        self.checkpoint = None
        super().__init__(self._message())

    def _message(self) -> str:
        pos = ", ".join(f"{c:.6g}" for c in self.position)
        msg = (f"blow-up at step {self.step} (t = {self.time:.6g}): {self.detail}; first in lattice order: particle "
               f"{self.particle} near x = ({pos})")  # fmt: skip
        if self.last_good_step is None and self.guard_on:
            return msg + "; the state the run started from already fails the check (no good state to go back to)"
        if self.last_good_step is None:
            return msg + "; no last good state was kept (output.guard_every is off)"
        return msg + f"; last good state: step {self.last_good_step} (t = {self.last_good_time:.6g})"

    def __str__(self) -> str:
        if self.checkpoint is None:
            return self._message()
        return f"{self._message()}, checkpoint {self.checkpoint}"


def nonfinite_entries(a) -> np.ndarray:
    """Indices of the entries of a Warp array holding a non-finite float (a struct array: in any float field)."""
    v = host_copy(a)
    if v.dtype.names:  # a struct array (a body state): its float fields side by side
        fields = [np.asarray(v[f], dtype=np.float64).reshape(len(v), -1) for f in v.dtype.names
                  if np.issubdtype(v[f].dtype, np.floating)]  # fmt: skip
        if not fields:
            return np.zeros(0, dtype=np.int64)
        v = np.concatenate(fields, axis=1)
    if not np.issubdtype(v.dtype, np.floating):
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero(~np.isfinite(v.reshape(v.shape[0], -1)).all(axis=1) if v.ndim else ~np.isfinite(v))


def nonfinite_body_arrays(sim) -> list[str]:
    """Names of the moving bodies' carried arrays holding a non-finite value."""
    bodies = sim.solver.bodies
    motion = bodies.motion if bodies is not None else None
    if motion is None:
        return []
    return [name for name, a in motion.carried_arrays().items() if len(nonfinite_entries(a))]


def _box(points: np.ndarray) -> str:
    lo, hi = points.min(axis=0), points.max(axis=0)
    return " x ".join(f"[{a:.4g}, {b:.4g}]" for a, b in zip(lo, hi, strict=True))


def locate_blow_up(sim, last_good: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[str, int, np.ndarray, str]:
    """Host search, once a check failed: (what is non-finite or "", particle index, position, details).

    The particle is the first (in lattice order) with a non-finite value, or else the fastest one; its position is
    x = X + d, or its lattice node X when d is not finite. The first in lattice order need not be where the growth
    began, so the details also give the box of lattice nodes that the non-finite particles span and, with
    ``last_good`` = (d, u) of the last good state, where the fastest particle of that state was: usually the seat
    of the growth.
    """
    s = sim.state
    d = host_copy(s.d).astype(np.float64)
    u = host_copy(s.u).astype(np.float64)
    fields = {"displacement": ~np.isfinite(d).all(axis=1), "velocity": ~np.isfinite(u).all(axis=1),
              "density": ~np.isfinite(host_copy(s.drho0)), "volume": ~np.isfinite(host_copy(s.eps_v))}  # fmt: skip
    bad = np.zeros(s.count, dtype=bool)
    for mask in fields.values():
        bad |= mask
    node = s.lattice.node_positions()
    if bad.any():
        p = int(np.argmax(bad))
        what = " and ".join(name for name, mask in fields.items() if mask[p])
        pos = node[p] + d[p] if np.isfinite(d[p]).all() else node[p]
        where = f"{int(bad.sum())} of {s.count} particles"
        if not bad.all():
            where += f", their nodes within {_box(node[bad])}"
        else:
            where += (": every particle, so the spread does not say where it started (a quantity that every particle "
                      "reads went non-finite first, such as a body's force through the moving frame, or "
                      "output.guard_every is longer than the spread); rerun from the last good state with a smaller "
                      "output.guard_every")  # fmt: skip
        if last_good is not None:
            d_good, u_good = (np.asarray(a, dtype=np.float64) for a in last_good)
            speed = np.linalg.norm(u_good, axis=1)
            q = int(np.argmax(np.where(np.isfinite(speed), speed, -1.0)))
            x_good = node[q] + d_good[q] if np.isfinite(d_good[q]).all() else node[q]
            where += (f"; the last good state's fastest particle, |u| = {speed[q]:.4g}, was {q} at x = "
                      f"({', '.join(f'{c:.4g}' for c in x_good)})")  # fmt: skip
        bodies = nonfinite_body_arrays(sim)
        if bodies:
            where += f"; non-finite body state: {', '.join(bodies)}"
        return what, p, pos, where
    speed = np.linalg.norm(u, axis=1)
    p = int(np.argmax(speed))
    return "", p, node[p] + d[p], f"fastest particle |u| = {speed[p]:.4g}"


GROWTH_CHECKS = 4  # intervals between checks in a row over which max |u| must grow for the growth check
MIN_CHECKS = 16  # Simulation.run checks at least this often per run (a short run's guard interval shrinks)


class Guard:
    """The blow-up check of one :class:`warp_rsph.Simulation` and its last good state (see the module doc)."""

    def __init__(self, sim):
        self.sim = sim
        o = sim.scene.output
        self.every = o.guard_every
        self.energy_factor = o.guard_energy
        self.growth_factor = o.guard_growth
        self._speeds: list[tuple[int, float]] = []  # (step, max |u|) of the checks of this run
        fl = sim.scene.fluid
        part = getattr(sim, "partition", None)  # several ranks: the energies are totals over the whole lattice
        lat = sim.state.lattice if part is None else part.global_lattice
        volume = lat.count * lat.h**lat.dim
        self.flow_energy = 0.5 * fl.density * sim.scene.max_speed**2 * volume  # 1/2 rho0 U^2 V
        self.flow_mass = fl.density * volume
        g = sim.scene.effects.body_force
        self.body_force = None if g is None else np.asarray(g, dtype=np.float64)
        self.work = None  # work of the body force so far; None until the first check
        self._last = None  # (time, g . P) of the previous check
        self._copies = None  # {name: (live array, device copy)}
        self.good_step = None
        self.good_time = None
        self._good_work = None

    # --- the reference --------------------------------------------------------------------------------------
    def initial_energy(self) -> float:
        h = self.sim.history
        if h.get("kinetic_energy"):
            return float(h["kinetic_energy"][0]) + float(h["acoustic_energy"][0])
        tot = self.sim.totals()
        return tot["kinetic_energy"] + tot["acoustic_energy"]

    def reference_energy(self) -> float:
        """E_ref = max(E(0), 1/2 rho0 U^2 V) + max(W, 0) (module doc)."""
        return max(self.initial_energy(), self.flow_energy) + max(self.work or 0.0, 0.0)

    def _power(self, momentum) -> float:
        mom = np.zeros(len(self.body_force))
        mom[: len(momentum)] = np.asarray(momentum, dtype=np.float64)[: len(self.body_force)]
        return float(self.body_force @ mom)

    def _update_work(self, t: float, momentum) -> None:
        if self.body_force is None:
            self.work = 0.0
            return
        p = self._power(momentum)
        if self.work is None:  # a fresh run, or one continued from a checkpoint: integrate what was recorded
            h = self.sim.history
            recorded = zip(h.get("time", []), h.get("momentum", []), strict=True)
            rows = [(float(x), self._power(m)) for x, m in recorded if x < t]
            rows.append((t, p))
            self.work = sum(0.5 * (p0 + p1) * (t1 - t0) for (t0, p0), (t1, p1) in zip(rows, rows[1:], strict=False))
        else:
            t0, p0 = self._last
            self.work += 0.5 * (p0 + p) * (t - t0)
        self._last = (t, p)

    # --- the check --------------------------------------------------------------------------------------------
    def check(self, totals: dict | None = None) -> None:
        """Check the current state (``totals``: ``Simulation.totals()`` of it, if already computed); on success keep
        it as the last good state, on failure restore the last good state and raise :class:`BlowUpError`."""
        sim = self.sim
        tot = sim.totals() if totals is None else totals
        self._update_work(sim.time, tot["momentum"])
        energy = tot["kinetic_energy"] + tot["acoustic_energy"]
        if tot["nonfinite"] > 0:
            what, p, pos, where = locate_blow_up(sim, self._last_good_motion())
            self._fail("non-finite", f"non-finite {what or 'values'} ({tot['nonfinite']} values, {where})", p, pos)
        if self.energy_factor is not None:
            limit = self.energy_factor * self.reference_energy()
            if not energy <= limit:
                _, p, pos, where = locate_blow_up(sim)
                self._fail("energy", f"runaway energy: kinetic + acoustic {energy:.4g} exceeds output.guard_energy = "
                                     f"{self.energy_factor:g} x the reference {limit / self.energy_factor:.4g} "
                                     f"({where})", p, pos)  # fmt: skip
        self._check_growth(sim.step_count, tot["max_speed"], energy)
        self._keep()

    def reference_speed(self) -> float:
        """U_ref = max(U, sqrt(2 E_ref / (rho0 V))): the speed a physical run of this scene reaches."""
        return max(self.sim.scene.max_speed, math.sqrt(2.0 * self.reference_energy() / self.flow_mass))

    def _check_growth(self, step: int, speed: float, energy: float) -> None:
        if self.growth_factor is None:
            return
        if self._speeds and step <= self._speeds[-1][0]:  # a check again at the same step, or after a restore
            self._speeds = [s for s in self._speeds if s[0] < step]
        self._speeds.append((step, float(speed)))
        window = self._speeds[-(GROWTH_CHECKS + 1):]
        if len(window) < GROWTH_CHECKS + 1 or not speed >= 0.5 * self.reference_speed():
            return
        rates = [(v1 / v0) ** (1.0 / (s1 - s0)) if v0 > 0.0 else 0.0
                 for (s0, v0), (s1, v1) in zip(window, window[1:], strict=False)]  # fmt: skip
        if min(rates) >= self.growth_factor:
            (s0, v0), (s1, v1) = window[0], window[-1]
            rate = (v1 / v0) ** (1.0 / (s1 - s0))
            _, p, pos, where = locate_blow_up(self.sim)
            self._fail("growth", f"exponential growth: max |u| grew x{rate:.3g} per step from step {s0} to {s1} "
                                 f"({v0:.4g} -> {v1:.4g}; output.guard_growth = {self.growth_factor:g}), below the "
                                 f"energy bound ({where})", p, pos)  # fmt: skip

    def _last_good_motion(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(d, u) of the last good state on the host (a read on failure only), or None before the first check."""
        if self._copies is None:
            return None
        return self._copies["state/d"][1].numpy(), self._copies["state/u"][1].numpy()

    def _keep(self) -> None:
        sim = self.sim
        if self._copies is None:
            self._copies = {k: (a, wp.clone(a)) for k, a in sim.carried_arrays().items()}
        else:
            for a, copy in self._copies.values():
                wp.copy(copy, a)
        self.good_step, self.good_time = sim.step_count, sim.time
        self._good_work = (self.work, self._last)

    def _fail(self, quantity: str, detail: str, particle: int, position) -> None:
        sim = self.sim
        err = BlowUpError(step=sim.step_count, time=sim.time, quantity=quantity, detail=detail, particle=particle,
                          position=position, last_good_step=self.good_step, last_good_time=self.good_time,
                          guard_on=True)  # fmt: skip
        if self.good_step is not None:
            self.restore()
        raise err

    def restore(self) -> None:
        """Put the last good state back: arrays, step, time, and the diagnostics recorded up to that step."""
        sim = self.sim
        if self._copies is None:
            raise RuntimeError("the guard has not kept a state yet")
        for a, copy in self._copies.values():
            wp.copy(a, copy)
        sim.step_count, sim.time = self.good_step, self.good_time
        steps = sim.history.get("step", [])
        keep = sum(1 for s in steps if s <= self.good_step)
        for k in sim.history:
            del sim.history[k][keep:]
        self.work, self._last = self._good_work

