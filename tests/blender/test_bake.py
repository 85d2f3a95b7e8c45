"""Bake: a new layered action (Blender 5.0 slots/channelbags) whose evaluated pose reproduces
the params; never overwriting the user's actions."""
from importlib import import_module

import numpy as np
import pytest

from tests import blender_env


@pytest.fixture()
def rig(scene, ext):
    import bpy
    from mathutils import Euler, Matrix
    arm = blender_env.builtin_hand()
    # a rig and a camera that are not at the origin: the conversion must use both
    arm.matrix_world = Matrix.Translation((0.3, 1.2, -0.1)) @ Euler((0.2, -0.4, 1.1)).to_matrix().to_4x4()
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    scene.collection.objects.link(cam)
    cam.matrix_world = Matrix.Translation((-0.2, -0.5, 0.4)) @ Euler((1.4, 0.1, -0.3)).to_matrix().to_4x4()
    bpy.context.view_layer.update()
    rig_read = import_module(ext.__name__ + ".operators.rig_read")
    model = rig_read.read_rig(arm)
    return arm, cam, model


def _params(n, seed=0):
    from smd_handcap.model import dofs
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(dofs.LOWER), dofs.LOWER, -1.0)
    hi = np.where(np.isfinite(dofs.UPPER), dofs.UPPER, 1.0)
    p = rng.uniform(lo, hi, size=(n, dofs.N_PARAMS))
    p[:, :3] = rng.uniform([-0.1, -0.1, 0.4], [0.1, 0.1, 0.8], size=(n, 3))
    p[:, 3:6] = rng.uniform(-np.pi, np.pi, size=(n, 3))
    return p


def _camera_world(ext, cam):
    return import_module(ext.__name__ + ".operators.take_import").camera_to_world(cam)


def test_evaluated_pose_reproduces_params(ext, rig):
    import bpy

    from smd_handcap.model import kinematics
    bake = import_module(ext.__name__ + ".operators.bake")
    arm, cam, model = rig
    params = _params(6)
    frames = np.arange(10, 16)
    action = bake.bake_action(arm, model, params, frames, "take", camera_world=cam)
    want = kinematics.pose_bones(model, params)                      # (F,B,4,4) camera
    to_cam = np.linalg.inv(_camera_world(ext, cam))
    scene = bpy.context.scene
    for i, f in enumerate(frames):
        scene.frame_set(int(f))
        ev = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
        world = np.array(ev.matrix_world)
        for b, name in enumerate(model.bone_names):
            got = to_cam @ world @ np.array(ev.pose.bones[model.source_bones[name]].matrix)
            np.testing.assert_allclose(got, want[i, b], atol=1e-4, err_msg=f"frame {f} bone {name}")
    assert action.frame_range[:] == pytest.approx((10, 15))


def test_hand_scale_scales_the_rig_about_the_wrist(ext, rig):
    import bpy

    from smd_handcap.model import kinematics
    bake = import_module(ext.__name__ + ".operators.bake")
    arm, cam, model = rig
    params = _params(2, seed=3)
    bake.bake_action(arm, model, params, [1, 2], "scaled", camera_world=cam, hand_scale=[1.1, 0.9])
    to_cam = np.linalg.inv(_camera_world(ext, cam))
    for i, k in enumerate((1.1, 0.9)):
        bpy.context.scene.frame_set(i + 1)
        ev = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
        tip = kinematics.keypoints(model, params[i])[8]              # index tip
        want = params[i, :3] + k * (tip - params[i, :3])
        pb = ev.pose.bones[model.source_bones["index3"]]
        got = (to_cam @ np.array(ev.matrix_world) @ np.append(np.array(pb.tail), 1.0))[:3]
        np.testing.assert_allclose(got, want, atol=1e-4)


