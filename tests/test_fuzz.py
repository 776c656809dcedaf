"""Fuzzing the scene loader (hypothesis): whatever a scene file, dict or --set override holds, loading returns a
Scene or raises SceneError, never another exception; and a Scene that loads answers its derived questions (time
step limits, unsafe reasons, stability warnings) with numbers or a SceneError.

The generators mix the schema's own keys and valid-looking values with random keys, types, values and nesting, so
that many examples get past the first check. CI runs a fixed set (HYPOTHESIS_PROFILE=ci, the default);
HYPOTHESIS_PROFILE=explore runs many more random ones.
"""

import math
import os
import string

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import warp_rsph as wr
from warp_rsph.scene import Scene, SceneError, load_scene, parse_override, scene_from_dict

settings.register_profile("ci", max_examples=150, deadline=None, derandomize=True, database=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])  # fmt: skip
settings.register_profile("explore", max_examples=5000, deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])  # fmt: skip
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

SECTIONS = {name: f.annotation for name, f in Scene.model_fields.items() if hasattr(f.annotation, "model_fields")}
KEYS = {name: list(model.model_fields) for name, model in SECTIONS.items()}
BODY_KEYS = list(wr.scene.Body.model_fields)
WORDS = ["taylor-green", "uniform", "rest", "rk2", "rk4", "euler", "m4p", "m4p-eq17", "lattice", "hashgrid",
         "float32", "float64", "cylinder", "sphere", "wall", "periodic", "inflow-outflow", "speed", "vorticity",
         "fixed", "prescribed", "free"]  # fmt: skip

numbers = st.one_of(
    st.integers(-3, 40),
    st.integers(-(10**400), 10**400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-2.0, 2.0),
    st.sampled_from([0.0, 1e-300, 1e300, 0.5, 0.05, 1.0, 2.0, 16, 32]),
)
atoms = st.one_of(numbers, st.booleans(), st.none(), st.sampled_from(WORDS), st.text(max_size=6))
vectors = st.lists(st.one_of(numbers, st.integers(4, 40)), min_size=0, max_size=4)
values = st.recursive(st.one_of(atoms, vectors), lambda inner: st.one_of(
    st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=5), inner, max_size=3)), max_leaves=8)
random_keys = st.text(alphabet=string.ascii_letters + "._-", min_size=0, max_size=8)


def section(keys: list[str]):
    return st.dictionaries(st.one_of(st.sampled_from(keys), random_keys), values, max_size=len(keys) + 1)


body = section(BODY_KEYS)
scenes = st.fixed_dictionaries(
    {},
    optional={**{name: section(keys) for name, keys in KEYS.items()},
              "bodies": st.lists(body, max_size=3), "name": st.one_of(st.text(max_size=5), numbers)},  # fmt: skip
)
scenes = st.one_of(scenes, st.dictionaries(random_keys, values, max_size=4), values)


def outcome(load):
    """Call ``load``; a Scene must then answer its derived questions; only SceneError may come out."""
    try:
        scene = load()
    except SceneError as err:
        assert str(err), "a SceneError says what is wrong"
        return None
    assert isinstance(scene, Scene)
    limits = scene.time_step_limits()
    assert all(math.isfinite(v) and v > 0.0 for v in limits.values()), limits
    assert all(isinstance(r, str) and r for r in scene.unsafe_reasons() + scene.stability_warnings())
    try:
        assert scene.time_step() > 0.0
    except SceneError:
        pass
    assert scene_from_dict(scene.model_dump()) == scene  # a valid scene round-trips
    return scene


@given(scenes)
def test_scene_dicts_load_or_raise_scene_error(data):
    outcome(lambda: scene_from_dict(data))


def toml_value(v) -> str | None:
    if v is None:
        return None
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').encode("unicode_escape").decode("ascii") + '"'
    if isinstance(v, list):
        items = [toml_value(x) for x in v]
        return "[" + ", ".join(x for x in items if x is not None) + "]"
    if isinstance(v, dict):
        items = [(k, toml_value(x)) for k, x in v.items()]
        return "{" + ", ".join(f"{toml_value(str(k))} = {x}" for k, x in items if x is not None) + "}"
    return None


def to_toml(data: dict) -> str:
    """A small TOML writer: top-level keys, [section] tables, [[bodies]] arrays of tables, inline values."""
    lines, tables = [], []
    for key, value in data.items():
        if isinstance(value, dict):
            tables.append((f"[{toml_value(str(key))}]", value))
        elif key == "bodies" and isinstance(value, list) and all(isinstance(b, dict) for b in value):
            tables += [("[[bodies]]", b) for b in value]
        elif (text := toml_value(value)) is not None:
            lines.append(f"{toml_value(str(key))} = {text}")
    for head, table in tables:
        lines.append(head)
        lines += [f"{toml_value(str(k))} = {t}" for k, v in table.items() if (t := toml_value(v)) is not None]
    return "\n".join(lines) + "\n"


@given(st.fixed_dictionaries({}, optional={**{name: section(keys) for name, keys in KEYS.items()},
                                           "bodies": st.lists(body, max_size=2)}),  # fmt: skip
       st.one_of(st.none(), st.tuples(st.integers(0, 400), st.text(max_size=4))))
def test_toml_text_loads_or_raises_scene_error(tmp_path_factory, data, damage):
    text = to_toml(data)
    if damage is not None:  # cut or splice the text: broken TOML must be a SceneError too
        at, junk = damage
        text = text[: at % (len(text) + 1)] + junk + text[at % (len(text) + 1) :]
    path = tmp_path_factory.mktemp("fuzz") / "scene.toml"
    path.write_text(text, encoding="utf-8")
    outcome(lambda: load_scene(path))


@given(st.binary(max_size=64))
def test_binary_files_raise_scene_error(tmp_path_factory, blob):
    path = tmp_path_factory.mktemp("fuzz") / "scene.toml"
    path.write_bytes(blob)
    outcome(lambda: load_scene(path))


dotted = st.one_of(
    st.builds(lambda s, k: f"{s}.{k}", st.sampled_from(list(KEYS)), st.one_of(
        st.sampled_from(sorted({k for keys in KEYS.values() for k in keys})), random_keys)),
    st.sampled_from(["name", "bodies", "bodies.0.diameter", "domain", "domain.cells.0", ".", ""]),
    random_keys,
)  # fmt: skip


@pytest.fixture(scope="module")
def base_scenes():
    return [load_scene(name) for name in wr.builtin_scenes()]


@given(st.integers(0, 10), st.lists(st.tuples(dotted, values), min_size=1, max_size=3))
def test_overrides_replace_or_raise_scene_error(base_scenes, which, overrides):
    scene = base_scenes[which % len(base_scenes)]
    outcome(lambda: scene.replace(**dict(overrides)))


@given(st.text(max_size=40))
def test_override_text_parses_or_raises_scene_error(text):
    try:
        key, _ = parse_override(text)
    except SceneError:
        return
    assert key == text.split("=", 1)[0].strip()


@pytest.mark.parametrize("text", ["domain.cells=[1e400]", "fluid.mach=nan", "domain.cells=[16,16,16]",
                                  "bodies=[{kind='cylinder'}]", "time.dt=1979-05-27", "output.guard_every=none"])
def test_known_hard_overrides(text):
    """Values the fuzzer found or that TOML allows (dates, nan, inf, huge numbers) as --set overrides."""
    key, value = parse_override(text)
    outcome(lambda: load_scene("taylor-green").replace(**{key: value}))
