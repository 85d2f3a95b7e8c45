"""Accuracy of tracked keypoints against ground truth (e.g. a synthetic take's gt.npz).

Errors are 3-D Euclidean distances in camera space. A lost frame has no keypoints (NaN):
it is left out of the mean and median errors and counted explicitly, as a frame whose worst
keypoint is not under any threshold, so losing the hand costs the frame shares.
"""
from __future__ import annotations

import numpy as np

from ..model import dofs

THRESHOLDS_MM = (20, 30, 40)


def keypoint_errors(pred, gt, lost=None) -> np.ndarray:
    """pred (F,21,3) m, gt (F,21,3) m -> per-keypoint distance (F,21) m; the frames `lost`
    (F,) bool marks may have no keypoints (NaN), their errors are then NaN."""
    pred = np.asarray(pred, np.float64)
    gt = np.asarray(gt, np.float64)
    if pred.shape != gt.shape or pred.ndim != 3 or pred.shape[1:] != (21, 3):
        raise ValueError(f"keypoints must both be (F,21,3); got pred {pred.shape}, gt {gt.shape}")
    bad = ~np.isfinite(pred).all(axis=(1, 2))
    if lost is not None:
        bad &= ~np.asarray(lost, bool)
    bad = np.flatnonzero(bad)
    if len(bad):
        # a NaN would silently drop out of (or poison) every statistic; say which frames
        raise ValueError(f"predicted keypoints are not finite in {len(bad)} frame(s), "
                         f"first frame {bad[0]}")
    return np.linalg.norm(pred - gt, axis=-1)


def score(pred, gt, lost=None) -> dict:
    """Summary statistics of `keypoint_errors(pred, gt)`, all in mm or %.

    Keys: frames, lost (count, None when `lost` is not given), without_keypoints (lost
    frames left out of the errors), mean_mm, median_mm (over all keypoints of the frames with
    keypoints), tips_mean_mm, tips_median_mm (dofs.FINGERTIPS only), and
    under_{20,30,40}mm_pct: % of all frames whose worst keypoint error is below that threshold
    (a frame without keypoints is not).
    """
    err = keypoint_errors(pred, gt, lost) * 1000.0          # (F,21) mm
    if err.shape[0] == 0:
        raise ValueError("no frames to score")
    seen = np.isfinite(err).all(axis=1)                  # frames with keypoints
    tips = err[seen][:, list(dofs.FINGERTIPS)]
    worst = np.where(seen, np.nan_to_num(err, nan=np.inf).max(axis=1), np.inf)
    scored = err[seen]
    nan = float("nan")
    out = {
        "frames": int(err.shape[0]),
        "lost": None if lost is None else int(np.count_nonzero(lost)),
        "without_keypoints": int(np.count_nonzero(~seen)),
        "mean_mm": float(scored.mean()) if len(scored) else nan,
        "median_mm": float(np.median(scored)) if len(scored) else nan,
        "tips_mean_mm": float(tips.mean()) if len(tips) else nan,
        "tips_median_mm": float(np.median(tips)) if len(tips) else nan,
    }
    for t in THRESHOLDS_MM:
        out[f"under_{t}mm_pct"] = float(100.0 * np.mean(worst < t))
    return out


def format_score(s: dict) -> str:
    """The dict of `score` as a small aligned table (one metric per line)."""
    rows = [("frames", f"{s['frames']}", ""),
            ("lost", "-" if s.get("lost") is None else f"{s['lost']}", ""),
            ("left out of the errors (lost)", f"{s.get('without_keypoints', 0)}", ""),
            ("mean keypoint error", f"{s['mean_mm']:.1f}", "mm"),
            ("median keypoint error", f"{s['median_mm']:.1f}", "mm"),
            ("mean fingertip error", f"{s['tips_mean_mm']:.1f}", "mm"),
            ("median fingertip error", f"{s['tips_median_mm']:.1f}", "mm")]
    rows += [(f"frames, worst keypoint < {t} mm", f"{s[f'under_{t}mm_pct']:.1f}", "%")
             for t in THRESHOLDS_MM]
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    return "\n".join(f"{a:<{w0}}  {b:>{w1}} {c}".rstrip() for a, b, c in rows)
