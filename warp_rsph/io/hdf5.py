"""HDF5 output (h5py is imported here only): the diagnostics time series, and field frames with an XDMF sidecar.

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

``fields.h5`` layout (one group per output frame, in the run's precision; N particles in lattice order,
p = i + n_x (j + n_y k))::

    /                       attrs: format = "warp-rsph fields", format_version, scene (JSON), warp_rsph_version,
                            device, precision, dt, dim, cells, h, [restarts: steps a restarted run went on from]
    /lattice/position       (N, 3)  the lattice nodes X [length] (z = 0 in 2D), written with the first frame
    /lattice/connectivity   (N, 1)  int64 0 .. N-1: the Polyvertex topology of the XDMF sidecar
    /fields/step_<8 digits> one frame; attrs time, step
        position            (N, 3)  x = X + d wrapped into the box [length]: a link to /lattice/position when the
                                    particles sit on their nodes (a remeshed state, every frame of a run)
        velocity            (N, 3)  u [length/time] (z = 0 in 2D)
        density             (N,)    rho = m / v [mass/length^dim]
        volume              (N,)    v [length^dim]
        vorticity           (N,)    omega_z = dv/dx - du/dy in 2D; (N, 3) curl u in 3D [1/time]
        phi                 (N,)    level set [length], only when the state has one
    /diagnostics/...        the time series as in diagnostics.h5, rewritten with every frame

The frame datasets are compressed (gzip level 1 with the shuffle filter: lossless, readable by any HDF5 reader).

``fields.xdmf`` beside it (XDMF 3, a temporal collection of Polyvertex grids pointing into ``fields.h5``) lets
ParaView open the frames: File > Open > fields.xdmf (the "XDMF Reader", VTK's vtkXdmfReader); meshio reads it too
(``meshio.xdmf.TimeSeriesReader``).
"""

import contextlib
import errno
import io
import json
import os
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .files import OutputError, OutputInUse, describe, reserve, write_atomic

FIELDS_FORMAT = "warp-rsph fields"
FIELDS_FORMAT_VERSION = 1
FIELD_NAMES = ("position", "velocity", "density", "volume", "vorticity", "phi")
LATTICE_POSITION = "/lattice/position"
LATTICE_CONNECTIVITY = "/lattice/connectivity"
COMPRESSION = {"compression": "gzip", "compression_opts": 1, "shuffle": True}  # lossless; any HDF5 reader has it


def write_diagnostics(path: str | os.PathLike, history: dict, *, attrs: dict | None = None,
                      surface: dict | None = None) -> Path:  # fmt: skip
    """Write the diagnostics time series to ``path`` (built in memory, then written through a temporary file and
    renamed: a full disk leaves the earlier file); with bodies, ``surface`` (warp_rsph.diagnostics.surface_fields
    of the last state) goes to the group /surface."""
    import h5py

    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        _write_attrs(f, attrs or {})
        _write_history(f, history)
        if surface:
            g = f.create_group("surface")
            for key, value in surface.items():
                g.create_dataset(key, data=np.asarray(value))
    return write_atomic(path, buf.getvalue(), "the diagnostics")


def _write_attrs(f, attrs: dict) -> None:
    for key, value in attrs.items():
        f.attrs[key] = json.dumps(value) if isinstance(value, dict) else value


def _write_history(f, history: dict) -> None:
    if "diagnostics" in f:
        del f["diagnostics"]
    g = f.create_group("diagnostics")
    for key, values in history.items():
        arr = np.asarray(values)
        if arr.dtype == object:
            arr = arr.astype(np.float64)
        g.create_dataset(key, data=arr)


def read_diagnostics(path: str | os.PathLike) -> tuple[dict, dict]:
    """(time series, attributes) of a diagnostics file."""
    import h5py

    with h5py.File(path, "r") as f:
        series = {k: f["diagnostics"][k][()] for k in f["diagnostics"]}
        attrs = dict(f.attrs)
    return series, attrs


def frame_name(step: int) -> str:
    return f"step_{int(step):08d}"


