"""Scene: what to simulate (domain, fluid, initial state, effects, time, numerics, outputs).

A scene is a tree of frozen pydantic models read from TOML. Unknown keys, wrong types and values
out of range are errors that name the key (``SceneError``). Derived quantities (lattice spacing,
speed of sound, viscosity) are properties, so a scene file holds only what a user chooses.

Example (the built-in ``taylor-green`` scene)::

    name = "taylor-green"
    [domain]
    dim = 2
    cells = [64, 64]
    length = [1.0, 1.0]
    [fluid]
    reynolds = 100.0
    mach = 0.05
    [initial]
    kind = "taylor-green"
    [time]
    t_end = 0.2
    integrator = "rk2"
"""

import math
import tomllib
import types
import typing
from importlib import resources
from pathlib import Path
from typing import Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator, model_validator

from .kernels.integrate import INTEGRATORS
from .kernels.smoothing import QUARTIC_SUPPORT
from .kernels.sph import NEIGHBOUR_LANES_MAX_PARTICLES


class SceneError(ValueError):
    """A scene that cannot run; the message names the field and the limit."""


class UnsafeSceneWarning(UserWarning):
    """A scene beyond a stability or model limit that runs anyway because it was asked to (``--unsafe``)."""


MAX_CELLS_PER_AXIS = 1 << 20
MAX_PARTICLES = (1 << 31) - 1  # kernels index particles with 32-bit ints
MAX_MACH = 0.5  # flow Mach number (largest prescribed speed / c0) of the weakly compressible model
M4P_MAX_ACOUSTIC_CELL_RE = 62.5  # c0 h / nu: plain M4' remeshing stayed stable up to here (docs/stability.md)
LAMBDA42_MAX_ACOUSTIC_CELL_RE = 25.0  # the same for plain Lambda_{4,2} (numerics.remesh = "lambda42")
# U h / nu: the 2D ghost coupling held the cylinder at Re 100 in every run up to here (d = 7 h; docs/stability.md)
GHOST_MAX_CELL_RE = 100.0 / 7.0
GHOST_LAMBDA42_MAX_CELL_RE = 100.0 / 9.0  # the same with Lambda_{4,2} remeshing (d = 9 h)
GHOST_REMESH_MAX_CELL_RE = 100.0 / 11.0  # and with numerics.ghost_remesh too (d = 11 h; its displacement "body": 9 h)


class StabilityWarning(UserWarning):
    """A scene that runs but is known to become unstable in long runs (``Scene.stability_warnings``)."""


_KIND_NAMES = {"bool": "true or false", "int": "an integer", "float": "a number", "str": "a string", "none": "none",
               "seq": "a list", "dict": "a table"}


def _kinds(annotation) -> set:
    """The kinds of TOML value a field's annotation admits ('any' when it is not one this check knows)."""
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _kinds(typing.get_args(annotation)[0])
    if origin is Literal:
        return {"bool" if isinstance(a, bool) else "int" if isinstance(a, int) else
                "float" if isinstance(a, float) else "str" if isinstance(a, str) else "any"
                for a in typing.get_args(annotation)}
    if origin in (Union, types.UnionType):
        return set().union(*(_kinds(a) for a in typing.get_args(annotation)))
    if origin in (tuple, list) or annotation in (tuple, list):
        return {"seq"}
    if annotation is type(None):
        return {"none"}
    if annotation is bool:
        return {"bool"}
    if annotation is int:
        return {"int"}
    if annotation is float:
        return {"float", "int"}
    if annotation is str:
        return {"str"}
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return {"dict"}
    return {"any"}


def _kind(value) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "int"
    if isinstance(value, float):
        return "float"
    if isinstance(value, str):
        return "str"
    if value is None:
        return "none"
    if isinstance(value, (list, tuple)):
        return "seq"
    if isinstance(value, dict):
        return "dict"
    return "any"


def _items(annotation, n: int) -> list:
    """The annotations of the items of a sequence of length n that ``annotation`` (a tuple or list type) admits."""
    origin = typing.get_origin(annotation)
    if origin in (Union, types.UnionType):
        for a in typing.get_args(annotation):
            if typing.get_origin(a) in (tuple, list):
                return _items(a, n)
        return [Any] * n
    args = typing.get_args(annotation)
    if origin is list:
        return [args[0] if args else Any] * n
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return [args[0]] * n
        return list(args) + [Any] * max(0, n - len(args)) if args else [Any] * n
    return [Any] * n


def strict_problem(value, annotation) -> str | None:
    """What is wrong with the type of ``value`` for ``annotation`` (pydantic's lax mode would turn true into 1.0,
    "100" into 100.0, "yes" into True, 2.0 into 2), or None."""
    kinds = _kinds(annotation)
    kind = _kind(value)
    if "any" in kinds or kind == "any":
        return None
    if kind not in kinds:
        want = " or ".join(_KIND_NAMES[k] for k in sorted(kinds - ({"int"} if "float" in kinds else set())))
        return f"must be {want}, got {value!r}"[:200]
    if kind == "seq":
        for i, (item, ann) in enumerate(zip(value, _items(annotation, len(value)), strict=False)):
            problem = strict_problem(item, ann)
            if problem:
                return f"entry {i}: {problem}"
    return None


