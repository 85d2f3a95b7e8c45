"""What every camera-format reader shares: the streamed take, its checks and its options.

A reader is a `StreamTake` (a `Take`, so the tracker, the CLI and Blender use it unchanged):
it knows its frame count and intrinsics at open (reading headers and indexes only) and
decodes one frame in `_load(i)` (raw depth as the file stores it, with the unit it says).
`read(i)` checks and converts that frame (metres, 0 = no data); `frames(start, stop)` streams
with a small read-ahead (READ_AHEAD frames decoded ahead by two threads, or one thread for a
reader that can only go forward), so memory does not grow with the take's length.

Errors: `TakeError` for a take that cannot be used at all (the message names the file and
what is wrong), `FrameError` for one bad frame (`frames` yields it as a lost frame and goes
on). These two are the only exceptions a reader lets out (tests/core/test_format_fuzz.py).
"""
from __future__ import annotations

import math
import queue
import threading
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterator

import numpy as np

from ...depth.camera import Intrinsics, IntrinsicsError
from ..take import Frame, FrameError, Take, TakeError

READ_AHEAD = 4                  # frames decoded ahead of the consumer
MAX_DEPTH_M = 100.0             # deeper than this is a wrong unit, not a measurement

# Named intrinsics presets (depth-image pixels): --intrinsics NAME
PRESETS = {
    # TUM RGB-D benchmark, the published calibrations of its three Kinects and ROS' default
    "tum-fr1": (640, 480, 517.3, 516.5, 318.6, 255.3),
    "tum-fr2": (640, 480, 520.9, 521.0, 325.1, 249.7),
    "tum-fr3": (640, 480, 535.4, 539.2, 320.1, 247.6),
    "tum-ros": (640, 480, 525.0, 525.0, 319.5, 239.5),
    # NYU hand pose dataset (Kinect v1 depth, 640x480)
    "nyu": (640, 480, 588.036865, 587.075073, 320.0, 240.0),
}


@dataclass(frozen=True)
class TakeOptions:
    """What a file may not say itself, given by the user (`--intrinsics`, `--depth-scale`, ...).

    intrinsics: an Intrinsics, a preset name (PRESETS), "FX,FY,CX,CY" or a path to an
    intrinsics.json; used where the format has none, and over the file's own when given.
    depth_scale: metres per stored unit of integer depth images (where the format has none).
    fps: frames per second (where the format has none).
    confidence: keep pixels whose confidence (0 low, 1 medium, 2 high; Record3D, Stray
    Scanner) is at least this; 0 keeps every pixel.
    """

    intrinsics: object = None
    depth_scale: float | None = None
    fps: float | None = None
    confidence: int = 1
    extra: dict = field(default_factory=dict)


def parse_intrinsics(spec, width: int, height: int, source: str, *, depth_scale: float = 0.001,
                     fps: float = 30.0) -> Intrinsics:
    """A user's intrinsics spec (see TakeOptions) -> Intrinsics for a width x height image."""
    if isinstance(spec, Intrinsics):
        intr = spec
    elif isinstance(spec, str) and spec.strip().lower() in PRESETS:
        w, h, fx, fy, cx, cy = PRESETS[spec.strip().lower()]
        intr = Intrinsics(w, h, fx, fy, cx, cy, depth_scale, fps)
        if (w, h) != (width, height):
            intr = intr.scaled(width, height)
    elif isinstance(spec, str) and spec.count(",") == 3:
        try:
            fx, fy, cx, cy = (float(v) for v in spec.split(","))
        except ValueError:
            raise TakeError(f"{source}: intrinsics {spec!r}: expected FX,FY,CX,CY numbers") from None
        try:
            intr = Intrinsics(width, height, fx, fy, cx, cy, depth_scale, fps)
        except IntrinsicsError as exc:
            raise TakeError(f"{source}: intrinsics {spec!r}: {exc}") from None
    elif isinstance(spec, (str, Path)) and Path(spec).suffix.lower() == ".json":
        try:
            intr = Intrinsics.from_json(spec)
        except IntrinsicsError as exc:
            raise TakeError(str(exc)) from None
    else:
        raise TakeError(f"{source}: intrinsics {spec!r}: expected FX,FY,CX,CY, an intrinsics .json "
                        f"or a preset ({', '.join(PRESETS)})")
    if (intr.width, intr.height) != (width, height):
        raise TakeError(f"{source}: the intrinsics are for {intr.width}x{intr.height} but the depth "
                        f"images are {width}x{height}")
    return intr


def make_intrinsics(source, width, height, fx, fy, cx, cy, depth_scale=0.001, fps=30.0) -> Intrinsics:
    """Intrinsics read from a file, checked: TakeError naming `source` for missing, negative or
    absurd values (fx <= 0, the principal point outside the image, a focal length far from any lens)."""
    try:
        intr = Intrinsics(int(width), int(height), float(fx), float(fy), float(cx), float(cy),
                          float(depth_scale), float(fps))
    except (IntrinsicsError, TypeError, ValueError, OverflowError) as exc:
        raise TakeError(f"{source}: bad intrinsics ({exc})") from None
    check_intrinsics(intr, source)
    return intr


