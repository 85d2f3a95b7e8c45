"""The bake's bpy-free maths (smd_handcap/bake/, io/result_record.py): rotation modes and
their continuity, Blender's pose chain inverted, retargeting, key reduction, result records."""
import numpy as np
import pytest

from smd_handcap.bake import channels, keys, retarget, rotations
from smd_handcap.model import dofs, kinematics
from smd_handcap.model.default_hand import default_hand


def _random_rotations(n, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    return rotations.matrices_from_quaternions(q)


@pytest.mark.parametrize("order", rotations.EULER_ORDERS)
def test_euler_round_trip_every_order(order):
    r = _random_rotations(50, seed=1)
    e = rotations.euler_from_matrices(r, order)
    np.testing.assert_allclose(rotations.matrices_from_euler(e, order), r, atol=1e-12)


def test_euler_filter_is_continuous_and_keeps_the_rotations():
    t = np.linspace(0, 4 * np.pi, 80)                      # two turns about z, tilted
    r = np.array([rotations.matrices_from_euler(np.array([0.3, 0.2, a]), "XYZ") for a in t])
    raw = rotations.euler_from_matrices(r, "XYZ")
    assert np.abs(np.diff(raw, axis=0)).max() > 6.0         # atan2 wraps at ±π
    f = rotations.euler_filter(raw, "XYZ")
    assert np.abs(np.diff(f, axis=0)).max() < 0.2
    np.testing.assert_allclose(rotations.matrices_from_euler(f, "XYZ"), r, atol=1e-12)
    assert f[-1, 2] == pytest.approx(4 * np.pi, abs=1e-9)


def test_quaternions_round_trip_and_stay_continuous():
    r = _random_rotations(30, seed=2)
    q = rotations.continuous_quaternions(rotations.quaternions_from_matrices(r))
    np.testing.assert_allclose(rotations.matrices_from_quaternions(q), r, atol=1e-12)
    assert np.all(np.sum(q[1:] * q[:-1], axis=1) >= 0)


def _chain_skeleton():
    """A 3-bone chain with arbitrary rest frames, armature space."""
    r = _random_rotations(3, seed=3)
    rest = {}
    for i, n in enumerate(("a", "b", "c")):
        m = np.eye(4)
        m[:3, :3] = r[i]
        m[:3, 3] = [0.1 * i, 0.05 * i, 0.0]
        rest[n] = m
    return channels.Skeleton(["a", "b", "c"], {"a": None, "b": "a", "c": "b"}, rest,
                             {"a": "QUATERNION", "b": "XYZ", "c": "AXIS_ANGLE"})


def test_basis_from_targets_inverts_blenders_pose_chain():
    skel = _chain_skeleton()
    rng = np.random.default_rng(4)
    basis = {}
    for n in skel.names:
        m = np.tile(np.eye(4), (5, 1, 1))
        m[:, :3, :3] = _random_rotations(5, seed=int(rng.integers(100)))
        m[:, :3, 3] = rng.normal(0, 0.01, (5, 3))
        basis[n] = m
    pose = {}
    for n in skel.names:                                    # Blender's forward chain
        p = skel.parents[n]
        chain = skel.rest[n] if p is None else pose[p] @ np.linalg.inv(skel.rest[p]) @ skel.rest[n]
        pose[n] = chain @ basis[n]
    got = channels.basis_from_targets(skel, pose)
    for n in skel.names:
        np.testing.assert_allclose(got[n], basis[n], atol=1e-10)
        ch = channels.channels_from_basis(got[n], skel.rotation_mode[n])
        rot_prop = [k for k in ch if k.startswith("rotation")][0]
        np.testing.assert_allclose(channels.rotation_matrices(ch[rot_prop], skel.rotation_mode[n]),
                                   basis[n][:, :3, :3], atol=1e-10)


def test_followers_move_rigidly_with_their_bone():
    skel = _chain_skeleton()
    skel.parents["c"] = None                                 # a flat rig's bone
    target = np.tile(np.eye(4), (2, 1, 1))
    target[:, :3, :3] = _random_rotations(2, seed=6)
    pose = channels.poses_from_targets(skel, {"a": target}, {"c": "a"}, 2)
    np.testing.assert_allclose(np.linalg.inv(pose["a"]) @ pose["c"],
                               np.broadcast_to(np.linalg.inv(skel.rest["a"]) @ skel.rest["c"], (2, 4, 4)),
                               atol=1e-12)


def test_only_moving_channels():
    assert not channels.moving("scale", np.ones((5, 3))).any()
    assert channels.moving("location", np.c_[np.zeros(5), np.linspace(0, 1, 5), np.zeros(5)]).tolist() == \
        [False, True, False]
    assert channels.moving("rotation_quaternion", np.tile([1.0, 0.1, 0, 0], (5, 1))).all()


def test_key_reduction_keeps_the_ends_and_the_bound():
    n = 120
    t = np.linspace(0, 1, n)
    values = np.c_[np.sin(6 * t), np.cos(3 * t), t ** 2]
    err_of = lambda k: 1000 * np.abs(keys.interpolate(k, values, n) - values).max(axis=1)  # noqa: E731
    k = keys.reduce_frames(err_of, n, tol=20.0)
    assert k[0] == 0 and k[-1] == n - 1 and len(k) < n / 4
    assert err_of(k).max() <= 20.0
    assert len(keys.reduce_frames(err_of, n, tol=0.0)) == n


def test_bone_error_is_the_fingertip_displacement():
    q = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
    a = 0.1                                                  # 0.1 rad at the middle frame
    q[1] = [np.cos(a / 2), np.sin(a / 2), 0, 0]
    err = keys.bone_error({"rotation_quaternion": q}, "QUATERNION", lever=0.05)(np.array([0, 2]))
    assert err[1] == pytest.approx(1000 * 0.05 * 2 * np.sin(a / 2), rel=1e-6)


def test_retarget_onto_the_same_skeleton_reproduces_the_fingers():
    """The built-in hand retargeted onto its own skeleton (turned and moved in armature
    space): every finger bone's orientation relative to the palm is the model's."""
    from smd_handcap.synth.takes import motion_params
    model = default_hand("right")
    params = motion_params("grasp", 6)
    turn = np.eye(4)
    turn[:3, :3] = _random_rotations(1, seed=9)[0]
    turn[:3, 3] = [0.3, -0.2, 1.0]
    mapping = {b: b for b in model.bone_names}
    rest = {b: turn @ model.bone_rest[i] for i, b in enumerate(model.bone_names)}
    heads = {b: m[:3, 3] for b, m in rest.items()}
    t = retarget.retarget_targets(model, params, mapping, rest, heads)
    g = kinematics.pose_bones(model, params)
    for i, b in enumerate(model.bone_names[1:], start=1):
        want = np.swapaxes(g[:, 0, :3, :3], -1, -2) @ g[:, i, :3, :3]       # in the posed palm
        got = np.swapaxes(rest["palm"][:3, :3], -1, -2)[None] @ t[b][:, :3, :3]
        np.testing.assert_allclose(got, model.bone_rest[0, :3, :3].T[None] @ model.bone_rest[0, :3, :3][None]
                                   @ want, atol=1e-9, err_msg=b)
    rel = retarget.palm_rotation_relative(model, params, mapping, rest, heads)
    np.testing.assert_allclose(rel[0], np.eye(3), atol=1e-12)
    p = g[:, 0, :3, :3]
    r0 = model.bone_rest[0, :3, :3]
    np.testing.assert_allclose(rel, (r0.T @ r0)[None] @ np.swapaxes(p[0:1], -1, -2) @ p, atol=1e-9)


def test_result_record_round_trip_and_take_side(tmp_path):
    from smd_handcap.io import result_record as rr
    n = 4
    rng = np.random.default_rng(0)
    rec = rr.make_record("/takes/wave/", [3, 4, 5, 6], rng.normal(size=(n, dofs.N_PARAMS)),
                         rng.normal(size=(n, 21, 3)), [0, 1, 0, 0], [1.0] * n, [0.1] * n,
                         np.eye(4), [1.0, 1.1, 1.0, 0.9], frame_offset=3, side="left",
                         mode="RETARGET")
    res = rr.read_record(rec)
    assert res["take_name"] == "wave" and res["side"] == "left" and res["mode"] == "RETARGET"
    path = rr.save_record_npz(res, tmp_path / "r.npz")
    back = rr.result_from_npz(path, np.eye(4), frame_offset=3)
    np.testing.assert_array_equal(back["frames"], res["frames"])
    np.testing.assert_allclose(back["params"], res["params"])
    assert back["side"] == "left" and back["lost"].tolist() == [False, True, False, False]
    take = tmp_path / "take"
    take.mkdir()
    assert rr.take_side(take) is None
    (take / "intrinsics.json").write_text('{"side": "Left"}')
    assert rr.take_side(take) == "left"