class _Model(BaseModel):
    """Every scene section: no unknown key, and each value of its key's type (:func:`strict_problem`: pydantic's lax
    mode alone would read true as 1.0, "100" as 100.0, "yes" as True and 2.0 as 2)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)

    @field_validator("*", mode="before")
    @classmethod
    def _strict_types(cls, value, info: ValidationInfo):
        problem = strict_problem(value, cls.model_fields[info.field_name].annotation)
        if problem:
            raise ValueError(problem)
        return value


class Domain(_Model):
    """Periodic box [0, length) of ``cells`` lattice nodes per axis (one particle per node)."""

    dim: Literal[2, 3] = Field(2, description="Number of space dimensions (2 or 3).")
    cells: tuple[int, ...] = Field((64, 64), description="Lattice nodes per axis, one particle per node (at least 4 "
                                   "each); length / cells must be the same on every axis (a cubic lattice).")
    length: tuple[float, ...] | None = Field(None, description="Box size per axis: the box is [0, length). None: 1 on "
                                             "every axis. [length]")

    @field_validator("cells")
    @classmethod
    def _cells_positive(cls, v):
        if any(c < 4 for c in v):
            raise ValueError(f"every entry must be >= 4 lattice nodes, got {list(v)}")
        if any(c > MAX_CELLS_PER_AXIS for c in v):
            raise ValueError(f"every entry must be <= {MAX_CELLS_PER_AXIS} lattice nodes, got {list(v)}")
        return v

    @field_validator("length")
    @classmethod
    def _length_positive(cls, v):
        if v is not None and any(not (x > 0.0 and math.isfinite(x)) for x in v):
            raise ValueError(f"every entry must be a positive finite length, got {list(v)}")
        return v

    @model_validator(mode="after")
    def _consistent(self):
        if len(self.cells) != self.dim:
            raise ValueError(f"cells has {len(self.cells)} entries but dim = {self.dim}")
        lengths = self.lengths
        if len(lengths) != self.dim:
            raise ValueError(f"length has {len(lengths)} entries but dim = {self.dim}")
        hs = [L / n for L, n in zip(lengths, self.cells, strict=True)]
        if max(hs) - min(hs) > 1e-9 * max(hs):
            raise ValueError(f"length / cells must be the same on every axis (a cubic lattice), got spacings {hs}")
        return self

    @property
    def lengths(self) -> tuple[float, ...]:
        return tuple(self.length) if self.length is not None else (1.0,) * self.dim

    @property
    def h(self) -> float:
        """Lattice spacing [length]."""
        return self.lengths[0] / self.cells[0]

    @property
    def particle_count(self) -> int:
        return math.prod(self.cells)


class Fluid(_Model):
    """Weakly compressible fluid: p = c0^2 rho, c0 = U / Mach, nu = U L / Re."""

    density: float = Field(1.0, gt=0.0, allow_inf_nan=False, description="Reference density rho0 (the mass of a "
                           "particle is rho0 h^dim at rest). [mass/length^dim]")
    reynolds: float = Field(100.0, gt=0.0, allow_inf_nan=False, description="Reynolds number Re = U L / nu: sets the "
                            "kinematic viscosity nu = U L / Re.")
    mach: float = Field(0.05, gt=0.0, le=1.0, allow_inf_nan=False, description="Mach number U / c0: sets the speed of "
                        "sound c0 = U / Mach (p = c0^2 rho); the compressibility error grows as Mach^2 and the "
                        "acoustic time step shrinks with it.")
    velocity: float = Field(1.0, gt=0.0, allow_inf_nan=False, description="Reference velocity U (Reynolds and Mach "
                            "numbers, force coefficients, the advective time step). [length/time]")
    length: float = Field(1.0, gt=0.0, allow_inf_nan=False, description="Reference length L of the Reynolds number "
                          "(force coefficients use each body's diameter). [length]")

    @property
    def sound_speed(self) -> float:
        return self.velocity / self.mach

    @property
    def kinematic_viscosity(self) -> float:
        return self.velocity * self.length / self.reynolds


class Initial(_Model):
    """Initial velocity field on the lattice.

    ``taylor-green``: 2D u = -U cos(kx) sin(ky), v = U sin(kx) cos(ky) with k = 2 pi / length, and the
    density of the incompressible pressure; 3D u = U sin(kx) cos(ky) cos(kz), v = -U cos(kx) sin(ky) cos(kz).
    ``uniform``: u = velocity everywhere. ``rest``: u = 0.
    """

    kind: Literal["taylor-green", "uniform", "rest"] = Field("taylor-green", description="Initial velocity field: "
                                                             "the Taylor-Green vortex of velocity U and wavelength "
                                                             "the box, a uniform flow, or rest.")
    velocity: tuple[float, ...] | None = Field(None, description="The uniform velocity, for kind = 'uniform' (one "
                                               "entry per axis). [length/time]")

    @model_validator(mode="after")
    def _uniform_needs_velocity(self):
        if self.kind == "uniform" and self.velocity is None:
            raise ValueError("kind = 'uniform' needs initial.velocity")
        return self


class Effects(_Model):
    """Physics switched on for this scene; an effect that is off costs nothing."""

    viscosity: bool = Field(True, description="Viscous terms (PSE Laplacian and grad div) in the momentum "
                            "equation; false: inviscid.")
    body_force: tuple[float, ...] | None = Field(None, description="Constant acceleration of the fluid, one entry per "
                                                 "axis (e.g. a pressure gradient driving a channel). None: off. "
                                                 "[length/time^2]")
    ghost_density: bool = Field(True, description="With bodies: particles inside a body near its surface take their "
                                "fluid neighbours' density (no spurious pressure jump at the surface).")
    filter_every: int | None = Field(None, ge=1, description="Steps between the conservative filters of mass and "
                                     "momentum at remeshing. None: no filter. [steps]")
    filter_momentum: bool = Field(True, description="The filter smooths the momentum too; false: the density "
                                  "(pressure) only.")
    filter_order: Literal[2, 4] = Field(2, description="The filter's stencil per axis: 2: (1/4, 1/2, 1/4) as in the "
                                        "paper; 4: (-1, 4, 10, 4, -1)/16.")
    filter_body_band: float | None = Field(None, ge=0.0, description="The filter spares the bodies: nodes inside or "
                                           "within this distance of a surface are neither filtered nor read, the "
                                           "mask rising to 1 over 2 h more (still conservative). Needs filter_every "
                                           "and a body. None: the whole lattice is filtered. [h]")
    gravity: tuple[float, ...] | None = Field(None, description="Acceleration of gravity on free bodies, with "
                                              "buoyancy: a body feels (rho_s - rho_f) V g; the fluid gets the "
                                              "opposite of the bodies' net weight spread uniformly, so a periodic box "
                                              "has no net flow. None: off. [length/time^2]")
    moving_frame: bool = Field(False, description="The domain follows a free swimmer along x: the fluid gets the "
                               "fictitious force of the domain's acceleration and the swimmer keeps its x position. "
                               "Needs a swimmer and periodic boundaries.")


class Body(_Model):
    """An immersed body, enforced by direct forcing at boundary points on its surface (paper Eq. 20-25).

    ``cylinder`` (2D) and ``sphere`` (3D): ``center`` and ``diameter``; with ``inside = true`` the fluid is inside the
    surface and the body is everything outside it (the outer cylinder of a circular Couette flow). ``wall``: the
    plane x_axis = position, an infinitely thin no-slip wall (fluid on both sides). ``slab`` (2D): a solid layer of
    ``thickness`` whose mid-line passes through ``center`` with the normal along (periods[0] / L_0, periods[1] / L_1),
    integers, so that the layer repeats in the periodic box (periods = [-1, 1] in a box twice as long as high: a
    slope of 1/2). ``velocity``: prescribed translation (default: at rest).
    """

    kind: Literal["cylinder", "sphere", "wall", "slab", "swimmer"] = Field(
        description="'cylinder' (2D) or 'sphere' (3D): center and diameter; 'wall': the plane x[axis] = position, "
        "fluid on both sides; 'slab' (2D): a solid layer (center, thickness, periods); 'swimmer': the anguilliform "
        "swimmer (center, length, period; the scene's only body, motion = 'free').")
    name: str | None = Field(None, max_length=64, pattern=r"^[A-Za-z_][A-Za-z0-9_]*$", description="Name of the body "
                             "in the outputs (USD prim /World/Bodies/<name>: letters, digits and _, not starting with "
                             "a digit). None: kind and index, e.g. cylinder0.")
    center: tuple[float, ...] | None = Field(None, description="Centre of a cylinder or sphere; a swimmer's centre of "
                                             "mass. [length]")
    diameter: float | None = Field(None, gt=0.0, allow_inf_nan=False, description="Diameter of a cylinder or "
                                   "sphere (at least 4 h). [length]")
    axis: int = Field(1, ge=0, le=2, description="A wall's normal axis (0: x, 1: y, 2: z).")
    position: float = Field(0.0, allow_inf_nan=False, description="A wall's coordinate along its axis. [length]")
    velocity: tuple[float, ...] | None = Field(None, description="motion = 'fixed': a surface velocity (a sliding "
                                               "wall); 'prescribed': the translation; 'free': the initial "
                                               "translation. None: at rest. [length/time]")
    motion: Literal["fixed", "prescribed", "free"] = Field("fixed", description="'fixed': the geometry stays in "
                                                           "place; 'prescribed': it moves with velocity and "
                                                           "angular_velocity; 'free': it starts from them and "
                                                           "follows Newton's equations with the fluid force, "
                                                           "gravity and buoyancy.")
    angular_velocity: tuple[float, ...] | None = Field(None, description="Rotation rate: one entry (about z) in 2D, "
                                                       "three in 3D; needs motion = 'prescribed' or 'free'. None: no "
                                                       "rotation. [rad/time]")
    density: float | None = Field(None, gt=0.0, allow_inf_nan=False, description="A free body's density. None: the "
                                  "fluid's. [mass/length^dim]")
    length: float | None = Field(None, gt=0.0, allow_inf_nan=False, description="A swimmer's length L (head "
                                 "towards -x). [length]")
    period: float | None = Field(None, gt=0.0, allow_inf_nan=False, description="A swimmer's undulation period T "
                                 "(the paper's midline kinematics). [time]")
    inside: bool = Field(False, description="A cylinder or sphere with the fluid inside its surface and the body "
                         "outside it (the outer cylinder of a circular Couette flow).")
    thickness: float | None = Field(None, gt=0.0, allow_inf_nan=False, description="A slab's thickness. [length]")
    periods: tuple[int, ...] | None = Field(None, description="A slab's normal (periods[0] / L_0, periods[1] / L_1): "
                                            "integers without a common factor, so the slab repeats in the box.")

    @model_validator(mode="after")
    def _geometry_given(self):
        if self.kind in ("cylinder", "sphere") and (self.center is None or self.diameter is None):
            raise ValueError(f"a {self.kind} needs center and diameter")
        if self.inside and self.kind not in ("cylinder", "sphere"):
            raise ValueError(f"inside = true needs a cylinder or a sphere, got kind = {self.kind!r}")
        if self.inside and self.motion == "free":
            raise ValueError("a body with the fluid inside (inside = true) cannot be free")
        if self.kind == "slab":
            if self.center is None or self.thickness is None or self.periods is None:
                raise ValueError("a slab needs center, thickness and periods")
            if self.motion != "fixed":
                raise ValueError(f"a slab must be fixed (motion = 'fixed'), got {self.motion!r}")
            if math.gcd(*self.periods) != 1:
                raise ValueError(f"slab periods must be integers without a common factor (not all 0), got "
                                 f"{list(self.periods)}")  # fmt: skip
        if self.kind == "swimmer" and (self.center is None or self.length is None or self.period is None):
            raise ValueError("a swimmer needs center, length and period")
        return self

    @model_validator(mode="after")
    def _motion_consistent(self):
        if self.kind == "wall" and self.motion == "free":
            raise ValueError("a wall cannot be free (it has no finite mass); use motion = 'prescribed'")
        if self.kind == "wall" and self.angular_velocity is not None and any(w != 0.0 for w in self.angular_velocity):
            raise ValueError("a wall cannot rotate (angular_velocity must be absent or zero)")
        if self.motion == "fixed" and self.angular_velocity is not None:
            raise ValueError("angular_velocity needs motion = 'prescribed' or 'free'")
        return self


class Boundaries(_Model):
    """Domain boundaries along x; y and z stay periodic.

    ``inflow-outflow``: layers of image particles before x = 0 hold the inflow velocity with a zero-gradient
    density (pressure), layers after x = length hold rho0 (prescribed pressure) with a zero-gradient velocity.
    The inflow is ramped smoothly, U(t) = U sin^2(pi t / (2 ramp_time)) for t < ramp_time; a lateral inlet
    velocity perturbation * U sin(2 pi t / perturbation_period) for t < perturbation_until triggers shedding.
    A sponge of ``sponge_length`` before the outflow damps u towards U e_x at a rate rising as s^2 to
    ``sponge_strength``: it absorbs the start-up pressure waves that the image layers would reflect.
    """

    x: Literal["periodic", "inflow-outflow"] = Field("periodic", description="The boundary along x: periodic, or "
                                                     "an inflow at x = 0 and an outflow at x = length through "
                                                     "layers of image particles.")
    inflow_velocity: float = Field(1.0, allow_inf_nan=False, description="Inflow speed along x (must be > 0 with "
                                   "x = 'inflow-outflow'). [length/time]")
    ramp_time: float = Field(0.0, ge=0.0, allow_inf_nan=False, description="The inflow rises as "
                             "U sin^2(pi t / (2 ramp_time)) until this time; 0: at once. [time]")
    perturbation: float = Field(0.0, ge=0.0, le=1.0, description="Amplitude of a lateral inlet velocity, as a "
                                "fraction of the inflow speed, that triggers shedding; 0: none.")
    perturbation_period: float = Field(1.0, gt=0.0, description="Period of the lateral inlet velocity. [time]")
    perturbation_until: float = Field(0.0, ge=0.0, description="The lateral inlet velocity stops at this time. "
                                      "[time]")
    sponge_length: float = Field(0.0, ge=0.0, allow_inf_nan=False, description="Length of an absorbing layer before "
                                 "the outflow, damping u towards the inflow velocity; 0: none. [length]")
    sponge_strength: float = Field(5.0, ge=0.0, allow_inf_nan=False, description="The sponge's largest damping "
                                   "rate, reached at the outflow (rising as s^2 across the layer). [1/time]")


class Time(_Model):
    """How long and with which time step: dt is the smallest of the acoustic, advective and viscous limits."""

    t_end: float = Field(0.2, gt=0.0, allow_inf_nan=False, description="End time of the run. [time]")
    dt: float | None = Field(None, gt=0.0, allow_inf_nan=False, description="A fixed time step (refused above the "
                             "stable limit unless --unsafe). None: the smallest stable limit. [time]")
    integrator: Literal["euler", "rk2", "rk4"] = Field("rk2", description="Explicit Runge-Kutta scheme: forward "
                                                       "Euler, midpoint RK2 or classical RK4.")
    cfl_acoustic: float | None = Field(None, gt=0.0, le=2.0, description="dt <= cfl_acoustic h / (c0 + U). None: "
                                       "0.25 with rk2, 0.4 with rk4, 0.1 with euler.")
    cfl_viscous: float = Field(0.125, gt=0.0, le=1.0, description="dt <= cfl_viscous h^2 / nu.")
    cfl_advective: float = Field(0.1, gt=0.0, le=0.5, description="dt <= cfl_advective h / U (at most "
                                 "numerics.max_displacement).")


DEFAULT_CFL_ACOUSTIC = {"euler": 0.1, "rk2": 0.25, "rk4": 0.4}
"""Acoustic CFL numbers that stayed stable in a 2D Taylor-Green vortex at Re = 100 up to t = 1 (32^2):
midpoint RK2 amplifies imaginary eigenvalues (|1 + iz - z^2/2| > 1) and grew visibly at 0.5; RK4 diverged at 0.7."""


SECOND_ORDER_COUPLING = {"body_coupling": "ghost", "remesh": "lambda42-eq17", "ghost_remesh": True,
                         "ghost_stress_fit": "cubic", "ghost_force": "control-volume", "ib_interior_depth": 0.0,
                         "ib_retraction": 0.0}
"""The numerics keys that ``numerics.second_order_coupling = true`` sets: the configuration that meets every analytic
target on the CPU and settles the cylinder's Cd on the GPU (docs/method.md, docs/validation.md), and the direct
forcing's own keys that the sphere scenes set back to their defaults (the ghost coupling refuses them)."""


