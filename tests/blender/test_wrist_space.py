"""The wrist's space per bake (issue 19): relative to its parent, in world space, in the space
of a named bone or object, or not keyed. A Mixamo-named body whose chest turns (its own
action) is retargeted each way; on the evaluated pose the hand frame (wrist, index, middle
and little bases) must follow the take in the chosen space, and the body's bones must be
as they were."""
from importlib import import_module

import numpy as np
import pytest

from tests.blender import rig_support

FRAMES = 12
# the OpenCV camera -> world: the camera 0.6 m in front, looking back at the body, tilted
_CAM = np.array([[1.0, 0.0, 0.0, 0.05], [0.0, 0.0, 1.0, -0.6], [0.0, -1.0, 0.0, 1.1], [0, 0, 0, 1]])
_CAM[:3, :3] = _CAM[:3, :3] @ np.array([[np.cos(0.3), 0, np.sin(0.3)], [0, 1, 0],
                                         [-np.sin(0.3), 0, np.cos(0.3)]])
_CHEST = "mixamorig:Spine"


def _body(ext):
    arm, names = rig_support.mixamo_body("right")
    rig_support.key_body(arm, _CHEST, frames=(1, FRAMES), angle=0.5)
    return arm, names


def _motion():
    from smd_handcap.synth.takes import motion_params
    return motion_params("grasp", FRAMES)


def _bake(ext, arm, params, wrist, reference=""):
    from smd_handcap.model.default_hand import default_hand
    bake = import_module(ext.__name__ + ".operators.bake")
    rc = import_module(ext.__name__ + ".operators.rig_control")
    model = default_hand("right")
    action = bake.bake_action(arm, model, params, np.arange(1, FRAMES + 1), "take",
                              camera_world=_CAM, mode="RETARGET",
                              mapping=rc.retarget_mapping(arm, "right"), nla=None, wrist=wrist,
                              wrist_reference=reference)
    return model, action


def _hand_frame(points: dict):
    from smd_handcap.bake.retarget import hand_frame
    return hand_frame(points["palm"], points["index1"], points["middle1"], points["little1"])


def _rig_hand_frames(scene, arm, names):
    """(F,3,3) the rig's evaluated hand frame in world space per baked frame."""
    mw = np.array(arm.matrix_world)
    out = []
    for f in range(1, FRAMES + 1):
        scene.frame_set(f)
        heads = rig_support.evaluated_heads(arm, names)
        out.append(_hand_frame({k: mw[:3, :3] @ heads[k][0] + mw[:3, 3] for k in
                                ("palm", "index1", "middle1", "little1")}))
    return np.array(out)


def _take_hand_frames(model, params):
    """(F,3,3) the take's hand frame in world space (through the camera)."""
    from smd_handcap.model import dofs, kinematics
    k = dofs.KEYPOINT_NAMES
    kp = kinematics.keypoints(model, params) @ _CAM[:3, :3].T + _CAM[:3, 3]
    return np.array([_hand_frame({"palm": p[0], "index1": p[k.index("index_mcp")],
                                  "middle1": p[k.index("middle_mcp")],
                                  "little1": p[k.index("little_mcp")]}) for p in kp])


def _mm(a, b):
    """Worst distance (mm) between points 10 cm along the axes of frames a and b (F,3,3)."""
    return float(np.linalg.norm(a - b, axis=-2).max() * 100.0)


def _world(scene, obj, frames=range(1, FRAMES + 1), bone=None):
    out = []
    for f in frames:
        scene.frame_set(f)
        m = np.array(obj.matrix_world)
        out.append(m @ np.array(obj.pose.bones[bone].matrix) if bone else m)
    return np.array(out)


def _body_bones(arm, names):
    """The bones outside the hand (the palm and everything under it left out)."""
    hand = arm.pose.bones[names["palm"]]
    return [b.name for b in arm.pose.bones if b != hand and hand not in b.parent_recursive]


