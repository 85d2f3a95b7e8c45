"""The evaluation that is not the tracker's own world (issue 17, item 1).

    .venv/bin/python -m bench.real_bench            # both splits, the real takes, the sensor ablation
    .venv/bin/python -m bench.real_bench --quick    # 3 scenes per split, 5 frames; the real takes

Every take is tracked as `track` does by default (both ways, `track_take_both_ways`,
`TrackerSettings()`), from the depth alone and from a start pose (`--init-keypoints`: the
take's true keypoints on frame 0, or for a real take the pose placed by eye), the built-in
hand of the take's side as the model.

- Other-hand renders (synth/scene_takes.py): the WebXR glTF hands and procedurally varied
  hands, each in a scene a real capture has (desk, body, held object, egocentric camera,
  sleeve, head, second hand, clutter), through the real-sensor artefacts (real_sensor.py),
  scored against the hand's own joints. Two splits (eval/splits.py): tuning (the tracker's
  motions, the right WebXR hand, shapes 1-3) and report (new motions, the left WebXR hand,
  shapes 11-13, other seeds). Tune on the first; the second is the figure to quote.
- Real frames: tests/assets/realdata/sr305 (two RealSense SR305 takes, MIT, no ground
  truth): frames lost, the share of frame 0's hand pixels (within 18 mm of the by-eye
  skeleton) the tracked model explains, residual, ms/frame, frame 0's thumb tip and
  fingertips against the by-eye pose, mirrored or not; then (full run) the same takes with
  seeds 1-4, how often frame 0 is wrong and how many frames are off the hand.
- Own proportions (full run): each split from the depth alone again, the tracker given the
  hand's own size, palm length and width and digit lengths (its shape floor) with
  calibration off: the gain a shape calibration that found the hand would bring.
- The performer's hand (full run): each split from the depth alone again with the hand
  calibrated on another take of the same hand from its start pose (`--save-hand`, then
  `--model HAND.npz --size-frames 0`): one take with a start pose serving the others.
- Sensor ablation (full run): the built-in hand in the plain scene with each artefact alone.
- Speed (full run): per-frame ms on 60-frame tuning takes, calibration on and off.

Columns: mean = mean keypoint error mm (lost frames included as tracked), <20 = % frames
whose worst keypoint is under 20 mm, f0 = frame 0's mean keypoint error mm (from a start
pose: how near the given hand the first frame ends), lost = frames called lost, ms med / p95 per frame (both
passes), res = mean residual mm, expl = % of the hand's pixels within 15 mm of the tracked
model, mir = % of frames whose thumb tip is nearer the true little fingertip than the true
thumb tip, scale = the calibrated size, worst = the keypoint most often the worst one.
Overlays (tracked skeleton in colour, truth white) go to build/eval_overlays/, emptied first.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from smd_handcap.eval import other_world  # noqa: E402
from smd_handcap.eval.overlay import overlay  # noqa: E402
from smd_handcap.eval.splits import QUICK_SCENES, TakeSpec, check_disjoint, more_tuning_specs, split_specs  # noqa: E402
from smd_handcap.io.take import Take  # noqa: E402
from smd_handcap.model.default_hand import default_hand  # noqa: E402
from smd_handcap.synth.eval_motions import any_motion_params  # noqa: E402
from smd_handcap.synth.real_sensor import RealSensorModel  # noqa: E402
from smd_handcap.synth.scene_takes import EVAL_TAKES_VERSION, make_hand, write_eval_take  # noqa: E402
from smd_handcap.synth.scenes import SCENES  # noqa: E402
from smd_handcap.synth.sensor import SensorModel  # noqa: E402
from smd_handcap.track.session import TakeSolve, track_take_both_ways  # noqa: E402
from smd_handcap.track.settings import TrackerSettings  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
ROOT = REPO / "build" / "eval_bench"
OVERLAYS = REPO / "build" / "eval_overlays"
ASSETS = REPO / "tests" / "assets" / "webxr-generic-hand"
REAL = REPO / "tests" / "assets" / "realdata" / "sr305"


def eval_take(spec: TakeSpec, sensor: RealSensorModel | None = None, tag: str = "") -> Path:
    """The take of `spec`, rendered once into build/eval_bench/ (cached per version)."""
    path = ROOT / f"{spec.name}{tag}_v{EVAL_TAKES_VERSION}"
    if not (path / "gt.npz").exists():
        write_eval_take(path, spec, ASSETS, sensor)
    return path


def solve(path: Path, side: str, start: np.ndarray | None, settings: TrackerSettings | None = None,
          model=None):
    """Both ways, the tracker's defaults (or `settings`) and the built-in hand of `side` (or
    `model`); `start` (21,3) m on frame 0 or None."""
    take = Take.open(path)
    model = default_hand(side) if model is None else model
    return take, track_take_both_ways(take, model, settings, init_keypoints=start)


def start_pose(path: Path) -> np.ndarray:
    """(21,3) m: a rendered take's start pose (its true keypoints on frame 0, start_pose.json)."""
    return np.array(json.loads((path / "start_pose.json").read_text())["keypoints"])


