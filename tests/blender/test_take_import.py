"""Import depth take: camera intrinsics, scene settings, the point-cloud preview and its handler."""
import numpy as np
import pytest

from tests import blender_env


@pytest.fixture()
def take(tmp_path):
    return blender_env.tiny_take(tmp_path / "wall_take", frames=5)


def _project_blender(scene, cam_obj, point_world):
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector
    co = world_to_camera_view(scene, cam_obj, Vector(point_world))
    w, h = scene.render.resolution_x, scene.render.resolution_y
    return np.array([co.x * w - 0.5, (1.0 - co.y) * h - 0.5])


def test_import_makes_camera_matching_the_intrinsics(scene, take):
    import bpy
    path, intr, _ = take
    assert bpy.ops.smd_handcap.import_take(directory=str(path)) == {"FINISHED"}
    pg = scene.smd_handcap
    cam = pg.camera
    assert cam is not None and cam.type == "CAMERA" and scene.camera == cam
    assert (scene.render.resolution_x, scene.render.resolution_y) == (64, 48)
    assert (scene.frame_start, scene.frame_end) == (1, 5)
    assert scene.render.fps / scene.render.fps_base == pytest.approx(25.0)
    assert pg.take_path == str(path) and cam["smd_handcap_take"] == str(path)
    # OpenCV z (forward) = world +Y, y (down) = world -Z, right after import (no extra update)
    c2w = np.array(cam.matrix_world) @ np.diag([1.0, -1.0, -1.0, 1.0])
    np.testing.assert_allclose(c2w[:3, 2], [0, 1, 0], atol=1e-6)
    np.testing.assert_allclose(c2w[:3, 1], [0, 0, -1], atol=1e-6)
    # camera-space points (OpenCV) project to the same pixels through Blender's camera
    to_world = np.array(cam.matrix_world) @ np.diag([1.0, -1.0, -1.0, 1.0])
    rng = np.random.default_rng(1)
    for _ in range(6):
        p = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(0.4, 1.5)])
        uv_cv = np.array([intr["fx"] * p[0] / p[2] + intr["cx"], intr["fy"] * p[1] / p[2] + intr["cy"]])
        uv_bl = _project_blender(scene, cam, (to_world @ np.append(p, 1.0))[:3])
        np.testing.assert_allclose(uv_bl, uv_cv, atol=1e-3)


def test_preview_follows_the_timeline(scene, take):
    import bpy
    path, intr, depths = take
    bpy.ops.smd_handcap.import_take(directory=str(path))
    preview = scene.smd_handcap.preview
    cam = scene.smd_handcap.camera
    assert preview.parent == cam
    counts = []
    for frame in (1, 3, 5):
        scene.frame_set(frame)
        d = depths[frame - 1][::2, ::2]
        assert len(preview.data.vertices) == int((d > 0).sum())
        counts.append(len(preview.data.vertices))
        # every preview point lies on the wall, in front of the camera, at the frame's depth
        co = np.empty(len(preview.data.vertices) * 3)
        preview.data.vertices.foreach_get("co", co)
        world = co.reshape(-1, 3) @ np.array(preview.matrix_world)[:3, :3].T + \
            np.array(preview.matrix_world)[:3, 3]
        cam_cv = (np.linalg.inv(np.array(cam.matrix_world) @ np.diag([1.0, -1, -1, 1]))
                  @ np.c_[world, np.ones(len(world))].T).T[:, :3]
        np.testing.assert_allclose(cam_cv[:, 2], 0.8 + 0.01 * (frame - 1), atol=1e-5)
    assert counts[0] < counts[1] < counts[2]
    scene.frame_set(9)                               # past the take: nothing shown
    assert len(preview.data.vertices) == 0


def test_frame_handler_registered_once(ext):
    from importlib import import_module

    import bpy
    mod = import_module(ext.__name__ + ".operators.take_import")
    hits = [h for h in bpy.app.handlers.frame_change_post if h is mod._on_frame_change]
    assert len(hits) == 1


def test_bad_take_gives_clear_error_and_adds_nothing(scene, tmp_path):
    import bpy
    (tmp_path / "broken").mkdir()
    before = len(bpy.data.objects)
    with pytest.raises(RuntimeError, match="intrinsics.json"):
        bpy.ops.smd_handcap.import_take(directory=str(tmp_path / "broken"))
    assert len(bpy.data.objects) == before


def test_import_is_undoable_and_in_the_import_menu(ext):
    from importlib import import_module

    import bpy
    mod = import_module(ext.__name__ + ".operators.take_import")
    assert "UNDO" in mod.SMDHAND_OT_import_take.bl_options
    assert "directory" in bpy.ops.smd_handcap.import_take.get_rna_type().properties
    assert mod.menu_func_import in bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize()
