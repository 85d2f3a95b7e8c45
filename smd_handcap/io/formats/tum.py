"""TUM RGB-D benchmark folders (and tools that write them, e.g. many SLAM recorders).

    depth.txt            '# comment' lines, then 'TIMESTAMP depth/FILE.png' per frame
    depth/*.png          16-bit, value / 5000 = metres (`--depth-scale` overrides)
    rgb.txt, rgb/*.png   colour, the same way (matched to depth by nearest timestamp)

The files carry no intrinsics: `--intrinsics` gives them (FX,FY,CX,CY, a .json, or a preset:
tum-fr1, tum-fr2, tum-fr3 for the benchmark's three Kinects, tum-ros for ROS' default).
The frame rate is the median of the timestamps'.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..take import FrameError, TakeError
from .base import StreamTake, TakeOptions, fps_from_times, make_intrinsics, parse_intrinsics
from .images import decode, depth_of

TUM_SCALE = 1.0 / 5000.0


def read_list(path: Path) -> list[tuple[float, str]]:
    """(timestamp, relative path) lines of a TUM list file; TakeError naming the line."""
    try:
        text = path.read_text(encoding="utf-8", errors="strict")
    except (OSError, UnicodeDecodeError) as exc:
        raise TakeError(f"{path}: cannot read ({exc})") from None
    rows = []
    for k, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        try:
            t = float(parts[0])
            if len(parts) < 2 or not np.isfinite(t):
                raise ValueError
        except ValueError:
            raise TakeError(f"{path}: line {k}: expected 'TIMESTAMP FILE', got {line[:60]!r}") from None
        rows.append((t, parts[1]))
    if not rows:
        raise TakeError(f"{path}: lists no frames")
    return rows


class TumTake(StreamTake):
    format_name = "tum"

    def _load(self, i):
        path = self.frame_paths[i]
        return depth_of(path, decode(path), self.intrinsics.depth_scale)


def open_tum(path, options: TakeOptions) -> TumTake:
    root = Path(path)
    rows = read_list(root / "depth.txt")
    paths = [root / rel for _, rel in rows]
    for p in paths:
        if root.resolve() not in (root / p).resolve().parents:
            raise TakeError(f"{root / 'depth.txt'}: frame path {p} leaves the take folder")
    try:
        first = depth_of(paths[0], decode(paths[0]), TUM_SCALE)
    except FrameError as exc:
        raise TakeError(f"first frame unreadable: {exc}") from None
    h, w = first.shape
    scale = options.depth_scale or TUM_SCALE
    fps = options.fps or fps_from_times([t for t, _ in rows])
    if options.intrinsics is None:
        raise TakeError(f"{root}: a TUM folder has no intrinsics: give --intrinsics FX,FY,CX,CY or a "
                        "preset (tum-fr1, tum-fr2, tum-fr3, tum-ros)")
    intr = parse_intrinsics(options.intrinsics, w, h, str(root), depth_scale=scale, fps=fps)
    intr = make_intrinsics(root, w, h, intr.fx, intr.fy, intr.cx, intr.cy, scale, fps)
    take = TumTake(root, intr, paths, meta={"timestamps": [t for t, _ in rows]})
    if (root / "rgb.txt").is_file():
        try:
            rgb = read_list(root / "rgb.txt")
            times = np.array([t for t, _ in rgb])
            take.colour = [str(root / rgb[int(np.argmin(np.abs(times - t)))][1]) for t, _ in rows]
        except TakeError:
            take.colour = None
    return take
