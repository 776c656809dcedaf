"""warp-rsph: remeshed SPH with an immersed boundary (Hieber & Koumoutsakos 2008) on NVIDIA Warp."""

import os as _os

# In a source checkout kernels/ sits beside warp_rsph/ (pyproject maps it to warp_rsph.kernels when
# installed); make ``warp_rsph.kernels`` importable there too.
_here = _os.path.dirname(__file__)
if not _os.path.isdir(_os.path.join(_here, "kernels")):
    __path__.append(_os.path.dirname(_here))  # noqa: F821 - package __path__

# The public names load their modules (and Warp) on first use, so that ``import warp_rsph.cli`` is quick and a
# Ctrl-C while the command line starts is its one-line "interrupted", not a traceback from inside an import.
_EXPORTS = {
    "Lattice": "state",
    "ParticleState": "state",
    "Scene": "scene",
    "SceneError": "scene",
    "Simulation": "simulation",
    "Solver": "solver",
    "builtin_scenes": "scene",
    "load_scene": "scene",
    "parse_override": "scene",
    "scene_from_dict": "scene",
    "taylor_green_error": "simulation",
    "taylor_green_fields": "simulation",
}


def __getattr__(name: str):
    import importlib

    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    try:  # a submodule, e.g. warp_rsph.scene after a plain ``import warp_rsph``
        return importlib.import_module(f".{name}", __name__)
    except ModuleNotFoundError as err:
        if err.name != f"{__name__}.{name}":
            raise
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])


__version__ = "0.1.0"

__all__ = [
    "Lattice",
    "ParticleState",
    "Scene",
    "SceneError",
    "Simulation",
    "Solver",
    "builtin_scenes",
    "load_scene",
    "parse_override",
    "scene_from_dict",
    "taylor_green_error",
    "taylor_green_fields",
]
