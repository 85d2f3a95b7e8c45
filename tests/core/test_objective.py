"""The depth objective: gradient and Gauss-Newton product against finite differences on a
real rendered frame, the paper's background rule, and the robust/data terms' switches."""
import numpy as np
import pytest

from smd_handcap.depth.observation import make_observation
from smd_handcap.fit.objective import residuals
from smd_handcap.model import dofs, kinematics
from tests.core.support import make_problem


@pytest.mark.parametrize("front", [None, 0.01])
def test_gradient_is_the_derivative_with_correspondences_held(frame, front):
    """Eq. 9: g = Jᵀ r with the observed point x_c held fixed (ICP-style). Check against
    central differences of E = ½ Σ |r|² with the tangent planes / background targets frozen
    at p, and that g is a descent direction of the real objective. With `background_front`
    the hand is moved nearer the camera so that points off the silhouette are pulled back in
    depth too (their target's z frozen as well)."""
    prob, p = make_problem(frame, robust=None, edge_px=0.0, data_points=0, background_front=front)
    p = p.copy()
    p[dofs.PARAM_INDEX["index_pip_flex"]] += 0.1
    p[0] += 0.004
    if front is not None:
        p[2] -= 0.03
    prob.update_visibility(p)
    prob.resample(1)
    e, g, _ = prob.evaluate(p)
    assert e == pytest.approx(prob.values(p[None])[0], rel=1e-9)
    rest, w = prob.pool.rest[prob.idx], prob.pool.weights[prob.idx]
    x0 = kinematics.skin_points(prob.model, p, rest, w)
    r0, matched, n = residuals(prob.obs, x0, front=front)
    target = x0 - r0                     # plane foot point / background target, frozen
    pulled = ~matched & (r0[:, 2] != 0)  # background points pulled back in depth
    assert pulled.any() == (front is not None)

    def frozen(q):
        x = kinematics.skin_points(prob.model, q, rest, w)
        d = x - target
        background = d * np.where(pulled[:, None], 1.0, [1.0, 1.0, 0.0])
        r = np.where(matched[:, None], n * np.sum(n * d, -1, keepdims=True), background)
        return 0.5 * np.sum(r * r)

    h = 1e-6
    for j in range(26):
        dp = np.zeros(26)
        dp[j] = h
        fd = (frozen(p + dp) - frozen(p - dp)) / (2 * h)
        assert g[j] == pytest.approx(fd, rel=1e-4, abs=1e-9), dofs.PARAM_NAMES[j]
    step = 1e-4 * g / np.abs(g).max()
    assert prob.values((p - step)[None])[0] < e


@pytest.mark.parametrize("front", [None, 0.01])
def test_gauss_newton_product_is_symmetric_positive(frame, front):
    prob, p = make_problem(frame, robust=None, background_front=front)
    p = p.copy()
    p[2] -= 0.03                          # nearer the camera: background points pulled in depth too
    prob.update_visibility(p)
    prob.resample(1)
    rng = np.random.default_rng(0)
    u, w = rng.normal(size=(2, 26))
    _, _, hu = prob.evaluate(p, u)
    _, _, hw = prob.evaluate(p, w)
    assert u @ hw == pytest.approx(w @ hu, rel=1e-9)      # H symmetric
    assert u @ hu > 0                                      # Gauss-Newton: positive semi-definite
    # the product is the Gauss-Newton matrix's (the one polish.py builds row by row)
    _, _, h = prob.gauss_newton_system(p, prob.idx)
    assert h @ u == pytest.approx(hu, rel=1e-6, abs=1e-12)


def test_true_pose_is_near_zero_residual(frame):
    prob, p = make_problem(frame, robust=None, data_points=0)
    prob.update_visibility(p)
    fit = prob.fit_report(p)
    assert fit.rms < 0.002 and fit.coverage > 0.9 and fit.explained > 0.9
    shifted = p.copy()
    shifted[2] += 0.02
    assert prob.fit_report(shifted).rms > 5 * fit.rms


