"""The tracking loop end to end on small synthetic takes (real renderer, real sensor model)."""
import numpy as np
import pytest

from smd_handcap import synth
from smd_handcap.depth import segment
from smd_handcap.depth.camera import Intrinsics
from smd_handcap.fit.sampling import Sampler, make_pool, posed_pool, visible_points
from smd_handcap.io.take import Take
from smd_handcap.model import dofs, kinematics
from smd_handcap.model.default_hand import default_hand
from smd_handcap.synth.sensor import SensorModel
from smd_handcap.track import init
from smd_handcap.track.calibrating import recentred
from smd_handcap.track.session import track_take
from smd_handcap.track.tracker import Tracker, TrackerSettings

pytestmark = pytest.mark.slow      # tracks whole takes: left out by `make test-fast`


@pytest.fixture(scope="module")
def grasp_take(tmp_path_factory):
    path = tmp_path_factory.mktemp("takes") / "grasp"
    synth.synth_take(path, "grasp", frames=8, width=320, height=240, seed=3)
    return Take.open(path), np.load(path / "gt.npz")


def mean_error_mm(results, gt):
    kp = np.stack([r.keypoints for r in results])
    return np.linalg.norm(kp - gt["keypoints"][:len(results)], axis=-1).mean() * 1000


def test_tracks_from_the_true_start_pose(grasp_take):
    take, gt = grasp_take
    res = list(track_take(take, default_hand(), TrackerSettings().changed(calibration__size_frames=0),
                          init_params=gt["params"][0]))
    assert not any(r.lost for r in res)
    assert mean_error_mm(res, gt) < 5.0


def test_finds_the_hand_without_help(grasp_take):
    take, gt = grasp_take
    res = list(track_take(take, default_hand()))
    assert sum(r.lost for r in res) <= 1
    assert mean_error_mm(res[1:], {"keypoints": gt["keypoints"][1:]}) < 12.0


def test_init_keypoints_start_the_track(grasp_take):
    take, gt = grasp_take
    res = list(track_take(take, default_hand(), init_keypoints=gt["keypoints"][0]))
    err0 = np.linalg.norm(res[0].keypoints - gt["keypoints"][0], axis=1).mean() * 1000
    assert err0 < 5.0 and not res[0].lost


def test_bad_frame_in_the_middle_is_lost_and_tracking_recovers(grasp_take):
    take, gt = grasp_take
    tracker = Tracker(default_hand(), take.intrinsics, TrackerSettings().changed(calibration__size_frames=0))
    tracker.start(init_params=gt["params"][0])
    out = []
    for i in range(6):
        depth = None if i == 2 else take.read(i)
        out.append(tracker.track(depth, "corrupt" if i == 2 else None))
    assert out[2].lost and out[2].error == "corrupt" and out[2].iterations == 0
    assert not out[1].lost and not out[5].lost
    err = np.linalg.norm(out[5].keypoints - gt["keypoints"][5], axis=1).mean() * 1000
    assert err < 15.0                       # re-initialised from the depth alone


def test_empty_frame_is_lost_not_an_exception(grasp_take):
    take, _ = grasp_take
    tracker = Tracker(default_hand(), take.intrinsics)
    r = tracker.track(np.zeros((240, 320), np.float32))
    assert r.lost and "no depth" in r.error and np.all(np.isnan(r.keypoints))     # no keypoints
    assert np.all(np.isfinite(r.params))


def test_hand_size_calibration_moves_towards_the_person(tmp_path):
    path = tmp_path / "big"
    synth.synth_take(path, "tap", frames=10, width=320, height=240, hand_scale=1.1, seed=1)
    take, gt = Take.open(path), np.load(path / "gt.npz")
    # start from the true joint angles and wrist, on the model's own (smaller) hand
    res = list(track_take(take, default_hand(), TrackerSettings().changed(calibration__size_frames=10),
                          init_params=gt["params"][0]))
    assert res[-1].scale > 1.05


def test_a_size_change_keeps_the_hand_centred():
    model = default_hand()
    p = np.zeros(dofs.N_PARAMS)
    p[:3] = (0.02, -0.01, 0.5)
    p[dofs.PARAM_INDEX["index_pip_flex"]] = 0.8
    rel = kinematics.keypoints(model, p) - p[:3]
    q = recentred(model, p, 1.0, 0.9)
    np.testing.assert_allclose((q[:3] + 0.9 * rel).mean(0), (p[:3] + rel).mean(0), atol=1e-12)
    assert np.linalg.norm(q[:3] - p[:3]) > 0.005 and np.array_equal(q[3:], p[3:])
    assert recentred(model, p, 0.9, 0.9) is p


