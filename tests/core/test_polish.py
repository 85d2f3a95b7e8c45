"""The deterministic finish (polish.py): its Gauss-Newton system is the objective's own
(value, gradient and Hv of `evaluate` on the same points, every term on), and its steps
bring a perturbed pose back towards the truth on a rendered frame."""
import numpy as np
import pytest

from smd_handcap.fit.polish import polish
from smd_handcap.model import dofs, kinematics
from tests.core.support import make_problem as plain_problem

# every term of the objective on, as the tracker sets them (settings.py)
ALL_TERMS = dict(robust=0.02, edge_px=1.5, data_points=20, prior=2e-5, synergy=3e-4,
                 crossing=1e-2, collision=30.0, occlusion=0.02)


def make_problem(frame, **kw):
    return plain_problem(frame, **{**ALL_TERMS, **kw})


def off_pose(p):
    """p with the index and middle curled more, fingers crossed, the thumb pressed into the
    palm and the palm shifted: every term of the objective is on."""
    q = p.copy()
    q[0] += 0.004
    q[dofs.PARAM_INDEX["index_pip_flex"]] += 0.15
    q[dofs.PARAM_INDEX["middle_mcp_flex"]] += 0.1
    q[dofs.PARAM_INDEX["middle_mcp_abd"]] = 0.2
    q[dofs.PARAM_INDEX["ring_mcp_abd"]] = -0.2
    q[dofs.PARAM_INDEX["thumb_tm_flex"]] = 0.6
    q[dofs.PARAM_INDEX["thumb_tm_abd"]] = -0.1
    return dofs.constrain(q)


def test_gauss_newton_system_is_the_objective_on_the_same_points(frame):
    """On this iteration's sample set and weights 1, the system's value and gradient are
    `evaluate`'s, and H v is its Gauss-Newton product, with the priors, crossing and
    collision terms all contributing."""
    prob, p = make_problem(frame)
    q = off_pose(p)
    prob.update_visibility(q)
    prob.resample(1)
    assert prob.collision.linear is not None and len(prob.corr_idx) == 20
    v = np.random.default_rng(0).normal(size=26) * 1e-2
    e, g, hv = prob.evaluate(q, v)
    value, g2, h = prob.gauss_newton_system(q, prob.idx)
    assert value == pytest.approx(e, rel=1e-9)
    np.testing.assert_allclose(g2, g, rtol=1e-8, atol=1e-12 * np.abs(g).max())
    np.testing.assert_allclose(h @ v, hv, rtol=1e-8, atol=1e-10 * np.abs(hv).max())
    np.testing.assert_allclose(h, h.T, atol=1e-12 * np.abs(h).max())
    assert np.all(np.linalg.eigvalsh(h) > -1e-9 * np.abs(h).max())
    # the weights scale the data terms only
    value_w, _, _ = prob.gauss_newton_system(q, prob.idx, 2.0, 2.0, with_matrix=False)
    plain, _ = make_problem(frame, prior=0.0, synergy=0.0, crossing=0.0, collision=0.0)
    plain.update_visibility(q)
    plain._set_pairs(prob.corr_idx, prob.corr_target)
    data_only, _, _ = plain.gauss_newton_system(q, prob.idx, with_matrix=False)
    assert value_w - value == pytest.approx(data_only, rel=1e-9)


def test_frozen_parameters_get_no_gradient_and_stay(frame):
    prob, p = make_problem(frame)
    q = off_pose(p)
    prob.active = np.arange(26) < 6
    prob.update_visibility(q)
    _, g, h = prob.gauss_newton_system(q, np.flatnonzero(prob.sampler.visible))
    assert np.all(g[6:] == 0) and np.all(h[6:] == 0) and np.all(h[:, 6:] == 0)
    out = polish(prob, q, 3)
    np.testing.assert_array_equal(out[6:], q[6:])
    assert np.abs(out[:6] - q[:6]).max() > 0


def test_polish_brings_a_perturbed_pose_back_towards_the_truth(frame):
    """A noise-free frame, the pose off by a few mm and degrees: a polish (its visibility
    and data pairs fixed at the start) lowers the objective and takes the keypoints part of
    the way back; polishes one after the other (each with fresh visibility and pairs) take
    them nearly all the way."""
    prob, p = make_problem(frame, collision=0.0, crossing=0.0)
    model = prob.model
    q = p.copy()
    q[:3] += [0.003, -0.002, 0.004]
    q[dofs.PARAM_INDEX["index_mcp_flex"]] += np.deg2rad(6)
    q[dofs.PARAM_INDEX["middle_pip_flex"]] += np.deg2rad(8)
    q[3] += np.deg2rad(3)
    truth = kinematics.keypoints(model, p)

    def error(x):
        return float(np.linalg.norm(kinematics.keypoints(model, x) - truth, axis=1).mean())

    out = polish(prob, q, 3)
    assert error(out) < 0.75 * error(q)
    idx = np.flatnonzero(prob.sampler.visible)
    idx = idx[::max(1, -(-len(idx) // 150))]
    before = prob.gauss_newton_system(q, idx, with_matrix=False)[0]
    after = prob.gauss_newton_system(out, idx, with_matrix=False)[0]
    assert after < before
    for _ in range(3):
        out = polish(prob, out, 3)
    assert error(out) < 0.3 * error(q)
    assert np.array_equal(polish(prob, q, 0), q)


def test_the_thumb_is_held(frame):
    """The thumb, mostly hidden seen from the back, curled into the palm's shadow when
    finished with the rest: its parameters stay as given, the long fingers' do not."""
    prob, p = make_problem(frame)
    q = off_pose(p)
    out = polish(prob, q, 2)
    thumb = dofs.digit_params("thumb")
    np.testing.assert_array_equal(out[thumb], q[thumb])
    assert np.abs(np.delete(out - q, thumb)[6:]).max() > 0
    assert prob.active is None                     # the problem's own setting is put back
