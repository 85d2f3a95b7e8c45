"""The take exchange format: a folder of depth frames plus the camera that recorded them.

Layout::

    TAKE/
      intrinsics.json        {"width", "height", "fx", "fy", "cx", "cy", "depth_scale", "fps"}
      depth/000000.png       one depth image per frame
      depth/000001.png
      ...

- Frames are 16-bit single-channel PNGs: stored value x depth_scale = depth in metres
  (z along the optical axis, see `camera.py`), 0 = no data. With the default
  depth_scale = 0.001 the values are millimetres.
- Also read, as written by depth-camera tools: 16-bit single-channel TIFF (`.tif`/`.tiff`,
  same units as PNG) and NumPy `.npy` frames (uint16 in depth units like PNG, or
  float32/float64 already in metres, where NaN or 0 = no data).
- One format per take. Frames are ordered by the frame number in the file name (the last
  run of digits: `000012.png`, `depth_12.png`, `frame-12.tif`), not by string order;
  the number need not start at 0 or be contiguous.
- Every frame has the width and height of intrinsics.json.

Reading: `Take.open(path)` checks the folder, intrinsics and frame list without loading frames
(raises `TakeError`); `take.read(i)` returns depth (H,W) float32 metres, 0 = no data (raises
`FrameError` for a bad frame); `take.frames()` streams `Frame` records and reports a bad frame
in the middle as `error` instead of stopping. Writing: `write_take`, `write_frame`.
"""
from __future__ import annotations

import os
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import cv2
import numpy as np

from ..depth.camera import Intrinsics, IntrinsicsError

INTRINSICS_FILE = "intrinsics.json"
DEPTH_DIR = "depth"
# Extension -> format name; .tif and .tiff are one format.
FORMATS = {".png": "png", ".tif": "tiff", ".tiff": "tiff", ".npy": "npy"}
_NUMBER = re.compile(r"(\d+)(?!.*\d)")


class TakeError(Exception):
    """The take as a whole cannot be used; the message names the file or folder."""


class FrameError(ValueError):
    """One frame cannot be used; `path` is the file, `reason` says why."""

    def __init__(self, path, reason: str):
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


@dataclass(frozen=True)
class Frame:
    """One streamed frame: depth (H,W) float32 m (0 = no data), or None with `error` set."""

    index: int
    path: Path
    depth: np.ndarray | None
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


def frame_number(path) -> int | None:
    """The frame number in a file name: its last run of digits (None if there is none)."""
    m = _NUMBER.search(Path(path).stem)
    return int(m.group(1)) if m else None


class Take:
    """A depth take on disk. Open with `Take.open(path)`."""

    def __init__(self, root: Path, intrinsics: Intrinsics, frame_paths: list[Path]):
        self.root = root
        self.intrinsics = intrinsics
        self.frame_paths = frame_paths

    @classmethod
    def open(cls, path, format: str | None = None, options=None) -> "Take":
        """Open a take: this exchange folder, or any camera format of `io/formats/` (a .bag,
        .mkv, .r3d, Stray Scanner / TUM / image folder, .npy/.npz stack), detected from the
        path unless `format` names it; `options` (formats.TakeOptions) gives what a format
        may lack (intrinsics, depth scale, fps, confidence threshold). Raises TakeError."""
        from .formats import open_take
        return open_take(path, format, options)

    @classmethod
    def _open_folder(cls, path) -> "Take":
        """Validate the folder, intrinsics.json and frame list; frames are not loaded.

        The first frame is decoded once so a take of unreadable files (wrong format, size or
        bit depth) fails here, not mid-track. An all-zero first frame is allowed: cameras
        often record a few empty frames while warming up.
        """
        root = Path(path)
        if not root.is_dir():
            raise TakeError(f"{root}: take folder not found" if not root.exists()
                            else f"{root}: not a folder")
        try:
            intr = Intrinsics.from_json(root / INTRINSICS_FILE)
        except IntrinsicsError as exc:
            raise TakeError(f"invalid take {root}: {exc}") from None
        depth_dir = root / DEPTH_DIR
        if not depth_dir.is_dir():
            raise TakeError(f"{depth_dir}: depth folder not found")
        paths = _list_frames(depth_dir)
        take = cls(root, intr, paths)
        try:
            _decode(paths[0], intr)
        except FrameError as exc:
            raise TakeError(f"first frame unreadable: {exc}") from None
        return take

    def __len__(self) -> int:
        return len(self.frame_paths)

    def __repr__(self) -> str:
        i = self.intrinsics
        return f"Take({str(self.root)!r}, {len(self)} frames, {i.width}x{i.height} @ {i.fps:g} fps)"

    @property
    def format(self) -> str:
        return FORMATS[self.frame_paths[0].suffix.lower()]

    def read(self, i: int) -> np.ndarray:
        """Frame i -> depth (H,W) float32 m, 0 = no data. Raises FrameError for a bad frame."""
        return read_frame(self.frame_paths[i], self.intrinsics)

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        """Stream frames [start, stop) in order; a bad frame yields depth None, error set.
        A few frames are decoded ahead by two threads (formats/base.py: read_ahead)."""
        from .formats.base import read_ahead
        yield from read_ahead(self._frame, range(start, len(self) if stop is None else min(stop, len(self))))

    def _frame(self, i: int) -> Frame:
        path = self.frame_paths[i]
        try:
            return Frame(i, path, read_frame(path, self.intrinsics), None)
        except FrameError as exc:
            return Frame(i, path, None, exc.reason)

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()


