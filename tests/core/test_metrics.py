"""metrics.py on hand-made keypoints whose errors are known exactly."""
import re

import numpy as np
import pytest

from smd_handcap.eval.metrics import format_score, keypoint_errors, score
from smd_handcap.model import dofs


def _gt(frames=5, seed=0):
    return np.random.default_rng(seed).normal(0, 0.05, size=(frames, 21, 3)) + [0, 0, 0.5]


def _unit(shape, seed=1):
    v = np.random.default_rng(seed).normal(size=shape + (3,))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_keypoint_errors_are_euclidean_metres():
    gt = _gt(2)
    pred = gt.copy()
    pred[1, 7] += [0.003, 0.004, 0.0]
    err = keypoint_errors(pred, gt)
    assert err.shape == (2, 21)
    assert err[1, 7] == pytest.approx(0.005)
    assert np.count_nonzero(err) == 1


def test_constant_10mm_offset():
    gt = _gt(6)
    pred = gt + 0.010 * _unit((6, 21))               # 10 mm in a random direction each
    s = score(pred, gt, lost=np.zeros(6, bool))
    for key in ("mean_mm", "median_mm", "tips_mean_mm", "tips_median_mm"):
        assert s[key] == pytest.approx(10.0)
    assert s["under_20mm_pct"] == s["under_30mm_pct"] == s["under_40mm_pct"] == 100.0
    assert s["frames"] == 6 and s["lost"] == 0


def test_mixed_errors_thresholds_and_fingertips():
    gt = _gt(2)
    err_mm = np.full((2, 21), 5.0)
    thumb_tip = dofs.KEYPOINT_NAMES.index("thumb_tip")
    err_mm[1, thumb_tip] = 25.0                      # frame 1's worst keypoint: 25 mm
    pred = gt + (err_mm / 1000.0)[..., None] * _unit((2, 21))
    s = score(pred, gt, lost=[False, True])
    assert s["mean_mm"] == pytest.approx((41 * 5 + 25) / 42)
    assert s["median_mm"] == pytest.approx(5.0)
    assert s["tips_mean_mm"] == pytest.approx((9 * 5 + 25) / 10)
    assert s["tips_median_mm"] == pytest.approx(5.0)
    assert s["under_20mm_pct"] == 50.0               # frame 1 fails 20 mm ...
    assert s["under_30mm_pct"] == 100.0              # ... but passes 30 mm
    assert s["lost"] == 1 and s["frames"] == 2
    assert len(dofs.FINGERTIPS) == 5


def test_threshold_is_strictly_under():
    gt = _gt(1)
    pred = gt + 0.040 * _unit((1, 21))               # exactly 40 mm (to rounding)
    pred[0, 0] = gt[0, 0] + [0.0405, 0, 0]
    assert score(pred, gt)["under_40mm_pct"] == 0.0


def test_bad_inputs_raise():
    gt = _gt(3)
    with pytest.raises(ValueError, match="21,3"):
        keypoint_errors(gt[:, :20], gt[:, :20])
    with pytest.raises(ValueError, match="pred"):
        keypoint_errors(gt[:2], gt)
    nan = gt.copy()
    nan[2, 4, 1] = np.nan
    with pytest.raises(ValueError, match="not finite.*frame 2"):
        score(nan, gt)
    with pytest.raises(ValueError, match="no frames"):
        score(gt[:0], gt[:0])


def test_format_score_is_an_aligned_table():
    gt = _gt(4)
    s = score(gt + 0.010 * _unit((4, 21)), gt, lost=[0, 0, 1, 0])
    text = format_score(s)
    lines = text.splitlines()
    assert len(lines) == 10
    rows = [re.match(r"^(\S.*?)\s{2,}(\S+)(?: (mm|%))?$", line) for line in lines]
    assert all(rows), text
    assert len({m.end(2) for m in rows}) == 1, text  # values right-aligned in one column
    values = {m.group(1): m.group(2) for m in rows}
    assert values["frames"] == "4" and values["lost"] == "1"
    assert values["left out of the errors (lost)"] == "0"        # lost, but with keypoints
    assert values["mean keypoint error"] == "10.0"
    assert values["frames, worst keypoint < 20 mm"] == "100.0"
    assert "-" == dict((m.group(1), m.group(2)) for m in
                       (re.match(r"^(\S.*?)\s{2,}(\S+)", ln) for ln in
                        format_score(score(gt, gt)).splitlines()))["lost"]


def test_lost_frames_without_keypoints_are_counted_not_averaged():
    """A lost frame's keypoints are NaN: left out of the errors, counted as a frame whose
    worst keypoint is under no threshold; NaN in a frame not marked lost is still refused."""
    from smd_handcap.eval.metrics import score
    gt = np.zeros((4, 21, 3))
    pred = gt + 0.005                                 # ~8.7 mm off everywhere
    pred[2] = np.nan
    lost = np.array([False, False, True, False])
    s = score(pred, gt, lost)
    assert s["without_keypoints"] == 1 and s["lost"] == 1
    assert s["mean_mm"] == pytest.approx(5 * np.sqrt(3), rel=1e-9)
    assert s["under_20mm_pct"] == pytest.approx(75.0)
    with pytest.raises(ValueError, match="not finite"):
        score(pred, gt, np.zeros(4, bool))
