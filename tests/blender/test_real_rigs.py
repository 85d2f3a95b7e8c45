"""The animator's own rigs (issue 19): a generated Rigify human, the Rigify metarig as a full
body, a Mixamo-named body and the WebXR glTF hands, each with a skinned mesh. Each is baked
the way its rig asks for (detected), then evaluated: the hand's joints against the take in
the character's own proportions, and the body's other bones as they were."""
from importlib import import_module

import numpy as np
import pytest

from tests.blender import rig_support

FRAMES = 12


def _motion(frames=FRAMES, motion="grasp"):
    from smd_handcap.synth.takes import motion_params
    return motion_params(motion, frames)


def _mods(ext):
    return (import_module(ext.__name__ + ".operators.bake"),
            import_module(ext.__name__ + ".operators.rig_control"),
            import_module(ext.__name__ + ".operators.solve"))


def _retarget(ext, arm, params, side="right", **kw):
    from smd_handcap.model.default_hand import default_hand
    bake, rc, _ = _mods(ext)
    mapping = rc.retarget_mapping(arm, side)
    model = default_hand(side)
    notes = []
    action = bake.bake_action(arm, model, params, np.arange(1, len(params) + 1), "take",
                              mode="RETARGET", mapping=mapping, nla=None, notes=notes, **kw)
    return model, mapping, action, notes


def _worst_finger_error(arm, names, model, params):
    import bpy

    from smd_handcap.model import kinematics
    kp = kinematics.keypoints(model, params)
    worst = 0.0
    for i in range(len(params)):
        bpy.context.scene.frame_set(i + 1)
        worst = max(worst, rig_support.finger_error_mm(arm, names, kp[i]))
    return worst


def _channels(action):
    bag = action.layers[0].strips[0].channelbag(action.slots[0])
    return {(fc.data_path, fc.array_index): fc for fc in bag.fcurves}


def test_mixamo_body_is_retargeted_with_its_body_animation_kept(ext, scene):
    import bpy
    bake, rc, solve = _mods(ext)
    arm, names = rig_support.mixamo_body("right")
    rig_support.skin_boxes(arm, [b.name for b in arm.data.bones if b.use_deform])
    body = rig_support.key_body(arm, "mixamorig:Spine")
    assert rc.rig_kind(arm) == "CHARACTER" and rc.resolve_mode(arm) == "RETARGET"
    spine_before = []
    for f in (1, 6, 12):
        scene.frame_set(f)
        spine_before.append(np.array(arm.pose.bones["mixamorig:Spine"].matrix))
    params = _motion()
    model, mapping, action, notes = _retarget(ext, arm, params)
    assert mapping == names
    # the body's action is untouched and still active; the capture is on its own NLA track
    ad = arm.animation_data
    assert ad.action == body and ad.nla_tracks[-1].strips[0].action == action
    for f, want in zip((1, 6, 12), spine_before):
        scene.frame_set(f)
        np.testing.assert_allclose(np.array(arm.pose.bones["mixamorig:Spine"].matrix), want, atol=1e-6)
    # joint rotations only: no location or scale keys on the hand, the palm under the forearm
    paths = {p for p, _ in _channels(action)}
    assert not any(p.endswith((".location", ".scale")) for p in paths if "pose.bones" in p)
    assert f'pose.bones["{names["palm"]}"].rotation_quaternion' in paths
    err = _worst_finger_error(arm, names, model, params)
    assert err <= 5.0, f"fingers {err:.2f} mm from the take"
    # the wrist's motion relative to the forearm: the palm turns as the take's palm turns
    from smd_handcap.model import kinematics
    g = kinematics.pose_bones(model, params)[:, 0, :3, :3]
    want = np.degrees(np.arccos(np.clip((np.trace(g[0].T @ g[-1]) - 1) / 2, -1, 1)))
    def palm_in_forearm():
        pb = arm.pose.bones[names["palm"]]
        return (np.linalg.inv(np.array(pb.parent.matrix)) @ np.array(pb.matrix))[:3, :3]
    scene.frame_set(1)
    p0 = palm_in_forearm()
    scene.frame_set(FRAMES)
    p1 = palm_in_forearm()
    got = np.degrees(np.arccos(np.clip((np.trace(p0.T @ p1) - 1) / 2, -1, 1)))
    assert abs(got - want) < 0.5 and bpy.context.scene.frame_current == FRAMES


