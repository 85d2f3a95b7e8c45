"""Depth captures as cameras write them, behind the one `Take` interface.

    take = open_take(path)                        # format detected from the file or folder
    take = open_take(path, "tum", TakeOptions(intrinsics="tum-fr1"))

| format            | path                                   | module       |
|-------------------|----------------------------------------|--------------|
| `take`            | the exchange folder (intrinsics.json + depth/) | io/take.py |
| `realsense`       | RealSense SDK `.bag` (ROS1 bag)        | realsense.py |
| `kinect`          | Azure Kinect / Orbbec Femto `.mkv`     | kinect.py    |
| `record3d`        | Record3D `.r3d`                        | record3d.py  |
| `record3d-export` | Record3D EXR + JPG export folder       | record3d.py  |
| `stray`           | Stray Scanner folder                   | stray.py     |
| `tum`             | TUM RGB-D folder (depth.txt)           | tum.py       |
| `sequence`        | folder of depth images (PNG, TIFF, PGM, EXR, NPY) | images.py |
| `nyu`             | NYU hand dataset's colour-encoded PNGs | images.py    |
| `stack`           | one `.npy` / `.npz` (F, H, W)          | stack.py     |

Detection looks at the content (a file's magic bytes, a folder's marker files), not only
names. Every failure is a `TakeError` (the take cannot be used; names the file and what is
wrong) or, for one frame, a `FrameError` (streamed as a lost frame).
"""
from __future__ import annotations

from pathlib import Path

from ..take import DEPTH_DIR, INTRINSICS_FILE, FrameError, Take, TakeError
from .base import PRESETS, StreamTake, TakeOptions

FORMATS = ("take", "realsense", "kinect", "record3d", "record3d-export", "stray", "tum",
           "sequence", "nyu", "stack")
# file suffixes that name a single-file take (the Blender file browser's filter, import's picking)
FILE_SUFFIXES = (".bag", ".mkv", ".r3d", ".npy", ".npz")

__all__ = ["FORMATS", "FILE_SUFFIXES", "PRESETS", "StreamTake", "TakeOptions", "TakeError", "FrameError",
           "detect", "open_take", "describe"]


def detect(path) -> str:
    """The format name of the take at `path`; TakeError if it is none of them."""
    p = Path(path)
    if not p.exists():
        raise TakeError(f"{p}: take not found")
    if p.is_dir():
        if (p / INTRINSICS_FILE).is_file() and not (p / "depth.txt").is_file():
            return "take"
        if (p / DEPTH_DIR).is_dir() and ((p / "camera_matrix.csv").is_file() or (p / "odometry.csv").is_file()):
            return "stray"
        if (p / "depth.txt").is_file():
            return "tum"
        if (p / "metadata.json").is_file():
            return "record3d-export"
        try:
            empty = not any(p.iterdir())
        except OSError as exc:
            raise TakeError(f"{p}: cannot list ({exc.strerror or exc})") from None
        if empty:
            raise TakeError(f"{p}: empty folder: no depth frames, no {INTRINSICS_FILE} (a take folder holds "
                            f"{INTRINSICS_FILE} + {DEPTH_DIR}/, or open a camera's recording)")
        return "sequence"
    try:
        with open(p, "rb") as f:
            head = f.read(16)
    except OSError as exc:
        raise TakeError(f"{p}: cannot read ({exc.strerror or exc})") from None
    suffix = p.suffix.lower()
    if head.startswith(b"#ROSBAG V"):
        return "realsense"
    if head.startswith(b"\x1a\x45\xdf\xa3"):
        return "kinect"
    if head.startswith(b"\x93NUMPY"):
        return "stack"
    if head[4:8] in (b"RED1", b"RED2"):
        raise TakeError(f"{p}: a RED camera raw clip (.R3D video), not a Record3D recording")
    if head.startswith(b"PK\x03\x04") or head.startswith(b"PK\x05\x06"):
        if suffix == ".npz":
            return "stack"
        import zipfile
        try:
            names = zipfile.ZipFile(p).namelist()
        except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
            raise TakeError(f"{p}: a broken zip archive ({exc})") from None
        if "metadata" in names or any(n.endswith(".depth") for n in names):
            return "record3d"
        if any(n.endswith(".npy") for n in names):
            return "stack"
        raise TakeError(f"{p}: a zip archive that is neither a Record3D .r3d nor an .npz stack")
    known = {".bag": "a ROS bag", ".mkv": "a Matroska file", ".r3d": "a Record3D recording (zip)",
             ".npy": "a NumPy .npy file", ".npz": "a NumPy .npz file"}
    if suffix in known:
        what = "empty" if not head else "truncated or corrupt"
        raise TakeError(f"{p}: {what}: does not start like {known[suffix]}")
    if p.name == INTRINSICS_FILE or p.parent.name == DEPTH_DIR:
        folder = p.parent.parent if p.parent.name == DEPTH_DIR else p.parent
        raise TakeError(f"{p}: a file inside a take: open the take folder {folder}")
    raise TakeError(f"{p}: not a depth take (expected a take folder, .bag, .mkv, .r3d, .npy or .npz)")


