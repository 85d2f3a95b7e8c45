"""Image sequences: a folder of numbered depth images, one per frame.

- 16-bit single-channel PNG, TIFF or PGM (`.pgm`, binary P5, 16-bit): stored value x
  depth scale = metres (default 0.001: millimetres; `--depth-scale`);
- OpenEXR (`.exr`) float16/float32 depth in metres, the first of the channels Z, Y, R, or the only one;
- `.npy` per frame: integers in depth units, floats in metres;
- the NYU hand pose dataset's colour-encoded depth (format `nyu`): RGB PNGs with
  millimetres = green << 8 | blue, NYU's Kinect intrinsics unless given.

Frames are ordered by the frame number in the file name (its last run of digits); a gap
in the numbering is kept as missing frames (lost, not silently closed up). Intrinsics come
from an `intrinsics.json` in the folder or its parent, or from `--intrinsics` (FX,FY,CX,CY,
a preset, or a .json).
"""
from __future__ import annotations

import zipfile
from pathlib import Path

import cv2
import numpy as np

from ..take import INTRINSICS_FILE, FrameError, TakeError, frame_number
from .base import StreamTake, TakeOptions, make_intrinsics, parse_intrinsics, to_metres, with_fps

SUFFIXES = {".png": "png", ".tif": "tiff", ".tiff": "tiff", ".pgm": "pgm", ".exr": "exr", ".npy": "npy"}
MAX_GAP = 100000                # more missing frame numbers than this is not a take


def decode(path: Path) -> np.ndarray:
    """One image file -> its array as stored (uint16 / float / uint8 colour...). FrameError."""
    suffix = path.suffix.lower()
    if not path.is_file():
        raise FrameError(path, "file not found")
    if suffix == ".exr":
        return read_exr(path)
    if suffix == ".npy":
        try:
            arr = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:   # (zip bytes: np.load tries .npz)
            raise FrameError(path, f"unreadable or corrupt .npy file ({exc})") from None
        if not isinstance(arr, np.ndarray):
            raise FrameError(path, "not a single array")
        return arr
    try:
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise FrameError(path, f"unreadable image ({str(exc).strip().splitlines()[-1]})") from None
    if img is None:
        raise FrameError(path, "unreadable or corrupt image file")
    return img


def read_exr(path: Path) -> np.ndarray:
    """Depth from an OpenEXR file: channel Z, Y, R or the only one, float32."""
    import OpenEXR
    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:
            channels = f.channels()
            name = next((c for c in ("Z", "Y", "R", "depth", "Depth") if c in channels), None)
            if name is None:
                if len(channels) != 1:
                    raise FrameError(path, f"EXR without a depth channel (Z, Y or R): has {', '.join(channels)}")
                name = next(iter(channels))
            pix = np.asarray(channels[name].pixels)
    except FrameError:
        raise
    except Exception as exc:        # OpenEXR raises RuntimeError / ValueError for bad files
        raise FrameError(path, f"unreadable or corrupt EXR file ({exc})") from None
    if pix.ndim != 2 or pix.dtype.kind not in "fu":
        raise FrameError(path, f"EXR channel {name} is {pix.dtype} {pix.shape}, expected a 2-D depth image")
    return pix.astype(np.float32) if pix.dtype.kind == "f" else pix


def depth_of(path: Path, img: np.ndarray, scale: float, nyu: bool = False) -> np.ndarray:
    """A decoded image -> depth (H,W) float32 m; FrameError for 8-bit or colour images."""
    if nyu:
        if img.ndim != 3 or img.shape[2] < 3 or img.dtype != np.uint8:
            raise FrameError(path, f"expected an 8-bit RGB PNG in NYU's depth encoding, got "
                                   f"{img.dtype} with {1 if img.ndim == 2 else img.shape[2]} channel(s)")
        mm = (img[..., 1].astype(np.uint16) << 8) | img[..., 0].astype(np.uint16)   # BGR: G<<8 | B
        return mm.astype(np.float32) * np.float32(scale)
    if img.ndim != 2:
        ch = img.shape[2] if img.ndim == 3 else "?"
        raise FrameError(path, f"expected a single-channel depth image, got {ch} channels "
                               f"({img.dtype}); export depth as 16-bit grey")
    if img.dtype == np.uint8 or img.dtype == np.int8:
        raise FrameError(path, "expected 16-bit depth, got an 8-bit image (a preview, not depth)")
    if img.dtype.kind == "f":
        return to_metres(img, 1.0, path)
    if img.dtype.kind in "ui":
        return to_metres(img, scale, path)
    raise FrameError(path, f"depth of type {img.dtype}")