def synthetic_row(path: Path, start: bool, overlay_frames=(0, -1), tag: str = "", model=None,
                  settings: TrackerSettings | None = None) -> dict:
    """A take's row of the split tables, tracked with the built-in hand (or `model` with
    `settings`); overlays of `overlay_frames` under build/eval_overlays/synthetic/."""
    gt = np.load(path / "gt.npz")
    side = str(gt["side"])
    eye = start_pose(path) if start else None
    take, results = solve(path, side, eye, settings, model)
    model = default_hand(side) if model is None else model
    explained, mirrored = [], []
    n = len(results)
    wanted = {i % n for i in overlay_frames}
    for frame, r in zip(take.frames(), results):
        rendered = other_world.model_depth(model, r.params, take.intrinsics, r.scale)
        explained.append(other_world.explained_share(frame.depth, gt["hand_mask"][frame.index], rendered))
        mirrored.append(other_world.by_eye(r.keypoints, gt["keypoints"][frame.index])["mirrored"])
        if frame.index in wanted:
            img = overlay(frame.depth, take.intrinsics, r.keypoints, gt["keypoints"][frame.index],
                          label=f"{path.name[:40]} f{frame.index} {'start' if start else 'auto'}",
                          lost=r.lost, scale=2)
            out = OVERLAYS / "synthetic" / f"{path.name}{tag}_{'start' if start else 'auto'}_f{frame.index:03d}.png"
            out.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(out), img)
    row = other_world.summarise(results, gt["keypoints"], explained)
    row["mirrored_pct"] = float(np.mean(mirrored) * 100)
    # frame 0 alone: from a start pose, how near its hand the first frame ends
    row["frame0_mm"] = float(np.linalg.norm(results[0].keypoints - gt["keypoints"][0], axis=1).mean() * 1000)
    return row


HEADER = (f"{'take':52s} {'start':5s} {'mean':>6s} {'<20':>5s} {'f0':>5s} {'lost':>4s} {'ms med':>6s} {'p95':>6s} "
          f"{'res':>5s} {'expl':>5s} {'mir':>4s} {'scale':>5s}  worst")


def fmt(name: str, start: bool, m: dict) -> str:
    return (f"{name:52s} {'yes' if start else 'no':5s} {m['mean_mm']:6.1f} {m['under20_pct']:5.1f} "
            f"{m['frame0_mm']:5.1f} "
            f"{m['lost']:4d} {m['ms_median']:6.0f} {m['ms_p95']:6.0f} {m['residual_mm']:5.1f} "
            f"{m['explained_pct']:5.1f} {m['mirrored_pct']:4.0f} {m['scale']:5.2f}  {m['worst_keypoint']}")


