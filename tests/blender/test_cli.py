"""The headless job: Solve's synchronous path, the `-c smd_handcap` handler and the bpy-wheel path.

The saved .blend and the exports are checked in a separate fresh bpy process (re-open the
.blend; re-import the BVH / FBX with Blender's importers)."""
import json
import os
import subprocess
import sys
from importlib import import_module
from pathlib import Path

import numpy as np
import pytest

from tests import blender_env

ROOT = Path(__file__).resolve().parents[2]
FRAMES = 6


@pytest.fixture(scope="module")
def synth_take(tmp_path_factory):
    from smd_handcap.synth import synth_take
    out = tmp_path_factory.mktemp("takes") / "grasp_take"
    synth_take(out, motion="grasp", frames=FRAMES, width=160, height=120)
    return out


def _check_in_fresh_blender(blend, bvh=None, fbx=None, tmp_path=None):
    script = r'''
import json, sys, bpy
blend, bvh, fbx = sys.argv[-3:]
bpy.ops.wm.open_mainfile(filepath=blend)
out = {"actions": {a.name: list(a.frame_range) for a in bpy.data.actions},
       "rig_actions": [o.animation_data.action.name for o in bpy.data.objects
                       if o.type == "ARMATURE" and o.animation_data and o.animation_data.action]}
bpy.ops.wm.read_homefile(use_empty=True)
if bvh != "-":
    bpy.ops.import_anim.bvh(filepath=bvh, update_scene_duration=True)
    arm = [o for o in bpy.data.objects if o.type == "ARMATURE"][0]
    out["bvh_range"] = list(arm.animation_data.action.frame_range)
    out["bvh_bones"] = len(arm.data.bones)
    bpy.ops.wm.read_homefile(use_empty=True)
if fbx != "-":
    bpy.ops.import_scene.fbx(filepath=fbx)
    arm = [o for o in bpy.data.objects if o.type == "ARMATURE"][0]
    out["fbx_range"] = list(arm.animation_data.action.frame_range)
print("JSON" + json.dumps(out))
'''
    (tmp_path / "check.py").write_text(script)
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "res_check"))
    proc = subprocess.run([sys.executable, str(tmp_path / "check.py"), str(blend),
                           str(bvh or "-"), str(fbx or "-")],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("JSON"))
    return json.loads(line[4:])


def test_solve_operator_headless_stores_every_frame(scene, ext, synth_take):
    import bpy
    solve = import_module(ext.__name__ + ".operators.solve")
    assert bpy.ops.smd_handcap.import_take(directory=str(synth_take)) == {"FINISHED"}
    arm = blender_env.builtin_hand()
    assert bpy.ops.smd_handcap.solve(init_mode="AUTO") == {"FINISHED"}
    res = solve.get_result(arm)
    assert list(res["frames"]) == list(range(1, FRAMES + 1))
    assert res["params"].shape == (FRAMES, 26) and res["keypoints"].shape == (FRAMES, 21, 3)
    assert res["take_name"] == "grasp_take"
    assert "solved 6 frames both ways" in scene.smd_handcap.solve_status     # the default


def test_solve_both_ways_keeps_the_mean_of_two_passes(scene, ext, synth_take):
    """Both Ways: the forward pass, then back from its last pose; progress counts both
    passes, the stored poses are the two passes' means (not the forward ones), and a stop
    while going back keeps every frame."""
    import bpy
    solve = import_module(ext.__name__ + ".operators.solve")
    from smd_handcap.track.tracker import TrackerSettings
    assert bpy.ops.smd_handcap.import_take(directory=str(synth_take)) == {"FINISHED"}
    arm = blender_env.builtin_hand()
    settings = TrackerSettings().changed(solve__iterations=10)
    forward = solve.solve_all(bpy.context, 'AUTO', settings=settings)
    ahead = solve.get_result(arm)["params"].copy()
    steps = []
    job = solve.solve_all(bpy.context, 'AUTO', settings=settings, both_ways=True,
                          progress=lambda done, total, frame: steps.append((done, total, frame)))
    assert [d for d, _, _ in steps] == list(range(1, 2 * FRAMES + 1))
    assert {t for _, t, _ in steps} == {2 * FRAMES}
    assert [f for _, _, f in steps][FRAMES:] == list(range(FRAMES, 0, -1))   # then going back
    both = solve.get_result(arm)
    assert both["params"].shape == (FRAMES, 26)
    assert np.abs(both["params"][:, 6:] - ahead[:, 6:]).max() > 1e-6
    assert "both ways" in job.summary() and len(forward.done) == FRAMES
    assert job.calibration().startswith("hand size")           # what the operator reports at the end
    # the forward pass half the frame's iterations, the backward pass fewer (two_pass.py),
    # the caller's settings as they were
    assert job.tracker.settings.solve.iterations == 5 and job.solve.backward.settings.solve.iterations == 3
    assert settings.solve.iterations == 10 and forward.tracker.settings.solve.iterations == 10
    stopped = solve.SolveJob(bpy.context, 'AUTO', settings=settings, both_ways=True)
    for _ in range(FRAMES + 2):
        stopped.step()
    stopped.store()
    assert len(solve.get_result(arm)["frames"]) == FRAMES
    assert "stopped going back after 2 of 6 frames" in stopped.summary(stopped=True)


