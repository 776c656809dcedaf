"""docs/architecture.md names only files, classes and functions that exist."""

import importlib
import inspect
import re
import typing
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "architecture.md"
CLASSES = {"Solver": "solver", "Simulation": "simulation", "ImmersedBodies": "bodies", "OpenBoundaryX": "boundaries",
           "ParticleState": "state", "Outputs": "outputs", "GatheredOutputs": "outputs", "Guard": "guard",
           "BodyMotion": "rigid", "RigidBodies": "rigid", "SwimmerMotion": "swimmer_motion", "Scene": "scene",
           "Body": "scene", "MomentumTerms": "kernels.sph", "Partition": "distributed"}  # fmt: skip


def is_scene_key(dotted: str) -> bool:
    """``effects.viscosity``, ``bodies.N.motion``: a key of the scene schema."""
    from warp_rsph.scene import Scene

    model = Scene
    for part in dotted.split("."):
        if part == "N" and model is not Scene:
            continue
        field = model.model_fields.get(part) if isinstance(model, type) else None
        if field is None:
            return False
        args = typing.get_args(field.annotation)
        model = args[0] if args and part == "bodies" else field.annotation
    return True


def resolves(dotted: str) -> bool:
    """A dotted name of the document is ``Class.attr`` (an attribute, a pydantic field, or set on ``self``),
    ``module.attr``, or a scene key."""
    if is_scene_key(dotted):
        return True
    head, *rest = dotted.split(".")
    try:
        if head in CLASSES:
            obj = getattr(importlib.import_module(f"warp_rsph.{CLASSES[head]}"), head)
        else:
            obj = importlib.import_module(f"warp_rsph.{head}")
        for part in rest:
            if hasattr(obj, part):
                obj = getattr(obj, part)
            elif part in getattr(obj, "model_fields", {}) or (
                inspect.isclass(obj) and re.search(rf"self\.{part}\b[^=\n]*=", inspect.getsource(obj))):
                return True
            else:
                return False
    except ImportError:
        return False
    return True


def test_files_named_exist():
    paths = set(re.findall(r"`([\w/]+\.(?:py|md))`", DOC.read_text()))
    assert len(paths) > 30
    missing = [p for p in paths if not any((base / p).exists() for base in (ROOT, ROOT / "warp_rsph", ROOT / "docs"))]
    assert missing == []


def test_functions_named_in_their_files_exist():
    """`kernels/x.py` `name` and `warp_rsph/x.py` `name` pairs: the file defines the name."""
    text = DOC.read_text()
    pairs = re.findall(r"`((?:warp_rsph|kernels|io)/\w+\.py)` `(\w+)`", text)
    pairs += re.findall(r"((?:kernels|io)/\w+\.py) (\w+)\b", text)
    assert len(pairs) > 6
    missing = []
    for path, name in pairs:
        file = ROOT / path if (ROOT / path).exists() else ROOT / "warp_rsph" / path
        if not re.search(rf"(def|class) {name}\b|^{name} = ", file.read_text(), re.MULTILINE):
            missing.append(f"{path} {name}")
    assert missing == []


def test_dotted_names_resolve():
    modules = {p.stem for p in (ROOT / "warp_rsph").glob("*.py")}
    names = set(re.findall(r"`([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+)(?:\(\))?`", DOC.read_text()))
    ours = [n for n in names if (n.split(".")[0] in CLASSES or n.split(".")[0] in modules)
            and not re.search(r"\.(py|md|h5)$", n)]  # fmt: skip
    assert len(ours) > 25
    missing = sorted(n for n in ours if not resolves(n))
    assert missing == [], f"docs/architecture.md names what the code no longer has: {missing}"
