"""Intel RealSense SDK recordings (`.bag`: ROS1 bag 2.0, RealSense file versions 2-4).

Read with `rosbags` (pure Python; `lz4` for the SDK's LZ4-compressed chunks). As
librealsense's rosbag docs lay the file out:

    /file_version                                   std_msgs/UInt32 (2, 3 or 4)
    /device_D/sensor_S/Depth_N/image/data           sensor_msgs/Image (mono16 / 16UC1)
    /device_D/sensor_S/Depth_N/info                 realsense_msgs/StreamInfo (fps first)
    /device_D/sensor_S/Depth_N/info/camera_info     sensor_msgs/CameraInfo (K: fx 0 cx 0 fy cy ...)
    /device_D/sensor_S/option/Depth Units/value     std_msgs/Float32: metres per depth unit

The depth unit is the recording's own (D4xx 0.001, L515 0.00025 ...); a bag without that
option falls back to 0.001 m (noted in `meta`). The messages are decoded here from their ROS1
serialisation (the fields above only), so the realsense_msgs types need no registering.
Colour frames (`Color_N/image/data`) are listed per depth frame by nearest timestamp.
"""
from __future__ import annotations

import re
import struct
import threading
from pathlib import Path

import numpy as np

from ..take import FrameError, TakeError
from .base import StreamTake, TakeOptions, frame_refs, make_intrinsics, parse_intrinsics, to_metres

DEPTH_TOPIC = re.compile(r"^/device_(\d+)/sensor_(\d+)/Depth_(\d+)/image/data$")
VERSIONS = (2, 3, 4)


class _Buf:
    """A cursor over a ROS1-serialised message."""

    def __init__(self, data: bytes):
        self.data, self.pos = memoryview(data), 0

    def take(self, n):
        if n < 0 or self.pos + n > len(self.data):
            raise ValueError("message ends early")
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def u32(self):
        return struct.unpack("<I", self.take(4))[0]

    def u8(self):
        return self.take(1)[0]

    def string(self):
        return bytes(self.take(self.u32())).decode("utf-8", "replace")

    def f64s(self, n):
        return struct.unpack(f"<{n}d", self.take(8 * n))

    def header(self):
        self.u32()
        sec, nsec = self.u32(), self.u32()
        self.string()
        return sec + nsec * 1e-9


def parse_image(data: bytes):
    """sensor_msgs/Image -> (height, width, encoding, bigendian, step, pixel bytes)."""
    b = _Buf(data)
    b.header()
    h, w = b.u32(), b.u32()
    enc = b.string()
    big = b.u8()
    step = b.u32()
    pixels = b.take(b.u32())
    return h, w, enc, big, step, pixels


def parse_camera_info(data: bytes):
    """sensor_msgs/CameraInfo -> (height, width, K 9 values)."""
    b = _Buf(data)
    b.header()
    h, w = b.u32(), b.u32()
    b.string()
    b.f64s(b.u32())
    return h, w, b.f64s(9)


def image_depth(data: bytes, where) -> tuple[np.ndarray, bool]:
    """An Image message -> (stored depth array, is_float)."""
    try:
        h, w, enc, big, step, px = parse_image(data)
    except ValueError as exc:
        raise FrameError(where, f"corrupt depth image message ({exc})") from None
    kinds = {"mono16": ">u2" if big else "<u2", "16UC1": ">u2" if big else "<u2", "z16": "<u2",
             "32FC1": ">f4" if big else "<f4"}
    if enc not in kinds:
        raise FrameError(where, f"depth image encoding {enc!r} (expected mono16, 16UC1 or 32FC1)")
    dt = np.dtype(kinds[enc])
    if not (0 < h <= 16384 and 0 < w <= 16384) or step < w * dt.itemsize or len(px) < step * h:
        raise FrameError(where, f"depth image of {w}x{h}, step {step}, holds {len(px)} bytes")
    rows = np.frombuffer(px, np.uint8, step * h).reshape(h, step)[:, :w * dt.itemsize]
    return np.ascontiguousarray(rows).view(dt).reshape(h, w).astype(dt.newbyteorder("=")), dt.kind == "f"