def check_intrinsics(intr: Intrinsics, source) -> None:
    w, h = intr.width, intr.height
    if not (-0.5 <= intr.cx <= w - 0.5 and -0.5 <= intr.cy <= h - 0.5):
        raise TakeError(f"{source}: principal point ({intr.cx:g}, {intr.cy:g}) lies outside the "
                        f"{w}x{h} depth image")
    for name, f, size in (("fx", intr.fx, w), ("fy", intr.fy, h)):
        if not 0.05 * size <= f <= 50.0 * size:
            raise TakeError(f"{source}: focal length {name} = {f:g} px is absurd for a {w}x{h} image "
                            "(wrong units, or intrinsics of another image size?)")
    if w > 16384 or h > 16384:
        raise TakeError(f"{source}: image size {w}x{h} is absurd")


def to_metres(raw: np.ndarray, scale: float, where, mask=None) -> np.ndarray:
    """Stored depth -> float32 m (0 = no data). Integers x scale; floats are metres x scale
    (scale 1), NaN = no data; +-inf, negative or absurd depth is a FrameError."""
    if raw.dtype.kind in "ui":
        depth = raw.astype(np.float32) * np.float32(scale)
        if raw.dtype.kind == "i" and (raw < 0).any():
            raise FrameError(where, f"{int((raw < 0).sum())} pixel(s) hold negative depth")
    elif raw.dtype.kind == "f":
        depth = raw.astype(np.float32) * np.float32(scale)
        bad = ~np.isnan(depth) & (~np.isfinite(depth) | (depth < 0))
        if bad.any():
            raise FrameError(where, f"{int(bad.sum())} pixel(s) hold infinite or negative depth")
        depth = np.nan_to_num(depth, nan=0.0)
    else:
        raise FrameError(where, f"depth of type {raw.dtype} (expected integers or floats)")
    if mask is not None:
        depth[~mask] = 0.0
    if np.any(depth > MAX_DEPTH_M):
        raise FrameError(where, f"depth up to {float(depth.max()):g} m is absurd (wrong depth unit?)")
    return depth


