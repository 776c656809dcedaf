"""docs/user-guide.md agrees with the scene schema and the command line it documents."""

import re
import tomllib
from pathlib import Path

from warp_rsph import scene as scene_module
from warp_rsph.cli import build_parser
from warp_rsph.user_guide import REGENERATE, guide_text, key_table, split_unit

GUIDE = Path(__file__).resolve().parent.parent / "docs" / "user-guide.md"


def _models():
    s = scene_module
    return {"": s.Scene, "domain.": s.Domain, "fluid.": s.Fluid, "initial.": s.Initial, "effects.": s.Effects,
            "time.": s.Time, "numerics.": s.Numerics, "output.": s.Output, "boundaries.": s.Boundaries,
            "bodies.N.": s.Body}  # fmt: skip


def test_guide_is_generated_from_the_code():
    current = GUIDE.read_text(encoding="utf-8")
    assert guide_text(current) == current, (
        f"{GUIDE} differs from what warp_rsph/scene.py and warp_rsph/cli.py say; regenerate it with {REGENERATE}"
    )


def test_every_scene_key_is_described():
    sections = {field.annotation for field in scene_module.Scene.model_fields.values()}
    missing = [f"{prefix}{name}" for prefix, model in _models().items() for name, field in model.model_fields.items()
               if field.annotation not in sections and not field.description]  # fmt: skip
    assert not missing, f"scene keys without Field(description=...): {missing}"


def test_defaults_in_the_guide_read_back_as_the_schema_defaults():
    """Each default the guide prints, read as TOML, is the schema's default of that key."""
    text = GUIDE.read_text(encoding="utf-8")
    defaults = scene_module.Scene().model_dump(mode="json")
    checked = 0
    for prefix, model in _models().items():
        if prefix in ("", "bodies.N."):
            continue
        section = defaults[prefix.rstrip(".")]
        for name in model.model_fields:
            row = next(line for line in text.splitlines() if line.startswith(f"| `{prefix}{name}` |"))
            default = row.split(" | ")[3].strip("`")
            if default == "none":
                assert section[name] is None, f"{prefix}{name}: the guide says none, the schema {section[name]!r}"
                continue
            value = tomllib.loads(f"v = {default}")["v"]
            assert value == section[name], f"{prefix}{name}: the guide says {default}, the schema {section[name]!r}"
            checked += 1
    assert checked > 40


def test_units_are_split_from_descriptions():
    assert split_unit("Box size per axis. [length]") == ("Box size per axis.", "length")
    assert split_unit("dt <= cfl_viscous h^2 / nu.") == ("dt <= cfl_viscous h^2 / nu.", "")
    rows = key_table(scene_module.Fluid.model_fields, "fluid.")
    velocity = next(r for r in rows if r.startswith("| `fluid.velocity`"))
    assert "| length/time |" in velocity and "| > 0 |" in velocity


def test_every_command_line_option_is_in_the_guide():
    text = GUIDE.read_text(encoding="utf-8")
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        section = text.split(f"### `warp-rsph {name}`", 1)[1].split("### ", 1)[0]
        for action in p._actions:
            for option in action.option_strings:
                if option not in ("-h", "--help"):
                    assert re.search(rf"[` ]{re.escape(option)}[ ,`]", section), f"warp-rsph {name} {option}"
