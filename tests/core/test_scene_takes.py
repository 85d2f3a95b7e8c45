"""Evaluation takes on disk (synth/scene_takes.py) and one bench row on them (slow)."""
import json
from pathlib import Path

import numpy as np
import pytest

from smd_handcap.eval import other_world
from smd_handcap.eval.splits import TakeSpec
from smd_handcap.io.take import Take
from smd_handcap.model.default_hand import default_hand
from smd_handcap.synth.real_sensor import RealSensorModel
from smd_handcap.synth.scene_takes import write_eval_take
from smd_handcap.synth.sensor import SensorModel

ASSETS = Path(__file__).resolve().parents[1] / "assets" / "webxr-generic-hand"
QUIET = RealSensorModel(base=SensorModel(), multipath=0.0, flying_prob=0.0, baseline=0.0,
                        grazing_deg=89.9, dark_fraction=0.0)


def test_eval_take_layout_and_truth(tmp_path):
    spec = TakeSpec("t", "clutter", "webxr:left", "pinch", 4, frames=3, width=160, height=120)
    path = write_eval_take(tmp_path / "take", spec, ASSETS)
    take = Take.open(path)
    gt = np.load(path / "gt.npz")
    assert len(take) == 3 and gt["keypoints"].shape == (3, 21, 3) and gt["hand_mask"].shape == (3, 120, 160)
    assert str(gt["side"]) == "left"
    start = json.loads((path / "start_pose.json").read_text())
    np.testing.assert_allclose(start["keypoints"], gt["keypoints"][0])
    depth = next(take.frames()).depth
    hand = gt["hand_mask"][0]
    assert hand.sum() > 100 and (depth[hand] > 0).mean() > 0.6       # edge, grazing, dark holes
    # the hand's pixels read the hand's depth (within noise and multipath)
    z = gt["keypoints"][0][:, 2]
    assert np.all((depth[hand & (depth > 0)] > z.min() - 0.03) & (depth[hand & (depth > 0)] < z.max() + 0.03))


@pytest.mark.slow
def test_bench_row_on_the_builtin_hand(tmp_path, monkeypatch):
    from bench import real_bench
    monkeypatch.setattr(real_bench, "OVERLAYS", tmp_path / "overlays")
    spec = TakeSpec("t", "plain", "builtin:right", "tap", 7, frames=4)
    path = write_eval_take(tmp_path / "take", spec, ASSETS, QUIET)
    row = real_bench.synthetic_row(path, start=False)
    # the tracker's own hand in the benchmark's world: tracked (it was 1-2 mm)
    assert row["frames"] == 4 and row["lost"] == 0 and row["mean_mm"] < 10
    assert row["explained_pct"] > 50 and row["mirrored_pct"] == 0
    assert len(list((tmp_path / "overlays" / "synthetic").glob("*.png"))) == 2


@pytest.mark.slow
def test_bench_row_with_a_hands_own_proportions_given(tmp_path, monkeypatch):
    # the own-proportions tables: the varied hand's shape given, nothing calibrated, and the
    # row tracks it at least as well as the built-in proportions calibrated on 4 frames
    from bench import real_bench
    monkeypatch.setattr(real_bench, "OVERLAYS", tmp_path / "overlays")
    spec = TakeSpec("t", "plain", "varied:3:right", "tap", 7, frames=4)
    path = write_eval_take(tmp_path / "take", spec, ASSETS, QUIET)
    _, _, floor = real_bench.own_proportions(spec.hand)
    model = other_world.reshaped(default_hand("right"), floor)
    given = real_bench.synthetic_row(path, start=False, overlay_frames=(), model=model, settings=real_bench.GIVEN)
    assert given["scale"] == 1.0                           # the size is the model's: no votes
    assert floor["palm_width"] > 1.1                       # (shape 3: a wide palm, a short hand)
    auto = real_bench.synthetic_row(path, start=False, overlay_frames=())
    assert given["lost"] == 0 and given["mean_mm"] < min(auto["mean_mm"], 10)
    assert not (tmp_path / "overlays" / "synthetic").exists()
