"""Writers of the container formats the cameras write, for tests and the benchmark (bench/formats_bench.py).

- `write_bag`: a RealSense-SDK-style ROS1 bag 2.0 (as the ROS bag format 2.0 spec and
  librealsense's rosbag docs lay it out): /file_version, the depth stream's Image
  messages, its StreamInfo and CameraInfo, the Depth Units option; chunks uncompressed or LZ4.
- `write_mkv`: an Azure-Kinect-style Matroska file (the Azure Kinect recording format): a
  DEPTH track (V_MS/VFW/FOURCC b16g, big-endian uint16 mm) tagged K4A_DEPTH_TRACK and
  K4A_DEPTH_MODE, and a calibration.json attachment.

Both stream: frames are written as they come from the iterable.
"""
from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Iterable

import numpy as np

from ...depth.camera import Intrinsics
from .kinect import MODES

# ----- ROS1 bag -----------------------------------------------------------------------------

_DEFS = {
    "std_msgs/UInt32": ("304a39449588c7f8ce2df6e8001c5fce", "uint32 data\n"),
    "std_msgs/Float32": ("73fcbf46b49191e672908e50842a83d4", "float32 data\n"),
    "realsense_msgs/StreamInfo": ("311d7e24eac31bb87271d041bf70ff7d",
                                  "uint32 fps\nstring encoding\nbool is_recommended\n"),
    "sensor_msgs/Image": ("060021388200f6f0f447d0fcd9c64743",
                          "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
                          "uint8 is_bigendian\nuint32 step\nuint8[] data\n"
                          "================================================================================\n"
                          "MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n"),
    "sensor_msgs/CameraInfo": ("c9a58c1b0b154e0e6da7578cb991d214",
                               "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n"
                               "float64[] D\nfloat64[9] K\nfloat64[9] R\nfloat64[12] P\nuint32 binning_x\n"
                               "uint32 binning_y\nsensor_msgs/RegionOfInterest roi\n"
                               "================================================================================\n"
                               "MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n"
                               "================================================================================\n"
                               "MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\n"
                               "uint32 height\nuint32 width\nbool do_rectify\n"),
}


def _fields(**kw) -> bytes:
    out = b""
    for k, v in kw.items():
        f = k.encode() + b"=" + v
        out += struct.pack("<I", len(f)) + f
    return out


def _record(header: bytes, data: bytes) -> bytes:
    return struct.pack("<I", len(header)) + header + struct.pack("<I", len(data)) + data


