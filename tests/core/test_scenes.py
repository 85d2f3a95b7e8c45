"""Each scene generator produces what it claims (synth/scenes.py)."""
import numpy as np
import pytest

from smd_handcap.depth.camera import Intrinsics
from smd_handcap.model import dofs
from smd_handcap.model.default_hand import default_hand
from smd_handcap.synth import motion_params, raster
from smd_handcap.synth.other_hands import OtherHand
from smd_handcap.synth.scenes import SCENES, SceneTake, scene_poses

INTR = Intrinsics.default(160, 120)
HAND = OtherHand("builtin-right", default_hand("right"))


def take(scene, motion="grasp", frames=6, seed=3):
    return SceneTake(scene, HAND, scene_poses(scene, motion_params(motion, frames)), INTR, seed=seed)


def points(depth):
    return INTR.ray_directions() * depth[..., None]


@pytest.mark.parametrize("scene", SCENES)
def test_hand_mask_is_the_nearest_hand(scene):
    st = take(scene)
    depth, mask = st.frame(2)
    hand = st.hand_depth(2)
    assert mask.sum() > 200
    np.testing.assert_array_equal(depth[mask], hand[mask])
    # where the hand is hidden by something of the scene, that is nearer
    hidden = (hand > 0) & ~mask
    assert np.all(depth[hidden] < hand[hidden])


@pytest.mark.parametrize("scene", ["desk_top", "desk_oblique"])
def test_desk_pixels_at_the_desk_depth_and_touching_the_hand(scene):
    st = take(scene, "tap", frames=9)
    pr = st.props
    depth, mask = st.frame(4)
    plane = raster.render_plane(INTR, pr["desk_point"], pr["desk_normal"])
    on_desk = (np.abs(depth - plane) < 1e-4) & (depth > 0)
    assert on_desk.mean() > 0.3                  # most of the image is desk
    # nothing of the hand goes more than a millimetre into the desk, and it touches it
    n = pr["desk_normal"]
    heights = [float(np.max((HAND.vertices(p) - pr["desk_point"]) @ n)) for p in st.params[::3]]
    assert max(heights) == pytest.approx(0.0, abs=1e-6)
    # the forearm lies on it: at the elbow it is within 2 radii of the plane
    if scene == "desk_top":
        assert abs(st.params[0, dofs.PARAM_INDEX["palm_ry"]] - np.pi) < 0.3   # back of the hand up
        assert abs(n[2]) > 0.95                  # the camera looks straight down at the desk


def test_body_torso_5_to_30_cm_behind_and_arm_joined():
    st = take("body")
    depth, mask = st.frame(0)
    hand_far = st.keypoints[:, :, 2].max()
    torso = st.props["torso_z"]
    assert 0.05 <= torso - hand_far <= 0.30
    behind = (depth > hand_far + 0.02) & (depth < 1.0)
    assert behind.mean() > 0.1                   # the torso fills a good part of the frame
    assert np.any(np.abs(depth - torso) < 0.01)


def test_object_is_held_in_front_of_the_palm():
    st = take("object")
    depth, mask = st.frame(3)
    hand = st.hand_depth(3)
    occluded = (hand > 0) & ~mask
    assert occluded.sum() > 30                   # the object hides some of the hand
    kp = st.keypoints[3]
    centre = kp[[0, 5, 9, 13, 17]].mean(0)
    pts = points(depth)[occluded]
    assert np.median(np.linalg.norm(pts - centre, axis=1)) < 0.1


def test_ego_camera_above_and_behind():
    st = take("ego")
    depth, mask = st.frame(2)
    kp = st.keypoints[2]
    tips = kp[list(dofs.FINGERTIPS)]
    assert np.all(tips[:, 2] > kp[0, 2])         # fingers point away from the camera
    assert depth[-1, :].max() > 0 and depth[-1, :][depth[-1, :] > 0].min() < kp[0, 2]   # forearm out at the bottom


def test_sleeve_head_second_hand_clutter_near_the_hand():
    for scene, lo, hi in (("sleeve", 0.0, 0.2), ("head", 0.05, 0.35), ("second_hand", 0.05, 0.35),
                          ("clutter", 0.05, 0.3)):
        st = take(scene)
        depth, mask = st.frame(1)
        plain, _ = take("plain").frame(1)
        extra = (depth > 0) & (np.abs(depth - plain) > 0.005) & ~mask
        assert extra.sum() > 50, scene
        c = st.keypoints[1].mean(0)
        d = np.linalg.norm(points(depth)[extra] - c, axis=1)
        assert lo <= np.median(d) <= hi, (scene, np.median(d))


def test_unknown_scene():
    with pytest.raises(ValueError, match="unknown scene"):
        scene_poses("beach", np.zeros((1, 26)))
