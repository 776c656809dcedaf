"""The package's shape, read from its source with ``ast``: no import cycle, the layers in order, short functions,
short launch argument lists (docs/architecture.md, 'Layers')."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "warp_rsph"
KERNELS = ROOT / "kernels"  # installed as warp_rsph.kernels

# lower layers never import higher ones: state < solver < {guard, distributed} < simulation < {diagnostics, io}
# < outputs < cli ("io" is every module of warp_rsph.io)
LAYERS = [{"state"}, {"solver"}, {"guard", "distributed"}, {"simulation"}, {"diagnostics", "io"}, {"outputs"},
          {"cli"}]  # fmt: skip
MAX_FUNCTION_LINES = 80
MAX_LAUNCH_LIST = 12


def modules() -> dict[str, Path]:
    """Dotted module name -> file, for warp_rsph/ and kernels/ (as warp_rsph.kernels)."""
    found = {}
    for base, prefix in ((PACKAGE, ["warp_rsph"]), (KERNELS, ["warp_rsph", "kernels"])):
        for path in sorted(base.rglob("*.py")):
            parts = prefix + list(path.relative_to(base).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join(parts)] = path
    return found


def imported(name: str, path: Path, node, known: dict) -> list[str]:
    """The package modules an import statement (at any depth of the module) brings in."""
    if isinstance(node, ast.Import):
        targets = [a.name for a in node.names]
    else:
        if node.level:
            base = name.split(".")
            if path.name != "__init__.py":
                base = base[:-1]
            base = base[: len(base) - (node.level - 1)]
            module = ".".join(base + ([node.module] if node.module else []))
        else:
            module = node.module or ""
        targets = [f"{module}.{a.name}" if f"{module}.{a.name}" in known else module for a in node.names]
    found = []
    for t in targets:
        while t not in known and "." in t:
            t = t.rsplit(".", 1)[0]
        if t in known and t != name:
            found.append(t)
    return found


def import_graph() -> dict[str, set[str]]:
    known = modules()
    graph = {name: set() for name in known}
    for name, path in known.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                graph[name].update(imported(name, path, node, known))
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle():
    graph = import_graph()
    assert "warp_rsph.io.checkpoint" in graph["warp_rsph.outputs"]  # the graph sees function-level imports too
    assert cycles(graph) == []


def layer_of(module: str) -> int | None:
    parts = module.split(".")
    if len(parts) < 2 or parts[1] == "kernels":
        return None
    for i, names in enumerate(LAYERS):
        if parts[1] in names:
            return i
    return None


def test_layers_import_only_downwards():
    upward = []
    for name, targets in import_graph().items():
        mine = layer_of(name)
        for t in targets:
            theirs = layer_of(t)
            if mine is not None and theirs is not None and theirs > mine:
                upward.append(f"{name} -> {t}")
    assert upward == []


def functions(paths):
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield path, node


def length(f: ast.AST) -> int:
    return f.end_lineno - f.lineno + 1


def test_no_long_function():
    assert length(ast.parse("def f():\n    x = 1\n\n    return x\n").body[0]) == 4
    long = [f"{p.relative_to(ROOT)}:{f.lineno} {f.name} ({length(f)} lines)"
            for p, f in functions(sorted(PACKAGE.rglob("*.py"))) if length(f) > MAX_FUNCTION_LINES]  # fmt: skip
    assert long == []


def launch_lists(func: ast.AST):
    """(line, keyword, length) of every list literal a launch call in ``func`` passes as its inputs or outputs
    (``wp.launch``, ``Solver.launch`` and the like; a name bound to a list literal in the same function counts as
    that literal; a starred element counts as one)."""
    bound = {}
    for node in ast.walk(func):
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.List):
            for t in node.targets:
                if isinstance(t, ast.Name):
                    bound[t.id] = max(bound.get(t.id, 0), len(node.value.elts))
    for node in ast.walk(func):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
        if not name.lstrip("_").endswith("launch"):
            continue
        given = [(kw.arg, kw.value) for kw in node.keywords if kw.arg in ("inputs", "outputs")]
        given += [(("inputs", "outputs")[i - 2], a) for i, a in enumerate(node.args) if i in (2, 3)]
        for key, value in given:
            if isinstance(value, ast.List):
                yield node.lineno, key, len(value.elts)
            elif isinstance(value, ast.Name) and value.id in bound:
                yield node.lineno, key, bound[value.id]


def test_launch_list_finder():
    src = ("def f(k):\n    args = [1, 2, 3]\n    wp.launch(k, dim=1, inputs=args, outputs=[4, *x])\n"
           "    sv.launch(k, 1, [5])")
    assert sorted(launch_lists(ast.parse(src))) == [(3, "inputs", 3), (3, "outputs", 2), (4, "inputs", 1)]


def test_no_long_launch_argument_list():
    long = [f"{p.relative_to(ROOT)}:{line} {key} ({n})"
            for p in sorted([*PACKAGE.rglob("*.py"), *KERNELS.rglob("*.py")])
            for line, key, n in launch_lists(ast.parse(p.read_text())) if n > MAX_LAUNCH_LIST]  # fmt: skip
    assert long == []