def test_the_first_frames_of_a_smaller_hand_stay_on_it(tmp_path):
    """The frames around the first size votes: a 0.9x hand seen from the back, fitted at
    1.0 on frame 0 (fingers on the data, the wrist down the arm), then shrunk about its
    wrist, sat 18-20 mm off as a whole for 6 frames (tracker seeds 0-3)."""
    path = tmp_path / "small"
    synth.synth_take(path, "behind", frames=6, width=320, height=240, hand_scale=0.9, seed=0)
    take, gt = Take.open(path), np.load(path / "gt.npz")
    worst = []
    for seed in range(4):
        res = list(track_take(take, default_hand(str(gt["side"])), TrackerSettings().changed(seed=seed)))
        kp = np.stack([r.keypoints for r in res])
        off = np.linalg.norm((kp - gt["keypoints"]).mean(1), axis=-1) * 1000      # (F,) mm
        assert res[-1].scale < 0.95
        worst.append(off.max())
    # (tracker seed 1 sits 13-14 mm off for 3 frames since the hand region moved its start)
    assert sorted(worst)[2] < 12.0 and max(worst) < 15.0, np.round(worst, 1)


def test_the_thumb_is_held_at_the_last_pose_it_was_seen_in():
    """Fingers curling behind the back of the hand, the thumb going out of sight: the
    tracker hands each frame's problem the last tracked pose with the thumb in sight (the
    objective holds a hidden thumb there)."""
    model, intr = default_hand(), Intrinsics.default(320, 240)
    poses = synth.motion_params("behind", 90, intr.fps)[10:31]
    tracker = Tracker(model, intr, TrackerSettings().changed(calibration__size_frames=0))
    tracker.start(init_params=poses[0])
    results = [tracker.track(synth.render_frame(model, p, intr)) for p in poses]
    assert not any(r.lost for r in results)
    held = tracker._thumb_pose
    kept = [i for i, r in enumerate(results) if np.array_equal(r.params, held)]
    assert kept and 0 < kept[-1] < len(results) - 1      # seen for a while, then out of sight
    obs = tracker._segment(synth.render_frame(model, poses[-1], intr), results[-1].params)[0]
    problem = tracker._problem(obs)
    assert problem.hold.pose is held and problem.hold.w == TrackerSettings().objective.thumb_hold > 0


def test_every_optimiser_runs_the_same_loop(grasp_take):
    take, gt = grasp_take
    for name, extra in (("gd", {}), ("bfgs", {}), ("powell", dict(solve__iterations=1)),
                        ("apf", dict(solve__iterations=2, solve__optimiser_settings=dict(particles=40, layers=2)))):
        s = TrackerSettings().changed(solve__optimiser=name, calibration__size_frames=0,
                                      **({"solve__iterations": 10} | extra))
        tracker = Tracker(default_hand(), take.intrinsics, s)
        tracker.start(init_params=gt["params"][0])
        r = tracker.track(take.read(0))
        assert np.all(np.isfinite(r.params)), name
        assert np.all(r.params[6:] >= dofs.LOWER[6:] - 1e-12) and np.all(r.params[6:] <= dofs.UPPER[6:] + 1e-12)


def test_large_frames_are_tracked_at_working_resolution():
    intr = Intrinsics.default(640, 480)
    tracker = Tracker(default_hand(), intr)
    assert tracker.stride == 2 and tracker.intr.width == 320
    # the same camera: a point projects to half the pixel coordinates
    pt = np.array([[0.05, -0.02, 0.5]])
    np.testing.assert_allclose(tracker.intr.project(pt), intr.project(pt) / 2, atol=0.5)


def test_sampler_quota_and_hidden_parts():
    model = default_hand()
    pool = make_pool(model, 30)
    s = Sampler(pool, model.n_bones, points_per_phalanx=2, palm_points=15, seed=0)
    idx = s.draw()
    assert len(idx) == 45
    parts = pool.part[idx]
    assert np.sum(parts == 0) == 15 and all(np.sum(parts == b) == 2 for b in range(1, 16))
    assert not np.array_equal(idx, s.draw())          # stochastic: a new set every draw
    hidden = np.isin(pool.part, [dofs.BONE_INDEX["index2"], dofs.BONE_INDEX["index3"]])
    s.set_visibility(~hidden)
    idx = s.draw()
    assert len(idx) == 45 and not np.any(hidden[idx])  # the quota went to visible parts
    det = Sampler(pool, model.n_bones, stochastic=False)
    assert np.array_equal(det.draw(), det.draw())


def test_visibility_hides_the_back_and_occluded_points():
    model = default_hand()
    pool = make_pool(model, 40)
    intr = Intrinsics.default(320, 240)
    p = np.zeros(26)
    p[2] = 0.5
    pts, nrm, occ = posed_pool(model, p, pool)
    vis = visible_points(pts, nrm, occ, intr)
    facing = np.einsum("pi,pi->p", nrm, pts) < 0
    assert not np.any(vis & ~facing)
    assert 0.3 < vis.mean() < 0.7                       # roughly the front half
    p[dofs.PARAM_INDEX["palm_ry"]] = np.pi              # turned round: the palm is hidden
    pts2, nrm2, occ2 = posed_pool(model, p, pool)
    vis2 = visible_points(pts2, nrm2, occ2, intr)
    volar = pool.normals @ (model.canonical.T @ np.array([0, 0, -1.0])) > 0.7
    assert vis[volar].mean() > 0.8 and vis2[volar].mean() < 0.1


