"""Takes solved both ways (track/session.py, two_pass.py): the mean of two poses, the combined
results, a solve stopped and resumed."""
from dataclasses import replace

import numpy as np
import pytest

from smd_handcap import synth
from smd_handcap.eval.other_world import pose_by_eye
from smd_handcap.io.take import Take
from smd_handcap.model import dofs, kinematics
from smd_handcap.model.default_hand import default_hand
from smd_handcap.track.session import TakeSolve, run_tracker, track_take_both_ways
from smd_handcap.track.settings import FrameResult
from smd_handcap.track.tracker import Tracker, TrackerSettings
from smd_handcap.track.two_pass import FAR_APART, backward_settings, combine, mean_pose, palm_turn, per_pass_settings

pytestmark = pytest.mark.slow      # tracks whole takes: left out by `make test-fast`

FRAMES = 8


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    out = tmp_path_factory.mktemp("two_pass") / "take"
    synth.synth_take(out, "grasp", frames=FRAMES, width=160, height=120)
    return Take.open(out)


def test_a_solve_goes_forward_then_back_over_every_frame(take):
    solve = TakeSolve(take, default_hand(), SETTINGS)
    steps = [solve.step() for _ in range(solve.total)]
    assert solve.finished and solve.total == 2 * FRAMES
    assert [s.index for s in steps] == list(range(FRAMES)) + list(range(FRAMES))[::-1]
    assert [s.direction for s in steps] == ["forward"] * FRAMES + ["backward"] * FRAMES
    with pytest.raises(StopIteration):
        solve.step()


def test_a_solve_stopped_and_resumed_is_the_solve_in_one_go(take):
    """Steps taken in bursts (the modal operator's timer ticks) give the same results to the
    bit as a run in one go."""
    whole = TakeSolve(take, default_hand(), SETTINGS).run()
    bursts = TakeSolve(take, default_hand(), SETTINGS)
    while not bursts.finished:
        for _ in range(3):
            if not bursts.finished:
                bursts.step()
    for a, b in zip(whole, bursts.results):
        np.testing.assert_array_equal(a.params, b.params)
        np.testing.assert_array_equal(a.keypoints, b.keypoints)


def test_mean_pose_averages_rotations_not_angles():
    p, q = np.zeros(dofs.N_PARAMS), np.zeros(dofs.N_PARAMS)
    p[5], q[5] = np.pi - 0.1, -np.pi + 0.1          # ry either side of the wrap: 0.2 rad apart
    p[dofs.PARAM_INDEX["index_pip_flex"]], q[dofs.PARAM_INDEX["index_pip_flex"]] = 0.2, 0.6
    m = mean_pose(p, q)
    np.testing.assert_allclose(kinematics.palm_rotation(m[dofs.ROTATION]),
                               kinematics.palm_rotation(np.array([0.0, 0.0, np.pi])), atol=1e-9)
    assert abs(m[5] - p[5]) < 0.2                     # unwrapped next to p's angle, not near 0
    assert m[dofs.PARAM_INDEX["index_pip_flex"]] == pytest.approx(0.4)


def test_a_lost_pass_gives_way(take):
    tracker = Tracker(default_hand(), take.intrinsics)
    good = FrameResult(params=np.full(dofs.N_PARAMS, 0.1), keypoints=np.zeros((21, 3)), lost=False,
                       seconds=0.02, iterations=30, residual_mm=1.5)
    bad = FrameResult(params=np.zeros(dofs.N_PARAMS), keypoints=np.zeros((21, 3)), lost=True,
                      seconds=0.03, iterations=0, residual_mm=0.0, error="no depth in frame")
    for f, b in ((good, bad), (bad, good)):
        r = combine(f, b, tracker)
        assert not r.lost and r.error is None
        np.testing.assert_array_equal(r.params, good.params)
        assert r.seconds == pytest.approx(0.05)
        assert r.residual_mm == good.residual_mm            # the kept pass's, not a mean with the lost
    assert combine(bad, bad, tracker).lost
    other = FrameResult(params=np.full(dofs.N_PARAMS, 0.05), keypoints=np.zeros((21, 3)), lost=False,
                        seconds=0.02, iterations=30, residual_mm=1.6)
    np.testing.assert_allclose(combine(good, other, tracker).params,
                               mean_pose(good.params, other.params))          # alike: the mean
    worse = replace(other, residual_mm=1.5 * 1.3 + 0.1)
    for f, b in ((good, worse), (worse, good)):                    # clearly worse gives way
        np.testing.assert_array_equal(combine(f, b, tracker).params, good.params)

    # the frame a start pose was given on keeps the forward pose, whatever the backward fit
    far = replace(other, residual_mm=0.5)
    np.testing.assert_array_equal(combine(good, far, tracker, keep_forward=True).params, good.params)
    np.testing.assert_array_equal(combine(bad, good, tracker, keep_forward=True).params, good.params)



