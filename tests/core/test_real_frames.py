"""Real RealSense SR305 frames (tests/assets/realdata/sr305, MIT, no ground truth: a start
pose placed by eye on frame 0): the first frame found without help is the hand, not the body
behind it, and is not mirrored (the thumb on the little finger's side)."""
from pathlib import Path

import numpy as np
import pytest

from smd_handcap.eval.other_world import pose_by_eye
from smd_handcap.io.take import Take
from smd_handcap.model.default_hand import default_hand
from smd_handcap.track.settings import TrackerSettings
from smd_handcap.track.tracker import Tracker

pytestmark = pytest.mark.slow

REAL = Path(__file__).resolve().parents[1] / "assets" / "realdata" / "sr305"
THUMB, TIPS, LITTLE = 4, [8, 12, 16, 20], 20


@pytest.fixture(scope="module", params=["sr305_s0_230536", "sr305_s0_231615"])
def first_frame(request):
    take = Take.open(REAL / request.param)
    eye = pose_by_eye(take.root)
    result = Tracker(default_hand(), take.intrinsics).track(take.read(0))
    return request.param, result, eye


def test_the_first_real_frame_is_the_hand_and_not_mirrored(first_frame):
    name, r, eye = first_frame
    assert not r.lost, r.error
    kp = r.keypoints
    tips = np.linalg.norm(kp[TIPS] - eye[TIPS], axis=1).mean()
    assert tips < 0.025, f"{name}: fingertips {tips * 1000:.0f} mm from the by-eye pose"
    thumb = np.linalg.norm(kp[THUMB] - eye[THUMB])
    assert thumb < np.linalg.norm(kp[THUMB] - eye[LITTLE]), f"{name}: mirrored"
    assert thumb < 0.045, f"{name}: thumb tip {thumb * 1000:.0f} mm from the by-eye pose"


def test_the_search_does_not_fold_a_thumb_towards_the_camera():
    """The search's solves pull a point off the silhouette that lies in front of the data
    back in depth (`init.background_front`): on 230536 the built-in thumb, longer than the
    performer's, otherwise folds towards the camera into the silhouette (its tip 31-38 mm from
    the by-eye pose on seeds 0-4, 25-33 mm nearer the camera than the thumb). With it the
    tip is within 25 mm on every seed tried, and 231615's frame 0 is not mirrored or turned on
    the seeds where it was (1 and 3: thumb 115 and 98 mm)."""
    for name, seeds, bar in (("sr305_s0_230536", (0, 2), 0.025), ("sr305_s0_231615", (1, 3), 0.045)):
        take = Take.open(REAL / name)
        eye = pose_by_eye(take.root)
        for seed in seeds:
            r = Tracker(default_hand(), take.intrinsics, TrackerSettings().changed(seed=seed)).track(take.read(0))
            thumb = np.linalg.norm(r.keypoints[THUMB] - eye[THUMB])
            tips = np.linalg.norm(r.keypoints[TIPS] - eye[TIPS], axis=1).mean()
            assert thumb < bar and tips < 0.025, \
                f"{name} seed {seed}: thumb {thumb * 1000:.0f} mm, tips {tips * 1000:.0f}"