class FieldsWriter:
    """Appends field frames to ``fields.h5`` and keeps ``fields.xdmf`` beside it up to date.

    The file is opened for each frame and closed after it, so between frames it is complete on disk; the XDMF
    sidecar is rewritten (temporary name, then renamed) after every frame. The room for each frame is allocated
    before the HDF5 library writes it (:func:`warp_rsph.io.files.reserve`): on a full disk the frame is not
    written, the file keeps the earlier frames and :class:`~warp_rsph.io.files.OutputError` names it.

    Args:
        path: the HDF5 file.
        attrs: attributes of ``/`` (dict values are stored as JSON).
        truncate_after: continue an existing file (restart): drop the frames after this step and keep the rest.
            None: start a new file.

    A file another program holds open (HDF5's file lock) is an OutputError, and nothing is changed. A file that
    cannot be opened for appending, whose frames cannot be listed or whose links cannot be changed (a run killed
    while writing a frame), is rebuilt from the frames that can still be read (through :func:`open_fields`: also
    those that only a superblock short of the written end hid), and kept aside as ``fields.h5.broken``
    (``.broken-2``, ... if that name is taken).
    """

    def __init__(self, path: str | os.PathLike, *, attrs: dict | None = None, truncate_after: int | None = None):
        self.path = Path(path)
        self.xdmf_path = self.path.with_suffix(".xdmf")
        attrs = {"format": FIELDS_FORMAT, "format_version": FIELDS_FORMAT_VERSION, **(attrs or {})}
        if truncate_after is not None and self.path.exists():
            self._continue(attrs, truncate_after)
        else:
            self._create(attrs)
        self.frames = frame_index(self.path)  # kept in memory, so the sidecar costs no re-read of the file
        self._lattice = read_lattice(self.path)  # the lattice nodes, once written (the frames link to them)
        self.write_xdmf()

    def _create(self, attrs: dict) -> None:
        import h5py

        buf = io.BytesIO()
        with h5py.File(buf, "w") as f:
            _write_attrs(f, attrs)
            f.create_group("fields")
        _refuse_if_locked(self.path)
        write_atomic(self.path, buf.getvalue(), "the field frames file")

    def _continue(self, attrs: dict, truncate_after: int) -> None:
        import h5py

        try:
            with h5py.File(self.path, "r") as probe:
                list(probe.get("fields", {}))  # a killed write can leave the frames unlistable: rebuild, untouched
        except RuntimeError as err:
            self._rebuild(attrs, truncate_after, err)
            return
        except OSError as err:
            if _is_lock_error(err):
                raise _locked(self.path) from None
            self._rebuild(attrs, truncate_after, err)
            return
        try:
            f = h5py.File(self.path, "a")
        except OSError as err:
            if _is_lock_error(err):
                raise _locked(self.path) from None
            self._rebuild(attrs, truncate_after, err)
            return
        try:
            with f:
                readable = readable_frames(f)
                for name in list(f.get("fields", {})):
                    if name not in readable or readable[name].attrs["step"] > truncate_after:
                        del f["fields"][name]  # a later frame, or the one a killed run was writing
                if "diagnostics" in f:  # recorded past the checkpoint: the next frame writes the restored history
                    del f["diagnostics"]
                restarts = [*np.atleast_1d(f.attrs.get("restarts", np.zeros(0, dtype=np.int64))), truncate_after]
                _write_attrs(f, attrs)
                f.attrs["restarts"] = np.asarray(restarts, dtype=np.int64)
        except (KeyError, RuntimeError, ValueError) as err:  # links a killed write left broken (HDF5 refuses them)
            self._rebuild(attrs, truncate_after, err)

    def _rebuild(self, attrs: dict, truncate_after: int, err: Exception) -> None:
        """A new file with the readable frames up to ``truncate_after`` of a broken one, which is kept aside."""
        import h5py

        aside = self.path.with_name(self.path.name + ".broken")
        k = 1
        while aside.exists():
            k += 1
            aside = self.path.with_name(f"{self.path.name}.broken-{k}")
        os.replace(self.path, aside)
        kept = 0
        buf = io.BytesIO()
        with h5py.File(buf, "w") as out:
            _write_attrs(out, attrs)
            frames = out.create_group("fields")
            out.attrs["restarts"] = np.asarray([truncate_after], dtype=np.int64)
            try:
                with open_fields(aside) as old:
                    if "lattice" in old:
                        old.copy(old["lattice"], out, name="lattice")
                    for name, g in readable_frames(old).items():
                        try:
                            if int(g.attrs["step"]) <= truncate_after:
                                old.copy(g, frames, name=name)
                                kept += 1
                        except (OSError, KeyError, RuntimeError):
                            continue
            except (OSError, RuntimeError):  # not even the torn file's listing: the new file starts empty
                pass
        write_atomic(self.path, buf.getvalue(), "the field frames file")
        warnings.warn(f"{self.path} could not be opened ({str(err).splitlines()[0][:120]}): kept aside as "
                      f"{aside.name}; {kept} frame(s) up to step {truncate_after} copied from it", OutputWarning,
                      stacklevel=3)  # fmt: skip

    def _open_for(self, nbytes: int, what: str):
        import h5py

        reserve(self.path, nbytes, what)
        try:
            return h5py.File(self.path, "a")
        except OSError as err:
            if _is_lock_error(err):
                raise _locked(self.path) from None
            raise OutputError(err.errno or 0, f"cannot write {what} to {self.path}: {describe(err)}") from None

    def write_frame(self, step: int, time: float, fields: dict, history: dict | None = None) -> str:
        """Write one frame (``fields``: name -> array, see the layout) and the diagnostics; returns its group."""
        import h5py

        name = frame_name(step)
        arrays = {k: np.asarray(v) for k, v in fields.items()}
        nbytes = _room(arrays.values(), history)
        with self._open_for(nbytes, f"the field frame of step {step}") as f:
            frames = f.require_group("fields")
            if name in frames:
                del frames[name]
            g = frames.create_group(name)
            g.attrs["step"] = int(step)
            g.attrs["time"] = float(time)
            for key, value in arrays.items():
                if key == "position" and self._on_lattice(f, value):
                    g["position"] = h5py.SoftLink(LATTICE_POSITION)
                else:
                    g.create_dataset(key, data=value, **COMPRESSION)
            if history is not None:
                _write_history(f, history)
            entry = _frame_entry(g)
        self.frames = [fr for fr in self.frames if fr["name"] != name] + [entry]
        self.write_xdmf()
        return f"/fields/{name}"

    def _on_lattice(self, f, position: np.ndarray) -> bool:
        """True when ``position`` is the lattice's nodes (every remeshed frame): the first such frame writes them to
        /lattice once (with the Polyvertex connectivity readers of the XDMF need), the others link to them."""
        if self._lattice is None:
            if "lattice" in f:
                del f["lattice"]
            g = f.create_group("lattice")
            g.create_dataset("position", data=position, **COMPRESSION)
            g.create_dataset("connectivity", data=np.arange(len(position), dtype=np.int64)[:, None], **COMPRESSION)
            self._lattice = position.copy()
            return True
        return (position.shape == self._lattice.shape and position.dtype == self._lattice.dtype
                and np.array_equal(position, self._lattice))  # fmt: skip

    def write_history(self, history: dict) -> None:
        with self._open_for(_room((), history), "the diagnostics") as f:
            _write_history(f, history)

    def write_xdmf(self) -> Path:
        return write_xdmf(self.path, self.xdmf_path, frames=self.frames)


