"""warp-rsph: remeshed SPH with an immersed boundary (Hieber & Koumoutsakos 2008) on NVIDIA Warp."""

import os as _os

# In a source checkout kernels/ sits beside warp_rsph/ (pyproject maps it to warp_rsph.kernels when
# installed); make ``warp_rsph.kernels`` importable there too.
_here = _os.path.dirname(__file__)
if not _os.path.isdir(_os.path.join(_here, "kernels")):
    __path__.append(_os.path.dirname(_here))  # noqa: F821 - package __path__

from .scene import Scene, SceneError, builtin_scenes, load_scene, parse_override, scene_from_dict  # noqa: E402
from .simulation import Simulation, taylor_green_error, taylor_green_fields  # noqa: E402
from .solver import Solver  # noqa: E402
from .state import Lattice, ParticleState  # noqa: E402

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