def test_palms_turned_far_apart_are_not_averaged(take):
    """Two passes that fit alike (residuals within CLEARLY_WORSE) but whose palms are turned
    more than FAR_APART from each other are two answers: the one with the lower residual is
    kept, not their mean (a palm towards the camera and one turned away average to a hand
    edge-on); turned less than that, they are averaged as before."""
    tracker = Tracker(default_hand(), take.intrinsics)
    p = np.zeros(dofs.N_PARAMS)
    p[2] = 0.5
    front = FrameResult(params=p, keypoints=np.zeros((21, 3)), lost=False, seconds=0.02,
                        iterations=30, residual_mm=2.8)
    q = p.copy()
    q[5] = np.pi - 0.1                                           # turned 174° about y
    back = replace(front, params=q, residual_mm=3.3)
    assert palm_turn(p, q) > FAR_APART
    for f, b in ((front, back), (back, front)):
        np.testing.assert_array_equal(combine(f, b, tracker).params, front.params)
    near = q.copy()
    near[5] = 0.5 * FAR_APART
    close = replace(back, params=near)
    np.testing.assert_allclose(combine(front, close, tracker).params, mean_pose(p, near))

def test_the_start_frame_keeps_the_start_pose_s_fit():
    """Real take 230536 from the pose placed by eye, seed 1: its frames are 2 s apart, the
    backward pass reaches frame 0 from frame 1 and fits it as another pose (fingertips ~10
    cm from the by-eye pose when the start was tracked at the spans' size; since the start
    frame is solved again at its fitted size, ~2 cm against the forward pass's 1 cm);
    averaged with it, frame 0 left the start. Kept: frame 0 is the forward pass's, nearer
    the start than the backward pass's."""
    from pathlib import Path
    root = Path(__file__).resolve().parents[1] / "assets" / "realdata" / "sr305" / "sr305_s0_230536"
    real = Take.open(root)
    eye = pose_by_eye(root)
    solve = TakeSolve(real, default_hand(), TrackerSettings(seed=1), init_keypoints=eye)
    res = solve.run()
    np.testing.assert_array_equal(res[0].params, solve.ahead[0].params)
    tips = [8, 12, 16, 20]
    forward = np.linalg.norm(res[0].keypoints[tips] - eye[tips], axis=1).mean()
    backward = np.linalg.norm(solve.tracker.keypoints(solve.behind[-1].params)[tips] - eye[tips], axis=1).mean()
    assert forward < 0.02 and backward > forward + 0.005


SETTINGS = TrackerSettings().changed(solve__iterations=10, calibration__size_frames=0)


@pytest.fixture(scope="module")
def alone(take):
    """The forward pass by itself (the tracker is deterministic for a seed)."""
    return list(run_tracker(Tracker(default_hand(), take.intrinsics, SETTINGS), take))


def test_both_ways_combines_two_passes(take, alone):
    forward = Tracker(default_hand(), take.intrinsics, SETTINGS)
    seen = []
    res = TakeSolve(take, tracker=forward).run(progress=lambda i, n, step: seen.append((i, n)))
    assert len(res) == FRAMES and [i for i, _ in seen] == list(range(1, 2 * FRAMES + 1))
    assert {n for _, n in seen} == {2 * FRAMES}
    for r in res:        # keypoints are the calibrated hand's at the combined pose
        np.testing.assert_allclose(r.keypoints, forward.keypoints(r.params), atol=1e-12)
    moved = [np.abs(r.params[6:] - a.params[6:]).max() for r, a in zip(res, alone)]
    assert sum(m > 1e-6 for m in moved) >= FRAMES // 2      # the backward pass took part
    assert all(r.iterations > a.iterations for r, a in zip(res, alone))   # both passes' work


def test_a_stop_in_the_backward_pass_keeps_the_forward_frames(take, alone):
    calls = []

    def stop():
        calls.append(1)
        return len(calls) >= FRAMES + 3         # 3 frames into the backward pass

    res = TakeSolve(take, tracker=Tracker(default_hand(), take.intrinsics, SETTINGS)).run(should_stop=stop)
    assert len(res) == FRAMES
    for r, a in zip(res[:FRAMES - 3], alone):   # not reached going back: the forward results
        np.testing.assert_array_equal(r.params, a.params)
    assert any(np.abs(r.params - a.params).max() > 1e-6 for r, a in zip(res[FRAMES - 3:], alone[FRAMES - 3:]))


def test_the_passes_share_the_frames_iterations(take):
    assert per_pass_settings(TrackerSettings().changed(solve__iterations=32)).solve.iterations == 16
    assert per_pass_settings(TrackerSettings().changed(solve__iterations=7)).solve.iterations == 4       # rounded up
    assert per_pass_settings(TrackerSettings().changed(solve__iterations=1)).solve.iterations == 1
    assert backward_settings(TrackerSettings().changed(solve__iterations=16)).solve.iterations == 8
    assert backward_settings(TrackerSettings().changed(solve__iterations=3)).solve.iterations == 2       # rounded up
    assert backward_settings(TrackerSettings().changed(solve__iterations=1)).solve.iterations == 1
    assert backward_settings(TrackerSettings().changed(calibration__size_frames=10)).calibration.size_frames == 0
    settings = TrackerSettings().changed(solve__iterations=12, calibration__size_frames=0, doubt__frames=0)
    assert per_pass_settings(settings).calibration.size_frames == 0 and settings.solve.iterations == 12
    res = track_take_both_ways(take, default_hand(), settings)
    solved = [r.iterations for r in res[1:-1]]   # the passes' first frames are their starts
    assert max(solved) <= 6 + 3 and min(solved) >= 2, solved