def test_segmentation_cuts_the_forearm_at_the_wrist():
    model = default_hand()
    intr = Intrinsics.default(320, 240)
    p = synth.motion_params("grasp", 1)[0]
    depth = synth.render_frame(model, p, intr, forearm=True, wall_z=0.9)
    pts = posed_pool(model, p, make_pool(model, 40))[0]
    kp = kinematics.keypoints(model, p)
    fwd = kp[9] - kp[0]
    fwd /= np.linalg.norm(fwd)
    mask = segment.segment_predicted(depth, intr, pts, kp[0], fwd)
    hand_only = synth.render_frame(model, p, intr, forearm=False, wall_z=None) > 0
    ys, xs = np.nonzero(mask)
    z = depth[ys, xs]
    x3 = np.stack([(xs - intr.cx) * z / intr.fx, (ys - intr.cy) * z / intr.fy, z], -1)
    assert np.all((x3 - kp[0]) @ fwd > -0.016)          # nothing beyond the wrist plane
    assert (mask & hand_only).sum() > 0.95 * hand_only.sum()
    assert not np.any(mask & (depth > 0.8))             # the wall is not the hand


def test_segmentation_leaves_a_box_touching_a_fingertip_out_past_the_hands_reach():
    """A box at the middle fingertip's depth, touching it and reaching 12 cm aside (clutter
    on a shelf, as in the tuning clutter takes): without `reach` it joins the hand's component; with
    4 cm, none of it past 4 cm from the hand is left, and every hand pixel is kept."""
    model = default_hand()
    intr = Intrinsics.default(320, 240)
    p = synth.motion_params("grasp", 1)[0]
    p[6:] = 0.0                                          # the hand open
    hand = synth.render_frame(model, p, intr, forearm=False, wall_z=None)
    pts = posed_pool(model, p, make_pool(model, 40))[0]
    kp = kinematics.keypoints(model, p)
    tip = kp[dofs.KEYPOINT_NAMES.index("middle_tip")]
    u, v = np.rint(intr.project(tip[None]))[0].astype(int)
    box = np.zeros_like(hand)                            # from the tip 12 cm across the image
    box[v:v + 8, u:u + int(0.12 * intr.fx / tip[2])] = tip[2]
    depth = np.where(hand > 0, hand, box)
    fwd = (kp[9] - kp[0]) / np.linalg.norm(kp[9] - kp[0])
    joined = segment.segment_predicted(depth, intr, pts, kp[0], fwd)
    cut = segment.segment_predicted(depth, intr, pts, kp[0], fwd, reach=0.04)
    on_box = (box > 0) & (hand == 0)
    assert joined[on_box].mean() > 0.9
    far = on_box & ~segment.within_reach(depth, intr, intr.project(pts), 0.04)
    assert far.sum() > 0.3 * on_box.sum() and not np.any(cut & far)      # (the rest lies by other tips)
    assert np.array_equal(cut & (hand > 0), joined & (hand > 0))


def test_blob_initialisation_finds_the_palm(grasp_take):
    take, gt = grasp_take
    model = default_hand()
    est = init.estimate_from_blob(take.read(0), take.intrinsics, 0.19)
    kp = gt["keypoints"][0]
    up = kp[9] - kp[0]
    up /= np.linalg.norm(up)
    assert est.up @ up > 0.9                            # fingers point away from the arm
    hyps = init.hypotheses(model, est)
    best = min(np.linalg.norm(kinematics.keypoints(model, h) - kp, axis=1).mean() for h in hyps)
    assert best < 0.04


def test_visibility_matches_the_rendered_mesh_for_curled_fingers():
    """Back of the hand to the camera, fingers curled away: the inside of the curl is hidden
    behind the knuckles. Against the z-buffered mesh, few pool points may be called visible
    that are not (the sparse pool alone let them through its gaps)."""
    from smd_handcap.synth import raster
    model = default_hand()
    pool = make_pool(model, 60)
    intr = Intrinsics.default(320, 240)
    p = synth.motion_params("behind", 40)[31]                       # fingers most curled
    pts, nrm, occ = posed_pool(model, p, pool)
    vis = visible_points(pts, nrm, occ, intr)
    mesh = raster.render_depth(kinematics.skin(model, p), model.triangles, intr)
    uv = np.rint(intr.project(pts)).astype(int)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < 320) & (uv[:, 1] >= 0) & (uv[:, 1] < 240)
    front = mesh[np.clip(uv[:, 1], 0, 239), np.clip(uv[:, 0], 0, 319)]
    hidden = inside & (front > 0) & (pts[:, 2] > front + 0.01)      # 1 cm behind the mesh
    assert hidden.sum() > 100
    assert (vis & hidden).sum() <= 0.02 * hidden.sum()
    assert vis.sum() > 0.15 * len(vis)                               # and the front is seen