def floor_table(specs):
    """Per hand of the splits: the built-in hand fitted to its own joints (an open pose),
    the error no pose can remove (the keypoint-definition and proportion offset)."""
    print("\nKeypoint-definition floor: the built-in hand (best uniform size) fitted to each hand's "
          "own joints, open pose (mm); then with its shape fitted too (size, palm length x width, "
          "digit lengths: other_world.shape_floor)")
    print(f"{'hand':18s} {'length':>6s} {'size':>5s} {'mean':>5s} {'max':>5s}  {'at':12s} | "
          f"{'size':>5s} {'palm':>9s} {'mean':>5s} {'max':>5s}  at")
    for name in sorted({s.hand for s in specs}):
        hand, f, g = own_proportions(name)
        print(f"{name:18s} {hand.hand_length * 1000:6.0f} {f['scale']:5.2f} {f['mean_mm']:5.1f} "
              f"{f['max_mm']:5.1f}  {f['worst_keypoint']:12s} | {g['scale']:5.2f} "
              f"{g['palm_length']:4.2f}x{g['palm_width']:4.2f} {g['mean_mm']:5.1f} {g['max_mm']:5.1f}  "
              f"{g['worst_keypoint']}", flush=True)


_OWN: dict = {}


def own_proportions(name: str):
    """(hand, uniform floor, shape floor) of evaluation hand `name`: the built-in hand fitted
    to its joints in an open pose, at its best uniform size (`definition_floor`) and with
    its proportions fitted too (`shape_floor`); made once per run."""
    if name not in _OWN:
        hand = make_hand(name, ASSETS)
        kp = hand.keypoints(any_motion_params("tap", 10)[5])
        f = other_world.definition_floor(default_hand(hand.side), kp)
        _OWN[name] = (hand, f, other_world.shape_floor(default_hand(hand.side), kp, f["scale"]))
    return _OWN[name]


# the tracker given a hand's proportions: nothing left to calibrate
GIVEN = TrackerSettings().without_calibration()


def proportions_table(split: str, frames: int, scenes, rows: list[dict]) -> list[dict]:
    """The split from the depth alone with each hand's own proportions given (`own_proportions`'
    shape floor: size, palm length and width, digit lengths; calibration off) beside the
    defaults' `rows` (split_table's): what a shape calibration that found the hand could
    gain, take by take."""
    specs = split_specs(split, frames, scenes)
    print(f"\n{split} split from the depth alone, the built-in hand's proportions calibrated (defaults) / "
          f"the hand's own given (size, palm, digit lengths of its shape floor; calibration off)")
    print(f"{'take':52s} {'mean':>6s} {'<20':>5s} {'scale':>5s} | {'mean':>6s} {'<20':>5s} {'lost':>4s} "
          f"{'expl':>5s} {'mir':>4s} {'size':>5s} {'palm':>9s}")
    auto = [r for r in rows if not r["start"]]
    out = []
    for spec, before in zip(specs, auto):
        _, _, g = own_proportions(spec.hand)
        model = other_world.reshaped(default_hand(spec.side), g)
        m = synthetic_row(eval_take(spec), False, overlay_frames=(), model=model, settings=GIVEN)
        out.append(m)
        print(f"{spec.scene + ' ' + spec.hand + ' ' + spec.motion + ' s' + str(spec.seed):52s} "
              f"{before['mean_mm']:6.1f} {before['under20_pct']:5.1f} {before['scale']:5.2f} | "
              f"{m['mean_mm']:6.1f} {m['under20_pct']:5.1f} {m['lost']:4d} {m['explained_pct']:5.1f} "
              f"{m['mirrored_pct']:4.0f} {g['scale']:5.2f} {g['palm_length']:4.2f}x{g['palm_width']:4.2f}",
              flush=True)
    print(f"{'  mean over the split':52s} {np.nanmean([r['mean_mm'] for r in auto]):6.1f} "
          f"{np.mean([r['under20_pct'] for r in auto]):5.1f} {'':5s} | "
          f"{np.nanmean([r['mean_mm'] for r in out]):6.1f} {np.mean([r['under20_pct'] for r in out]):5.1f} "
          f"{sum(r['lost'] for r in out):4d}")
    return out


