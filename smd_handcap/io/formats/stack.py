"""Single-file stacks: one `.npy` of shape (F, H, W), or an `.npz` holding one.

- integers are depth units (x depth scale, default 0.001 m), floats metres, NaN = no data;
- an `.npz` keeps the stack under `depth` (or as its only array) and may carry its camera as
  scalars `fx`, `fy`, `cx`, `cy` (and `depth_scale`, `fps`); otherwise `--intrinsics`;
- read with allow_pickle=False: object arrays are refused;
- frames are read one at a time from the file (an uncompressed member is read in place,
  a compressed one streamed), never the whole stack into memory.
"""
from __future__ import annotations

import os
import struct
import zipfile
import zlib
from pathlib import Path

import numpy as np

from ..take import FrameError, TakeError
from .base import StreamTake, TakeOptions, frame_refs, make_intrinsics, parse_intrinsics, to_metres

MAX_FRAMES = 10_000_000


def _header(fp, source):
    """(shape, fortran, dtype) of an .npy stream positioned at its start; TakeError if bad."""
    try:
        version = np.lib.format.read_magic(fp)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fp)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fp)
        else:
            raise ValueError(f"unsupported .npy version {version}")
    except (ValueError, OSError, EOFError, SyntaxError, struct.error, TypeError) as exc:
        raise TakeError(f"{source}: not a readable .npy array ({exc})") from None
    if dtype.hasobject:
        raise TakeError(f"{source}: holds an object array (refused: allow_pickle=False)")
    return shape, fortran, dtype


class Stack(StreamTake):
    format_name = "stack"

    def __init__(self, root, intrinsics, n, dtype, fortran, opener, offset, source):
        super().__init__(root, intrinsics, frame_refs(root, n))
        self._dtype, self._opener, self._offset, self._source = dtype, opener, offset, source
        self._fortran = fortran
        self.sequential = offset is None
        self._frame_bytes = intrinsics.width * intrinsics.height * dtype.itemsize

    def _raw(self, i, fp=None):
        h, w = self.intrinsics.shape
        where = self.frame_paths[i]
        if self._offset is not None:            # bytes at a fixed place in the file: read in place
            fd = os.open(self.root, os.O_RDONLY)
            try:
                buf = os.pread(fd, self._frame_bytes, self._offset + i * self._frame_bytes)
            finally:
                os.close(fd)
        else:
            try:
                with self._opener() as f:
                    f.seek(self._start + i * self._frame_bytes)
                    buf = f.read(self._frame_bytes)
            except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError) as exc:
                raise FrameError(where, f"compressed member unreadable ({exc})") from None
        if len(buf) != self._frame_bytes:
            raise FrameError(where, "truncated: the file ends inside this frame")
        return np.frombuffer(buf, self._dtype).reshape(h, w)

    def _load(self, i):
        return to_metres(self._raw(i), self.intrinsics.depth_scale if self._dtype.kind in "ui" else 1.0,
                         self.frame_paths[i])

    def _iter_raw(self, start, stop):
        """Compressed member: one stream read forward (seeking in it starts over each time)."""
        h, w = self.intrinsics.shape
        scale = self.intrinsics.depth_scale if self._dtype.kind in "ui" else 1.0
        try:
            f = self._opener()
            f.seek(self._start + start * self._frame_bytes)
        except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError) as exc:
            raise TakeError(f"{self._source}: compressed member unreadable ({exc})") from None
        with f:
            for i in range(start, stop):
                try:
                    buf = f.read(self._frame_bytes)
                except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError) as exc:
                    buf = b""
                    yield i, None, f"compressed member unreadable ({exc})"
                    i += 1
                    for j in range(i, stop):
                        yield j, None, "after an unreadable part of the compressed member"
                    return
                if len(buf) != self._frame_bytes:
                    for j in range(i, stop):
                        yield j, None, "truncated: the file ends inside this frame"
                    return
                try:
                    yield i, to_metres(np.frombuffer(buf, self._dtype).reshape(h, w), scale,
                                       self.frame_paths[i]), None
                except FrameError as exc:
                    yield i, None, exc.reason