def list_numbered(folder: Path, suffixes) -> list[Path]:
    """Numbered frame files of one kind in `folder`, sorted by number. TakeError if none/mixed."""
    try:
        files = [p for p in folder.iterdir() if p.is_file() and not p.name.startswith(".")
                 and p.suffix.lower() in suffixes]
    except OSError as exc:
        raise TakeError(f"{folder}: cannot list ({exc.strerror or exc})") from None
    if not files:
        raise TakeError(f"{folder}: no depth frames (expected {', '.join(sorted(set(suffixes)))} files)")
    kinds = sorted({p.suffix.lower().replace(".tiff", ".tif") for p in files})
    if len(kinds) > 1:
        raise TakeError(f"{folder}: mixed frame formats ({', '.join(kinds)}); a take must use one format")
    numbered = [p for p in files if frame_number(p) is not None]
    if not numbered:
        raise TakeError(f"{folder}: frame files without frame numbers ({files[0].name})")
    numbered.sort(key=lambda p: (frame_number(p), p.name))
    nums = [frame_number(p) for p in numbered]
    for a, b in zip(nums, nums[1:]):
        if a == b:
            raise TakeError(f"{folder}: frame number {a} appears more than once")
    return numbered


def with_gaps(files: list[Path]) -> tuple[list[Path], list[bool]]:
    """Frame paths with the numbering's gaps filled by the names the missing files would have."""
    first, last = frame_number(files[0]), frame_number(files[-1])
    if last - first + 1 > len(files) + MAX_GAP:
        raise TakeError(f"{files[0].parent}: frame numbers {first}..{last} leave more than "
                        f"{MAX_GAP} frames missing")
    by_num = {frame_number(p): p for p in files}
    width = len(str(frame_number(files[0])))
    proto = files[0]
    paths, present = [], []
    for n in range(first, last + 1):
        p = by_num.get(n)
        if p is None:
            p = proto.with_name(f"{n:0{max(width, 6)}d}{proto.suffix}  (missing)")
        paths.append(p)
        present.append(n in by_num)
    return paths, present


class ImageSequence(StreamTake):
    format_name = "sequence"

    def __init__(self, root, intrinsics, paths, present, *, nyu=False, depth_dir=None):
        super().__init__(root, intrinsics, paths)
        self._present = present
        self._nyu = nyu
        self.depth_dir = depth_dir
        if nyu:
            self.format_name = "nyu"

    def _load(self, i):
        path = self.frame_paths[i]
        if not self._present[i]:
            raise FrameError(path, "frame file missing (gap in the frame numbering)")
        return depth_of(path, decode(path), self.intrinsics.depth_scale, self._nyu)


def open_sequence(path, options: TakeOptions, nyu: bool = False) -> ImageSequence:
    root = Path(path)
    if not root.is_dir():
        raise TakeError(f"{root}: not a folder of depth images")
    folder = root / "depth" if (root / "depth").is_dir() else root
    suffixes = {".png"} if nyu else SUFFIXES
    files = list_numbered(folder, suffixes)
    paths, present = with_gaps(files)
    first = depth_of(files[0], decode(files[0]), 0.001, nyu)
    h, w = first.shape
    scale = options.depth_scale or 0.001
    spec = options.intrinsics
    if spec is None:
        for cand in (root / INTRINSICS_FILE, folder / INTRINSICS_FILE, root.parent / INTRINSICS_FILE):
            if cand.is_file():
                spec = cand
                break
    if spec is None and nyu:
        spec = "nyu"
    if spec is None:
        raise TakeError(f"{root / INTRINSICS_FILE}: not found, so no intrinsics: give --intrinsics "
                        "FX,FY,CX,CY, an intrinsics .json or a preset (tum-fr1, tum-fr2, tum-fr3, tum-ros, nyu)")
    intr = parse_intrinsics(spec, w, h, str(root), depth_scale=scale, fps=options.fps or 30.0)
    if options.depth_scale:
        intr = make_intrinsics(root, w, h, intr.fx, intr.fy, intr.cx, intr.cy, options.depth_scale, intr.fps)
    intr = with_fps(intr, options.fps)
    return ImageSequence(root, intr, paths, present, nyu=nyu, depth_dir=folder)
