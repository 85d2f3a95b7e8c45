"""Overlays: a tracked skeleton drawn over the depth frame it was fitted to (PNG, cv2).

The depth is shown as a grey ramp (near = bright, no data = black) over the range of the
hand's depths; each digit's bones in its own colour (thumb red, index orange, middle
yellow, ring green, little blue), joints as dots, the thumb tip ringed; a reference
skeleton (ground truth, or a pose placed by eye) thin and white. Lost frames say so.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..depth.camera import Intrinsics
from .other_world import BONES

DIGIT_BGR = ((60, 60, 255), (0, 150, 255), (0, 230, 255), (80, 220, 80), (255, 140, 40))


def depth_image(depth_m: np.ndarray, near: float, far: float) -> np.ndarray:
    """(H,W,3) uint8 grey ramp of depth (H,W) m between near and far; no data black."""
    g = np.clip((far - depth_m) / max(far - near, 1e-6), 0, 1) * 200 + 40
    g = np.where(depth_m > 0, g, 0).astype(np.uint8)
    return cv2.cvtColor(g, cv2.COLOR_GRAY2BGR)


def _digit(bone) -> int:
    return min(4, (max(bone) - 1) // 4)


def draw_skeleton(img, uv, colour=None, thickness=2):
    for a, b in BONES:
        c = colour or DIGIT_BGR[_digit((a, b))]
        cv2.line(img, tuple(int(x) for x in uv[a]), tuple(int(x) for x in uv[b]), c, thickness, cv2.LINE_AA)


def overlay(depth_m: np.ndarray, intr: Intrinsics, keypoints: np.ndarray, reference=None,
            label: str = "", lost: bool = False, scale: int = 1) -> np.ndarray:
    """(H·scale, W·scale, 3) uint8 BGR: the skeleton keypoints (21,3) m over depth (H,W) m."""
    ok = depth_m > 0
    z = keypoints[:, 2]
    near = float(np.nanmin(z) - 0.08) if np.isfinite(z).all() else float(depth_m[ok].min() if ok.any() else 0)
    img = depth_image(depth_m, near, near + 0.5)
    if scale != 1:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    s = float(scale)
    if reference is not None:
        ruv = intr.project_with_depth(np.asarray(reference, float))[0] * s
        draw_skeleton(img, ruv, colour=(255, 255, 255), thickness=1)
    if np.isfinite(keypoints).all():
        uv = intr.project_with_depth(np.asarray(keypoints, float))[0] * s
        draw_skeleton(img, uv)
        for i, p in enumerate(uv):
            cv2.circle(img, (int(p[0]), int(p[1])), 3, DIGIT_BGR[min(4, max(i - 1, 0) // 4)], -1, cv2.LINE_AA)
        cv2.circle(img, (int(uv[4][0]), int(uv[4][1])), 8, DIGIT_BGR[0], 2, cv2.LINE_AA)
    text = label + ("  LOST" if lost else "")
    cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 255, 255), 1, cv2.LINE_AA)
    return img
