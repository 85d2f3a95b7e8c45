"""A start pose given as keypoints gives the hand's proportions too (`Tracker.start`,
fit/proportions.py), checked on its frame against the built-in proportions."""
import json
from pathlib import Path

import numpy as np
import pytest

from smd_handcap import synth
from smd_handcap.eval.splits import TakeSpec
from smd_handcap.fit.proportions import JOINTS_MM, fit_proportions
from smd_handcap.io.take import Take
from smd_handcap.model import dofs, kinematics
from smd_handcap.model.default_hand import default_hand
from smd_handcap.model.shape import Shape
from smd_handcap.synth.scene_takes import write_eval_take
from smd_handcap.track.tracker import Tracker, TrackerSettings

ASSETS = Path(__file__).resolve().parents[1] / "assets" / "webxr-generic-hand"


def frame0_error_mm(tracker, take, kp):
    r = tracker.track(take.read(0))
    assert not r.lost
    return np.linalg.norm(r.keypoints - kp, axis=1).mean() * 1000


def test_fit_proportions_finds_a_reshaped_hand_and_leaves_the_models_own():
    model = default_hand()
    p = synth.motion_params("tap", 1)[0]
    own = fit_proportions(model, kinematics.keypoints(model, p))
    assert own["scale"] == 1.0 and own["palm_length"] == 1.0 and set(own["digit_scale"].values()) == {1.0}
    other = model.scaled(0.92, {"index": 1.1, "ring": 0.9}, Shape(1.1, 0.9, 1.0))
    got = fit_proportions(model, kinematics.keypoints(other, p))
    assert got["mean_mm"] < 0.5 and got["scale"] == pytest.approx(0.92, abs=0.02)
    assert got["palm_length"] == pytest.approx(1.1, abs=0.03) and got["palm_width"] == pytest.approx(0.9, abs=0.05)
    assert got["digit_scale"]["index"] == pytest.approx(1.1, abs=0.03)


@pytest.mark.slow
def test_start_keypoints_of_another_hand_give_its_proportions(tmp_path):
    # shape 2 (palm 0.96 long x 1.16 wide, size 0.92): from its true keypoints the tracker
    # takes those proportions, says so, and frame 0 fits its joints better than the built-in
    # proportions do (which the keypoints' wrist-to-MCP spans size)
    path = write_eval_take(tmp_path / "take", TakeSpec("t", "plain", "varied:2:left", "behind", 2, frames=1), ASSETS)
    take = Take.open(path)
    kp = np.array(json.loads((path / "start_pose.json").read_text())["keypoints"])
    errors = {}
    for given in (True, False):
        tracker = Tracker(default_hand("left"), take.intrinsics,
                          TrackerSettings().changed(calibration__from_keypoints=given))
        tracker.start(init_keypoints=kp)
        errors[given] = frame0_error_mm(tracker, take, kp)
        if given:
            found = fit_proportions(default_hand("left"), kp)
            assert tracker.shape.palm_width == pytest.approx(found["palm_width"])
            assert found["palm_width"] > 1.05
            assert tracker.digit_scale == pytest.approx(found["digit_scale"])
            assert "digit lengths from the start pose's keypoints" in tracker.calibration_report()
        else:
            assert tracker.shape == Shape() and set(tracker.digit_scale.values()) == {1.0}
    assert errors[True] < errors[False] - 2.0 and errors[True] < 6.0


@pytest.mark.slow
def test_start_keypoints_whose_proportions_the_depth_does_not_show_give_way(tmp_path):
    # the built-in hand's take, started from its keypoints with every fingertip 12 mm further
    # out along its finger (keypoints clicked past the tips): the fit to them makes the
    # fingers long, the frame fits the built-in proportions better, and those are kept
    path = tmp_path / "grasp"
    synth.synth_take(path, "grasp", frames=1, width=320, height=240, seed=3)
    take, gt = Take.open(path), np.load(path / "gt.npz")
    kp = gt["keypoints"][0].copy()
    for tip in dofs.FINGERTIPS:
        along = kp[tip] - kp[tip - 1]
        kp[tip] += 0.012 * along / np.linalg.norm(along)
    assert max(fit_proportions(default_hand(), kp)["digit_scale"].values()) > 1.05
    tracker = Tracker(default_hand(), take.intrinsics)
    tracker.start(init_keypoints=kp)
    err = frame0_error_mm(tracker, take, gt["keypoints"][0])
    assert tracker.shape == Shape() and set(tracker.digit_scale.values()) == {1.0}
    assert "digit lengths from the start pose's keypoints" not in tracker.calibration_report()
    assert err < 5.0


