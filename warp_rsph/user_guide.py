"""The generated parts of docs/user-guide.md: the built-in scenes, every scene key, every command-line option.

Each key's type, allowed range and default come from its annotation and ``Field`` in ``warp_rsph/scene.py``; its
meaning and unit from ``Field(description=...)``, where a trailing ``[unit]`` is the unit. The command-line
options come from ``warp_rsph.cli.build_parser``. A test fails when docs/user-guide.md and this module's output
differ; regenerate the guide with ``python -m warp_rsph.user_guide --write``.

    python -m warp_rsph.user_guide              # the generated parts, markdown, on stdout
    python -m warp_rsph.user_guide --write      # replace the generated parts of docs/user-guide.md
    python -m warp_rsph.user_guide --check      # exit 1 when docs/user-guide.md is out of date
"""

import argparse
import inspect
import re
import sys
import types
import typing
from collections.abc import Callable
from importlib import resources
from pathlib import Path

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from . import scene as scene_module

GUIDE = Path(__file__).resolve().parent.parent / "docs" / "user-guide.md"
REGENERATE = "python -m warp_rsph.user_guide --write"

_UNIT = re.compile(r"\s*\[([^\[\]]+)\]\s*$")


def begin_marker(part: str) -> str:
    return f"<!-- generated part '{part}': {REGENERATE} rewrites it; edit warp_rsph/scene.py or cli.py instead -->"


def end_marker(part: str) -> str:
    return f"<!-- end of generated part '{part}' -->"


# --- the scene reference ---------------------------------------------------------------------------------------
def split_unit(description: str) -> tuple[str, str]:
    """``"What it does. [length]"`` -> ``("What it does.", "length")``; no trailing bracket: no unit."""
    match = _UNIT.search(description)
    if match is None:
        return description.strip(), ""
    return description[: match.start()].strip(), match.group(1)


def _is_model(annotation) -> bool:
    return isinstance(annotation, type) and issubclass(annotation, BaseModel)


def type_name(annotation) -> str:
    """A scene key's type as a user writes it in TOML."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Literal:
        return " \\| ".join(f'`"{a}"`' if isinstance(a, str) else f"`{a}`" for a in args)
    if origin in (typing.Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        inner = " or ".join(type_name(a) for a in rest)
        return f"{inner}, optional" if len(rest) < len(args) else inner
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list of {type_name(args[0])}"
        return "[" + ", ".join(type_name(a) for a in args) + "]"
    if _is_model(annotation):
        return "table"
    return {bool: "bool", int: "int", float: "float", str: "string"}.get(annotation, getattr(annotation, "__name__",
                                                                                             str(annotation)))


def value_text(value) -> str:
    """A default as TOML would spell it."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, tuple | list):
        return "[" + ", ".join(value_text(v) for v in value) + "]"
    return repr(value)


def range_text(field: FieldInfo) -> str:
    """The bounds a value must keep (``Field(gt=..., ge=..., lt=..., le=...)``)."""
    parts = []
    for item in field.metadata:
        for attr, sign in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
            bound = getattr(item, attr, None)
            if bound is not None:
                parts.append(f"{sign} {bound:g}")
    return ", ".join(parts)


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def key_table(fields: dict[str, FieldInfo], prefix: str) -> list[str]:
    """A markdown table of ``fields``, one row per key, keys spelt ``prefix + name``."""
    rows = ["| key | type | unit | default | range | what it does |", "|---|---|---|---|---|---|"]
    for name, field in fields.items():
        text, unit = split_unit(field.description or "")
        default = "required" if field.is_required() else f"`{value_text(field.default)}`"
        cells = [f"`{prefix}{name}`", type_name(field.annotation), _cell(unit), default, range_text(field), _cell(text)]
        rows.append("| " + " | ".join(cells) + " |")
    return rows


def _docstring(model: type) -> str:
    """The first paragraph of a model's docstring, on one line, in markdown."""
    doc = inspect.getdoc(model) or ""
    return " ".join(doc.split("\n\n")[0].split()).replace("``", "`")


def scene_reference() -> str:
    """Every scene key: one section per table of the scene TOML file."""
    scene = scene_module.Scene
    lines = ["Every key with its type, unit, default, allowed range and meaning. Units are the scene's own: lengths "
             "in the units of `domain.length`, times in those of `time.t_end`, `h` the lattice spacing, `dim` the "
             "number of space dimensions. A key left out takes its default; `none` in an override "
             "(`--set time.dt=none`) clears an optional key. An unknown key, a wrong type or a value out of range "
             "stops the run before it starts, with a message naming the key.",
             "", "### Top level", ""]  # fmt: skip
    fields = scene.model_fields
    sections = {k: f for k, f in fields.items() if _is_model(f.annotation)}
    lines += key_table({k: f for k, f in fields.items() if k not in sections and k != "bodies"}, "")
    for name, field in sections.items():
        lines += ["", f"### `[{name}]`", "", _docstring(field.annotation), ""]
        lines += key_table(field.annotation.model_fields, f"{name}.")
    bodies = fields["bodies"]
    body = typing.get_args(bodies.annotation)[0]
    lines += ["", "### `[[bodies]]`", "", f"{split_unit(bodies.description)[0]} {_docstring(body)}", ""]
    lines += key_table(body.model_fields, "bodies.N.")
    return "\n".join(lines) + "\n"


