"""The tuning and report splits are disjoint in seed, motion and hand shape; the measures
and overlays of the other-world evaluation (eval/other_world.py, eval/overlay.py)."""
import numpy as np
import pytest

from smd_handcap.depth.camera import Intrinsics
from smd_handcap.eval import other_world
from smd_handcap.eval.overlay import overlay
from smd_handcap.eval.splits import SPLITS, TakeSpec, check_disjoint, more_tuning_specs, split_specs
from smd_handcap.model import kinematics
from smd_handcap.model.default_hand import default_hand
from smd_handcap.model.shape import Shape
from smd_handcap.synth import motion_params
from smd_handcap.synth.scenes import SCENES


def test_splits_disjoint_and_cover_every_scene():
    tuning, report = split_specs("tuning"), split_specs("report")
    check_disjoint(tuning, report)
    for what in ("seed", "motion", "hand", "name"):
        assert not {getattr(s, what) for s in tuning} & {getattr(s, what) for s in report}
    assert {s.shape_seed for s in tuning}.isdisjoint({s.shape_seed for s in report} - {None})
    assert [s.scene for s in tuning] == [s.scene for s in report] == list(SCENES)
    with pytest.raises(ValueError, match="seed"):
        check_disjoint(tuning, [TakeSpec("x", "plain", "webxr:left", "pinch", tuning[0].seed)])


def test_more_tuning_takes_are_the_tuning_world_on_other_seeds():
    """The further tuning takes: the tuning split's hands and motions only, none of the report
    split's seeds, motions or hand shapes, none of the tuning split's seeds; over 40 takes
    every scene with every hand."""
    more, tuning, report = more_tuning_specs(40), split_specs("tuning"), split_specs("report")
    check_disjoint(more, report)
    assert {s.seed for s in more}.isdisjoint({s.seed for s in tuning}) and len({s.seed for s in more}) == 40
    assert {s.hand for s in more} == set(SPLITS["tuning"]["hands"])
    assert {s.motion for s in more} == set(SPLITS["tuning"]["motions"])
    for scene in SCENES:
        assert {s.hand for s in more if s.scene == scene} == set(SPLITS["tuning"]["hands"])
    assert more_tuning_specs(10) == more[:10]


def test_explained_share_and_by_eye():
    intr = Intrinsics.default(160, 120)
    model = default_hand()
    p = motion_params("tap", 1)[0]
    rendered = other_world.model_depth(model, p, intr)
    mask = rendered > 0
    assert other_world.explained_share(rendered, mask, rendered) == 1.0
    assert other_world.explained_share(rendered + 0.03 * mask, mask, rendered) == 0.0
    kp = kinematics.keypoints(model, p)
    assert not other_world.by_eye(kp, kp)["mirrored"]
    swapped = kp.copy()
    swapped[[4, 20]] = kp[[20, 4]]
    e = other_world.by_eye(swapped, kp)
    assert e["mirrored"] and e["thumb_mm"] > 30
    sk = other_world.skeleton_mask(rendered, intr, kp)
    assert (sk & mask).sum() > 0.6 * mask.sum() and not (sk & ~mask).any()


def test_overlay_draws_the_skeleton_where_it_projects():
    intr = Intrinsics.default(160, 120)
    model = default_hand()
    p = motion_params("tap", 1)[0]
    depth = other_world.model_depth(model, p, intr)
    kp = kinematics.keypoints(model, p)
    img = overlay(depth, intr, kp, label="t", scale=2)
    assert img.shape == (240, 320, 3)
    u, v = (intr.project_with_depth(kp)[0][8] * 2).astype(int)       # index tip: orange dot
    b, g, r = img[v, u].astype(int)
    assert r > 200 and b < 60


def test_summarise_counts_lost_and_nan_frames():
    from smd_handcap.track.settings import FrameResult
    kp = np.zeros((21, 3))
    gt = np.zeros((3, 21, 3))
    rs = [FrameResult(np.zeros(26), kp + 0.005, False, 0.01, 1, 2.0),
          FrameResult(np.zeros(26), kp + np.nan, True, 0.03, 1, 9.0),
          FrameResult(np.zeros(26), kp + 0.05, True, 0.02, 1, 4.0)]
    m = other_world.summarise(rs, gt)
    assert m["lost"] == 2 and m["frames"] == 3
    assert m["under20_pct"] == pytest.approx(100 / 3)
    assert m["mean_mm"] == pytest.approx(np.mean([np.sqrt(3) * 5, np.sqrt(3) * 50]))
    assert m["ms_median"] == pytest.approx(20.0)


def test_definition_floor_is_zero_for_the_same_hand_and_finds_its_size():
    model = default_hand()
    p = motion_params("tap", 1)[0]
    same = other_world.definition_floor(model, kinematics.keypoints(model, p), scales=(0.9, 1.0, 1.1))
    assert same["scale"] == 1.0 and same["mean_mm"] < 0.5
    big = model.scaled(1.1, {"index": 1.15})
    f = other_world.definition_floor(model, kinematics.keypoints(big, p), scales=(0.9, 1.0, 1.1))
    assert f["scale"] == 1.1 and 0.5 < f["mean_mm"] < 10 and f["worst_keypoint"].startswith("index")


def test_reshaped_gives_the_built_in_hand_another_hands_proportions():
    model = default_hand()
    p = motion_params("tap", 1)[0]
    other = model.scaled(1.08, {"index": 1.1, "little": 0.9}, Shape(1.15, 0.85, 1.0))
    kp = kinematics.keypoints(other, p)
    floor = other_world.shape_floor(model, kp)
    hand = other_world.reshaped(model, floor)
    err = np.linalg.norm(kinematics.keypoints(hand, kinematics.fit_to_keypoints(hand, kp)) - kp, axis=1) * 1000
    uniform = other_world.definition_floor(model, kp)
    assert err.mean() < 1.0 < uniform["mean_mm"]          # the proportions were what was off
    assert floor["palm_length"] == pytest.approx(1.15, abs=0.03)
    assert floor["palm_width"] == pytest.approx(0.85, abs=0.05)
