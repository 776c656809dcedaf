"""``warp-rsph plot OUT``: PNGs of a run's diagnostics and of the vorticity of its last field frame (matplotlib, Agg).

    energy.png      kinetic and acoustic energy against time
    mass.png        relative mass drift (m - m0) / m0 against time
    forces.png      force coefficients (diagnostics keys ending in ``_coefficient``), when the run has any
    vorticity.png   omega_z of the last frame of fields.h5 on the lattice (3D: the middle z plane), when present:
                    the domain's box only (not the inflow / outflow image layers beyond it), coloured by the
                    largest |omega_z| inside it, with the bodies' outlines (the level set phi = 0)
"""

from pathlib import Path

import numpy as np

from .io.hdf5 import read_fields


class PlotError(ValueError):
    """Nothing to plot; the message names what is missing."""


def _diagnostics(out: Path) -> tuple[dict, dict]:
    import h5py

    for name in ("diagnostics.h5", "fields.h5"):
        path = out / name
        if path.is_file():
            with h5py.File(path, "r") as f:
                if "diagnostics" in f:
                    return {k: f["diagnostics"][k][()] for k in f["diagnostics"]}, dict(f.attrs)
    raise PlotError(f"{out} has no diagnostics.h5 (is it the --out folder of a warp-rsph run?)")


def vorticity_image(fields_path: str | Path) -> tuple[np.ndarray, tuple[float, float, float, float], float]:
    """(image (ny, nx) of omega_z, extent (x0, x1, y0, y1), time) of the last frame; 3D: the middle z plane."""
    import h5py

    fields, frame = read_fields(fields_path)
    with h5py.File(fields_path, "r") as f:
        cells = [int(c) for c in f.attrs["cells"]]
    w = fields["vorticity"]
    wz = w if w.ndim == 1 else w[:, 2]
    x = fields["position"]
    if wz.size != int(np.prod(cells)):
        raise PlotError(f"{fields_path}: {wz.size} particles do not fill the {cells} lattice")
    nx, ny = cells[0], cells[1]
    nz = cells[2] if len(cells) == 3 else 1
    k = nz // 2
    img = wz.reshape(nz, ny, nx)[k]  # lattice order: i fastest
    xs = x.reshape(nz, ny, nx, 3)[k]
    h = float(xs[0, 1, 0] - xs[0, 0, 0]) if nx > 1 else 1.0
    extent = (float(xs[0, 0, 0] - h / 2), float(xs[0, -1, 0] + h / 2), float(xs[0, 0, 1] - h / 2),
              float(xs[-1, 0, 1] + h / 2))  # fmt: skip
    return img, extent, float(frame["time"])