class Numerics(_Model):
    """How the equations are discretised (docs/method.md)."""

    kernel_width: float = Field(1.0, ge=0.5, le=3.0, description="Smoothing length eps / h; the quartic spline "
                                "reaches 2.5 eps. [h]")
    remesh: Literal["m4p", "m4p-eq17", "lambda42", "lambda42-eq17"] = Field(
        "m4p-eq17", description="Remeshing onto the lattice: 'm4p-eq17' M4' with the paper's volume normalisation "
        "(Eq. 17, stable); 'm4p' M4' conserving mass exactly, needs viscosity or the filter; 'lambda42' and "
        "'lambda42-eq17' the same two finalisations with the C2 kernel Lambda_{4,2} (6 nodes per axis; it conserves "
        "the moments up to the fourth, so remeshing a shear across the lattice adds no O(h^2) dispersion): the "
        "scatter sums only, one rank only.")
    remesh_eq17_body_band: float | None = Field(None, ge=0.0, description="Eq. 17 spares the bodies: nodes inside "
                                                "or within this distance of a surface take the plain finalisation "
                                                "(mass-conserving), the volume normalisation rising to Eq. 17's over "
                                                "2 h more. Needs an '-eq17' remesh and a body; not with the filter. "
                                                "None: Eq. 17 everywhere. [h]")
    # "auto" picks what was measured faster: the gather for 3D on CUDA (4.5% on an H100), the scatter otherwise
    # (2D on CUDA 2.8% faster, the CPU 1.2-1.3x faster); docs/performance.md
    remesh_sums: Literal["auto", "scatter", "gather", "tiled"] = Field(
        "auto", description="How the remeshing sums are formed: 'scatter' (each particle adds to 4^dim nodes with "
        "atomics), 'gather' (each node sums the particles around it: no atomics, CUDA runs repeat bit for bit), "
        "'tiled' (the scatter by blocks of 128 particles into a shared-memory tile of their nodes, then the tile "
        "to the lattice with atomics: at most 30 atomics per particle instead of 320 in 3D with Eq. 17; plain M4' "
        "24 instead of 256; 2D 7.5 instead of 64, plain 5.6 instead of 48), 'auto' (the gather for 3D on "
        "CUDA on one rank, the scatter otherwise).")
    precision: Literal["float32", "float64"] | None = Field(None, description="Floating-point type of the particle "
                                                            "arrays. None: float64 on the CPU, float32 on CUDA.")
    neighbours: Literal["lattice", "hashgrid"] = Field("lattice", description="Neighbour search: 'lattice' (a fixed "
                                                       "offset table, the particles being near their nodes) or "
                                                       "'hashgrid' (wp.HashGrid; one rank only).")
    # "auto" picks what was measured faster: the tiles for 3D float32 on CUDA (1.11x the 256^3 Taylor-Green step on
    # an H200), the plain passes otherwise; docs/performance.md
    neighbour_tiles: bool | Literal["auto"] = Field(
        "auto", description="3D lattice neighbours: the divergence and momentum passes (the node-stencil ones of "
        "the first RK stage too) by blocks of 8 x 4 x 4 particles (4 x 4 x 4 where that would pass 48 KB), each "
        "block first copying its particles' neighbours' fields into a shared-memory tile (27 KB in float32 with the "
        "default table), then summing from it: the same values as without. true: not with "
        "numerics.wall_reflection, 2D, the hash grid or several ranks (refused); false: the plain passes; 'auto': "
        "the tiles on a CUDA device in 3D, float32, lattice neighbours, one rank, without the viscous wall "
        "reflection and where the tile fits 48 KB (measured faster there), the plain passes otherwise.")
    # off by default, and "auto" takes them nowhere (kernels/sph.py NEIGHBOUR_LANES_MAX_PARTICLES = 0): measured
    # slower than a thread per particle at every size timed (docs/performance.md, "Neighbour passes by warp lanes")
    neighbour_lanes: bool | Literal["auto"] = Field(
        False, description="Lattice neighbours: the divergence and momentum passes (the node-stencil ones of the "
        "first RK stage too) by a block of 32 threads per particle, the lanes sharing its neighbour offsets and "
        "adding their partial sums by one block reduction: the same values as without to rounding, and 32 times "
        "the threads (measured slower: see the default). true: not with the hash grid or numerics.neighbour_tiles "
        "= true (refused; the tiles' 'auto' gives way to it); false: a thread per particle; 'auto': the lanes on a "
        "CUDA device with lattice neighbours, where the tiles are not taken and for at most "
        f"{NEIGHBOUR_LANES_MAX_PARTICLES:,} particles, a thread per particle otherwise. Default false: measured "
        "slower (0.46x on the cylinder scene).")
    max_displacement: float = Field(0.1, gt=0.0, le=0.5, description="Largest particle displacement per step; sizes "
                                    "the lattice offset table. [h]")
    ib_iterations: int = Field(2, ge=1, le=10, description="Direct-forcing passes per Runge-Kutta stage (multi-direct "
                               "forcing).")
    # both interpolate linear fields exactly; peskin4 removes the near-wall grid-scale mode of the Re = 1000 cylinder
    ib_kernel: Literal["m4p", "peskin4"] = Field("m4p", description="The immersed boundary's interpolation and "
                                                 "spreading weight per axis: 'm4p' (M4', the paper's; negative lobes "
                                                 "at 1-2 h) or 'peskin4' (Peskin's positive four-point delta, the "
                                                 "same support).")
    ib_retraction: float = Field(0.0, ge=0.0, le=1.0, description="Direct forcing: the boundary points act this "
                                 "far inside their body's surface, along its normal (Breugem 2012, 0.3 h for a "
                                 "three-point delta); 0: on the surface, the paper's. Diagnostics (surface pressure, "
                                 "vorticity, tractions) stay on the surface; a swimmer's points move within its "
                                 "material sections (warp_rsph/swimmer.py, retract_points). Not with the ghost "
                                 "coupling. [h]")
    ib_normalise: bool = Field(False, description="Scale each boundary point's surface element by 1 / (its row sum of "
                               "interpolation o spreading): keeps the forcing passes convergent on bodies thinner "
                               "than about 2 h and makes Peskin's delta correct the slip in one pass. One rank only.")
    ib_enclosed_rate: Literal["fluid", "body", "volume"] = Field(
        "volume",
        description=(
            "Direct forcing on moving rigid bodies: the rate of the enclosed momentum in the body's force. "
            "'volume' (the default): the enclosed momentum as rho0 V_b times the enclosed particles' mean "
            "velocity, so that particles entering or leaving at the body's velocity change nothing, each "
            "capture's rate averaged over the time the surface moves h / 2 (the Galilean pair's moving drag "
            "-0.17% / +0.06% from the fixed one at d = 8 / 12 h, +1.5% / +0.6% for the sphere at d = 6 / 9 h; its"
            " rate integrates to the enclosed momentum; walls keep the paper's rate); 'fluid' (the paper's Sec. "
            "3.3): every enclosed particle from its own velocity after remeshing, which leaves the remeshing's "
            "exchange across the surface out of the force (+2.7% / +2.1%); 'body': a particle enclosed at the "
            "last step too also counts the remeshing's change of its velocity (+0.48% / +0.46%); docs/method.md."
        ),
    )
    ib_interior: bool = Field(True, description="Also force the particles enclosed by a body (phi < 0) to the body's "
                              "velocity.")
    ib_interior_depth: float = Field(0.0, ge=0.0, le=4.0, description="Direct forcing on rigid bodies: the interior "
                                     "forcing leaves to the surface forcing the enclosed particles within this "
                                     "depth of the surface (phi >= -depth) that the surface forcing reaches, its "
                                     "spread per unit slip at least 0.5 (about 1 at the points; near 0 or negative "
                                     "about 1 h beyond them, where such free particles ran away: the sphere at "
                                     "h = d/8 and depth 1 went non-finite at t = 3.2); it forces the others; a moving "
                                     "body's force takes the left particles' rate of momentum. 0: "
                                     "every enclosed particle, the paper's. At 1 the square array's steady drag no "
                                     "longer moved with the time step (docs/method.md, 'Limits of the direct "
                                     "forcing'). [h]")
    ib_deep_density: bool = Field(False, description="With numerics.ib_interior_depth on fixed bodies: after each "
                                  "remeshing the enclosed particles deeper than the ghost band take their body's "
                                  "mean density perturbation (their mass kept). The band left to the surface "
                                  "forcing moves, and its remeshing piles mass into the held particles behind it; "
                                  "on the CPU this bounded their density (the cylinder at d = 8 h, Re 100: 1.026 "
                                  "rho0 at t = 50 against 1.126 without) and halved its drag's drift; not yet run "
                                  "on a GPU (docs/method.md).")
    swimmer_added_mass: float = Field(2.0, ge=0.0, le=100.0, description="Added mass in a free swimmer's body "
                                      "equations; 0: plain explicit coupling, unstable for a thin neutrally buoyant "
                                      "body. [rho_f S h, S its surface]")
    wall_reflection: bool = Field(False, description="Fixed walls on lattice lines: in the viscous term a pair that "
                                  "straddles a wall sees the odd reflection of the particle's own side, which makes "
                                  "a wall with fluid on both sides second order instead of first.")
    body_coupling: Literal["direct-forcing", "ghost"] = Field("direct-forcing", description="How bodies act on the "
                                                              "fluid: 'direct-forcing' (the paper's: forcing at "
                                                              "boundary points with the regularised delta) or 'ghost' "
                                                              "(the particles inside a body near its surface carry the "
                                                              "continuation of the fluid's velocity for the operators; "
                                                              "forces from the surface stress; cylinders, spheres and "
                                                              "slabs).")
    ghost_extension: Literal["quadratic", "odd"] = Field("quadratic", description="The ghosts' velocity: 'quadratic' "
                                                         "(the fluid's quadratic fit through the wall value, "
                                                         "continued into the body) or 'odd' (2 u_wall - u(image "
                                                         "across the surface), as wall_reflection).")
    ghost_remesh: bool = Field(False, description="Ghost coupling with numerics.remesh = 'lambda42' or "
                               "'lambda42-eq17' only: the enclosed particles within the band enter the remeshing "
                               "with their ghost velocity and displaced by it over the step, so that the 3-cell "
                               "stencil sees the fluid's continuation across the surface instead of a kink "
                               "(docs/method.md, 'Why the inclined channel stays below order 1.8').")
    ghost_remesh_depth: float | None = Field(None, gt=0.0, description="With numerics.ghost_remesh: only the "
                                             "ghosts within this depth below the surface are carried into the "
                                             "remeshing (the deeper band remeshes at its node's velocity). None: "
                                             "the whole band (the neighbour reach). [h]")
    ghost_remesh_displacement: Literal["ghost", "body"] = Field("ghost", description="With numerics.ghost_remesh: "
                                                                "what displaces the carried ghosts over the step, "
                                                                "their ghost velocity ('ghost') or the body's rigid "
                                                                "velocity at them ('body'; docs/stability.md, 'The "
                                                                "ghost coupling on coarse lattices').")
    ghost_force: Literal["surface", "control-volume"] = Field("surface", description="The force and Cd that the "
                                                              "ghost coupling reports: 'surface' (the surface "
                                                              "integral of the fitted stress) or 'control-volume' "
                                                              "(the momentum balance of a smooth shell around each "
                                                              "body, with the rate of its momentum between "
                                                              "diagnostics; cylinders in 2D, spheres in 3D, the "
                                                              "shell moving with the body; docs/method.md).")
    ghost_stress_fit: Literal["quadratic", "cubic"] = Field("quadratic", description="The ghost coupling's "
                                                            "surface traction (its surface force, and the force on "
                                                            "free bodies): the fluid velocity's weighted "
                                                            "least-squares fit at each boundary point, 'quadratic' "
                                                            "within 2.5 h or 'cubic' within 3.5 h (the wall "
                                                            "vorticity's fit; on a thin wall layer 0.2-0.6 times "
                                                            "the quadratic's friction error: "
                                                            "docs/method.md, 'Forces from the surface stress').")
    ghost_force_shell: tuple[float, float] = Field((1.2, 3.0), description="The control volume's shell "
                                                   "(ghost_force = 'control-volume'): from a to b body radii from "
                                                   "the centre, 1 < a < b.")

    paper_coupling: bool = Field(False, description="true: the paper's body coupling, for reproducing its results: "
                                 "the direct forcing with its points on the surface and the interior forcing of "
                                 "every enclosed particle, and a moving body's enclosed momentum from its particles' "
                                 "rates (sets numerics.ib_interior_depth = 0, numerics.ib_retraction = 0 and "
                                 "numerics.ib_enclosed_rate = 'fluid' over whatever the scene gives them; refused "
                                 "with the ghost coupling).")

    second_order_coupling: bool = Field(False, description="true: the 2D body coupling that meets every analytic "
                                        "target (docs/method.md, 'Which configuration meets which target'): the "
                                        "ghost coupling with numerics.remesh = 'lambda42-eq17', "
                                        "numerics.ghost_remesh, the cubic stress fit and the control-volume force "
                                        "(sets numerics.body_coupling and those four keys, and the direct forcing's "
                                        "ib_interior_depth and ib_retraction to 0, over whatever the scene or another "
                                        "override gives them; refused with numerics.paper_coupling). Cylinders (2D) "
                                        "and spheres (3D) "
                                        "with the fluid outside and room for the control volume's shell; it needs "
                                        "d >= 11 h at Re 100 (docs/stability.md); in 3D its carried ghosts blew "
                                        "up the sphere at Re 100 at d = 8 h and 12 h (docs/method.md, 'The ghost "
                                        "coupling in 3D').")

    @model_validator(mode="before")
    @classmethod
    def _paper_coupling(cls, data):
        """numerics.paper_coupling = true overrides the keys that the body scenes set away from the paper's;
        numerics.second_order_coupling = true sets the keys of the ghost configuration."""
        if not isinstance(data, dict):
            return data
        if data.get("paper_coupling") is True:
            if data.get("second_order_coupling") is True:
                raise ValueError("numerics.paper_coupling and numerics.second_order_coupling are two different "
                                 "couplings: set one")
            if data.get("body_coupling", "direct-forcing") != "direct-forcing":
                raise ValueError("numerics.paper_coupling is the paper's direct forcing: it cannot go with "
                                 f"numerics.body_coupling = {data['body_coupling']!r}")  # fmt: skip
            data = {**data, "ib_interior_depth": 0.0, "ib_retraction": 0.0, "ib_enclosed_rate": "fluid"}
        if data.get("second_order_coupling") is True:
            data = {**data, **SECOND_ORDER_COUPLING}
        return data

    @field_validator("neighbour_tiles", "neighbour_lanes", mode="before")
    @classmethod
    def _neighbour_tiles_choice(cls, v):
        """true, false or "auto" only (pydantic's lax mode would read "yes" or "off" as a bool)."""
        if isinstance(v, str) and v != "auto":
            raise ValueError(f"must be true, false or 'auto', got {v!r}")
        return v


