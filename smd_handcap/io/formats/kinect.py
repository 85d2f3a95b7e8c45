"""Azure Kinect DK / Orbbec Femto recordings (`.mkv`, the Azure Kinect recording format).

A Matroska file read here directly (EBML, no FFmpeg: the depth track is raw 16-bit pixels,
so nothing needs decoding). As the Azure Kinect recording-format docs lay it out:

- the depth track is the one tagged `K4A_DEPTH_TRACK` (a Tag whose TagTrackUID is the track's
  UID) or, failing tags, named `DEPTH`; codec V_MS/VFW/FOURCC, FourCC `b16g`: big-endian
  uint16 millimetres; its depth mode in the `K4A_DEPTH_MODE` tag;
- the intrinsics come from the `calibration.json` attachment: the camera whose Purpose is
  `CALIBRATION_CameraPurposeDepth`, its ModelParameters normalised (cx, cy, fx, fy, k1..k6,
  codx, cody, p2, p1) for the 1024x1024 sensor; converted for the recorded mode as the
  Azure Kinect SDK does (calibration resolution, crop offset), minus 0.5 for OpenCV's pixel
  centres (see MODES);
- the frame rate from the track's DefaultDuration (or the block timestamps).

Frames are indexed at open (each block's file offset; blocks of other tracks skipped
unread) and read with one `pread` each.
"""
from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import numpy as np

from ..take import FrameError, TakeError
from .base import StreamTake, TakeOptions, fps_from_times, frame_refs, make_intrinsics, parse_intrinsics

# depth mode -> (output width, height, calibration resolution, crop offset x, y)
MODES = {
    "NFOV_2X2BINNED": (320, 288, 512, 96, 90),
    "NFOV_UNBINNED": (640, 576, 1024, 192, 180),
    "WFOV_2X2BINNED": (512, 512, 512, 0, 0),
    "WFOV_UNBINNED": (1024, 1024, 1024, 0, 0),
    "PASSIVE_IR": (1024, 1024, 1024, 0, 0),
}

EBML, SEGMENT, CLUSTER = 0x1A45DFA3, 0x18538067, 0x1F43B675
INFO, TIMECODE_SCALE = 0x1549A966, 0x2AD7B1
TRACKS, TRACK_ENTRY, TRACK_NUMBER, TRACK_UID, TRACK_NAME = 0x1654AE6B, 0xAE, 0xD7, 0x73C5, 0x536E
CODEC_ID, CODEC_PRIVATE, VIDEO, PIXEL_W, PIXEL_H, DEFAULT_DURATION = 0x86, 0x63A2, 0xE0, 0xB0, 0xBA, 0x23E383
TIMECODE, SIMPLE_BLOCK, BLOCK_GROUP, BLOCK = 0xE7, 0xA3, 0xA0, 0xA1
ATTACHMENTS, ATTACHED_FILE, FILE_NAME, FILE_DATA = 0x1941A469, 0x61A7, 0x466E, 0x465C
TAGS, TAG, TARGETS, TAG_TRACK_UID, SIMPLE_TAG, TAG_NAME, TAG_STRING = (
    0x1254C367, 0x7373, 0x63C0, 0x63C5, 0x67C8, 0x45A3, 0x4487)
LEVEL1 = {0x114D9B74, INFO, TRACKS, CLUSTER, 0x1C53BB6B, ATTACHMENTS, 0x1043A770, TAGS}
UNKNOWN = -1


class MkvError(ValueError):
    pass


class _File:
    def __init__(self, path):
        self.fd = os.open(path, os.O_RDONLY)
        self.size = os.fstat(self.fd).st_size

    def read(self, pos, n):
        return os.pread(self.fd, n, pos)

    def close(self):
        os.close(self.fd)

    def vint(self, pos, is_id=False):
        """(value, length) of the EBML variable-size integer at pos."""
        b = self.read(pos, 8)
        if not b:
            raise MkvError(f"file ends at byte {pos}")
        first = b[0]
        if first == 0:
            raise MkvError(f"invalid EBML number at byte {pos}")
        n = 8 - first.bit_length() + 1
        if len(b) < n:
            raise MkvError(f"file ends inside an element header at byte {pos}")
        v = int.from_bytes(b[:n], "big")
        if is_id:
            return v, n
        v &= (1 << (7 * n)) - 1
        return (UNKNOWN if v == (1 << (7 * n)) - 1 else v), n

    def element(self, pos):
        """(id, data start, data size or UNKNOWN) of the element at pos."""
        eid, a = self.vint(pos, True)
        size, b = self.vint(pos + a)
        return eid, pos + a + b, size

    def children(self, start, end):
        pos = start
        while pos < end:
            eid, dpos, size = self.element(pos)
            if size == UNKNOWN:
                raise MkvError(f"element {eid:#x} of unknown size inside a sized one at byte {pos}")
            if dpos + size > end:
                raise MkvError(f"element {eid:#x} at byte {pos} runs past its parent (truncated file?)")
            yield eid, dpos, size
            pos = dpos + size

    def uint(self, pos, size):
        if size > 8:
            raise MkvError(f"integer of {size} bytes at byte {pos}")
        return int.from_bytes(self.read(pos, size), "big")

    def text(self, pos, size):
        return self.read(pos, min(size, 1 << 20)).rstrip(b"\0").decode("utf-8", "replace")