def test_layered_action_with_slot_and_channelbag(ext, rig):
    bake = import_module(ext.__name__ + ".operators.bake")
    arm, cam, model = rig
    action = bake.bake_action(arm, model, _params(4), [1, 2, 3, 4], "take", camera_world=cam)
    assert not hasattr(action, "fcurves") or len(getattr(action, "fcurves", [])) == 0
    assert len(action.slots) == 1 and action.slots[0].target_id_type == "OBJECT"
    ad = arm.animation_data
    assert ad.action == action and ad.action_slot == action.slots[0]
    bag = action.layers[0].strips[0].channelbag(action.slots[0])
    paths = {(fc.data_path, fc.array_index) for fc in bag.fcurves}
    # only the channels that move: the palm's location and rotation, the fingers' rotations
    # (connected bones: their location stays 0; no hand scale: every scale stays 1)
    for name in model.source_bones.values():
        for i in range(4):
            assert (f'pose.bones["{name}"].rotation_quaternion', i) in paths
        assert (f'pose.bones["{name}"].scale', 0) not in paths
    assert {("pose.bones[\"palm\"].location", i) for i in range(3)} <= paths
    assert len(bag.fcurves) == 3 + 16 * 4
    assert all(len(fc.keyframe_points) == 4 for fc in bag.fcurves)
    assert {g.name for g in bag.groups} == set(model.source_bones.values())


def test_quaternions_are_continuous(ext, rig):
    bake = import_module(ext.__name__ + ".operators.bake")
    arm, cam, model = rig
    params = np.repeat(_params(1, seed=5), 40, axis=0)
    params[:, 3] = np.linspace(0, 4 * np.pi, 40)                    # palm spins twice
    action = bake.bake_action(arm, model, params, np.arange(1, 41), "spin", camera_world=cam)
    bag = action.layers[0].strips[0].channelbag(action.slots[0])
    palm = model.source_bones["palm"]
    q = np.array([[bag.fcurves.find(f'pose.bones["{palm}"].rotation_quaternion', index=i)
                   .keyframe_points[k].co[1] for i in range(4)] for k in range(40)])
    assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0)


def test_existing_action_is_never_overwritten(ext, rig):
    import bpy
    bake = import_module(ext.__name__ + ".operators.bake")
    arm, cam, model = rig
    mine = bpy.data.actions.new("take")
    slot = mine.slots.new(id_type="OBJECT", name="mine")
    bag = mine.layers.new("L").strips.new(type="KEYFRAME").channelbag(slot, ensure=True)
    bag.fcurves.new("location", index=0).keyframe_points.insert(1, 42.0)
    arm.animation_data_create().action = mine
    new = bake.bake_action(arm, model, _params(2), [1, 2], "take", camera_world=cam)
    assert new != mine and new.name == "take.001"
    assert bpy.data.actions["take"] == mine and mine.use_fake_user
    fc = mine.layers[0].strips[0].channelbag(mine.slots[0]).fcurves[0]
    assert fc.data_path == "location" and fc.keyframe_points[0].co[1] == 42.0


def test_nla_strip_named_after_take(ext, rig):
    bake = import_module(ext.__name__ + ".operators.bake")
    arm, cam, model = rig
    action = bake.bake_action(arm, model, _params(3), [5, 6, 7], "act", camera_world=cam,
                              nla=True, nla_name="grasp_take")
    tracks = arm.animation_data.nla_tracks
    assert tracks[-1].name == "grasp_take"
    strip = tracks[-1].strips[0]
    assert strip.name == "grasp_take" and strip.action == action and strip.frame_start == 5


def test_bake_operator_uses_the_stored_result_and_is_undoable(ext, rig):
    import bpy
    solve = import_module(ext.__name__ + ".operators.solve")
    bake = import_module(ext.__name__ + ".operators.bake")
    arm, cam, model = rig
    assert {"REGISTER", "UNDO"} <= bake.SMDHAND_OT_bake.bl_options
    assert not bpy.ops.smd_handcap.bake.poll()                      # nothing solved yet
    p = _params(3)
    solve.store_result(arm, "/takes/wave", [1, 2, 3], p, np.zeros((3, 21, 3)), [0, 0, 0],
                       [1, 1, 1], [0.1] * 3, _camera_world(ext, cam))
    assert bpy.ops.smd_handcap.bake(smooth=False) == {"FINISHED"}
    assert arm.animation_data.action.name == "wave"