@pytest.mark.parametrize("name", ["sr305_s0_230536", "sr305_s0_231615"])
def test_every_real_frame_is_tracked_on_the_hand(name, tmp_path):
    """Solved as a user would (`python -m smd_handcap track`: both ways, one BLAS thread, so
    the same on every machine's core count): no frame lost, and on every frame the palm lies
    in the box drawn around the hand (hand_boxes_by_eye.json), not on the head, the body or
    the forearm's far end (frames 2 s apart: each is nearly a search of its own)."""
    import subprocess
    import sys

    from smd_handcap.eval.other_world import hand_boxes, off_the_hand
    take = Take.open(REAL / name)
    boxes = hand_boxes(take.root)
    out = tmp_path / "result.npz"
    run = subprocess.run([sys.executable, "-m", "smd_handcap", "track", str(take.root), "--out", str(out),
                          "--quiet"], cwd=REAL.parents[3], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    result = np.load(out)
    assert len(boxes) == len(result["keypoints"]) == len(take)
    assert not np.flatnonzero(result["lost"]).tolist()
    off = [i for i, (k, b) in enumerate(zip(result["keypoints"], boxes)) if off_the_hand(k, b, take.intrinsics)]
    assert not off, f"{name}: frames {off} tracked off the hand"


def test_off_the_hand_tells_a_head_from_the_hand():
    """The palm's centre inside the box is on the hand; the same hand moved 20 cm up (where
    the head is on take 230536, frame 3) is off it; a lost frame is not."""
    from smd_handcap.eval.other_world import hand_boxes, off_the_hand
    take = Take.open(REAL / "sr305_s0_230536")
    eye = pose_by_eye(take.root)
    box = hand_boxes(take.root)[0]
    assert not off_the_hand(eye, box, take.intrinsics)
    assert off_the_hand(eye + [0.0, -0.2, 0.0], box, take.intrinsics)
    assert not off_the_hand(np.full((21, 3), np.nan), box, take.intrinsics)


def _as_searched(tracker, depth):
    """A frame as `Tracker.track` hands it to the search: at the tracker's stride, supporting
    planes removed."""
    k = tracker.stride
    return tracker._without_planes(np.ascontiguousarray(depth[::k, ::k]))


def test_an_arm_with_its_elbow_nearest_has_its_hand_end_searched_too():
    """Take 230536, frame 5: the whole arm is the nearest surface, its elbow towards the
    camera, and it neither reaches the image border nor joins more surface, so which end is
    the wrist is a guess (the lower end in the image: here the hand's). The other end is a
    place too: the first place is on the elbow, a later one on the hand, and a search from
    the depth alone ends on the hand (it ended on the elbow before)."""
    from smd_handcap.eval.other_world import hand_boxes, off_the_hand
    from smd_handcap.track import init
    take = Take.open(REAL / "sr305_s0_230536")
    box = hand_boxes(take.root)[5]
    tracker = Tracker(default_hand(), take.intrinsics)
    depth = _as_searched(tracker, take.read(5))

    def in_box(point):
        u, v = take.intrinsics.project(point[None])[0]
        return box[0] <= u <= box[2] and box[1] <= v <= box[3]

    places = list(init.estimates(depth, tracker.intr, tracker.hand_length, tracker.settings.init.regions))
    assert places[0].arm_guessed and not in_box(places[0].centre)
    assert any(in_box(est.centre) for est in places[1:]), [est.centre for est in places]
    r = tracker.track(take.read(5))
    assert not r.lost and not off_the_hand(r.keypoints, box, take.intrinsics)


def test_a_head_far_behind_the_hand_is_no_place_for_it():
    """Take 230536, frame 3: the open hand is the nearest surface, the head a surface of its
    own 25 cm behind it. The part classifier calls the head more hand (0.62) than the real
    hand (0.50), and a closed hand fits the head as well as the open one fits the hand: the
    head was a place and the search ended there on half the seeds. A surface not reached from
    the first that lies more than `init.REST_DEPTH` behind it is not offered: every place is
    on the hand, and a search from the depth alone ends there."""
    from smd_handcap.eval.other_world import hand_boxes, off_the_hand
    from smd_handcap.track import init
    from smd_handcap.track.settings import TrackerSettings
    take = Take.open(REAL / "sr305_s0_230536")
    box = hand_boxes(take.root)[3]
    tracker = Tracker(default_hand(), take.intrinsics)
    depth = _as_searched(tracker, take.read(3))
    places = list(init.estimates(depth, tracker.intr, tracker.hand_length, tracker.settings.init.regions))
    uv = take.intrinsics.project(np.array([est.centre for est in places]))
    assert np.all((uv >= box[:2]) & (uv <= box[2:])), uv
    for seed in range(3):
        r = Tracker(default_hand(), take.intrinsics, TrackerSettings(seed=seed)).track(take.read(3))
        assert not r.lost and not off_the_hand(r.keypoints, box, take.intrinsics), seed


def test_the_take_s_fit_level_sets_its_gates():
    """Gates are the absolute thresholds until enough frames fit, then follow the take's own level
    (the median rms of its fitting frames, capped): a real hand that fits a few mm worse than
    the model on every frame is not called lost for it."""
    take = Take.open(REAL / "sr305_s0_231615")
    tracker = Tracker(default_hand(), take.intrinsics)
    lost = tracker.settings.lost
    assert tracker.fit_level is None
    assert tracker.residual_gate(lost.residual_mm / 1000, lost.residual_ratio) == lost.residual_mm / 1000
    tracker._fits += [0.006, 0.0065, 0.007]
    assert lost.floor_min_frames > 3 and tracker.fit_level is None   # a few frames are not the take
    tracker._fits += [0.006, 0.007]
    assert tracker.fit_level == pytest.approx(0.0065)
    assert tracker.residual_gate(0.008, 2.0) == pytest.approx(0.013)
    tracker._fits += [0.02] * 10
    assert tracker.fit_level == lost.floor_max                    # capped


def test_a_start_pose_s_size_is_fitted_on_its_frame():
    """The by-eye start pose of take 230536 spans 16 % more than the model's hand from wrist
    to knuckles (the wrist clicked down the forearm): the size it gives is fitted with the
    pose on the first frame, which then fits instead of being lost."""
    take = Take.open(REAL / "sr305_s0_230536")
    eye = pose_by_eye(take.root)
    from smd_handcap.fit.calibration import keypoint_scale
    given = keypoint_scale(default_hand(), eye)
    tracker = Tracker(default_hand(), take.intrinsics)
    tracker.start(init_keypoints=eye)
    r = tracker.track(take.read(0))
    assert given > 1.1 and tracker.scale < given - 0.1
    assert not r.lost, r.error
    assert np.linalg.norm(r.keypoints[TIPS] - eye[TIPS], axis=1).mean() < 0.025
