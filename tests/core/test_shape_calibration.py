"""Shape calibration: palm length, palm width and thickness (model/shape.py, fit/shape.py),
the reshaped model and pool, the refinement on a rendered frame, the tracker's gated votes."""
import numpy as np
import pytest

from smd_handcap import synth
from smd_handcap.depth.camera import Intrinsics
from smd_handcap.fit.sampling import make_pool, posed_pool
from smd_handcap.fit.shape import palm_facing, refine_shape
from smd_handcap.model import dofs, kinematics
from smd_handcap.model.default_hand import default_hand
from smd_handcap.model.hand_model import HandModel
from smd_handcap.model.shape import Shape, palm_frame, shaped_points
from smd_handcap.track.tracker import Tracker, TrackerSettings

K = dofs.KEYPOINT_NAMES
ALL_ONE = {d: 1.0 for d in dofs.DIGITS}


@pytest.fixture(scope="module")
def model():
    return default_hand()


def _kp(m, name):
    return m.keypoint_rest[K.index(name)]


def test_identity_shape_changes_nothing(model):
    same = model.scaled(1.0, None, Shape())
    for name in ("bone_rest", "bone_length", "vertices", "keypoint_rest"):
        np.testing.assert_array_equal(getattr(same, name), getattr(model, name))
    np.testing.assert_array_equal(shaped_points(model, Shape(), model.vertices, model.dense_weights()),
                                  model.vertices)


@pytest.mark.parametrize("width", [0.85, 1.2])
def test_palm_width_spreads_the_mcp_row(model, width):
    """The MCP row's spread across the palm (along v) scales by the width, nothing moves
    along the hand axis, the wrist stays, and every digit rides rigidly on its base."""
    wide = model.scaled(1.0, None, Shape(palm_width=width))
    u, v, _ = palm_frame(model.keypoint_rest, model.side, model.wrist)
    before = _kp(model, "index_mcp") - _kp(model, "little_mcp")
    after = _kp(wide, "index_mcp") - _kp(wide, "little_mcp")
    assert after @ v == pytest.approx(width * (before @ v), rel=1e-9)
    assert after @ u == pytest.approx(before @ u, abs=1e-12)
    np.testing.assert_allclose(_kp(wide, "wrist"), _kp(model, "wrist"), atol=1e-12)
    for d in dofs.DIGITS:
        kps = [i for i, n in enumerate(K) if n.startswith(d)]
        moved = wide.keypoint_rest[kps] - model.keypoint_rest[kps]
        np.testing.assert_allclose(moved, np.broadcast_to(moved[0], moved.shape), atol=1e-12)
    np.testing.assert_allclose(wide.bone_length[1:], model.bone_length[1:])
    # the palm skin went with it: the vertices on the palm alone are as wide as the MCP row
    palm_only = model.dense_weights()[:, 0] > 1 - 1e-9
    spread = lambda m: np.ptp(m.vertices[palm_only] @ v)      # noqa: E731
    assert spread(wide) == pytest.approx(width * spread(model), rel=1e-9)


def test_palm_length_moves_the_mcp_row_along_the_hand_axis(model):
    longer = model.scaled(1.0, None, Shape(palm_length=1.15))
    span = lambda m: np.linalg.norm(_kp(m, "middle_mcp") - m.wrist)     # noqa: E731
    assert span(longer) == pytest.approx(1.15 * span(model), rel=1e-9)
    # the palm bone's tail (its own axis, not quite the hand axis) is mapped the same way
    u, v, _ = palm_frame(model.keypoint_rest, model.side, model.wrist)
    tail = model.bone_rest[0, :3, 1] * model.bone_length[0]
    assert longer.bone_length[0] == pytest.approx(np.hypot(1.15 * (tail @ u), tail @ v), rel=1e-9)
    assert longer.bone_length[0] > 1.1 * model.bone_length[0]
    assert longer.shape == Shape(palm_length=1.15)