def _time(t_ns: int) -> bytes:
    return struct.pack("<II", t_ns // 1_000_000_000, t_ns % 1_000_000_000)


def _string(s: str | bytes) -> bytes:
    b = s.encode() if isinstance(s, str) else s
    return struct.pack("<I", len(b)) + b


def _header_msg(seq, t_ns, frame_id="0"):
    return struct.pack("<I", seq) + _time(t_ns) + _string(frame_id)


def image_msg(depth_units: np.ndarray, seq: int, t_ns: int, encoding="mono16") -> bytes:
    h, w = depth_units.shape
    data = np.ascontiguousarray(depth_units, "<u2").tobytes()
    return (_header_msg(seq, t_ns) + struct.pack("<II", h, w) + _string(encoding)
            + struct.pack("<BI", 0, 2 * w) + _string(data))


def camera_info_msg(intr: Intrinsics) -> bytes:
    K = [intr.fx, 0, intr.cx, 0, intr.fy, intr.cy, 0, 0, 1]
    P = [intr.fx, 0, intr.cx, 0, 0, intr.fy, intr.cy, 0, 0, 0, 1, 0]
    return (_header_msg(0, 0) + struct.pack("<II", intr.height, intr.width) + _string("Brown Conrady")
            + struct.pack("<I5d", 5, 0, 0, 0, 0, 0) + struct.pack("<9d", *K)
            + struct.pack("<9d", 1, 0, 0, 0, 1, 0, 0, 0, 1) + struct.pack("<12d", *P)
            + struct.pack("<II", 0, 0) + struct.pack("<IIIIB", 0, 0, 0, 0, 0))


class BagWriter:
    """A ROS1 bag 2.0 written forward: one chunk per `chunk_messages` messages."""

    def __init__(self, path, compression: str = "none", chunk_bytes: int = 1 << 20):
        self.f = open(path, "wb")
        self.compression = compression
        self.chunk_bytes = chunk_bytes
        self.conns: dict[str, tuple[int, str]] = {}
        self.chunks = []              # (pos, start, end, {conn: count})
        self._chunk = bytearray()
        self._index: dict[int, list] = {}
        self._times = []
        self.f.write(b"#ROSBAG V2.0\n")
        self.f.write(self._bag_header(0, 0, 0))

    def _bag_header(self, index_pos, n_conns, n_chunks) -> bytes:
        h = _fields(op=b"\x03", index_pos=struct.pack("<Q", index_pos),
                    conn_count=struct.pack("<I", n_conns), chunk_count=struct.pack("<I", n_chunks))
        pad = 4096 - (4 + len(h) + 4)
        return _record(h, b" " * pad)

    def _conn_record(self, cid, topic, msgtype) -> bytes:
        md5, definition = _DEFS[msgtype]
        h = _fields(op=b"\x07", conn=struct.pack("<I", cid), topic=topic.encode())
        return _record(h, _fields(topic=topic.encode(), type=msgtype.encode(), md5sum=md5.encode(),
                                  message_definition=definition.encode()))

    def write(self, topic: str, msgtype: str, t_ns: int, data: bytes) -> None:
        if topic not in self.conns:
            self.conns[topic] = (len(self.conns), msgtype)
            self._chunk += self._conn_record(len(self.conns) - 1, topic, msgtype)
        cid = self.conns[topic][0]
        self._index.setdefault(cid, []).append((t_ns, len(self._chunk)))
        self._times.append(t_ns)
        self._chunk += _record(_fields(op=b"\x02", conn=struct.pack("<I", cid), time=_time(t_ns)), data)
        if len(self._chunk) >= self.chunk_bytes:
            self._flush()

    def _flush(self):
        if not self._index:
            return
        pos = self.f.tell()
        raw = bytes(self._chunk)
        if self.compression == "lz4":
            import lz4.frame
            data = lz4.frame.compress(raw)
        else:
            data = raw
        self.f.write(_record(_fields(op=b"\x05", compression=self.compression.encode(),
                                     size=struct.pack("<I", len(raw))), data))
        for cid, entries in self._index.items():
            h = _fields(op=b"\x04", ver=struct.pack("<I", 1), conn=struct.pack("<I", cid),
                        count=struct.pack("<I", len(entries)))
            self.f.write(_record(h, b"".join(_time(t) + struct.pack("<I", off) for t, off in entries)))
        self.chunks.append((pos, min(self._times), max(self._times),
                            {cid: len(e) for cid, e in self._index.items()}))
        self._chunk, self._index, self._times = bytearray(), {}, []

    def close(self):
        self._flush()
        index_pos = self.f.tell()
        for topic, (cid, msgtype) in self.conns.items():
            self.f.write(self._conn_record(cid, topic, msgtype))
        for pos, t0, t1, counts in self.chunks:
            h = _fields(op=b"\x06", ver=struct.pack("<I", 1), chunk_pos=struct.pack("<Q", pos),
                        start_time=_time(t0), end_time=_time(t1), count=struct.pack("<I", len(counts)))
            self.f.write(_record(h, b"".join(struct.pack("<II", c, n) for c, n in counts.items())))
        self.f.seek(13)
        self.f.write(self._bag_header(index_pos, len(self.conns), len(self.chunks)))
        self.f.close()


def write_bag(path, intrinsics: Intrinsics, depth_frames_m: Iterable, *, version: int = 3,
              depth_unit: float = 0.001, compression: str = "none", camera_info: bool = True,
              depth_stream: bool = True, fps: int | None = None, ros_topic: str | None = None) -> Path:
    """A RealSense-SDK-style .bag of the depth frames (metres, 0 = no data); with `ros_topic`
    (e.g. /oak/stereo) a plain ROS bag instead: TOPIC/image_raw (16UC1 mm) + TOPIC/camera_info."""
    path = Path(path)
    w = BagWriter(path, compression)
    if ros_topic:
        w.write(f"{ros_topic}/camera_info", "sensor_msgs/CameraInfo", 1, camera_info_msg(intrinsics))
        step = int(1e9 / (fps or intrinsics.fps))
        for k, depth in enumerate(depth_frames_m):
            mm = np.clip(np.rint(np.nan_to_num(np.asarray(depth, np.float64)) * 1000), 0, 65535)
            t = 1_000_000_000 + k * step
            w.write(f"{ros_topic}/image_raw", "sensor_msgs/Image", t,
                    image_msg(mm.astype(np.uint16), k, t, encoding="16UC1"))
        w.close()
        return path
    base = "/device_0/sensor_0/Depth_0"
    fps = int(round(fps or intrinsics.fps))
    w.write("/file_version", "std_msgs/UInt32", 1, struct.pack("<I", version))
    w.write(f"{base}/info", "realsense_msgs/StreamInfo", 1, struct.pack("<I", fps) + _string("Z16") + b"\x01")
    if camera_info:
        w.write(f"{base}/info/camera_info", "sensor_msgs/CameraInfo", 1, camera_info_msg(intrinsics))
    w.write("/device_0/sensor_0/option/Depth Units/value", "std_msgs/Float32", 1, struct.pack("<f", depth_unit))
    topic = f"{base}/image/data" if depth_stream else "/device_0/sensor_1/Color_0/image/data"
    for k, depth in enumerate(depth_frames_m):
        units = np.clip(np.rint(np.nan_to_num(np.asarray(depth, np.float64)) / depth_unit), 0, 65535)
        t = 1_000_000_000 + int(k * 1e9 / fps)
        w.write(topic, "sensor_msgs/Image", t, image_msg(units.astype(np.uint16), k, t))
    w.close()
    return path


# ----- Matroska (Azure Kinect) ---------------------------------------------------------------

def _size(n: int) -> bytes:
    for length in range(1, 9):
        if n < (1 << (7 * length)) - 1:
            return ((1 << (7 * length)) | n).to_bytes(length, "big")   # marker bit + value
    raise ValueError(n)


def _id(eid: int) -> bytes:
    return eid.to_bytes((eid.bit_length() + 7) // 8, "big")


def el(eid: int, payload) -> bytes:
    if isinstance(payload, int):
        payload = payload.to_bytes(max(1, (payload.bit_length() + 7) // 8), "big")
    elif isinstance(payload, str):
        payload = payload.encode()
    elif isinstance(payload, float):
        payload = struct.pack(">d", payload)
    elif isinstance(payload, (list, tuple)):
        payload = b"".join(payload)
    return _id(eid) + _size(len(payload)) + payload


def kinect_calibration(fx, fy, cx, cy, mode="NFOV_UNBINNED") -> dict:
    """A calibration.json whose depth camera gives these OpenCV intrinsics in `mode`."""
    w, h, res, ox, oy = MODES[mode]
    params = [(cx + 0.5 + ox) / res, (cy + 0.5 + oy) / res, fx / res, fy / res] + [0.0] * 10
    return {"CalibrationInformation": {"Cameras": [
        {"Purpose": "CALIBRATION_CameraPurposeDepth", "Location": "CALIBRATION_CameraLocationD0",
         "Intrinsics": {"ModelParameterCount": 14, "ModelParameters": params,
                        "ModelType": "CALIBRATION_LensDistortionModelBrownConrady"},
         "SensorWidth": 1024, "SensorHeight": 1024}]}}


def write_mkv(path, depth_frames_m: Iterable, *, mode: str = "NFOV_UNBINNED", fps: float = 30.0,
              calibration: dict | None = None, tags: bool = True, depth_track_name: str = "DEPTH",
              frames_per_cluster: int = 30) -> Path:
    """An Azure-Kinect-style .mkv of depth frames (metres) in `mode`'s size."""
    from . import kinect as mk
    w, h = MODES[mode][:2]
    path = Path(path)
    uid = 455224094056465970
    bih = struct.pack("<IiiHH4sIiiII", 40, w, h, 1, 16, b"b16g", w * h * 2, 0, 0, 0, 0)
    track = el(mk.TRACK_ENTRY, [el(mk.TRACK_NUMBER, 1), el(mk.TRACK_UID, uid), el(0x83, 1),
                                el(mk.TRACK_NAME, depth_track_name),
                             el(mk.CODEC_ID, "V_MS/VFW/FOURCC"), el(mk.CODEC_PRIVATE, bih),
                             el(mk.DEFAULT_DURATION, int(round(1e9 / fps))),
                             el(mk.VIDEO, [el(mk.PIXEL_W, w), el(mk.PIXEL_H, h)])])
    head = [el(mk.INFO, [el(mk.TIMECODE_SCALE, 1_000_000), el(0x4D80, "smd_handcap"), el(0x5741, "smd_handcap")]),
            el(mk.TRACKS, [track])]
    if calibration is not None:
        head.append(el(mk.ATTACHMENTS, [el(mk.ATTACHED_FILE, [el(mk.FILE_NAME, "calibration.json"),
                                                        el(0x4660, "application/octet-stream"),
                                                        el(mk.FILE_DATA, json.dumps(calibration)),
                                                        el(0x46AE, 1)])]))
    if tags:
        simple = [el(mk.SIMPLE_TAG, [el(mk.TAG_NAME, name), el(mk.TAG_STRING, value)])
                  for name, value in (("K4A_DEPTH_TRACK", str(uid)), ("K4A_DEPTH_MODE", mode))]
        head.append(el(mk.TAGS, [el(mk.TAG, [el(mk.TARGETS, [el(mk.TAG_TRACK_UID, uid)])] + simple)]))
    with open(path, "wb") as f:
        f.write(el(mk.EBML, [el(0x4286, 1), el(0x42F7, 1), el(0x42F2, 4), el(0x42F3, 8),
                          el(0x4282, "matroska"), el(0x4287, 4), el(0x4285, 2)]))
        f.write(_id(mk.SEGMENT) + b"\x01\xff\xff\xff\xff\xff\xff\xff")        # unknown size: streamed
        f.write(b"".join(head))
        blocks, t0 = [], 0
        step_ms = 1e3 / fps                     # TimecodeScale 1 ms (block times are int16 from the cluster's)

        def flush():
            if blocks:
                f.write(el(mk.CLUSTER, [el(mk.TIMECODE, t0)] + blocks))
                blocks.clear()
        for n, depth in enumerate(depth_frames_m):
            t = int(round(n * step_ms))
            if not blocks:
                t0 = t
            mm = np.clip(np.rint(np.nan_to_num(np.asarray(depth, np.float64)) * 1000.0), 0, 65535)
            data = mm.astype(">u2").tobytes()
            block = b"\x81" + struct.pack(">hB", t - t0, 0) + data       # track 1, no lacing
            blocks.append(el(mk.BLOCK_GROUP, [el(0xA1, block)]))
            if len(blocks) >= frames_per_cluster:
                flush()
        flush()
    return path