def _list_frames(depth_dir: Path) -> list[Path]:
    """Frame files in depth_dir sorted by frame number; one format only."""
    files = [p for p in depth_dir.iterdir()
             if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in FORMATS]
    if not files:
        raise TakeError(f"{depth_dir}: no depth frames (expected "
                        f"{', '.join(sorted(set('*' + e for e in FORMATS)))} files)")
    kinds = sorted({FORMATS[p.suffix.lower()] for p in files})
    if len(kinds) > 1:
        raise TakeError(f"{depth_dir}: mixed frame formats ({', '.join(kinds)}); "
                        "a take must use one format")
    unnumbered = [p.name for p in files if frame_number(p) is None]
    if unnumbered:
        raise TakeError(f"{depth_dir}: frame file(s) without a frame number: "
                        f"{', '.join(sorted(unnumbered)[:3])}")
    files.sort(key=lambda p: (frame_number(p), p.name))
    numbers = [frame_number(p) for p in files]
    dupes = sorted({n for n, m in zip(numbers, numbers[1:]) if n == m})
    if dupes:
        raise TakeError(f"{depth_dir}: frame number {dupes[0]} appears more than once")
    return files


def read_frame(path, intrinsics: Intrinsics) -> np.ndarray:
    """One frame file -> depth (H,W) float32 m, 0 = no data; FrameError names the file."""
    path = Path(path)
    depth = _decode(path, intrinsics)
    if not np.any(depth > 0):
        raise FrameError(path, "no depth at all (every pixel is 0 / no data)")
    return depth


def _decode(path: Path, intr: Intrinsics) -> np.ndarray:
    """Decode and check format, bit depth and size; depth (H,W) float32 m."""
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise FrameError(path, f"unknown frame format '{path.suffix}'")
    if FORMATS[suffix] == "npy":
        return _read_npy(path, intr)
    return _read_image(path, intr)


def _read_image(path: Path, intr: Intrinsics) -> np.ndarray:
    if not path.is_file():
        raise FrameError(path, "file not found")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FrameError(path, "unreadable or corrupt image file")
    if img.ndim != 2:
        kind = {2: "grey + alpha", 3: "RGB colour", 4: "RGBA colour"}.get(img.shape[2], "multi-channel")
        raise FrameError(path, f"expected a single-channel depth image, got {img.shape[2]} "
                               f"channels ({kind} image, {img.dtype}); export depth as 16-bit grey")
    if img.dtype != np.uint16:
        bits = img.dtype.itemsize * 8
        raise FrameError(path, f"expected 16-bit depth, got {bits}-bit ({img.dtype}) image")
    _check_size(path, img.shape, intr)
    return np.multiply(img, np.float32(intr.depth_scale), dtype=np.float32)   # one pass, no copy first