def test_coverage_forgives_a_rim_the_sensor_lost(frame):
    """A sensor loses a hand's rim (grazing skin, flying pixels taken out): the true pose on
    a frame with its silhouette eroded by 1 px is still on the hand by `coverage_px`, not
    without it; a pose 2 cm to the side is off it either way."""
    import cv2
    model, intr, p, depth = frame
    inner = cv2.erode((depth > 0).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    eroded = (model, intr, p, np.where(inner, depth, 0.0))
    strict, _ = make_problem(eroded, robust=None, data_points=0, coverage_px=0.0)
    kind, _ = make_problem(eroded, robust=None, data_points=0, coverage_px=2.5)
    for prob in (strict, kind):
        prob.update_visibility(p)
    assert kind.fit_report(p).coverage > max(0.95, strict.fit_report(p).coverage + 0.05)
    aside = p.copy()
    aside[0] += 0.02
    assert kind.fit_report(aside).coverage < 0.8


def test_background_points_get_no_depth_match(frame):
    """§3.2: a point over background is pulled to the nearest pixel with depth, r_z = 0."""
    model, intr, p, depth = frame
    obs = make_observation(depth, depth > 0, intr)
    far = np.array([[0.3, 0.0, 0.5]])                 # far to the right of the hand
    r, matched, _ = residuals(obs, far)
    assert not matched[0]
    assert r[0, 2] == 0.0 and r[0, 0] > 0.1            # pulled left, towards the hand


def test_background_points_in_front_of_the_data_are_pulled_back_in_depth(frame):
    """`background_front`: a point off the silhouette more than `front` nearer the camera
    than the nearest pixel with depth is pulled back to that depth less `front` (a digit
    that overhangs the data cannot curl towards the camera for free); one nearer by less,
    or behind it, keeps the paper's r_z = 0, and so does every point without the option."""
    model, intr, p, depth = frame
    obs = make_observation(depth, depth > 0, intr)
    v, u = np.argwhere(depth > 0)[np.argmax(np.argwhere(depth > 0)[:, 1])]   # the rightmost hand pixel
    ray = np.array([(u + 4 - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, 1.0])   # 4 px beyond it
    z = depth[v, u]
    pts = ray * (z + np.array([[-0.03], [-0.005], [0.03]]))      # 3 cm and 5 mm nearer, 3 cm behind
    r, matched, _ = residuals(obs, pts, front=0.01)
    plain, _, _ = residuals(obs, pts)
    assert not matched.any()
    assert r[0, 2] == pytest.approx(-0.02, abs=2e-3)            # back to 1 cm in front of the data
    assert r[1, 2] == 0.0 and r[2, 2] == 0.0 and np.all(plain[:, 2] == 0.0)
    assert np.allclose(r[:, :2], plain[:, :2])                   # the lateral pull as before


def test_frozen_parameters_get_no_gradient(frame):
    prob, p = make_problem(frame)
    prob.update_visibility(p)
    prob.active = np.arange(26) < 6
    _, g, hv = prob.evaluate(p + 0.01, np.ones(26))
    assert np.all(g[6:] == 0) and np.all(hv[6:] == 0) and np.any(g[:6] != 0)


def test_points_far_behind_the_observed_surface_count_as_hidden(frame):
    """A model point well behind the data (hidden there by something nearer) is not pulled
    with `occlusion`; one in front of it, or only slightly behind, still is."""
    model, intr, p, depth = frame
    obs = make_observation(depth, depth > 0, intr)
    v, u = np.argwhere(depth > 0)[len(np.argwhere(depth > 0)) // 2]
    ray = np.array([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, 1.0])
    pts = ray * (depth[v, u] + np.array([[-0.01], [0.005], [0.04]]))   # in front, behind 5 mm, 4 cm
    r_plain, _, _ = residuals(obs, pts)
    r, matched, n = residuals(obs, pts, occlusion=0.02)
    assert matched.all()
    assert np.abs(r_plain).max(1).min() > 1e-3                 # all three pulled without it
    assert np.allclose(r[:2], r_plain[:2]) and np.all(r[2] == 0) and np.all(n[2] == 0)
    prob, _ = make_problem(frame, occlusion=0.02)
    palm = prob.pool.part == dofs.BONE_INDEX["palm"]
    thresholds = prob.occlusion_of(np.arange(len(palm)))
    assert np.all(np.isinf(thresholds[palm])) and np.all(thresholds[~palm] == 0.02)
    assert make_problem(frame)[0].occlusion_of(np.arange(3)) is None


def test_crossing_fingers_cost_and_are_pushed_apart(frame):
    """Adjacent fingers swung past each other (middle abducted beyond the ring) add a
    one-sided cost whose gradient spreads them back; side by side they cost nothing."""
    prob, p = make_problem(frame, crossing=1e-2, data_points=0)
    plain, _ = make_problem(frame, data_points=0)
    for pr in (prob, plain):
        pr.update_visibility(p)
        pr.resample(1)
        pr.rng = np.random.default_rng(0)
    q = p.copy()
    mid, ring = dofs.PARAM_INDEX["middle_mcp_abd"], dofs.PARAM_INDEX["ring_mcp_abd"]
    q[mid], q[ring] = np.deg2rad(12), 0.0
    e, g, hv = prob.evaluate(q, np.eye(26)[mid])
    e0, g0, hv0 = plain.evaluate(q, np.eye(26)[mid])
    excess = np.deg2rad(12) - np.deg2rad(3)
    assert e - e0 == pytest.approx(0.5 * 1e-2 * excess ** 2, rel=1e-9)
    assert g[mid] - g0[mid] == pytest.approx(1e-2 * excess) and g[ring] - g0[ring] == pytest.approx(-1e-2 * excess)
    assert hv[mid] - hv0[mid] == pytest.approx(1e-2)
    assert prob.values(q[None])[0] - plain.values(q[None])[0] == pytest.approx(e - e0, rel=1e-9)
    q[mid] = q[ring] = 0.0
    assert prob.values(q[None])[0] == pytest.approx(plain.values(q[None])[0], rel=1e-12)


def collision_excess(frame, q):
    """(problem with collision=30, E − E₀, g − g₀) at q against the same problem without
    it, both linearised at q and sampled alike."""
    prob, _ = make_problem(frame, collision=30.0, data_points=0)
    plain, _ = make_problem(frame, data_points=0)
    for pr in (prob, plain):
        pr.update_visibility(q)                                # linearised here
        pr.resample(1)
    e, g, _ = prob.evaluate(q, np.zeros(26))
    e0, g0, _ = plain.evaluate(q, np.zeros(26))
    assert prob.values(q[None])[0] - plain.values(q[None])[0] == pytest.approx(e - e0, rel=1e-6)
    return prob, e - e0, g - g0


def test_thumb_in_the_palm_costs_and_is_pushed_out(frame):
    """The thumb swung across and pressed into the palm (TM flexed, abduction below the
    palm plane) gets a penetration cost whose gradient, from the linear model of the
    visibility pass, lifts it back out; the true pose has none."""
    from smd_handcap.model.collision import capsules_of
    prob, p = make_problem(frame, collision=30.0, data_points=0)
    caps = capsules_of(prob.model)
    assert caps.penetration(kinematics.skinning_matrices(prob.model, p))[0].max() < 0
    q = p.copy()
    for name, value in (("thumb_tm_flex", 0.6), ("thumb_tm_abd", -0.1)):
        q[dofs.PARAM_INDEX[name]] = value                      # within the limits, ~1 cm inside
    pen = caps.penetration(kinematics.skinning_matrices(prob.model, q))[0]
    assert pen.max() > 0.005
    prob, de, dg = collision_excess(frame, q)
    assert prob.collision.linear is not None
    hit = np.maximum(pen, 0).ravel()
    assert de == pytest.approx(0.5 * 30.0 * float(hit @ hit), rel=1e-6)
    assert dg[dofs.PARAM_INDEX["thumb_tm_abd"]] < 0             # descent lifts the thumb out


def test_thumb_through_the_curled_fingers_costs_and_is_pushed_out(frame):
    """A fist whose thumb swings across into the curled fingers (the benchmark's grasp
    motion before it was fixed) is penetration the cost sees on the finger capsules."""
    from smd_handcap.model.collision import capsules_of
    prob, p = make_problem(frame, collision=30.0, data_points=0)
    caps = capsules_of(prob.model)
    q = p.copy()
    for f in dofs.FINGERS:
        q[dofs.PARAM_INDEX[f"{f}_mcp_flex"]] = 1.3
        q[dofs.PARAM_INDEX[f"{f}_pip_flex"]] = 1.45
    for name, value in (("thumb_tm_flex", 0.6), ("thumb_mcp_flex", 0.6), ("thumb_ip_flex", 0.7)):
        q[dofs.PARAM_INDEX[name]] = value
    pen = caps.penetration(kinematics.skinning_matrices(prob.model, q))[0]
    n_palm = int(np.sum(caps.capsule_bone == dofs.BONE_INDEX["palm"]))
    assert pen[:, n_palm:].max() > 0.005 and pen[:, :n_palm].max() < 0   # fingers, not palm
    _, de, dg = collision_excess(frame, q)
    hit = np.maximum(pen, 0).ravel()
    assert de == pytest.approx(0.5 * 30.0 * float(hit @ hit), rel=1e-6)
    step = q - 1e-3 * dg / np.linalg.norm(dg)                  # down the collision gradient
    assert caps.penetration(kinematics.skinning_matrices(prob.model, step))[0].max() < pen.max()


def test_lagged_jacobian_keeps_skinning_and_palm_exact(frame):
    """jacobian_every=2: every other evaluation reuses the joint blocks of the last full
    one; the skinned points, the residuals and the palm's six gradient entries stay exact,
    and the joint entries are those of the earlier pose's Jacobian."""
    lagged, p = make_problem(frame, jacobian_every=2, data_points=0)
    exact, _ = make_problem(frame, data_points=0)
    q = p.copy()
    q[dofs.PARAM_INDEX["index_pip_flex"]] += 0.2
    q[dofs.PARAM_INDEX["palm_rz"]] += 0.05
    for pr in (lagged, exact):
        pr.update_visibility(p)
        pr.resample(1)
        pr.evaluate(p)                                  # the first: full for both
    exact.idx = lagged.idx
    e_lag, g_lag, _ = lagged.evaluate(q)                # lagged joint blocks (from p)
    e, g, _ = exact.evaluate(q)
    assert e_lag == pytest.approx(e, rel=1e-12)
    assert np.allclose(g_lag[:6], g[:6], rtol=1e-9, atol=1e-12)
    assert not np.allclose(g_lag[6:], g[6:], rtol=1e-6)
    rows_p = kinematics.jacobian_rows(lagged.model, p)
    rows_q = kinematics.jacobian_rows(lagged.model, q, rows_p)
    assert np.array_equal(rows_q[21:], rows_p[21:])
    assert np.allclose(rows_q[:21], kinematics.jacobian_rows(lagged.model, q)[:21])
    e3, g3, _ = lagged.evaluate(q)                      # the third: full again
    assert np.allclose(g3, g, rtol=1e-9, atol=1e-12)


def test_visibility_pass_is_at_the_iterate_it_is_given(frame):
    # after a step the optimiser took back, the last pose evaluated is not the iterate:
    # the visibility pass (and the data pairs) must describe the iterate
    prob, p = make_problem(frame, data_points=20)
    away = p.copy()
    away[dofs.PARAM_INDEX["palm_rx"]] += 1.5          # the hand turned well away
    prob.update_visibility(p)
    at_p = prob.sampler.visible.copy()
    prob.evaluate(away)
    prob.resample(0, p)
    assert np.array_equal(prob.sampler.visible, at_p)
    prob.resample(0)                                  # none given: the last pose evaluated
    assert not np.array_equal(prob.sampler.visible, at_p)


def test_no_second_visibility_pass_at_the_same_pose(frame):
    # the tracker makes the first pass itself (from the segmentation's posed pool); the
    # solver's first resample at that pose must not pay for another (~1 ms a frame)
    prob, p = make_problem(frame, data_points=20)
    prob.update_visibility(p)
    pairs = prob.corr_idx
    prob.resample(0, p.copy())
    assert prob.corr_idx is pairs                     # no new data pairs drawn
    prob.resample(0, p + 0.01)
    assert prob.corr_idx is not pairs


def test_a_pass_with_more_pairs_or_another_size_is_not_the_problems_own(frame):
    # calibration and polish.py make their passes at p with 100-300 pairs or another hand
    # size: a solve that starts at p must still get its own 20 pairs at its own size
    from smd_handcap.fit.calibration import dense_visibility
    prob, p = make_problem(frame, data_points=20)
    dense_visibility(prob, p, pairs=100)
    assert len(prob.corr_idx) == 100
    prob.resample(0, p.copy())
    assert len(prob.corr_idx) == 20
    pairs = prob.corr_idx
    prob.scale = 1.05
    prob.resample(0, p.copy())
    assert prob.corr_idx is not pairs


def test_a_thumb_out_of_sight_is_held_where_it_was_last_seen(frame, monkeypatch):
    """While under THUMB_HOLD_SEEN of the thumb's points are visible, each thumb parameter
    costs ½ w (θ − θ_seen)² (value, gradient, H v, the Gauss-Newton system and its
    diagonal, the batch values); in sight, or with no pose to hold, nothing."""
    from smd_handcap.fit.terms import thumb_hold
    thumb = dofs.digit_params("thumb")
    w = 3e-3
    held, p = make_problem(frame, data_points=0, thumb_hold=w, hold_pose=frame[2].copy())
    plain, _ = make_problem(frame, data_points=0)
    nowhere, _ = make_problem(frame, data_points=0, thumb_hold=w)          # no pose: off
    q = p.copy()
    q[thumb] += np.deg2rad([5.0, -3.0, 20.0, 30.0])
    monkeypatch.setattr(thumb_hold, "THUMB_HOLD_SEEN", 1.01)          # the thumb counts as hidden
    for pr in (held, plain, nowhere):
        pr.update_visibility(q)
        pr.resample(1)
        pr.rng = np.random.default_rng(0)
    assert 0.0 < held.thumb_seen < 1.01
    np.testing.assert_array_equal(np.flatnonzero(held.hold.weights), thumb)
    d = q - p
    v = np.eye(26)[thumb[3]]
    e, g, hv = held.evaluate(q, v)
    e0, g0, hv0 = plain.evaluate(q, v)
    assert e - e0 == pytest.approx(0.5 * w * float(d[thumb] @ d[thumb]), rel=1e-9)
    np.testing.assert_allclose(g - g0, np.where(np.isin(np.arange(26), thumb), w * d, 0.0), atol=1e-15)
    assert hv - hv0 == pytest.approx(w * v)
    assert held.values(q[None])[0] - plain.values(q[None])[0] == pytest.approx(e - e0, rel=1e-9)
    idx = np.flatnonzero(held.sampler.visible)
    (a, _, ha), (b, _, hb) = held.gauss_newton_system(q, idx), plain.gauss_newton_system(q, idx)
    assert a - b == pytest.approx(e - e0, rel=1e-9)
    np.testing.assert_allclose(ha - hb, w * np.diag(np.isin(np.arange(26), thumb)), atol=1e-12)
    np.testing.assert_allclose(held.gn_diagonal(q) - plain.gn_diagonal(q),
                               w * np.isin(np.arange(26), thumb), atol=1e-12)
    assert nowhere.evaluate(q)[0] == pytest.approx(plain.evaluate(q)[0], rel=1e-12)
    monkeypatch.setattr(thumb_hold, "THUMB_HOLD_SEEN", 0.0)           # in sight: not held
    held.update_visibility(q)
    assert not held.hold.weights.any()


def test_rows_made_by_a_visibility_pass_are_the_evaluations_own(frame):
    """A pass at SMD's iterate makes that pose's Jacobian rows (`ahead`), and the next
    evaluation there reuses them, full or with lagged finger blocks: its value, gradient and
    Gauss-Newton product are exactly those it computes itself; rows made for another pose
    are not used."""
    model = frame[0]
    reuse, p = make_problem(frame, jacobian_every=2, data_points=20, collision=30.0)
    own, _ = make_problem(frame, jacobian_every=2, data_points=20, collision=30.0)
    q, r = p.copy(), p.copy()
    q[dofs.PARAM_INDEX["index_pip_flex"]] += 0.2
    r[dofs.PARAM_INDEX["palm_rz"]] += 0.05
    v = np.linspace(-1e-3, 1e-3, 26)
    for x in (p, q, r):            # the first evaluation full, then lagged, then full again
        reuse.update_visibility(x, ahead=True)
        assert reuse._rows_ahead is not None and reuse._rows_ahead[0] is x
        own.update_visibility(x)
        reuse.resample(1)
        own.idx = reuse.idx
        a, b = reuse.evaluate(x, v), own.evaluate(x, v)
        assert reuse._rows_ahead is None                 # used up
        assert a[0] == b[0] and np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])
    reuse.update_visibility(p, ahead=True)
    other = p.copy()
    other[0] += 0.01
    assert reuse._take_rows_ahead(other) is None
    assert reuse._take_rows_ahead(p) is None            # taken (and dropped) by the miss
    reuse.update_visibility(q, ahead=True)
    reuse.model = model.scaled(1.0, {"index": 1.05})      # another hand: not its rows
    assert reuse._take_rows_ahead(q) is None


def test_skinning_is_reused_only_at_its_own_pose(frame):
    prob, p = make_problem(frame, data_points=20)
    idx = np.flatnonzero(prob.update_visibility(p))
    prob.gauss_newton_system(p, idx, with_matrix=False)
    known = prob.skinning_at(p.copy())
    assert known is prob._skinned[1]
    np.testing.assert_array_equal(known, kinematics.skinning_matrices(prob.model, p))
    q = p.copy()
    q[3] += 0.1
    np.testing.assert_array_equal(prob.skinning_at(q), kinematics.skinning_matrices(prob.model, q))
