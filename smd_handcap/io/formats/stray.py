"""Stray Scanner (iPhone / iPad LiDAR) datasets, as the app's docs/format.md describes them.

    camera_matrix.csv     3x3 intrinsic matrix at the RGB video's resolution (comma separated)
    odometry.csv          header line, then per frame: timestamp, frame, pose, fx, fy, cx, cy, ...
                          (columns read by their header names; older files lack fx..cy)
    depth/000000.png      16-bit millimetres, 256x192 (older versions: depth/000000.npy, uint16 mm)
    confidence/000000.png 0, 1, 2 (low, medium, high): pixels below `confidence` are dropped
    rgb.mp4               the colour video (its size, read from the MP4 header, scales K to depth)

Intrinsics: odometry.csv's first frame's fx, fy, cx, cy when present, else camera_matrix.csv,
scaled from the RGB size to the depth size. The RGB size comes from rgb.mp4's track header;
without rgb.mp4 the app's 1920x1440 is assumed. fps from odometry.csv's timestamps.
"""
from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np

from ..take import FrameError, TakeError, frame_number
from .base import StreamTake, TakeOptions, fps_from_times, make_intrinsics, parse_intrinsics
from .images import decode, depth_of, list_numbered, with_gaps

APP_RGB_SIZE = (1920, 1440)


def mp4_video_size(path: Path) -> tuple[int, int] | None:
    """(width, height) of the first video track of an MP4 (its tkhd box), or None."""
    try:
        data = path.open("rb")
    except OSError:
        return None
    with data:
        def boxes(end, depth=0):
            while data.tell() + 8 <= end:
                start = data.tell()
                head = data.read(8)
                if len(head) < 8:
                    return
                size, kind = struct.unpack(">I4s", head)
                if size == 1:
                    size = struct.unpack(">Q", data.read(8))[0]
                elif size == 0:
                    size = end - start
                if size < 8 or start + size > end:
                    return
                yield start, size, kind
                data.seek(start + size)

        def find(end, depth=0):
            for start, size, kind in list(boxes(end)):
                if kind in (b"moov", b"trak") and depth < 4:
                    data.seek(start + 8)
                    got = find(start + size, depth + 1)
                    if got:
                        return got
                elif kind == b"tkhd":
                    data.seek(start + 8)
                    body = data.read(size - 8)
                    if len(body) >= 84:
                        w, h = struct.unpack(">II", body[-8:])
                        if w >> 16 and h >> 16:
                            return (w >> 16, h >> 16)
            return None
        try:
            return find(path.stat().st_size)
        except (OSError, struct.error):
            return None


def read_csv_header(path: Path) -> tuple[list[str], list[list[str]]]:
    try:
        lines = [ln for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip()]
    except (OSError, UnicodeDecodeError) as exc:
        raise TakeError(f"{path}: cannot read ({exc})") from None
    if not lines:
        raise TakeError(f"{path}: empty")
    header = [c.strip() for c in lines[0].split(",")]
    return header, [[c.strip() for c in ln.split(",")] for ln in lines[1:]]


def read_camera_matrix(path: Path) -> np.ndarray:
    try:
        rows = [ln for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip()]
        K = np.array([[float(v) for v in ln.split(",")] for ln in rows], np.float64)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise TakeError(f"{path}: not a 3x3 comma-separated matrix ({exc})") from None
    if K.shape != (3, 3):
        raise TakeError(f"{path}: expected a 3x3 matrix, got {K.shape[0]} row(s)")
    return K


