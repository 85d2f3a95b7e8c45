"""The headless pipeline's safety (issue 19): bake --result without solving, outputs never
replaced without --force (never the source rig), all outputs or none, --max-lost, one
camera per take, and handedness between take and rig."""
from importlib import import_module

import numpy as np
import pytest

FRAMES = 6


@pytest.fixture(scope="module")
def take_and_result(tmp_path_factory):
    """A synthetic take and a 'perfect' result of it (its ground truth as a track result)."""
    from smd_handcap.io.results import save_result
    from smd_handcap.synth import synth_take
    root = tmp_path_factory.mktemp("pipeline")
    take = synth_take(root / "wave", motion="grasp", frames=FRAMES, width=96, height=72)
    with np.load(take / "gt.npz") as z:
        kp, params = z["keypoints"], z["params"]
    res = save_result(root / "wave_result.npz", keypoints=kp, params=params,
                      lost=np.zeros(FRAMES, bool), seconds=np.zeros(FRAMES),
                      meta={"take": str(take), "side": "right", "model": "built-in right hand"})
    return take, res


def _run(ext, argv):
    headless = import_module(ext.__name__ + ".operators.headless")
    return headless.run([str(a) for a in argv], prog="smd_handcap bake")


def test_bake_result_without_solving_matches_the_result(ext, take_and_result, tmp_path, capsys):
    import bpy
    take, res = take_and_result
    out = tmp_path / "baked.blend"
    assert _run(ext, [take, "--result", res, "--save", out, "--no-smooth", "--tolerance", "0"]) == 0
    err = capsys.readouterr().err
    assert "solved" not in err                                      # no solving
    solve = import_module(ext.__name__ + ".operators.solve")
    arm = bpy.context.scene.smd_handcap_rig
    with np.load(take / "gt.npz") as z:
        gt = z["keypoints"]
    cam = bpy.context.scene.smd_handcap.camera
    to_cam = np.linalg.inv(import_module(ext.__name__ + ".operators.take_import").camera_to_world(cam))
    model, _ = solve.model_for_rig(arm)
    for f in (1, FRAMES):
        bpy.context.scene.frame_set(f)
        kp = solve.rig_keypoints_camera(arm, model, np.linalg.inv(to_cam))
        assert 1000 * np.linalg.norm(kp - gt[f - 1], axis=1).max() < 0.5
    assert out.is_file()


def test_outputs_are_never_replaced_without_force_nor_the_source_rig(ext, take_and_result, tmp_path, capsys):
    take, res = take_and_result
    out = tmp_path / "o.blend"
    out.write_bytes(b"mine")
    assert _run(ext, [take, "--result", res, "--save", out]) == 1
    assert "exists (use --force" in capsys.readouterr().err and out.read_bytes() == b"mine"
    assert _run(ext, [take, "--result", res, "--save", out, "--force"]) == 0
    assert out.read_bytes()[:7] != b"mine"
    rig = tmp_path / "rig.blend"
    assert _run(ext, [take, "--result", res, "--save", rig]) == 0
    before = rig.read_bytes()
    assert _run(ext, [take, "--rig", rig, "--result", res, "--save", rig, "--force"]) == 1
    assert "source rig" in capsys.readouterr().err and rig.read_bytes() == before
    folder = tmp_path / "exports.fbx"             # a folder named like a file
    folder.mkdir()
    assert _run(ext, [take, "--result", res, "--export", folder]) == 1
    assert "is a folder" in capsys.readouterr().err


def test_outputs_are_all_or_nothing(ext, take_and_result, tmp_path, capsys):
    take, res = take_and_result
    npz, fbx = tmp_path / "r.npz", tmp_path / "r.fbx"
    bad = tmp_path / ("x" * 248 + ".blend")     # its temporary name is too long to create
    assert _run(ext, [take, "--result", res, "--npz", npz, "--export", fbx, "--save", bad]) == 1
    assert capsys.readouterr().err.strip()
    assert sorted(p.name for p in tmp_path.iterdir()) == []          # nothing left behind


def test_too_many_lost_frames_fail_and_write_nothing(ext, take_and_result, tmp_path, capsys):
    from smd_handcap.io.results import load_result, save_result
    take, res = take_and_result
    r = load_result(res)
    lost = np.zeros(FRAMES, bool)
    lost[:2] = True                                               # 33 %
    bad = save_result(tmp_path / "lossy.npz", keypoints=r["keypoints"], params=r["params"],
                      lost=lost, seconds=r["seconds"], meta=r["meta"])
    out = tmp_path / "o.blend"
    assert _run(ext, [take, "--result", bad, "--save", out]) == 1
    assert "2 of 6 frames lost (33 % > --max-lost 20 %)" in capsys.readouterr().err
    assert not out.exists()
    assert _run(ext, [take, "--result", bad, "--save", out, "--max-lost", "50"]) == 0


def test_one_camera_per_take_reused(ext, take_and_result, tmp_path):
    import bpy
    take, res = take_and_result
    first = tmp_path / "first.blend"
    assert _run(ext, [take, "--result", res, "--save", first]) == 0
    assert _run(ext, [take, "--rig", first, "--result", res, "--save", tmp_path / "second.blend"]) == 0
    cams = [o for o in bpy.context.scene.objects if o.type == "CAMERA"]
    previews = [o for o in bpy.context.scene.objects if o.get("smd_handcap_preview")]
    assert len(cams) == 1 and len(previews) == 1