def _poses(scene, arm, bones):
    out = []
    for f in (1, FRAMES // 2, FRAMES):
        scene.frame_set(f)
        out.append({b: np.array(arm.pose.bones[b].matrix) for b in bones})
    return out


def _assert_unchanged(before, after):
    for b0, b1 in zip(before, after):
        for name in b0:
            np.testing.assert_allclose(b1[name], b0[name], atol=1e-5, err_msg=name)


def _fingers_ok(scene, arm, names, model, params):
    from smd_handcap.model import kinematics
    kp = kinematics.keypoints(model, params)
    for i in range(FRAMES):
        scene.frame_set(i + 1)
        err = rig_support.finger_error_mm(arm, names, kp[i])
        assert err <= 5.0, f"frame {i + 1}: fingers {err:.2f} mm from the take"


def _baked(ext, scene, arm, names, wrist, reference=""):
    """(params, the body's bones, their poses before, the model) of the take baked onto `arm`
    with the wrist in `wrist`'s space."""
    params = _motion()
    body = _body_bones(arm, names)
    before = _poses(scene, arm, body)
    model, _ = _bake(ext, arm, params, wrist, reference)
    return params, body, before, model


def test_world_space_follows_the_camera_view_while_the_chest_turns(ext, scene):
    arm, names = _body(ext)
    params, body, before, model = _baked(ext, scene, arm, names, "WORLD")
    err = _mm(_rig_hand_frames(scene, arm, names), _take_hand_frames(model, params))
    assert err <= 5.0, f"wrist {err:.2f} mm from the take in world space"
    _assert_unchanged(before, _poses(scene, arm, body))
    _fingers_ok(scene, arm, names, model, params)


@pytest.mark.parametrize("kind", ["bone", "object"])
def test_reference_space_carries_the_take_along_with_the_reference(ext, scene, kind):
    import bpy
    from mathutils import Euler, Vector
    arm, names = _body(ext)
    if kind == "bone":
        reference = _CHEST
        ref = _world(scene, arm, bone=_CHEST)
    else:                                      # a prop that turns and moves
        prop = bpy.data.objects.new("Prop", None)
        scene.collection.objects.link(prop)
        for f, (rot, loc) in ((1, ((0.1, 0, 0.2), (0, 0.3, 1.0))), (FRAMES, ((0.5, -0.3, 0.9), (0.2, 0.1, 1.2)))):
            prop.rotation_euler, prop.location = Euler(rot), Vector(loc)
            prop.keyframe_insert("rotation_euler", frame=f)
            prop.keyframe_insert("location", frame=f)
        reference = "Prop"
        ref = _world(scene, prop)
    params, body, before, model = _baked(ext, scene, arm, names, "REFERENCE", reference)
    carry = ref[:, :3, :3] @ np.linalg.inv(ref[0, :3, :3])[None]
    want = carry @ _take_hand_frames(model, params)
    got = _rig_hand_frames(scene, arm, names)
    err = _mm(got, want)
    assert err <= 5.0, f"wrist {err:.2f} mm from the take in {reference!r}'s space"
    # it is not simply the world: the reference turned enough to tell them apart
    assert _mm(got, _take_hand_frames(model, params)) > 20.0
    _assert_unchanged(before, _poses(scene, arm, body))
    _fingers_ok(scene, arm, names, model, params)


def test_parent_space_is_the_takes_wrist_motion_under_the_forearm(ext, scene):
    from smd_handcap.model import kinematics
    arm, names = _body(ext)
    params, body, before, model = _baked(ext, scene, arm, names, "RELATIVE")
    pb = arm.pose.bones[names["palm"]]
    local = []
    for f in range(1, FRAMES + 1):
        scene.frame_set(f)
        local.append((np.linalg.inv(np.array(pb.parent.matrix)) @ np.array(pb.matrix))[:3, :3])
    local = np.array(local)
    got = np.swapaxes(local[:1], -1, -2) @ local                      # since the first frame
    g = kinematics.pose_bones(model, params)[:, 0, :3, :3]
    want = np.swapaxes(g[:1], -1, -2) @ g
    err = _mm(got, want)
    assert err <= 5.0, f"wrist {err:.2f} mm from the take's motion relative to the forearm"
    _assert_unchanged(before, _poses(scene, arm, body))
    _fingers_ok(scene, arm, names, model, params)


def test_fingers_only_leaves_the_wrist_as_the_body_has_it(ext, scene):
    arm, names = _body(ext)
    params = _motion()
    keep = _body_bones(arm, names) + [names["palm"]]
    before = _poses(scene, arm, keep)
    model, action = _bake(ext, arm, params, "NONE")
    _assert_unchanged(before, _poses(scene, arm, keep))
    _fingers_ok(scene, arm, names, model, params)


def test_a_reference_that_is_not_there_or_inside_the_hand_is_named(ext, scene):
    rc = import_module(ext.__name__ + ".operators.rig_control")
    arm, names = _body(ext)
    params = _motion()
    with pytest.raises(rc.BakeError, match=r"wrist reference 'mixamorig:Chest'.*no bone"):
        _bake(ext, arm, params, "REFERENCE", "mixamorig:Chest")
    with pytest.raises(rc.BakeError, match=r"wrist reference bone 'mixamorig:RightHandIndex1'.*inside"):
        _bake(ext, arm, params, "REFERENCE", names["index1"])


def test_the_command_lines_wrist_space(ext):
    headless = import_module(ext.__name__ + ".operators.headless")
    parser = headless.make_parser("smd_handcap bake")

    def space(*extra):
        return headless.wrist_space(parser.parse_args(["take", *extra]))
    assert space() == ("AUTO", "")
    assert space("--wrist-space", "parent") == ("RELATIVE", "")
    assert space("--wrist-space", "world") == ("WORLD", "")
    assert space("--wrist-space", "fingers-only") == ("NONE", "")
    assert space("--wrist-space", "mixamorig:Spine") == ("REFERENCE", "mixamorig:Spine")
    assert space("--wrist", "world") == ("WORLD", "")
    assert space("--fingers-only", "--wrist-space", "world") == ("NONE", "")


def test_the_bake_operator_takes_the_wrist_space_for_this_bake(ext, scene):
    import bpy
    solve = import_module(ext.__name__ + ".operators.solve")
    from smd_handcap.model import kinematics
    from smd_handcap.model.default_hand import default_hand
    arm, names = _body(ext)
    arm.smd_handcap_rig.mode = "RETARGET"
    arm.smd_handcap_rig.wrist = "NONE"                  # the rig's own setting: fingers only
    scene.smd_handcap_rig = arm
    params = _motion()
    kp = kinematics.keypoints(default_hand("right"), params)
    solve.store_result(arm, "/takes/grasp", np.arange(1, FRAMES + 1), params, kp,
                       np.zeros(FRAMES), np.ones(FRAMES), [0.1] * FRAMES, _CAM, side="right",
                       mode="RETARGET", model="builtin")
    with pytest.raises(RuntimeError, match=r"wrist reference 'Nope'"):
        bpy.ops.smd_handcap.bake(smooth=False, wrist="REFERENCE", wrist_reference="Nope")
    assert bpy.ops.smd_handcap.bake(smooth=False, wrist="REFERENCE",
                                    wrist_reference=_CHEST) == {"FINISHED"}
    strip = arm.animation_data.nla_tracks[-1].strips[0]
    assert strip.action.name == "grasp"
    ref = _world(scene, arm, bone=_CHEST)
    carry = ref[:, :3, :3] @ np.linalg.inv(ref[0, :3, :3])[None]
    model = default_hand("right")
    err = _mm(_rig_hand_frames(scene, arm, names), carry @ _take_hand_frames(model, params))
    assert err <= 5.0, f"wrist {err:.2f} mm from the take in the chest's space"
    assert arm.smd_handcap_rig.wrist == "NONE"          # the rig's setting is left as it was
