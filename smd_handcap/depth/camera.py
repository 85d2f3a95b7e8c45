"""Depth-camera intrinsics and the one camera convention used everywhere.

Convention (the only place it is written down; everything else refers here):

- OpenCV pinhole camera: x right, y down, z forward (along the optical axis), metres.
- Depth is z, the distance along the optical axis, not the length of the ray.
- Pixel (u, v) = (column, row); pixel centres sit at integer coordinates, so the top-left
  pixel's centre is (0, 0) and the image spans u in [-0.5, width - 0.5].
- A pixel (u, v) with depth z back-projects to ((u - cx) z / fx, (v - cy) z / fy, z);
  a camera-space point (x, y, z) projects to (fx x / z + cx, fy y / z + cy).

`intrinsics.json` holds exactly the keys
{"width", "height", "fx", "fy", "cx", "cy", "depth_scale", "fps"}; `depth_scale` is metres per
stored depth unit (0.001 = millimetre PNGs).
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

JSON_KEYS = ("width", "height", "fx", "fy", "cx", "cy", "depth_scale", "fps")

# Horizontal field of view of the default camera: RealSense D4xx / Kinect-style depth sensors
# sit around 58-87 degrees; 60 degrees keeps a hand at 0.5 m a useful size in the image.
DEFAULT_HFOV_DEG = 60.0


class IntrinsicsError(ValueError):
    """An intrinsics file or value is invalid; the message names the file and the field."""


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a depth camera (pixels), plus depth units and frame rate."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    depth_scale: float = 0.001  # metres per stored depth unit
    fps: float = 30.0

    def __post_init__(self):
        # Validate and coerce (e.g. width 320.0 -> 320) so every Intrinsics is usable.
        for key, val in _validate(self.__dict__, source="Intrinsics").items():
            object.__setattr__(self, key, val)

    # ----- construction -------------------------------------------------------------------
    @classmethod
    def default(cls, width: int = 320, height: int = 240) -> "Intrinsics":
        """A plausible depth camera: 60 deg horizontal FOV, square pixels, centred."""
        fx = (width / 2.0) / math.tan(math.radians(DEFAULT_HFOV_DEG) / 2.0)
        return cls(width=int(width), height=int(height), fx=fx, fy=fx,
                   cx=(width - 1) / 2.0, cy=(height - 1) / 2.0)

    @classmethod
    def from_dict(cls, data: dict, source: str = "intrinsics") -> "Intrinsics":
        """Build from a dict with the JSON keys; errors name `source` and the field."""
        if not isinstance(data, dict):
            raise IntrinsicsError(f"{source}: expected a JSON object, got {type(data).__name__}")
        missing = [k for k in JSON_KEYS if k not in data]
        if missing:
            raise IntrinsicsError(f"{source}: missing key(s) {', '.join(missing)}")
        values = _validate(data, source=source)
        return cls(**values)

    @classmethod
    def from_json(cls, path) -> "Intrinsics":
        """Read `intrinsics.json`; raises IntrinsicsError naming the file and the field."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise IntrinsicsError(f"{path}: file not found") from None
        except OSError as exc:
            raise IntrinsicsError(f"{path}: cannot read ({exc.strerror or exc})") from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise IntrinsicsError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
        return cls.from_dict(data, source=str(path))

    load = from_json

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in JSON_KEYS}

    def save(self, path) -> None:
        """Write `intrinsics.json` atomically (temp file in the same folder, then replace)."""
        path = Path(path)
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
        tmp.write_text(json.dumps(self.to_dict(), indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, path)

    def scaled(self, width: int, height: int) -> "Intrinsics":
        """The same camera resampled to a (width, height) buffer (e.g. a low-res z-buffer).

        Scales about pixel edges, so with centres at integers c' = (c + 0.5) s - 0.5.
        """
        sx, sy = width / self.width, height / self.height
        return replace(self, width=int(width), height=int(height),
                       fx=self.fx * sx, fy=self.fy * sy,
                       cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5)

    def cropped(self, x0: int, y0: int, width: int, height: int) -> "Intrinsics":
        """The camera of the sub-image whose top-left pixel is (x0, y0) of this one."""
        return replace(self, width=int(width), height=int(height), cx=self.cx - x0, cy=self.cy - y0)

    # ----- geometry -----------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """Image shape (H, W) as numpy arrays use it."""
        return (self.height, self.width)

    @property
    def K(self) -> np.ndarray:
        """3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points_cam) -> np.ndarray:
        """points_cam (..., 3) m -> uv (..., 2) pixels. Points with z <= 0 give inf/nan."""
        return self.project_with_depth(points_cam)[0]

    def project_with_depth(self, points_cam) -> tuple[np.ndarray, np.ndarray]:
        """points_cam (..., 3) m -> (uv (..., 2) pixels, z (...,) m)."""
        p = np.asarray(points_cam, dtype=np.float64)
        if p.shape[-1] != 3:
            raise ValueError(f"points_cam must have shape (..., 3), got {p.shape}")
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv_z = 1.0 / z
        uv = np.empty(p.shape[:-1] + (2,), dtype=np.float64)
        uv[..., 0] = self.fx * p[..., 0] * inv_z + self.cx
        uv[..., 1] = self.fy * p[..., 1] * inv_z + self.cy
        return uv, z

    def backproject(self, u, v, z) -> np.ndarray:
        """Pixel coordinates u, v (broadcastable) and depth z m -> points_cam (..., 3) m."""
        u, v, z = np.broadcast_arrays(np.asarray(u, np.float64), np.asarray(v, np.float64),
                                      np.asarray(z, np.float64))
        return np.stack(((u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z), axis=-1)

    def pixel_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """(u (H,W), v (H,W)) pixel-centre coordinates as float64."""
        v, u = np.mgrid[0:self.height, 0:self.width].astype(np.float64)
        return u, v

    def depth_to_points(self, depth) -> np.ndarray:
        """depth (H,W) m -> points_cam (H,W,3) m; pixels with depth 0 give (0, 0, 0)."""
        depth = np.asarray(depth)
        if depth.shape != self.shape:
            raise ValueError(f"depth has shape {depth.shape}, intrinsics say {self.shape}")
        u, v = self.pixel_grid()
        return self.backproject(u, v, depth)

    def ray_directions(self) -> np.ndarray:
        """(H,W,3) rays through pixel centres, scaled so that z = 1."""
        u, v = self.pixel_grid()
        return self.backproject(u, v, 1.0)


def _validate(data: dict, source: str) -> dict:
    """Check types and ranges of the intrinsics fields present in `data`; return clean values."""
    out = {}
    for key in JSON_KEYS:
        if key not in data:
            continue
        val = data[key]
        # bool is an int subclass; "true" as a width is a bug, not a size.
        if isinstance(val, bool) or not isinstance(val, (int, float, np.integer, np.floating)):
            raise IntrinsicsError(f"{source}: field '{key}' must be a number, got {val!r}")
        if not math.isfinite(float(val)):
            raise IntrinsicsError(f"{source}: field '{key}' must be finite, got {val!r}")
        if key in ("width", "height"):
            if float(val) != int(val) or int(val) <= 0:
                raise IntrinsicsError(
                    f"{source}: field '{key}' must be a positive integer image size, got {val!r}")
            out[key] = int(val)
        else:
            out[key] = float(val)
            if key in ("fx", "fy") and out[key] <= 0:
                raise IntrinsicsError(f"{source}: field '{key}' (focal length) must be > 0, got {val!r}")
            if key in ("depth_scale", "fps") and out[key] <= 0:
                raise IntrinsicsError(f"{source}: field '{key}' must be > 0, got {val!r}")
    return out