def test_thickness_changes_only_the_extent_across_the_bones(model):
    """Bones and keypoints stay; a vertex on one digit bone alone keeps its place along the
    bone and its distance from the bone's axis scales by the thickness."""
    thick = model.scaled(1.0, None, Shape(thickness=1.2))
    np.testing.assert_array_equal(thick.bone_rest, model.bone_rest)
    np.testing.assert_array_equal(thick.keypoint_rest, model.keypoint_rest)
    b = dofs.BONE_INDEX["middle2"]
    alone = model.dense_weights()[:, b] > 1 - 1e-9
    assert alone.sum() > 10
    head, axis = model.bone_rest[b, :3, 3], model.bone_rest[b, :3, 1] / np.linalg.norm(model.bone_rest[b, :3, 1])

    def split(v):
        along = (v - head) @ axis
        return along, np.linalg.norm(v - head - along[:, None] * axis, axis=1)
    a0, r0 = split(model.vertices[alone])
    a1, r1 = split(thick.vertices[alone])
    np.testing.assert_allclose(a1, a0, atol=1e-12)
    np.testing.assert_allclose(r1, 1.2 * r0, rtol=1e-9)
    # the palm only along its normal
    _, _, n = palm_frame(model.keypoint_rest, model.side, model.wrist)
    palm = model.dense_weights()[:, 0] > 1 - 1e-9
    d = thick.vertices[palm] - model.vertices[palm]
    np.testing.assert_allclose(d - np.outer(d @ n, n), 0.0, atol=1e-12)
    assert np.abs(d @ n).max() > 1e-3


def test_shape_round_trips_through_save_and_load(model, tmp_path):
    shaped = model.scaled(1.1, {"index": 1.05}, Shape(1.08, 0.93, 1.1))
    shaped.save(tmp_path / "hand.npz")
    back = HandModel.load(tmp_path / "hand.npz")
    assert back.shape == shaped.shape == Shape(1.08, 0.93, 1.1)
    for name in ("bone_rest", "bone_length", "vertices", "keypoint_rest"):
        np.testing.assert_array_equal(getattr(back, name), getattr(shaped, name))
    model.save(tmp_path / "plain.npz")
    assert HandModel.load(tmp_path / "plain.npz").shape == Shape()


def test_reshaped_pool_lies_on_the_reshaped_model(model):
    """`SurfacePool.stretched` with a shape moves the pool as `HandModel.scaled` moves the
    mesh, digit lengths on top, and posed it lies where the reshaped model's skinning puts it."""
    shape, digits = Shape(1.1, 0.9, 1.15), {"index": 1.1, "little": 0.92}
    pool = make_pool(model, per_part=40)
    reshaped = model.scaled(1.0, digits, shape)
    moved = pool.stretched(model, digits, shape)
    p = synth.motion_params("grasp", 30)[20]
    pts = posed_pool(reshaped, p, moved)[0]
    np.testing.assert_allclose(pts, kinematics.skin_points(reshaped, p, moved.rest, moved.weights), atol=1e-12)
    # moved by the same rule as the mesh: the vertices through it are the reshaped mesh's
    np.testing.assert_allclose(shaped_points(model, shape, model.vertices, model.dense_weights()),
                               model.scaled(1.0, None, shape).vertices, atol=1e-15)
    assert np.abs(moved.rest - pool.rest).max() > 1e-3


@pytest.fixture(scope="module")
def frame():
    intr = Intrinsics.default(320, 240)
    return intr, synth.motion_params("tap", 20)[0]      # open hand, palm facing the camera


@pytest.mark.parametrize("true", [Shape(1.12, 0.9, 1.15), Shape(0.9, 1.12, 0.88)])
def test_refine_shape_recovers_a_known_shape(model, frame, true):
    """On a noise-free frame of the built-in hand reshaped, at its true pose, the factors
    come back within a few per cent from 1 (each of them moves past half way), the pose
    stays near the truth and the problem is left as it was."""
    intr, p = frame
    depth = synth.render_frame(model.scaled(1.0, None, true), p, intr)
    tracker = Tracker(model, intr)
    problem = tracker._problem(tracker._segment(depth, p)[0])
    found, pose = refine_shape(problem, p, Shape(), ALL_ONE, model, tracker.base_pool)
    np.testing.assert_allclose(found.as_array(), true.as_array(), atol=0.04)
    assert np.all(np.abs(found.as_array() - true.as_array()) < 0.5 * np.abs(1 - true.as_array()))
    assert np.abs(pose - p)[6:].max() < np.deg2rad(8)
    assert np.abs(pose - p)[:3].max() < 0.004
    assert problem.model is tracker.model and problem.pool is tracker.pool


def _voting_tracker(model, intr, **changes):
    """A tracker whose size is known (shape votes come once it is), digits not voted."""
    # (every frame looked at; shape votes are off by default, on here)
    settings = {"calibration__vote_every": 1, "calibration__digit_every": 1, "calibration__shape_frames": 10,
                **changes}
    tracker = Tracker(model, intr, TrackerSettings().changed(calibration__digit_frames=0, **settings))
    tracker._scale_estimates = [1.0] * tracker.settings.calibration.size_frames
    return tracker