def test_smoothing_uses_the_core_adaptive_filter(ext, rig):
    from smd_handcap.track.filter import adaptive_filter
    bake = import_module(ext.__name__ + ".operators.bake")
    arm, cam, model = rig
    rng = np.random.default_rng(2)
    params = np.repeat(_params(1, seed=7), 30, axis=0) + rng.normal(0, 0.02, (30, 26))
    lost = np.zeros(30, bool)
    lost[12] = True
    smoothed, used = bake.smooth_params(params, lost, strength=1.0, fps=30.0)
    assert used
    np.testing.assert_allclose(smoothed, adaptive_filter(params, lost, strength=1.0, fps=30.0))
    assert np.abs(np.diff(smoothed[:, 6:], axis=0)).mean() < np.abs(np.diff(params[:, 6:], axis=0)).mean()
    raw = bake.bake_action(arm, model, params, np.arange(1, 31), "raw", camera_world=cam)
    smooth = bake.bake_action(arm, model, params, np.arange(1, 31), "smooth", camera_world=cam,
                              smooth=True, lost=lost, strength=1.0)
    def keys(action):
        bag = action.layers[0].strips[0].channelbag(action.slots[0])
        return np.array([[k.co[1] for k in fc.keyframe_points] for fc in bag.fcurves
                         if fc.data_path.startswith("pose.bones")])
    assert not np.allclose(keys(raw), keys(smooth), atol=1e-4)


@pytest.mark.parametrize("side", ["right", "left"])
def test_bake_onto_a_third_party_rig_moves_its_joints_with_the_model(ext, scene, webxr_hand, side):
    """The WebXR glTF hand (bones without parents, frames re-aimed by the reader): after the
    bake, every mapped rig bone's head sits where the model's bone head is at those params."""
    import bpy

    from smd_handcap.model import dofs, kinematics
    arm = webxr_hand(side)
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    scene.collection.objects.link(cam)
    bpy.context.view_layer.update()
    model = ext.operators.rig.read_rig(arm)
    rng = np.random.default_rng(5)
    params = np.zeros((3, dofs.N_PARAMS))
    params[:, :3] = [0.0, 0.02, 0.5]
    params[:, 3:6] = rng.uniform(-0.5, 0.5, size=(3, 3))
    for name in ("index_mcp_flex", "middle_pip_flex", "thumb_tm_abd", "little_mcp_abd"):
        j = dofs.PARAM_INDEX[name]
        params[:, j] = rng.uniform(dofs.LOWER[j], dofs.UPPER[j], 3)
    bake = import_module(ext.__name__ + ".operators.bake")
    bake.bake_action(arm, model, params, [1, 2, 3], "gltf", camera_world=cam)
    to_cam = np.linalg.inv(_camera_world(ext, cam))
    want = kinematics.pose_bones(model, params)[..., :3, 3]            # (F,B,3) bone heads
    for i in range(3):
        bpy.context.scene.frame_set(i + 1)
        ev = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
        world = np.array(ev.matrix_world)
        for b, name in enumerate(model.bone_names):
            head = np.append(np.array(ev.pose.bones[model.source_bones[name]].head), 1.0)
            got = (to_cam @ world @ head)[:3]
            np.testing.assert_allclose(got, want[i, b], atol=1e-4, err_msg=f"{side} frame {i} {name}")


