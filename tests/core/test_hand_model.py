import numpy as np
import pytest

from smd_handcap.model import dofs
from smd_handcap.model import kinematics as K
from smd_handcap.model.default_hand import default_hand
from smd_handcap.model.hand_model import HandModel, ModelError
from smd_handcap.model.surface_nets import signed_volume


@pytest.fixture(scope="module", params=["right", "left"])
def model(request):
    return default_hand(request.param)


def random_pose(rng, scale=0.6):
    lo = np.where(np.isfinite(dofs.LOWER), dofs.LOWER, -1.0)
    hi = np.where(np.isfinite(dofs.UPPER), dofs.UPPER, 1.0)
    p = lo + (hi - lo) * rng.uniform(0.5 - scale / 2, 0.5 + scale / 2, dofs.N_PARAMS)
    p[:3] = [0.02, -0.01, 0.45]
    return p


def test_default_hand_mesh_is_closed_and_sized_like_a_hand(model):
    edges = np.sort(model.triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    # watertight: no boundary edge; surface nets may leave a rare non-manifold edge (4 faces)
    assert np.all(counts % 2 == 0), "every edge must be shared by an even number of triangles"
    assert np.mean(counts == 2) > 0.999
    assert signed_volume(model.vertices, model.triangles) > 0       # faces point outwards
    assert 2000 < len(model.vertices) < 10000
    extent = model.vertices.max(0) - model.vertices.min(0)
    assert 0.18 < extent[1] < 0.22 and 0.07 < extent[0] < 0.13     # length, breadth (m)


def test_weights_have_at_most_three_influences_and_sum_to_one(model):
    nonzero = (model.skin_weights > 0).sum(1)
    assert nonzero.max() <= 3
    np.testing.assert_allclose(model.skin_weights.sum(1), 1.0, atol=1e-9)
    # every bone moves some skin
    assert set(np.unique(model.skin_bones[model.skin_weights > 0.5])) == set(range(model.n_bones))


def test_rest_pose_faces_the_camera(model):
    p = np.zeros(26)
    p[2] = 0.5
    kp = K.keypoints(model, p)
    names = dofs.KEYPOINT_NAMES
    assert kp[names.index("middle_tip"), 1] < kp[0, 1] - 0.15          # fingers up (−y)
    thumb_x = kp[names.index("thumb_tip"), 0] - kp[0, 0]
    assert thumb_x > 0.03 if model.side == "right" else thumb_x < -0.03   # palm to camera
    np.testing.assert_allclose(kp[0], [0, 0, 0.5], atol=1e-12)


def test_point_jacobian_matches_finite_differences(model):
    rng = np.random.default_rng(1)
    p = random_pose(rng)
    idx = rng.choice(len(model.vertices), 60, replace=False)
    w = K.plan(model).dense_weights[idx]
    x, jac = K.skin_points_with_jacobian(model, p, model.vertices[idx], w)
    np.testing.assert_allclose(x, K.skin(model, p)[idx], atol=1e-12)
    h = 1e-6
    for j in range(26):
        dp = np.zeros(26)
        dp[j] = h
        fd = (K.skin_points(model, p + dp, model.vertices[idx], w)
              - K.skin_points(model, p - dp, model.vertices[idx], w)) / (2 * h)
        np.testing.assert_allclose(jac[:, :, j], fd, atol=1e-7, err_msg=dofs.PARAM_NAMES[j])


def test_dip_follows_two_thirds_of_pip(model):
    p = np.zeros(26)
    p[dofs.PARAM_INDEX["index_pip_flex"]] = 0.9
    local = K.local_rotations(model, p)
    angle = lambda r: np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))
    pip, dip = (local[dofs.BONE_INDEX[b]] for b in ("index2", "index3"))
    assert angle(pip) == pytest.approx(0.9)
    assert angle(dip) == pytest.approx(0.6)


def test_flexion_curls_towards_the_palm(model):
    p = np.zeros(26)
    p[2] = 0.5
    bent = p.copy()
    for f in dofs.FINGERS:
        bent[dofs.PARAM_INDEX[f"{f}_mcp_flex"]] = 1.2
        bent[dofs.PARAM_INDEX[f"{f}_pip_flex"]] = 1.2
    tip = dofs.KEYPOINT_NAMES.index("middle_tip")
    # palm faces the camera (−z): flexed fingertips come towards it
    assert K.keypoints(model, bent)[tip, 2] < K.keypoints(model, p)[tip, 2] - 0.04