def test_a_frame_that_does_not_fit_does_not_vote(model, frame):
    """A pose 25 mm off the data (a lost or noisy frame): looked at, refined on never, no
    factor votes, and the report says why; the model is untouched."""
    intr, p = frame
    depth = synth.render_frame(model.scaled(1.0, None, Shape(1.1, 1.1, 1.1)), p, intr)
    tracker = _voting_tracker(model, intr)
    off = p.copy()
    off[0] += 0.025
    problem = tracker._problem(tracker._segment(depth, off)[0])
    assert tracker.calibrating
    tracker._calibrate(problem, off)
    assert tracker._shape_estimates == [None]
    assert all(not v for v in tracker._shape_votes.values())
    assert tracker.model is model and tracker.shape == Shape()
    report = tracker.calibration_report()
    assert "palm width: 0 of 3 votes" in report and "1 of 1 frames" in report
    assert "fit not clear" in report


def test_an_edge_on_palm_votes_thickness_only(model, frame):
    """The palm turned 50 degrees further from the camera (past acos(shape_facing), the
    fingers in sight): its length and width are not voted on ('palm edge-on' in the
    report), the digits' thickness is; with the palm square, all are, and three votes set
    the factors to their medians."""
    intr, p = frame
    p = p.copy()
    p[6:] = 0.0                                          # fingers straight: curled ones do not vote
    edge = p.copy()
    edge[dofs.PARAM_INDEX["palm_ry"]] -= np.deg2rad(50)
    depth = synth.render_frame(model, edge, intr)
    tracker = _voting_tracker(model, intr, calibration__shape_frames=4)
    assert palm_facing(model, edge) < tracker.settings.calibration.shape_facing < palm_facing(model, p)
    problem = tracker._problem(tracker._segment(depth, edge)[0])
    problem.update_visibility(edge)
    tracker._shape_vote(problem, edge)
    assert tracker._shape_estimates[-1] is not None
    assert not tracker._shape_votes["palm_length"] and not tracker._shape_votes["palm_width"]
    assert len(tracker._shape_votes["thickness"]) == 1
    assert "palm width: 0 of 3 votes, palm edge-on" in tracker.calibration_report()
    square = synth.render_frame(model.scaled(1.0, None, Shape(1.1, 0.92, 1.0)), p, intr)
    for _ in range(3):
        problem = tracker._problem(tracker._segment(square, p)[0])
        problem.update_visibility(p)
        tracker._shape_vote(problem, p)
    assert len(tracker._shape_votes["palm_width"]) == 3 and len(tracker._shape_votes["thickness"]) == 4
    for name in ("palm_length", "palm_width", "thickness"):
        assert getattr(tracker.shape, name) == pytest.approx(np.median(tracker._shape_votes[name]))
    assert tracker.shape.palm_length > 1.04 and tracker.shape.palm_width < 0.97
    np.testing.assert_allclose(tracker.model.keypoint_rest, model.scaled(1.0, None, tracker.shape).keypoint_rest)
    assert "palm width 0." in tracker.calibration_report()
    assert not tracker._shape_sizing


def test_curled_fingers_and_a_palm_turned_away_do_not_vote(model, frame):
    """The tap's first frame (fingers curled 39 degrees on average) and the open hand from
    the back: refined on never, and the report names the reason."""
    intr, p = frame
    back = p.copy()
    back[6:] = 0.0
    back[dofs.PARAM_INDEX["palm_ry"]] += np.pi
    tracker = _voting_tracker(model, intr)
    for q in (p, back):
        problem = tracker._problem(tracker._segment(synth.render_frame(model, q, intr), q)[0])
        problem.update_visibility(q)
        tracker._shape_vote(problem, q)
    assert tracker._shape_estimates == [None, None]
    assert tracker._shape_skips["palm_width"][0].startswith("fingers curled")
    assert tracker._shape_skips["thickness"][1] == "palm turned away"


def test_a_factor_within_its_votes_noise_stays_at_one(model, frame):
    intr, _ = frame
    tracker = _voting_tracker(model, intr)
    tracker._shape_votes["palm_width"] = [0.99, 1.03, 1.01, 0.97]
    tracker._shape_votes["palm_length"] = [1.08, 1.10, 1.09, 1.11]
    assert tracker._shape_value("palm_width")[0] == 1.0
    assert "within its votes' noise" in tracker._shape_value("palm_width")[1]
    assert tracker._shape_value("palm_length")[0] == pytest.approx(1.095)
    assert tracker._shape_value("thickness") == (1.0, "too few votes")


def test_shape_calibration_off_leaves_the_tracker_as_it_was(model, frame):
    intr, p = frame
    tracker = _voting_tracker(model, intr, calibration__shape_frames=0)
    assert not tracker.calibrating
    assert "palm and thickness as given (calibration off)" in tracker.calibration_report()
    assert tracker.calibrated_model().shape == Shape()