def _first_frame_error(motion: str, frames: int, noise_seed: int, settings: TrackerSettings) -> float:
    """Mean keypoint error, m, of the first frame of `motion` (a take of `frames` frames)
    found from depth alone, through the sensor model drawn with `noise_seed`."""
    model, intr = default_hand(), Intrinsics.default(320, 240)
    p = synth.motion_params(motion, frames, intr.fps)[0]
    depth = SensorModel().apply(synth.render_frame(model, p, intr), np.random.default_rng(noise_seed))
    result = Tracker(model, intr, settings).track(depth)
    return float(np.linalg.norm(result.keypoints - kinematics.keypoints(model, p), axis=1).mean())


def test_a_doubtful_initial_fit_gets_more_long_solves():
    """While the best initial fit is doubtful, `init.retries` more hypotheses get the long
    solve; a clear one ends the search without them. The fast motion's first frame (noise
    seed 3, tracker seed 1) fits clearly (1.3 mm): the retries cost nothing; with the doubt
    gate set below any fit (0.1 mm) every fit is doubtful and the retries' solves are spent.
    (Since the hand region, no case of 6 noise x 3 tracker seeds is found by the retries that
    is not found without them: docs/tuning.md, init.retries.)"""
    model, intr = default_hand(), Intrinsics.default(320, 240)
    p = synth.motion_params("fast", 60, intr.fps)[0]
    depth = SensorModel().apply(synth.render_frame(model, p, intr), np.random.default_rng(3))

    def iterations(retries, **doubt):
        settings = TrackerSettings().changed(init__retries=retries, seed=1, **doubt)
        return Tracker(model, intr, settings).track(depth).iterations

    assert iterations(2) == iterations(0)
    strict = {"doubt__residual_mm": 0.1}
    assert iterations(2, **strict) >= iterations(0, **strict) + 2 * TrackerSettings().init.iterations


def test_the_initial_fit_is_settled_on_its_own_segmentation():
    """The fast motion's first frame: on the blob's segmentation, which keeps the forearm,
    every hypothesis ends with the whole hand ~17 mm down the arm; solves on the pose's own
    segmentation (cut at its wrist) take it back (noise seed 1, tracker seed 0: 20.3 -> 4.0 mm;
    over 6 noise x 3 tracker seeds, 1.8-21.4 mm without, 1.0-10.0 mm with)."""
    assert _first_frame_error("fast", 90, 1, TrackerSettings().changed(init__settle=0, seed=0)) > 0.015
    assert _first_frame_error("fast", 90, 1, TrackerSettings().changed(init__settle=2, seed=0)) < 0.008


def test_palm_side_of_a_pose():
    model = default_hand()
    p = np.zeros(26)
    p[2] = 0.45
    assert init.palm_faces_camera(model, p)                 # rest pose: palm to the camera
    p[dofs.PARAM_INDEX["palm_ry"]] = np.pi
    assert not init.palm_faces_camera(model, p)


def _noisy_frame(model, p, intr, size):
    """A frame of a hand `size` times the model's at pose p, through the sensor model."""
    depth = synth.render_frame(model.scaled(size), p, intr, scale=size)
    return SensorModel().apply(depth, np.random.default_rng(0))


@pytest.mark.parametrize("size", [0.9, 1.1])
def test_size_cost_is_least_at_the_true_size(size):
    """At the true pose the size cost (both ways, hand pixels to the model's tangent planes)
    is least at the person's hand size, and a vote from the model's own size finds it."""
    from smd_handcap.fit.calibration import fit_size, size_cost, size_profile
    model, intr = default_hand(), Intrinsics.default(320, 240)
    p = synth.motion_params("tap", 1)[0]
    depth = _noisy_frame(model, p, intr, size)
    for robust in (0.02, None):                    # the paper's pure form has a size cost too
        tracker = Tracker(model, intr, TrackerSettings().changed(objective__robust=robust))
        problem = tracker._problem(tracker._segment(depth, p)[0])
        cost = [size_cost(problem, p, s) for s in (size - 0.05, size, size + 0.05)]
        assert cost[1] < min(cost[0], cost[2])
        s, q = fit_size(problem, p, 1.0)
        s, _ = size_profile(problem, q, s)
        assert s == pytest.approx(size, abs=0.015)
        assert problem.scale == 1.0                # the vote leaves the problem's size as it was


@pytest.mark.parametrize("size", [0.9, 1.1])
def test_a_size_vote_from_a_pose_fitted_at_the_model_size(size):
    """Back of the hand to the camera, the pose solved with the model's own size: there the
    size cost alone is least near that size (the pose made up for it), so a search at the
    tracked pose voted for the size it started from; the vote, fitting pose and size
    together, finds the person's."""
    from smd_handcap.fit.calibration import fit_size, size_cost, size_profile
    model, intr = default_hand(), Intrinsics.default(320, 240)
    p = synth.motion_params("behind", 90)[3]
    tracker = Tracker(model, intr, TrackerSettings().changed(calibration__size_frames=0))
    q, _, problem = tracker._solve(_noisy_frame(model, p, intr, size), p, iterations=60, finish=True)
    grid = 1.0 + np.linspace(-0.15, 0.15, 31)
    at_q = grid[np.argmin([size_cost(problem, q, s) for s in grid])]
    assert abs(at_q - 1.0) < 0.045                 # the bias of a search at the tracked pose
    s, q2 = fit_size(problem, q, 1.0)
    s, _ = size_profile(problem, q2, s)
    assert s == pytest.approx(size, abs=0.015)


