"""Files laid out as the apps' public format docs describe them, written by the tests.

- Record3D `.r3d`: a zip of `metadata` (JSON: w, h, dw, dh, fps, K column-major at the RGB
  size), `rgbd/N.depth` (LZFSE float32 m), `rgbd/N.conf` (LZFSE uint8), `rgbd/N.jpg`; its EXR
  export: `metadata.json` + `rgbd/N.exr` (depth in channel R) + `rgbd/N.jpg`.
- Stray Scanner (strayrobots/scanner docs/format.md): depth/NNNNNN.png 16-bit mm,
  confidence/NNNNNN.png 0..2, camera_matrix.csv (at the RGB size), odometry.csv with a header.
- TUM RGB-D: depth.txt (timestamp path) + 16-bit PNGs x 5000.
"""
import json
import struct
import zipfile
from pathlib import Path

import cv2
import numpy as np

RGB_W, RGB_H = 1920, 1440       # both iPhone apps' colour size; depth 256x192 (1/7.5)


def plane(h, w, k=0, z=0.6):
    v, u = np.mgrid[0:h, 0:w]
    return (z + 0.001 * u + 0.0005 * v + 0.01 * k).astype(np.float32)


def write_r3d(path, frames, *, rgb=(RGB_W, RGB_H), K=(1400.0, 1401.0, 955.0, 725.0), conf=None, fps=60):
    import lzfse
    h, w = frames[0].shape
    fx, fy, cx, cy = K
    meta = {"w": rgb[0], "h": rgb[1], "dw": w, "dh": h, "fps": fps, "cameraType": 1,
            "K": [fx, 0, 0, 0, fy, 0, cx, cy, 1], "poses": [[0, 0, 0, 1, 0, 0, 0]] * len(frames)}
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("metadata", json.dumps(meta))
        for i, d in enumerate(frames):
            z.writestr(f"rgbd/{i}.depth", lzfse.compress(np.asarray(d, np.float32).tobytes()))
            c = np.full(d.shape, 2, np.uint8) if conf is None else conf[i]
            z.writestr(f"rgbd/{i}.conf", lzfse.compress(np.asarray(c, np.uint8).tobytes()))
            z.writestr(f"rgbd/{i}.jpg", cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))[1].tobytes())
    return Path(path)


def write_r3d_export(root, frames, *, rgb=(RGB_W, RGB_H), K=(1400.0, 1401.0, 955.0, 725.0), half=False):
    import OpenEXR
    root = Path(root)
    (root / "rgbd").mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape
    fx, fy, cx, cy = K
    (root / "metadata.json").write_text(json.dumps(
        {"w": rgb[0], "h": rgb[1], "dw": w, "dh": h, "fps": 30, "K": [fx, 0, 0, 0, fy, 0, cx, cy, 1]}))
    for i, d in enumerate(frames):
        px = np.asarray(d, np.float16 if half else np.float32)
        OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                     {"R": px, "G": px, "B": px}).write(str(root / "rgbd" / f"{i}.exr"))
        cv2.imwrite(str(root / "rgbd" / f"{i}.jpg"), np.zeros((8, 8, 3), np.uint8))
    return root


def mp4_with_size(path, w, h):
    """The smallest MP4 carrying a video track header (tkhd) of w x h."""
    tkhd_body = b"\0" * 76 + struct.pack(">II", w << 16, h << 16)
    tkhd = struct.pack(">I4s", 8 + len(tkhd_body), b"tkhd") + tkhd_body
    trak = struct.pack(">I4s", 8 + len(tkhd), b"trak") + tkhd
    moov = struct.pack(">I4s", 8 + len(trak), b"moov") + trak
    ftyp = struct.pack(">I4s4sI", 16, b"ftyp", b"isom", 0)
    Path(path).write_bytes(ftyp + moov)


def write_stray(root, frames, *, K=(1400.0, 1401.0, 955.0, 725.0), conf=None, per_frame_K=False,
                rgb=(RGB_W, RGB_H), npy=False, skip=()):
    root = Path(root)
    (root / "depth").mkdir(parents=True, exist_ok=True)
    (root / "confidence").mkdir(exist_ok=True)
    fx, fy, cx, cy = K
    (root / "camera_matrix.csv").write_text(f"{fx},0.0,{cx}\n0.0,{fy},{cy}\n0.0,0.0,1.0\n")
    head = "timestamp, frame, x, y, z, qx, qy, qz, qw" + (", fx, fy, cx, cy" if per_frame_K else "")
    rows = [head]
    for i, d in enumerate(frames):
        extra = f", {fx}, {fy}, {cx}, {cy}" if per_frame_K else ""
        rows.append(f"{i / 60:.6f}, {i:06d}, 0, 0, 0, 0, 0, 0, 1{extra}")
        if i in skip:
            continue
        mm = np.rint(np.asarray(d) * 1000).astype(np.uint16)
        if npy:
            np.save(root / "depth" / f"{i:06d}.npy", mm)
        else:
            cv2.imwrite(str(root / "depth" / f"{i:06d}.png"), mm)
        c = np.full(d.shape, 2, np.uint8) if conf is None else conf[i]
        cv2.imwrite(str(root / "confidence" / f"{i:06d}.png"), c)
    (root / "odometry.csv").write_text("\n".join(rows) + "\n")
    if rgb is not None:
        mp4_with_size(root / "rgb.mp4", *rgb)
    return root


def write_tum(root, frames, fps=30.0):
    root = Path(root)
    (root / "depth").mkdir(parents=True, exist_ok=True)
    lines = ["# depth maps", "# file: 'rgbd_dataset_freiburg1_xyz.bag'", "# timestamp filename"]
    for i, d in enumerate(frames):
        t = 1305031102.160407 + i / fps
        name = f"depth/{t:.6f}.png"
        cv2.imwrite(str(root / name), np.rint(np.asarray(d) * 5000).astype(np.uint16))
        lines.append(f"{t:.6f} {name}")
    (root / "depth.txt").write_text("\n".join(lines) + "\n")
    return root
