"""Import Depth Take with each camera format: the camera matches the file's intrinsics, the
preview shows the frame's points, and `track` / `bake` on the Blender side accept the paths."""
from importlib import import_module
from pathlib import Path

import numpy as np
import pytest

ASSETS = Path(__file__).resolve().parents[1] / "assets" / "formats"
BAG = ASSETS / "realsense-bag" / "single_depth_color_640x480.bag"
MKV = ASSETS / "azure-kinect-mkv" / "recording.mkv"


def _takes(root: Path):
    """(path, format or None, intrinsics option) for each format, written per its docs."""
    from smd_handcap.io.formats.writers import kinect_calibration, write_mkv
    from tests.core.format_writers import plane, write_r3d, write_r3d_export, write_stray, write_tum
    frames = [plane(48, 64, k) for k in range(3)]
    np.savez(root / "stack.npz", depth=np.stack(frames), fx=52.0, fy=53.0, cx=31.7, cy=23.2)
    return {
        "realsense": (BAG, None, ""),
        "kinect": (MKV, None, ""),
        "kinect-binned": (write_mkv(root / "b.mkv", [plane(288, 320)], mode="NFOV_2X2BINNED",
                                    calibration=kinect_calibration(250, 251, 161, 140, "NFOV_2X2BINNED")),
                          None, ""),
        "record3d": (write_r3d(root / "a.r3d", frames), None, ""),
        "record3d-export": (write_r3d_export(root / "exp", frames), None, ""),
        "stray": (write_stray(root / "stray", [plane(192, 256, k) for k in range(2)]), None, ""),
        "tum": (write_tum(root / "tum", frames), None, "tum-fr2"),
        "stack": (root / "stack.npz", None, ""),
        "sequence": (write_tum(root / "seq", frames) / "depth", "sequence", "52,53,31.7,23.2"),
        "nyu": (_nyu(root / "nyu"), "nyu", ""),
    }


def _nyu(folder):
    import cv2
    folder.mkdir()
    mm = np.full((480, 640), 700, np.uint16)
    mm[100:200, 300:400] = 650
    bgr = np.zeros((480, 640, 3), np.uint8)
    bgr[..., 0], bgr[..., 1] = mm & 0xFF, mm >> 8          # B = low byte, G = high byte
    cv2.imwrite(str(folder / "depth_1_0000001.png"), bgr)
    return folder


@pytest.fixture(scope="module")
def takes(tmp_path_factory):
    return _takes(tmp_path_factory.mktemp("formats"))


@pytest.mark.parametrize("name", ["realsense", "kinect", "kinect-binned", "record3d", "record3d-export",
                                  "stray", "tum", "stack", "sequence", "nyu"])
def test_import_each_format(scene, takes, name):
    import bpy

    from smd_handcap.io.formats import TakeOptions
    from smd_handcap.io.take import Take
    path, fmt, intr_opt = takes[name]
    want = Take.open(path, fmt, TakeOptions(intrinsics=intr_opt or None))
    kw = {"directory": str(path)} if path.is_dir() else {"filepath": str(path)}
    res = bpy.ops.smd_handcap.import_take(take_format=(fmt or "auto").upper().replace("-", "_"),
                                          intrinsics=intr_opt, **kw)
    assert res == {"FINISHED"}
    pg = scene.smd_handcap
    i = want.intrinsics
    cam = pg.camera
    assert (scene.render.resolution_x, scene.render.resolution_y) == (i.width, i.height)
    assert cam.data.lens == pytest.approx(i.fx * 36.0 / i.width, rel=1e-5)
    assert cam.data.shift_x == pytest.approx(-(i.cx - (i.width - 1) / 2.0) / i.width, abs=1e-6)
    assert pg.frame_count == len(want) and scene.frame_end - scene.frame_start + 1 == len(want)
    scene.frame_set(scene.frame_start)
    d = want.read(0)[::2, ::2]
    assert len(pg.preview.data.vertices) == int((d > 0).sum()) > 0


def test_reopen_keeps_the_import_options(scene, ext, takes):
    """A TUM folder needs --intrinsics: the take cache cleared (file reload), the preview still finds it."""
    import bpy
    ti = import_module(ext.__name__ + ".operators.take_import")
    path, _, opt = takes["tum"]
    assert bpy.ops.smd_handcap.import_take(directory=str(path), intrinsics=opt) == {"FINISHED"}
    ti._takes.clear()
    take = ti.open_take(str(path))
    assert take.intrinsics.fx == pytest.approx(520.9 * 64 / 640)


def test_import_bad_file_is_one_error(scene, tmp_path):
    import bpy
    bad = tmp_path / "broken.bag"
    bad.write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 40)
    with pytest.raises(RuntimeError, match="broken.bag"):
        bpy.ops.smd_handcap.import_take(filepath=str(bad))


@pytest.mark.slow
def test_headless_track_accepts_a_bag(ext, tmp_path):
    from smd_handcap.io.formats.writers import write_bag
    from smd_handcap.io.take import Take
    from smd_handcap.synth import synth_take
    src = Take.open(synth_take(tmp_path / "synth", frames=3, width=160, height=120))
    bag = write_bag(tmp_path / "hand.bag", src.intrinsics, (f.depth for f in src.frames()))
    cli = import_module(ext.__name__ + ".operators.cli")
    blend = tmp_path / "out.blend"
    assert cli.execute(["track", str(bag), "--save", str(blend), "--quiet", "--forward"]) == 0
    assert blend.is_file() and blend.stat().st_size > 0
