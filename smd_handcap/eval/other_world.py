"""Measures for takes the tracker was not built from: the other-hand renders and real frames.

- `explained_share`: of the hand's pixels, the share whose depth the tracked model explains
  (the model, rendered at the tracked pose, lies within `tol` of the data there);
- `skeleton_mask`: a hand's pixels where no mask is known (real frames): data points within
  `radius` of the segments of a skeleton (21 keypoints, e.g. placed by eye), palm included;
- `by_eye`: a tracked frame's thumb tip and fingertips against keypoints placed by eye, and
  whether its thumb sits on the little finger's side (mirrored);
- `hand_boxes`, `off_the_hand`: a real take's boxes drawn around the hand, and whether a
  tracked frame's palm lies outside its box (a hand fitted to the head, the body or a forearm's end);
- `summarise`: a take's row: mean keypoint error, frames with the worst keypoint < 20 mm,
  the keypoint most often the worst, frames lost, ms/frame median and p95, mean residual,
  mean explained share.
All distances in metres inside, millimetres in the returned summaries.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..depth.camera import Intrinsics
from ..model import dofs, kinematics
from ..model.hand_model import HandModel
from ..synth import raster
from .metrics import keypoint_errors

THUMB_TIP, LITTLE_TIP = 4, 20
FINGER_TIPS = (8, 12, 16, 20)
# bones of the 21-keypoint skeleton (MediaPipe order), plus the palm's cross links
BONES = tuple((0, d * 4 + 1) for d in range(5)) + tuple(
    (d * 4 + k, d * 4 + k + 1) for d in range(5) for k in (1, 2, 3)) + ((5, 9), (9, 13), (13, 17), (2, 5))


def model_depth(model: HandModel, params: np.ndarray, intr: Intrinsics, scale: float = 1.0) -> np.ndarray:
    """(H,W) m the tracker's model (resized by `scale` about its wrist) rendered at params."""
    m = model if scale == 1.0 else model.scaled(scale)
    return raster.render_depth(kinematics.skin(m, params), m.triangles, intr, cull_backfaces=True)


def explained_share(depth_m: np.ndarray, hand_mask: np.ndarray, rendered_m: np.ndarray, tol: float = 0.015) -> float:
    """Share (0-1) of the data pixels in `hand_mask` (H,W) whose depth (H,W) m the rendered
    model (H,W) m matches within `tol` m; NaN when the mask holds no data."""
    hand = hand_mask & (depth_m > 0)
    if not hand.any():
        return float("nan")
    ok = hand & (rendered_m > 0) & (np.abs(rendered_m - depth_m) < tol)
    return float(ok.sum() / hand.sum())


def skeleton_mask(depth_m: np.ndarray, intr: Intrinsics, keypoints: np.ndarray, radius: float = 0.018) -> np.ndarray:
    """(H,W) bool: data points within `radius` m of the skeleton's bones (keypoints (21,3) m),
    or inside the palm's quad's slab (wrist, index, little MCPs)."""
    pts = intr.ray_directions() * depth_m[..., None]
    valid = depth_m > 0
    p = pts[valid]                                                    # (N,3)
    a = keypoints[[b[0] for b in BONES]]
    b = keypoints[[b[1] for b in BONES]]
    ab = b - a
    t = np.clip(np.einsum("nbi,bi->nb", p[:, None] - a[None], ab) / np.einsum("bi,bi->b", ab, ab), 0, 1)
    d = np.linalg.norm(p[:, None] - (a[None] + t[..., None] * ab[None]), axis=-1).min(1)
    out = np.zeros(depth_m.shape, bool)
    out[valid] = d < radius
    return out


def by_eye(keypoints: np.ndarray, eye: np.ndarray) -> dict:
    """Frame keypoints (21,3) m against `eye` (21,3) m: thumb_mm, tips_mm (mean of the
    four fingertips), mirrored (the thumb tip nearer the eye's little fingertip)."""
    thumb = float(np.linalg.norm(keypoints[THUMB_TIP] - eye[THUMB_TIP]) * 1000)
    tips = float(np.mean(np.linalg.norm(keypoints[list(FINGER_TIPS)] - eye[list(FINGER_TIPS)], axis=1)) * 1000)
    mirrored = bool(np.linalg.norm(keypoints[THUMB_TIP] - eye[LITTLE_TIP])
                    < np.linalg.norm(keypoints[THUMB_TIP] - eye[THUMB_TIP]))
    return {"thumb_mm": thumb, "tips_mm": tips, "mirrored": mirrored}