class Output(_Model):
    """What a run writes into its output folder, and how often (in steps); None switches an output off.

    ``fields_every``: HDF5 field frames (``fields.h5`` + ``fields.xdmf``), also written at step 0 and at the end.
    ``usd_every``: USD frames (``stage.usda``) of every ``usd_stride``-th particle (lattice order) inside
    ``usd_region`` ([[lo...], [hi...]], an axis-aligned box; None: the whole domain), coloured by ``usd_color``
    mapped onto [0, ``usd_color_range``] (speed) or [-range, range] (vorticity); None: the first frame's max.
    ``checkpoint_every``: checkpoints (``checkpoints/``); one is always written at the end and on Ctrl-C, and
    the newest ``checkpoint_keep`` are kept.
    ``guard_every``: the blow-up guard checks every so many steps, and at every record and output; ``guard_energy``:
    it stops a run whose kinetic + acoustic energy exceeds this factor times max(E(0), 1/2 rho0 U^2 V) plus the work
    of the body force (None: no energy check); ``guard_growth``: it stops a run whose max |u| grows exponentially,
    by at least this factor per step over four checks in a row (None: no growth check). A run that fails a check
    stops with the last good state.
    """

    diagnostics_every: int = Field(10, ge=1, description="Steps between diagnostics records (diagnostics.h5; also "
                                   "at the end). [steps]")
    fields_every: int | None = Field(100, ge=1, description="Steps between HDF5 field frames (fields.h5 and "
                                     "fields.xdmf; also at step 0 and at the end). None: no fields. [steps]")
    usd_every: int | None = Field(None, ge=1, description="Steps between USD frames (stage.usda; also at step 0 and "
                                  "at the end). None: no USD. [steps]")
    usd_stride: int = Field(1, ge=1, description="USD: every k-th particle in lattice order.")
    usd_region: tuple[tuple[float, ...], tuple[float, ...]] | None = Field(None, description="USD: only the particles "
                                                                           "inside this box [[lo...], [hi...]]. "
                                                                           "None: the whole domain. [length]")
    usd_color: Literal["speed", "vorticity"] = Field("speed", description="USD: the value behind displayColor.")
    usd_color_range: float | None = Field(None, gt=0.0, allow_inf_nan=False, description="USD: the value at the end "
                                          "of the colour map ([0, range] for speed, [-range, range] for vorticity). "
                                          "None: the first frame's largest value.")
    checkpoint_every: int | None = Field(None, ge=1, description="Steps between checkpoints (checkpoints/). None: a "
                                         "checkpoint at the end (and on Ctrl-C) only. [steps]")
    checkpoint_keep: int = Field(2, ge=1, description="Newest checkpoints kept on disk.")
    guard_every: int | None = Field(100, ge=1, description="Steps between the blow-up guard's device-side checks "
                                    "for non-finite values and runaway energy (also at every output), keeping the "
                                    "last good state. None: off (no copy of the state; a non-finite diagnostics "
                                    "record still stops the run). [steps]")
    guard_energy: float | None = Field(10.0, gt=1.0, allow_inf_nan=False, description="The guard stops a run whose "
                                       "kinetic + acoustic energy exceeds this factor times max(E(0), "
                                       "rho0 U^2 V / 2) plus the work of the body force. None: no energy check.")
    guard_growth: float | None = Field(1.25, gt=1.0, allow_inf_nan=False, description="The guard stops a run whose "
                                       "max |u| grows by at least this factor per step over four checks in a row "
                                       "once it is above half the reference speed (an instability below the energy "
                                       "bound; a run has at least 16 checks). None: no growth check.")

    @field_validator("usd_region")
    @classmethod
    def _region_ordered(cls, v):
        if v is not None and (len(v[0]) != len(v[1]) or any(not lo < hi for lo, hi in zip(*v, strict=True))):
            raise ValueError(f"must be [[lo...], [hi...]] with lo < hi on every axis, got {[list(c) for c in v]}")
        return v