def test_metarig_full_body_fingers_only_leaves_the_wrist(ext, scene):
    bake, rc, _ = _mods(ext)
    arm = rig_support.add_metarig()
    names = rig_support.metarig_bones("right")
    rig_support.skin_boxes(arm, [b.name for b in arm.data.bones if b.use_deform])
    assert rc.resolve_mode(arm) == "RETARGET"
    params = _motion()
    model, mapping, action, _ = _retarget(ext, arm, params, wrist="NONE")
    assert mapping == names
    paths = {p for p, _ in _channels(action)}
    assert not any(names["palm"] in p for p in paths)          # fingers only
    err = _worst_finger_error(arm, names, model, params)
    assert err <= 5.0, f"fingers {err:.2f} mm from the take"


@pytest.mark.slow
def test_generated_rigify_bakes_onto_its_fk_controls(ext, rigify_file, scene):
    import bpy
    bake, rc, solve = _mods(ext)
    rig = rig_support.load_object(rigify_file, "rig")
    defs = rig_support.rigify_def_bones("right")
    skin = rig_support.load_object(rigify_file, "Skin")
    skin.modifiers["Armature"].object = rig
    assert rc.is_rigify(rig) and rc.resolve_mode(rig) == "RETARGET"
    mapping = rc.retarget_mapping(rig, "right")
    assert mapping["index1"] == "f_index.01.R" and mapping["thumb3"] == "thumb.03.R"
    assert mapping["palm"] == "hand_ik.R"               # the arm is in IK: its hand control
    params = _motion()
    model, mapping, action, _ = _retarget(ext, rig, params)
    err = _worst_finger_error(rig, defs, model, params)
    assert err <= 5.0, f"Rigify's deform bones {err:.2f} mm from the take"
    # the mesh moves with the deform bones (a vertex of the index tip's box)
    vg = skin.vertex_groups[defs["index3"]].index
    vi = next(v.index for v in skin.data.vertices if any(g.group == vg for g in v.groups))
    moved = []
    for f in (1, FRAMES):
        scene.frame_set(f)
        ev = skin.evaluated_get(bpy.context.evaluated_depsgraph_get())
        moved.append(np.array(ev.to_mesh().vertices[vi].co))
        ev.to_mesh_clear()
    assert np.linalg.norm(moved[1] - moved[0]) > 0.01
    # mapping the deform bones instead: a clear message naming the bone and its constraint
    with pytest.raises(rc.BakeError, match=r"bone .DEF-.*COPY_TRANSFORMS.*map the control bone"):
        bake.bake_action(rig, model, params, np.arange(1, FRAMES + 1), "def", mode="RETARGET",
                         mapping=defs)


@pytest.mark.parametrize("side", ["right", "left"])
def test_webxr_hand_keys_every_weighted_bone_and_its_mesh_follows(ext, scene, webxr_hand, side):
    """The rig is the model (a lone hand with its own skin): metacarpals and tips are keyed
    too, and the evaluated, deformed mesh is the model's skinned mesh at every frame."""
    import bpy

    from smd_handcap.model import kinematics
    bake, rc, _ = _mods(ext)
    arm = webxr_hand(side)
    assert rc.rig_kind(arm) == "HAND" and rc.resolve_mode(arm) == "MODEL"
    model = ext.operators.rig.read_rig(arm)
    mesh = ext.operators.rig_read.find_skinned_meshes(arm)[0]
    assert len(model.vertices) == len(mesh.data.vertices)
    params = _motion(8)
    action = bake.bake_action(arm, model, params, np.arange(1, 9), "gltf")
    keyed = {p.split('"')[1] for p, _ in _channels(action) if p.startswith("pose.bones")}
    weighted = {g.name for g in mesh.vertex_groups} & set(arm.data.bones.keys())
    assert weighted <= keyed and "index-finger-metacarpal" in keyed and "thumb-tip" in keyed
    want = kinematics.skin(model, params)
    for i in (0, 7):
        scene.frame_set(i + 1)
        ev = mesh.evaluated_get(bpy.context.evaluated_depsgraph_get())
        me = ev.to_mesh()
        co = np.array([list(mesh.matrix_world @ v.co) for v in me.vertices])
        ev.to_mesh_clear()
        assert np.linalg.norm(co - want[i], axis=1).max() < 1e-4      # 0.1 mm