class StreamTake(Take):
    """A take read from a camera's own files. Subclasses set the fields and define `_load`."""

    format_name = "?"
    sequential = False          # True: the reader decodes forward only (`_iter_raw`)

    def __init__(self, root: Path, intrinsics: Intrinsics, frame_paths: list[Path], *,
                 depth_unit: float | None = None, meta: dict | None = None):
        super().__init__(Path(root), intrinsics, list(frame_paths))
        check_intrinsics(intrinsics, root)
        self.depth_unit = intrinsics.depth_scale if depth_unit is None else depth_unit
        self.meta = dict(meta or {})
        self.colour: list | None = None       # per frame: a colour frame's reference, where the format has one

    @property
    def format(self) -> str:
        return self.format_name

    def __repr__(self) -> str:
        i = self.intrinsics
        return (f"{type(self).__name__}({str(self.root)!r}, {self.format_name}, {len(self)} frames, "
                f"{i.width}x{i.height} @ {i.fps:g} fps)")

    # ----- what a reader defines ------------------------------------------------------------
    def _load(self, i: int) -> np.ndarray:
        """Frame i -> depth (H,W) float32 m, 0 = no data, unchecked. Raises FrameError."""
        raise NotImplementedError

    def _finish(self, i: int, raw) -> np.ndarray:
        """Decode what `_iter_raw` yielded when it is not an array yet (in the consumer's thread)."""
        raise NotImplementedError

    def _iter_raw(self, start: int, stop: int) -> Iterator[tuple[int, np.ndarray | None, str | None]]:
        """(i, depth or None, error or None) for i in [start, stop), in order; a sequential
        reader may yield raw bytes instead of depth, decoded by `_finish` in the consumer."""
        for i in range(start, stop):
            try:
                yield i, self._load(i), None
            except FrameError as exc:
                yield i, None, exc.reason

    def read_colour(self, i: int) -> np.ndarray | None:
        """The colour frame nearest in time to depth frame i: (H, W, 3) uint8 BGR at the colour
        camera's own size (not registered to depth), or None where the take has no colour.
        Raises FrameError for an unreadable one. Not used by the tracker yet."""
        if not self.colour:
            return None
        try:
            img = self._colour(self.colour[i])
        except FrameError:
            raise
        except Exception as exc:             # a decoder's own error: one frame, one message
            raise FrameError(self.frame_paths[i], f"colour frame unreadable ({exc})") from None
        if img is None:
            raise FrameError(self.frame_paths[i], "colour frame unreadable")
        return img

    def _colour(self, ref):
        """A colour reference (str path by default) -> BGR image or None."""
        import cv2
        return cv2.imread(str(ref), cv2.IMREAD_COLOR)

    # ----- the Take interface ---------------------------------------------------------------
    def _check(self, i: int, depth) -> np.ndarray:
        where = self.frame_paths[i]
        if depth is None:
            raise FrameError(where, "no depth frame")
        if depth.shape != self.intrinsics.shape:
            raise FrameError(where, f"frame is {depth.shape[1] if depth.ndim > 1 else '?'}x{depth.shape[0]} "
                                    f"but the take is {self.intrinsics.width}x{self.intrinsics.height} "
                                    "(width x height)")
        if not np.any(depth > 0):
            raise FrameError(where, "no depth at all (every pixel is 0 / no data)")
        return depth

    def read(self, i: int) -> np.ndarray:
        if not -len(self) <= i < len(self):
            raise IndexError(f"frame {i} of a {len(self)}-frame take")
        i %= len(self)
        return self._check(i, self._load(i))

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        stop = len(self) if stop is None else min(stop, len(self))
        start = max(0, start)
        if stop <= start:
            return
        if stop - start == 1:         # one frame (the backward pass asks one at a time): no threads
            yield self._frame(start, *self._one(start))
            return
        yield from (self._sequential if self.sequential else self._pooled)(start, stop)

    def _one(self, i):
        try:
            return self._load(i), None
        except FrameError as exc:
            return None, exc.reason

    def _frame(self, i, depth, error) -> Frame:
        if error is None:
            try:
                depth = self._check(i, depth)
            except FrameError as exc:
                depth, error = None, exc.reason
        return Frame(i, self.frame_paths[i], depth if error is None else None, error)

    def _pooled(self, start, stop):
        yield from read_ahead(lambda i: self._frame(i, *self._one(i)), range(start, stop))

    def _sequential(self, start, stop):
        q: queue.Queue = queue.Queue(maxsize=READ_AHEAD)
        stopped = threading.Event()
        END = object()

        def put(item) -> bool:
            """Queue `item`, waiting while the queue is full; False once the reader stopped."""
            while not stopped.is_set():
                try:
                    q.put(item, timeout=0.1)
                    return True
                except queue.Full:
                    continue
            return False

        def produce():
            try:
                for item in self._iter_raw(start, stop):
                    if not put(item):
                        return
                item = END
            except (TakeError, FrameError) as exc:
                item = exc
            except Exception as exc:           # a reader bug or a file changed under us
                item = TakeError(f"{self.root}: read failed ({type(exc).__name__}: {exc})")
            put(item)

        t = threading.Thread(target=produce, name="smd_take_reader", daemon=True)
        t.start()
        try:
            expect = start
            while True:
                item = q.get()
                if item is END:
                    break
                if isinstance(item, Exception):
                    raise item
                i, depth, error = item
                while expect < i:          # the reader skipped frames: they are missing
                    yield self._frame(expect, None, "frame missing from the recording")
                    expect += 1
                if error is None and not isinstance(depth, np.ndarray):
                    try:                   # the reader handed over raw bytes: decode them here
                        depth = self._finish(i, depth)
                    except FrameError as exc:
                        depth, error = None, exc.reason
                yield self._frame(i, depth, error)
                expect = i + 1
            while expect < stop:
                yield self._frame(expect, None, "frame missing from the recording")
                expect += 1
        finally:
            stopped.set()
            t.join(timeout=5)


def read_ahead(make, indices, workers: int = 2, ahead: int = READ_AHEAD):
    """make(i) for each index, in order, computed up to `ahead` items early by `workers` threads
    (decoders release the GIL); one index, or a generator closed early, costs no waiting."""
    indices = list(indices)
    if len(indices) <= 1:
        yield from (make(i) for i in indices)
        return
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="smd_take")
    pending: deque = deque()
    it = iter(indices)
    try:
        for i in it:
            pending.append(pool.submit(make, i))
            if len(pending) >= ahead:
                break
        while pending:
            fut = pending.popleft()
            nxt = next(it, None)
            if nxt is not None:
                pending.append(pool.submit(make, nxt))
            yield fut.result()
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def frame_refs(root: Path, n: int) -> list[Path]:
    """Names for the frames of a single-file take: 'recording.bag#000012'."""
    return [Path(f"{root}#{i:06d}") for i in range(n)]


def fps_from_times(times, default=30.0) -> float:
    """Median frame rate of timestamps in seconds (default when fewer than two)."""
    t = np.asarray(times, np.float64)
    if len(t) < 2:
        return default
    d = np.diff(t)
    d = d[np.isfinite(d) & (d > 0)]
    if not len(d):
        return default
    fps = round(1.0 / float(np.median(d)), 2)          # timestamps' jitter is no frame rate
    return fps if math.isfinite(fps) and 0 < fps < 10000 else default


def with_fps(intr: Intrinsics, fps) -> Intrinsics:
    return replace(intr, fps=float(fps)) if fps else intr