def test_euler_rig_keeps_its_rotation_mode_with_continuous_curves(ext, rig):
    """A rig animated in Euler stays Euler: XYZ / ZXY curves, continuous (Euler filter)
    through a palm spinning twice, and the evaluated pose still the model's."""
    import bpy

    from smd_handcap.model import kinematics
    bake = import_module(ext.__name__ + ".operators.bake")
    arm, cam, model = rig
    for pb in arm.pose.bones:
        pb.rotation_mode = "ZXY" if pb.name == "palm" else "XYZ"
    params = np.repeat(_params(1, seed=5), 40, axis=0)
    params[:, 3] = np.linspace(0, 4 * np.pi, 40)
    frames = np.arange(1, 41)
    action = bake.bake_action(arm, model, params, frames, "euler", camera_world=cam)
    assert all(pb.rotation_mode == ("ZXY" if pb.name == "palm" else "XYZ") for pb in arm.pose.bones)
    bag = action.layers[0].strips[0].channelbag(action.slots[0])
    assert not any("quaternion" in fc.data_path for fc in bag.fcurves)
    e = np.array([[bag.fcurves.find('pose.bones["palm"].rotation_euler', index=i).keyframe_points[k].co[1]
                   for i in range(3)] for k in range(40)])
    # the curves are what Blender's own Euler compatibility gives, frame after frame
    from mathutils import Matrix
    prev = None
    for k in range(40):
        bpy.context.scene.frame_set(k + 1)
        basis = Matrix([list(r) for r in np.array(arm.pose.bones["palm"].matrix_basis)])
        eul = basis.to_3x3().to_euler("ZXY", prev) if prev is not None else \
            basis.to_3x3().to_euler("ZXY")
        if k == 0:
            eul = Matrix.Identity(3).to_euler("ZXY")
            eul[:] = e[0]                      # same start: compare the continuation
        np.testing.assert_allclose(e[k], np.array(eul), atol=1e-4, err_msg=f"frame {k + 1}")
        prev = eul
    want = kinematics.pose_bones(model, params)
    to_cam = np.linalg.inv(_camera_world(ext, cam))
    for i in (0, 17, 39):
        bpy.context.scene.frame_set(int(frames[i]))
        ev = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
        got = to_cam @ np.array(ev.matrix_world) @ np.array(ev.pose.bones["index3"].matrix)
        np.testing.assert_allclose(got, want[i, dofs_index("index3")], atol=1e-4)


def dofs_index(name):
    from smd_handcap.model import dofs
    return dofs.BONE_INDEX[name]


def test_key_reduction_stays_within_the_tolerance_at_the_fingertips(ext, rig):
    import bpy

    from smd_handcap.model import kinematics
    from smd_handcap.synth.takes import motion_params
    bake = import_module(ext.__name__ + ".operators.bake")
    arm, cam, model = rig
    params = motion_params("grasp", 90)
    frames = np.arange(1, 91)
    action = bake.bake_action(arm, model, params, frames, "reduced", camera_world=cam,
                              tolerance_mm=1.0)
    bag = action.layers[0].strips[0].channelbag(action.slots[0])
    n_keys = sum(len(fc.keyframe_points) for fc in bag.fcurves)
    assert n_keys < 0.5 * 90 * len(bag.fcurves)                     # far fewer keys
    kp = kinematics.keypoints(model, params)
    to_cam = np.linalg.inv(_camera_world(ext, cam))
    worst = 0.0
    for i, f in enumerate(frames):
        bpy.context.scene.frame_set(int(f))
        ev = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
        world = to_cam @ np.array(ev.matrix_world)
        for j, d in enumerate(("thumb", "index", "middle", "ring", "little")):
            tip = (world @ np.append(np.array(ev.pose.bones[f"{d}3"].tail), 1.0))[:3]
            worst = max(worst, 1000 * np.linalg.norm(tip - kp[i, 4 + 4 * j]))
    assert worst <= 1.0, f"{worst:.2f} mm"


def test_lost_frames_are_marked_on_a_property_curve(ext, rig):
    bake = import_module(ext.__name__ + ".operators.bake")
    arm, cam, model = rig
    lost = np.zeros(10, bool)
    lost[[3, 4, 8]] = True
    action = bake.bake_action(arm, model, _params(10), np.arange(1, 11), "lost",
                              camera_world=cam, lost=lost)
    bag = action.layers[0].strips[0].channelbag(action.slots[0])
    fc = bag.fcurves.find('["smd_handcap_lost"]')
    got = np.array([fc.evaluate(f) for f in range(1, 11)])
    np.testing.assert_array_equal(got > 0.5, lost)
    assert list(action["smd_handcap_lost_frames"]) == [4, 5, 9]


