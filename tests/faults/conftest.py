"""Fault injection tests: the helpers of faultlib.py (importable from these test modules) and the reference run."""

import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from faultlib import cli, run_args, wait_started  # noqa: E402


@pytest.fixture(scope="package")
def reference(tmp_path_factory) -> Path:
    """The uninterrupted run of SCENE."""
    out = tmp_path_factory.mktemp("faults") / "reference"
    proc = cli(*run_args(out), wait=False)
    wait_started(out, proc)
    t0 = time.monotonic()
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    ref = ReferenceRun(out)
    ref.run_seconds = time.monotonic() - t0  # from set-up done to the end: where the kills land
    return ref


class ReferenceRun(type(Path())):
    """The reference run's folder, with the seconds it stepped (``run_seconds``)."""