def _index(f: _File):
    """Walk the file: tracks, tags, attachments and every cluster's blocks (offsets only)."""
    eid, dpos, size = f.element(0)
    if eid != EBML:
        raise MkvError("not a Matroska/EBML file")
    pos = dpos + size
    eid, seg_start, seg_size = f.element(pos)
    if eid != SEGMENT:
        raise MkvError("no Segment after the EBML header")
    seg_end = f.size if seg_size == UNKNOWN else min(seg_start + seg_size, f.size)
    tracks, tags, attachments, blocks = {}, {}, {}, []
    scale = 1_000_000
    truncated = False
    pos = seg_start
    while pos < seg_end:
        try:
            eid, dpos, size = f.element(pos)
        except MkvError:
            truncated = True
            break
        if size == UNKNOWN:
            if eid != CLUSTER:
                raise MkvError(f"top-level element {eid:#x} of unknown size")
            end = _cluster_end(f, dpos, seg_end)
        else:
            end = dpos + size
        if end > f.size:
            truncated = True
            end = f.size
        if eid == INFO:
            for cid, cpos, csize in f.children(dpos, end):
                if cid == TIMECODE_SCALE:
                    scale = f.uint(cpos, csize) or scale
        elif eid == TRACKS:
            for cid, cpos, csize in f.children(dpos, end):
                if cid == TRACK_ENTRY:
                    t = _track(f, cpos, cpos + csize)
                    if "number" in t:
                        tracks[t["number"]] = t
        elif eid == TAGS:
            _tags(f, dpos, end, tags)
        elif eid == ATTACHMENTS:
            for cid, cpos, csize in f.children(dpos, end):
                if cid == ATTACHED_FILE:
                    name, data = None, None
                    for aid, apos, asize in f.children(cpos, cpos + csize):
                        if aid == FILE_NAME:
                            name = f.text(apos, asize)
                        elif aid == FILE_DATA:
                            data = (apos, asize)
                    if name and data:
                        attachments[name] = data
        elif eid == CLUSTER:
            try:
                _blocks(f, dpos, end, blocks)
            except MkvError:
                truncated = True
        pos = end
    return tracks, tags, attachments, blocks, scale, truncated


def _cluster_end(f, pos, seg_end):
    while pos < seg_end:
        try:
            eid, dpos, size = f.element(pos)
        except MkvError:
            return f.size
        if eid in LEVEL1 or size == UNKNOWN:
            return pos
        pos = dpos + size
    return seg_end


def _track(f, start, end):
    t = {}
    for eid, pos, size in f.children(start, end):
        if eid == TRACK_NUMBER:
            t["number"] = f.uint(pos, size)
        elif eid == TRACK_UID:
            t["uid"] = f.uint(pos, size)
        elif eid == TRACK_NAME:
            t["name"] = f.text(pos, size)
        elif eid == CODEC_ID:
            t["codec"] = f.text(pos, size)
        elif eid == CODEC_PRIVATE:
            t["private"] = f.read(pos, min(size, 4096))
        elif eid == DEFAULT_DURATION:
            t["duration"] = f.uint(pos, size)
        elif eid == VIDEO:
            for vid, vpos, vsize in f.children(pos, pos + size):
                if vid == PIXEL_W:
                    t["width"] = f.uint(vpos, vsize)
                elif vid == PIXEL_H:
                    t["height"] = f.uint(vpos, vsize)
    return t


