"""USD output (usd-core; ``pxr`` is imported here only, inside the functions): a stage written frame by frame.

Layout of a stage ``DIR/stage.usda``::

    /World                      Xform, the stage's defaultPrim; up axis Y, metersPerUnit 1 (1 unit = 1 length unit
                                of the scene)
    /World/Particles            UsdGeom.Points: points (z = 0 in 2D), ids (lattice index), widths (constant),
                                primvars:displayColor (vertex), primvars:<value> (the coloured scalar, vertex),
                                extent
    /World/Bodies/<name>        UsdGeom.Mesh (faceVertexCounts/Indices fixed, points time-sampled: a deforming
                                body; or points fixed in the body frame with xformOp:transform time-sampled: a
                                rigid body), or an Xform if a body gives only a transform; a fixed body: its mesh
                                once in the root layer, without time samples

Each frame of each prim is its own value-clip layer ``DIR/stage_clips/<prim>.<index>.usdc`` (the time samples of
that frame only), and the root layer lists the clips (``clips`` metadata: assetPaths, active, times, manifest).
So a frame is on disk as soon as it is written and nothing is held in memory: the root layer is rewritten
(temporary name, then renamed) after each frame, and a run killed at any point leaves a stage that opens with
every completed frame. ``Usd.Stage.Open("stage.usda").Export("one.usdc")`` (usd-core) makes a single file of
it, the clips' samples included.

Time codes are simulated time times ``time_scale`` (codes per unit of simulated time; the run writer chooses
it so that frames fall on 0, 1, 2, ...); ``timeCodesPerSecond`` sets the playback rate. The root layer's
``customLayerData`` holds ``warp_rsph:time_scale`` so that a code converts back to simulated time.
"""

import os
from pathlib import Path

import numpy as np

_COLORMAPS = {
    # a few stops of matplotlib's viridis (speed) and a blue-white-red diverging map (vorticity)
    "viridis": np.array([[0.267, 0.005, 0.329], [0.230, 0.322, 0.546], [0.128, 0.567, 0.551],
                         [0.369, 0.789, 0.383], [0.993, 0.906, 0.144]]),  # fmt: skip
    "coolwarm": np.array([[0.230, 0.299, 0.754], [0.552, 0.690, 0.996], [0.866, 0.866, 0.866],
                          [0.957, 0.604, 0.486], [0.706, 0.016, 0.150]]),  # fmt: skip
}


def colormap(values: np.ndarray, lo: float, hi: float, name: str = "viridis") -> np.ndarray:
    """RGB colours (n, 3) float32 of ``values`` mapped linearly from [lo, hi] onto a colour map (clipped)."""
    stops = _COLORMAPS[name]
    s = (np.asarray(values, dtype=np.float64) - lo) / (hi - lo if hi > lo else 1.0)
    s = np.clip(np.nan_to_num(s, nan=0.0), 0.0, 1.0) * (len(stops) - 1)
    i = np.minimum(s.astype(np.int64), len(stops) - 2)
    f = (s - i)[:, None]
    return ((1.0 - f) * stops[i] + f * stops[i + 1]).astype(np.float32)


# what a writer puts into the clips folder (NNNNNN.tmp.XXXXXX: USD's own temporary of a clip's NNNNNN.tmp.usdc)
CLIP_FILES = r"[^/]+\.(\d{6}(\.tmp)?\.usdc|\d{6}\.tmp\.[A-Za-z0-9_]{6}|manifest\.usda)"


def remove_clips(folder: Path) -> None:
    """Remove the clip layers a writer made in ``folder``; any other file there stays."""
    import re

    if not folder.is_dir():
        return
    ours = re.compile(CLIP_FILES)
    for p in folder.iterdir():
        if ours.fullmatch(p.name) and p.is_file():
            p.unlink()


def _pad3(points) -> np.ndarray:
    p = np.asarray(points, dtype=np.float32)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"points must have shape (n, 2) or (n, 3), got {p.shape}")
    if p.shape[1] == 2:
        p = np.concatenate([p, np.zeros((len(p), 1), dtype=np.float32)], axis=1)
    return np.ascontiguousarray(p)