def test_left_take_on_a_right_rig_is_an_error_naming_both(ext, take_and_result, tmp_path, capsys):
    from smd_handcap.io.results import load_result, save_result
    take, res = take_and_result
    r = load_result(res)
    left = save_result(tmp_path / "left.npz", keypoints=r["keypoints"], params=r["params"],
                       lost=r["lost"], seconds=r["seconds"], meta={**r["meta"], "side": "left"})
    assert _run(ext, [take, "--result", left, "--save", tmp_path / "o.blend"]) == 1
    err = capsys.readouterr().err
    assert "left hand" in err and "right hand" in err and "Hand.R" in err
    assert not (tmp_path / "o.blend").exists()


def test_many_takes_a_result_and_an_action_each(ext, take_and_result, tmp_path, capsys):
    import shutil

    import bpy
    take, res = take_and_result
    second = tmp_path / "takes" / "wave_b"
    shutil.copytree(take, second)
    out = tmp_path / "out"
    out.mkdir()
    argv = [take, second, "--result", res, "--result", res, "--start-frame", "11"]
    assert _run(ext, argv + ["--export", out / "hand.fbx"]) == 1
    assert "put {take} in the name" in capsys.readouterr().err
    assert _run(ext, argv + ["--export", str(out / "{take}.fbx"), "--save", out / "all.blend"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["all.blend", "wave.fbx", "wave_b.fbx"]
    solve = import_module(ext.__name__ + ".operators.solve")
    arm = bpy.context.scene.smd_handcap_rig
    assert solve.result_takes(arm) == ["wave_b", "wave"]
    assert list(solve.get_result(arm, "wave")["frames"]) == list(range(11, 11 + FRAMES))
    assert {"wave", "wave_b"} <= set(bpy.data.actions.keys())
    cams = [o for o in bpy.context.scene.objects if o.type == "CAMERA"]
    assert len(cams) == 2                                            # one per take


def test_an_all_zero_take_fails_over_max_lost(ext, tmp_path, capsys):
    import cv2
    take = tmp_path / "empty"
    (take / "depth").mkdir(parents=True)
    (take / "intrinsics.json").write_text('{"width": 64, "height": 48, "fx": 50, "fy": 50, '
                                          '"cx": 32, "cy": 24, "depth_scale": 0.001, "fps": 30}')
    for i in range(4):
        cv2.imwrite(str(take / "depth" / f"{i:06d}.png"), np.zeros((48, 64), np.uint16))
    out = tmp_path / "o.blend"
    assert _run(ext, [take, "--save", out, "--forward", "--iterations", "3"]) == 1
    assert "4 of 4 frames lost" in capsys.readouterr().err and not out.exists()


def test_a_mesh_without_vertex_groups(ext, scene):
    """A hand rig whose mesh has no weights: as the model it is refused naming the mesh; on
    Auto it is retargeted (tracked with the performer's hand) instead of losing every frame."""
    import bpy

    from tests import blender_env
    rc = import_module(ext.__name__ + ".operators.rig_control")
    arm = blender_env.builtin_hand()
    mesh = next(o for o in scene.objects if o.type == "MESH")
    mesh.vertex_groups.clear()
    assert rc.rig_kind(arm) == "UNSKINNED" and rc.resolve_mode(arm) == "RETARGET"
    arm.smd_handcap_rig.mode = "MODEL"
    bpy.context.view_layer.objects.active = arm
    with pytest.raises(RuntimeError, match=rf"{mesh.name}.*no vertex groups"):
        bpy.ops.smd_handcap.use_rig()
    arm.smd_handcap_rig.mode = "AUTO"
    assert bpy.ops.smd_handcap.use_rig() == {"FINISHED"}


def test_left_take_on_the_right_builtin_hand_fails_before_solving(ext, tmp_path, capsys):
    import bpy

    from smd_handcap.synth import synth_take
    left = synth_take(tmp_path / "left_take", motion="grasp", frames=3, width=64, height=48,
                      side="left")
    assert _run(ext, [left, "--save", tmp_path / "o.blend"]) == 1
    err = capsys.readouterr().err
    assert "'left_take' shows a left hand" in err and "'Hand.R' is a right hand" in err
    assert "--side left" in err and "solved" not in err
    assert not (tmp_path / "o.blend").exists()
    # the Solve operator says the same, without solving
    with pytest.raises(RuntimeError, match="shows a left hand"):
        bpy.ops.smd_handcap.solve()


def test_wrist_space_on_the_command_line_names_a_missing_reference(ext, scene, take_and_result,
                                                                   tmp_path, capsys):
    import bpy

    from tests.blender import rig_support
    take, res = take_and_result
    arm, names = rig_support.mixamo_body("right")
    rig = tmp_path / "body.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(rig), copy=True)
    out = tmp_path / "body_out.blend"
    base = [take, "--rig", rig, "--result", res, "--save", out, "--no-smooth"]
    assert _run(ext, base + ["--wrist-space", "mixamorig:Chest"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "wrist reference 'mixamorig:Chest'" in err[0], err
    assert not out.exists()
    assert _run(ext, base + ["--wrist-space", "mixamorig:Spine"]) == 0
    arm = bpy.context.scene.smd_handcap_rig
    props = arm.smd_handcap_rig
    assert (props.wrist, props.wrist_reference) == ("REFERENCE", "mixamorig:Spine")
    action = arm.animation_data.action or arm.animation_data.nla_tracks[-1].strips[0].action
    paths = {fc.data_path for fc in action.layers[0].strips[0].channelbag(action.slots[0]).fcurves}
    assert f'pose.bones["{names["palm"]}"].rotation_quaternion' in paths