def _reader(path):
    from rosbags.rosbag1 import Reader
    r = Reader(path)
    r.open()
    return r


class BagTake(StreamTake):
    format_name = "realsense"
    sequential = True

    def __init__(self, root, intrinsics, times, topic, meta):
        super().__init__(root, intrinsics, frame_refs(root, len(times)), meta=meta)
        self._times, self._topic = times, topic
        self._lock = threading.Lock()
        self._shared = None

    def _colour(self, ref):
        topic, t = ref
        with self._lock:
            if self._shared is None:
                self._shared = _reader(self.root)
            conns = [c for c in self._shared.connections if c.topic == topic]
            msgs = list(self._shared.messages(connections=conns, start=t, stop=t + 1))
        h, w, enc, _, step, px = parse_image(msgs[0][2])
        ch = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4}.get(enc)
        if ch is None:
            raise FrameError(self.frame_paths[0], f"colour encoding {enc!r} (expected rgb8, bgr8, rgba8, bgra8)")
        img = np.frombuffer(px, np.uint8, step * h).reshape(h, step)[:, :w * ch].reshape(h, w, ch)
        img = img[..., :3]
        return np.ascontiguousarray(img[..., ::-1] if enc.startswith("rgb") else img)

    def _finish(self, i, raw):
        return self._convert(raw, self.frame_paths[i])

    def _convert(self, data, where):
        arr, is_float = image_depth(data, where)
        return to_metres(arr, 1.0 if is_float else self.intrinsics.depth_scale, where)

    def _load(self, i):
        where = self.frame_paths[i]
        t = self._times[i]
        with self._lock:
            try:
                if self._shared is None:
                    self._shared = _reader(self.root)
                conns = [c for c in self._shared.connections if c.topic == self._topic]
                msgs = list(self._shared.messages(connections=conns, start=t, stop=t + 1))
            except Exception as exc:                 # rosbags' ReaderError, lz4 errors, OSError
                self._shared = None
                raise FrameError(where, f"cannot read this frame's message ({exc})") from None
        if not msgs:
            raise FrameError(where, "frame message missing")
        return self._convert(msgs[0][2], where)

    def _iter_raw(self, start, stop):
        try:
            r = _reader(self.root)
        except Exception as exc:
            raise TakeError(f"{self.root}: cannot read ({exc})") from None
        try:
            conns = [c for c in r.connections if c.topic == self._topic]
            i = start
            t0 = self._times[start]
            t1 = self._times[stop - 1] + 1
            it = r.messages(connections=conns, start=t0, stop=t1)
            while i < stop:
                try:
                    _, t, data = next(it)
                except StopIteration:
                    break
                except Exception as exc:            # a corrupt chunk: the rest of it is lost
                    yield i, None, f"unreadable message ({exc})"
                    return
                while i < stop and self._times[i] < t:   # a message the index has but the chunk lacks
                    yield i, None, "frame message missing"
                    i += 1
                if i >= stop:
                    break
                yield i, bytes(data), None       # decoded by the consumer (_finish): two threads at work
                i += 1
        finally:
            r.close()


def _value(reader, topic, parse):
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        return None
    for _, _, data in reader.messages(connections=conns):
        try:
            return parse(data)
        except (ValueError, struct.error):
            return None
    return None


def open_bag(path, options: TakeOptions) -> BagTake:
    path = Path(path)
    if not path.is_file():
        raise TakeError(f"{path}: file not found")
    try:
        r = _reader(path)
    except Exception as exc:          # rosbags raises ReaderError; a broken file may raise others
        raise TakeError(f"{path}: not a readable ROS bag ({exc})") from None
    try:
        return _open(path, r, options)
    except TakeError:
        raise
    except Exception as exc:
        raise TakeError(f"{path}: not a readable RealSense bag ({type(exc).__name__}: {exc})") from None
    finally:
        r.close()


