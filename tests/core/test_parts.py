"""The hand-part classifier (depth/parts.py), its labels (synth/part_labels.py) and its
trainer (synth/train_parts.py). Frames are rendered fresh with the left WebXR hand, which the
shipped model never saw (synth/train_parts.py trains on the right one)."""
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from smd_handcap.depth.camera import Intrinsics
from smd_handcap.depth.parts import (
    PART_INDEX,
    PARTS,
    PartClassifier,
    features,
    palm_towards_camera,
    part_centres,
    random_offsets,
    thumb_side,
)
from smd_handcap.model import dofs
from smd_handcap.synth import train_parts
from smd_handcap.synth.eval_motions import any_motion_params
from smd_handcap.synth.part_labels import hand_triangle_parts, labelled_frame
from smd_handcap.synth.real_sensor import RealSensorModel
from smd_handcap.synth.scene_takes import make_hand
from smd_handcap.synth.scenes import SceneTake
from smd_handcap.track.init import nearest_blob

ASSETS = Path(__file__).resolve().parents[1] / "assets" / "webxr-generic-hand"
INTR = Intrinsics.default(320, 240)
_P = dofs.PARAM_INDEX
_K = dofs.KEYPOINT_NAMES
PALM = [0] + [_K.index(f"{f}_mcp") for f in dofs.FINGERS]
THUMB = [_K.index(f"thumb_{j}") for j in ("mcp", "ip", "tip")]
FINGERS = [_K.index(f"{f}_{j}") for f in dofs.FINGERS for j in ("pip", "dip", "tip")]


@pytest.fixture(scope="module")
def clf():
    return PartClassifier.load()


def pose(z=0.5, back=False, roll=0.0, motion="spread", frame=0):
    """(1,26) an eval motion's frame, fingers up, the palm (or the back) to the camera."""
    p = any_motion_params(motion, frame + 1)[frame:frame + 1].copy()
    p[0, dofs.TRANSLATION] = (0.0, 0.06, z)            # the wrist below the centre: the hand in view at 0.4 m
    p[0, dofs.ROTATION] = (roll, np.deg2rad(-10), np.pi if back else 0.0)
    return dofs.constrain(p)


def render(hand, params, intr=INTR, scene="plain", sensor_seed=None):
    take = SceneTake(scene, make_hand(hand, ASSETS), params, intr, seed=7)
    clean, labels = labelled_frame(take, 0)
    depth = clean if sensor_seed is None else RealSensorModel().apply(clean, np.random.default_rng(sensor_seed),
                                                                       intr.fx)
    return take, depth, labels


def test_labels_give_every_surface_its_part_and_keep_the_frame():
    take, depth, labels = render("webxr:left", pose(), scene="body")
    frame_depth, hand_mask = take.frame(0)
    np.testing.assert_array_equal(depth, frame_depth)
    assert set(np.unique(labels[hand_mask])) == {PART_INDEX["palm"], PART_INDEX["thumb"], PART_INDEX["fingers"]}
    assert np.all(labels[~hand_mask & (depth > 0)] <= PART_INDEX["forearm"])
    assert (labels == PART_INDEX["forearm"]).sum() > 300 and (labels == PART_INDEX["other"]).sum() > 1000
    assert np.all((labels >= 0) == (depth > 0))
    # the thumb's triangles are the thumb's bones' (its metacarpal included)
    model = take.hand.model
    parts = hand_triangle_parts(model)
    thumb = np.isin(model.triangle_part(), [dofs.BONE_INDEX[f"thumb{k}"] for k in (1, 2, 3)])
    np.testing.assert_array_equal(parts == PART_INDEX["thumb"], thumb)


def test_shipped_model_labels_an_unseen_hand(clf):
    params = pose(0.45, motion="pinch", frame=10)
    take, depth, labels = render("webxr:left", params, sensor_seed=3)
    mask = nearest_blob(depth)
    pred, probs = clf.predict(depth, INTR, mask)
    hand = mask & (labels >= PART_INDEX["palm"])
    assert hand.sum() > 1000
    assert np.mean(pred[hand] == labels[hand]) > 0.5                # three hand parts: chance is a third
    arm = mask & (labels == PART_INDEX["forearm"])
    assert np.mean(pred[arm] == labels[arm]) > 0.7
    assert np.all((pred >= 0) == (mask & (depth > 0)))
    np.testing.assert_allclose(probs[pred >= 0].sum(-1), 1.0, atol=1e-4)
    c = part_centres(depth, INTR, probs, mask)
    kp = take.keypoints[0]
    ys, xs = np.nonzero(mask & (labels == PART_INDEX["palm"]))
    z = depth[ys, xs]
    surface = np.stack([(xs - INTR.cx) / INTR.fx * z, (ys - INTR.cy) / INTR.fy * z, z], 1).mean(0)
    assert np.linalg.norm(c["palm"] - surface) < 0.02              # the visible palm's centre
    assert np.linalg.norm(c["palm"] - kp[PALM].mean(0)) < 0.05     # the bones' (2-3 cm inside, nearer the MCPs)
    assert np.linalg.norm(c["fingers"] - kp[FINGERS].mean(0)) < 0.04
    assert c["hand_axis"] @ (kp[FINGERS].mean(0) - kp[PALM].mean(0)) > 0