def test_a_track_fitted_back_to_front_is_corrected(tmp_path):
    """Started with the hand turned round (palm for back) it still fits at ~6 mm, never
    enough to be called lost; after `doubt_frames` doubtful frames the blob's second opinion
    replaces it."""
    path = tmp_path / "grasp"
    synth.synth_take(path, "grasp", frames=8, width=320, height=240, seed=3)
    take, gt = Take.open(path), np.load(path / "gt.npz")
    p0 = gt["params"][0].copy()
    p0[dofs.PARAM_INDEX["palm_ry"]] += np.pi
    errors = {}
    for doubt in (0, 3):
        res = list(track_take(take, default_hand(), TrackerSettings().changed(calibration__size_frames=0,
                                                                              doubt__frames=doubt),
                              init_params=p0))
        errors[doubt] = [float(np.linalg.norm(r.keypoints - k, axis=1).mean()) for r, k in zip(res, gt["keypoints"])]
        assert not any(r.lost for r in res)
    assert min(errors[0]) > 0.03                      # without: wrong all along, unnoticed
    assert max(errors[3][4:]) < 0.006                 # with: right from the second opinion on


@pytest.mark.parametrize("frame, noise, turn_deg", [(40, 0, 35)])
def test_second_opinion_turns_a_lagging_palm_back(frame, noise, turn_deg):
    """A closing fist whose tracked palm lags 35° behind its turn (seen in the grasp
    motion: the fingers take up the misfit): the second opinion's solves from the tracked
    pose with its palm turned find it again. (Most such lags the blob's hypotheses or the
    fingers curled find as well; this one they do not. Frame 45 lagging 25° was a second
    case until the classifier's palm, `init.estimate_from_parts`, found it from the blob.)"""
    model, intr = default_hand(), Intrinsics.default(320, 240)
    p = synth.motion_params("grasp", 60)[frame]
    depth = SensorModel().apply(synth.render_frame(model, p, intr), np.random.default_rng(noise))
    truth = kinematics.keypoints(model, p)
    wrong = p.copy()
    wrong[dofs.PARAM_INDEX["palm_ry"]] += np.deg2rad(turn_deg)
    errors = {}
    for turn in (0.0, 20.0):
        # (the blob alone, without its extra long solves and settling, which come near it)
        tracker = Tracker(model, intr, TrackerSettings().changed(calibration__size_frames=0, doubt__turn=turn,
                                                                 init__retries=0, init__settle=0))
        obs = tracker._segment(depth, wrong)[0]
        problem = tracker._problem(obs)
        problem.last_fit = problem.fit_report(wrong)
        tracker.params, tracker._doubt = wrong, tracker.settings.doubt.frames - 1   # 3rd doubtful frame
        q, _, _ = tracker._second_opinion(depth, wrong, 0, problem)
        errors[turn] = np.linalg.norm(kinematics.keypoints(model, q) - truth, axis=1).mean()
    assert np.linalg.norm(kinematics.keypoints(model, wrong) - truth, axis=1).mean() > 0.015
    assert errors[0.0] > 0.01                           # blob and finger hypotheses: still off
    assert errors[20.0] < 0.005                         # turned back


def test_a_given_start_that_fails_its_first_frame_is_recovered_from():
    """The start pose is the user's: if the first frame does not fit it (here the hand is
    12 cm aside in that frame) the next frame is solved from it again, not from the blob (a
    fist, which the blob's hypotheses fit 2-6 cm off)."""
    model, intr = default_hand(), Intrinsics.default(320, 240)
    p = synth.motion_params("grasp", 60)[45]
    moved = p.copy()
    moved[0] += 0.12
    rng = np.random.default_rng(0)
    tracker = Tracker(model, intr, TrackerSettings().changed(calibration__size_frames=0))
    tracker.start(init_params=p)
    first = tracker.track(SensorModel().apply(synth.render_frame(model, moved, intr), rng))
    second = tracker.track(SensorModel().apply(synth.render_frame(model, p, intr), rng))
    assert first.lost and not second.lost
    assert np.linalg.norm(second.keypoints - kinematics.keypoints(model, p), axis=1).mean() < 0.005


def test_prediction_keeps_more_of_the_palm_speed_than_the_digits():
    tracker = Tracker(default_hand(), Intrinsics.default(160, 120),
                      TrackerSettings().changed(motion__digits=0.5, motion__palm=0.8))
    tracker.previous = np.zeros(dofs.N_PARAMS)
    tracker.params = np.full(dofs.N_PARAMS, 0.02)          # within every limit, after the step too
    step = tracker._predict() - tracker.params
    assert np.allclose(step[:6], 0.016) and np.allclose(step[6:], 0.01)


