"""Command line of the core: `python -m smd_handcap {track,synth,score,bake} ...`.

Exit codes: 0 done; 2 bad usage (argparse); 1 an expected failure (bad take, frame, model,
init file, missing file), reported as ONE line on stderr without a traceback; 130 when
interrupted (the frames tracked so far are still written). `main(argv)` returns the code,
so tests and scripts call it directly.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

PROG = "python -m smd_handcap"
# (the calibration needs more clear frames than a short take has: what a user can do instead)
SHORT_TAKE_HINT = ("the take ({frames} frames) ended before the calibration did: its proportions stay the model's "
                   "where no vote finished. For a short take give the hand instead: "
                   "--model HAND.npz --size-frames 0, with HAND.npz saved by --save-hand from a longer take "
                   "of the same performer{start}")
START_HINT = " (or a start pose, --init-keypoints, whose keypoints can give the proportions on its frame)"


class CliError(Exception):
    """An expected failure; the message (one line, naming the file) is shown as is."""


# ----- argument types ----------------------------------------------------------------------

def _whole_number(text: str, least: int) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < least:
        raise argparse.ArgumentTypeError(f"must be >= {least}, got {v}")
    return v


def _positive_int(text: str) -> int:
    return _whole_number(text, 1)


def _non_negative_int(text: str) -> int:
    return _whole_number(text, 0)


def _float_in(lo: float, lo_open: bool):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(v) or v < lo or (lo_open and v == lo):
            raise argparse.ArgumentTypeError(f"must be {'>' if lo_open else '>='} {lo:g}, got {text}")
        return v
    return parse


def add_pass_arguments(parser: argparse.ArgumentParser) -> None:
    """--forward (the forward pass alone) and --both-ways (the default, kept for scripts that
    ask for it), for this `track` and the Blender side's (operators/headless.py)."""
    parser.add_argument("--forward", action="store_true",
                        help="solve forward only, each frame from the ones before it (as a live "
                             "capture would be); by default a take is solved both ways: forward, "
                             "then backward from its last pose, the two averaged (more accurate "
                             "where the depth shows a joint poorly, about the same time)")
    parser.add_argument("--both-ways", action="store_true", help=argparse.SUPPRESS)   # the default


