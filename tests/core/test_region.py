"""The hand region (depth/region.py, track/init.hand_region): geodesic distance over the
surface, cut at depth jumps, and a hand joined by its arm to a body behind it kept apart
from the body."""
from pathlib import Path

import numpy as np
import pytest

from smd_handcap import synth
from smd_handcap.depth.camera import Intrinsics
from smd_handcap.depth.region import continued, surface_distance
from smd_handcap.eval.splits import TakeSpec
from smd_handcap.io.take import Take
from smd_handcap.model import dofs, kinematics
from smd_handcap.model.default_hand import default_hand
from smd_handcap.synth import raster
from smd_handcap.synth.scene_takes import write_eval_take
from smd_handcap.track import init
from smd_handcap.track.tracker import Tracker, TrackerSettings

INTR = Intrinsics.default(160, 120)
ASSETS = Path(__file__).resolve().parents[1] / "assets" / "webxr-generic-hand"


def test_distance_runs_over_the_surface_and_stops_at_depth_jumps():
    depth = np.full((120, 160), 0.5, np.float32)
    depth[:, 80:] = 0.6                                  # a 10 cm step: two surfaces
    seeds = np.zeros(depth.shape, bool)
    seeds[60, 10] = True
    dist = surface_distance(depth, depth > 0, seeds, INTR, reach=1.0)
    assert dist[60, 10] == 0.0
    assert np.isfinite(dist[:, :80]).all() and np.isinf(dist[:, 80:]).all()
    # on a plane facing the camera, the surface distance is the metric distance
    metric = (70 - 10) * 0.5 / INTR.fx
    assert dist[60, 70] == pytest.approx(metric, rel=1e-6)
    near = surface_distance(depth, depth > 0, seeds, INTR, reach=0.5 * metric)
    assert np.isinf(near[60, 70]) and np.isfinite(near[60, 12])


def _hand_before_body():
    """A hand with its forearm reaching back to a wall 25 cm behind the palm: one
    depth-continuous blob (the wall as large as a torso)."""
    model = default_hand()
    p = synth.motion_params("grasp", 1)[0]
    arm = synth.render_frame(model, p, INTR, forearm=True, wall_z=None)
    hand = synth.render_frame(model, p, INTR, forearm=False, wall_z=None) > 0
    wrist = kinematics.keypoints(model, p)[0]
    wall = raster.render_plane(INTR, np.array([0.0, 0.0, wrist[2] + 0.25]), np.array([0.0, 0.0, -1.0]))
    return model, p, raster.composite(arm, wall), hand, arm > 0


def test_a_hand_joined_to_a_body_behind_it_is_found_apart_from_it():
    model, p, depth, hand, arm = _hand_before_body()
    blob = init.nearest_blob(depth)
    assert blob.sum() > 3 * arm.sum()                   # the nearest blob is hand, arm and wall
    hand_length = float(np.linalg.norm(model.keypoint_rest[dofs.KEYPOINT_NAMES.index("middle_tip")]
                                       - model.wrist))
    region, cut = init.hand_region(depth, INTR, hand_length)
    assert (region & hand).sum() > 0.95 * hand.sum()
    assert (region & ~arm).sum() < 0.02 * region.sum()              # the wall left out
    assert not (cut & hand).any()                                   # never on the hand
    est = init.estimate_from_blob(depth, INTR, hand_length)
    palm = kinematics.keypoints(model, p)[[0, 5, 9, 13, 17]].mean(0)
    assert np.linalg.norm(est.centre - palm) < 0.05                 # on the hand, not the wall


def test_a_surface_continued_beyond_the_region_is_found_where_it_goes_on():
    depth = np.full((20, 30), 0.5, np.float32)
    depth[:, 20:] = 0.8                                   # a step: not a continuation
    region = np.zeros(depth.shape, bool)
    region[:, :10] = True
    mask = depth > 0
    cont = continued(depth, region, mask)
    assert cont[:, 9].all() and not cont[:, :9].any()
    region[:, :20] = True                                 # ends at the step: goes on nowhere
    assert not continued(depth, region, mask).any()


def _body_take(tmp_path, seed, frames, hand="varied:1:right"):
    """(take, gt, tracker, frame 0's depth with its planes out, its hand pixels) of a tuning-split
    body take (`hand`, tapping) rendered with `seed`."""
    spec = TakeSpec("tuning", "body", hand, "tap", seed, frames=frames)
    path = write_eval_take(tmp_path / "take", spec, ASSETS)
    take, gt = Take.open(path), np.load(path / "gt.npz")
    tracker = Tracker(default_hand("right"), take.intrinsics)
    depth = tracker._without_planes(take.read(0))
    return take, gt, tracker, depth, gt["hand_mask"][0] & (depth > 0)