def _tags(f, start, end, out):
    """out: {track uid or None (file): {name: value}}."""
    for eid, pos, size in f.children(start, end):
        if eid != TAG:
            continue
        uid, simple = None, {}
        for cid, cpos, csize in f.children(pos, pos + size):
            if cid == TARGETS:
                for tid, tpos, tsize in f.children(cpos, cpos + csize):
                    if tid == TAG_TRACK_UID:
                        uid = f.uint(tpos, tsize)
            elif cid == SIMPLE_TAG:
                name, value = None, None
                for sid, spos, ssize in f.children(cpos, cpos + csize):
                    if sid == TAG_NAME:
                        name = f.text(spos, ssize)
                    elif sid == TAG_STRING:
                        value = f.text(spos, ssize)
                if name:
                    simple[name] = value
        out.setdefault(uid, {}).update(simple)


def _blocks(f, start, end, out):
    """(track, timestamp, frame data pos, size, laced) for each block of a cluster."""
    cluster_time = 0
    for eid, pos, size in f.children(start, end):
        if eid == TIMECODE:
            cluster_time = f.uint(pos, size)
        elif eid in (SIMPLE_BLOCK, BLOCK_GROUP):
            if eid == BLOCK_GROUP:
                inner = [(p, s) for i, p, s in f.children(pos, pos + size) if i == BLOCK]
                if not inner:
                    continue
                pos, size = inner[0]
            track, n = f.vint(pos)
            head = f.read(pos + n, 3)
            if len(head) < 3 or size < n + 3:
                raise MkvError(f"block at byte {pos} too short")
            rel, flags = struct.unpack(">hB", head)
            out.append((track, cluster_time + rel, pos + n + 3, size - n - 3, bool(flags & 0x06)))


def calibration_intrinsics(cal: dict, mode: str, source):
    """(fx, fy, cx, cy, width, height) of the depth camera for a depth mode, OpenCV pixels."""
    if mode not in MODES:
        raise TakeError(f"{source}: depth mode {mode!r} (known: {', '.join(MODES)})")
    try:
        cams = cal["CalibrationInformation"]["Cameras"]
        cam = next(c for c in cams if c.get("Purpose") == "CALIBRATION_CameraPurposeDepth")
        p = [float(v) for v in cam["Intrinsics"]["ModelParameters"]]
        cx_n, cy_n, fx_n, fy_n = p[:4]
    except (KeyError, TypeError, ValueError, StopIteration, IndexError, AttributeError):
        raise TakeError(f"{source}: calibration.json has no depth camera "
                        "(Purpose CALIBRATION_CameraPurposeDepth with ModelParameters)") from None
    w, h, res, ox, oy = MODES[mode]
    return fx_n * res, fy_n * res, cx_n * res - ox - 0.5, cy_n * res - oy - 0.5, w, h


class MkvTake(StreamTake):
    format_name = "kinect"

    def __init__(self, root, intrinsics, blocks, meta):
        super().__init__(root, intrinsics, frame_refs(root, len(blocks)), meta=meta)
        self._blocks = blocks
        self._fd = os.open(self.root, os.O_RDONLY)

    def _load(self, i):
        where = self.frame_paths[i]
        _, _, pos, size, laced = self._blocks[i]
        h, w = self.intrinsics.shape
        if laced:
            raise FrameError(where, "laced Matroska block (not written by Kinect recorders)")
        if size != 2 * w * h:
            raise FrameError(where, f"depth block of {size} bytes, expected {2 * w * h} ({w}x{h} x 16 bit)")
        buf = os.pread(self._fd, size, pos)
        if len(buf) != size:
            raise FrameError(where, "truncated: the file ends inside this frame")
        mm = np.frombuffer(buf, ">u2").reshape(h, w)
        return mm.astype(np.float32) * np.float32(self.intrinsics.depth_scale)

    def _colour(self, ref):
        import cv2
        fourcc, w, h, pos, size = ref
        buf = np.frombuffer(os.pread(self._fd, size, pos), np.uint8)
        if fourcc == b"MJPG":
            return cv2.imdecode(buf, cv2.IMREAD_COLOR)
        if fourcc == b"BGRA" and w and h and buf.size == w * h * 4:
            return np.ascontiguousarray(buf.reshape(h, w, 4)[..., :3])
        raise FrameError(self.root, f"colour track in {fourcc!r} (MJPG and BGRA are read)")

    def __del__(self):
        if getattr(self, "_fd", None) is not None:
            try:
                os.close(self._fd)
            except OSError:
                pass