class OutputWarning(UserWarning):
    """An output file was found damaged and repaired (the message says what was kept)."""


def _room(arrays, history: dict | None) -> int:
    """Bytes to allocate before a write: the arrays, the history and room for HDF5's own metadata."""
    n = sum(a.nbytes for a in arrays)
    if history is not None:
        n += sum(np.asarray(v, dtype=np.float64 if np.asarray(v).dtype == object else None).nbytes
                 for v in history.values())  # fmt: skip
    return int(n * 1.25) + 64 * 1024


def _is_lock_error(err: OSError) -> bool:
    return err.errno == errno.EAGAIN or "unable to lock file" in str(err)


def _locked(path: Path) -> OutputInUse:
    return OutputInUse(errno.EAGAIN, f"{path} is open in another program (HDF5 file lock): close it there and "
                                     f"run again; nothing was changed")  # fmt: skip


def _refuse_if_locked(path: Path) -> None:
    """OutputError when another program holds ``path`` open through HDF5 (its lock), before it is replaced."""
    import h5py

    if not path.exists():
        return
    try:
        h5py.File(path, "a").close()
    except OSError as err:
        if _is_lock_error(err):
            raise _locked(path) from None


def _frame_entry(g) -> dict:
    import h5py

    linked = isinstance(g.get("position", getlink=True), h5py.SoftLink)
    return {"name": g.name.rsplit("/", 1)[-1], "step": int(g.attrs["step"]), "time": float(g.attrs["time"]),
            "datasets": {k: (g[k].shape, g[k].dtype) for k in g},
            "position": LATTICE_POSITION if linked else f"{g.name}/position"}  # fmt: skip


