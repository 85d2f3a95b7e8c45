"""The core command line: synth -> track -> score on a small synthetic take, init files,
exit codes and one-line errors."""
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from smd_handcap.cli import main
from smd_handcap.eval.metrics import score
from smd_handcap.model import dofs

pytestmark = pytest.mark.slow      # tracks whole takes: left out by `make test-fast`

ROOT = Path(__file__).resolve().parents[2]
FRAMES = 5
BOTH_WAYS_FROM_TRUTH_MM = 5.0       # solved both ways from the true first pose (measured 1.1-1.5)
KEYS = {"keypoints": (FRAMES, 21, 3), "params": (FRAMES, 26), "lost": (FRAMES,),
        "seconds": (FRAMES,), "iterations": (FRAMES,), "residual_mm": (FRAMES,),
        "scale": (FRAMES,), "errors": (FRAMES,), "frames": (FRAMES,), "param_names": (26,)}


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "take"
    assert main(["synth", str(out), "--frames", str(FRAMES), "--width", "160", "--height", "120",
                 "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def tracked(take):
    out = take.parent / "result.npz"
    assert main(["track", str(take), "--out", str(out), "--quiet"]) == 0
    return out


def _one_line_error(capsys, *names):
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.strip().count("\n") == 0, err
    for name in names:
        assert name in err, err
    return err


def test_help_lists_the_subcommands():
    run = subprocess.run([sys.executable, "-m", "smd_handcap", "--help"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    for cmd in ("track", "synth", "score", "bake"):
        assert re.search(rf"^\s+{cmd}\s", run.stdout, re.M), run.stdout


def test_bake_delegates_to_the_blender_side(tmp_path):
    # a subprocess: bpy is imported only by the bake command and never into the test process
    run = subprocess.run([sys.executable, "-m", "smd_handcap", "bake", str(tmp_path / "nowhere"),
                          "--save", str(tmp_path / "x.blend")], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 1, run.stderr
    assert "Traceback" not in run.stderr and "nowhere" in run.stderr
    assert run.stderr.startswith("python -m smd_handcap bake: error:"), run.stderr


def test_synth_writes_a_take(take, capsys):
    assert sorted(p.name for p in (take / "depth").iterdir()) == [f"{i:06d}.png" for i in range(FRAMES)]
    with np.load(take / "gt.npz") as z:
        assert z["keypoints"].shape == (FRAMES, 21, 3)
    assert main(["synth", str(take.parent / "t2"), "--frames", "2", "--width", "64", "--height", "48",
                 "--perturb-fingers", "0.05", "--noise-free", "--motion", "tap"]) == 0
    out = capsys.readouterr().out
    assert "wrote 2 frames" in out and "digit scales: thumb" in out


def test_track_writes_the_documented_result(tracked, take):
    with np.load(tracked, allow_pickle=False) as z:
        for key, shape in KEYS.items():
            assert z[key].shape == shape, key
        assert z["lost"].dtype == bool
        assert tuple(z["param_names"].tolist()) == dofs.PARAM_NAMES
        assert np.isfinite(z["keypoints"][~z["lost"]]).all() and np.isnan(z["keypoints"][z["lost"]]).all()
        meta = json.loads(str(z["meta"]))
        errors, lost = z["errors"].tolist(), z["lost"]
    assert meta["take"] == str(take.resolve()) and meta["complete"] is True
    assert meta["settings"]["solve"]["optimiser"] == "smd"
    # every lost frame says why and names its file; kept frames carry no error
    for i, (e, is_lost) in enumerate(zip(errors, lost)):
        assert (e.startswith(f"{i:06d}.png: ") if is_lost else e == ""), (i, e)


def test_score_prints_the_numbers(tracked, take, capsys):
    assert main(["score", str(take), str(tracked)]) == 0
    out = capsys.readouterr().out
    with np.load(take / "gt.npz") as g, np.load(tracked) as r:
        want = score(r["keypoints"], g["keypoints"], r["lost"])
    assert re.search(rf"^frames\s+{FRAMES}$", out, re.M), out
    assert re.search(rf"^mean keypoint error\s+{want['mean_mm']:.1f} mm$", out, re.M), out
    assert re.search(rf"^median fingertip error\s+{want['tips_median_mm']:.1f} mm$", out, re.M), out
    assert want["mean_mm"] < 40.0          # the tracker actually follows the synthetic hand


def test_track_prints_progress_and_summary(take, tmp_path, capsys):
    assert main(["track", str(take), "--out", str(tmp_path / "r.npz"), "--deterministic", "--forward",
                 "--iterations", "5", "--seed", "3", "--digit-lengths", "0", "--shape-frames", "2"]) == 0
    cap = capsys.readouterr()
    assert re.search(rf"tracked {FRAMES} frames, lost \d+, median \d+ ms per frame, [\d.]+ fps",
                     cap.out), cap.out
    assert f"frame {FRAMES}/{FRAMES}" in cap.err            # progress goes to stderr
    with np.load(tmp_path / "r.npz") as z:
        meta = json.loads(str(z["meta"]))
        assert z["iterations"].dtype.kind == "i" and (z["iterations"][z["lost"]] >= 0).all()
    assert meta["settings"]["sampling"]["stochastic"] is False and meta["settings"]["solve"]["iterations"] == 5
    assert meta["settings"]["seed"] == 3 and meta["settings"]["calibration"]["digit_frames"] == 0
    assert meta["settings"]["calibration"]["shape_frames"] == 2      # (off by default)


def _init_file(path, frame, kps):
    path.write_text(json.dumps({"frame": frame, "keypoints": np.asarray(kps).tolist()}))
    return path


def test_init_keypoints_from_ground_truth(take, tmp_path):
    with np.load(take / "gt.npz") as z:
        gt = z["keypoints"]
    # bfgs from the true pose on frame 0 must stay there, so accuracy proves the file was
    # used. Not asserted (tracker behaviour, reported): the default SMD from the true pose,
    # and a start pose mid-take, which Tracker.start only uses after the next loss.
    for frame, optimiser in ((0, "bfgs"), (2, "bfgs"), (0, "smd")):
        init = _init_file(tmp_path / f"init{frame}.json", frame, gt[frame])
        out = tmp_path / f"r{frame}{optimiser}.npz"
        assert main(["track", str(take), "--out", str(out), "--init-keypoints", str(init),
                     "--optimiser", optimiser, "--forward", "--quiet"]) == 0
        with np.load(out) as z:
            meta = json.loads(str(z["meta"]))
            err = np.linalg.norm(z["keypoints"][frame] - gt[frame], axis=-1).mean()
            assert z["keypoints"].shape == (FRAMES, 21, 3)
        assert meta["init_frame"] == frame and meta["init_keypoints"] == str(init)
        if optimiser == "bfgs" and frame == 0:
            assert err < 0.005, err      # started from the true pose: stays close to it


BAD_INIT = {
    "missing_frame": '{"keypoints": %s}',
    "twenty": '{"frame": 0, "keypoints": %s}',
    "nan": '{"frame": 0, "keypoints": %s}',
    "not_json": '{"frame": 0, "keypoints": %s',
    "millimetres": '{"frame": 0, "keypoints": %s}',
    "typo_key": '{"frame": 0, "keypoint": %s}',
    "frame_range": '{"frame": 99, "keypoints": %s}',
    "not_numbers": '{"frame": 0, "keypoints": %s}',
}
BAD_WHY = {"missing_frame": "missing key(s) frame", "twenty": "got 20", "nan": "not finite",
           "not_json": "not valid JSON", "millimetres": "millimetres", "typo_key": "keypoint",
           "frame_range": "frames 0..4", "not_numbers": "[x, y, z] numbers"}


@pytest.mark.parametrize("case", sorted(BAD_INIT))
def test_bad_init_file_is_one_clear_error(case, take, tmp_path, capsys):
    with np.load(take / "gt.npz") as z:
        kps = z["keypoints"][0].tolist()
    if case == "twenty":
        kps = kps[:20]
    elif case == "nan":
        kps[3][1] = float("nan")
    elif case == "millimetres":
        kps = (np.array(kps) * 1000).tolist()
    elif case == "not_numbers":
        kps[5] = ["a", 0, 0.4]
    path = tmp_path / f"bad_{case}.json"
    path.write_text(BAD_INIT[case] % json.dumps(kps))    # json.dumps writes NaN for nan
    out = tmp_path / "r.npz"
    assert main(["track", str(take), "--out", str(out), "--init-keypoints", str(path)]) == 1
    _one_line_error(capsys, path.name, BAD_WHY[case])
    assert not out.exists()


def test_expected_failures_exit_1_with_one_line(take, tracked, tmp_path, capsys):
    assert main(["score", str(tmp_path), str(tracked)]) == 1        # no gt.npz there
    _one_line_error(capsys, "gt.npz")
    assert main(["score", str(take), str(tmp_path / "none.npz")]) == 1
    _one_line_error(capsys, "none.npz")
    assert main(["track", str(take), "--out", str(tmp_path / "no" / "dir" / "r.npz")]) == 1
    _one_line_error(capsys, "output folder does not exist")
    assert main(["track", str(take), "--out", str(tmp_path / "r.npz"),
                 "--model", str(tmp_path / "hand.npz")]) == 1
    _one_line_error(capsys, "hand.npz", "not found")
    (tmp_path / "junk.npz").write_bytes(b"junk")
    assert main(["track", str(take), "--out", str(tmp_path / "r.npz"),
                 "--model", str(tmp_path / "junk.npz")]) == 1
    _one_line_error(capsys, "junk.npz")
    # a result of another (longer) take does not score against this one
    long = tmp_path / "long.npz"
    np.savez(long, keypoints=np.zeros((9, 21, 3)), params=np.zeros((9, 26)),
             lost=np.zeros(9, bool), seconds=np.zeros(9), frames=np.arange(9))
    assert main(["score", str(take), str(long)]) == 1
    _one_line_error(capsys, "long.npz", "gt.npz")


def test_saved_model_and_side_check(take, tmp_path, capsys):
    from smd_handcap.model.default_hand import default_hand
    model = tmp_path / "hand.npz"
    default_hand("right").save(model)
    assert main(["track", str(take), "--out", str(tmp_path / "r.npz"), "--model", str(model),
                 "--side", "left"]) == 1
    _one_line_error(capsys, "hand.npz", "right hand")
    assert main(["track", str(take), "--out", str(tmp_path / "r.npz"), "--model", str(model),
                 "--quiet", "--iterations", "3"]) == 0
    with np.load(tmp_path / "r.npz") as z:
        assert json.loads(str(z["meta"]))["model"] == str(model.resolve())


def test_save_hand_then_track_with_it(take, tmp_path, capsys):
    """--save-hand writes the calibrated hand; --model it --size-frames 0 tracks with it as
    it is (no votes: every frame's scale is 1); one file for both is refused."""
    from smd_handcap.model.hand_model import HandModel
    hand, out = tmp_path / "actor.npz", tmp_path / "r.npz"
    assert main(["track", str(take), "--out", str(out), "--save-hand", str(hand),
                 "--iterations", "5"]) == 0
    said = re.search(r"calibrated hand: size ([\d.]+), digit lengths thumb [\d.]+", capsys.readouterr().out)
    assert said, "no calibration summary"
    saved = HandModel.load(hand)
    with np.load(out) as z:
        scale = float(z["scale"][-1])
    assert abs(float(said.group(1)) - scale) < 5e-4
    from smd_handcap.model.default_hand import default_hand
    base = default_hand("right")
    span = lambda m: np.linalg.norm(m.keypoint_rest[dofs.KEYPOINT_NAMES.index("middle_mcp")] - m.wrist)  # noqa: E731
    assert span(saved) == pytest.approx(scale * span(base), rel=1e-9)    # the palm is not stretched
    again = tmp_path / "r2.npz"
    assert main(["track", str(take), "--out", str(again), "--model", str(hand), "--size-frames", "0",
                 "--iterations", "5", "--quiet"]) == 0
    with np.load(again) as z:
        assert np.all(z["scale"] == 1.0)
        assert json.loads(str(z["meta"]))["settings"]["calibration"]["size_frames"] == 0
    assert main(["track", str(take), "--out", str(out), "--save-hand", str(out)]) == 1
    _one_line_error(capsys, "--save-hand", "same file")


def test_track_solves_both_ways_by_default(take, tmp_path, capsys):
    out = tmp_path / "both.npz"
    assert main(["track", str(take), "--out", str(out), "--iterations", "5"]) == 0
    cap = capsys.readouterr()
    assert f"frame (both ways) {2 * FRAMES}/{2 * FRAMES}" in cap.err
    assert re.search(rf"tracked {FRAMES} frames", cap.out), cap.out
    with np.load(out) as z:
        assert z["keypoints"].shape == (FRAMES, 21, 3)
        meta = json.loads(str(z["meta"]))
        assert meta["both_ways"] is True
        assert meta["settings"]["solve"]["iterations"] == 5
        assert meta["iterations_per_pass"] == {"forward": 3, "backward": 2}
        solved = z["iterations"][1:-1]            # not the passes' first frames (their starts)
        assert solved.max() <= 3 + 2, solved      # the passes share the frame's iterations
    # the old flag still works and is the same thing; with --forward it is a clear error
    assert main(["track", str(take), "--out", str(out), "--both-ways", "--quiet"]) == 0
    assert main(["track", str(take), "--out", str(out), "--both-ways", "--forward"]) == 1
    _one_line_error(capsys, "--forward", "--both-ways")


def test_track_both_ways_from_init_keypoints(take, tmp_path):
    with np.load(take / "gt.npz") as z:
        gt = z["keypoints"]
    init = _init_file(tmp_path / "init.json", 0, gt[0])
    out = tmp_path / "both_init.npz"
    assert main(["track", str(take), "--out", str(out), "--init-keypoints", str(init), "--quiet"]) == 0
    with np.load(out) as z:
        meta = json.loads(str(z["meta"]))
        err = np.linalg.norm(z["keypoints"] - gt, axis=-1).mean(-1) * 1000      # (F,) mm
    assert meta["both_ways"] is True and meta["init_frame"] == 0
    print("both ways from the true first pose, mean keypoint error per frame, mm:", err.round(1))
    assert err.max() < BOTH_WAYS_FROM_TRUTH_MM, err


def test_track_forward_only(take, tmp_path, capsys):
    out = tmp_path / "forward.npz"
    assert main(["track", str(take), "--out", str(out), "--forward", "--iterations", "5"]) == 0
    cap = capsys.readouterr()
    assert f"frame {FRAMES}/{FRAMES}" in cap.err and "both ways" not in cap.err
    with np.load(out) as z:
        meta = json.loads(str(z["meta"]))
        assert meta["both_ways"] is False and "iterations_per_pass" not in meta
        assert z["iterations"][1:].max() <= 5


@pytest.mark.parametrize("argv", [["track"], ["track", "T"], ["nope"], [],
                                  ["track", "T", "--out", "r.npz", "--size-frames", "-1"],
                                  ["synth", "o", "--frames", "0"],
                                  ["synth", "o", "--hand-scale", "-1"],
                                  ["track", "T", "--out", "r.npz", "--optimiser", "adam"],
                                  ["track", "T", "--out", "r.npz", "--digit-lengths", "-1"]])
def test_bad_usage_exits_2(argv, capsys):
    assert main(argv) == 2
    assert "usage:" in capsys.readouterr().err


def test_help_exits_0(capsys):
    assert main(["track", "--help"]) == 0
    assert "--init-keypoints" in capsys.readouterr().out


def test_a_take_shorter_than_the_calibration_says_how_to_give_the_hand(take, tmp_path, capsys):
    """A 5-frame take ends while the size is still voted on: the console says so and how to
    give the hand instead, and a hand saved from it is called partly calibrated; with the
    calibration off nothing is said."""
    hand = tmp_path / "hand.npz"
    assert main(["track", str(take), "--out", str(tmp_path / "r.npz"), "--iterations", "5",
                 "--save-hand", str(hand)]) == 0
    err = capsys.readouterr().err
    assert f"the take ({FRAMES} frames) ended before the calibration did" in err
    assert "--model HAND.npz --size-frames 0" in err
    assert f"{hand}: saved while the calibration was still voting" in err
    assert main(["track", str(take), "--out", str(tmp_path / "r2.npz"), "--iterations", "5",
                 "--model", str(hand), "--size-frames", "0", "--digit-lengths", "0"]) == 0
    assert "ended before the calibration did" not in capsys.readouterr().err
