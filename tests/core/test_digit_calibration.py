"""Per-digit length calibration: the stretched model and pool, the search, the votes."""
import numpy as np
import pytest

from smd_handcap import synth
from smd_handcap.depth.camera import Intrinsics
from smd_handcap.fit.calibration import refine_digits
from smd_handcap.fit.sampling import make_pool, posed_pool
from smd_handcap.model import dofs, kinematics
from smd_handcap.model.default_hand import default_hand
from smd_handcap.model.hand_model import stretch_digit_points
from smd_handcap.track.tracker import Tracker, TrackerSettings

pytestmark = pytest.mark.slow      # tracks whole takes: left out by `make test-fast`

LONG_INDEX = {"thumb": 1.0, "index": 1.1, "middle": 1.0, "ring": 1.0, "little": 0.92}


@pytest.fixture(scope="module")
def model():
    return default_hand()


def test_posing_matrix_is_the_dense_packing(model):
    """The pool's sparse posing matrix, built entry by entry from the skin weights (base and
    stretched pools), holds exactly the dense `_pack` rows; the stretched model shares the
    base's dense skin weights (read-only) and the stretched pool its digit shares."""
    import scipy.sparse

    from smd_handcap.fit.sampling import _pack
    pool = make_pool(model, per_part=40)
    for p in (pool, pool.stretched(model, LONG_INDEX)):
        dense = np.concatenate([_pack(p.rest, p.weights, 1.0), _pack(p.normals, p.weights, 0.0),
                                _pack(p.occluder_rest, p.occluder_weights, 1.0)])
        assert np.array_equal(p.packed_posing.toarray(), dense)
        assert p.packed_posing.nnz == scipy.sparse.csr_matrix(dense).nnz
    longer = model.scaled(1.0, LONG_INDEX)
    assert longer.dense_weights() is model.dense_weights()
    assert not model.dense_weights().flags.writeable
    assert pool.stretched(model, LONG_INDEX).digit_share is pool.digit_share


def test_stretched_pool_lies_on_the_stretched_model(model):
    """The pool moved with `SurfacePool.stretched` is the one `HandModel.scaled` implies:
    its points are the stretched mesh's (as vertices move, so do points on them), and posed
    at any pose they lie where the stretched model's skinning puts them."""
    pool = make_pool(model, per_part=40)
    longer = model.scaled(1.0, LONG_INDEX)
    moved = pool.stretched(model, LONG_INDEX)
    np.testing.assert_allclose(stretch_digit_points(model, LONG_INDEX, model.vertices,
                                                    model.dense_weights()), longer.vertices)
    p = synth.motion_params("grasp", 30)[20]
    pts, _, occ = posed_pool(longer, p, moved)
    direct = kinematics.skin_points(longer, p, moved.rest, moved.weights)
    np.testing.assert_allclose(pts, direct, atol=1e-12)
    base_pts = posed_pool(model, p, pool)[0]
    on_index = np.isin(pool.part, dofs.digit_bones("index")[1:])
    assert np.linalg.norm(pts[on_index] - base_pts[on_index], axis=1).min() > 1e-3   # it moved
    stretched = dofs.digit_bones("index") + dofs.digit_bones("little")
    untouched = pool.weights[:, stretched].sum(1) == 0
    assert untouched.sum() > len(pool.part) / 2
    np.testing.assert_allclose(pts[untouched], base_pts[untouched], atol=1e-12)       # they did not
    assert len(occ) == pool.n_occluders


def test_posed_stretch_matches_the_stretched_model(model):
    """refine_digits' Jacobian column: the posed pool stretched about the digit's posed
    base is the stretched model posed, exactly for the skin on the digit alone, closely
    where it blends."""
    pool = make_pool(model, per_part=40)
    p = synth.motion_params("grasp", 30)[20]
    a = kinematics.skinning_matrices(model, p)
    pts = posed_pool(model, p, pool, 1.0, a)[0]
    bones = dofs.digit_bones("index")
    base = a[bones[0]] @ np.append(model.bone_rest[bones[0], :3, 3], 1.0)
    share = pool.weights[:, bones].sum(1)[:, None]
    approx = pts + 0.1 * share * (pts - base)
    exact = posed_pool(model.scaled(1.0, {"index": 1.1}), p, pool.stretched(model, {"index": 1.1}))[0]
    alone = share[:, 0] > 1 - 1e-9
    np.testing.assert_allclose(approx[alone], exact[alone], atol=1e-9)
    assert np.abs(approx - exact).max() < 0.002


def test_refine_digits_lengthens_a_long_and_shortens_a_short_finger(model):
    """At the true pose of a noise-free frame: the long index comes out longer, the short
    little finger shorter, the others about as they are (the index only part of the way:
    see refine_digits), and the problem is left as it was."""
    intr = Intrinsics.default(320, 240)
    p = synth.motion_params("tap", 20)[0]               # open hand, fingers facing the camera
    depth = synth.render_frame(model.scaled(1.0, LONG_INDEX), p, intr)
    tracker = Tracker(model, intr)
    problem = tracker._problem(tracker._segment(depth, p)[0])
    found, pose = refine_digits(problem, p, {d: 1.0 for d in dofs.DIGITS}, model, tracker.base_pool)
    assert found["index"] > 1.025
    assert found["little"] == pytest.approx(0.92, abs=0.025)
    for d in ("thumb", "middle", "ring"):
        assert found[d] == pytest.approx(1.0, abs=0.03)
    assert np.abs(pose - p)[6:].max() < np.deg2rad(8)   # the pose stays near the truth
    assert problem.model is tracker.model and problem.pool is tracker.pool
    # started from the true lengths it stays there
    again, _ = refine_digits(problem, p, LONG_INDEX, model, tracker.base_pool)
    assert again["index"] == pytest.approx(1.1, abs=0.01)


