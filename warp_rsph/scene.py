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
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .kernels.integrate import INTEGRATORS


class SceneError(ValueError):
    """A scene that cannot run; the message names the field and the limit."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


class Domain(_Model):
    """Periodic box [0, length) of ``cells`` lattice nodes per axis (one particle per node)."""

    dim: Literal[2, 3] = 2
    cells: tuple[int, ...] = (64, 64)
    length: tuple[float, ...] | None = None  # default 1 per axis

    @field_validator("cells")
    @classmethod
    def _cells_positive(cls, v):
        if any(c < 4 for c in v):
            raise ValueError(f"every entry must be >= 4 lattice nodes, got {list(v)}")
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

    density: float = Field(1.0, gt=0.0, allow_inf_nan=False)
    reynolds: float = Field(100.0, gt=0.0, allow_inf_nan=False)
    mach: float = Field(0.05, gt=0.0, le=1.0, allow_inf_nan=False)
    velocity: float = Field(1.0, gt=0.0, allow_inf_nan=False)  # reference velocity U
    length: float = Field(1.0, gt=0.0, allow_inf_nan=False)  # reference length L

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

    kind: Literal["taylor-green", "uniform", "rest"] = "taylor-green"
    velocity: tuple[float, ...] | None = None  # for kind = "uniform"

    @model_validator(mode="after")
    def _uniform_needs_velocity(self):
        if self.kind == "uniform" and self.velocity is None:
            raise ValueError("kind = 'uniform' needs initial.velocity")
        return self


class Effects(_Model):
    """Physics switched on for this scene; an effect that is off costs nothing."""

    viscosity: bool = True
    body_force: tuple[float, ...] | None = None  # constant acceleration [length/time^2]
    ghost_density: bool = True  # with bodies: particles inside near the surface take their fluid neighbours' density
    filter_every: int | None = Field(None, ge=1)  # steps between (1/4, 1/2, 1/4) filters of mass and momentum
    filter_momentum: bool = True  # false: the filter smooths the density (pressure) only
    filter_order: Literal[2, 4] = 2  # 2: (1/4, 1/2, 1/4) as in the paper; 4: (-1, 4, 10, 4, -1)/16


class Body(_Model):
    """An immersed body, enforced by direct forcing at boundary points on its surface (paper Eq. 20-25).

    ``cylinder`` (2D) and ``sphere`` (3D): ``center`` and ``diameter``; ``wall``: the plane x_axis = position,
    an infinitely thin no-slip wall (fluid on both sides). ``velocity``: prescribed translation (default: at rest).
    """

    kind: Literal["cylinder", "sphere", "wall"]
    name: str | None = None
    center: tuple[float, ...] | None = None
    diameter: float | None = Field(None, gt=0.0, allow_inf_nan=False)
    axis: int = Field(1, ge=0, le=2)  # wall normal axis
    position: float = Field(0.0, allow_inf_nan=False)  # wall coordinate along its axis
    velocity: tuple[float, ...] | None = None

    @model_validator(mode="after")
    def _geometry_given(self):
        if self.kind in ("cylinder", "sphere") and (self.center is None or self.diameter is None):
            raise ValueError(f"a {self.kind} needs center and diameter")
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

    x: Literal["periodic", "inflow-outflow"] = "periodic"
    inflow_velocity: float = Field(1.0, allow_inf_nan=False)
    ramp_time: float = Field(0.0, ge=0.0, allow_inf_nan=False)
    perturbation: float = Field(0.0, ge=0.0, le=1.0)
    perturbation_period: float = Field(1.0, gt=0.0)
    perturbation_until: float = Field(0.0, ge=0.0)
    sponge_length: float = Field(0.0, ge=0.0, allow_inf_nan=False)  # absorbing layer before the outflow [length]
    sponge_strength: float = Field(5.0, ge=0.0, allow_inf_nan=False)  # its largest damping rate sigma [1/time]


class Time(_Model):
    t_end: float = Field(0.2, gt=0.0, allow_inf_nan=False)
    dt: float | None = Field(None, gt=0.0, allow_inf_nan=False)  # None: from the stability limits
    integrator: Literal["euler", "rk2", "rk4"] = "rk2"
    cfl_acoustic: float | None = Field(None, gt=0.0, le=2.0)  # None: DEFAULT_CFL_ACOUSTIC[integrator]
    cfl_viscous: float = Field(0.125, gt=0.0, le=1.0)
    cfl_advective: float = Field(0.1, gt=0.0, le=0.5)


DEFAULT_CFL_ACOUSTIC = {"euler": 0.1, "rk2": 0.25, "rk4": 0.4}
"""Acoustic CFL numbers that stayed stable in a 2D Taylor-Green vortex at Re = 100 up to t = 1 (32^2):
midpoint RK2 amplifies imaginary eigenvalues (|1 + iz - z^2/2| > 1) and grew visibly at 0.5; RK4 diverged at 0.7."""


class Numerics(_Model):
    kernel_width: float = Field(1.0, ge=0.5, le=3.0)  # eps / h
    remesh: Literal["m4p", "m4p-eq17"] = "m4p-eq17"  # see docs/method.md: plain m4p needs viscosity or a filter
    precision: Literal["float32", "float64"] | None = None  # None: float64 on CPU, float32 on CUDA
    neighbours: Literal["lattice", "hashgrid"] = "lattice"
    max_displacement: float = Field(0.1, gt=0.0, le=0.5)  # in h; sizes the lattice offset table
    ib_iterations: int = Field(2, ge=1, le=10)  # direct-forcing passes per stage (multi-direct forcing)
    ib_interior: bool = True  # also force the particles enclosed by a body (phi < 0) to its velocity


class Output(_Model):
    """What a run writes into its output folder, and how often (in steps); None switches an output off.

    ``fields_every``: HDF5 field frames (``fields.h5`` + ``fields.xdmf``), also written at step 0 and at the end.
    ``usd_every``: USD frames (``stage.usda``) of every ``usd_stride``-th particle (lattice order) inside
    ``usd_region`` ([[lo...], [hi...]], an axis-aligned box; None: the whole domain), coloured by ``usd_color``
    mapped onto [0, ``usd_color_range``] (speed) or [-range, range] (vorticity); None: the first frame's max.
    ``checkpoint_every``: checkpoints (``checkpoints/``); one is always written at the end and on Ctrl-C, and
    the newest ``checkpoint_keep`` are kept.
    """

    diagnostics_every: int = Field(10, ge=1)  # steps
    fields_every: int | None = Field(100, ge=1)  # steps between HDF5 field frames; None: no fields
    usd_every: int | None = Field(None, ge=1)  # steps between USD frames; None: no USD
    usd_stride: int = Field(1, ge=1)  # every k-th particle in lattice order
    usd_region: tuple[tuple[float, ...], tuple[float, ...]] | None = None  # [[lo...], [hi...]] [length]
    usd_color: Literal["speed", "vorticity"] = "speed"
    usd_color_range: float | None = Field(None, gt=0.0, allow_inf_nan=False)
    checkpoint_every: int | None = Field(None, ge=1)  # steps between checkpoints; None: at the end only
    checkpoint_keep: int = Field(2, ge=1)  # newest checkpoints kept on disk

    @field_validator("usd_region")
    @classmethod
    def _region_ordered(cls, v):
        if v is not None and (len(v[0]) != len(v[1]) or any(not lo < hi for lo, hi in zip(*v, strict=True))):
            raise ValueError(f"must be [[lo...], [hi...]] with lo < hi on every axis, got {[list(c) for c in v]}")
        return v


class Scene(_Model):
    name: str = "scene"
    domain: Domain = Domain()
    fluid: Fluid = Fluid()
    initial: Initial = Initial()
    effects: Effects = Effects()
    time: Time = Time()
    numerics: Numerics = Numerics()
    output: Output = Output()
    boundaries: Boundaries = Boundaries()
    bodies: tuple[Body, ...] = ()

    @model_validator(mode="after")
    def _vectors_match_dim(self):
        dim = self.domain.dim
        vectors = [("effects.body_force", self.effects.body_force), ("initial.velocity", self.initial.velocity)]
        for i, b in enumerate(self.bodies):
            vectors += [(f"bodies.{i}.center", b.center), (f"bodies.{i}.velocity", b.velocity)]
        for field, value in vectors:
            if value is not None and len(value) != dim:
                raise ValueError(f"{field} has {len(value)} components but domain.dim = {dim}")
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

    # --- derived ---------------------------------------------------------------------------------
    @property
    def eps(self) -> float:
        """Smoothing length eps = kernel_width h [length]."""
        return self.numerics.kernel_width * self.domain.h

    @property
    def neighbour_reach(self) -> float:
        """Largest lattice offset [h] at which two particles can interact within a step."""
        return 2.5 * self.numerics.kernel_width + 2.0 * self.numerics.max_displacement

    @property
    def image_layers(self) -> int:
        """Image layers at each end of x for inflow/outflow (0 if periodic): the reach plus the M4' stencil."""
        if self.boundaries.x == "periodic":
            return 0
        return int(math.ceil(self.neighbour_reach)) + 2

    @property
    def tableau(self):
        return INTEGRATORS[self.time.integrator]

    def time_step_limits(self) -> dict[str, float]:
        """Stable time steps [time] of each limit that applies to this scene."""
        h = self.domain.h
        u_max = self.fluid.velocity
        if self.initial.kind == "uniform":
            u_max = max(u_max, math.sqrt(sum(c * c for c in self.initial.velocity)))
        cfl_acoustic = self.time.cfl_acoustic or DEFAULT_CFL_ACOUSTIC[self.time.integrator]
        limits = {
            "acoustic": cfl_acoustic * h / (self.fluid.sound_speed + u_max),
            "advective": self.time.cfl_advective * h / u_max,
        }
        if self.effects.viscosity:
            limits["viscous"] = self.time.cfl_viscous * h * h / self.fluid.kinematic_viscosity
        return limits

    def time_step(self) -> float:
        """The time step: ``time.dt`` if set and stable, else the smallest limit."""
        limits = self.time_step_limits()
        name, dt_max = min(limits.items(), key=lambda kv: kv[1])
        if self.time.dt is None:
            return dt_max
        if self.time.dt > dt_max * (1.0 + 1e-12):
            raise SceneError(
                f"time.dt = {self.time.dt:.6g} exceeds the {name} limit {dt_max:.6g} "
                f"({_LIMIT_FORMULAS[name]}); lower time.dt or remove it to use the limit"
            )
        return self.time.dt

    def replace(self, **overrides: Any) -> "Scene":
        """A copy with dotted-key overrides, e.g. ``scene.replace(**{"domain.cells": [32, 32]})``."""
        data = self.model_dump()
        for key, value in overrides.items():
            _set_dotted(data, key, value)
        return scene_from_dict(data)


_LIMIT_FORMULAS = {
    "acoustic": "time.cfl_acoustic h / (c0 + U)",
    "advective": "time.cfl_advective h / U",
    "viscous": "time.cfl_viscous h^2 / nu",
}


def _set_dotted(data: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    node = data
    for part in parts[:-1]:
        if not isinstance(node.get(part), dict):
            raise SceneError(f"unknown scene key '{key}'")
        node = node[part]
    if parts[-1] not in node:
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
    if not path.exists():
        if str(source) in builtin_scenes():
            return scene_from_dict(tomllib.loads(_builtin_text(str(source))))
        raise SceneError(f"scene '{source}' is neither a file nor a built-in scene ({', '.join(builtin_scenes())})")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"{path}: not valid TOML: {err}") from None
    return scene_from_dict(data)


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``key=value`` with a TOML value (``domain.cells=[32,32]``, ``time.integrator=rk4``);
    ``none`` clears an optional field (``time.dt=none``)."""
    if "=" not in text:
        raise SceneError(f"override '{text}' is not of the form key=value")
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
