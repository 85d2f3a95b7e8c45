"""A start frame's joints held near the keypoints given for it (fit/terms/start_hold.py,
`Tracker._held_start`): the term's derivatives, its slack, and the start frame it holds."""
from dataclasses import replace

import numpy as np
import pytest

from smd_handcap import synth
from smd_handcap.depth.observation import make_observation
from smd_handcap.fit.objective import DepthProblem
from smd_handcap.fit.sampling import Sampler, make_pool
from smd_handcap.fit.settings import ObjectiveSettings
from smd_handcap.fit.terms import StartHoldTerm
from smd_handcap.io.take import Take
from smd_handcap.model import dofs, kinematics
from smd_handcap.model.default_hand import default_hand
from smd_handcap.track.tracker import Tracker, TrackerSettings
from tests.core.support import check_term_forms

P = dofs.PARAM_INDEX


def moved(p, **angles):
    q = p.copy()
    for name, value in angles.items():
        q[P[name]] += value
    return q


@pytest.fixture()
def term(frame):
    model, _, p, _ = frame
    # keypoints of another pose: some joints far off, some within the slack
    target = kinematics.keypoints(model, moved(p, index_mcp_flex=0.5, thumb_mcp_flex=0.3, palm_tx=0.004))
    t = StartHoldTerm(2.0, 0.005, model, target)
    t.scale = 0.95
    return t, p


def test_start_hold_derivatives_match_finite_differences(term):
    t, p = term
    e, de = t._excess(p)
    assert (e > 0).any() and (e == 0).any()          # both sides of the slack at this pose
    rng = np.random.default_rng(0)
    v = rng.normal(size=26)
    _, hv, _ = check_term_forms(t, p, v)
    # Gauss-Newton: H = w Σ ∇e_j ∇e_jᵀ over the joints beyond the slack, ∇e_j by differences
    h = 1e-6
    fd_de = np.array([(t._excess(p + h * d)[0] - t._excess(p - h * d)[0]) / (2 * h) for d in np.eye(26)])
    held = fd_de[:, e > 0]
    np.testing.assert_allclose(hv, t.w * held @ (held.T @ v), rtol=1e-5, atol=1e-10)


def test_start_hold_costs_nothing_within_its_slack(frame):
    model, _, p, _ = frame
    near = kinematics.keypoints(model, p) + np.array([0.003, -0.002, 0.001])    # 3.7 mm off
    t = StartHoldTerm(1.0, 0.005, model, near)
    g, hv = np.zeros(26), np.zeros(26)
    assert t.on and t.add_to(p, np.ones(26), g, hv) == 0.0
    assert not g.any() and not hv.any()
    assert t.values(np.stack([p, moved(p, index_pip_flex=0.6)]))[1] > 0


def test_the_problem_holds_a_start_frame_only(frame):
    model, intr, p, depth = frame
    obs = make_observation(depth, depth > 0, intr)
    pool = make_pool(model, 40)
    kp = kinematics.keypoints(model, moved(p, middle_mcp_flex=0.6))
    names = {}
    for given, weight in ((None, 1.0), (kp, 1.0), (kp, 0.0)):
        settings = replace(ObjectiveSettings(), start_hold=weight)
        prob = DepthProblem(model, pool, Sampler(pool, model.n_bones, seed=1), obs, settings, start_keypoints=given)
        names[given is not None, weight] = [t.name for t in prob.terms]
    assert "start_hold" in names[True, 1.0]
    assert "start_hold" not in names[False, 1.0] and "start_hold" not in names[True, 0.0]
    assert ObjectiveSettings.paper().start_hold == 0.0


@pytest.mark.slow
def test_a_start_frame_stays_near_its_keypoints_where_the_depth_hardly_shows_a_finger(tmp_path):
    # the built-in hand's grasp frame, started from its keypoints with the little finger
    # curled 50° more than rendered (a finger the depth shows only its side of): solved on
    # the depth alone the start's little fingertip is left far behind; held, it stays near
    # it, and the rest of the hand still fits the frame
    path = tmp_path / "grasp"
    synth.synth_take(path, "grasp", frames=1, width=320, height=240, seed=3)
    take, gt = Take.open(path), np.load(path / "gt.npz")
    model = default_hand()
    start = kinematics.keypoints(model, moved(gt["params"][0], little_mcp_flex=0.45, little_pip_flex=0.45))
    tip = dofs.KEYPOINT_NAMES.index("little_tip")
    off = {}
    for weight in (0.0, 1.0):
        settings = TrackerSettings().changed(objective__start_hold=weight, calibration__from_keypoints=False)
        tracker = Tracker(model, take.intrinsics, settings)
        tracker.start(init_keypoints=start)
        r = tracker.track(take.read(0))
        assert not r.lost
        err = np.linalg.norm(r.keypoints - start, axis=1) * 1000
        off[weight] = (err[tip], np.delete(err, tip).mean())
    assert off[1.0][0] < 0.6 * off[0.0][0]
    assert off[1.0][1] < 6.0
