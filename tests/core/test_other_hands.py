"""Other hands posed by the 26 parameters: WebXR glTF hands and procedurally varied ones."""
from pathlib import Path

import numpy as np
import pytest

from smd_handcap.depth.camera import Intrinsics
from smd_handcap.model import dofs, kinematics
from smd_handcap.synth import motion_params, raster
from smd_handcap.synth.other_hands import WEBXR_KEYPOINTS, webxr_hand
from smd_handcap.synth.varied import HandShape, varied_hand

ASSETS = Path(__file__).resolve().parents[1] / "assets" / "webxr-generic-hand"


@pytest.fixture(scope="module", params=["right", "left"])
def hand(request):
    return webxr_hand(ASSETS / f"{request.param}.glb")


def test_rest_pose_reproduces_the_bind_pose(hand):
    p = np.zeros(dofs.N_PARAMS)
    p[dofs.TRANSLATION] = [0.01, -0.02, 0.5]
    p[dofs.ROTATION] = [0.3, -0.2, 0.4]
    root = kinematics.root_transform(hand.model, p)            # rig -> camera, rigid
    m = hand.mesh
    np.testing.assert_allclose(hand.vertices(p), m.positions @ root[:3, :3].T + root[:3, 3], atol=1e-9)
    np.testing.assert_allclose(hand.joint_matrices(p), root @ m.bind_world, atol=1e-9)
    own = np.array([m.bind_world[m.joint_index(n), :3, 3] for n in WEBXR_KEYPOINTS])
    np.testing.assert_allclose(hand.keypoints(p), own @ root[:3, :3].T + root[:3, 3], atol=1e-9)


def test_a_finger_parameter_moves_that_finger_only(hand):
    p = np.zeros(dofs.N_PARAMS)
    p[2] = 0.5
    q = p.copy()
    q[dofs.PARAM_INDEX["index_mcp_flex"]] = 1.0
    moved = np.linalg.norm(hand.vertices(q) - hand.vertices(p), axis=1)
    m = hand.mesh
    index = [m.joint_index(n) for n in m.joint_names if n.startswith("index-finger-phalanx")]
    little = [m.joint_index(n) for n in m.joint_names if n.startswith("pinky")]
    on_index = (np.isin(m.joints, index) * m.weights).sum(1) > 0.99
    on_little = (np.isin(m.joints, little) * m.weights).sum(1) > 0.999
    assert on_index.sum() > 50 and on_little.sum() > 50
    assert moved[on_index].mean() > 0.01                        # the index curls by centimetres
    assert moved[on_little].max() < 1e-9
    # flexion curls towards the palm: the index tip goes to the palm side (towards the camera)
    tip = dofs.KEYPOINT_NAMES.index("index_tip")
    assert hand.keypoints(q)[tip, 2] < hand.keypoints(p)[tip, 2] - 0.02


def test_rendered_frame_has_hand_pixels_at_its_joints(hand):
    intr = Intrinsics.default(320, 240)
    p = motion_params("tap", 30)[10]
    depth = raster.render_depth(hand.vertices(p), hand.triangles, intr)
    kp = hand.keypoints(p)
    uv, z = intr.project_with_depth(kp)
    u, v = np.round(uv).astype(int).T
    inside = depth[v, u] > 0
    assert inside.mean() >= 0.9                     # joints lie inside the fingers they bend
    # the surface in front of a joint: a finger's half-thickness, more at the thumb's CMC
    gap = depth[v, u][inside] - z[inside]
    assert np.all(gap < 0.0) and np.median(gap) > -0.015 and gap.min() > -0.06
    assert (depth > 0).sum() > 1500


def test_varied_hand_changes_the_proportions_it_names():
    base = varied_hand(HandShape(name="base"))
    odd = varied_hand(HandShape(palm_length=1.25, finger_length=(1.0, 0.75, 1.0, 1.0, 1.0),
                                thickness=1.25, knuckle_bulge=0.3, name="odd"), "left")
    k = dofs.KEYPOINT_NAMES

    def seg(h, a, b):
        r = h.model.keypoint_rest
        return np.linalg.norm(r[k.index(a)] - r[k.index(b)])

    assert seg(odd, "wrist", "middle_mcp") / seg(base, "wrist", "middle_mcp") == pytest.approx(1.25, rel=0.05)
    assert seg(odd, "index_mcp", "index_tip") / seg(base, "index_mcp", "index_tip") == pytest.approx(0.75, rel=0.02)
    assert seg(odd, "ring_mcp", "ring_tip") == pytest.approx(seg(base, "ring_mcp", "ring_tip"), rel=0.02)
    assert odd.side == "left" and odd.model.keypoint_rest[k.index("thumb_tip"), 0] > 0   # mirrored
    thick = varied_hand(HandShape(thickness=1.25, name="thick"))
    assert volume(thick) / volume(base) > 1.3             # digits 25 % thicker: ~1.56x their volume


def volume(hand):
    """m^3 enclosed by a closed mesh (divergence theorem)."""
    v = hand.model.vertices[hand.model.triangles]
    return abs(np.einsum("ti,ti->t", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6)