_PERFORMER: dict = {}
# a performer's hand is calibrated on their cleanest take: the scenes from least to most in the way
CLEAN_FIRST = ("plain", "sleeve", "head", "desk_oblique", "desk_top", "body", "ego", "second_hand",
               "clutter", "object")


def performer_hand(spec: TakeSpec):
    """The hand calibrated on take `spec` tracked from its start pose (both ways, defaults):
    with its keypoints' proportions, what `track --init-keypoints --save-hand` saves; made
    once per run."""
    if spec.name not in _PERFORMER:
        path = eval_take(spec)
        solve = TakeSolve(Take.open(path), default_hand(spec.side), init_keypoints=start_pose(path))
        solve.run()
        _PERFORMER[spec.name] = solve.tracker.calibrated_model()
    return _PERFORMER[spec.name]


def performer_table(split: str, frames: int, scenes, rows: list[dict]) -> list[dict]:
    """The split from the depth alone with the performer's hand: the hand calibrated on the
    cleanest other take of the same hand (CLEAN_FIRST) from its start pose (`performer_hand`),
    calibration off (`track
    --model HAND.npz --size-frames 0`): one take with a start pose, then every take of that
    hand from the depth alone. Beside the defaults' `rows` (split_table's)."""
    specs = split_specs(split, frames, scenes)
    print(f"\n{split} split from the depth alone: defaults / with the hand saved from the cleanest other "
          f"take of the same hand, tracked from its start pose (its keypoints' proportions; calibration off)")
    print(f"{'take':52s} {'mean':>6s} {'<20':>5s} | {'mean':>6s} {'<20':>5s} {'lost':>4s}  hand from")
    auto = [r for r in rows if not r["start"]]
    out = []
    for spec, before in zip(specs, auto):
        others = [o for o in specs if o.hand == spec.hand and o.name != spec.name]
        if not others:
            continue
        source = min(others, key=lambda o: CLEAN_FIRST.index(o.scene))
        m = synthetic_row(eval_take(spec), False, overlay_frames=(), model=performer_hand(source), settings=GIVEN)
        out.append((before, m))
        print(f"{spec.scene + ' ' + spec.hand + ' ' + spec.motion + ' s' + str(spec.seed):52s} "
              f"{before['mean_mm']:6.1f} {before['under20_pct']:5.1f} | {m['mean_mm']:6.1f} "
              f"{m['under20_pct']:5.1f} {m['lost']:4d}  {source.scene} s{source.seed}", flush=True)
    print(f"{'  mean over these takes':52s} {np.nanmean([b['mean_mm'] for b, _ in out]):6.1f} "
          f"{np.mean([b['under20_pct'] for b, _ in out]):5.1f} | {np.nanmean([m['mean_mm'] for _, m in out]):6.1f} "
          f"{np.mean([m['under20_pct'] for _, m in out]):5.1f} {sum(m['lost'] for _, m in out):4d}")
    return [m for _, m in out]


def more_table(count: int, frames: int) -> list[dict]:
    """The further tuning takes (`more_tuning_specs`) from the depth alone: a line each, then
    the mean, the share of frames under 20 mm and the takes over 20 mm (what a change to the
    search is judged by: one take per scene is one draw of each scene's search)."""
    specs = more_tuning_specs(count, frames)
    print(f"\nMore tuning takes: {len(specs)} x {frames} frames (the tuning split's hands and motions, "
          f"seeds {specs[0].seed}-{specs[-1].seed}), from the depth alone")
    print(HEADER)
    rows = []
    for spec in specs:
        m = synthetic_row(eval_take(spec), False, overlay_frames=(0,), tag="more")
        rows.append(m)
        print(fmt(f"{spec.scene} {spec.hand} {spec.motion} s{spec.seed}", False, m), flush=True)
    bad = [f"{s.scene} s{s.seed}" for s, r in zip(specs, rows) if not r["mean_mm"] < 20]
    print(mean_line("  mean over these takes", False, rows))
    print(f"  over 20 mm: {len(bad)} of {len(rows)} ({', '.join(bad)})")
    return rows