def test_batched_pose_equals_single(model):
    rng = np.random.default_rng(2)
    ps = np.stack([random_pose(rng) for _ in range(4)])
    batch = K.keypoints(model, ps)
    for i in range(4):
        np.testing.assert_allclose(batch[i], K.keypoints(model, ps[i]), atol=1e-12)


def test_fit_to_keypoints_recovers_pose(model):
    rng = np.random.default_rng(3)
    p = random_pose(rng, 0.4)
    p[3:6] = [0.4, -0.3, 0.8]
    fit = K.fit_to_keypoints(model, K.keypoints(model, p))
    err = np.linalg.norm(K.keypoints(model, fit) - K.keypoints(model, p), axis=1)
    assert err.max() < 1e-3


def test_fit_to_keypoints_rejects_nan(model):
    kp = np.zeros((21, 3))
    kp[4, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        K.fit_to_keypoints(model, kp)


def test_scaled_model_scales_keypoints_about_the_wrist(model):
    p = np.zeros(26)
    p[2] = 0.5
    big = model.scaled(1.1)
    d0 = K.keypoints(model, p) - K.keypoints(model, p)[0]
    d1 = K.keypoints(big, p) - K.keypoints(big, p)[0]
    np.testing.assert_allclose(d1, 1.1 * d0, atol=1e-12)
    longer = model.scaled(1.0, {"index": 1.2})
    tip, mcp = dofs.KEYPOINT_NAMES.index("index_tip"), dofs.KEYPOINT_NAMES.index("index_mcp")
    k0, k1 = K.keypoints(model, p), K.keypoints(longer, p)
    assert np.linalg.norm(k1[tip] - k1[mcp]) == pytest.approx(1.2 * np.linalg.norm(k0[tip] - k0[mcp]))
    np.testing.assert_allclose(k1[dofs.KEYPOINT_NAMES.index("ring_tip")], k0[dofs.KEYPOINT_NAMES.index("ring_tip")])


def test_save_load_round_trip(model, tmp_path):
    model.save(tmp_path / "m.npz")
    back = HandModel.load(tmp_path / "m.npz")
    np.testing.assert_array_equal(back.vertices, model.vertices)
    assert back.side == model.side and back.bone_names == model.bone_names


def test_validate_names_the_problem(model):
    from dataclasses import replace
    bad = replace(model, skin_weights=model.skin_weights * 0.5)
    with pytest.raises(ModelError, match="sum to"):
        bad.validate()


def test_single_pose_fast_path_matches_the_batched_kinematics():
    """The tracker's one-pose path (_forward_single, jacobian_rows) and the batched one
    (pose_bones, used for particles and baking) are separate code: they must agree."""
    model = default_hand()
    rng = np.random.default_rng(3)
    for _ in range(3):
        p = dofs.constrain(rng.normal(0, 0.5, dofs.N_PARAMS) + np.r_[0, 0, 0.5, np.zeros(23)])
        g_single = K._forward_single(model, p)[0]
        g_batch = K.pose_bones(model, p[None])[0]
        np.testing.assert_allclose(g_single, g_batch, atol=1e-12)
        np.testing.assert_allclose(K.keypoints(model, p), K.keypoints(model, p[None])[0], atol=1e-12)


def test_fast_path_results_are_new_arrays_and_lagged_rows_match(model):
    """jacobian_rows and _forward_single write their products in place (out=) into arrays
    of their own: a later call must not change what an earlier one returned (the
    objective keeps its last full rows), and lagged rows differ from full ones only in
    the joint-parameter blocks they reuse."""
    rng = np.random.default_rng(5)
    p, q = random_pose(rng), random_pose(rng)
    rows_p = K.jacobian_rows(model, p)
    kept = rows_p.copy()
    fwd_p = [x.copy() for x in K._forward_single(model, p)]
    rows_q = K.jacobian_rows(model, q)
    lagged = K.jacobian_rows(model, q, rows_p)
    K._forward_single(model, q)
    assert np.array_equal(rows_p, kept)
    assert all(np.array_equal(x, y) for x, y in zip(K._forward_single(model, p), fwd_p))
    assert np.array_equal(lagged[:21], rows_q[:21])
    assert np.array_equal(lagged[21:], rows_p[21:])
    np.testing.assert_array_equal(K.skinning_from_rows(rows_q), K.skinning_matrices(model, q))