def _open(path, r, options):
    version = _value(r, "/file_version", lambda d: struct.unpack("<I", d[:4])[0])
    if version is not None and version not in VERSIONS:
        raise TakeError(f"{path}: RealSense file version {version} (this reader knows {VERSIONS[0]}-{VERSIONS[-1]})")
    depth = sorted((c for c in r.connections if DEPTH_TOPIC.match(c.topic)), key=lambda c: c.topic)
    if depth:
        conn = depth[0]
        base = conn.topic[:-len("/image/data")]
        dev, sensor, _ = DEPTH_TOPIC.match(conn.topic).groups()
        info_topic = f"{base}/info/camera_info"
    else:       # a plain ROS bag (DepthAI, ROS drivers): an Image topic named depth, REP 118 units
        plain = sorted((c for c in r.connections if "depth" in c.topic.lower()
                        and c.msgtype.replace("/msg/", "/") == "sensor_msgs/Image"), key=lambda c: c.topic)
        if not plain:
            topics = sorted({c.topic for c in r.connections})
            raise TakeError(f"{path}: no depth stream (no /device_N/sensor_N/Depth_N/image/data topic, no "
                            f"Image topic named depth; has {len(topics)} topic(s)"
                            f"{': ' + ', '.join(topics[:4]) if topics else ''})")
        conn = plain[0]
        base = conn.topic.rsplit("/", 1)[0]
        dev = sensor = None
        info_topic = next((c.topic for c in r.connections if c.topic.startswith(base + "/")
                           and c.topic.endswith("camera_info")), f"{base}/camera_info")
    idx = getattr(r, "indexes", {}).get(conn.id)
    if idx is not None:
        times = sorted(e.time for e in idx)
    else:
        times = [t for _, t, _ in r.messages(connections=[conn])]
    if not times:
        raise TakeError(f"{path}: the depth stream {conn.topic} holds no frames")
    meta = {"file_version": version, "depth_topic": conn.topic}
    unit = None if dev is None else _value(r, f"/device_{dev}/sensor_{sensor}/option/Depth Units/value",
                  lambda d: float(f"{struct.unpack('<f', d[:4])[0]:.7g}"))   # float32 -> 0.001, not 0.00100000005
    if options.depth_scale:
        unit = options.depth_scale
    elif unit is None and dev is None:
        unit = 0.001                          # REP 118: 16UC1 depth is millimetres (32FC1 metres)
    elif unit is None or not (np.isfinite(unit) and 0 < unit < 1):
        meta["note"] = f"no usable Depth Units option ({unit!r}): 0.001 m assumed"
        unit = 0.001
    fps = None if dev is None else _value(r, f"{base}/info", lambda d: struct.unpack("<I", d[:4])[0])
    if options.fps:
        fps = options.fps
    elif not fps:
        fps = (len(times) - 1) / ((times[-1] - times[0]) * 1e-9) if len(times) > 1 and times[-1] > times[0] else 30.0
    first = next(iter(r.messages(connections=[conn])), None)
    try:
        arr, _ = image_depth(first[2], f"{path}#000000")
    except FrameError as exc:
        raise TakeError(f"first frame unreadable: {exc}") from None
    h, w = arr.shape
    if options.intrinsics is not None:
        intr = parse_intrinsics(options.intrinsics, w, h, str(path), depth_scale=unit, fps=fps)
    else:
        info = _value(r, info_topic, parse_camera_info)
        if info is None:
            raise TakeError(f"{path}: no intrinsics ({info_topic} missing or unreadable): give --intrinsics")
        ih, iw, K = info
        if (ih, iw) != (h, w):
            raise TakeError(f"{path}: camera_info is for {iw}x{ih} but the depth frames are {w}x{h}")
        intr = make_intrinsics(f"{path} ({info_topic})", w, h, K[0], K[4], K[2], K[5], unit, fps)
    intr = make_intrinsics(path, w, h, intr.fx, intr.fy, intr.cx, intr.cy, unit, fps)
    take = BagTake(path, intr, times, conn.topic, meta)
    colour = [c for c in r.connections if dev is not None
              and re.match(rf"^/device_{dev}/sensor_\d+/Color_\d+/image/data$", c.topic)]
    if colour:
        cidx = getattr(r, "indexes", {}).get(colour[0].id) or []
        ct = np.array(sorted(e.time for e in cidx), np.int64)
        if len(ct):
            take.colour = [(colour[0].topic, int(ct[np.argmin(np.abs(ct - t))])) for t in times]
    return take
