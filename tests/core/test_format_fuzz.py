"""Property tests: random bytes, random corruptions of valid files and random arrays thrown at
every reader. Opening and reading every frame may only raise the documented error types
(TakeError for the take, FrameError for a frame), never anything else."""
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from smd_handcap.depth.camera import Intrinsics
from smd_handcap.io.formats import TakeOptions
from smd_handcap.io.formats.writers import kinect_calibration, write_bag, write_mkv
from smd_handcap.io.take import FrameError, Take, TakeError
from tests.core.format_writers import plane, write_r3d

# derandomized: the same examples on every run (a CI run must not pass or fail by chance);
# cases a random run once found are pinned with @example
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])
OPTS = TakeOptions(intrinsics="20,20,7.5,5.5")
K16 = Intrinsics(16, 12, 20.0, 20.0, 7.5, 5.5, 0.001, 30.0)


def exercise(path, fmt=None, options=OPTS):
    """Open and read every frame; only TakeError / FrameError may come out."""
    try:
        take = Take.open(path, fmt, options)
    except TakeError as exc:
        assert str(exc)
        return
    for fr in take.frames():
        assert fr.ok or fr.error
    for i in range(min(len(take), 3)):
        try:
            take.read(i)
        except FrameError:
            pass


@pytest.fixture(scope="module")
def valid(tmp_path_factory):
    d = tmp_path_factory.mktemp("valid")
    frames = [plane(12, 16, k) for k in range(3)]
    return {
        "bag": write_bag(d / "v.bag", K16, frames).read_bytes(),
        "bag-lz4": write_bag(d / "z.bag", K16, frames, compression="lz4").read_bytes(),
        "mkv": write_mkv(d / "v.mkv", [plane(288, 320)], mode="NFOV_2X2BINNED",
                         calibration=kinect_calibration(250, 250, 160, 140, "NFOV_2X2BINNED")).read_bytes(),
        "r3d": write_r3d(d / "v.r3d", frames, rgb=(16, 12), K=(20, 20, 7.5, 5.5)).read_bytes(),
    }


SUFFIX = {"bag": ".bag", "bag-lz4": ".bag", "mkv": ".mkv", "r3d": ".r3d"}


@SETTINGS
@given(data=st.binary(max_size=2000), suffix=st.sampled_from([".bag", ".mkv", ".r3d", ".npy", ".npz", ".png"]))
def test_random_bytes(tmp_path, data, suffix):
    p = tmp_path / f"x{suffix}"
    p.write_bytes(data)
    exercise(p)
    for fmt in ("realsense", "kinect", "record3d", "stack"):
        exercise(p, fmt)


@SETTINGS
@given(kind=st.sampled_from(sorted(SUFFIX)), cut=st.floats(0, 1),
       flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), max_size=8))
def test_corrupted_valid_files(tmp_path, valid, kind, cut, flips):
    data = bytearray(valid[kind])
    for where, byte in flips:
        data[int(where * (len(data) - 1))] = byte
    data = data[:max(1, int(cut * len(data)))] if cut < 0.98 else data
    p = tmp_path / f"c{SUFFIX[kind]}"
    p.write_bytes(bytes(data))
    exercise(p, options=TakeOptions())


@SETTINGS
@given(arr=hnp.arrays(dtype=st.sampled_from([np.uint8, np.uint16, np.int32, np.float16, np.float32,
                                             np.float64, np.bool_, np.complex64]),
                      shape=hnp.array_shapes(min_dims=1, max_dims=4, max_side=6)),
       npz=st.booleans())
def test_random_arrays_as_stacks(tmp_path, arr, npz):
    p = tmp_path / ("a.npz" if npz else "a.npy")
    if npz:
        np.savez(p, depth=arr)
    else:
        np.save(p, arr)
    exercise(p)


@SETTINGS
@given(arr=hnp.arrays(dtype=st.sampled_from([np.uint8, np.uint16, np.float32]),
                      shape=st.sampled_from([(12, 16), (12, 16, 3), (4, 4)]),
                      elements=None))
def test_random_images_in_a_sequence(tmp_path, arr):
    import cv2
    d = tmp_path / "seq"
    d.mkdir(exist_ok=True)
    for f in d.iterdir():
        f.unlink()
    np.save(d / "000000.npy", plane(12, 16))
    if arr.dtype == np.float32:
        np.save(d / "000001.npy", arr)
    else:
        np.save(d / "000001.npy", arr)
        cv2.imwrite(str(tmp_path / "img.png"), arr)
    exercise(d)


def test_npz_with_a_zip_bomb_like_member_name(tmp_path):
    p = tmp_path / "x.npz"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("depth.npy", b"\x93NUMPY\x01\x00" + b"\xff\xff" + b"{")
    with pytest.raises(TakeError):
        Take.open(p, options=OPTS)


@SETTINGS
@given(text=st.text(max_size=300), target=st.sampled_from(["depth.txt", "odometry.csv", "camera_matrix.csv",
                                                           "metadata.json"]))
def test_random_text_in_folder_formats(tmp_path, text, target):
    """TUM's list, Stray's CSVs, the Record3D export's metadata: random text in each."""
    from tests.core.format_writers import write_r3d_export, write_stray, write_tum
    frames = [plane(12, 16, k) for k in range(2)]
    root = tmp_path / "f"
    if root.exists():
        import shutil
        shutil.rmtree(root)
    if target == "depth.txt":
        write_tum(root, frames)
    elif target == "metadata.json":
        write_r3d_export(root, frames, rgb=(16, 12), K=(20, 20, 7.5, 5.5))
    else:
        write_stray(root, frames, rgb=(16, 12), K=(20, 20, 7.5, 5.5))
    (root / target).write_text(text, encoding="utf-8")
    exercise(root, options=TakeOptions(intrinsics="tum-ros") if target == "depth.txt" else TakeOptions())


@SETTINGS
@given(data=st.binary(max_size=600), suffix=st.sampled_from([".exr", ".png", ".pgm", ".tif", ".npy"]))
@example(data=b"PK\x03\x04", suffix=".npy")          # a zip's magic as a .npy: np.load tried .npz
def test_random_bytes_as_a_frame(tmp_path, data, suffix):
    """A frame file of random bytes in a sequence, first (the take fails) or second (that frame is lost)."""
    import cv2
    d = tmp_path / "seq"
    if d.exists():
        import shutil
        shutil.rmtree(d)
    d.mkdir()
    good = np.rint(plane(12, 16) * 1000).astype(np.uint16)
    if suffix == ".npy":
        np.save(d / "000000.npy", good)
    elif suffix == ".exr":
        import OpenEXR
        OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                     {"Z": plane(12, 16)}).write(str(d / "000000.exr"))
    else:
        cv2.imwrite(str(d / f"000000{suffix}"), good)
    (d / f"000001{suffix}").write_bytes(data)
    exercise(d)
    (d / f"000000{suffix}").write_bytes(data)
    exercise(d)