def transform_matrix(transform) -> np.ndarray:
    """A rigid transform as a 4x4 matrix in USD's row-vector convention (translation in the last row).

    Accepts a ``wp.transform`` or any 7 numbers (px, py, pz, qx, qy, qz, qw) (Warp's convention), a pair
    (position, quaternion xyzw), or a 4x4 matrix in the column-vector convention x' = M x (translation in the
    last column, as numpy code usually writes it).
    """
    if isinstance(transform, tuple | list) and len(transform) == 2:
        transform = [*np.asarray(transform[0], dtype=np.float64).reshape(-1), *np.asarray(transform[1]).reshape(-1)]
    t = np.asarray(transform, dtype=np.float64)
    if t.shape == (4, 4):
        return np.ascontiguousarray(t.T)
    if t.shape != (7,):
        raise ValueError(f"transform must be a wp.transform, (position, quaternion) or a 4x4 matrix, got {t.shape}")
    p, (x, y, z, w) = t[:3], t[3:] / np.linalg.norm(t[3:])
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])  # fmt: skip
    m = np.eye(4)
    m[:3, :3] = rot.T  # row-vector convention: x' = x R^T
    m[3, :3] = p
    return m


def _faces(faces) -> tuple[np.ndarray, np.ndarray]:
    """(faceVertexCounts, faceVertexIndices) from an (m, k) index array or a (counts, indices) pair."""
    if isinstance(faces, tuple) and len(faces) == 2:
        counts, indices = (np.asarray(a, dtype=np.int32).reshape(-1) for a in faces)
    else:
        f = np.asarray(faces, dtype=np.int32)
        if f.ndim != 2 or f.shape[1] < 3:
            raise ValueError(f"faces must be an (m, k >= 3) index array or (counts, indices), got shape {f.shape}")
        counts, indices = np.full(len(f), f.shape[1], dtype=np.int32), f.reshape(-1)
    if counts.sum() != len(indices):
        raise ValueError(f"faces: the counts add up to {counts.sum()} but there are {len(indices)} indices")
    return counts, indices


