"""HDF5 output (h5py is imported here only).

``diagnostics.h5`` layout::

    /                       attrs: scene (JSON of the scene), warp_rsph_version, device, precision, dt
    /diagnostics/time       (n,) float64   simulated time [time]
    /diagnostics/step       (n,) int64     step index
    /diagnostics/mass       (n,) float64   total mass [mass]
    /diagnostics/momentum   (n, 3) float64 total momentum [mass length/time] (z = 0 in 2D)
    /diagnostics/kinetic_energy (n,) float64  sum m |u|^2 / 2 [mass length^2/time^2]
    /diagnostics/acoustic_energy (n,) float64 c0^2 int (rho ln(rho/rho0) - rho + rho0) dV (3rd order)
    /diagnostics/max_speed  (n,) float64   max |u| [length/time]
    /diagnostics/nonfinite  (n,) int64     count of non-finite particle values
    /diagnostics/wall_time  (n,) float64   wall-clock seconds spent stepping
"""

import json
import os
from pathlib import Path

import numpy as np


def write_diagnostics(path: str | os.PathLike, history: dict, *, attrs: dict | None = None) -> Path:
    """Write the diagnostics time series to ``path`` (through a temporary file, then renamed)."""
    import h5py

    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with h5py.File(tmp, "w") as f:
        for key, value in (attrs or {}).items():
            f.attrs[key] = value if not isinstance(value, dict) else json.dumps(value)
        g = f.create_group("diagnostics")
        for key, values in history.items():
            arr = np.asarray(values)
            if arr.dtype == object:
                arr = arr.astype(np.float64)
            g.create_dataset(key, data=arr)
    os.replace(tmp, path)
    return path


def read_diagnostics(path: str | os.PathLike) -> tuple[dict, dict]:
    """(time series, attributes) of a diagnostics file."""
    import h5py

    with h5py.File(path, "r") as f:
        series = {k: f["diagnostics"][k][()] for k in f["diagnostics"]}
        attrs = dict(f.attrs)
    return series, attrs
