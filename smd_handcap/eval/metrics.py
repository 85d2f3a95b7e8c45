"""Accuracy of tracked keypoints against ground truth (e.g. a synthetic take's gt.npz).

Errors are 3-D Euclidean distances in camera space. Lost frames are scored like any other
frame: their error is whatever the tracker output for them (usually the last good pose),
so losing the hand costs accuracy instead of being hidden; `lost` is reported beside it.
"""
from __future__ import annotations

import numpy as np

from ..model import dofs

THRESHOLDS_MM = (20, 30, 40)


def keypoint_errors(pred, gt) -> np.ndarray:
    """pred (F,21,3) m, gt (F,21,3) m -> per-keypoint distance (F,21) m."""
    pred = np.asarray(pred, np.float64)
    gt = np.asarray(gt, np.float64)
    if pred.shape != gt.shape or pred.ndim != 3 or pred.shape[1:] != (21, 3):
        raise ValueError(f"keypoints must both be (F,21,3); got pred {pred.shape}, gt {gt.shape}")
    bad = np.flatnonzero(~np.isfinite(pred).all(axis=(1, 2)))
    if len(bad):
        # a NaN would silently drop out of (or poison) every statistic; say which frames
        raise ValueError(f"predicted keypoints are not finite in {len(bad)} frame(s), "
                         f"first frame {bad[0]}")
    return np.linalg.norm(pred - gt, axis=-1)


def score(pred, gt, lost=None) -> dict:
    """Summary statistics of `keypoint_errors(pred, gt)`, all in mm or %.

    Keys: frames, lost (count, None when `lost` is not given), mean_mm, median_mm (over all
    keypoints of all frames), tips_mean_mm, tips_median_mm (dofs.FINGERTIPS only), and
    under_{20,30,40}mm_pct: % of frames whose worst keypoint error is below that threshold.
    """
    err = keypoint_errors(pred, gt) * 1000.0          # (F,21) mm
    if err.shape[0] == 0:
        raise ValueError("no frames to score")
    tips = err[:, list(dofs.FINGERTIPS)]
    worst = err.max(axis=1)
    out = {
        "frames": int(err.shape[0]),
        "lost": None if lost is None else int(np.count_nonzero(lost)),
        "mean_mm": float(err.mean()),
        "median_mm": float(np.median(err)),
        "tips_mean_mm": float(tips.mean()),
        "tips_median_mm": float(np.median(tips)),
    }
    for t in THRESHOLDS_MM:
        out[f"under_{t}mm_pct"] = float(100.0 * np.mean(worst < t))
    return out


def format_score(s: dict) -> str:
    """The dict of `score` as a small aligned table (one metric per line)."""
    rows = [("frames", f"{s['frames']}", ""),
            ("lost", "-" if s.get("lost") is None else f"{s['lost']}", ""),
            ("mean keypoint error", f"{s['mean_mm']:.1f}", "mm"),
            ("median keypoint error", f"{s['median_mm']:.1f}", "mm"),
            ("mean fingertip error", f"{s['tips_mean_mm']:.1f}", "mm"),
            ("median fingertip error", f"{s['tips_median_mm']:.1f}", "mm")]
    rows += [(f"frames, worst keypoint < {t} mm", f"{s[f'under_{t}mm_pct']:.1f}", "%")
             for t in THRESHOLDS_MM]
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    return "\n".join(f"{a:<{w0}}  {b:>{w1}} {c}".rstrip() for a, b, c in rows)