def open_mkv(path, options: TakeOptions) -> MkvTake:
    path = Path(path)
    if not path.is_file():
        raise TakeError(f"{path}: file not found")
    try:
        f = _File(path)
    except OSError as exc:
        raise TakeError(f"{path}: cannot open ({exc.strerror or exc})") from None
    try:
        try:
            tracks, tags, attachments, blocks, scale, truncated = _index(f)
        except (MkvError, struct.error, OSError, OverflowError, ValueError) as exc:
            raise TakeError(f"{path}: not a readable Matroska (.mkv) file ({exc})") from None
        return _open(path, f, tracks, tags, attachments, blocks, scale, truncated, options)
    finally:
        f.close()


def _open(path, f, tracks, tags, attachments, blocks, scale, truncated, options):
    depth = None
    for t in tracks.values():
        if "K4A_DEPTH_TRACK" in tags.get(t.get("uid"), {}):
            depth = t
    if depth is None:
        depth = next((t for t in tracks.values() if t.get("name") == "DEPTH"), None)
    if depth is None:
        names = ", ".join(t.get("name", "?") for t in tracks.values()) or "none"
        raise TakeError(f"{path}: no depth track (no K4A_DEPTH_TRACK tag or DEPTH track; tracks: {names})")
    private = depth.get("private", b"")
    fourcc = private[16:20] if len(private) >= 20 else b""
    if depth.get("codec") != "V_MS/VFW/FOURCC" or fourcc != b"b16g":
        raise TakeError(f"{path}: the depth track is {depth.get('codec')!r} {fourcc!r}, expected raw "
                        "b16g (V_MS/VFW/FOURCC)")
    w, h = depth.get("width"), depth.get("height")
    track_tags = tags.get(depth.get("uid"), {})
    mode = track_tags.get("K4A_DEPTH_MODE")
    frames = [b for b in blocks if b[0] == depth["number"]]
    if not frames:
        raise TakeError(f"{path}: the depth track holds no frames" + (" (file truncated?)" if truncated else ""))
    times_s = [b[1] * scale * 1e-9 for b in frames]
    fps = options.fps or (float(f"{1e9 / depth['duration']:.6g}") if depth.get("duration")
                          else fps_from_times(times_s))
    unit = options.depth_scale or 0.001
    if not w or not h:
        raise TakeError(f"{path}: the depth track has no pixel size")
    if options.intrinsics is not None:
        intr = parse_intrinsics(options.intrinsics, w, h, str(path), depth_scale=unit, fps=fps)
    else:
        cal_name = next((n for n in attachments if n.lower() == "calibration.json"), None)
        if cal_name is None:
            raise TakeError(f"{path}: no calibration.json attachment (the depth camera's intrinsics); "
                            "give --intrinsics")
        pos, size = attachments[cal_name]
        try:
            cal = json.loads(f.read(pos, min(size, 16 << 20)))
        except (ValueError, UnicodeDecodeError) as exc:
            raise TakeError(f"{path}: calibration.json attachment is not JSON ({exc})") from None
        if mode is None:
            mode = {(640, 576): "NFOV_UNBINNED", (320, 288): "NFOV_2X2BINNED",
                    (512, 512): "WFOV_2X2BINNED", (1024, 1024): "WFOV_UNBINNED"}.get((w, h))
        fx, fy, cx, cy, mw, mh = calibration_intrinsics(cal, mode or "?", f"{path} (calibration.json)")
        if (mw, mh) != (w, h):
            raise TakeError(f"{path}: depth mode {mode} is {mw}x{mh} but the track is {w}x{h}")
        intr = make_intrinsics(f"{path} (calibration.json)", w, h, fx, fy, cx, cy, unit, fps)
    intr = make_intrinsics(path, w, h, intr.fx, intr.fy, intr.cx, intr.cy, unit, fps)
    meta = {"depth_mode": mode, "truncated": truncated, "timestamps": times_s}
    take = MkvTake(path, intr, frames, meta)
    colour = next((t for t in tracks.values() if "K4A_COLOR_TRACK" in tags.get(t.get("uid"), {})), None)
    if colour is not None:
        cblocks = [b for b in blocks if b[0] == colour["number"]]
        if cblocks:
            ct = np.array([b[1] for b in cblocks])
            private = colour.get("private", b"")
            fourcc = private[16:20] if colour.get("codec") == "V_MS/VFW/FOURCC" and len(private) >= 20 else b""
            take.colour = [(fourcc, colour.get("width"), colour.get("height"),
                            *cblocks[int(np.argmin(np.abs(ct - b[1])))][2:4]) for b in frames]
    return take