def read_lattice(path: str | os.PathLike) -> np.ndarray | None:
    """The lattice nodes of a fields.h5 (/lattice/position), or None when it has none yet."""
    import h5py

    with h5py.File(path, "r") as f:
        return f[LATTICE_POSITION][()] if LATTICE_POSITION in f else None


def readable_frames(f) -> dict:
    """{name: group} of the frames of an open fields.h5 that can be read: a run killed while it wrote a frame can
    leave that frame's entry dangling or without its attributes (the frames before it are complete: each frame is
    written and the file closed before the next checkpoint)."""
    out = {}
    frames = f.get("fields")
    if frames is None:
        return out
    for name in _frame_names(frames):
        try:
            g = frames.get(name)
            if g is not None and "step" in g.attrs:
                out[name] = g
        except (KeyError, OSError, RuntimeError):
            continue
    return out


def _frame_names(frames) -> list[str]:
    """The names in the frames group; where a kill tore the group's link storage so that iterating it fails
    ("Link iteration failed"), the names that can still be read one by one by their index (a torn entry is left out,
    the others kept)."""
    try:
        return list(frames)
    except (KeyError, OSError, RuntimeError):
        pass
    try:
        count = frames.id.get_num_objs()
    except (KeyError, OSError, RuntimeError):
        return []
    names = []
    for i in range(count):
        try:
            name = frames.id.get_objname_by_idx(i)
        except (KeyError, OSError, RuntimeError, ValueError):
            continue
        names.append(name.decode() if isinstance(name, bytes) else str(name))
    return names


def _eoa_repaired(path: str | os.PathLike) -> io.BytesIO | None:
    """An in-memory copy of an HDF5 file whose superblock (version 0 or 1, the format h5py writes by default)
    records an end of allocation short of the file's size, with it set to the size; None for any other file.

    A run killed while HDF5 wrote a frame can leave on disk the structures that frame moved (the frames group's
    symbol table grown past the old end) without the superblock's update of the end: HDF5 then refuses every
    address past the recorded end ("addr overflow") and cannot list the earlier, complete frames. The file on disk
    is not changed."""
    data = Path(path).read_bytes()
    for at in (0, 512, 1024, 2048, 4096):  # the superblock follows a user block of 0 or 512 * 2^k bytes
        if data[at:at + 8] != b"\x89HDF\r\n\x1a\n":
            continue
        version, offsets = data[at + 8], data[at + 13]
        if version not in (0, 1) or offsets != 8:
            return None
        field = at + (40 if version == 0 else 44)  # base address, free space, then the end of allocation
        base, eoa = (int.from_bytes(data[i:i + 8], "little") for i in (field - 16, field))
        if base + eoa >= len(data):
            return None
        image = bytearray(data)
        image[field:field + 8] = (len(data) - base).to_bytes(8, "little")
        return io.BytesIO(bytes(image))
    return None