def test_finger_hypotheses_can_leave_the_thumb_as_tracked():
    """The second opinion curls or opens the long fingers only: a thumb curled out of sight
    behind the palm costs nothing there, and once swapped in stayed curled (behind take)."""
    p = synth.motion_params("behind", 40)[10]
    for hyp in (init.closed(p, thumb=False), init.opened(p, thumb=False)):
        thumb = dofs.digit_params("thumb")
        assert np.array_equal(hyp[thumb], p[thumb]) and np.array_equal(hyp[:6], p[:6])
    fingers = [dofs.PARAM_INDEX[f"{f}_mcp_flex"] for f in dofs.FINGERS]
    assert np.all(init.closed(p, thumb=False)[fingers] > 1.0)
    assert np.all(init.opened(p, thumb=False)[fingers] == 0.0)
    assert init.closed(p)[dofs.PARAM_INDEX["thumb_ip_flex"]] > 0.5       # the fist's own thumb


def test_calibrated_model_is_the_tracked_hand():
    """`Tracker.calibrated_model` is the hand the tracker reports keypoints for: the given
    model with the voted size and digit lengths, at any pose."""
    from smd_handcap import synth
    model = default_hand()
    tracker = Tracker(model, Intrinsics(160, 120, 140.0, 140.0, 79.5, 59.5), TrackerSettings())
    tracker.scale = 1.08
    tracker._set_digit_scale({"thumb": 0.95, "index": 1.06, "middle": 1.0, "ring": 0.97, "little": 1.04})
    hand = tracker.calibrated_model()
    for p in synth.motion_params("grasp", 20)[::6]:
        np.testing.assert_allclose(kinematics.keypoints(hand, p), tracker.keypoints(p), atol=1e-12)
    assert not np.allclose(kinematics.keypoints(model, p), tracker.keypoints(p), atol=1e-3)


def test_convergence_rule_copes_with_iterations_it_was_not_shown():
    """SMD skips the callback on a step it takes back (a non-finite objective, a blow-up):
    the iteration count then runs ahead of the poses the stop rule has seen. It waits
    for a full drift window instead of indexing past its history (an IndexError that
    stopped a benchmark run)."""
    tracker = Tracker(default_hand(), Intrinsics.default(160, 120))
    stop = tracker._convergence()
    p = np.zeros(dofs.N_PARAMS)
    window = tracker.settings.solve.drift_window
    assert not any(stop(20 + i, p, 0.0) for i in range(window))     # history too short
    assert stop(20 + window, p, 0.0)                                 # then: no drift, stop
    moving = tracker._convergence()
    assert not any(moving(20 + i, p + i * 0.01, 0.0) for i in range(2 * window))


def test_tracking_frames_are_finished_by_the_polish_steps(grasp_take):
    """A tracking frame's pose is the SMD solve finished by polish.py's deterministic steps
    (the thumb held); polish_steps=0 is SMD alone, and the two differ on the same frames."""
    take, gt = grasp_take
    runs = {}
    for steps in (0, 2):
        settings = TrackerSettings().changed(calibration__size_frames=0, solve__polish_steps=steps)
        runs[steps] = list(track_take(take, default_hand(), settings, init_params=gt["params"][0]))
    assert not any(r.lost for r in runs[0] + runs[2])
    p0 = np.stack([r.params for r in runs[0]])
    p2 = np.stack([r.params for r in runs[2]])
    assert np.abs(p2[1:] - p0[1:]).max() > 1e-4
    assert mean_error_mm(runs[2], gt) < 8.0


def test_a_fists_thumb_stays_curled_when_started_there():
    # the synergy prior once had the thumb's IP follow its MCP one to one: solved from the
    # true fist (MCP 11°, IP 29°) the IP opened 11-15° (and a tracked fist's thumb stayed
    # 25° too straight, 21 mm off at the tip)
    model, intr = default_hand(), Intrinsics.default(320, 240)
    poses = synth.motion_params("grasp", 60)
    ip = dofs.PARAM_INDEX["thumb_ip_flex"]
    p = poses[np.argmax(poses[:, ip])]
    errors = []
    for seed in range(3):
        depth = SensorModel().apply(synth.render_frame(model, p, intr), np.random.default_rng(seed))
        tracker = Tracker(model, intr, TrackerSettings().changed(
            seed=seed, calibration__size_frames=0, calibration__digit_frames=0))
        tracker.start(init_params=p)
        errors.append(np.rad2deg(tracker.track(depth).params[ip] - p[ip]))
    assert abs(np.mean(errors)) < 10.0