def split_table(split: str, frames: int, scenes, starts=(False, True)) -> list[dict]:
    specs = split_specs(split, frames, scenes)
    print(f"\n{split} split: {len(specs)} takes x {frames} frames, 320x240, hands "
          f"{', '.join(sorted({s.hand for s in specs}))}; motions {', '.join(sorted({s.motion for s in specs}))}")
    print(HEADER)
    rows = []
    for spec in specs:
        path = eval_take(spec)
        for start in starts:
            m = synthetic_row(path, start)
            rows.append(dict(m, start=start))
            print(fmt(f"{spec.scene} {spec.hand} {spec.motion} s{spec.seed}", start, m), flush=True)
    for start in starts:
        print(mean_line("  mean over the split", start, [r for r in rows if r["start"] == start]))
    return rows


def mean_line(label: str, start: bool, rows: list[dict]) -> str:
    """A table's closing line over its `rows`: the means of `fmt`'s columns (ms: medians)."""
    # (a take lost on every frame has no error to average: counted apart, not NaN)
    none = sum(not np.isfinite(r["mean_mm"]) for r in rows)
    mean = np.nanmean([r["mean_mm"] for r in rows]) if none < len(rows) else float("nan")
    return (f"{label:52s} {'yes' if start else 'no':5s} "
            f"{mean:6.1f} {np.mean([r['under20_pct'] for r in rows]):5.1f} "
            f"{np.nanmean([r['frame0_mm'] for r in rows]):5.1f} {sum(r['lost'] for r in rows):4d} "
            f"{np.median([r['ms_median'] for r in rows]):6.0f} "
            f"{np.median([r['ms_p95'] for r in rows]):6.0f}"
            + (f"   ({none} take(s) lost on every frame, left out of the mean)" if none else ""))


def real_takes() -> list[Path]:
    """The real take folders that have a pose placed by eye, in name order."""
    return sorted(p for p in REAL.iterdir() if (p / "start_pose_by_eye.json").exists())


def real_table(starts=(False, True), frames: int | None = None):
    takes = real_takes()
    print(f"\nReal takes ({REAL.relative_to(REPO)}: RealSense SR305, 640x480, no ground truth; "
          "frame 0 against the pose placed by eye)")
    print(f"{'take':18s} {'start':5s} {'frames':>6s} {'lost':>4s} {'off':>3s} {'ms med':>6s} {'p95':>6s} "
          f"{'res':>5s} {'expl0':>5s} {'thumb0':>6s} {'tips0':>6s} {'mirrored':>8s} {'scale':>5s}")
    print("  (off: frames whose palm lies outside the box drawn around the hand, hand_boxes_by_eye.json)")
    for path in takes:
        eye = other_world.pose_by_eye(path)
        boxes = other_world.hand_boxes(path)
        for start in starts:
            take, results = solve(path, "right", eye if start else None)
            if frames:
                results = results[:frames]
            model = default_hand("right")
            for frame, r in zip(take.frames(), results):
                if frame.index == 0:
                    hand = other_world.skeleton_mask(frame.depth, take.intrinsics, eye)
                    rendered = other_world.model_depth(model, r.params, take.intrinsics, r.scale)
                    expl0 = other_world.explained_share(frame.depth, hand, rendered)
                img = overlay(frame.depth, take.intrinsics, r.keypoints, eye if frame.index == 0 else None,
                              label=f"{path.name} f{frame.index} {'start' if start else 'auto'} "
                                    f"res {r.residual_mm:.1f} mm", lost=r.lost)
                out = OVERLAYS / "real" / f"{path.name}_{'start' if start else 'auto'}_f{frame.index:03d}.png"
                out.parent.mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(out), img)
            m = other_world.summarise(results)
            e = other_world.by_eye(results[0].keypoints, eye)
            off = sum(other_world.off_the_hand(r.keypoints, b, take.intrinsics) for r, b in zip(results, boxes))
            print(f"{path.name:18s} {'yes' if start else 'no':5s} {m['frames']:6d} {m['lost']:4d} {off:3d} "
                  f"{m['ms_median']:6.0f} {m['ms_p95']:6.0f} {m['residual_mm']:5.1f} {expl0 * 100:5.1f} "
                  f"{e['thumb_mm']:6.0f} {e['tips_mm']:6.0f} {'MIRRORED' if e['mirrored'] else 'no':>8s} "
                  f"{m['scale']:5.2f}", flush=True)