@pytest.mark.parametrize("hand", ["webxr:left", "webxr:right"])
@pytest.mark.parametrize("back", [False, True])
def test_thumb_side_tells_palm_from_back(clf, hand, back):
    """Over five wrist rolls (fingers from 57° one way to 57° the other), the thumb's side, and
    with it which way the palm faces, is right at least four times (the bench: 3 in 4 frames)."""
    right = 0
    for roll in (-1.0, -0.5, 0.0, 0.5, 1.0):
        take, depth, labels = render(hand, pose(0.45, back=back, roll=roll), sensor_seed=1)
        kp = take.keypoints[0]
        truth = thumb_side(kp[PALM].mean(0), kp[FINGERS].mean(0), kp[THUMB].mean(0))
        assert abs(truth) > 0.3                      # a pose whose thumb is clearly to one side
        assert palm_towards_camera(take.hand.side, truth) is (not back)
        mask = nearest_blob(depth)
        _, probs = clf.predict(depth, INTR, mask)
        got = part_centres(depth, INTR, probs, mask)["thumb_side"]
        right += palm_towards_camera(take.hand.side, got) is (not back)
    assert right >= 4


def test_labels_do_not_depend_on_the_distance(clf):
    """The hand at 0.4 m and at 0.7 m (0.57x the size in the image): a pixel of the far render
    and the near render's pixel at the same point of the hand mostly get the same label."""
    near_take, near, _ = render("webxr:left", pose(0.4, motion="count", frame=40))
    far_take, far, _ = render("webxr:left", pose(0.7, motion="count", frame=40))
    ln, _ = clf.predict(near, INTR, nearest_blob(near))
    lf, _ = clf.predict(far, INTR, nearest_blob(far))
    ys, xs = np.nonzero((lf >= PART_INDEX["palm"]))
    grow = far[ys, xs] / (far[ys, xs] - 0.3)        # the same surface point 0.3 m nearer is this much further out
    u = np.rint((xs - INTR.cx) * grow + INTR.cx).astype(int)
    v = np.rint((ys - INTR.cy) * grow + INTR.cy).astype(int)
    seen = (u >= 0) & (u < INTR.width) & (v >= 0) & (v < INTR.height)
    assert seen.sum() > 500 and seen.mean() > 0.9
    assert np.mean(ln[v[seen], u[seen]] == lf[ys[seen], xs[seen]]) > 0.7
    # and pixel-sized offsets would not do: the far hand is a smaller blob, labelled alike
    share = [np.bincount(lab[lab >= PART_INDEX["palm"]], minlength=len(PARTS))[2:] for lab in (ln, lf)]
    np.testing.assert_allclose(share[0] / share[0].sum(), share[1] / share[1].sum(), atol=0.08)


def test_walk_and_feature_matrix_agree(clf):
    _, depth, _ = render("webxr:left", pose(0.35, back=True), sensor_seed=5)
    ys, xs = np.nonzero(nearest_blob(depth))
    f = clf.forest
    np.testing.assert_array_equal(f.leaves(depth, INTR, ys, xs),
                                  f.leaves_from_features(features(depth, INTR, ys, xs, f.offsets)))


def test_features_read_background_off_the_image_and_in_holes():
    depth = np.full((20, 40), 0.5, np.float32)
    depth[10, 20] = 0.0                              # a dropped pixel: reads its neighbours
    depth[8:13, 28:33] = 0.0                         # a real gap: reads the background
    depth[10, 5] = 0.45
    intr = Intrinsics.default(40, 20)
    px = 0.5 / intr.fx                               # m per pixel at 0.5 m
    off = np.array([[1.0, 0, 0, 0], [0, 0, 0, 0], [5 * px, 0, 0, 0], [15 * px, 0, 0, 0], [-10 * px, 0, 0, 0],
                    [-10 * px, 0, 5 * px, 0]], np.float32)
    f = features(depth, intr, np.array([10]), np.array([15]), off)[0]
    np.testing.assert_allclose(f, [0.3, 0.0, 0.0, 0.3, -0.05, -0.05], atol=1e-6)


@pytest.mark.parametrize("case", ["zeros", "nan", "empty_mask", "few"])
def test_invalid_input_gives_empty_output(clf, case):
    depth = np.zeros((240, 320), np.float32)
    mask = None
    if case == "nan":
        depth[:] = np.nan
    if case == "empty_mask":
        depth[:] = 0.5
        mask = np.zeros(depth.shape, bool)
    if case == "few":
        depth[100:102, 100:103] = 0.5
    labels, probs = clf.predict(depth, INTR, mask)
    assert labels.shape == (240, 320) and probs.shape == (240, 320, len(PARTS))
    if case != "few":
        assert np.all(labels == -1) and not probs.any()
    c = part_centres(depth, INTR, probs, mask)
    assert all(c[p] is None for p in ("palm", "thumb", "fingers", "forearm"))
    assert c["hand_axis"] is None and c["thumb_side"] == 0.0