def open_stack(path, options: TakeOptions) -> Stack:
    path = Path(path)
    if not path.is_file():
        raise TakeError(f"{path}: file not found")
    cam = {}
    if path.suffix.lower() == ".npz" or zipfile.is_zipfile(path):
        try:
            z = zipfile.ZipFile(path)
            names = z.namelist()
        except (zipfile.BadZipFile, OSError, ValueError) as exc:
            raise TakeError(f"{path}: not a readable .npz ({exc})") from None
        arrays = [n[:-4] for n in names if n.endswith(".npy")]
        if "depth" in arrays:
            key = "depth"
        else:
            big = [a for a in arrays if a not in ("fx", "fy", "cx", "cy", "depth_scale", "fps")]
            if len(big) != 1:
                raise TakeError(f"{path}: expected a 'depth' array (or one array), has "
                                f"{', '.join(arrays) or 'none'}")
            key = big[0]
        for k in ("fx", "fy", "cx", "cy", "depth_scale", "fps"):
            if k in arrays:
                try:
                    with z.open(k + ".npy") as f:
                        v = np.lib.format.read_array(f, allow_pickle=False)
                    cam[k] = float(np.asarray(v).reshape(-1)[0])
                except (ValueError, OSError, EOFError, IndexError, TypeError, zipfile.BadZipFile,
                        struct.error, SyntaxError) as exc:
                    raise TakeError(f"{path}: array {k!r} unreadable ({exc})") from None
        info = z.getinfo(key + ".npy")
        try:
            with z.open(info) as f:
                shape, fortran, dtype = _header(f, f"{path}[{key}]")
                start = f.tell()
        except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
            raise TakeError(f"{path}: member {key!r} unreadable ({exc})") from None
        offset = None
        if info.compress_type == zipfile.ZIP_STORED:
            with open(path, "rb") as raw:
                raw.seek(info.header_offset)
                local = raw.read(30)
                if len(local) == 30 and local[:4] == b"PK\x03\x04":
                    n_name, n_extra = struct.unpack("<HH", local[26:30])
                    offset = info.header_offset + 30 + n_name + n_extra + start

        def opener(z=z, info=info):
            return z.open(info)
        source = f"{path}[{key}]"
    else:
        with open(path, "rb") as f:
            shape, fortran, dtype = _header(f, path)
            offset = f.tell()
        opener, start, source = None, 0, str(path)
    if len(shape) != 3:
        raise TakeError(f"{source}: expected a (frames, height, width) stack, got shape {shape}")
    if fortran:
        raise TakeError(f"{source}: Fortran-ordered stack not supported (save it C-ordered)")
    if dtype.kind not in "uif":
        raise TakeError(f"{source}: depth of type {dtype} (expected integers or floats)")
    n, h, w = shape
    if not 0 < n <= MAX_FRAMES or not 0 < h <= 16384 or not 0 < w <= 16384:
        raise TakeError(f"{source}: shape {shape} is not a take")
    if offset is not None and os.path.getsize(path) < offset + n * h * w * dtype.itemsize:
        raise TakeError(f"{source}: truncated (the header says {n} frames of {w}x{h}, the file is shorter)")
    scale = options.depth_scale or cam.get("depth_scale", 0.001)
    fps = options.fps or cam.get("fps", 30.0)
    if options.intrinsics is not None:
        intr = parse_intrinsics(options.intrinsics, w, h, source, depth_scale=scale, fps=fps)
    elif all(k in cam for k in ("fx", "fy", "cx", "cy")):
        intr = make_intrinsics(source, w, h, cam["fx"], cam["fy"], cam["cx"], cam["cy"], scale, fps)
    else:
        raise TakeError(f"{source}: no intrinsics (no fx, fy, cx, cy arrays): give --intrinsics "
                        "FX,FY,CX,CY, an intrinsics .json or a preset")
    take = Stack(path, make_intrinsics(source, w, h, intr.fx, intr.fy, intr.cx, intr.cy, scale, fps),
                 n, dtype.newbyteorder("=") if dtype.byteorder == "=" else dtype, fortran, opener, offset, source)
    take._start = start
    return take