class Scene(_Model):
    """What to simulate: every section is optional, with the defaults of the tables in docs/user-guide.md."""

    name: str = Field("scene", max_length=200, description="Name of the scene (in the outputs' attributes and the "
                      "run's report).")
    domain: Domain = Domain()
    fluid: Fluid = Fluid()
    initial: Initial = Initial()
    effects: Effects = Effects()
    time: Time = Time()
    numerics: Numerics = Numerics()
    output: Output = Output()
    boundaries: Boundaries = Boundaries()
    bodies: tuple[Body, ...] = Field((), description="Immersed bodies, any number ([[bodies]] tables in TOML, "
                                     "bodies.N.key in overrides).")

    @model_validator(mode="after")
    def _vectors_match_dim(self):
        dim = self.domain.dim
        vectors = [("effects.body_force", self.effects.body_force), ("initial.velocity", self.initial.velocity)]
        for i, b in enumerate(self.bodies):
            vectors += [(f"bodies.{i}.center", b.center), (f"bodies.{i}.velocity", b.velocity)]
            if b.angular_velocity is not None and len(b.angular_velocity) != (1 if dim == 2 else 3):
                raise ValueError(f"bodies.{i}.angular_velocity has {len(b.angular_velocity)} components; "
                                 f"domain.dim = {dim} needs {1 if dim == 2 else 3}")  # fmt: skip
        vectors.append(("effects.gravity", self.effects.gravity))
        for field, value in vectors:
            if value is not None and len(value) != dim:
                raise ValueError(f"{field} has {len(value)} components but domain.dim = {dim}")
        return self

    @model_validator(mode="after")
    def _step_fits_the_neighbour_table(self):
        if self.time.cfl_advective > self.numerics.max_displacement:
            raise ValueError(f"time.cfl_advective = {self.time.cfl_advective} exceeds numerics.max_displacement = "
                             f"{self.numerics.max_displacement}: particles could move beyond the neighbour table "
                             "in a step")  # fmt: skip
        return self

    @model_validator(mode="after")
    def _filter_band_needs_filter_and_bodies(self):
        if self.effects.filter_body_band is not None and (self.effects.filter_every is None or not self.bodies):
            raise ValueError("effects.filter_body_band needs effects.filter_every and at least one body (it masks "
                             "the filter by the bodies' level set)")
        return self

    @model_validator(mode="after")
    def _eq17_band_needs_eq17_and_bodies(self):
        if self.numerics.remesh_eq17_body_band is None:
            return self
        if not self.numerics.remesh.endswith("-eq17") or not self.bodies:
            raise ValueError("numerics.remesh_eq17_body_band masks Eq. 17's volume normalisation by the bodies' "
                             "level set: it needs numerics.remesh = 'm4p-eq17' or 'lambda42-eq17' and a body")
        if self.effects.filter_every is not None:
            raise ValueError("numerics.remesh_eq17_body_band is not combined with effects.filter_every (the filtered "
                             "finalisation applies Eq. 17 everywhere)")
        return self

    @model_validator(mode="after")
    def _moving_frame_needs_swimmer(self):
        if self.effects.moving_frame and not any(b.kind == "swimmer" for b in self.bodies):
            raise ValueError("effects.moving_frame needs a free swimmer (the domain follows it along x)")
        if self.effects.moving_frame and self.boundaries.x != "periodic":
            raise ValueError("effects.moving_frame needs boundaries.x = 'periodic'")
        return self

    @model_validator(mode="after")
    def _bodies_apart(self):
        """Two cylinders or spheres may not overlap (nearest periodic image), unless one holds the fluid inside it
        (``inside``: the other body sits in its fluid); body names are unique (one USD prim each)."""
        names = [b.name or f"{b.kind}{i}" for i, b in enumerate(self.bodies)]
        for i, name in enumerate(names):
            if name in names[:i]:
                raise ValueError(f"bodies.{i}: name '{name}' is also the name of bodies.{names.index(name)}")
        round_ = [(i, b) for i, b in enumerate(self.bodies) if b.kind in ("cylinder", "sphere") and not b.inside]
        lengths = self.domain.lengths
        for n, (i, a) in enumerate(round_):
            for j, b in round_[:n]:
                d = [abs(x - y) for x, y in zip(a.center, b.center, strict=False)]
                d = [min(x, length - x) if ax > 0 or self.boundaries.x == "periodic" else x
                     for ax, (x, length) in enumerate(zip(d, lengths, strict=False))]  # fmt: skip
                if math.hypot(*d) < 0.5 * (a.diameter + b.diameter):
                    raise ValueError(f"bodies.{i} ({a.kind}) overlaps bodies.{j} ({b.kind}): centres "
                                     f"{math.hypot(*d):.4g} apart, radii {0.5 * a.diameter:g} + {0.5 * b.diameter:g}")
        return self

    @model_validator(mode="after")
    def _bodies_fit(self):
        dim, lengths, h = self.domain.dim, self.domain.lengths, self.domain.h
        for i, b in enumerate(self.bodies):
            where = f"bodies.{i} ({b.kind})"
            if b.kind == "cylinder" and dim != 2:
                raise ValueError(f"{where}: a cylinder needs domain.dim = 2 (use a sphere in 3D)")
            if b.kind == "sphere" and dim != 3:
                raise ValueError(f"{where}: a sphere needs domain.dim = 3 (use a cylinder in 2D)")
            if b.kind == "wall":
                if b.axis >= dim:
                    raise ValueError(f"{where}: axis = {b.axis} but domain.dim = {dim}")
                if b.axis == 0 and self.boundaries.x != "periodic":
                    raise ValueError(f"{where}: a wall normal to x needs boundaries.x = 'periodic'")
                if not (0.0 <= b.position <= lengths[b.axis]):
                    raise ValueError(f"{where}: position {b.position} is outside [0, {lengths[b.axis]}]")
                continue
            if b.kind == "slab":
                if dim != 2 or len(b.periods) != 2:
                    raise ValueError(f"{where}: a slab needs domain.dim = 2 and two periods")
                if self.boundaries.x != "periodic":
                    raise ValueError(f"{where}: a slab needs boundaries.x = 'periodic'")
                spacing = 1.0 / math.hypot(b.periods[0] / lengths[0], b.periods[1] / lengths[1])
                margin = self.neighbour_reach * h
                if not (2.0 * margin < b.thickness < spacing - 2.0 * margin):
                    raise ValueError(f"{where}: thickness {b.thickness} must leave the kernel's margin {margin:.3g} "
                                     f"on both sides within the slab's period {spacing:.4g}")  # fmt: skip
                continue
            if b.kind == "swimmer":
                if len(self.bodies) != 1 or b.motion != "free":
                    raise ValueError(f"{where}: a swimmer must be the scene's only body, with motion = 'free'")
                if b.length > lengths[0] or 0.08 * b.length > lengths[1]:
                    raise ValueError(f"{where}: length {b.length} does not fit the domain {list(lengths)}")
                continue
            r = 0.5 * b.diameter
            if b.diameter < 4.0 * h:
                raise ValueError(f"{where}: diameter {b.diameter} is under 4 lattice spacings (h = {h:.4g}); "
                                 f"refine domain.cells")  # fmt: skip
            margin = 2.5 * self.numerics.kernel_width * h + 2.0 * h
            for a in range(dim):
                if b.diameter > lengths[a] - 2.0 * margin:
                    raise ValueError(f"{where}: diameter {b.diameter} does not fit the periodic length {lengths[a]} "
                                     f"of axis {a} with the kernel's margin {margin:.3g} on each side")  # fmt: skip
                open_axis = a == 0 and self.boundaries.x != "periodic"
                if open_axis and (b.center[a] - r < margin or b.center[a] + r > lengths[a] - margin):
                    raise ValueError(
                        f"{where}: the body is cut by the domain along axis {a} (center {b.center[a]}, radius {r}, "
                        f"domain [0, {lengths[a]}], margin {margin:.3g})"
                    )
        return self

    @model_validator(mode="after")
    def _interior_depth_usable(self):
        if self.numerics.ib_interior_depth == 0.0:
            return self
        if self.numerics.body_coupling == "ghost" or not self.numerics.ib_interior:
            raise ValueError("numerics.ib_interior_depth limits the direct forcing's interior forcing: it needs "
                             "numerics.body_coupling = 'direct-forcing' and numerics.ib_interior = true (the sphere "
                             "scenes set it to 0.5: add numerics.ib_interior_depth = 0)")  # fmt: skip
        for i, b in enumerate(self.bodies):
            if b.kind == "swimmer":
                raise ValueError(f"bodies.{i} (swimmer): numerics.ib_interior_depth serves rigid bodies (the "
                                 f"swimmer's enclosed particles follow its deforming midline)")  # fmt: skip
        return self

    @model_validator(mode="after")
    def _deep_density_usable(self):
        if not self.numerics.ib_deep_density:
            return self
        if self.numerics.ib_interior_depth == 0.0:
            raise ValueError("numerics.ib_deep_density serves numerics.ib_interior_depth (the band it leaves to the "
                             "surface forcing is what piles mass behind it): set a depth, or switch it off")
        for i, b in enumerate(self.bodies):
            if b.motion != "fixed":
                raise ValueError(f"bodies.{i}: numerics.ib_deep_density serves fixed bodies (a moving body's enclosed "
                                 f"particles change every step)")  # fmt: skip
        return self

    @model_validator(mode="after")
    def _retraction_usable(self):
        if self.numerics.ib_retraction == 0.0:
            return self
        if self.numerics.body_coupling == "ghost":
            raise ValueError("numerics.ib_retraction moves the direct forcing's points: the ghost coupling has none "
                             "(set it to 0, as the sphere scenes' 0.1, or numerics.body_coupling = "
                             "'direct-forcing')")  # fmt: skip
        return self

    @model_validator(mode="after")
    def _ghost_coupling_usable(self):
        if self.numerics.ghost_stress_fit != "quadratic" and self.numerics.body_coupling != "ghost":
            raise ValueError("numerics.ghost_stress_fit is the ghost coupling's traction: it needs "
                             "numerics.body_coupling = 'ghost'")  # fmt: skip
        if self.numerics.ghost_remesh_depth is not None and not self.numerics.ghost_remesh:
            raise ValueError("numerics.ghost_remesh_depth limits the ghosts that numerics.ghost_remesh carries: it "
                             "needs numerics.ghost_remesh = true")  # fmt: skip
        if self.numerics.ghost_remesh_displacement != "ghost" and not self.numerics.ghost_remesh:
            raise ValueError("numerics.ghost_remesh_displacement moves the ghosts that numerics.ghost_remesh carries: "
                             "it needs numerics.ghost_remesh = true")  # fmt: skip
        if self.numerics.ghost_remesh:
            if self.numerics.body_coupling != "ghost":
                raise ValueError("numerics.ghost_remesh hands the remeshing the ghost velocities: it needs "
                                 "numerics.body_coupling = 'ghost'")  # fmt: skip
            if not self.numerics.remesh.startswith("lambda42"):
                raise ValueError(f"numerics.ghost_remesh serves numerics.remesh = 'lambda42' or 'lambda42-eq17', "
                                 f"not {self.numerics.remesh!r} (with M4' it makes the inclined channel worse: "
                                 f"docs/method.md)")  # fmt: skip
        if self.numerics.body_coupling != "ghost":
            return self
        if not self.bodies:
            raise ValueError("numerics.body_coupling = 'ghost' needs at least one body")
        for i, b in enumerate(self.bodies):
            if b.kind in ("wall", "swimmer"):
                raise ValueError(f"bodies.{i} ({b.kind}): numerics.body_coupling = 'ghost' serves cylinders, "
                                 f"spheres and slabs (a thin wall has no inside to carry ghosts: use a slab or "
                                 f"numerics.wall_reflection; the swimmer's surface has no analytic "
                                 f"normal)")  # fmt: skip
        if self.numerics.neighbours != "lattice":
            raise ValueError("numerics.body_coupling = 'ghost' needs numerics.neighbours = 'lattice'")
        if not self.numerics.ib_interior:
            raise ValueError("numerics.body_coupling = 'ghost' needs numerics.ib_interior = true (the enclosed "
                             "particles move with the body)")  # fmt: skip
        if self.numerics.ghost_force == "control-volume":
            self._control_volume_usable()
        return self

    def _control_volume_usable(self) -> None:
        """numerics.ghost_force = 'control-volume': cylinders (2D) or spheres (3D) with the fluid outside (fixed,
        prescribed or free: the shell moves with the body), each shell clear of the other bodies, of its own periodic
        images, of the inlet and of the sponge (a moving body's where it starts)."""
        a, b = self.numerics.ghost_force_shell
        if not 1.0 < a < b:
            raise ValueError(f"numerics.ghost_force_shell = {[a, b]}: needs 1 < a < b (body radii)")
        dim = self.domain.dim
        ball = "cylinder" if dim == 2 else "sphere"
        lengths = self.domain.lengths
        bounds = self.boundaries
        for i, body in enumerate(self.bodies):
            where = f"bodies.{i} ({body.kind})"
            if body.kind != ball or body.inside:
                raise ValueError(f"{where}: numerics.ghost_force = 'control-volume' serves {ball}s with the fluid "
                                 f"outside in {dim}D")  # fmt: skip
            r = b * 0.5 * body.diameter
            for axis in range(dim):
                if 2.0 * r >= lengths[axis]:
                    raise ValueError(f"{where}: the control volume's shell (radius {r:.3g}) does not fit the "
                                     f"domain along axis {axis}")  # fmt: skip
            x = body.center[0]
            if bounds.x == "inflow-outflow" and (x - r <= 0.0 or x + r >= lengths[0] - bounds.sponge_length):
                raise ValueError(f"{where}: the control volume's shell (radius {r:.3g}) reaches the inlet or the "
                                 f"sponge")  # fmt: skip
            for j, other in enumerate(self.bodies):
                if j != i and math.dist(body.center, other.center) <= r + 0.5 * other.diameter:
                    raise ValueError(f"{where}: the control volume's shell (radius {r:.3g}) reaches bodies.{j}")

    @model_validator(mode="after")
    def _remesh_kernel_usable(self):
        """numerics.remesh = 'lambda42' (or 'lambda42-eq17') reaches 3 cells from a particle's node: what is built for
        the 2 of M4' (the gathered and tiled sums) refuses it (the inflow/outflow image layers take one more,
        image_layers)."""
        if not self.numerics.remesh.startswith("lambda42"):
            return self
        if self.numerics.remesh_sums in ("gather", "tiled"):
            raise ValueError(f"numerics.remesh = {self.numerics.remesh!r} forms its sums by the scatter only: "
                             f"numerics.remesh_sums = {self.numerics.remesh_sums!r} walks the 5^d block (gather) or "
                             f"the tile (tiled) of M4' (2 cells); use 'scatter' or 'auto'")  # fmt: skip
        return self

    @model_validator(mode="after")
    def _neighbour_tiles_usable(self):
        """numerics.neighbour_tiles: the tile holds what the 3D lattice passes read of the neighbours, and not the
        mirrored velocities of the wall reflection."""
        if self.numerics.neighbour_tiles is not True:  # "auto" takes the plain passes where the tiles do not serve
            return self
        if self.domain.dim != 3:
            raise ValueError(f"numerics.neighbour_tiles needs domain.dim = 3, got {self.domain.dim} (the tiled "
                             f"passes are 3D only)")  # fmt: skip
        if self.numerics.neighbours != "lattice":
            raise ValueError("numerics.neighbour_tiles needs numerics.neighbours = 'lattice' (the tile is a box of "
                             "the lattice and its halo)")  # fmt: skip
        if self.numerics.wall_reflection and self.effects.viscosity:
            raise ValueError("numerics.neighbour_tiles cannot go with numerics.wall_reflection: the reflected "
                             "velocity is read at the mirror node across the wall, which the tile does not hold")
        return self

    @model_validator(mode="after")
    def _neighbour_lanes_usable(self):
        """numerics.neighbour_lanes: the lanes share the offset table's entries, and replace the thread passes as the
        tiles do (one of the two)."""
        if self.numerics.neighbour_lanes is not True:  # "auto" takes a thread per particle where the lanes do not serve
            return self
        if self.numerics.neighbours != "lattice":
            raise ValueError("numerics.neighbour_lanes needs numerics.neighbours = 'lattice' (the lanes share the "
                             "offset table's entries; the hash grid has none)")  # fmt: skip
        if self.numerics.neighbour_tiles is True:
            raise ValueError("numerics.neighbour_lanes and numerics.neighbour_tiles cannot both be true: each "
                             "replaces the thread passes; choose one")  # fmt: skip
        return self

    @model_validator(mode="after")
    def _wall_reflection_usable(self):
        if not self.numerics.wall_reflection:
            return self
        walls = [(i, b) for i, b in enumerate(self.bodies) if b.kind == "wall"]
        if not walls:
            raise ValueError("numerics.wall_reflection needs at least one body of kind 'wall'")
        if self.numerics.neighbours != "lattice":
            raise ValueError("numerics.wall_reflection needs numerics.neighbours = 'lattice'")
        h = self.domain.h
        for i, b in walls:
            if b.motion != "fixed":
                raise ValueError(f"bodies.{i} (wall): numerics.wall_reflection needs fixed walls, got motion = "
                                 f"{b.motion!r}")  # fmt: skip
            nodes = b.position / h
            if abs(nodes - round(nodes)) > 1e-6:
                raise ValueError(f"bodies.{i} (wall): numerics.wall_reflection needs the wall on a lattice line "
                                 f"(position a multiple of h = {h:.6g}), got {b.position}; off the lattice lines the "
                                 f"regularised delta's first-order wall shift dominates anyway")  # fmt: skip
        return self

    @model_validator(mode="after")
    def _values_usable(self):
        """Finite vectors inside the domain, a lattice the kernels can index, finite derived quantities."""
        dim, lengths = self.domain.dim, self.domain.lengths
        vectors = [("effects.body_force", self.effects.body_force), ("initial.velocity", self.initial.velocity),
                   ("effects.gravity", getattr(self.effects, "gravity", None))]  # fmt: skip
        region = self.output.usd_region
        if region is not None:
            vectors += [("output.usd_region", region[0] + region[1])]
            if len(region[0]) != dim:
                raise ValueError(f"output.usd_region has {len(region[0])} components but domain.dim = {dim}")
        for i, b in enumerate(self.bodies):
            vectors += [(f"bodies.{i}.{k}", getattr(b, k, None)) for k in ("center", "velocity", "angular_velocity")]
            if b.center is not None and b.kind not in ("wall", "slab"):
                for a in range(dim):
                    if not (0.0 <= b.center[a] <= lengths[a]):
                        raise ValueError(f"bodies.{i}.center[{a}] = {b.center[a]} is outside the domain "
                                         f"[0, {lengths[a]}]")  # fmt: skip
        for field, value in vectors:
            if value is not None and not all(math.isfinite(c) for c in value):
                raise ValueError(f"{field} must be finite, got {list(value)}")
        if self.boundaries.x == "inflow-outflow":
            b = self.boundaries
            if not b.inflow_velocity > 0.0:
                raise ValueError(f"boundaries.inflow_velocity = {b.inflow_velocity} must be > 0 (flow enters at x = 0)")
            if b.sponge_length >= lengths[0]:
                raise ValueError(f"boundaries.sponge_length = {b.sponge_length} must be shorter than the domain "
                                 f"length {lengths[0]} along x")  # fmt: skip
        count = (self.domain.cells[0] + 2 * self.image_layers) * math.prod(self.domain.cells[1:])
        if count > MAX_PARTICLES:
            raise ValueError(f"domain.cells = {list(self.domain.cells)} gives {count} particles (with image layers), "
                             f"more than the {MAX_PARTICLES} that 32-bit particle indices reach")  # fmt: skip
        derived = {"fluid.velocity / fluid.mach (speed of sound)": self.fluid.sound_speed,
                   "fluid.velocity * fluid.length / fluid.reynolds (viscosity)": self.fluid.kinematic_viscosity,
                   **{f"the {k} time step limit": v for k, v in self.time_step_limits().items()}}  # fmt: skip
        for what, value in derived.items():
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{what} = {value} is not a positive finite number; choose fields of sensible size")
        return self

    # --- derived ---------------------------------------------------------------------------------
    @property
    def eps(self) -> float:
        """Smoothing length eps = kernel_width h [length]."""
        return self.numerics.kernel_width * self.domain.h

    @property
    def neighbour_reach(self) -> float:
        """Largest lattice offset [h] at which two particles can interact within a step: the kernel's support plus
        the largest displacement of each of the two (the neighbour table, the halo of a slab, the image layers)."""
        return QUARTIC_SUPPORT * self.numerics.kernel_width + 2.0 * self.numerics.max_displacement

    @property
    def image_layers(self) -> int:
        """Image layers at each end of x for inflow/outflow (0 if periodic): the reach plus the remeshing stencil's
        (2 cells for M4', 3 for Lambda_{4,2})."""
        if self.boundaries.x == "periodic":
            return 0
        return int(math.ceil(self.neighbour_reach)) + (3 if self.numerics.remesh.startswith("lambda42") else 2)

    @property
    def tableau(self):
        return INTEGRATORS[self.time.integrator]

    def time_step_limits(self) -> dict[str, float]:
        """Stable time steps [time] of each limit that applies to this scene."""
        h = self.domain.h
        u_max = self.max_speed
        cfl_acoustic = self.time.cfl_acoustic or DEFAULT_CFL_ACOUSTIC[self.time.integrator]
        limits = {
            "acoustic": cfl_acoustic * h / (self.fluid.sound_speed + u_max),
            "advective": self.time.cfl_advective * h / u_max,
        }
        if self.effects.viscosity:
            limits["viscous"] = self.time.cfl_viscous * h * h / self.fluid.kinematic_viscosity
        return limits

    def time_step(self, *, unsafe: bool = False) -> float:
        """The time step: ``time.dt`` if set and stable (or ``unsafe``), else the smallest limit."""
        limits = self.time_step_limits()
        if self.time.dt is None:
            return min(limits.values())
        excess = self._dt_excess()
        if excess is not None and not unsafe:
            raise SceneError(f"{excess}; lower time.dt or remove it to use the limit")
        return self.time.dt

    def _dt_excess(self) -> str | None:
        """What a fixed ``time.dt`` above the stable limit exceeds, or None."""
        if self.time.dt is None:
            return None
        name, dt_max = min(self.time_step_limits().items(), key=lambda kv: kv[1])
        if self.time.dt <= dt_max * (1.0 + 1e-12):
            return None
        return f"time.dt = {self.time.dt:.6g} exceeds the {name} limit {dt_max:.6g} ({_LIMIT_FORMULAS[name]})"

    def prescribed_speeds(self) -> dict[str, float]:
        """Speeds [length/time] the scene sets, by the field that sets them: the reference velocity U, a uniform
        initial flow, the inflow, and each body's surface speed (translation plus rotation times radius)."""
        speeds = {"fluid.velocity": self.fluid.velocity}
        if self.initial.kind == "uniform" and self.initial.velocity is not None:
            speeds["initial.velocity"] = _norm(self.initial.velocity)
        if self.boundaries.x == "inflow-outflow":
            speeds["boundaries.inflow_velocity"] = abs(self.boundaries.inflow_velocity)
        for i, b in enumerate(self.bodies):
            speed = _norm(b.velocity) if b.velocity is not None else 0.0
            omega = getattr(b, "angular_velocity", None)
            if omega is not None and b.diameter is not None:
                speed += _norm(omega) * 0.5 * b.diameter
            if speed > 0.0:
                speeds[f"bodies.{i}.velocity"] = speed
        return speeds

    @property
    def max_speed(self) -> float:
        """The largest prescribed speed [length/time] (``prescribed_speeds``): it sets the advective and acoustic
        time step limits and the flow Mach number."""
        return max(self.prescribed_speeds().values())

    def unsafe_reasons(self) -> list[str]:
        """The stability and model limits this scene exceeds, each naming the field and the limit.

        A :class:`warp_rsph.Simulation` refuses such a scene before the first step unless ``unsafe=True``
        (``warp-rsph run --unsafe``), which runs it with a warning per reason. The limits:

        * flow Mach number (largest prescribed speed / c0) <= MAX_MACH = 0.5: the weakly compressible model's
          density error grows as Mach^2 and its pressure waves steepen;
        * a fixed ``time.dt`` within the acoustic, advective and viscous limits.

        Limits that only show in long runs are warnings instead (``stability_warnings``).
        """
        reasons = []
        field, speed = max(self.prescribed_speeds().items(), key=lambda kv: kv[1])
        c0 = self.fluid.sound_speed
        if speed / c0 > MAX_MACH:
            if field == "fluid.velocity":
                reasons.append(f"fluid.mach = {self.fluid.mach:g} exceeds {MAX_MACH}, the limit of the weakly "
                               f"compressible model")  # fmt: skip
            else:
                reasons.append(f"{field}: speed {speed:.4g} / c0 {c0:.4g} is a flow Mach number of {speed / c0:.3g}, "
                               f"above {MAX_MACH}, the limit of the weakly compressible model (c0 = fluid.velocity "
                               f"/ fluid.mach: raise fluid.velocity or lower fluid.mach)")  # fmt: skip
        excess = self._dt_excess()
        if excess is not None:
            reasons.append(excess)
        return reasons

    def stability_warnings(self) -> list[str]:
        """Known instabilities that grow over long runs (a Simulation warns with a StabilityWarning, and runs).

        Plain M4' remeshing (``numerics.remesh = "m4p"``) amplifies acoustic modes unless viscosity damps them:
        2D Taylor-Green runs blew up where the acoustic cell Reynolds number c0 h / nu was 90-125 (16^2 and 32^2,
        after 1.5-12 time units) or infinite (inviscid, t ~ 1) and stayed bounded for 2e4 steps where it was at most
        M4P_MAX_ACOUSTIC_CELL_RE = 62.5. Plain Lambda_{4,2} (``"lambda42"``) is bounded to 25
        (LAMBDA42_MAX_ACOUSTIC_CELL_RE) and grew or blew up from 37.5 (16^2). Without viscosity the Eq. 17 variant
        lasts longer but blew up too (16^2, t ~ 10). The 2D ghost coupling blew up the cylinder at Re 100 on coarse
        lattices: it warns above U h / nu = GHOST_MAX_CELL_RE (GHOST_LAMBDA42_MAX_CELL_RE with Lambda_{4,2},
        GHOST_REMESH_MAX_CELL_RE with numerics.ghost_remesh). See docs/stability.md.
        """
        found = []
        limits = {"m4p": M4P_MAX_ACOUSTIC_CELL_RE, "lambda42": LAMBDA42_MAX_ACOUSTIC_CELL_RE}
        plain = self.numerics.remesh in limits  # the plain finalisation
        if not self.effects.viscosity and not plain:
            found.append("effects.viscosity = false: nothing damps the acoustic modes of remeshing; an inviscid "
                         "Taylor-Green vortex gains energy (5e-4 per unit time at 32^2, numerics.remesh = 'm4p-eq17') "
                         "and blew up at t ~ 10 at 16^2")  # fmt: skip
        if plain:
            nu = self.fluid.kinematic_viscosity if self.effects.viscosity else 0.0
            re_c = self.fluid.sound_speed * self.domain.h / nu if nu > 0.0 else math.inf
            limit = limits[self.numerics.remesh]
            if re_c > limit:
                found.append(f"numerics.remesh = {self.numerics.remesh!r} at an acoustic cell Reynolds number c0 h "
                             f"/ nu = {re_c:.4g} "
                             f"(above {limit}) amplifies acoustic modes and blows up in long "
                             f"runs; use numerics.remesh = '{self.numerics.remesh}-eq17', a finer lattice or more "
                             f"viscosity")  # fmt: skip
        if self.numerics.body_coupling == "ghost" and self.domain.dim == 3 and self.bodies:
            found.append("numerics.body_coupling = 'ghost' in 3D blew up Stokes flow through a cubic array of "
                         "spheres (d = 8 h, Re 1, Mach 0.02; benchmarks/sphere_array.py) at t = 1.37 with Eq. 17 "
                         "remeshing (at 1.26 with numerics.second_order_coupling; plain M4' held), and its "
                         "surface force exceeded the momentum bound there by 3.9% at d = 10 h; it ran the sphere "
                         "at Re 100 and the falling sphere to t = 20 (docs/method.md, 'The ghost coupling in 3D')")
            if self.numerics.ghost_remesh:
                found.append("numerics.ghost_remesh in 3D blew up the fixed sphere at Re 100 at d = 8 h (t = 5.0-8.6, "
                             "with or without numerics.remesh_eq17_body_band) and 12 h (t = 6.7, with it), the "
                             "fastest particles 2-2.6 h inside the surface; without the carried ghosts the d = 8 h "
                             "runs held, and displaced by the body (numerics.ghost_remesh_displacement = 'body') "
                             "they held a small CPU sphere at d = 8 h to t = 7 and the fixed sphere at Re 100 at "
                             "d = 8 h and 12 h to t = 20, with a control-volume drag 28% and 12% below the "
                             "reference's (docs/method.md, 'The ghost coupling in 3D')")
        if self.numerics.body_coupling == "ghost" and self.domain.dim == 2 and self.bodies:
            re_h = self.fluid.velocity * self.domain.h / self.fluid.kinematic_viscosity
            if self.numerics.ghost_remesh and self.numerics.ghost_remesh_displacement == "ghost":
                limit, what = (GHOST_REMESH_MAX_CELL_RE, "with numerics.ghost_remesh blew up in 5 of 8 ramped runs "
                               "at 10-14.3 (d = 7-10 h) and started impulsively at 11.1 (d = 9 h), and held every run "
                               "at 9.1 and below (d = 11-16 h)")  # fmt: skip
            elif self.numerics.remesh.startswith("lambda42"):
                limit, what = (GHOST_LAMBDA42_MAX_CELL_RE, "with Lambda_{4,2} remeshing (measured with "
                               "'lambda42-eq17'), and so with numerics.ghost_remesh_displacement = 'body', blew up in "
                               "2 of 4 ramped runs at 12.5-14.3 (d = 7-8 h, the centre off the nodes), and held every "
                               "run at 11.1 and below (d = 9-11 h)")  # fmt: skip
            else:
                limit, what = (GHOST_MAX_CELL_RE, "blew up in 2 of 3 runs at 16.7 (d = 6 h: t = 1.9 started "
                               "impulsively, t = 4.8 ramped; the third broke its speed and density bounds), and held "
                               "every run at 14.3 and below (d = 7-12 h)")  # fmt: skip
            if re_h > limit * (1.0 + 1e-9):  # the limits are the measured lattices' own values
                found.append(f"numerics.body_coupling = 'ghost' at a cell Reynolds number U h / nu = {re_h:.3g} "
                             f"(above {limit:.3g}): the cylinder at Re 100 (8 d x 4 d, Mach 0.1, RK4) {what}; use a "
                             f"finer lattice (docs/stability.md, 'The ghost coupling on coarse lattices')")
        if self.time.integrator == "euler" and self.bodies:
            found.append("time.integrator = 'euler' with a body blew up the cylinder at Re 40 (12 d x 6 d, d = 8 h, "
                         "Mach 0.1, the ghost coupling) at t = 10.2 with M4' remeshing and at t = 9.8 with "
                         "Lambda_{4,2}, where RK4 ran it to t = 20; it ran the Galilean pair to t = 1-2 "
                         "(docs/method.md, 'The wall vorticity')")
        return found

    def replace(self, **overrides: Any) -> "Scene":
        """A copy with dotted-key overrides, e.g. ``scene.replace(**{"domain.cells": [32, 32]})``."""
        data = self.model_dump()
        for key, value in overrides.items():
            if len(key) > 200:
                raise SceneError(f"unknown scene key '{key[:40]}...' ({len(key):,} characters)")
            _set_dotted(data, key, value)
        return scene_from_dict(data)


