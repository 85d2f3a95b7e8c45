"""Record3D (iPhone / iPad LiDAR or TrueDepth) recordings.

`.r3d` file: a zip archive holding
    metadata          JSON: w, h (RGB size), dw, dh (depth size), fps, K (3x3, column-major,
                      at the RGB size), cameraType, poses ...
    rgbd/N.depth      LZFSE-compressed float32 depth, dh x dw, metres (0 / NaN: no data)
    rgbd/N.conf       LZFSE-compressed uint8 confidence, 0 low, 1 medium, 2 high
    rgbd/N.jpg        colour (kept as each frame's colour reference, not decoded)
EXR + JPG export: a folder with `metadata.json` (the same keys) and `rgbd/N.exr` (depth in
metres, float16 or float32, channel R) + `rgbd/N.jpg`.

K is scaled from the RGB size (w x h) to the depth size (dw x dh). Confidence below the
`confidence` option (default 1) drops the pixel. RED digital cinema cameras' raw files share
the `.r3d` extension; they are recognised and refused with a message saying so.
"""
from __future__ import annotations

import json
import re
import threading
import zipfile
from pathlib import Path

import numpy as np

from ..take import FrameError, TakeError
from .base import StreamTake, TakeOptions, make_intrinsics, parse_intrinsics, to_metres
from .images import read_exr

_N = re.compile(r"^(?:.*/)?(\d+)\.(depth|conf|jpg|exr)$")


def is_red_raw(path: Path) -> bool:
    """A RED camera .R3D clip: its first atom is 'RED1' / 'RED2' at byte 4."""
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError:
        return False
    return head[4:8] in (b"RED1", b"RED2")


def read_metadata(text: bytes | str, source) -> dict:
    try:
        meta = json.loads(text)
    except (ValueError, UnicodeDecodeError) as exc:
        raise TakeError(f"{source}: metadata is not JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise TakeError(f"{source}: metadata is not a JSON object")
    return meta


def intrinsics_from(meta: dict, source, options: TakeOptions, depth_shape=None):
    """Depth-image intrinsics from Record3D metadata (K column-major at w x h, scaled to dw x dh)."""
    def num(key, default=None):
        v = meta.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise TakeError(f"{source}: metadata field {key!r} missing or not a number ({v!r})")
        return v
    w, h = int(num("w")), int(num("h"))
    if depth_shape is not None:
        dh, dw = depth_shape
    else:
        dw, dh = int(num("dw")), int(num("dh"))
    fps = float(options.fps or num("fps", 30))
    if options.intrinsics is not None:
        intr = parse_intrinsics(options.intrinsics, dw, dh, str(source), depth_scale=1.0, fps=fps)
        return make_intrinsics(source, dw, dh, intr.fx, intr.fy, intr.cx, intr.cy, 1.0, fps)
    K = meta.get("K")
    if (not isinstance(K, list) or len(K) != 9
            or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in K)):
        raise TakeError(f"{source}: metadata 'K' must be 9 numbers (3x3 column-major), got {str(K)[:60]}")
    Km = np.array(K, np.float64).reshape(3, 3).T          # column-major -> row-major
    rgb = make_intrinsics(source, w, h, Km[0, 0], Km[1, 1], Km[0, 2], Km[1, 2], 1.0, fps)
    d = rgb.scaled(dw, dh)
    return make_intrinsics(source, dw, dh, d.fx, d.fy, d.cx, d.cy, 1.0, fps)