def open_take(path, format: str | None = None, options: TakeOptions | None = None) -> Take:
    """Open the take at `path` (format detected unless given). Raises TakeError."""
    options = options or TakeOptions()
    name = format or detect(path)
    if name not in FORMATS:
        raise TakeError(f"unknown format {name!r} (known: {', '.join(FORMATS)})")
    path = Path(path)
    if not path.exists():
        raise TakeError(f"{path}: take not found")
    single = name in ("realsense", "kinect", "record3d", "stack")
    if single and path.is_dir():
        raise TakeError(f"{path}: a folder, but format {name} is a single file")
    if not single and not path.is_dir():
        raise TakeError(f"{path}: a file, but format {name} is a folder")
    try:
        if name == "take":
            from ..take import Take as FolderTake
            return FolderTake._open_folder(path)
        if name == "realsense":
            from .realsense import open_bag as opener
        elif name == "kinect":
            from .kinect import open_mkv as opener
        elif name == "record3d":
            from .record3d import open_r3d as opener
        elif name == "record3d-export":
            from .record3d import open_r3d_export as opener
        elif name == "stray":
            from .stray import open_stray as opener
        elif name == "tum":
            from .tum import open_tum as opener
        elif name == "stack":
            from .stack import open_stack as opener
        elif name == "nyu":
            from .images import open_sequence
            return _first_frame_ok(open_sequence(path, options, nyu=True))
        else:
            from .images import open_sequence as opener
        return _first_frame_ok(opener(path, options))
    except FrameError as exc:
        raise TakeError(f"first frame unreadable: {exc}") from None
    except (TakeError, ImportError):
        raise
    except (OSError, ValueError) as exc:
        raise TakeError(f"{path}: cannot read as {name} ({exc})") from None


def _first_frame_ok(take: StreamTake) -> StreamTake:
    """Decode frame 0 once, so a take of unreadable frames fails at open, not mid-track
    (an all-zero first frame is allowed, as for the exchange format)."""
    try:
        depth = take._load(0)
    except FrameError as exc:
        if "missing" in exc.reason:      # a gap at the start: the next frames decide
            return take
        raise TakeError(f"first frame unreadable: {exc}") from None
    if depth.shape != take.intrinsics.shape:
        raise TakeError(f"{take.frame_paths[0]}: frame is {depth.shape[1]}x{depth.shape[0]}, the take "
                        f"{take.intrinsics.width}x{take.intrinsics.height}")
    return take


def describe(take: Take, max_frames: int | None = None) -> dict:
    """What `info` prints: format, frames, size, fps, intrinsics (depth pixels), depth unit and
    the depth range over the frames read (all, or the first max_frames)."""
    intr = take.intrinsics
    lo, hi, read, lost = float("inf"), 0.0, 0, 0
    stop = len(take) if max_frames is None else min(len(take), max_frames)
    for fr in take.frames(0, stop):
        read += 1
        if fr.depth is None:
            lost += 1
            continue
        d = fr.depth[fr.depth > 0]
        if d.size:
            lo, hi = min(lo, float(d.min())), max(hi, float(d.max()))
    fmt = getattr(take, "format_name", None) or "take"
    return {"format": fmt, "path": str(take.root), "frames": len(take), "width": intr.width,
            "height": intr.height, "fps": intr.fps, "fx": intr.fx, "fy": intr.fy, "cx": intr.cx,
            "cy": intr.cy, "depth_unit_m": getattr(take, "depth_unit", intr.depth_scale),
            "depth_min_m": lo if read > lost and lo != float("inf") else None,
            "depth_max_m": hi if read > lost and hi > 0 else None,
            "frames_read": read, "frames_lost": lost}