def hand_boxes(take_dir) -> list:
    """A real take's boxes around the hand, one (u0, v0, u1, v1) px per frame of the full
    frame (its `hand_boxes_by_eye.json`, drawn and checked by eye)."""
    return json.loads((Path(take_dir) / "hand_boxes_by_eye.json").read_text())["boxes"]


def pose_by_eye(take_dir) -> np.ndarray:
    """(21,3) m: a real take's frame-0 keypoints placed by eye (its `start_pose_by_eye.json`)."""
    return np.array(json.loads((Path(take_dir) / "start_pose_by_eye.json").read_text())["keypoints"])


def off_the_hand(keypoints: np.ndarray, box, intr: Intrinsics) -> bool:
    """Whether the palm's centre (the mean of `dofs.PALM_KEYPOINTS` of keypoints (21,3) m) projects outside
    `box` (u0, v0, u1, v1) px of the full frame; a lost frame (NaN) is not off the hand."""
    if not np.all(np.isfinite(keypoints)):
        return False
    u, v = intr.project(keypoints[list(dofs.PALM_KEYPOINTS)].mean(0)[None])[0]
    return not (box[0] <= u <= box[2] and box[1] <= v <= box[3])


def summarise(results, gt_keypoints: np.ndarray | None = None, explained=None) -> dict:
    """One take's row from its FrameResults (and gt (F,21,3) m, per-frame explained shares)."""
    secs = np.array([r.seconds for r in results]) * 1000
    out = {"frames": len(results), "lost": int(sum(bool(r.lost) for r in results)),
           "ms_median": float(np.median(secs)), "ms_p95": float(np.percentile(secs, 95)),
           "residual_mm": float(np.nanmean([r.residual_mm for r in results])),
           "scale": float(results[-1].scale),
           "explained_pct": float("nan") if explained is None else float(np.nanmean(explained) * 100)}
    if gt_keypoints is not None:
        # lost frames may carry NaN keypoints: they count as frames over 20 mm and are left
        # out of the means (`lost` says how many)
        kp = np.stack([r.keypoints for r in results])
        finite = np.isfinite(kp).all(axis=(1, 2))
        err = np.full(kp.shape[:2], np.inf)
        if finite.any():
            err[finite] = keypoint_errors(kp[finite], gt_keypoints[:len(results)][finite]) * 1000
        worst = np.bincount(err[finite].argmax(1), minlength=21) if finite.any() else np.zeros(21, int)
        out.update(worst_keypoint=dofs.KEYPOINT_NAMES[int(worst.argmax())],
                   mean_mm=float(err[finite].mean()) if finite.any() else float("nan"),
                   under20_pct=float(np.mean(err.max(1) < 20) * 100),
                   tips_mm=float(err[finite][:, list(dofs.FINGERTIPS)].mean()) if finite.any() else float("nan"))
    return out


def definition_floor(model: HandModel, keypoints: np.ndarray, scales=np.linspace(0.8, 1.25, 7)) -> dict:
    """The error a perfect tracker would still make: `model` (the tracker's hand) resized
    uniformly to each of `scales` and fitted to another hand's own joints `keypoints (21,3)`
    m by least squares (kinematics.fit_to_keypoints); the best scale's mean_mm, max_mm and
    the keypoint where it is largest. Per-digit lengths are not fitted (the tracker
    calibrates those too), so this is an upper bound of the floor."""
    best = None
    for s in scales:
        m = model.scaled(float(s))
        err = np.linalg.norm(kinematics.keypoints(m, kinematics.fit_to_keypoints(m, keypoints)) - keypoints,
                             axis=1) * 1000
        if best is None or err.mean() < best["mean_mm"]:
            best = {"scale": float(s), "mean_mm": float(err.mean()), "max_mm": float(err.max()),
                    "worst_keypoint": dofs.KEYPOINT_NAMES[int(err.argmax())]}
    return best


def shape_floor(model: HandModel, keypoints: np.ndarray, start_scale: float = 1.0) -> dict:
    """The floor once the hand's proportions are fitted too (`fit.proportions.fit_proportions`
    to the hand's own joints `keypoints (21,3)` m): its mean_mm, max_mm, worst_keypoint and
    the factors found (size, palm length and width, digit lengths)."""
    from ..fit.proportions import fit_proportions
    return fit_proportions(model, keypoints, start_scale)


def reshaped(model: HandModel, floor: dict) -> HandModel:
    """`model` given the proportions `shape_floor` found for another hand (size, palm length
    and width, digit lengths): the hand a perfect shape calibration would track with."""
    return model.scaled(floor["scale"], floor["digit_scale"], floor["shape"])