@pytest.fixture(scope="module")
def rigify_file(tmp_path_factory):
    """A generated Rigify human with a box skin on its deform bones, saved once."""
    import bpy

    from tests import blender_env
    blender_env.enable_from_checkout()
    blender_env.fresh_scene()
    rig = rig_support.generate_rigify()
    rig_support.skin_boxes(rig, list(rig_support.rigify_def_bones("right").values()))
    path = tmp_path_factory.mktemp("rigify") / "rigify_human.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    blender_env.fresh_scene()
    return path


@pytest.mark.slow
def test_headless_bake_onto_a_rigify_file_with_no_other_flag(ext, rigify_file, tmp_path):
    """`bake TAKE --rig rigify.blend --save OUT`: the generated rig is found beside its
    metarig, retargeted (its FK controls keyed), the take solved with the performer's hand."""
    import bpy

    from smd_handcap.synth import synth_take
    take = synth_take(tmp_path / "grab", motion="grasp", frames=5, width=96, height=72)
    headless = import_module(ext.__name__ + ".operators.headless")
    out = tmp_path / "baked.blend"
    assert headless.run([str(take), "--rig", str(rigify_file), "--save", str(out),
                         "--iterations", "6", "--max-lost", "100"]) == 0
    rig = bpy.context.scene.smd_handcap_rig
    assert "rig_id" in rig.data
    solve = import_module(ext.__name__ + ".operators.solve")
    res = solve.get_result(rig)
    assert res["mode"] == "RETARGET" and res["side"] == "right"
    action = bpy.data.actions["grab"]
    bag = action.layers[0].strips[0].channelbag(action.slots[0])
    keyed = {fc.data_path.split('"')[1] for fc in bag.fcurves if fc.data_path.startswith("pose.bones")}
    assert "f_index.02.R" in keyed and not any(k.startswith(("DEF-", "ORG-", "MCH-")) for k in keyed)
    assert out.is_file()


@pytest.mark.slow
def test_solve_and_bake_operators_retarget_onto_a_character(ext, scene, tmp_path):
    """In Blender: Use Rig on a Mixamo body picks Retarget, Solve tracks with the built-in
    hand (the rig's mapping for the preview), Bake keys rotations on its own NLA track."""
    import bpy

    from smd_handcap.synth import synth_take
    _, rc, solve = _mods(ext)
    take = synth_take(tmp_path / "grab", motion="grasp", frames=4, width=96, height=72)
    assert bpy.ops.smd_handcap.import_take(directory=str(take)) == {"FINISHED"}
    arm, names = rig_support.mixamo_body("right")
    rig_support.skin_boxes(arm, [b.name for b in arm.data.bones if b.use_deform])
    body = rig_support.key_body(arm, "mixamorig:Spine", frames=(1, 4))
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.smd_handcap.use_rig() == {"FINISHED"}
    assert bpy.ops.smd_handcap.solve(init_mode="AUTO") == {"FINISHED"}
    res = solve.get_result(arm)
    assert res["mode"] == "RETARGET" and res["model"] == "built-in right hand"
    assert bpy.ops.smd_handcap.bake(smooth=False) == {"FINISHED"}
    ad = arm.animation_data
    assert ad.action == body and ad.nla_tracks[-1].strips[0].action.name == "grab"