@pytest.mark.parametrize("take", ["sr305_s0_230536", "sr305_s0_231615"])
def test_keypoints_clicked_by_eye_give_no_proportions(take):
    # the real takes' start poses (each joint clicked to +-5 px, depth read off the surface):
    # no hand fits them within JOINTS_MM, so only the size comes from them
    path = Path(__file__).resolve().parents[1] / "assets" / "realdata" / "sr305" / take
    kp = np.array(json.loads((path / "start_pose_by_eye.json").read_text())["keypoints"])
    assert fit_proportions(default_hand("right"), kp)["mean_mm"] > JOINTS_MM
    tracker = Tracker(default_hand("right"), Take.open(path).intrinsics)
    tracker.start(init_keypoints=kp)
    assert tracker.shape == Shape() and set(tracker.digit_scale.values()) == {1.0}
    assert tracker._proportions_given is None and tracker.scale != 1.0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_a_start_refitted_to_another_size_is_solved_again_at_it(seed, monkeypatch):
    # the real take 230536 from its pose clicked by eye: the spans size the hand 1.16, the
    # first solve curls the fingers and thumb into that hand, and the size refitted on the
    # frame (about 0.9) does not fit better at that pose (seed 1) or keeps the curl (seed 0);
    # solved again from the keypoints at the refitted size, the frame fits at half the badness
    import smd_handcap.track.start as start_module
    path = Path(__file__).resolve().parents[1] / "assets" / "realdata" / "sr305" / "sr305_s0_230536"
    take = Take.open(path)
    kp = np.array(json.loads((path / "start_pose_by_eye.json").read_text())["keypoints"])
    got = {}
    for resolve in (True, False):
        if not resolve:
            monkeypatch.setattr(start_module, "RESOLVED_SIZE", np.inf)
        # (the start frame's last, held solve off: it starts from the keypoints at whichever
        # size was kept, and would hide what the solve again at the refitted size does)
        tracker = Tracker(default_hand("right"), take.intrinsics,
                          TrackerSettings().changed(seed=seed, objective__start_hold=0.0))
        tracker.start(init_keypoints=kp)
        r = tracker.track(take.read(0))
        _, fit = tracker.pose_score(tracker.working_depth(take.read(0)), r.params)
        err = np.linalg.norm(r.keypoints - kp, axis=1) * 1000
        got[resolve] = (fit.badness, err[dofs.KEYPOINT_NAMES.index("thumb_tip")], err[list(dofs.FINGERTIPS)].mean())
    # (without the second solve the thumb was 36 / 31 mm on seeds 0 / 1 before the search's
    # solves pulled a thumb folded towards the camera back, init.background_front; 21 on seed 1 since)
    assert got[True][0] < 0.7 * got[False][0]
    assert got[True][1] < 25 and got[True][2] < 25


@pytest.mark.slow
def test_a_hand_saved_from_a_start_pose_tracks_another_take_of_it(tmp_path):
    # one take of shape 1 (a long, narrow palm) from its true keypoints gives the hand's
    # proportions; another take of the same hand, from the depth alone with that hand and
    # calibration off (`track --model HAND.npz --size-frames 0`), beats the built-in hand
    # calibrated on that take
    from smd_handcap.track.session import TakeSolve, track_take_both_ways
    one = write_eval_take(tmp_path / "one", TakeSpec("t", "plain", "varied:1:right", "tap", 11, frames=1), ASSETS)
    other = write_eval_take(tmp_path / "other", TakeSpec("t", "plain", "varied:1:right", "grasp", 12, frames=4),
                            ASSETS)
    kp = np.array(json.loads((one / "start_pose.json").read_text())["keypoints"])
    solve = TakeSolve(Take.open(one), default_hand("right"), init_keypoints=kp)
    solve.run()
    hand = solve.tracker.calibrated_model()
    assert "from the start pose's keypoints" in solve.tracker.calibration_report()
    gt = np.load(other / "gt.npz")
    given = TrackerSettings().changed(calibration__size_frames=0, calibration__digit_frames=0)
    errors = {}
    for label, model, settings in (("saved", hand, given), ("built-in", default_hand("right"), None)):
        res = track_take_both_ways(Take.open(other), model, settings)
        errors[label] = np.mean([np.linalg.norm(r.keypoints - g, axis=1).mean() for r, g in zip(res, gt["keypoints"])])
    assert errors["saved"] < errors["built-in"] - 0.002