def test_tracker_votes_digit_lengths_once_the_size_is_known(model, tmp_path):
    from smd_handcap.io.take import Take
    # 6 vote frames: with 4, a digit's third vote (it needs 3) came and went with tracking changes
    synth.synth_take(tmp_path, "tap", frames=10, width=320, height=240, seed=1, digit_scale=LONG_INDEX)
    take = Take.open(tmp_path)
    # (shape votes off: they too reshape the model, test_shape_calibration.py has them)
    # (every frame looked at: the votes' spacing is test_tracker_looks_at_every_kth_frame's)
    tracker = Tracker(model, take.intrinsics, TrackerSettings().changed(calibration__size_frames=2,
                                                                        calibration__digit_frames=6,
                                                                        calibration__shape_frames=0,
                                                                        calibration__vote_every=1,
                                                                        calibration__digit_every=1))
    for frame in take.frames():
        tracker.track(frame.depth)
    assert len(tracker._scale_estimates) == 2 and len(tracker._digit_estimates) == 6
    assert not tracker.calibrating
    # every vote frame refined every digit; the tapping index (flexed) was not kept
    assert np.median([e["index"] for e in tracker._digit_estimates]) > 1.03
    # the short little finger (0.92) votes short, shorter than every other digit (0.955 from
    # SMD's poses, 0.965 from the polished ones, which fit the model's length a little better,
    # 0.978 with the first size vote made on the first frame: its votes come a frame earlier)
    assert tracker.digit_scale["little"] < 0.98
    assert tracker.digit_scale["little"] < min(v for d, v in tracker.digit_scale.items() if d != "little")
    for d, votes in tracker._digit_votes.items():
        expected = np.median(votes) if len(votes) >= 3 else 1.0
        assert tracker.digit_scale[d] == pytest.approx(expected)
    # the stretched model is the one tracked and reported
    np.testing.assert_allclose(tracker.model.keypoint_rest,
                               model.scaled(1.0, tracker.digit_scale).keypoint_rest)
    assert tracker.base_model is model
    off = Tracker(model, take.intrinsics,
                  TrackerSettings().changed(calibration__size_frames=2, calibration__digit_frames=0))
    for frame in take.frames(0, 4):
        off.track(frame.depth)
    assert off.model is model and not off._digit_estimates


def test_a_hand_seen_from_the_back_does_not_vote(model, tmp_path):
    from smd_handcap.io.take import Take
    from smd_handcap.track import init
    synth.synth_take(tmp_path, "behind", frames=6, width=320, height=240, seed=1)
    take = Take.open(tmp_path)
    tracker = Tracker(model, take.intrinsics,
                      TrackerSettings().changed(calibration__size_frames=2, calibration__digit_frames=3,
                                                calibration__vote_every=1, calibration__digit_every=1))
    for frame in take.frames():
        r = tracker.track(frame.depth)
    assert not init.palm_faces_camera(model, r.params)
    assert len(tracker._digit_estimates) == 3 and tracker._digit_estimates == [{}, {}, {}]
    assert tracker.model is model
    assert ("digit lengths not calibrated: of the 3 frames that fitted clearly after the size was fixed, "
            "none showed the palm towards the camera") in tracker.calibration_report()


def test_tracker_looks_at_every_kth_frame(model, tmp_path):
    """`calibration.vote_every`: the size is looked at on frames 1, 1 + k, ... only (a vote
    costs a frame two to three times its tracking)."""
    from smd_handcap.io.take import Take
    synth.synth_take(tmp_path, "tap", frames=6, width=160, height=120, seed=2)
    take = Take.open(tmp_path)
    looks = {}
    for k in (1, 2, 3):
        tracker = Tracker(model, take.intrinsics, TrackerSettings().changed(calibration__size_frames=20,
                                                                            calibration__vote_every=k))
        for frame in take.frames():
            tracker.track(frame.depth)
        looks[k] = len(tracker._size_looks)
        if k == 1:
            # the size not settled after 6 frames: the digits were not looked at, and the
            # report says so (not that no frame showed straight digits)
            votes = len(tracker._scale_estimates)
            assert 0 < votes < 8 and not tracker._digit_estimates
            assert (f"digit lengths not calibrated: they are voted on once the hand size is fixed, and it was "
                    f"still being voted on ({votes} of 20 votes, or 8 settled)") in tracker.calibration_report()
    assert looks == {1: 6, 2: 3, 3: 2}


def test_digit_votes_look_at_every_kth_frame_once_the_size_is_fixed(model, tmp_path):
    """`calibration.digit_every`: once the size is fixed (here by frames 1 and 2), the digits
    are looked at on frames 1 + k, 1 + 2k, ... only (a digit vote costs a frame about twice
    its tracking; at every 2nd frame the votes were half of a 60-frame take's frames)."""
    from smd_handcap.io.take import Take
    synth.synth_take(tmp_path, "tap", frames=10, width=160, height=120, seed=2)
    take = Take.open(tmp_path)
    looks = {}
    for k in (1, 3):
        tracker = Tracker(model, take.intrinsics, TrackerSettings().changed(
            calibration__size_frames=2, calibration__vote_every=1, calibration__digit_frames=10,
            calibration__digit_every=k, calibration__shape_frames=0))
        for frame in take.frames():
            tracker.track(frame.depth)
        assert len(tracker._scale_estimates) == 2
        looks[k] = len(tracker._digit_estimates)
    assert looks == {1: 8, 3: 3}                  # frames 3-10; frames 4, 7 and 10