def _leading_comment(name: str) -> str:
    """What a built-in scene is: the comment that opens its TOML file, up to its first colon."""
    text = (resources.files("warp_rsph") / "scenes" / f"{name}.toml").read_text(encoding="utf-8")
    first = text.splitlines()[0] if text else ""
    if not first.startswith("#"):
        return ""
    return first.lstrip("#").strip().split(": ", 1)[0].rstrip(".")


def builtin_scene_table() -> str:
    """The built-in scenes: size, flow numbers and the first line of each file's description."""
    rows = ["| scene | dim | lattice | particles | Re | Mach | t_end | integrator | bodies | what it is |",
            "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name in scene_module.builtin_scenes():
        s = scene_module.load_scene(name)
        d = s.domain
        first = _leading_comment(name)
        bodies = ", ".join(f"{b.kind} ({b.motion})" for b in s.bodies) or "none"
        rows.append(f"| `{name}` | {d.dim} | {'x'.join(map(str, d.cells))} | {d.particle_count:,} | "
                    f"{s.fluid.reynolds:g} | {s.fluid.mach:g} | {s.time.t_end:g} | {s.time.integrator} | {bodies} | "
                    f"{_cell(first)} |")  # fmt: skip
    return "\n".join(rows) + "\n"


# --- the command-line reference --------------------------------------------------------------------------------
def _option_name(action: argparse.Action) -> str:
    if not action.option_strings:
        return f"`{action.metavar or action.dest}`"
    names = ", ".join(action.option_strings)
    if action.nargs == 0:
        return f"`{names}`"
    value = action.metavar or (("{" + ",".join(map(str, action.choices)) + "}") if action.choices else
                               action.dest.upper())  # fmt: skip
    many = " ..." if action.nargs in ("+", "*") or isinstance(action.nargs, int) and action.nargs > 1 else ""
    return f"`{names} {value}{many}`"


def _option_default(action: argparse.Action) -> str:
    if action.nargs == 0 or action.default is None or action.default == argparse.SUPPRESS:
        return ""
    if isinstance(action.default, list):
        return "`" + " ".join(map(str, action.default)) + "`"
    return f"`{action.default}`"


def cli_reference() -> str:
    """Every subcommand of ``warp-rsph`` with every option, its default and its help."""
    from .cli import build_parser

    parser = build_parser()
    subparsers = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {a.dest: a.help for a in subparsers._choices_actions}
    lines = []
    for name, sub in subparsers.choices.items():
        lines += [f"### `warp-rsph {name}`", "", f"{_cell(helps.get(name, ''))}.", ""]
        actions = [a for a in sub._actions if not isinstance(a, argparse._HelpAction)]
        if not actions:
            lines += ["No options.", ""]
            continue
        lines += ["| argument | default | what it does |", "|---|---|---|"]
        for action in actions:
            text = (action.help or "").replace("%%", "%")
            lines.append(f"| {_option_name(action)} | {_option_default(action)} | {_cell(text)} |")
        lines.append("")
    return "\n".join(lines)


PARTS: dict[str, Callable[[], str]] = {
    "builtin scenes": builtin_scene_table,
    "scene reference": scene_reference,
    "command line": cli_reference,
}


def guide_text(current: str) -> str:
    """``current`` (the guide's text) with every generated part replaced by what the code says now."""
    for part, make in PARTS.items():
        begin, end = begin_marker(part), end_marker(part)
        if current.count(begin) != 1 or current.count(end) != 1:
            raise ValueError(f"the guide must hold the markers of its generated part '{part}' once each: {begin} "
                             f"... {end}")  # fmt: skip
        head, rest = current.split(begin, 1)
        _, tail = rest.split(end, 1)
        current = f"{head}{begin}\n{make().rstrip()}\n{end}{tail}"
    return current


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m warp_rsph.user_guide", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    action = p.add_mutually_exclusive_group()
    action.add_argument("--write", action="store_true", help="replace the generated parts of the guide")
    action.add_argument("--check", action="store_true", help="exit 1 when the guide is out of date")
    p.add_argument("--guide", default=str(GUIDE), help="the guide's path (default: docs/user-guide.md of the checkout)")
    args = p.parse_args(argv)
    if not (args.write or args.check):
        for part, make in PARTS.items():
            sys.stdout.write(f"{begin_marker(part)}\n{make().rstrip()}\n{end_marker(part)}\n\n")
        return 0
    path = Path(args.guide)
    current = path.read_text(encoding="utf-8")
    wanted = guide_text(current)
    if args.check:
        if wanted != current:
            print(f"{path} is out of date with warp_rsph/scene.py and cli.py; regenerate it with {REGENERATE}",
                  file=sys.stderr)  # fmt: skip
            return 1
        return 0
    if wanted != current:
        path.write_text(wanted, encoding="utf-8")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
