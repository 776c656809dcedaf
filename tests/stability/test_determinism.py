"""On the CPU two identical runs are bit for bit the same (Warp's CPU launches are serial, so atomic additions keep
their order). On CUDA they are not; benchmarks/determinism_gpu.py measures by how much (docs/stability.md)."""

import pytest

from warp_rsph import hardcases as hc

CYLINDER = {"domain": {"dim": 2, "cells": [24, 24]}, "initial": {"kind": "uniform", "velocity": [1.0, 0.0]},
            "bodies": [{"kind": "cylinder", "center": [0.5, 0.5], "diameter": 0.25}]}  # fmt: skip
CHANNEL = {"domain": {"dim": 2, "cells": [32, 16], "length": [2.0, 1.0]}, "initial": {"kind": "rest"},
           "boundaries": {"x": "inflow-outflow", "ramp_time": 0.1, "sponge_length": 0.5},
           "effects": {"filter_every": 5}, "time": {"integrator": "rk4"}}  # fmt: skip
TG3D = {"domain": {"dim": 3, "cells": [12, 12, 12]}, "fluid": {"reynolds": 20.0}, "numerics": {"remesh": "m4p"}}


@pytest.mark.parametrize("scene", [None, CYLINDER, CHANNEL, TG3D], ids=["tg2d", "cylinder", "channel", "tg3d"])
@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_cpu_runs_are_bit_identical(scene, precision):
    r = hc.bitwise_repeat(scene=scene, steps=30, device="cpu", precision=precision)
    assert r.numbers["bit_identical"], r.numbers


def test_hashgrid_runs_are_bit_identical():
    data = {"domain": {"dim": 2, "cells": [16, 16]}, "numerics": {"neighbours": "hashgrid", "remesh": "m4p"}}
    assert hc.bitwise_repeat(scene=data, steps=20, device="cpu").numbers["bit_identical"]