def build_parser() -> argparse.ArgumentParser:
    from .io.formats.commands import add_commands as add_format_commands
    from .io.formats.commands import add_take_arguments
    from .synth import MOTIONS
    p = argparse.ArgumentParser(
        prog=PROG, description="Markerless hand motion capture from depth takes (SMD tracker).",
        epilog="Run '%(prog)s COMMAND --help' for the options of one command.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    t = sub.add_parser("track", help="track a take, write a result .npz",
                       description="Track every frame of a depth take with the 26-DOF hand model.")
    t.add_argument("take", metavar="TAKE", help="take: folder (intrinsics.json + depth/) or a camera's "
                   "recording (.bag, .mkv, .r3d, Stray Scanner / TUM / image folder, .npy/.npz)")
    t.add_argument("--out", required=True, metavar="RESULT.npz", help="result file to write")
    t.add_argument("--init-keypoints", metavar="FILE.json",
                   help='start pose: {"frame": i, "keypoints": [[x, y, z] x 21]}, metres, '
                        'camera space; frame = position in the take (0-based). The keypoints also '
                        'give the hand\'s size, palm and digit lengths when a hand fits them and the '
                        'first frame agrees')
    t.add_argument("--optimiser", choices=("smd", "gd", "bfgs", "powell", "apf"), default="smd")
    t.add_argument("--iterations", type=_positive_int, metavar="N",
                   help="optimiser iterations per frame at most (default: tracker's)")
    t.add_argument("--deterministic", action="store_true",
                   help="deterministic surface sampling instead of stochastic")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--digit-lengths", type=_non_negative_int, metavar="N",
                   help="after the hand size, vote each digit's length over N frames "
                        "(default 16; 0: the model's proportions as they are)")
    t.add_argument("--shape-frames", type=_non_negative_int, metavar="N",
                   help="after the hand size, vote palm length, palm width and thickness over N "
                        "frames (default 0: off; about 0.5 s a voting frame)")
    t.add_argument("--size-frames", type=_non_negative_int, metavar="N",
                   help="vote the hand's size over N frames (default 10; 0: the model's size and "
                        "proportions as they are, no digit votes either: a hand from --save-hand)")
    t.add_argument("--save-hand", metavar="HAND.npz",
                   help="write the calibrated hand (the model resized by the voted size and digit "
                        "lengths), for --model --size-frames 0 on other takes of the same person")
    add_pass_arguments(t)
    t.add_argument("--side", choices=("right", "left"),
                   help="hand side of the built-in model (default right; must match --model)")
    t.add_argument("--model", metavar="MODEL.npz", help="a saved HandModel instead of the built-in hand")
    t.add_argument("--quiet", action="store_true", help="no progress or summary output")
    add_take_arguments(t)

    s = sub.add_parser("synth", help="render a synthetic take with ground truth",
                       description="Write a synthetic take (intrinsics.json, depth/*.png, gt.npz).")
    s.add_argument("out", metavar="OUT", help="take folder to write (its old frames are replaced)")
    s.add_argument("--motion", choices=MOTIONS, default="grasp")
    s.add_argument("--frames", type=_positive_int, default=60, metavar="N")
    s.add_argument("--width", type=_positive_int, default=320, metavar="W")
    s.add_argument("--height", type=_positive_int, default=240, metavar="H")
    s.add_argument("--side", choices=("right", "left"), default="right")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--hand-scale", type=_float_in(0.0, True), default=1.0, metavar="S",
                   help="overall hand size, 1 = the built-in 0.19 m hand")
    s.add_argument("--perturb-fingers", type=_float_in(0.0, False), default=0.0, metavar="SIGMA",
                   help="each digit's length x (1 + N(0, SIGMA)), drawn with --seed")
    s.add_argument("--noise-free", action="store_true", help="no sensor noise, holes or dropout")
    s.add_argument("--quiet", action="store_true")

    c = sub.add_parser("score", help="keypoint accuracy of a result against TAKE/gt.npz",
                       description="Score a result against a synthetic take's ground truth.")
    c.add_argument("take", metavar="TAKE")
    c.add_argument("result", metavar="RESULT.npz")

    add_format_commands(sub)              # info, convert (io/formats/commands.py)

    # parsed by the Blender side (operators/headless.py); listed here for --help only
    sub.add_parser("bake", add_help=False, help="bake a take onto a rig in Blender via the bpy "
                   "wheel (TAKE [--result RES.npz] [--rig RIG.blend] --save OUT.blend "
                   "[--export OUT.fbx|.bvh|.glb]; --result bakes a tracked result without "
                   "solving again; see 'bake --help')")
    return p


# ----- init keypoints ----------------------------------------------------------------------