@contextlib.contextmanager
def open_fields(path: str | os.PathLike):
    """``fields.h5`` open for reading as a run left it: where HDF5 cannot list its frames because the superblock's
    end of allocation falls short of what a killed run wrote (:func:`_eoa_repaired`), an in-memory copy with the
    end set to the file's size is read instead (the frames written before the kill are all there); where the listing
    fails otherwise, the file is read as it is and :func:`readable_frames` lists the frames one by one."""
    import h5py

    f = h5py.File(path, "r")
    try:
        list(f.get("fields", {}))  # what a killed write breaks: the listing of the frames
    except (RuntimeError, OSError):
        image = _eoa_repaired(path)
        if image is not None:
            f.close()
            f = h5py.File(image, "r")
        # else a torn listing: readable_frames reads the names one by one
    try:
        yield f
    finally:
        f.close()


def frame_index(path: str | os.PathLike) -> list[dict]:
    """The frames of ``fields.h5`` in step order: name, step, time and the shape and dtype of each dataset."""
    with open_fields(path) as f:
        return sorted((_frame_entry(g) for g in readable_frames(f).values()), key=lambda e: e["step"])


def read_fields(path: str | os.PathLike, step: int | None = None) -> tuple[dict, dict]:
    """(fields, frame attrs) of one frame of ``fields.h5`` (default: the last one)."""
    with open_fields(path) as f:
        readable = readable_frames(f)
        frames = sorted(readable, key=lambda n: readable[n].attrs["step"])
        if not frames:
            raise ValueError(f"{path} has no field frames")
        name = frames[-1] if step is None else frame_name(step)
        g = f["fields"][name]
        return {k: g[k][()] for k in g}, dict(g.attrs)


def write_xdmf(h5_path: str | os.PathLike, xdmf_path: str | os.PathLike, frames: list[dict] | None = None) -> Path:
    """An XDMF 3 temporal collection of the frames of ``fields.h5`` (Polyvertex grids), for ParaView.

    ``frames``: the file's :func:`frame_index`, if the caller keeps it (else it is read from the file).
    """
    h5_path, xdmf_path = Path(h5_path), Path(xdmf_path)
    frames = frame_index(h5_path) if frames is None else sorted(frames, key=lambda e: e["step"])
    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    series = ET.SubElement(domain, "Grid", Name="particles", GridType="Collection", CollectionType="Temporal")
    ref = os.path.relpath(h5_path, xdmf_path.parent)

    def item(parent, path, shape, dtype):
        kind = "Int" if dtype.kind in "iu" else "Float"
        el = ET.SubElement(parent, "DataItem", Dimensions=" ".join(map(str, shape)), NumberType=kind,
                           Precision=str(dtype.itemsize), Format="HDF")  # fmt: skip
        el.text = f"{ref}:{path}"

    for fr in frames:
        data = fr["datasets"]
        base = f"/fields/{fr['name']}"
        n = data["position"][0][0]
        grid = ET.SubElement(series, "Grid", Name=fr["name"], GridType="Uniform")
        ET.SubElement(grid, "Time", Value=repr(fr["time"]))
        topo = ET.SubElement(grid, "Topology", TopologyType="Polyvertex", NumberOfElements=str(n), NodesPerElement="1")
        item(topo, LATTICE_CONNECTIVITY, (n, 1), np.dtype(np.int64))
        geom = ET.SubElement(grid, "Geometry", GeometryType="XYZ")
        item(geom, fr.get("position", f"{base}/position"), *data["position"])
        for key, (shape, dtype) in data.items():
            if key == "position":
                continue
            kind = "Vector" if len(shape) == 2 and shape[1] == 3 else "Scalar"
            attr = ET.SubElement(grid, "Attribute", Name=key, AttributeType=kind, Center="Node")
            item(attr, f"{base}/{key}", shape, dtype)
    ET.indent(root)
    header = '<?xml version="1.0" ?>\n<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n'
    return write_atomic(xdmf_path, (header + ET.tostring(root, "unicode") + "\n").encode(), "the XDMF sidecar")
