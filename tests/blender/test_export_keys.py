"""Export: FBX, glTF and BVH re-imported give the same joints on the same frames as the baked
rig (the built-in hand as the model, with reduced keys; a Mixamo-named body retargeted, its
capture on an NLA track over the body's action). Blender's importers are told the
exporters' conventions: FBX `anim_offset=0` (its default 1 shifts every key a frame later),
BVH axes forward Y / up Z (the exporter writes Blender's own axes)."""
from importlib import import_module

import numpy as np
import pytest

from tests import blender_env
from tests.blender import rig_support

FRAMES = 10
CHECK = (1, 4, FRAMES)


def _heads(arm, names=None):
    import bpy
    out = {}
    for f in CHECK:
        bpy.context.scene.frame_set(f)
        ev = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
        out[f] = {pb.name: np.array(ev.matrix_world @ pb.head) for pb in ev.pose.bones
                  if names is None or pb.name in names}
    return out


def _reimport(path):
    """Import `path` into an empty file at the exporting scene's frame rate (glTF keeps
    time in seconds)."""
    import bpy
    fps, base = bpy.context.scene.render.fps, bpy.context.scene.render.fps_base
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = fps, base
    if path.suffix == ".fbx":
        bpy.ops.import_scene.fbx(filepath=str(path), anim_offset=0)
    elif path.suffix == ".glb":
        bpy.ops.import_scene.gltf(filepath=str(path))
    else:
        bpy.ops.import_anim.bvh(filepath=str(path), update_scene_duration=True,
                                axis_forward="Y", axis_up="Z")
    return next(o for o in bpy.data.objects if o.type == "ARMATURE")


def _worst_mm(want, got):
    return max(1000 * np.linalg.norm(got[f][n] - want[f][n]) for f in want for n in want[f])


@pytest.mark.parametrize("fmt", ["fbx", "glb", "bvh"])
def test_builtin_hand_round_trip_same_joints_same_frames(ext, scene, tmp_path, fmt):
    import bpy

    from smd_handcap.synth.takes import motion_params
    bake = import_module(ext.__name__ + ".operators.bake")
    export = import_module(ext.__name__ + ".operators.export")
    arm = blender_env.builtin_hand()
    model = ext.operators.rig.read_rig(arm)
    bake.bake_action(arm, model, motion_params("grasp", FRAMES), np.arange(1, FRAMES + 1), "take",
                     tolerance_mm=0.5)
    want = _heads(arm)
    path = export.export_rig(bpy.context, arm, tmp_path / f"hand.{fmt}")
    back = _reimport(path)
    assert tuple(back.animation_data.action.frame_range) == (1.0, FRAMES)
    assert _worst_mm(want, _heads(back)) < 0.01
    blender_env.fresh_scene()


@pytest.mark.parametrize("fmt", ["fbx", "glb"])
def test_retargeted_body_round_trip_keeps_hand_and_body(ext, scene, tmp_path, fmt):
    import bpy

    from smd_handcap.model.default_hand import default_hand
    from smd_handcap.synth.takes import motion_params
    bake = import_module(ext.__name__ + ".operators.bake")
    rc = import_module(ext.__name__ + ".operators.rig_control")
    export = import_module(ext.__name__ + ".operators.export")
    arm, names = rig_support.mixamo_body("right")
    rig_support.skin_boxes(arm, [b.name for b in arm.data.bones if b.use_deform])
    rig_support.key_body(arm, "mixamorig:Spine", frames=(1, FRAMES))
    bake.bake_action(arm, default_hand("right"), motion_params("grasp", FRAMES),
                     np.arange(1, FRAMES + 1), "take", mode="RETARGET",
                     mapping=rc.retarget_mapping(arm, "right"), nla=None)
    want = _heads(arm)
    path = export.export_rig(bpy.context, arm, tmp_path / f"body.{fmt}")
    back = _reimport(path)
    got = _heads(back)
    assert _worst_mm(want, got) < 0.05                # body and hand: both in the file
    blender_env.fresh_scene()
