"""Large planes (a desk under the hand, a wall or table behind it) found by RANSAC and taken
out of the depth before the hand is looked for: a hand lying on a desk is one surface with
it, and the nearest blob, the hand region and the tracking band all flooded into the desk.
"""
from __future__ import annotations

import numpy as np

from .camera import Intrinsics


def find_plane(depth: np.ndarray, intr: Intrinsics, rng: np.random.Generator, *, tries: int = 48,
               sample: int = 2000, inlier: float = 0.008, min_share: float = 0.2):
    """(unit normal (3,), offset m) of the plane n·x = offset holding the most valid pixels,
    if they are at least `min_share` of the image (within `inlier` m), else None: a desk or a
    wall fills much of the view, a torso behind the hand (also nearly flat) much less."""
    vs, us = np.nonzero(depth > 0)
    if len(vs) < 100:
        return None
    pick = rng.integers(0, len(vs), min(sample, len(vs)))
    z = depth[vs[pick], us[pick]]
    pts = np.stack([(us[pick] - intr.cx) * z / intr.fx, (vs[pick] - intr.cy) * z / intr.fy, z], -1)  # (S,3)
    tri = pts[rng.integers(0, len(pts), (tries, 3))]                                      # (T,3,3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-9
    if not ok.any():
        return None
    n, tri = n[ok] / norm[ok, None], tri[ok]
    offset = np.einsum("ti,ti->t", n, tri[:, 0])
    inliers = np.abs(pts @ n.T - offset) < inlier                                          # (S,T)
    best = int(np.argmax(inliers.sum(0)))
    if inliers[:, best].mean() * len(vs) < min_share * depth.size:
        return None
    on = pts[inliers[:, best]]                                  # refined: least squares on its inliers
    centre = on.mean(0)
    normal = np.linalg.svd(on - centre, full_matrices=False)[2][2]
    return normal, float(normal @ centre)


def remove_plane(depth: np.ndarray, intr: Intrinsics, plane, tol: float = 0.01) -> np.ndarray:
    """`depth` (H,W) m with the pixels within `tol` m of `plane` (find_plane's) set to 0."""
    normal, offset = plane
    h, w = depth.shape
    # a pixel's point is z · ((u − cx)/fx, (v − cy)/fy, 1): its distance is linear in z
    ray = ((np.arange(w) - intr.cx) / intr.fx * normal[0])[None, :] \
        + ((np.arange(h) - intr.cy) / intr.fy * normal[1])[:, None] + normal[2]         # (H,W)
    off = np.abs(depth * ray - offset) < tol
    return np.where(off & (depth > 0), 0.0, depth).astype(depth.dtype)