def read_init_keypoints(path, n_frames: int) -> tuple[int, np.ndarray]:
    """A start-pose file -> (frame, keypoints (21,3) m). CliError names the file and the fault."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CliError(f"{path}: init keypoints file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CliError(f"{path}: cannot read init keypoints ({exc})") from None
    except json.JSONDecodeError as exc:
        raise CliError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from None

    def bad(what):
        return CliError(f"{path}: {what}")

    if not isinstance(data, dict):
        raise bad(f'expected a JSON object {{"frame": ..., "keypoints": ...}}, got {type(data).__name__}')
    missing = [k for k in ("frame", "keypoints") if k not in data]
    if missing:
        raise bad(f"missing key(s) {', '.join(missing)}")
    unknown = sorted(set(data) - {"frame", "keypoints"})
    if unknown:                       # a typo like "keypoint" must not pass silently
        raise bad(f"unknown key(s) {', '.join(unknown)}")
    frame = data["frame"]
    if isinstance(frame, bool) or not isinstance(frame, int):
        raise bad(f"'frame' must be a whole number, got {frame!r}")
    if not 0 <= frame < n_frames:
        raise bad(f"'frame' is {frame} but the take has frames 0..{n_frames - 1}")
    kps = data["keypoints"]
    if not isinstance(kps, list) or len(kps) != 21:
        got = f"{len(kps)}" if isinstance(kps, list) else type(kps).__name__
        raise bad(f"'keypoints' must be a list of 21 [x, y, z] points, got {got}")
    for i, k in enumerate(kps):
        if (not isinstance(k, list) or len(k) != 3
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in k)):
            raise bad(f"keypoint {i} must be [x, y, z] numbers, got {json.dumps(k)[:40]}")
        if not all(math.isfinite(v) for v in k):
            raise bad(f"keypoint {i} is not finite: {k}")
        if not 0.0 < k[2] <= 10.0:
            hint = " (keypoints are metres; this looks like millimetres)" if k[2] > 10 else \
                   " (must be in front of the camera, z > 0)"
            raise bad(f"keypoint {i} has z = {k[2]:g}{hint}")
    return frame, np.array(kps, np.float64)


# ----- progress ----------------------------------------------------------------------------

class Progress:
    """Frame i/n, fps and lost so far: one line rewritten on a TTY, else a line per ~10 %."""

    def __init__(self, n: int, label: str = "frame", stream=None, enabled: bool = True):
        self.n, self.label, self.enabled = n, label, enabled
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self._last = 0.0
        self._next_step = 1

    def update(self, done: int, lost: int | None = None) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        fps = done / max(now - self.t0, 1e-9)
        line = f"{self.label} {done}/{self.n}  {fps:.1f} fps" + ("" if lost is None else f"  lost {lost}")
        if self.tty:
            if done == self.n or now - self._last > 0.1:   # redraw at most 10 times a second
                self._last = now
                self.stream.write("\r" + line.ljust(50) + ("\n" if done == self.n else ""))
                self.stream.flush()
        elif done >= self._next_step * self.n / 10 or done == self.n:
            while self._next_step * self.n / 10 <= done:
                self._next_step += 1
            print(line, file=self.stream, flush=True)


# ----- commands ----------------------------------------------------------------------------

def _load_model(args):
    from .model.default_hand import default_hand
    from .model.hand_model import HandModel, ModelError
    if args.model is None:
        return default_hand(args.side or "right"), f"built-in {args.side or 'right'} hand"
    path = Path(args.model)
    if not path.is_file():
        raise CliError(f"{path}: hand model file not found")
    try:
        model = HandModel.load(path)
    except ModelError as exc:
        raise CliError(f"{path}: {exc}") from None
    except (KeyError, ValueError, OSError, EOFError) as exc:
        raise CliError(f"{path}: not a saved HandModel .npz ({exc})") from None
    if args.side and model.side != args.side:
        raise CliError(f"{path}: the model is a {model.side} hand but --side {args.side} was given")
    return model, str(path.resolve())


def _check_out(path: Path) -> None:
    # fail before tracking, not after minutes of work
    if path.is_dir():
        raise CliError(f"{path}: is a folder; --out needs a file name")
    if not path.parent.is_dir():
        raise CliError(f"{path.parent}: output folder does not exist")


def cmd_track(args) -> int:
    from .io.formats.commands import options_from_args
    from .io.results import ResultWriter
    from .io.take import Take

    take = Take.open(args.take, *options_from_args(args))
    from .track.session import TakeSolve  # after the take: bad takes fail fast
    from .track.settings import TrackerSettings
    from .track.two_pass import backward_settings
    model, model_name = _load_model(args)
    init_frame, init_kp = 0, None
    if args.init_keypoints:
        init_frame, init_kp = read_init_keypoints(args.init_keypoints, len(take))
    out = Path(args.out)
    _check_out(out)
    hand_out = Path(args.save_hand) if args.save_hand else None
    if hand_out is not None:
        _check_out(hand_out)
        if hand_out.resolve() == out.resolve():
            raise CliError(f"{hand_out}: --save-hand and --out name the same file")
    settings = TrackerSettings().changed(solve__optimiser=args.optimiser, sampling__stochastic=not args.deterministic,
                                         seed=args.seed)
    if args.size_frames is not None:
        settings.calibration.size_frames = args.size_frames
    if args.iterations:
        settings.solve.iterations = args.iterations
    if args.digit_lengths is not None:
        settings.calibration.digit_frames = args.digit_lengths
    if args.shape_frames is not None:
        settings.calibration.shape_frames = args.shape_frames
    meta = {"tool": "smd_handcap track", "take": str(take.root.resolve()), "take_frames": len(take),
            "model": model_name, "side": model.side, "init_keypoints": args.init_keypoints,
            "init_frame": init_frame if init_kp is not None else None,
            "settings": dataclasses.asdict(settings)}
    if args.forward and args.both_ways:
        raise CliError("--forward and --both-ways: choose one (both ways is the default)")
    both_ways = not args.forward
    meta["both_ways"] = both_ways
    lost = 0
    t0 = time.perf_counter()
    # both ways, the passes share the frame's iterations (two_pass.py: better than one full pass)
    solve = TakeSolve(take, model, settings, both_ways=both_ways, init_keypoints=init_kp, init_frame=init_frame)
    tracker = solve.tracker
    if both_ways:
        meta["iterations_per_pass"] = {"forward": tracker.settings.solve.iterations,
                                       "backward": backward_settings(tracker.settings).solve.iterations}
    progress = Progress(solve.total, label="frame (both ways)" if both_ways else "frame", enabled=not args.quiet)

    def write(writer, i, r):
        nonlocal lost
        if r.error:
            # the tracker's reasons do not say which file; every error in a result must
            r = dataclasses.replace(r, error=f"{take.frame_paths[i].name}: {r.error}")
        writer.append(r, frame=i)
        lost += bool(r.lost)
    with ResultWriter(out, meta) as writer:
        while not solve.finished:               # forward, frames are written as they are solved
            step = solve.step()
            if not both_ways:
                write(writer, step.index, step.result)
            progress.update(solve.steps_done, lost)
        if both_ways:                           # both ways, the means once both passes are done
            for i, r in zip(solve.solved_frames, solve.results):
                write(writer, i, r)
    wall = time.perf_counter() - t0
    if hand_out is not None:
        tracker.calibrated_model().save(hand_out)
        if tracker.calibrating:
            print(f"{hand_out}: saved while the calibration was still voting (see below): the hand is only "
                  "partly calibrated", file=sys.stderr)
        if not args.quiet:
            lengths = ", ".join(f"{d} {v:.3f}" for d, v in tracker.digit_scale.items())
            sh = tracker.shape
            print(f"calibrated hand: size {tracker.scale:.3f}, digit lengths {lengths}, palm "
                  f"{sh.palm_length:.3f} long x {sh.palm_width:.3f} wide, thickness {sh.thickness:.3f} -> {hand_out}")
    if not args.quiet:
        print(tracker.calibration_report())
        if tracker.calibrating:
            print(SHORT_TAKE_HINT.format(frames=len(solve.solved_frames), start=START_HINT if init_kp is None else ""),
                  file=sys.stderr)
        if tracker.start_note:
            print(f"frame {init_frame}: {tracker.start_note}", file=sys.stderr)
        reasons = [(i, r.error) for i, r in zip(solve.solved_frames, solve.results) if r.lost]
        for i, why in reasons[:10]:
            print(f"frame {i} ({take.frame_paths[i].name}) lost: {why}", file=sys.stderr)
        if len(reasons) > 10:
            print(f"... and {len(reasons) - 10} more lost frames (the result's `errors` has each)", file=sys.stderr)
        secs = [row.seconds for row in writer._rows]
        print(f"tracked {len(writer)} frames, lost {lost}, median {1000 * float(np.median(secs)):.0f} ms"
              f" per frame, {len(writer) / max(wall, 1e-9):.1f} fps -> {out}")
    return 0


def cmd_synth(args) -> int:
    from .model import dofs
    from .synth import synth_take
    from .synth.sensor import SensorModel

    digit_scale = None
    if args.perturb_fingers > 0:
        rng = np.random.default_rng(args.seed)
        # clipped so a large sigma cannot make a digit vanish or turn inside out
        digit_scale = {d: float(np.clip(1.0 + rng.normal(0.0, args.perturb_fingers), 0.5, 1.5))
                       for d in dofs.DIGITS}
    sensor = None
    if args.noise_free:
        sensor = SensorModel(sigma_at_half_metre=0.0, quantisation=0.0, dropout=0.0,
                             edge_holes=False, flying_band=0)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CliError(f"{out}: exists and is not a folder")
    progress = Progress(args.frames, label="rendered", enabled=not args.quiet)
    synth_take(out, motion=args.motion, frames=args.frames, width=args.width, height=args.height,
               side=args.side, seed=args.seed, hand_scale=args.hand_scale, digit_scale=digit_scale,
               sensor=sensor, progress=lambda i, n: progress.update(i + 1))
    if not args.quiet:
        print(f"wrote {args.frames} frames ({args.width}x{args.height}, {args.motion}, "
              f"{args.side} hand) to {out}")
        if digit_scale:
            print("digit scales: " + ", ".join(f"{d} {s:.3f}" for d, s in digit_scale.items()))
    return 0


def cmd_score(args) -> int:
    from .eval.metrics import format_score, score
    from .io.results import load_result

    take = Path(args.take)
    if not take.is_dir():
        raise CliError(f"{take}: take folder not found")
    gt_path = take / "gt.npz"
    if not gt_path.is_file():
        raise CliError(f"{gt_path}: no ground truth (only synthetic takes have gt.npz)")
    try:
        with np.load(gt_path, allow_pickle=False) as z:
            gt = np.asarray(z["keypoints"], np.float64)
    except KeyError:
        raise CliError(f"{gt_path}: has no 'keypoints' array") from None
    except (ValueError, OSError, EOFError) as exc:
        raise CliError(f"{gt_path}: not a readable .npz ({exc})") from None
    if gt.ndim != 3 or gt.shape[1:] != (21, 3):
        raise CliError(f"{gt_path}: keypoints must be (F,21,3), got {gt.shape}")
    res = load_result(args.result)
    frames = res["frames"]
    if len(frames) and (frames.min() < 0 or frames.max() >= len(gt)):
        raise CliError(f"{args.result}: frames go up to {frames.max()} but {gt_path} has "
                       f"{len(gt)} frames; is it the result of this take?")
    if len(frames) == 0:
        raise CliError(f"{args.result}: holds no frames")
    print(format_score(score(res["keypoints"], gt[frames], res["lost"])))
    if len(frames) < len(gt):
        print(f"(scored {len(frames)} of the take's {len(gt)} frames)")
    return 0


def cmd_info(args) -> int:
    from .io.formats.commands import cmd_info as run
    return run(args)


def cmd_convert(args) -> int:
    from .io.formats.commands import cmd_convert as run
    return run(args)


COMMANDS = {"track": cmd_track, "synth": cmd_synth, "score": cmd_score, "info": cmd_info,
            "convert": cmd_convert}


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    from .depth.camera import IntrinsicsError
    from .io.results import ResultError
    from .io.take import FrameError, TakeError
    from .model.hand_model import ModelError

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "bake":
        from . import bpy_bridge  # lazy: bpy only for this command
        return bpy_bridge.run_bake(argv[1:], prog=f"{PROG} bake")
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:     # --help (0) or bad usage (2): a code, not an exit, for callers
        return int(exc.code or 0)
    try:
        return COMMANDS[args.command](args)
    except (CliError, TakeError, IntrinsicsError, FrameError, ModelError, ResultError) as exc:
        print(f"{PROG} {args.command}: error: {exc}", file=sys.stderr)
    except OSError as exc:       # FileNotFoundError, permissions, disk full: name the file
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"{PROG} {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
    except KeyboardInterrupt:
        print(f"\n{PROG} {args.command}: interrupted (frames tracked so far were written)",
              file=sys.stderr)
        return 130
    return 1
