"""Hand segmentation from depth alone (the paper used skin colour).

With a prediction (tracking): pixels within a depth band around the predicted hand, the
connected component(s) under the predicted palm, and a cut at the predicted wrist plane so
the forearm that comes with every real capture does not pull the palm up the arm.
Without one (first frame, recovery): the nearest blob, its arm end found from where it
leaves the image, cut one hand length from its far end (see init.py).
"""
from __future__ import annotations

import cv2
import numpy as np

from .camera import Intrinsics


def depth_band_mask(depth: np.ndarray, z_near: float, z_far: float) -> np.ndarray:
    """(H,W) bool: pixels with depth inside [z_near, z_far] m."""
    return (depth >= z_near) & (depth <= z_far)


def _seed_pixels(seeds_uv: np.ndarray, shape) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) int pixel columns and rows of seeds (N,2 u,v), rounded and kept on an image of `shape` (H,W)."""
    h, w = shape
    return (np.clip(np.rint(seeds_uv[:, 0]).astype(int), 0, w - 1),
            np.clip(np.rint(seeds_uv[:, 1]).astype(int), 0, h - 1))


def components_touching(mask: np.ndarray, seeds_uv: np.ndarray, min_pixels: int = 30) -> np.ndarray:
    """(H,W) bool: the connected components of `mask` that contain any seed pixel (N,2 u,v)."""
    # components of the mask with 1-2 px sensor holes bridged, so a finger separated from
    # the palm by an edge hole stays part of the hand
    bridged = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8))
    # (the labels alone: OpenCV's statistics cost 4x the labelling, the areas are one count)
    n, labels = cv2.connectedComponents(bridged, connectivity=8)
    u, v = _seed_pixels(seeds_uv, mask.shape)
    hit = np.flatnonzero(np.bincount(labels[v, u], minlength=n)[1:]) + 1     # (0: background)
    if len(hit) == 0:
        return np.zeros_like(mask, dtype=bool)
    if len(hit) <= 3:                              # the usual case: a compare per component
        keep = np.zeros_like(mask, dtype=bool)
        for label in hit:
            component = labels == label
            if np.count_nonzero(component) >= min_pixels:
                keep |= component
        return mask & keep
    lut = np.zeros(n, dtype=bool)                  # a lookup table: np.isin is 10x slower
    lut[hit[np.bincount(labels.ravel(), minlength=n)[hit] >= min_pixels]] = True
    return mask & lut[labels]


def wrist_cut(depth: np.ndarray, mask: np.ndarray, intr: Intrinsics, wrist: np.ndarray,
              forward: np.ndarray, margin: float = 0.015) -> np.ndarray:
    """Remove from `mask` the pixels whose 3-D point lies behind the wrist plane, i.e.
    (x − wrist) · forward < −margin, with `forward` the unit wrist -> fingers direction."""
    # a pixel's point is z · ((u − cx)/fx, (v − cy)/fy, 1): the test is linear in its depth
    h, w = mask.shape
    along = ((np.arange(w) - intr.cx) / intr.fx * forward[0])[None, :] \
        + ((np.arange(h) - intr.cy) / intr.fy * forward[1])[:, None] + forward[2]   # (h,w)
    return mask & (depth * along >= float(wrist @ forward) - margin)


def segment_predicted(depth: np.ndarray, intr: Intrinsics, model_points: np.ndarray,
                      wrist: np.ndarray, forward: np.ndarray, band: float = 0.07,
                      wrist_margin: float = 0.015, reach: float | None = None) -> np.ndarray:
    """Hand mask (H,W) bool around a predicted hand: `model_points (N,3)` m camera space
    (posed model surface), `wrist (3,)`, `forward (3,)` wrist -> middle MCP; `reach` (m):
    no pixel farther than this across the image from every model point (None: any)."""
    z = model_points[:, 2]
    seeds = intr.project(model_points)
    # work inside the predicted hand's box, grown by half its size (inter-frame motion)
    h, w = depth.shape
    lo, hi = seeds.min(0), seeds.max(0)
    grow = 0.5 * (hi - lo) + 20
    x0, y0 = (np.maximum(lo - grow, 0)).astype(int)
    x1, y1 = (np.minimum(hi + grow, [w - 1, h - 1]) + 1).astype(int)
    out = np.zeros(depth.shape, dtype=bool)
    if x1 <= x0 or y1 <= y0:
        return out
    crop = depth[y0:y1, x0:x1]
    mask = depth_band_mask(crop, z.min() - band, z.max() + band)
    crop_intr = intr.cropped(x0, y0, x1 - x0, y1 - y0)
    # cut before the components: a limb beside the hand that joins it only through the
    # forearm (the upper arm of a body behind) is then not part of the hand's component
    mask = wrist_cut(crop, mask, crop_intr, wrist, forward, wrist_margin)
    local = seeds - [x0, y0]
    if reach is not None:
        # a box or a second hand touching a fingertip joins its component: what lies past the
        # hand's own reach is not hand, however it is joined
        mask &= within_reach(crop, crop_intr, local, reach)
    out[y0:y1, x0:x1] = components_touching(mask, local)
    return out


def within_reach(depth: np.ndarray, intr: Intrinsics, seeds_uv: np.ndarray, reach: float) -> np.ndarray:
    """(H,W) bool: pixels whose distance across the image to the nearest seed (N,2 u,v),
    in metres at the pixel's own depth (m), is under `reach` m."""
    free = np.ones(depth.shape, np.uint8)
    u, v = _seed_pixels(seeds_uv, depth.shape)
    free[v, u] = 0
    px = cv2.distanceTransform(free, cv2.DIST_L2, 3)            # px to the nearest seed
    return px * depth < reach * intr.fx