def level_set_image(fields_path: str | Path) -> np.ndarray | None:
    """The level set phi (ny, nx) of the last frame on the plane of :func:`vorticity_image`, or None without bodies."""
    import h5py

    fields, _ = read_fields(fields_path)
    if "phi" not in fields:
        return None
    with h5py.File(fields_path, "r") as f:
        cells = [int(c) for c in f.attrs["cells"]]
    nz = cells[2] if len(cells) == 3 else 1
    return fields["phi"].reshape(nz, cells[1], cells[0])[nz // 2]


def color_range(img: np.ndarray, extent, box) -> float:
    """The largest finite |value| of the image columns inside the box [0, box[0]] (the image layers of open
    boundaries lie beyond it and hold no flow to show); 1 when there is none."""
    xs = np.linspace(extent[0], extent[1], img.shape[1] + 1)
    xs = 0.5 * (xs[1:] + xs[:-1])
    inside = img[:, (xs >= 0.0) & (xs <= box[0])]
    inside = np.abs(inside[np.isfinite(inside)])
    r = float(inside.max()) if inside.size else 0.0
    return r if r > 0.0 else 1.0


def box_lengths(attrs: dict) -> tuple[float, float] | None:
    """The domain box's lengths along x and y from a run's scene attribute (None when it cannot be read)."""
    import json

    try:
        domain = json.loads(str(attrs.get("scene", "{}"))).get("domain", {})
        lengths = domain.get("length") or [1.0] * int(domain.get("dim", 2))
        return float(lengths[0]), float(lengths[1])
    except (ValueError, TypeError, AttributeError, IndexError):
        return None


def plot_run(out: Path, to: Path | None = None) -> list[Path]:
    """Write the PNGs of run folder ``out`` into ``to`` (default: ``out/plots``); returns their paths."""
    try:
        import matplotlib
    except ImportError:
        raise PlotError("warp-rsph plot needs matplotlib: pip install 'warp-rsph[plot]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    if not out.is_dir():
        raise PlotError(f"{out} is not a folder")
    series, attrs = _diagnostics(out)
    name = str(attrs.get("scene", "{}"))
    try:
        import json

        name = json.loads(name).get("name", "")
    except ValueError:
        name = ""
    to = Path(to) if to is not None else out / "plots"
    to.mkdir(parents=True, exist_ok=True)
    t = series["time"]
    written = []

    def save(fig, fname):
        fig.tight_layout()
        path = to / fname
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)

    acoustic = "acoustic_energy" in series
    fig, axes = plt.subplots(2 if acoustic else 1, 1, figsize=(6, 6 if acoustic else 4), sharex=True, squeeze=False)
    axes[0, 0].plot(t, series["kinetic_energy"])
    axes[0, 0].set(ylabel="kinetic energy", title=f"{name}: energy")
    if acoustic:  # orders of magnitude smaller (~ Mach^2): its own axis
        axes[1, 0].plot(t, series["acoustic_energy"], color="C1")
        axes[1, 0].set(ylabel="acoustic energy")
    axes[-1, 0].set(xlabel="time")
    save(fig, "energy.png")

    m = series["mass"]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(t, (m - m[0]) / m[0])
    ax.set(xlabel="time", ylabel="(m - m0) / m0", title=f"{name}: mass drift")
    save(fig, "mass.png")

    coeffs = sorted(k for k in series if k.endswith("_coefficient"))
    if coeffs:
        fig, ax = plt.subplots(figsize=(6, 4))
        for key in coeffs:
            c = series[key].reshape(len(t), -1)
            for b in range(c.shape[1]):
                label = key.removesuffix("_coefficient") + (f" (body {b})" if c.shape[1] > 1 else "")
                ax.plot(t, c[:, b], label=label)
        ax.set(xlabel="time", ylabel="coefficient", title=f"{name}: force coefficients")
        ax.legend()
        save(fig, "forces.png")

    fields = out / "fields.h5"
    if fields.is_file():
        _vorticity_figure(plt, fields, attrs, name, save)
    return written


def _vorticity_figure(plt, fields: Path, attrs: dict, name: str, save) -> None:
    """vorticity.png: omega_z of the last frame of ``fields`` over the box, with the bodies' outlines (phi = 0)."""
    try:
        img, extent, time = vorticity_image(fields)
    except ValueError:
        return
    if img is None:
        return
    box = box_lengths(attrs) or (extent[1], extent[3])
    r = color_range(img, extent, box)
    aspect = min(3.0, max(0.2, box[1] / max(box[0], 1e-12)))
    fig, ax = plt.subplots(figsize=(6.0, 5.0 * aspect + 0.5))
    im = ax.imshow(img, origin="lower", extent=extent, cmap="RdBu_r", vmin=-r, vmax=r)
    phi = level_set_image(fields)
    if phi is not None and np.nanmin(phi) < 0.0 < np.nanmax(phi):
        ax.contour(phi, levels=[0.0], origin="lower", extent=extent, colors="k", linewidths=1.0)
    ax.set_xlim(0.0, box[0])
    ax.set_ylim(0.0, box[1])
    fig.colorbar(im, ax=ax, label="vorticity $\\omega_z$", shrink=0.8)
    ax.set(xlabel="x", ylabel="y", title=f"{name}: vorticity at t = {time:.4g}")
    save(fig, "vorticity.png")
