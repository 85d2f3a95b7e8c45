"""Per-frame arrays the objective reads (§3.2): computed once per frame, on the hand's region.

Given a depth frame and the hand mask (segment.py), inside a region of interest:
- small holes inside the hand are repaired by interpolation (normalised convolution);
- every pixel knows its nearest pixel with depth (the paper's rule for background);
- the surface point map and unit normals (from depth gradients) are extended past the
  silhouette by nearest-neighbour values, so bilinear reads never mix in background.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .camera import Intrinsics


@dataclass(frozen=True)
class Observation:
    intr: Intrinsics
    x0: int                    # ROI origin in the full image, px
    y0: int
    valid: np.ndarray          # (h,w) bool: hand pixel with depth
    # flat, component-major arrays for the per-iteration reads (objective.residuals_t):
    # one `take` per read instead of 2-D fancy indexing
    surface_t: np.ndarray      # (6,h·w) camera-space surface point (m) and unit normal
                               # towards the camera per pixel, extended past the silhouette
    valid_flat: np.ndarray     # (h·w,) bool
    nearest_ray_t: np.ndarray  # (2,h·w) (x/z, y/z) of the nearest valid pixel's ray

    def __post_init__(self):
        # constants of the per-iteration projection, made once per frame
        h, w = self.valid.shape
        i = self.intr
        # as (2,1) columns for (2,N) points: focal lengths, ROI pixel offset and size
        object.__setattr__(self, "focal", np.array([[i.fx], [i.fy]]))
        object.__setattr__(self, "pixel_offset_t", np.array([[i.cx - self.x0], [i.cy - self.y0]]))
        object.__setattr__(self, "size_t", np.array([[w], [h]], dtype=np.uint64))
        object.__setattr__(self, "size_t_max", np.array([[w - 1], [h - 1]]))

    @property
    def shape(self):
        return self.valid.shape


def repair_holes(depth: np.ndarray, mask: np.ndarray, radius: int = 2) -> np.ndarray:
    """Fill pixels inside the closed hand mask that have no depth with the mean of their
    valid neighbours (normalised box filter); larger holes stay holes. (h,w) m."""
    valid = (depth > 0) & mask
    k = 2 * radius + 1
    closed = cv2.morphologyEx(valid.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((k, k), np.uint8)) > 0
    out = np.where(valid, depth, 0).astype(np.float32)
    num = cv2.blur(out, (k, k))
    den = cv2.blur(valid.astype(np.float32), (k, k))
    fill = closed & ~valid & (den > 0.2)
    out[fill] = num[fill] / den[fill]
    return out


def make_observation(depth: np.ndarray, mask: np.ndarray, intr: Intrinsics,
                     margin: int = 24) -> Observation | None:
    """Observation of the hand pixels `mask (H,W)` of `depth (H,W)` m, or None if empty."""
    hand = (mask & (depth > 0)).astype(np.uint8)
    bx, by, bw, bh = cv2.boundingRect(hand)
    if bw == 0 or bh == 0:
        return None
    h, w = depth.shape
    y0, y1 = max(by - margin, 0), min(by + bh + margin, h)
    x0, x1 = max(bx - margin, 0), min(bx + bw + margin, w)
    d = repair_holes(depth[y0:y1, x0:x1], mask[y0:y1, x0:x1])
    valid = d > 0
    # nearest valid pixel for every ROI pixel (the background rule, and the extension):
    # OpenCV labels the valid pixels 1..n in raster order
    _, label = cv2.distanceTransformWithLabels((~valid).astype(np.uint8), cv2.DIST_L2, 5,
                                               labelType=cv2.DIST_LABEL_PIXEL)
    rows, cols = np.nonzero(valid)                               # (raster order)
    label -= 1
    nv, nu = rows[label], cols[label]                            # (h,w) its row and column
    nearest = nv * d.shape[1]                                    # (h,w) flat index
    nearest += nu
    d_ext = d.reshape(-1)[nearest]
    # surface normals from depth gradients (eq. 4, exact for the pinhole camera):
    # n ∝ (fx Z_u, fy Z_v, −(Z + a fx Z_u + b fy Z_v)) with the ray (a, b, 1) of each pixel
    smooth = cv2.GaussianBlur(d_ext, (5, 5), 1.0)
    z_u = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    z_v = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    a = ((np.arange(x0, x1, dtype=np.float32) - intr.cx) / intr.fx)[None, :]
    b = ((np.arange(y0, y1, dtype=np.float32) - intr.cy) / intr.fy)[:, None]
    gu, gv = intr.fx * z_u, intr.fy * z_v
    gz = -(smooth + a * gu + b * gv)
    inv = 1.0 / np.sqrt(gu * gu + gv * gv + gz * gz)
    surface = np.empty((6,) + d.shape)                  # component planes, see Observation
    surface[0] = a * d_ext
    surface[1] = b * d_ext
    surface[2] = d_ext
    surface[3] = gu * inv
    surface[4] = gv * inv
    surface[5] = gz * inv
    ray = np.empty((2,) + d.shape)
    ray[0] = (nu + (x0 - intr.cx)) / intr.fx
    ray[1] = (nv + (y0 - intr.cy)) / intr.fy
    return Observation(intr=intr, x0=int(x0), y0=int(y0), valid=valid,
                       surface_t=surface.reshape(6, -1), valid_flat=valid.reshape(-1),
                       nearest_ray_t=ray.reshape(2, -1))
