"""Take format: writing, reading every supported format, and every bad input's message."""
import tracemalloc

import cv2
import numpy as np
import pytest

from smd_handcap.depth.camera import Intrinsics
from smd_handcap.io.take import Frame, FrameError, Take, TakeError, quantise, write_frame, write_take

K = Intrinsics.default(32, 24)


def ramp(k=0):
    """depth (24,32) m: a tilted plane with a hole, different per k."""
    v, u = np.mgrid[0:24, 0:32]
    d = 0.4 + 0.001 * u + 0.002 * v + 0.01 * k
    d[0, 0] = 0.0
    return d


def make_take(tmp_path, n=3, name="take"):
    return write_take(tmp_path / name, K, (ramp(k) for k in range(n)))


def test_write_read_roundtrip(tmp_path):
    root = make_take(tmp_path, 3)
    take = Take.open(root)
    assert len(take) == 3
    assert take.intrinsics == K
    assert [p.name for p in take.frame_paths] == ["000000.png", "000001.png", "000002.png"]
    d = take.read(1)
    assert d.dtype == np.float32 and d.shape == (24, 32)
    assert np.abs(d - ramp(1)).max() <= 0.0005 + 1e-6      # rounding to 1 mm
    assert d[0, 0] == 0.0
    img = cv2.imread(str(take.frame_paths[0]), cv2.IMREAD_UNCHANGED)
    assert img.dtype == np.uint16 and img.ndim == 2
    assert not [p for p in (root / "depth").iterdir() if p.name.startswith(".")]  # no temps


def test_write_take_start_and_quantise():
    d = np.array([[0.0004, 0.0005001, np.nan, -1.0, 70.0, 0.5]])
    q = quantise(d, Intrinsics(6, 1, 1, 1, 0, 0))
    assert q.dtype == np.uint16
    assert q.tolist() == [[0, 1, 0, 0, 65535, 500]]


def test_start_numbering_and_numeric_sort(tmp_path):
    root = tmp_path / "t"
    write_take(root, K, [ramp(0)], start=9)
    write_frame(root / "depth" / "000010.png", ramp(1), K)
    take = Take.open(root)
    assert [p.name for p in take.frame_paths] == ["000009.png", "000010.png"]
    # Frame numbers, not string order: depth_2 comes before depth_10.
    (root / "depth" / "000009.png").rename(root / "depth" / "depth_2.png")
    (root / "depth" / "000010.png").rename(root / "depth" / "depth_10.png")
    assert [p.name for p in Take.open(root).frame_paths] == ["depth_2.png", "depth_10.png"]


def test_write_frame_checks_size(tmp_path):
    with pytest.raises(ValueError, match="bad.png"):
        write_frame(tmp_path / "bad.png", np.zeros((5, 5)), K)


def test_tiff_frames(tmp_path):
    root = tmp_path / "tif"
    (root / "depth").mkdir(parents=True)
    K.save(root / "intrinsics.json")
    for k in range(2):
        cv2.imwrite(str(root / "depth" / f"{k:04d}.tiff"), quantise(ramp(k), K))
    take = Take.open(root)
    assert take.format == "tiff" and len(take) == 2
    assert np.abs(take.read(1) - ramp(1)).max() < 0.00051


def test_npy_frames_uint16_and_float(tmp_path):
    root = tmp_path / "npy"
    (root / "depth").mkdir(parents=True)
    K.save(root / "intrinsics.json")
    np.save(root / "depth" / "0.npy", quantise(ramp(0), K))
    f = ramp(1).astype(np.float32)
    f[3, 4] = np.nan
    np.save(root / "depth" / "1.npy", f)
    take = Take.open(root)
    assert take.format == "npy"
    assert np.abs(take.read(0) - ramp(0)).max() < 0.00051
    d1 = take.read(1)
    assert d1[3, 4] == 0.0 and d1[0, 0] == 0.0
    assert np.allclose(d1[5:, 5:], ramp(1)[5:, 5:])
    np.save(root / "depth" / "2.npy", np.full((24, 32), np.inf, np.float32))
    with pytest.raises(FrameError, match=r"2\.npy.*infinite"):
        Take.open(root).read(2)
    np.save(root / "depth" / "2.npy", np.zeros((24, 32), np.int8))
    with pytest.raises(FrameError, match=r"2\.npy.*int8"):
        Take.open(root).read(2)


# ----- take-level errors ---------------------------------------------------------------------

def test_missing_folder(tmp_path):
    with pytest.raises(TakeError, match="nothere.*not found"):
        Take.open(tmp_path / "nothere")


def test_missing_intrinsics(tmp_path):
    root = make_take(tmp_path)
    (root / "intrinsics.json").unlink()
    with pytest.raises(TakeError, match=r"intrinsics\.json.*not found"):
        Take.open(root)