@pytest.mark.slow
def test_an_arm_nearest_the_camera_is_followed_to_its_hand(tmp_path):
    """The tuning split's body take (issue 17): forearm and upper arm nearest the camera,
    the hand at the forearm's far end before the torso. The region of the nearest points
    is the two arms; the hand is one of the places `hand_regions` looks at next (past the
    region's join), and the tracker's first frame finds it there."""
    take, gt, tracker, depth, hand = _body_take(tmp_path, seed=1, frames=5)
    length = tracker.hand_length
    first, _ = init.hand_region(depth, take.intrinsics, length)
    assert (first & hand).sum() < 0.8 * hand.sum()          # the nearest points: arms, a palm's end
    regions = [r for r, _ in init.hand_regions(depth, take.intrinsics, length, 4)]
    on_hand = np.array([(r & hand).sum() / hand.sum() for r in regions])
    assert on_hand.max() > 0.9
    # the part classifier tells the hand from the patches of body, which fit a flat hand too
    parts = init.part_probs(depth, take.intrinsics)
    said = np.array([init.hand_share(parts, r) for r in regions])
    assert said[np.argmax(on_hand)] > 0.6 and np.all(said[on_hand < 0.05] < 0.3)
    r = tracker.track(take.read(0))
    assert not r.lost
    off = Tracker(default_hand("right"), take.intrinsics, TrackerSettings().changed(init__regions=1))
    r1 = off.track(take.read(0))
    assert r1.lost or np.linalg.norm(r1.keypoints - gt["keypoints"][0], axis=1).mean() > 0.05   # one place only
    assert np.linalg.norm(r.keypoints - gt["keypoints"][0], axis=1).mean() < 0.025


@pytest.mark.slow
def test_a_foreshortened_arm_whose_first_region_covers_the_palm_has_its_fingers_end_searched(tmp_path):
    """A body take of the tuning split (the WebXR hand, seed 77): the elbow nearest the camera,
    the forearm towards the hand foreshortened, so the region grown from the elbow reaches over
    most of the palm but not the fingers. The far end past its join (the hand) was dropped as
    not new (under a quarter of it outside the first region) and the search ended on the forearm,
    89 mm off; its far end's tips are new, so it is a place, and the first frame ends on the hand."""
    take, gt, tracker, depth, hand = _body_take(tmp_path, seed=77, frames=1, hand="webxr:right")
    length = tracker.hand_length
    regions = [r for r, _ in init.hand_regions(depth, take.intrinsics, length, 4)]
    first = regions[0]
    assert (first & hand).sum() > 0.5 * hand.sum()                     # over most of the palm
    on_hand = np.array([(r & hand).sum() / hand.sum() for r in regions[1:]])
    share_new = [(r & ~first).sum() / r.sum() for r in regions[1:]]
    k = int(np.argmax(on_hand))
    assert on_hand[k] > 0.75 and share_new[k] < 0.25                   # the hand, mostly not new
    r = tracker.track(take.read(0))
    assert not r.lost and np.linalg.norm(r.keypoints - gt["keypoints"][0], axis=1).mean() < 0.025


@pytest.mark.slow
def test_a_limb_beside_the_hand_is_told_from_it_by_the_part_classifier(tmp_path):
    """A body take of the tuning split (seed 61): the upper arm rises beside the hand from
    the elbow, one region with hand and forearm, and thicker than the palm. The blob's
    geometry puts the palm on the upper arm; the classifier's palm
    (`init.estimate_from_parts`) is on the hand, and the tracker's first frame with it."""
    take, gt, tracker, depth, hand = _body_take(tmp_path, seed=61, frames=1)
    first = next(iter(init.estimates(depth, take.intrinsics, tracker.hand_length, 4)))
    assert (first.mask & hand).sum() < 0.1 * hand.sum()                 # the upper arm
    parts = init.estimate_from_parts(depth, take.intrinsics, tracker.hand_length,
                                     init.part_probs(depth, take.intrinsics), first.region)
    assert (parts.mask & hand).sum() > 0.85 * hand.sum() and (parts.mask & ~hand).sum() < 0.3 * parts.mask.sum()
    palm = gt["keypoints"][0][[0, 5, 9, 13, 17]].mean(0)
    assert np.linalg.norm(parts.centre - palm) < 0.4 * np.linalg.norm(first.centre - palm)
    r = tracker.track(take.read(0))
    assert not r.lost and np.linalg.norm(r.keypoints - gt["keypoints"][0], axis=1).mean() < 0.025