REAL_SEEDS = (1, 2, 3, 4)
WRONG_THUMB_MM, WRONG_TIPS_MM = 60.0, 30.0   # frame 0 that far from the pose by eye is another pose,
                                              #   not a by-eye error (±5 px, 2-3 cm)


def real_seeds_table(seeds=REAL_SEEDS, starts=(False, True)):
    """The real takes again with other seeds (the sample sets of every solve): seed 0's row
    alone is one draw of a search that can go either way on a real frame."""
    takes = real_takes()
    print(f"\nReal takes, seeds {', '.join(map(str, seeds))} (the table above is seed 0): frame 0 wrong "
          f"(mirrored, or thumb tip > {WRONG_THUMB_MM:.0f} mm or fingertips > {WRONG_TIPS_MM:.0f} mm from the "
          "pose by eye), frames off the hand, lost; thumb0 and tips0 the median over the seeds")
    print(f"{'take':18s} {'start':5s} {'runs':>4s} {'wrong0':>6s} {'mirr0':>5s} {'off':>7s} {'lost':>7s} "
          f"{'thumb0':>6s} {'tips0':>6s} {'ms med':>6s}")
    for path in takes:
        eye = other_world.pose_by_eye(path)
        boxes = other_world.hand_boxes(path)
        for start in starts:
            wrong = mirrored = off = lost = frames = 0
            thumb, tips, ms = [], [], []
            for seed in seeds:
                take, results = solve(path, "right", eye if start else None, TrackerSettings(seed=seed))
                e = other_world.by_eye(results[0].keypoints, eye)
                wrong += bool(e["mirrored"] or e["thumb_mm"] > WRONG_THUMB_MM or e["tips_mm"] > WRONG_TIPS_MM)
                mirrored += bool(e["mirrored"])
                off += sum(other_world.off_the_hand(r.keypoints, b, take.intrinsics) for r, b in zip(results, boxes))
                lost += sum(r.lost for r in results)
                frames += len(results)
                thumb.append(e["thumb_mm"])
                tips.append(e["tips_mm"])
                ms += [r.seconds * 1000 for r in results]
            print(f"{path.name:18s} {'yes' if start else 'no':5s} {len(seeds):4d} {wrong:6d} {mirrored:5d} "
                  f"{f'{off}/{frames}':>7s} {f'{lost}/{frames}':>7s} {np.nanmedian(thumb):6.0f} "
                  f"{np.nanmedian(tips):6.0f} {np.median(ms):6.0f}", flush=True)


ABLATION = {
    "none (sensor.py's model)": {},
    "flying pixels": dict(flying_prob=0.3),
    "ToF multipath": dict(multipath=0.25),
    "structured-light steps": dict(baseline=0.05),
    "grazing holes": dict(grazing_deg=72.0),
    "dark holes": dict(dark_fraction=0.04),
    "all (RealSensorModel())": None,
}


def ablation(frames: int):
    """The built-in hand in the plain scene, tap motion, each artefact alone: what each
    costs the tracker on the hand it was built from."""
    off = dict(base=SensorModel(), multipath=0.0, flying_prob=0.0, baseline=0.0, grazing_deg=89.9,
               dark_fraction=0.0)
    print(f"\nSensor ablation: the built-in hand, plain scene, tap, {frames} frames, no start pose")
    print(HEADER)
    for k, (label, on) in enumerate(ABLATION.items()):
        sensor = RealSensorModel() if on is None else RealSensorModel(**{**off, **on})
        spec = TakeSpec("ablation", "plain", "builtin:right", "tap", 500, frames)
        path = eval_take(spec, sensor, tag=f"_a{k}")
        print(fmt(label, False, synthetic_row(path, False, overlay_frames=(0,), tag="")), flush=True)