def test_components_touching_keeps_the_seeded_components_of_their_size():
    """Components of the (bridged) mask that hold a seed pixel and have at least min_pixels:
    one and a few (a compare each), and many (a lookup table) alike."""
    mask = np.zeros((40, 60), dtype=bool)
    blobs = [(slice(2, 8), slice(2, 8)), (slice(2, 8), slice(20, 26)), (slice(2, 4), slice(40, 42)),
             (slice(20, 30), slice(2, 12)), (slice(20, 30), slice(20, 30)), (slice(20, 30), slice(40, 50))]
    for b in blobs:
        mask[b] = True
    centre = [((b[1].start + b[1].stop - 1) / 2, (b[0].start + b[0].stop - 1) / 2) for b in blobs]
    for chosen in ([0], [0, 1, 2], [0, 1, 2, 3, 4, 5]):
        out = segment.components_touching(mask, np.array([centre[i] for i in chosen]), min_pixels=30)
        expect = np.zeros_like(mask)
        for i in chosen:
            if mask[blobs[i]].sum() >= 30:               # blob 2 (4 px) is too small
                expect[blobs[i]] = True
        np.testing.assert_array_equal(out, expect)
    none = segment.components_touching(mask, np.array([[59.0, 39.0]]))      # a background seed
    assert not none.any()


def _moved_hand(offset, **changes):
    """The grasp's frame 0, then its frame 20 moved by `offset` (3,) m, tracked with and
    without `lost.search_again` (and `changes` to the settings): ({again: the second frame's
    FrameResult}, its true keypoints)."""
    model, intr = default_hand(), Intrinsics.default(320, 240)
    p = synth.motion_params("grasp", 60)
    far = p[20].copy()
    far[:3] += offset
    frames = [SensorModel().apply(synth.render_frame(model, q, intr), np.random.default_rng(k))
              for k, q in enumerate((p[0], far))]
    got = {}
    for again in (False, True):
        tracker = Tracker(model, intr, TrackerSettings().changed(calibration__size_frames=0,
                                                                 lost__search_again=again, **changes))
        tracker.track(frames[0])
        got[again] = tracker.track(frames[1])
    return got, kinematics.keypoints(model, far)


def test_a_frame_lost_by_tracking_is_searched_for_again_at_once():
    """A hand that moved further than the prediction follows (real takes kept every 20th
    frame): the tracked solve comes out lost, and the same frame's fresh search finds it
    (`lost.search_again`); without it the frame is lost and only the next one starts again."""
    got, truth = _moved_hand([-0.08, -0.05, 0.0])      # 9 cm aside, the fingers 20 frames on
    assert got[False].lost
    assert not got[True].lost
    assert np.linalg.norm(got[True].keypoints - truth, axis=1).mean() < 0.02       # found there


def test_a_hand_gone_from_where_it_was_predicted_is_searched_for_at_once():
    """The hand 15 cm aside on the next frame: nothing of it within the hand's reach of the
    prediction (`segment.reach` 4 cm), so no tracking solve at all; without
    `lost.search_again` the frame is lost ("hand not found"), with it found there."""
    got, truth = _moved_hand([0.15, 0.0, 0.0], segment__reach=0.04)
    assert got[False].lost and got[False].error == "hand not found"
    assert not got[True].lost
    assert np.linalg.norm(got[True].keypoints - truth, axis=1).mean() < 0.02



def test_a_frame_the_gates_call_lost_is_kept_when_nothing_fits_better(grasp_take):
    """After a first frame that fits, the residual gate set far below any fit (0.5 mm) calls
    every tracked frame lost, and the search on the same frame has 4 iterations a hypothesis,
    so it finds nothing likelier: with `lost.kept_if_best` the tracked frames are kept, on the
    hand; without it they are lost."""
    take, gt = grasp_take
    got = {}
    for kept in (False, True):
        tracker = Tracker(default_hand(), take.intrinsics, TrackerSettings().changed(
            calibration__size_frames=0, lost__kept_if_best=kept))
        tracker.start(init_params=gt["params"][0])
        first = tracker.track(take.read(0))
        tracker.settings = tracker.settings.changed(lost__residual_mm=0.5, init__iterations=4)
        got[kept] = [first] + [tracker.track(take.read(i)) for i in (1, 2, 3)]
    assert not got[False][0].lost and all(r.lost for r in got[False][1:])
    assert not any(r.lost for r in got[True])
    assert mean_error_mm(got[True], gt) < 8.0


def test_a_tracked_pose_the_search_beats_is_not_kept():
    """The hand 9 cm aside on the next frame, and a search of 4 iterations a hypothesis: the
    tracked solve slides half onto the hand (16 mm rms, half the hand explained) and the
    search's pose, lost by the gates too, is likelier as places are compared, so the tracked
    one is not kept as the frame's best (`lost.kept_if_best`): the frame is lost."""
    got, _ = _moved_hand([-0.08, -0.05, 0.0], init__iterations=4)
    assert got[True].lost and "track lost" in got[True].error

