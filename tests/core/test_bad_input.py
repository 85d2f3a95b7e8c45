"""Bad takes through `track`: a fault that stops the take exits 1 with one line naming the
file; a bad frame in the middle is marked lost with its file name in `errors`, and the frames
before and after it are still tracked and written."""
import shutil

import cv2
import numpy as np
import pytest

from smd_handcap.cli import main
from smd_handcap.io.results import load_result
from smd_handcap.synth import synth_take

pytestmark = pytest.mark.slow      # tracks whole takes: left out by `make test-fast`

FRAMES = 6
BAD = 2          # the frame broken in mid-take cases


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return synth_take(tmp_path_factory.mktemp("bad") / "base", frames=FRAMES, width=160, height=120)


@pytest.fixture()
def take(base, tmp_path):
    return shutil.copytree(base, tmp_path / "take")


def _frame(take, i):
    return take / "depth" / f"{i:06d}.png"


def _fails(take, tmp_path, capsys, *names):
    out = tmp_path / "r.npz"
    assert main(["track", str(take), "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.strip().count("\n") == 0, err
    for name in names:
        assert name in err, err
    assert not out.exists()
    return err


def _survives(take, tmp_path, *why):
    out = tmp_path / "r.npz"
    assert main(["track", str(take), "--out", str(out), "--quiet"]) == 0
    r = load_result(out)
    assert len(r["lost"]) == FRAMES and r["frames"].tolist() == list(range(FRAMES))
    assert r["lost"][BAD] and r["iterations"][BAD] == 0
    assert r["errors"][BAD].startswith(f"{BAD:06d}.png: "), r["errors"][BAD]
    for w in why:
        assert w in r["errors"][BAD], r["errors"][BAD]
    # finished work is kept: frames around the bad one were tracked (the optimiser ran)
    # and at least one frame on each side holds the hand
    others = [i for i in range(FRAMES) if i != BAD]
    assert (r["iterations"][others] > 0).all(), r["iterations"]
    assert not r["lost"][:BAD].all() and not r["lost"][BAD + 1:].all(), r["errors"]
    # lost frames have no keypoints (NaN), every other frame has them
    assert np.isnan(r["keypoints"][r["lost"]]).all() and np.isfinite(r["keypoints"][~r["lost"]]).all()
    return r


def _write_8bit(path, like):
    img = cv2.imread(str(like), cv2.IMREAD_UNCHANGED)
    assert cv2.imwrite(str(path), (img // 4).astype(np.uint8))


# ----- faults that stop the take --------------------------------------------------------

def test_missing_intrinsics(take, tmp_path, capsys):
    (take / "intrinsics.json").unlink()
    _fails(take, tmp_path, capsys, "intrinsics.json", "not found")


def test_broken_intrinsics(take, tmp_path, capsys):
    (take / "intrinsics.json").write_text('{"width": 160, "height": 120, "fx": -1}')
    _fails(take, tmp_path, capsys, "intrinsics.json", "missing key")


def test_empty_depth_folder(take, tmp_path, capsys):
    for p in (take / "depth").iterdir():
        p.unlink()
    _fails(take, tmp_path, capsys, "depth", "no depth frames")


def test_missing_depth_folder(take, tmp_path, capsys):
    shutil.rmtree(take / "depth")
    _fails(take, tmp_path, capsys, "depth", "not found")


def test_8bit_first_frame(take, tmp_path, capsys):
    _write_8bit(_frame(take, 0), _frame(take, 0))
    _fails(take, tmp_path, capsys, "000000.png", "16-bit", "8-bit")


def test_corrupt_first_frame(take, tmp_path, capsys):
    _frame(take, 0).write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 20)
    _fails(take, tmp_path, capsys, "000000.png", "corrupt")


def test_take_not_found(tmp_path, capsys):
    _fails(tmp_path / "nowhere", tmp_path, capsys, "nowhere", "not found")


# ----- faults in the middle: lost frame, the take goes on ------------------------------

def test_8bit_frame_mid_take(take, tmp_path):
    _write_8bit(_frame(take, BAD), _frame(take, BAD))
    _survives(take, tmp_path, "16-bit")


def test_frame_of_another_size_mid_take(take, tmp_path):
    img = cv2.imread(str(_frame(take, BAD)), cv2.IMREAD_UNCHANGED)
    assert cv2.imwrite(str(_frame(take, BAD)), cv2.resize(img, (80, 60), interpolation=cv2.INTER_NEAREST))
    _survives(take, tmp_path, "80x60", "160x120")


def test_frame_without_depth_mid_take(take, tmp_path):
    assert cv2.imwrite(str(_frame(take, BAD)), np.zeros((120, 160), np.uint16))
    _survives(take, tmp_path, "no depth")


def test_corrupt_frame_mid_take(take, tmp_path):
    _frame(take, BAD).write_bytes(b"not a png")
    _survives(take, tmp_path, "corrupt")