class UsdWriter:
    """Writes a USD stage frame by frame (see the module docstring for the layout).

    Args:
        path: the root layer, e.g. ``out/stage.usda``; clips go to ``out/stage_clips/``.
        time_scale: time codes per unit of simulated time.
        time_codes_per_second: playback rate of the stage.
        truncate_after: continue an existing stage (restart): keep its frames with time code <= this value and
            drop the later ones. None: start a new stage (an existing one at ``path`` is replaced).
    """

    def __init__(self, path: str | os.PathLike, *, time_scale: float = 1.0, time_codes_per_second: float = 24.0,
                 truncate_after: float | None = None):  # fmt: skip
        from pxr import Sdf, Usd, UsdGeom

        self.path = Path(path)
        self.clip_dir = self.path.with_name(self.path.stem + "_clips")
        self.time_scale = float(time_scale)
        self._prims: dict[str, dict] = {}  # prim path -> {"kind", "clips": [(code, asset)], "attrs": {...}}
        if truncate_after is not None and self.path.exists():
            on_disk = Sdf.Layer.FindOrOpen(str(self.path))
            on_disk.Reload(force=True)  # another stage in this process may hold an older version of it
            layer = Sdf.Layer.CreateAnonymous(".usda")
            layer.TransferContent(on_disk)
            self.stage = Usd.Stage.Open(layer)
            self.time_scale = float(layer.customLayerData.get("warp_rsph:time_scale", self.time_scale))
            self._reopen(float(truncate_after))
        else:
            remove_clips(self.clip_dir)
            self.stage = Usd.Stage.CreateInMemory()
            UsdGeom.SetStageUpAxis(self.stage, UsdGeom.Tokens.y)
            UsdGeom.SetStageMetersPerUnit(self.stage, 1.0)
            self.stage.SetTimeCodesPerSecond(time_codes_per_second)
            self.stage.SetFramesPerSecond(time_codes_per_second)
            world = UsdGeom.Xform.Define(self.stage, "/World")
            self.stage.SetDefaultPrim(world.GetPrim())  # what a reference to the file or an opening viewer shows
            layer = self.stage.GetRootLayer()
            layer.customLayerData = {"warp_rsph:time_scale": self.time_scale, "warp_rsph:generator": "warp-rsph"}
        self.clip_dir.mkdir(parents=True, exist_ok=True)

    # --- time ---------------------------------------------------------------------------------------------------
    def time_code(self, time: float) -> float:
        """The time code of simulated ``time`` (the nearest integer when within 1e-6 of it, else to 9 decimals)."""
        code = float(time) * self.time_scale
        return float(round(code)) if abs(code - round(code)) < 1e-6 else round(code, 9)

    @property
    def frame_count(self) -> int:
        """Number of distinct time codes written so far (over all prims)."""
        return len({c for p in self._prims.values() for c, _ in p["clips"]})

    # --- frames -------------------------------------------------------------------------------------------------
    def write_particle_frame(self, time: float, positions, *, ids=None, colors=None, values=None,
                             value_name: str = "value", width: float | None = None,
                             name: str = "Particles") -> float:  # fmt: skip
        """One frame of particles at ``/World/<name>`` (UsdGeom.Points); returns its time code.

        positions (n, 2|3); ids (n,) integer ids (lattice index); colors (n, 3) in [0, 1] -> displayColor;
        values (n,) -> ``primvars:<value_name>``; width: particle diameter (constant, set at the first frame).
        """
        from pxr import Sdf, UsdGeom, Vt

        path = f"/World/{name}"
        pts = _pad3(positions)
        attrs = {"points": (Sdf.ValueTypeNames.Point3fArray, Vt.Vec3fArray.FromNumpy(pts)),
                 "extent": (Sdf.ValueTypeNames.Float3Array, Vt.Vec3fArray.FromNumpy(_extent(pts)))}  # fmt: skip
        if ids is not None:
            attrs["ids"] = (Sdf.ValueTypeNames.Int64Array, Vt.Int64Array.FromNumpy(np.asarray(ids, dtype=np.int64)))
        if colors is not None:
            c = np.ascontiguousarray(np.asarray(colors, dtype=np.float32).reshape(-1, 3))
            attrs["primvars:displayColor"] = (Sdf.ValueTypeNames.Color3fArray, Vt.Vec3fArray.FromNumpy(c))
        if values is not None:
            v = np.ascontiguousarray(np.asarray(values, dtype=np.float32).reshape(-1))
            attrs[f"primvars:{value_name}"] = (Sdf.ValueTypeNames.FloatArray, Vt.FloatArray.FromNumpy(v))
        for key, (_, arr) in attrs.items():
            if key != "extent" and len(arr) != len(pts):
                raise ValueError(f"{key} has {len(arr)} entries but there are {len(pts)} points")

        if path not in self._prims:
            prim = UsdGeom.Points.Define(self.stage, path)
            pv = UsdGeom.PrimvarsAPI(prim)
            for key, (typ, _) in attrs.items():
                if key.startswith("primvars:"):
                    pv.CreatePrimvar(key[len("primvars:") :], typ, UsdGeom.Tokens.vertex)
                else:
                    prim.GetPrim().CreateAttribute(key, typ)
            if width is not None:
                prim.CreateWidthsAttr(Vt.FloatArray([float(width)]))
                prim.SetWidthsInterpolation(UsdGeom.Tokens.constant)
            self._new_prim(path, "points", {k: t for k, (t, _) in attrs.items()})
        return self._write_clip(path, time, {k: v for k, (_, v) in attrs.items()})

    def has_body(self, name: str) -> bool:
        """Whether body ``name`` has been written (its first frame fixes its geometry)."""
        return f"/World/Bodies/{name}" in self._prims

    def write_fixed_body(self, name: str, points, faces) -> None:
        """Body ``name`` that never moves: its mesh at ``/World/Bodies/<name>`` once, in the root layer (no time
        samples, no clips)."""
        from pxr import UsdGeom, Vt

        path = f"/World/Bodies/{name}"
        if not self.stage.GetPrimAtPath("/World/Bodies"):
            UsdGeom.Scope.Define(self.stage, "/World/Bodies")
        counts, indices = _faces(faces)
        pts = _pad3(points)
        if indices.size and (indices.min() < 0 or indices.max() >= len(pts)):
            raise ValueError(f"body '{name}': face indices must be in [0, {len(pts)})")
        mesh = UsdGeom.Mesh.Define(self.stage, path)
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(counts))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(indices))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts))
        mesh.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(_extent(pts)))
        mesh.GetPrim().SetCustomDataByKey("warp_rsph:kind", "fixed")
        self._prims[path] = {"kind": "fixed", "clips": [], "types": {}}
        _export(self.stage.GetRootLayer(), self.path)

    def write_body_frame(self, name: str, time: float, *, points=None, faces=None, transform=None) -> float:
        """One frame of body ``name`` at ``/World/Bodies/<name>``; returns its time code.

        A deforming body: ``points`` (n, 2|3) every frame, ``faces`` at the first frame ((m, k) vertex indices
        or (counts, indices)); the points are time-sampled. A rigid body: ``transform`` every frame (see
        :func:`transform_matrix`), and at the first frame ``points`` and ``faces`` in the body frame, stored
        once. A body with only a transform is an Xform.
        """
        from pxr import Gf, Sdf, UsdGeom, Vt

        path = f"/World/Bodies/{name}"
        rigid = transform is not None
        new = path not in self._prims
        if new:
            if not self.stage.GetPrimAtPath("/World/Bodies"):
                UsdGeom.Scope.Define(self.stage, "/World/Bodies")
            if points is not None:
                if faces is None:
                    raise ValueError(f"body '{name}': the first frame with points needs faces")
                counts, indices = _faces(faces)
                pts = _pad3(points)
                if indices.size and (indices.min() < 0 or indices.max() >= len(pts)):
                    raise ValueError(f"body '{name}': face indices must be in [0, {len(pts)})")
                mesh = UsdGeom.Mesh.Define(self.stage, path)
                mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(counts))
                mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(indices))
                mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
                mesh.CreatePointsAttr()
                mesh.CreateExtentAttr()
                if rigid:  # rest geometry, not time-sampled
                    mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(pts))
                    mesh.GetExtentAttr().Set(Vt.Vec3fArray.FromNumpy(_extent(pts)))
                xf = UsdGeom.Xformable(mesh)
            elif rigid:
                xf = UsdGeom.Xform.Define(self.stage, path)
            else:
                raise ValueError(f"body '{name}': give points and faces (a deforming body) or a transform")
            types = {}
            if rigid:
                xf.AddTransformOp()
                types["xformOp:transform"] = Sdf.ValueTypeNames.Matrix4d
            else:
                types["points"] = Sdf.ValueTypeNames.Point3fArray
                types["extent"] = Sdf.ValueTypeNames.Float3Array
            self._new_prim(path, "rigid" if rigid else "deforming", types)
        info = self._prims[path]
        values = {}
        if info["kind"] == "rigid":
            if transform is None:
                raise ValueError(f"body '{name}' is rigid (its first frame had a transform): give a transform")
            if points is not None and not new:
                raise ValueError(f"body '{name}' is rigid: its points are fixed in the body frame at the first frame")
            values["xformOp:transform"] = Gf.Matrix4d(transform_matrix(transform).tolist())
        else:
            if points is None or transform is not None:
                raise ValueError(f"body '{name}' deforms (its first frame had no transform): give points only")
            pts = _pad3(points)
            if faces is not None and not new:
                old = np.asarray(UsdGeom.Mesh(self.stage.GetPrimAtPath(path)).GetFaceVertexIndicesAttr().Get())
                if not np.array_equal(old, _faces(faces)[1]):
                    raise ValueError(f"body '{name}': the faces changed; a body's topology is fixed")
            values["points"] = Vt.Vec3fArray.FromNumpy(pts)
            values["extent"] = Vt.Vec3fArray.FromNumpy(_extent(pts))
        return self._write_clip(path, time, values)

    def close(self) -> None:
        """Nothing is buffered (every frame is saved when written); kept for symmetry and ``with`` use."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- plumbing -----------------------------------------------------------------------------------------------
    def _clip_stem(self, prim_path: str) -> str:
        return prim_path.removeprefix("/World/").replace("/", "_")

    def _new_prim(self, path: str, kind: str, types: dict) -> None:
        from pxr import Sdf, Usd

        stem = self._clip_stem(path)
        manifest = self.clip_dir / f"{stem}.manifest.usda"
        layer = Sdf.Layer.CreateAnonymous(".usda")
        st = Usd.Stage.Open(layer)
        prim = st.OverridePrim(path)
        for key, typ in types.items():
            prim.CreateAttribute(key, typ)
        _export(layer, manifest)
        clips = Usd.ClipsAPI(self.stage.GetPrimAtPath(path))
        clips.SetClipPrimPath(path)
        clips.SetClipManifestAssetPath(Sdf.AssetPath(f"./{self.clip_dir.name}/{manifest.name}"))
        prim_data = self.stage.GetPrimAtPath(path)
        prim_data.SetCustomDataByKey("warp_rsph:kind", kind)
        self._prims[path] = {"kind": kind, "clips": [], "types": types}

    def _write_clip(self, path: str, time: float, values: dict) -> float:
        from pxr import Sdf, Usd

        info = self._prims[path]
        code = self.time_code(time)
        if info["clips"] and code <= info["clips"][-1][0]:
            raise ValueError(f"{path}: frame at time code {code} is not after the last one ({info['clips'][-1][0]})")
        index = len(info["clips"])
        clip = self.clip_dir / f"{self._clip_stem(path)}.{index:06d}.usdc"
        layer = Sdf.Layer.CreateNew(str(clip.with_name(clip.stem + ".tmp.usdc")))
        st = Usd.Stage.Open(layer)
        prim = st.OverridePrim(path)
        for key, value in values.items():
            prim.CreateAttribute(key, info["types"][key]).Set(value, code)
        layer.Save()
        del st, layer
        os.replace(clip.with_name(clip.stem + ".tmp.usdc"), clip)
        info["clips"].append((code, f"./{self.clip_dir.name}/{clip.name}"))
        self._update_root(path)
        return code

    def _update_root(self, path: str) -> None:
        from pxr import Sdf, Usd, Vt

        info = self._prims[path]
        clips = Usd.ClipsAPI(self.stage.GetPrimAtPath(path))
        clip_set = dict(clips.GetClips().get("default", {}))  # primPath, manifestAssetPath
        clip_set["assetPaths"] = Sdf.AssetPathArray([a for _, a in info["clips"]])
        clip_set["active"] = Vt.Vec2dArray([(c, float(i)) for i, (c, _) in enumerate(info["clips"])])
        clip_set["times"] = Vt.Vec2dArray([(c, c) for c, _ in info["clips"]])
        clips.SetClips({"default": clip_set})  # one edit, so the stage never sees lists of unequal length
        codes = [c for p in self._prims.values() for c, _ in p["clips"]]
        if codes:
            self.stage.SetStartTimeCode(min(codes))
            self.stage.SetEndTimeCode(max(codes))
        _export(self.stage.GetRootLayer(), self.path)

    def _reopen(self, truncate_after: float) -> None:
        """Rebuild the clip lists of an existing stage, keeping the frames with code <= truncate_after."""
        from pxr import Usd

        for prim in self.stage.Traverse():
            clips = Usd.ClipsAPI(prim)
            assets = clips.GetClipAssetPaths()
            path = str(prim.GetPath())
            if not assets:
                if prim.GetCustomDataByKey("warp_rsph:kind") == "fixed":  # written once, kept whatever the step
                    self._prims[path] = {"kind": "fixed", "clips": [], "types": {}}
                continue
            times = [float(t[0]) for t in clips.GetClipActive()]
            keep = [(c, a.path) for c, a in zip(times, assets, strict=True) if c <= truncate_after + 1e-9]
            manifest = self.path.parent / clips.GetClipManifestAssetPath().path
            types = {}
            man_stage = Usd.Stage.Open(str(manifest))
            for attr in man_stage.GetPrimAtPath(path).GetAttributes():
                types[attr.GetName()] = attr.GetTypeName()
            kind = prim.GetCustomDataByKey("warp_rsph:kind") or "points"
            self._prims[path] = {"kind": kind, "clips": keep, "types": types}
            for a in assets[len(keep) :]:
                (self.path.parent / a.path).unlink(missing_ok=True)
            self._update_root(path)


def _extent(pts: np.ndarray) -> np.ndarray:
    if len(pts) == 0:
        return np.zeros((2, 3), dtype=np.float32)
    return np.stack([pts.min(axis=0), pts.max(axis=0)]).astype(np.float32)


def _export(layer, path: Path) -> None:
    """Export a layer to ``path`` through a temporary file in the same folder, then rename (atomic)."""
    path = Path(path)
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    if not layer.Export(str(tmp)):
        raise OSError(f"could not write {tmp}")
    os.replace(tmp, path)


def read_stage_summary(path: str | os.PathLike) -> dict:
    """Time codes and point counts per prim of a stage written by :class:`UsdWriter` (tests, tools)."""
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    out = {}
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.PointBased):
            attr = UsdGeom.PointBased(prim).GetPointsAttr()
            codes = attr.GetTimeSamples()
            out[str(prim.GetPath())] = {"codes": list(codes), "counts": [len(attr.Get(c)) for c in codes]}
    return out