@pytest.mark.slow
def test_a_start_size_fitted_to_its_limit_is_not_taken(tmp_path):
    """A hand holding a cylinder across its palm (tuning split, object scene, seed 4), started
    from its true keypoints: the size fitted with the pose on the first frame ran to the
    lower limit (0.8: the cylinder's pixels are fitted too, by a smaller hand), and the take
    tracked mirrored at 76 mm. A size at a limit is a wall, not a fit: the keypoints' size
    stays. (The built-in proportions' path: the keypoints' own, `calibration.from_keypoints`,
    keep their size unfitted.)"""
    import json
    from pathlib import Path

    from smd_handcap.eval.splits import TakeSpec
    from smd_handcap.fit.calibration import SCALE_LIMITS
    from smd_handcap.synth.scene_takes import write_eval_take
    assets = Path(__file__).resolve().parents[1] / "assets" / "webxr-generic-hand"
    path = write_eval_take(tmp_path / "take", TakeSpec("tuning", "object", "webxr:right", "grasp", 4, frames=1),
                           assets)
    take = Take.open(path)
    eye = np.array(json.loads((path / "start_pose.json").read_text())["keypoints"])
    tracker = Tracker(default_hand("right"), take.intrinsics,
                      TrackerSettings().changed(calibration__from_keypoints=False))
    tracker.start(init_keypoints=eye)
    given = tracker.scale
    tracker.track(take.read(0))
    assert SCALE_LIMITS[0] + 0.05 < tracker.scale and tracker.scale == pytest.approx(given)


@pytest.mark.slow
def test_a_start_pose_whose_solve_is_lost_is_kept_as_given(tmp_path):
    """The same held cylinder, started from the true keypoints: every solve from them leaves
    the hand for the cylinder and comes out lost (26 mm, 30 % explained); the frame then had no
    pose (NaN keypoints) and the track went on from a search 37-70 mm off. The start pose is
    kept as given on its frame (the keypoints' fit, not lost) and the tracker says why."""
    import json
    from pathlib import Path

    from smd_handcap.eval.splits import TakeSpec
    from smd_handcap.synth.scene_takes import write_eval_take
    assets = Path(__file__).resolve().parents[1] / "assets" / "webxr-generic-hand"
    path = write_eval_take(tmp_path / "take", TakeSpec("tuning", "object", "webxr:right", "grasp", 4, frames=1),
                           assets)
    take, truth = Take.open(path), np.load(path / "gt.npz")["keypoints"][0]
    eye = np.array(json.loads((path / "start_pose.json").read_text())["keypoints"])
    tracker = Tracker(default_hand("right"), take.intrinsics)
    given = tracker.start(init_keypoints=eye)
    r = tracker.track(take.read(0))
    assert not r.lost and tracker.start_note.startswith("the start pose kept as given on its frame")
    assert "came out lost" in tracker.start_note
    fitted = kinematics.keypoints(tracker.model.scaled(tracker.scale), given)
    assert np.linalg.norm(r.keypoints - truth, axis=1).mean() < 0.012               # the keypoints' fit
    assert np.linalg.norm(r.keypoints - fitted, axis=1).mean() < 0.001
    # a start off the hand (a rig left 15 cm aside) is not kept: its frame lost as before
    off = Tracker(default_hand("right"), take.intrinsics)
    off.start(init_keypoints=eye + [0.15, 0.0, 0.0])
    assert off.track(take.read(0)).lost and off.start_note is None


def test_a_hand_beside_a_nearer_box_is_found_from_the_depth_alone():
    """A box 5 cm nearer the camera than an open hand and 12 cm aside (clutter on a shelf):
    the search's likeliest place is the box (the nearest surface), and the hand, a surface of
    its own, had no part probabilities to be judged by (they were made on the nearest surface
    only), so the box was kept. The hand's place is classified when it is looked at
    (`init.classify_more`) and wins. (No forearm, as if a sleeve began at the wrist: a hand
    with its forearm to the image's edge is more than `init.MAX_AREA` as a further place.)"""
    from smd_handcap.synth import raster
    from smd_handcap.synth.scenes import box_mesh
    model, intr = default_hand(), Intrinsics.default(320, 240)
    p = synth.motion_params("grasp", 1)[0]
    p[6:] = 0.0                                                      # the hand open
    kp = kinematics.keypoints(model, p)
    box = raster.render_depth(*box_mesh(kp.mean(0) + [0.12, -0.02, -0.05], [0.025, 0.035, 0.02]), intr)
    hand = synth.render_frame(model, p, intr, wall_z=None, forearm=False)
    depth = SensorModel().apply(np.where((box > 0) & ((hand == 0) | (box < hand)), box, hand),
                                np.random.default_rng(0))
    assert init.nearest_blob(depth)[box > 0].mean() > 0.9           # the box is the nearest surface
    probs = init.part_probs(depth, intr)
    on_hand = (hand > 0) & (box == 0) & (np.abs(depth - hand) < 0.01)
    assert probs[on_hand].max() == 0                                 # ... and the only one classified
    init.classify_more(depth, intr, probs, on_hand)
    assert init.hand_share(probs, on_hand) > 0.5
    r = Tracker(model, intr, TrackerSettings().changed(calibration__size_frames=0)).track(depth)
    assert not r.lost and np.linalg.norm(r.keypoints - kp, axis=-1).mean() < 0.01
