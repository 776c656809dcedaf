"""Fuzzing the command line and checkpoint files (hypothesis): whatever the arguments of ``warp-rsph run`` or the
content of a checkpoint, the answer is a run or a clean refusal (an exit status with one line; SceneError or
CheckpointError), never another exception. The profiles are those of tests/test_fuzz.py (ci: a fixed set)."""

import os
import shutil

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import warp_rsph as wr
import warp_rsph.cli as cli
from warp_rsph.io.checkpoint import CheckpointError, restore_simulation, save_checkpoint
from warp_rsph.scene import SceneError

settings.register_profile("ci", max_examples=150, deadline=None, derandomize=True, database=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                                 HealthCheck.function_scoped_fixture])  # fmt: skip
settings.register_profile("explore", max_examples=5000, deadline=None, database=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                                 HealthCheck.function_scoped_fixture])  # fmt: skip
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

KEYS = ["domain.cells", "domain.dim", "time.t_end", "time.dt", "fluid.reynolds", "fluid.mach", "effects.viscosity",
        "output.fields_every", "output.usd_every", "output.guard_every", "bodies.0.name", "bodies.0.center", "name",
        "numerics.precision", "time.integrator", "a.b", "", "domain"]  # fmt: skip
VALUES = ["[16,16]", "[16,16,16]", "[8.0,8]", "true", "yes", '"100"', "1e-30", "5e-324", "1e305", "-1", "0", "nan",
          "inf", "none", '"a b"', '"x/y"', "[[1,2],[3]]", "{a=1}", "rk4", "float16", "2.0", "3", "0.01",
          "1\nfoo=1", "'", "[", "😀"]  # fmt: skip
token = st.one_of(st.sampled_from(["--set", "--t-end", "--precision", "--ranks", "--restart", "--branch", "--unsafe",
                                   "--overwrite", "--bogus", "-", "--", "taylor-green", "poiseuille", "nowhere.toml"]),
                  st.text(max_size=8))  # fmt: skip
override = st.builds(lambda k, v: f"{k}={v}", st.one_of(st.sampled_from(KEYS), st.text(max_size=6)),
                     st.one_of(st.sampled_from(VALUES), st.text(max_size=6)))  # fmt: skip
option = st.one_of(
    st.tuples(st.just("--set"), override),
    st.tuples(st.just("--t-end"), st.one_of(st.sampled_from(["0.001", "-1", "0", "nan", "1e305", "x"]),
                                            st.floats().map(repr))),  # fmt: skip
    st.tuples(st.just("--precision"), st.sampled_from(["float32", "float64", "float16", ""])),
    st.tuples(st.just("--ranks"), st.sampled_from(["0", "-2", "1", "x"])),
    st.tuples(token),
)


@given(scene=st.sampled_from([[], ["taylor-green"], ["poiseuille"], ["cylinder"], ["nowhere.toml"]]),
       options=st.lists(option, max_size=5))  # fmt: skip
def test_run_arguments_give_a_run_or_a_clean_refusal(tmp_path, monkeypatch, scene, options):
    monkeypatch.setattr(cli, "_run_in", lambda *a, **k: 0)  # up to a built, locked run: not its steps
    monkeypatch.setattr(cli, "_relaunch", lambda args: 0)  # no mpiexec
    out = tmp_path / "o"
    shutil.rmtree(out, ignore_errors=True)
    argv = ["run", *scene, *[x for opt in options for x in opt], "--set", "domain.cells=[16,16]", "--device", "cpu",
            "--out", str(out), "--quiet"]  # fmt: skip
    try:
        code = cli.main(argv)
    except SystemExit as stop:  # argparse's own refusal: usage and one line, exit status 2
        code = stop.code
    assert code in (0, 1, 2, 3)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    sim = wr.Simulation(wr.load_scene("taylor-green").replace(**{"domain.cells": [16, 16],
                                                                 "output.diagnostics_every": 2}), device="cpu")
    sim.run(4 * sim.dt)
    return save_checkpoint(tmp_path_factory.mktemp("fuzz") / "good.h5", sim)


stored = st.one_of(
    st.integers(-(2**63), 2**63 - 1), st.floats(), st.text(max_size=20), st.binary(max_size=20),
    st.sampled_from(["{}", "[]", "null", '{"domain": 1}', "taylor-green", "float64", "float32"]),
    st.lists(st.integers(-5, 40), max_size=4).map(lambda v: np.asarray(v, dtype=np.int64)),
)
arrays = st.builds(lambda shape, kind: np.zeros(shape, dtype=kind),
                   st.lists(st.integers(0, 300), min_size=0, max_size=3).map(tuple),
                   st.sampled_from([np.float64, np.float32, np.int64, np.int8, np.bool_]))  # fmt: skip
edit = st.one_of(
    st.tuples(st.just("attr"), st.sampled_from(["format", "format_version", "scene", "precision", "time", "step_count",
                                                "dt", "wall_time", "dim", "cells", "checksum"]), stored),
    st.tuples(st.just("del-attr"), st.sampled_from(["format", "scene", "precision", "time", "step_count", "dt",
                                                    "cells", "dim", "checksum"]), st.none()),
    st.tuples(st.just("dataset"), st.sampled_from(["state/d", "state/u", "state/drho0", "state/eps_v",
                                                   "history/step", "history/mass", "history/time", "solver/x"]),
              arrays),  # fmt: skip
    st.tuples(st.just("del-dataset"), st.sampled_from(["state/d", "state/u", "history", "history/step", "state"]),
              st.none()),
    st.tuples(st.just("flip"), st.integers(0, 10**6), st.integers(0, 7)),
)


@given(edits=st.lists(edit, min_size=1, max_size=4), keep_checksum=st.booleans())
@settings(max_examples=100)
def test_checkpoint_files_load_or_refuse_cleanly(tmp_path, checkpoint, edits, keep_checksum):
    path = tmp_path / "fuzzed.h5"
    shutil.copy(checkpoint, path)
    for kind, name, value in edits:
        if kind == "flip":
            data = bytearray(path.read_bytes())
            data[name % len(data)] ^= 1 << value
            path.write_bytes(bytes(data))
            continue
        try:
            with h5py.File(path, "r+") as f:
                if kind == "attr":
                    f.attrs[name] = value
                elif kind == "del-attr" and name in f.attrs:
                    del f.attrs[name]
                elif kind == "dataset":
                    if name in f:
                        del f[name]
                    f[name] = value
                elif kind == "del-dataset" and name in f:
                    del f[name]
                if not keep_checksum and "checksum" in f.attrs:
                    del f.attrs["checksum"]
                    f.attrs["format_version"] = 1
        except (OSError, KeyError, ValueError, TypeError):
            continue  # an earlier flip made the file unwritable for h5py: load it as it is
    try:
        restore_simulation(path, device="cpu")
    except (CheckpointError, SceneError):
        pass