def test_cli_handler_track_writes_blend_and_exports(ext, synth_take, tmp_path):
    cli = import_module(ext.__name__ + ".operators.cli")
    blend, bvh, fbx, glb = (tmp_path / n for n in ("out.blend", "out.bvh", "out.fbx", "out.glb"))
    code = cli.execute(["track", str(synth_take), "--save", str(blend), "--export", str(bvh),
                        "--export", str(fbx), "--export", str(glb), "--quiet"])
    assert code == 0
    for f in (blend, bvh, fbx, glb):
        assert f.is_file() and f.stat().st_size > 0, f
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]     # no temporaries left
    got = _check_in_fresh_blender(blend, bvh, fbx, tmp_path)
    assert got["rig_actions"] == ["grasp_take"]
    assert got["actions"]["grasp_take"] == [1.0, float(FRAMES)]
    assert got["bvh_range"][1] - got["bvh_range"][0] + 1 == FRAMES
    assert got["bvh_bones"] >= 16
    assert got["fbx_range"][1] - got["fbx_range"][0] + 1 == FRAMES


def test_cli_help_prints_usage_and_returns_0(ext, capsys):
    cli = import_module(ext.__name__ + ".operators.cli")
    assert cli.execute(["--help"]) == 0
    assert "usage: blender -b -c smd_handcap track|bake TAKE" in capsys.readouterr().out
    assert cli.execute(["track", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--rig" in out and "--save" in out and "--export" in out


def test_cli_bad_take_is_one_line_and_nonzero(ext, tmp_path, capsys):
    cli = import_module(ext.__name__ + ".operators.cli")
    code = cli.execute(["track", str(tmp_path / "no_such_take"), "--save", str(tmp_path / "o.blend")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0
    assert len(err) == 1 and "no_such_take" in err[0] and "not found" in err[0]
    assert not (tmp_path / "o.blend").exists()


def test_cli_unknown_subcommand_and_no_outputs(ext, synth_take, capsys):
    cli = import_module(ext.__name__ + ".operators.cli")
    assert cli.execute(["dance"]) == 2
    assert cli.execute(["track", str(synth_take)]) == 1
    assert "nothing to write" in capsys.readouterr().err


def test_wheel_path_bake_subprocess(synth_take, tmp_path):
    """python -m smd_handcap bake TAKE ... (the core CLI delegating to bpy_bridge.run_bake)."""
    from smd_handcap.io.results import load_result
    blend, npz = tmp_path / "wheel.blend", tmp_path / "wheel.npz"
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "res"), PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "smd_handcap", "bake"]
    proc = subprocess.run(cmd + [str(synth_take), "--save", str(blend), "--npz", str(npz), "--quiet"],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert blend.is_file()
    res = load_result(npz)
    assert res["params"].shape == (FRAMES, 26) and list(res["frames"]) == list(range(FRAMES))
    bad = subprocess.run(cmd + [str(tmp_path / "nope"), "--save", str(blend)],
                         capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    assert bad.returncode == 1 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr


def test_wheel_path_with_a_rig_file_posed_in_front_of_the_camera(ext, scene, synth_take, tmp_path):
    """--rig FILE.blend: the file's rig is used and its pose starts the track."""
    import bpy
    from mathutils import Euler, Matrix
    arm = blender_env.builtin_hand()
    arm.name = "MyHand"
    # the take's camera sits at the origin looking along +Y: put the hand 0.5 m in front
    arm.matrix_world = Matrix.Translation((0.0, 0.5, 0.0)) @ Euler((1.5708, 0, 0)).to_matrix().to_4x4()
    rig_file = tmp_path / "rig.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(rig_file), copy=True)
    out = tmp_path / "posed.blend"
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "res"), PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "smd_handcap.bpy_bridge", str(synth_take),
                           "--rig", str(rig_file), "--save", str(out), "--action", "posed",
                           "--iterations", "5"],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "not in front of the camera" not in proc.stderr      # the pose was used
    got = _check_in_fresh_blender(out, tmp_path=tmp_path)
    assert got["rig_actions"] == ["posed"]


def test_cli_handler_forward_or_both_ways(ext, synth_take, tmp_path, capsys):
    # last in this module: its bakes leave actions named after the take in the session.
    # Both ways is the default (the old flag still says so); --forward solves forward only
    cli = import_module(ext.__name__ + ".operators.cli")
    solved = {}
    for flag in ("--both-ways", "--forward"):
        out = tmp_path / f"{flag[2:]}.npz"
        assert cli.execute(["track", str(synth_take), "--npz", str(out), flag,
                            "--iterations", "8", "--quiet"]) == 0
        with np.load(out) as z:
            assert z["params"].shape == (FRAMES, 26)
            solved[flag] = z["params"].copy()
    assert np.abs(solved["--both-ways"] - solved["--forward"]).max() > 1e-6
    capsys.readouterr()
    assert cli.execute(["track", str(synth_take), "--npz", str(tmp_path / "x.npz"),
                        "--forward", "--both-ways"]) == 1
    assert "choose one" in capsys.readouterr().err

