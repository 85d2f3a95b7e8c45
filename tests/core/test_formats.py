"""Camera formats (smd_handcap/io/formats): the two real recordings read as their README says,
files written per each format's public docs read back exactly, detection, the info/convert
commands, track accepting each path, and every kind of bad input's one clear message."""
import json
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from smd_handcap.cli import main
from smd_handcap.depth.camera import Intrinsics
from smd_handcap.io.formats import TakeOptions, describe, detect
from smd_handcap.io.formats.writers import kinect_calibration, write_bag, write_mkv
from smd_handcap.io.take import FrameError, Take, TakeError, write_take
from tests.core.format_writers import plane, write_r3d, write_r3d_export, write_stray, write_tum

ASSETS = Path(__file__).resolve().parents[1] / "assets"   # copied from shared/formats with their licences
BAG = ASSETS / "formats" / "realsense-bag" / "single_depth_color_640x480.bag"
MKV = ASSETS / "formats" / "azure-kinect-mkv" / "recording.mkv"
K64 = Intrinsics(64, 48, 52.0, 53.0, 31.7, 23.2, 0.001, 15.0)


# ----- the real recordings (values from tests/assets/formats/README.md) --------------------

def test_realsense_sample():
    take = Take.open(BAG)
    assert take.format == "realsense" and len(take) == 2
    i = take.intrinsics
    assert (i.width, i.height) == (640, 480)
    assert (i.fx, i.fy, i.cx, i.cy) == pytest.approx((390.431, 390.431, 331.388, 242.187), abs=1e-3)
    assert take.depth_unit == 0.001 and take.meta["file_version"] == 3
    d = take.read(0)
    assert d.dtype == np.float32 and d.shape == (480, 640)
    assert d[d > 0].min() == pytest.approx(0.341, abs=1e-4) and d.max() == pytest.approx(3.182, abs=1e-3)
    assert (d == 0).mean() == pytest.approx(0.067, abs=0.001)
    assert take.colour is not None and len(take.colour) == 2


def test_kinect_sample():
    take = Take.open(MKV)
    assert take.format == "kinect" and len(take) == 1 and take.meta["depth_mode"] == "NFOV_UNBINNED"
    i = take.intrinsics
    assert (i.width, i.height, i.fps) == (640, 576, 5.0)
    assert (i.fx, i.fy, i.cx, i.cy) == pytest.approx((504.608, 504.733, 332.781, 348.830), abs=1e-3)
    d = take.read(0)
    assert d[d > 0].min() == pytest.approx(0.165) and d.max() == pytest.approx(3.690)
    assert (d == 0).mean() == pytest.approx(0.235, abs=0.001)


def test_kinect_reader_agrees_with_pyav():
    av = pytest.importorskip("av")
    with av.open(str(MKV)) as c:
        stream = next(s for s in c.streams.video if s.metadata.get("title") == "DEPTH")
        packet = next(p for p in c.demux(stream) if p.size)
        mm = np.frombuffer(bytes(packet), ">u2").reshape(576, 640)
    assert np.array_equal(Take.open(MKV).read(0), mm.astype(np.float32) * np.float32(0.001))