class R3DTake(StreamTake):
    format_name = "record3d"

    def __init__(self, root, intrinsics, names, conf, threshold, meta):
        super().__init__(root, intrinsics, [Path(f"{root}#{n}") for n in names], meta=meta)
        self._names, self._conf, self._threshold = names, conf, threshold
        self._local = threading.local()
        self.colour = [n.replace(".depth", ".jpg") for n in names]

    def _colour(self, ref):
        import cv2
        return cv2.imdecode(np.frombuffer(self._zip().read(ref), np.uint8), cv2.IMREAD_COLOR)

    def _zip(self):
        z = getattr(self._local, "zip", None)
        if z is None:
            z = self._local.zip = zipfile.ZipFile(self.root)
        return z

    def _member(self, name, where, dtype):
        import lzfse
        try:
            raw = self._zip().read(name)
        except (KeyError, zipfile.BadZipFile, OSError, EOFError, ValueError, NotImplementedError) as exc:
            raise FrameError(where, f"cannot read {name} ({exc})") from None
        try:
            data = lzfse.decompress(raw)
        except Exception as exc:            # lzfse.error
            raise FrameError(where, f"{name}: not LZFSE data ({exc})") from None
        h, w = self.intrinsics.shape
        arr = np.frombuffer(data, dtype)
        if arr.size != h * w:
            raise FrameError(where, f"{name}: {arr.size} values, the metadata says {w}x{h}")
        return arr.reshape(h, w)

    def _load(self, i):
        where = self.frame_paths[i]
        depth = to_metres(self._member(self._names[i], where, np.float32), 1.0, where)
        conf_name = self._names[i][:-len(".depth")] + ".conf"
        if self._threshold > 0 and conf_name in self._conf:
            conf = self._member(conf_name, where, np.uint8)
            depth[conf < self._threshold] = 0.0
        return depth


def open_r3d(path, options: TakeOptions) -> R3DTake:
    path = Path(path)
    if not path.is_file():
        raise TakeError(f"{path}: file not found")
    if is_red_raw(path):
        raise TakeError(f"{path}: a RED camera raw clip (.R3D video), not a Record3D recording")
    try:
        z = zipfile.ZipFile(path)
        names = z.namelist()
        meta_name = next((n for n in ("metadata", "metadata.json") if n in names), None)
        if meta_name is None:
            raise TakeError(f"{path}: not a Record3D recording (no 'metadata' in the archive)")
        meta = read_metadata(z.read(meta_name), f"{path}[{meta_name}]")
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, NotImplementedError, KeyError) as exc:
        raise TakeError(f"{path}: not a readable Record3D .r3d (zip) file ({exc})") from None
    depth = sorted((int(m.group(1)), n) for n in names if (m := _N.match(n)) and m.group(2) == "depth")
    if not depth:
        raise TakeError(f"{path}: no rgbd/N.depth frames in the archive")
    intr = intrinsics_from(meta, f"{path}[{meta_name}]", options)
    conf = {n for n in names if n.endswith(".conf")}
    take = R3DTake(path, intr, [n for _, n in depth], conf, int(options.confidence),
                   {k: meta.get(k) for k in ("cameraType", "fps", "w", "h", "dw", "dh")})
    return take


class R3DExportTake(StreamTake):
    format_name = "record3d-export"

    def _load(self, i):
        path = self.frame_paths[i]
        if not path.is_file():
            raise FrameError(path, "file not found")
        return to_metres(read_exr(path), 1.0, path)


def open_r3d_export(path, options: TakeOptions) -> R3DExportTake:
    root = Path(path)
    meta_path = root / "metadata.json"
    try:
        meta = read_metadata(meta_path.read_bytes(), meta_path)
    except OSError as exc:
        raise TakeError(f"{meta_path}: cannot read ({exc.strerror or exc})") from None
    folder = root / "rgbd" if (root / "rgbd").is_dir() else root
    exrs = sorted((int(m.group(1)), p) for p in folder.iterdir()
                  if (m := _N.match(p.name)) and m.group(2) == "exr")
    if not exrs:
        raise TakeError(f"{folder}: no N.exr depth frames")
    try:
        first = read_exr(exrs[0][1])
    except FrameError as exc:
        raise TakeError(f"first frame unreadable: {exc}") from None
    shape = first.shape
    intr = intrinsics_from(meta, meta_path, options, depth_shape=shape if "dw" not in meta else None)
    if intr.shape != shape:
        raise TakeError(f"{exrs[0][1]}: depth is {shape[1]}x{shape[0]}, metadata.json says dw x dh = "
                        f"{intr.width}x{intr.height}")
    take = R3DExportTake(root, intr, [p for _, p in exrs], meta={"cameraType": meta.get("cameraType")})
    take.colour = [str(p.with_suffix(".jpg")) for _, p in exrs]
    return take