_LIMIT_FORMULAS = {
    "acoustic": "time.cfl_acoustic h / (c0 + U)",
    "advective": "time.cfl_advective h / U",
    "viscous": "time.cfl_viscous h^2 / nu",
}


def _norm(v) -> float:
    return math.sqrt(sum(float(c) * float(c) for c in v))


def _set_dotted(data: dict, key: str, value: Any) -> None:
    """Set ``data[a][b]... = value`` for the key ``a.b...``; an integer part indexes a list (``bodies.0.center``)."""
    parts = key.split(".")
    node = data
    for part in parts[:-1]:
        if isinstance(node, list | tuple):
            if not part.isdigit() or int(part) >= len(node):
                raise SceneError(f"unknown scene key '{key}': no entry {part} in a list of {len(node)}")
            node = node[int(part)]
        elif isinstance(node.get(part), dict | list | tuple):
            node = node[part]
        else:
            raise SceneError(f"unknown scene key '{key}'")
    if not isinstance(node, dict) or parts[-1] not in node:
        raise SceneError(f"unknown scene key '{key}'")
    node[parts[-1]] = value


def _format_validation_error(err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(str(x) for x in e["loc"]) or "<scene>"
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        lines.append(f"{loc}: {msg}")
    return "invalid scene: " + "; ".join(lines)


def scene_from_dict(data: dict) -> Scene:
    """Validate a scene given as nested dicts; raises SceneError naming every bad key."""
    try:
        return Scene.model_validate(data)
    except ValidationError as err:
        raise SceneError(_format_validation_error(err)) from None


def load_scene(source: str | Path) -> Scene:
    """Load a scene from a TOML file, or a built-in scene by name (see ``builtin_scenes()``)."""
    path = Path(source)
    try:
        exists = path.exists()
    except (OSError, ValueError):  # e.g. a name with a NUL byte, or too long for the file system
        exists = False
    if not exists:
        if str(source) in builtin_scenes():
            return scene_from_dict(tomllib.loads(_builtin_text(str(source))))
        raise SceneError(f"scene '{source}' is neither a file nor a built-in scene ({', '.join(builtin_scenes())})")
    if path.is_dir():
        raise SceneError(f"{path} is a folder, not a scene TOML file")
    if not path.is_file():
        raise SceneError(f"{path} is not a regular file (a pipe or device), not a scene TOML file")
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_SCENE_BYTES + 1)
        if len(raw) > MAX_SCENE_BYTES:
            raise SceneError(f"{path}: more than {MAX_SCENE_BYTES:,} bytes, too large for a scene TOML file")
        data = tomllib.loads(raw.decode("utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"{path}: not valid TOML: {err}") from None
    except UnicodeDecodeError as err:
        raise SceneError(f"{path}: not valid TOML: not UTF-8 text ({err.reason} at byte {err.start})") from None
    except RecursionError:
        raise SceneError(f"{path}: not valid TOML: nested too deeply") from None
    except OSError as err:
        raise SceneError(f"{path}: cannot be read: {err.strerror}") from None
    return scene_from_dict(data)


MAX_SCENE_BYTES = 1 << 20  # a scene file is a few hundred bytes; anything near this is not one
MAX_OVERRIDE = 10_000  # characters of one --set key=value


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``key=value`` with a TOML value (``domain.cells=[32,32]``, ``time.integrator=rk4``);
    ``none`` clears an optional field (``time.dt=none``)."""
    if "=" not in text:
        raise SceneError(f"override '{text[:80]}' is not of the form key=value")
    if "\n" in text or "\r" in text:
        raise SceneError(f"override '{text[:80]!r}' holds a line break: give one key=value per --set")
    if len(text) > MAX_OVERRIDE:
        raise SceneError(f"override '{text[:40]}...' is {len(text):,} characters long (at most {MAX_OVERRIDE:,})")
    key, raw = text.split("=", 1)
    key = key.strip()
    if raw.strip().lower() in ("none", "null"):
        return key, None
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word is a string
    return key, value


def builtin_scenes() -> list[str]:
    files = resources.files("warp_rsph") / "scenes"
    return sorted(p.name[: -len(".toml")] for p in files.iterdir() if p.name.endswith(".toml"))


def _builtin_text(name: str) -> str:
    return (resources.files("warp_rsph") / "scenes" / f"{name}.toml").read_text()