def test_info_json_of_samples(capsys):
    assert main(["info", str(BAG), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert list(d)[:11] == ["format", "frames", "width", "height", "fps", "fx", "fy", "cx", "cy",
                            "depth_min_m", "depth_max_m"]
    assert d["format"] == "realsense" and d["frames"] == 2
    assert d["depth_min_m"] == pytest.approx(0.341, abs=1e-4) and d["depth_max_m"] == pytest.approx(3.182, abs=1e-3)
    assert main(["info", str(MKV)]) == 0
    out = capsys.readouterr().out
    assert "kinect" in out and "640x576" in out and "0.165-3.690 m" in out


# ----- written per the formats' docs --------------------------------------------------------

FRAMES = [plane(48, 64, k) for k in range(4)]


@pytest.mark.parametrize("compression", ["none", "lz4"])
@pytest.mark.parametrize("version", [2, 3, 4])
def test_bag_roundtrip(tmp_path, version, compression):
    path = write_bag(tmp_path / "t.bag", K64, FRAMES, version=version, compression=compression,
                     depth_unit=0.00025)
    take = Take.open(path)
    assert take.intrinsics.fx == 52.0 and take.intrinsics.cy == pytest.approx(23.2)
    assert take.depth_unit == 0.00025 and take.intrinsics.fps == 15
    got = [f.depth for f in take.frames()]
    for g, want in zip(got, FRAMES):
        assert np.abs(g - want).max() <= 0.000125 + 1e-6       # quantised to the L515-like 0.25 mm
    assert np.array_equal(take.read(2), got[2])


def test_plain_ros_bag_depthai_style(tmp_path):
    path = write_bag(tmp_path / "oak.bag", K64, FRAMES, ros_topic="/oak/stereo/depth")
    take = Take.open(path)
    assert take.format == "realsense" and len(take) == 4 and take.intrinsics.fx == 52.0
    assert take.intrinsics.fps == pytest.approx(15.0)
    assert np.abs(take.read(3) - FRAMES[3]).max() <= 0.0005 + 1e-6


def test_bag_file_version_5_refused(tmp_path):
    path = write_bag(tmp_path / "t.bag", K64, FRAMES[:1], version=5)
    with pytest.raises(TakeError, match="file version 5"):
        Take.open(path)


@pytest.mark.parametrize("mode", ["NFOV_2X2BINNED", "NFOV_UNBINNED", "WFOV_2X2BINNED", "WFOV_UNBINNED"])
def test_mkv_modes(tmp_path, mode):
    from smd_handcap.io.formats.kinect import MODES
    w, h = MODES[mode][:2]
    cal = kinect_calibration(0.79 * w, 0.8 * w, w / 2 + 1.25, h / 2 - 3.5, mode)
    frames = [plane(h, w, k) for k in range(3)]
    take = Take.open(write_mkv(tmp_path / "t.mkv", frames, mode=mode, calibration=cal, fps=15))
    i = take.intrinsics
    assert (i.width, i.height, i.fps) == (w, h, 15.0)
    assert (i.fx, i.fy, i.cx, i.cy) == pytest.approx((0.79 * w, 0.8 * w, w / 2 + 1.25, h / 2 - 3.5), abs=1e-6)
    assert np.abs(take.read(2) - frames[2]).max() <= 0.0005 + 1e-6


def test_r3d(tmp_path):
    conf = [np.full((48, 64), 2, np.uint8) for _ in FRAMES]
    conf[1][:10] = 0                           # low confidence: dropped by default
    take = Take.open(write_r3d(tmp_path / "a.r3d", FRAMES, conf=conf))
    assert take.format == "record3d" and len(take) == 4
    i = take.intrinsics
    s = 64 / 1920
    assert (i.fx, i.fy) == pytest.approx((1400 * s, 1401 * s))
    assert (i.cx, i.cy) == pytest.approx(((955 + 0.5) * s - 0.5, (725 + 0.5) * s - 0.5))
    assert i.fps == 60
    assert np.array_equal(take.read(0), FRAMES[0])
    d1 = take.read(1)
    assert (d1[:10] == 0).all() and np.array_equal(d1[10:], FRAMES[1][10:])
    keep_all = Take.open(tmp_path / "a.r3d", options=TakeOptions(confidence=0))
    assert np.array_equal(keep_all.read(1), FRAMES[1])


def test_r3d_nan_is_no_data(tmp_path):
    d = FRAMES[0].copy()
    d[5, 5] = np.nan
    take = Take.open(write_r3d(tmp_path / "a.r3d", [d]))
    assert take.read(0)[5, 5] == 0.0


@pytest.mark.parametrize("half", [False, True])
def test_r3d_exr_export(tmp_path, half):
    root = write_r3d_export(tmp_path / "exp", FRAMES, half=half)
    take = Take.open(root)
    assert take.format == "record3d-export" and len(take) == 4
    assert take.intrinsics.fx == pytest.approx(1400 * 64 / 1920)
    tol = 0.001 if half else 1e-7
    assert np.abs(take.read(3) - FRAMES[3]).max() <= tol


@pytest.mark.parametrize("per_frame_K", [False, True])
def test_stray(tmp_path, per_frame_K):
    frames = [plane(192, 256, k) for k in range(3)]
    conf = [np.full((192, 256), 2, np.uint8) for _ in frames]
    conf[0][:, :8] = 0
    root = write_stray(tmp_path / "s", frames, conf=conf, per_frame_K=per_frame_K)
    take = Take.open(root)
    assert take.format == "stray" and len(take) == 3
    s = 256 / 1920
    i = take.intrinsics
    assert (i.fx, i.cx, i.cy) == pytest.approx((1400 * s, (955 + 0.5) * s - 0.5, (725 + 0.5) * s - 0.5))
    assert i.fps == pytest.approx(60.0, rel=1e-3)
    d0 = take.read(0)
    assert (d0[:, :8] == 0).all() and np.abs(d0[:, 8:] - frames[0][:, 8:]).max() <= 0.0005 + 1e-6


def test_stray_old_npy_and_rgb_size_from_mp4(tmp_path):
    frames = [plane(192, 256, k) for k in range(2)]
    root = write_stray(tmp_path / "s", frames, npy=True, rgb=(1280, 960), K=(900.0, 900.0, 640.0, 480.0))
    take = Take.open(root)
    assert take.intrinsics.fx == pytest.approx(900 * 256 / 1280)
    assert np.abs(take.read(1) - frames[1]).max() <= 0.0005 + 1e-6


def test_stray_gap_is_a_missing_frame(tmp_path):
    frames = [plane(192, 256, k) for k in range(4)]
    take = Take.open(write_stray(tmp_path / "s", frames, skip=(2,)))
    assert len(take) == 4
    got = list(take.frames())
    assert [f.ok for f in got] == [True, True, False, True]
    assert "missing" in got[2].error


def test_tum(tmp_path):
    frames = [plane(48, 64, k) for k in range(3)]
    root = write_tum(tmp_path / "tum", frames)
    with pytest.raises(TakeError, match="--intrinsics"):
        Take.open(root)
    take = Take.open(root, options=TakeOptions(intrinsics="tum-fr1"))
    assert take.format == "tum" and take.intrinsics.fx == pytest.approx(517.3 * 64 / 640)
    assert take.intrinsics.fps == pytest.approx(30.0, rel=1e-3)
    assert np.abs(take.read(2) - frames[2]).max() <= 0.0001 + 1e-6
    t2 = Take.open(root, options=TakeOptions(intrinsics="60,61,31.5,23.5"))
    assert (t2.intrinsics.fx, t2.intrinsics.fy) == (60, 61)


def test_image_sequences_pgm_exr_npy(tmp_path):
    import OpenEXR
    frames = [plane(48, 64, k) for k in range(3)]
    for kind in ("pgm", "exr", "npy", "tif"):
        d = tmp_path / kind
        d.mkdir()
        for i, f in enumerate(frames):
            p = d / f"frame_{i + 7}.{kind}"
            if kind == "exr":
                OpenEXR.File({"compression": OpenEXR.PIZ_COMPRESSION, "type": OpenEXR.scanlineimage},
                             {"Z": f}).write(str(p))
            elif kind == "npy":
                np.save(p, f)
            else:
                assert cv2.imwrite(str(p), np.rint(f * 1000).astype(np.uint16))
        take = Take.open(d, options=TakeOptions(intrinsics="52,53,31.7,23.2"))
        assert take.format == "sequence" and len(take) == 3, kind
        tol = 0.0005 + 1e-6 if kind in ("pgm", "tif") else 1e-7
        assert np.abs(take.read(1) - frames[1]).max() <= tol, kind


def test_sequence_without_intrinsics_names_the_flag(tmp_path):
    (tmp_path / "seq").mkdir()
    cv2.imwrite(str(tmp_path / "seq" / "0.png"), np.full((4, 6), 500, np.uint16))
    with pytest.raises(TakeError, match="intrinsics.json: not found, so no intrinsics.*--intrinsics"):
        Take.open(tmp_path / "seq")


def test_nyu_preset(tmp_path):
    mm = np.rint(plane(480, 640) * 1000).astype(np.uint16)
    rgb = np.zeros((480, 640, 3), np.uint8)          # NYU: R unused, G = high byte, B = low byte
    rgb[..., 1], rgb[..., 2] = mm >> 8, mm & 0xFF
    (tmp_path / "nyu").mkdir()
    cv2.imwrite(str(tmp_path / "nyu" / "depth_1_0000001.png"), rgb[..., ::-1])   # cv2 writes BGR
    take = Take.open(tmp_path / "nyu", "nyu")
    assert take.format == "nyu" and take.intrinsics.fx == pytest.approx(588.036865)
    assert np.array_equal(take.read(0), mm.astype(np.float32) * np.float32(0.001))
    with pytest.raises(TakeError, match="single-channel"):   # the same PNGs without --format nyu
        Take.open(tmp_path / "nyu", options=TakeOptions(intrinsics="nyu"))


def test_stacks_npy_npz(tmp_path):
    stack = np.stack([np.rint(f * 1000).astype(np.uint16) for f in FRAMES])
    np.save(tmp_path / "s.npy", stack)
    take = Take.open(tmp_path / "s.npy", options=TakeOptions(intrinsics="52,53,31.7,23.2"))
    assert take.format == "stack" and len(take) == 4
    assert np.array_equal(take.read(3), stack[3] * np.float32(0.001))
    for save in (np.savez, np.savez_compressed):
        p = tmp_path / f"{save.__name__}.npz"
        save(p, depth=np.stack(FRAMES), fx=52.0, fy=53.0, cx=31.7, cy=23.2, fps=10.0)
        take = Take.open(p)
        assert take.intrinsics.fps == 10.0 and len(take) == 4
        assert [np.array_equal(f.depth, g) for f, g in zip(take.frames(), FRAMES)] == [True] * 4
        assert np.array_equal(take.read(2), FRAMES[2])


def test_detection(tmp_path):
    write_take(tmp_path / "take", K64, FRAMES)
    write_tum(tmp_path / "tum", FRAMES)
    write_stray(tmp_path / "stray", [plane(192, 256)])
    write_r3d(tmp_path / "x.r3d", FRAMES[:1])
    write_bag(tmp_path / "renamed.dat", K64, FRAMES[:1])     # by content, not name
    write_mkv(tmp_path / "k.mkv", [plane(576, 640)], calibration=kinect_calibration(500, 500, 320, 290))
    np.save(tmp_path / "s.npy", np.zeros((1, 2, 2), np.uint16))
    got = {p: detect(tmp_path / p) for p in ("take", "tum", "stray", "x.r3d", "renamed.dat", "k.mkv", "s.npy")}
    assert got == {"take": "take", "tum": "tum", "stray": "stray", "x.r3d": "record3d",
                   "renamed.dat": "realsense", "k.mkv": "kinect", "s.npy": "stack"}


def test_convert_streams_into_the_exchange_format(tmp_path, capsys):
    out = tmp_path / "conv"
    assert main(["convert", str(BAG), str(out)]) == 0
    take = Take.open(out)
    assert take.format == "png" and len(take) == 2
    assert take.intrinsics.fx == pytest.approx(390.431, abs=1e-3)
    assert np.array_equal(take.read(1), Take.open(BAG).read(1))
    assert main(["convert", str(BAG), str(out)]) == 1       # no silent overwrite
    assert "already holds a take" in capsys.readouterr().err


def test_formats_memory_flat(tmp_path):
    import tracemalloc
    n = 200                                      # 15 MB of float32 depth in all
    path = write_bag(tmp_path / "long.bag", Intrinsics.default(160, 120), (plane(120, 160, k % 5) for k in range(n)))
    take = Take.open(path)
    tracemalloc.start()
    peak_of = []
    for fr in take.frames():
        assert fr.ok
        peak_of.append(tracemalloc.get_traced_memory()[1])
    tracemalloc.stop()
    frame_bytes = 160 * 120 * 4
    assert peak_of[-1] < 5_000_000 < n * frame_bytes     # a chunk and a few frames ahead, not the take
    assert peak_of[-1] <= peak_of[n // 4] * 1.2          # and not growing with the frames read


# ----- bad input: one message naming the file, or a lost frame ------------------------------

def _msg(path, **kw):
    with pytest.raises(TakeError) as exc:
        Take.open(path, **kw)
    return str(exc.value)


def test_truncated_files(tmp_path):
    write_bag(tmp_path / "t.bag", K64, FRAMES)
    write_mkv(tmp_path / "t.mkv", [plane(576, 640)], calibration=kinect_calibration(500, 500, 320, 290))
    write_r3d(tmp_path / "t.r3d", FRAMES)
    for name in ("t.bag", "t.mkv", "t.r3d"):
        data = (tmp_path / name).read_bytes()
        (tmp_path / f"cut_{name}").write_bytes(data[:len(data) // 3])
        msg = _msg(tmp_path / f"cut_{name}")
        assert f"cut_{name}" in msg, msg
        (tmp_path / f"empty_{name}").write_bytes(b"")
        assert "empty" in _msg(tmp_path / f"empty_{name}")


def test_bag_without_depth_stream(tmp_path):
    path = write_bag(tmp_path / "colour.bag", K64, FRAMES[:1], depth_stream=False)
    assert "no depth stream" in _msg(path)


def test_bag_without_camera_info(tmp_path):
    path = write_bag(tmp_path / "t.bag", K64, FRAMES[:1], camera_info=False)
    assert "camera_info" in _msg(path)


def test_mkv_without_depth_track_or_calibration(tmp_path):
    cal = kinect_calibration(500, 500, 320, 290)
    no_track = write_mkv(tmp_path / "a.mkv", [plane(576, 640)], calibration=cal, tags=False, depth_track_name="IR")
    assert "no depth track" in _msg(no_track)
    no_cal = write_mkv(tmp_path / "b.mkv", [plane(576, 640)], calibration=None)
    assert "calibration.json" in _msg(no_cal)


def test_red_r3d(tmp_path):
    p = tmp_path / "A001_C002.R3D"
    p.write_bytes(struct_red())
    assert "RED camera" in _msg(p)


def struct_red():
    return (1024).to_bytes(4, "big") + b"RED2" + bytes(100)


def test_colour_and_8bit_where_depth_is_expected(tmp_path):
    for name, img in (("rgb", np.zeros((48, 64, 3), np.uint8)), ("grey8", np.zeros((48, 64), np.uint8))):
        d = tmp_path / name
        d.mkdir()
        cv2.imwrite(str(d / "000000.png"), img)
        msg = _msg(d, options=TakeOptions(intrinsics="52,53,31.7,23.2"))
        assert "000000.png" in msg and ("8-bit" in msg or "single-channel" in msg), msg


def test_frames_of_different_sizes_are_lost(tmp_path):
    d = tmp_path / "seq"
    d.mkdir()
    for i in range(3):
        cv2.imwrite(str(d / f"{i}.png"), np.full((48, 64) if i != 1 else (40, 64), 600, np.uint16))
    take = Take.open(d, options=TakeOptions(intrinsics="52,53,31.7,23.2"))
    got = list(take.frames())
    assert [f.ok for f in got] == [True, False, True] and "64x40" in got[1].error


def test_gaps_and_empty_folder(tmp_path):
    d = tmp_path / "seq"
    d.mkdir()
    assert "empty folder" in _msg(d)
    for i in (3, 4, 6):
        cv2.imwrite(str(d / f"depth_{i}.png"), np.full((48, 64), 600, np.uint16))
    take = Take.open(d, options=TakeOptions(intrinsics="52,53,31.7,23.2"))
    assert len(take) == 4 and [f.ok for f in take.frames()] == [True, True, False, True]


@pytest.mark.parametrize("K,words", [((-5.0, 53.0, 31.7, 23.2), "focal length"),
                                     ((52.0, 53.0, 90.0, 23.2), "outside"),
                                     ((52.0, 53.0, 31.7, -40.0), "outside"),
                                     ((1e9, 53.0, 31.7, 23.2), "absurd")])
def test_bad_intrinsics(tmp_path, K, words):
    msg = _msg(write_bag(tmp_path / "t.bag", K64, FRAMES[:1]), options=TakeOptions(intrinsics=",".join(map(str, K))))
    assert words in msg and "t.bag" in msg
    d = tmp_path / "r"
    d.mkdir()
    fx, fy, cx, cy = K
    msg = _msg(write_r3d(d / "a.r3d", FRAMES[:1], rgb=(64, 48), K=K))
    assert words in msg and "a.r3d" in msg


def test_nan_inf_depth(tmp_path):
    bad = FRAMES[1].copy()
    bad[3, 3] = np.inf
    take = Take.open(write_r3d(tmp_path / "a.r3d", [FRAMES[0], bad, FRAMES[2]]))
    got = list(take.frames())
    assert [f.ok for f in got] == [True, False, True] and "infinite" in got[1].error
    with pytest.raises(FrameError, match="infinite"):
        take.read(1)


def test_object_arrays_in_npz_refused(tmp_path):
    p = tmp_path / "o.npz"
    np.savez(p, depth=np.array([[[1, 2]], [[3, 4]]], dtype=object))
    assert "object array" in _msg(p)


def test_corrupt_frame_in_a_bag_is_lost_rest_read(tmp_path):
    path = write_bag(tmp_path / "t.bag", K64, FRAMES, compression="none")
    data = bytearray(path.read_bytes())
    enc = data.find(b"mono16", data.find(b"mono16") + 1)       # the second frame's encoding
    data[enc:enc + 6] = b"rgb8\0\0"
    path.write_bytes(bytes(data))
    got = list(Take.open(path).frames())
    assert [f.ok for f in got] == [True, False, True, True], [f.error for f in got]


def test_r3d_that_is_a_plain_zip(tmp_path):
    p = tmp_path / "x.r3d"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("readme.txt", "hi")
    assert "x.r3d" in _msg(p)


@pytest.mark.slow
def test_track_accepts_a_camera_file(tmp_path):
    """track reads a .bag directly (a tiny one: the hand is not there, the frames are lost or not,
    but the run completes and writes one row per frame)."""
    from smd_handcap.io.results import load_result
    path = write_bag(tmp_path / "t.bag", Intrinsics.default(80, 60), [plane(60, 80, k) for k in range(2)])
    out = tmp_path / "r.npz"
    assert main(["track", str(path), "--out", str(out), "--quiet", "--forward", "--iterations", "2",
                 "--size-frames", "0"]) == 0
    assert len(load_result(out)["frames"]) == 2


def test_describe_counts_lost_frames(tmp_path):
    d = tmp_path / "seq"
    d.mkdir()
    for i in (0, 2):
        cv2.imwrite(str(d / f"{i}.png"), np.full((48, 64), 600, np.uint16))
    info = describe(Take.open(d, options=TakeOptions(intrinsics="52,53,31.7,23.2")))
    assert info["frames"] == 3 and info["frames_lost"] == 1 and info["depth_min_m"] == pytest.approx(0.6)


def test_colour_frames_of_the_samples_and_r3d(tmp_path):
    bag, mkv = Take.open(BAG), Take.open(MKV)
    c = bag.read_colour(1)
    assert c.shape == (480, 640, 3) and c.dtype == np.uint8 and 50 < c.mean() < 200
    c = mkv.read_colour(0)                       # the Kinect's MJPG colour track, 720p
    assert c.shape == (720, 1280, 3) and 50 < c.mean() < 200
    r3d = Take.open(write_r3d(tmp_path / "a.r3d", FRAMES))
    assert r3d.read_colour(2).shape == (8, 8, 3)
    assert Take.open(write_bag(tmp_path / "d.bag", K64, FRAMES[:1])).read_colour(0) is None


def test_convert_writes_a_lost_frame_empty_and_says_so(tmp_path, capsys):
    d = tmp_path / "seq"
    d.mkdir()
    for i in (0, 2):
        cv2.imwrite(str(d / f"{i}.png"), np.full((48, 64), 600, np.uint16))
    out = tmp_path / "conv"
    assert main(["convert", str(d), str(out), "--intrinsics", "52,53,31.7,23.2"]) == 0
    io = capsys.readouterr()
    assert "1 unreadable frame(s) written empty" in io.out and "frame 1:" in io.err
    got = list(Take.open(out).frames())
    assert [f.ok for f in got] == [True, False, True]        # still lost after conversion


def test_stray_colour_frames_come_from_its_video(tmp_path):
    """rgb.mp4 (one video frame per depth frame) is read through OpenCV's FFmpeg: the colour
    frame of depth frame i is video frame i, at the video's own size."""
    frames = [plane(192, 256, k) for k in range(3)]
    root = write_stray(tmp_path / "s", frames, rgb=None, K=(240.0, 240.0, 160.0, 120.0))
    colours = [(40, 90, 200), (200, 40, 90), (90, 200, 40)]                     # BGR per frame
    video = cv2.VideoWriter(str(root / "rgb.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 60.0, (320, 240))
    assert video.isOpened()
    for c in colours:
        video.write(np.full((240, 320, 3), c, np.uint8))
    video.release()
    take = Take.open(root)
    assert take.intrinsics.fx == pytest.approx(240 * 256 / 320)             # K scaled from the video's size
    for i in (2, 0, 1):                                                     # sought, then read on
        img = take.read_colour(i)
        assert img.shape == (240, 320, 3)
        assert np.abs(img.reshape(-1, 3).mean(0) - colours[i]).max() < 12, i