def _read_npy(path: Path, intr: Intrinsics) -> np.ndarray:
    try:
        arr = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise FrameError(path, "file not found") from None
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:   # (zip bytes: np.load tries .npz)
        raise FrameError(path, f"unreadable or corrupt .npy file ({exc})") from None
    if not isinstance(arr, np.ndarray) or arr.ndim != 2:
        raise FrameError(path, f"expected a 2-D depth array, got shape {getattr(arr, 'shape', '?')}")
    _check_size(path, arr.shape, intr)
    if arr.dtype == np.uint16:
        return arr.astype(np.float32) * np.float32(intr.depth_scale)
    if arr.dtype in (np.float32, np.float64):
        depth = arr.astype(np.float32)
        bad = ~np.isnan(depth) & (~np.isfinite(depth) | (depth < 0))
        if bad.any():
            raise FrameError(path, f"{int(bad.sum())} pixel(s) hold infinite or negative depth")
        return np.nan_to_num(depth, nan=0.0)
    raise FrameError(path, f"expected uint16 (depth units) or float32/float64 (metres) array, "
                           f"got {arr.dtype}")


def _check_size(path: Path, shape, intr: Intrinsics) -> None:
    h, w = shape[:2]
    if (h, w) != (intr.height, intr.width):
        raise FrameError(path, f"frame is {w}x{h} but intrinsics.json says "
                               f"{intr.width}x{intr.height} (width x height)")


# ----- writing ----------------------------------------------------------------------------

def quantise(depth_m, intrinsics: Intrinsics) -> np.ndarray:
    """depth (H,W) m -> uint16 depth units: rounded, clipped to 0..65535, NaN/neg -> 0."""
    d = np.asarray(depth_m, dtype=np.float64) / intrinsics.depth_scale
    d = np.nan_to_num(d, nan=0.0, posinf=65535.0, neginf=0.0)
    return np.clip(np.rint(d), 0, 65535).astype(np.uint16)


def write_frame(path, depth_m, intrinsics: Intrinsics) -> Path:
    """Write one depth (H,W) m frame as a 16-bit PNG, atomically. Returns the path."""
    path = Path(path)
    depth_m = np.asarray(depth_m)
    if depth_m.shape != intrinsics.shape:
        raise ValueError(f"{path}: depth has shape {depth_m.shape}, intrinsics say "
                         f"{intrinsics.shape} (H, W)")
    img = quantise(depth_m, intrinsics)
    # The temp name keeps the .png suffix so cv2 picks the PNG encoder.
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}.png")
    if not cv2.imwrite(str(tmp), img):
        raise OSError(f"{path}: cv2.imwrite failed")
    os.replace(tmp, path)
    return path


def write_take(path, intrinsics: Intrinsics, depth_frames_m: Iterable, *, start: int = 0,
               overwrite: bool = False) -> Path:
    """Write a take folder: intrinsics.json and depth/NNNNNN.png from an iterable of (H,W) m.

    Streams: frames are written as they come, so a generator keeps memory flat.
    Frame files are numbered from `start`. A depth folder that already holds frames raises
    FileExistsError (stale frames would silently lengthen the take) unless `overwrite`,
    which deletes them first. Returns the take folder.
    """
    root = Path(path)
    depth_dir = root / DEPTH_DIR
    depth_dir.mkdir(parents=True, exist_ok=True)
    old = [p for p in depth_dir.iterdir() if p.is_file() and p.suffix.lower() in FORMATS]
    if old and not overwrite:
        raise FileExistsError(f"{depth_dir}: already holds {len(old)} frame file(s); "
                              "pass overwrite=True to replace the take")
    for p in old:
        p.unlink()
    intrinsics.save(root / INTRINSICS_FILE)
    for k, depth in enumerate(depth_frames_m):
        write_frame(depth_dir / f"{start + k:06d}.png", depth, intrinsics)
    return root