class StrayTake(StreamTake):
    format_name = "stray"

    def __init__(self, root, intrinsics, paths, present, conf_dir, threshold, meta):
        super().__init__(root, intrinsics, paths, meta=meta)
        self._present, self._conf_dir, self._threshold = present, conf_dir, threshold
        video = Path(root) / "rgb.mp4"
        if video.is_file():                  # the app writes one video frame per depth frame
            self.colour = [frame_number(q) for q in paths]
            self._video, self._capture, self._next = video, None, 0

    def _colour(self, k: int):
        """Video frame k of rgb.mp4 (BGR, the video's own size), decoded by OpenCV's FFmpeg;
        read on from the last frame where the next one is asked for, else sought to."""
        if self._capture is None:
            self._capture = cv2.VideoCapture(str(self._video))
            self._next = 0
            if not self._capture.isOpened():
                raise FrameError(self._video, "colour video unreadable")
        if k != self._next:
            self._capture.set(cv2.CAP_PROP_POS_FRAMES, k)
        ok, img = self._capture.read()
        self._next = k + 1
        return img if ok else None

    def _load(self, i):
        path = self.frame_paths[i]
        if not self._present[i]:
            raise FrameError(path, "frame file missing (gap in the frame numbering)")
        depth = depth_of(path, decode(path), self.intrinsics.depth_scale)
        if self._threshold > 0 and self._conf_dir is not None:
            cpath = self._conf_dir / f"{frame_number(path):06d}.png"
            if cpath.is_file():
                conf = cv2.imread(str(cpath), cv2.IMREAD_UNCHANGED)
                if conf is None or conf.shape[:2] != depth.shape:
                    raise FrameError(cpath, "confidence map unreadable or not the depth's size")
                if conf.ndim == 3:
                    conf = conf[..., 0]
                depth[conf < self._threshold] = 0.0
        return depth


def open_stray(path, options: TakeOptions) -> StrayTake:
    root = Path(path)
    depth_dir = root / "depth"
    if not depth_dir.is_dir():
        raise TakeError(f"{depth_dir}: depth folder not found")
    files = list_numbered(depth_dir, {".png", ".npy"})
    paths, present = with_gaps(files)
    try:
        first = depth_of(files[0], decode(files[0]), 0.001)
    except FrameError as exc:
        raise TakeError(f"first frame unreadable: {exc}") from None
    h, w = first.shape
    K, times = None, []
    odo = root / "odometry.csv"
    if odo.is_file():
        header, rows = read_csv_header(odo)
        col = {name: k for k, name in enumerate(header)}
        if "timestamp" in col:
            try:
                times = [float(r[col["timestamp"]]) for r in rows if len(r) > col["timestamp"]]
            except ValueError:
                times = []
        if rows and all(c in col for c in ("fx", "fy", "cx", "cy")):
            try:
                fx, fy, cx, cy = (float(rows[0][col[c]]) for c in ("fx", "fy", "cx", "cy"))
                K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
            except (ValueError, IndexError):
                raise TakeError(f"{odo}: first frame's fx, fy, cx, cy are not numbers") from None
    if K is None and (root / "camera_matrix.csv").is_file():
        K = read_camera_matrix(root / "camera_matrix.csv")
    fps = options.fps or fps_from_times(times, 60.0)
    scale = options.depth_scale or 0.001
    if options.intrinsics is not None:
        intr = parse_intrinsics(options.intrinsics, w, h, str(root), depth_scale=scale, fps=fps)
    elif K is None:
        raise TakeError(f"{root}: no intrinsics (camera_matrix.csv missing and odometry.csv has no fx, fy, cx, cy)")
    else:
        mp4 = root / "rgb.mp4"
        rgb = mp4_video_size(mp4) if mp4.is_file() else None
        rw, rh = rgb or APP_RGB_SIZE
        if rw < rh and w > h:               # a portrait video header of a landscape sensor
            rw, rh = rh, rw
        rgb_intr = make_intrinsics(root / "camera_matrix.csv", rw, rh, K[0, 0], K[1, 1], K[0, 2], K[1, 2],
                                   scale, fps)
        intr = rgb_intr.scaled(w, h)
    intr = make_intrinsics(root, w, h, intr.fx, intr.fy, intr.cx, intr.cy, scale, fps)
    conf_dir = root / "confidence"
    return StrayTake(root, intr, paths, present, conf_dir if conf_dir.is_dir() else None,
                     int(options.confidence), {"timestamps": times})