def test_intrinsics_missing_key(tmp_path):
    root = make_take(tmp_path)
    (root / "intrinsics.json").write_text('{"width": 32, "height": 24, "fx": 1}')
    with pytest.raises(TakeError, match=r"intrinsics\.json.*missing key.*fy"):
        Take.open(root)


def test_empty_depth_folder(tmp_path):
    root = tmp_path / "empty"
    (root / "depth").mkdir(parents=True)
    K.save(root / "intrinsics.json")
    (root / "depth" / "notes.txt").write_text("not a frame")
    with pytest.raises(TakeError, match=r"empty.depth.*no depth frames"):
        Take.open(root)


def test_missing_depth_folder(tmp_path):
    root = tmp_path / "nodepth"
    root.mkdir()
    K.save(root / "intrinsics.json")
    with pytest.raises(TakeError, match=r"nodepth.depth.*not found"):
        Take.open(root)


def test_mixed_formats(tmp_path):
    root = make_take(tmp_path, 1)
    np.save(root / "depth" / "000001.npy", quantise(ramp(1), K))
    with pytest.raises(TakeError, match="mixed"):
        Take.open(root)


def test_first_frame_unreadable_stops_take(tmp_path):
    root = make_take(tmp_path, 2)
    (root / "depth" / "000000.png").write_bytes(np.random.default_rng(0).bytes(500))
    with pytest.raises(TakeError, match=r"first frame.*000000\.png.*corrupt"):
        Take.open(root)


def test_all_zero_first_frame_is_allowed_but_read_reports_it(tmp_path):
    root = write_take(tmp_path / "z", K, [np.zeros((24, 32)), ramp(1)])
    take = Take.open(root)
    with pytest.raises(FrameError, match=r"000000\.png.*no depth"):
        take.read(0)


# ----- frame-level errors: each message names the file -----------------------------------------

def bad_frame(tmp_path, writer):
    """A 3-frame take whose middle frame is replaced by `writer(path)`."""
    root = make_take(tmp_path, 3)
    path = root / "depth" / "000001.png"
    writer(path)
    return Take.open(root), path


@pytest.mark.parametrize("writer,words", [
    (lambda p: cv2.imwrite(str(p), np.full((24, 32), 100, np.uint8)), "16-bit.*8-bit"),
    (lambda p: cv2.imwrite(str(p), np.full((24, 32, 3), 100, np.uint8)), "single-channel.*3 channels.*RGB"),
    (lambda p: cv2.imwrite(str(p), np.full((24, 32, 3), 100, np.uint16)), "single-channel.*RGB"),
    (lambda p: cv2.imwrite(str(p), np.full((48, 64), 500, np.uint16)), "64x48.*32x24"),
    (lambda p: cv2.imwrite(str(p), np.zeros((24, 32), np.uint16)), "no depth at all"),
    (lambda p: p.write_bytes(np.random.default_rng(1).bytes(2000)), "corrupt"),
    (lambda p: p.write_bytes(b""), "corrupt"),
])
def test_bad_frame_messages(tmp_path, writer, words):
    take, path = bad_frame(tmp_path, writer)
    with pytest.raises(FrameError, match=words) as exc:
        take.read(1)
    assert str(path) in str(exc.value)
    assert exc.value.path == path
    assert isinstance(exc.value, ValueError)


def test_frames_stream_marks_bad_frame_and_goes_on(tmp_path):
    take, path = bad_frame(tmp_path, lambda p: p.write_bytes(b"garbage"))
    frames = take.frames()
    assert not isinstance(frames, (list, tuple))
    out = list(frames)
    assert [f.index for f in out] == [0, 1, 2]
    assert out[0].ok and out[2].ok and out[0].depth.shape == (24, 32)
    assert out[1].depth is None and "corrupt" in out[1].error and out[1].path == path
    assert isinstance(out[1], Frame)


def test_frames_memory_flat(tmp_path):
    Kb = Intrinsics.default(160, 120)
    frame = np.full((120, 160), 0.5)
    root = write_take(tmp_path / "long", Kb, (frame for _ in range(60)))
    take = Take.open(root)
    tracemalloc.start()
    peak_frames = []
    for f in take.frames():
        assert f.ok
        peak_frames.append(tracemalloc.get_traced_memory()[1])
    tracemalloc.stop()
    # A frame is 77 kB as float32; 60 kept frames would be > 4 MB.
    assert peak_frames[-1] < 1_000_000


def test_write_take_refuses_to_mix_with_old_frames(tmp_path):
    root = make_take(tmp_path, 3)
    with pytest.raises(FileExistsError, match="depth.*3 frame"):
        write_take(root, K, [ramp(0)])
    write_take(root, K, [ramp(5)], overwrite=True)
    take = Take.open(root)
    assert len(take) == 1 and np.abs(take.read(0) - ramp(5)).max() < 0.00051