def test_stride_classifies_every_other_pixel(clf):
    _, depth, _ = render("webxr:left", pose())
    mask = nearest_blob(depth)
    full, _ = clf.predict(depth, INTR, mask, smooth_m=0)
    half, _ = clf.predict(depth, INTR, mask, stride=2, smooth_m=0)
    np.testing.assert_array_equal(half[::2, ::2], full[::2, ::2])
    assert np.all(half[1::2] == -1) and np.all(half[:, 1::2] == -1)
    smooth, _ = clf.predict(depth, INTR, mask, stride=2)            # smoothed over the grid's pixels
    hit = half[::2, ::2] >= 0
    assert 0.8 < np.mean(smooth[::2, ::2][hit] == half[::2, ::2][hit]) < 1.0


def test_forest_nodes_are_read_as_opencv_walks_them(tmp_path):
    rng = np.random.default_rng(0)
    X = rng.normal(size=(600, 6)).astype(np.float32)
    y = ((X[:, 0] > 0.3) + 2 * (X[:, 2] * X[:, 1] > 0)).astype(np.int32)
    rt = cv2.ml.RTrees_create()
    rt.setMaxDepth(7)
    rt.setMinSampleCount(4)
    rt.setTermCriteria((cv2.TERM_CRITERIA_MAX_ITER, 1, 0))
    rt.train(X, cv2.ml.ROW_SAMPLE, y)
    forest = train_parts.forest_from_rtrees(rt, random_offsets(6, rng), X, y)
    rt.save(str(tmp_path / "t.yml"))
    value = np.array([float(v) for v in re.findall(r"value:\s*(\S+)", (tmp_path / "t.yml").read_text())])
    assert len(value) == len(forest.feature) and forest.max_level > 3
    np.testing.assert_array_equal(value[forest.leaves_from_features(X)[0]], rt.predict(X)[1].ravel())


def test_tiny_training_runs_and_its_model_predicts(tmp_path):
    out = tmp_path / "tiny.npz"
    assert train_parts.main(["--tiny", "--out", str(out)]) == 0
    tiny = PartClassifier.load(out)
    assert len(tiny.forest.roots) == 1 and tiny.meta["frames"] == 6
    _, depth, _ = render("webxr:left", pose())
    labels, probs = tiny.predict(depth, INTR, nearest_blob(depth))
    assert (labels >= 0).sum() > 1000 and labels.max() < len(PARTS)
    assert len(np.unique(labels[labels >= 0])) >= 3


def test_clutter_added_to_a_scene_stands_beside_the_hand_as_other():
    take, depth, labels = render("webxr:left", pose())
    more = SceneTake("plain", make_hand("webxr:left", ASSETS), pose(), INTR, seed=7)
    more.add_clutter(np.random.default_rng(3), 4)
    depth2, labels2 = labelled_frame(more, 0)
    hand = labels >= PART_INDEX["palm"]
    np.testing.assert_array_equal(labels2[hand & (labels2 >= PART_INDEX["palm"])],
                                  labels[hand & (labels2 >= PART_INDEX["palm"])])
    things = (labels2 == PART_INDEX["other"]) & (depth2 < depth - 0.1)      # before the wall ...
    assert (things & (np.abs(depth2 - np.median(depth[hand])) < 0.05)).sum() > 100   # ... at the hand's depth


def test_hard_examples_are_the_pixels_the_forest_labels_wrongly(clf):
    take, depth, labels = render("webxr:left", pose(), scene="clutter", sensor_seed=1)
    centre = take.keypoints[0].mean(0)
    ys, xs = train_parts.mistaken_pixels(depth, labels, INTR, centre, 50, np.random.default_rng(0), clf.forest)
    assert len(ys) > 50
    pred = np.argmax(clf.forest.probs(clf.forest.leaves(depth, INTR, ys, xs)), axis=1)
    assert np.all(pred != labels[ys, xs])
    assert np.bincount(labels[ys, xs], minlength=len(PARTS)).max() <= 50


def test_the_shipped_classifier_tells_the_real_hand_from_the_rest_of_the_frame(clf):
    """On both real SR305 takes (never trained on), by the boxes drawn around the hand by eye:
    a hand pixel scores above a pixel of the head, the body or the forearm's end at least 4
    times in 5 (bench/parts_bench.py `real_separation`; a retrained forest measured 0.85 and
    0.85 against the shipped 0.87 and 0.91). The AUC itself on known scores first."""
    from bench.parts_bench import _auc, real_separation
    assert _auc(np.array([1.0, 2.0, 3.0]), np.array([0.0])) == 1.0
    assert _auc(np.array([0.0, 1.0]), np.array([0.0, 1.0])) == 0.5
    got = real_separation(clf, log=lambda *_: None)
    assert len(got) == 2
    for take, (inside, outside, auc) in got.items():
        assert auc > 0.8 and inside > outside + 0.2, take