SPEED_SCENES = ("plain", "desk_top", "sleeve", "body")
SLOW_MS = 150.0          # issue 17's p95 target a frame


def speed_table(frames: int = 60):
    """Per-frame time on longer takes of the tuning split (both ways, one core), the tracker's
    defaults against calibration off (`size_frames`, `digit_frames`, `shape_frames` 0: the
    hand's size and shape as given), so the ratio in one run says what calibration costs;
    the share of frames over SLOW_MS and the slowest frames say where the p95 goes."""
    specs = [s for s in split_specs("tuning", frames) if s.scene in SPEED_SCENES]
    print(f"\nSpeed: tuning-split takes x {frames} frames, both ways, one core; defaults / calibration off")
    print(f"{'take':44s} {'calib':5s} {'mean':>6s} {'lost':>4s} {'ms med':>6s} {'p95':>6s} "
          f"{'>150':>5s}  slowest frames (ms)")
    for spec in specs:
        path = eval_take(spec)
        gt = np.load(path / "gt.npz")
        for label, settings in (("on", None), ("off", GIVEN)):
            take = Take.open(path)
            results = track_take_both_ways(take, default_hand(spec.side), settings)
            m = other_world.summarise(results, gt["keypoints"])
            ms = np.array([r.seconds for r in results]) * 1000
            slow = ", ".join(f"f{i} {ms[i]:.0f}" for i in np.argsort(ms)[::-1][:4])
            print(f"{spec.scene + ' ' + spec.hand + ' ' + spec.motion:44s} {label:5s} {m['mean_mm']:6.1f} "
                  f"{m['lost']:4d} {m['ms_median']:6.0f} {m['ms_p95']:6.0f} "
                  f"{np.mean(ms > SLOW_MS) * 100:4.0f}%  {slow}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help=f"scenes {', '.join(QUICK_SCENES)}, 5 frames")
    ap.add_argument("--frames", type=int, default=8, help="frames per synthetic take")
    ap.add_argument("--no-real", action="store_true")
    ap.add_argument("--splits", default="tuning,report")
    ap.add_argument("--no-proportions", dest="proportions", action="store_false",
                    help="without the tables of the splits tracked with each hand's own proportions given "
                         "and with the hand saved from another take's start pose")
    ap.add_argument("--speed-frames", type=int, default=60, help="frames per take of the speed table (0: none)")
    ap.add_argument("--more", type=int, default=0, metavar="N",
                    help="also N further tuning takes from the depth alone (more_tuning_specs; 40: ~5 min)")
    args = ap.parse_args(argv)
    t0 = time.time()
    shutil.rmtree(OVERLAYS, ignore_errors=True)      # this run's overlays only (not an earlier --quick's)
    frames = 5 if args.quick else args.frames
    scenes = QUICK_SCENES if args.quick else SCENES
    check_disjoint(split_specs("tuning"), split_specs("report"))
    check_disjoint(more_tuning_specs(max(args.more, 1)), split_specs("report"))
    splits = args.splits.split(",")
    if not args.quick:
        floor_table([s for split in splits for s in split_specs(split, frames)])
    for split in splits:
        rows = split_table(split, frames, scenes)
        if args.proportions and not args.quick:
            proportions_table(split, frames, scenes, rows)
            performer_table(split, frames, scenes, rows)
        if split == "tuning" and args.more:
            more_table(args.more, frames)
    if not args.no_real:
        real_table()
        if not args.quick:
            real_seeds_table()
    if not args.quick:
        ablation(6)
        if args.speed_frames:
            speed_table(args.speed_frames)
    print(f"\n(evaluation took {time.time() - t0:.0f} s; overlays in {OVERLAYS.relative_to(REPO)}/)")


if __name__ == "__main__":
    main()