def test_a_renamed_bone_is_named_not_a_traceback(ext, rig):
    import bpy
    bake = import_module(ext.__name__ + ".operators.bake")
    solve = import_module(ext.__name__ + ".operators.solve")
    arm, cam, model = rig
    solve.store_result(arm, "/takes/wave", [1, 2], _params(2), np.zeros((2, 21, 3)), [0, 0],
                       [1, 1], [0.1] * 2, _camera_world(ext, cam), side="right")
    arm.data.bones["palm"].name = "Hand"
    with pytest.raises(ValueError, match="palm"):
        bake.bake_action(arm, model, _params(2), [1, 2], "x", camera_world=cam)
    with pytest.raises(RuntimeError, match="palm -> 'palm'"):     # reported, no traceback
        bpy.ops.smd_handcap.bake(smooth=False)


def test_handedness_mismatch_is_an_error_naming_both(ext, rig):
    import bpy
    solve = import_module(ext.__name__ + ".operators.solve")
    arm, cam, model = rig
    solve.store_result(arm, "/takes/left_wave", [1, 2], _params(2), np.zeros((2, 21, 3)),
                       [0, 0], [1, 1], [0.1] * 2, _camera_world(ext, cam), side="left")
    bake = import_module(ext.__name__ + ".operators.bake")
    with pytest.raises(bake.BakeError, match=r"left_wave.*left hand.*'Hand.R'.*right hand"):
        bake.bake_result(bpy.context, arm, solve.get_result(arm), smooth=False)
    assert arm.animation_data is None or arm.animation_data.action is None


def test_a_result_per_take(ext, rig):
    solve = import_module(ext.__name__ + ".operators.solve")
    arm, cam, model = rig
    cw = _camera_world(ext, cam)
    solve.store_result(arm, "/takes/one", [1, 2], _params(2), np.zeros((2, 21, 3)), [0, 0],
                       [1, 1], [0.1] * 2, cw, side="right")
    solve.store_result(arm, "/takes/two", [5, 6, 7], _params(3), np.zeros((3, 21, 3)), [0, 1, 0],
                       [1, 1, 1], [0.1] * 3, cw, side="right", frame_offset=5)
    assert solve.result_takes(arm) == ["two", "one"]
    assert list(solve.get_result(arm)["frames"]) == [5, 6, 7]
    assert list(solve.get_result(arm, "one")["frames"]) == [1, 2]
    solve.set_active_take(arm, "one")
    assert solve.get_result(arm)["take_name"] == "one"
    import bpy
    assert bpy.ops.smd_handcap.use_result(take="two") == {"FINISHED"}      # the panel's switch
    assert solve.get_result(arm)["take_name"] == "two"
    assert bpy.ops.smd_handcap.bake(smooth=False) == {"FINISHED"}
    assert arm.animation_data.action.name == "two"


def test_lowpass_smoothing_option(ext, rig):
    from smd_handcap.bake.smoothing import butterworth
    bake = import_module(ext.__name__ + ".operators.bake")
    rng = np.random.default_rng(4)
    params = np.repeat(_params(1, seed=8), 40, axis=0) + rng.normal(0, 0.02, (40, 26))
    params[:, :3] = params[0, :3]
    got, used = bake.smooth_params(params, None, strength=1.0, fps=30.0, method="BUTTERWORTH")
    assert used
    np.testing.assert_allclose(got[:, 6:], butterworth(params, np.zeros(40, bool))[:, 6:], atol=1e-12)
    with pytest.raises(ValueError, match="unknown smoothing"):
        bake.smooth_params(params, None, method="GAUSS")
