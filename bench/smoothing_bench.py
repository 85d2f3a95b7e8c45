"""The bake's smoothing, measured (paper §5.4; issue 19 item 7).

    .venv/bin/python -m bench.smoothing_bench [--frames 90] [--png build/bench/smoothing.png]

Synthetic takes with ground truth (build/bench/, as the tracking benchmark makes them) are
tracked both ways, as `track` does by default, with the built-in hand and with another hand
(0.9× size, digit lengths ±6 %). Each take's solved parameters are then smoothed four ways
and turned into keypoints with the hand the tracker calibrated:

- raw: as tracked;
- adaptive: the paper's adaptive linear filter at the bake's default strength 0.5
  (track/filter.py), and at strength 1.0;
- Butterworth: 2nd order, zero phase (filtfilt), its cut-off the best of `BUTTER_SWEEP`;
- One Euro (Casiez et al. 2012), run forward (causal), min cut-off and β the best of
  `EURO_SWEEP` (both baselines tuned on the tuning set, as the adaptive filter was).

Per take: the mean keypoint error against the truth (mm), the worst frame (the largest
per-frame mean keypoint error), the jitter (the mean absolute second difference of the
keypoints over time, mm / frame²; the truth's own alongside: a fast motion has much) and the
jitter of the error (keypoints − truth: the tracker's noise left). The targets: the adaptive
filter lowers the mean error, halves the jitter (read as the error's jitter: the noise halved
while the motion is kept) and raises the fast takes' worst frame by
under 2 mm. A PNG plots one joint (the index fingertip's depth on the first fast take) raw /
adaptive / truth, and below its error raw / adaptive.

Two sets: the tuning set (takes.py's motions, seed 0, the built-in and the 0.9x hand), on
which the adaptive filter's constants and the baselines' settings were chosen, and a
held-out set (`heldout_takes`: other seeds, sizes and digit lengths, eval_motions.py's
motions, the left WebXR hand and varied hands in the plain scene), only reported.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from smd_handcap.bake.smoothing import BUTTER_HZ, EURO_BETA, EURO_MIN_HZ, butterworth, one_euro  # noqa: E402,F401
from smd_handcap.model import dofs, kinematics  # noqa: E402

FILTERS = ("raw", "adaptive", "adaptive 1.0", "butterworth", "one euro")


def adaptive(params, lost=None, fps: float = 30.0, strength: float = 1.0) -> np.ndarray:
    from smd_handcap.track.filter import adaptive_filter
    return adaptive_filter(params, lost, strength=strength, fps=fps)


BUTTER_SWEEP = (4.0, 6.0, 8.0, 10.0)                       # Hz
EURO_SWEEP = tuple((m, b) for m in (1.0, 2.0, 4.0, 8.0) for b in (0.1, 1.0, 10.0))


def smoothed(params, lost, fps=30.0, butter_hz: float = BUTTER_HZ,
             euro=(EURO_MIN_HZ, EURO_BETA)) -> dict:
    """Every filter of the table; 'adaptive' is the bake's default strength (0.5)."""
    return {"raw": np.asarray(params, float), "adaptive": adaptive(params, lost, fps, 0.5),
            "adaptive 1.0": adaptive(params, lost, fps, 1.0),
            "butterworth": butterworth(params, lost, fps, butter_hz),
            "one euro": one_euro(params, lost, fps, euro[0], euro[1])}


def jitter_mm(kp: np.ndarray) -> float:
    """Mean absolute second difference of (F,21,3) keypoints over time, mm / frame²."""
    if len(kp) < 3:
        return 0.0
    return float(np.linalg.norm(np.diff(kp, 2, axis=0), axis=-1).mean() * 1000)


def scores(model, tracks: dict, gt_kp: np.ndarray) -> dict:
    """Per filter: mean error, worst frame (mm), jitter of the keypoints and of their error
    (the part of the jitter that is the tracker's noise, not the motion), mm / frame²."""
    out = {}
    for name, p in tracks.items():
        kp = kinematics.keypoints(model, p)
        per_frame = np.linalg.norm(kp - gt_kp, axis=-1).mean(axis=1) * 1000
        out[name] = {"mean": float(per_frame.mean()), "jitter": jitter_mm(kp),
                     "noise": jitter_mm(kp - gt_kp), "worst": float(per_frame.max()), "kp": kp}
    return out


def _best(tracked, make, configs):
    """The config of `make(params, lost, cfg)` with the lowest mean error over the takes."""
    def mean_error(cfg):
        errs = []
        for _, model, params, lost, gt in tracked:
            kp = kinematics.keypoints(model, make(params, lost, cfg))
            errs.append(np.linalg.norm(kp - gt, axis=-1).mean() * 1000)
        return float(np.mean(errs))
    return min(configs, key=mean_error)


# The held-out set (nothing is tuned on it): other sensor seeds, other hand sizes and digit
# lengths for takes.py's motions, and in the plain scene eval_motions.py's motions and the
# fast one on hands the tracker was not built from (the left WebXR hand, varied shapes).
HELDOUT_PLAIN = (("fast", 1.0, 0.0, 1), ("fast", 1.1, 0.06, 2), ("grasp", 1.05, 0.08, 3),
                 ("tap", 0.95, 0.06, 4), ("behind", 1.0, 0.0, 5))   # motion, scale, perturb, seed
HELDOUT_SCENE = (("pinch", "webxr:left", 100), ("count", "varied:11:right", 101),
                 ("spread", "varied:12:right", 102), ("pinch", "varied:13:left", 103),
                 ("count", "webxr:left", 104), ("spread", "varied:14:right", 105),
                 ("fast", "varied:11:right", 106))                   # motion, hand, seed
# ... and in scenes with props, where the tracker loses frames now and then
HELDOUT_PROPS = (("count", "webxr:left", "body", 110), ("spread", "varied:12:right", "object", 111),
                 ("pinch", "varied:13:left", "desk_top", 112), ("fast", "webxr:left", "sleeve", 113))


def heldout_takes(frames: int, props: bool = False) -> list[tuple[str, Path]]:
    """(label, take folder) of the held-out set (`props`: its takes in scenes with props),
    rendered once into build/bench/."""
    from bench.track_bench import ROOT, take_path
    from smd_handcap.eval.splits import TakeSpec
    from smd_handcap.synth.scene_takes import EVAL_TAKES_VERSION, write_eval_take
    out = [] if props else [(f"{m} s{sc:g} p{pe:g} seed{sd}", take_path(m, 320, 240, frames, sc, pe, sd))
                            for m, sc, pe, sd in HELDOUT_PLAIN]
    assets = Path(__file__).resolve().parents[1] / "tests" / "assets" / "webxr-generic-hand"
    scenes = list(HELDOUT_PROPS) if props else [(m, h, "plain", s) for m, h, s in HELDOUT_SCENE]
    for motion, hand, scene, seed in scenes:
        spec = TakeSpec("smoothing", scene, hand, motion, seed, frames)
        path = ROOT / f"{spec.name}_v{EVAL_TAKES_VERSION}"
        if not (path / "gt.npz").exists():
            write_eval_take(path, spec, assets)
        where = "" if scene == "plain" else f" {scene}"
        out.append((f"{motion} {hand.replace('varied:', 'shape ')}{where} seed{seed}", path))
    return out


def track(path: Path):
    """(calibrated model, params (F,26), lost (F,)) of a take tracked both ways (from the
    take's start_pose.json when it has one); kept beside the take (smoothing_track.npz,
    smoothing_hand.npz) so the filters can be re-run."""
    import json

    from smd_handcap.io.take import Take
    from smd_handcap.model.default_hand import default_hand
    from smd_handcap.model.hand_model import HandModel
    from smd_handcap.track.session import TakeSolve
    cache, hand = path / "smoothing_track.npz", path / "smoothing_hand.npz"
    if cache.is_file() and hand.is_file():
        with np.load(cache) as z:
            return HandModel.load(hand), z["params"], z["lost"]
    take = Take.open(path)
    with np.load(path / "gt.npz") as z:
        side = str(z["side"])
    start = path / "start_pose.json"
    eye = np.array(json.loads(start.read_text())["keypoints"]) if start.is_file() else None
    solve = TakeSolve(take, default_hand(side), init_keypoints=eye)
    results = solve.run()
    model = solve.tracker.calibrated_model()
    params = np.array([r.params for r in results])
    lost = np.array([r.lost for r in results], bool)
    model.save(hand)
    np.savez(cache, params=params, lost=lost)
    return model, params, lost


def _panel(img, top: int, series, label: str) -> None:
    """Lines of (values m, BGR colour, width) into the 900x360 band of `img` at row `top`."""
    import cv2
    w, h, m = 900, 360, 40
    allv = np.concatenate([v for v, _, _ in series]) * 1000
    lo, hi = float(allv.min()), float(allv.max())
    hi = hi if hi > lo else lo + 1
    cv2.rectangle(img, (m, top + m), (w - m, top + h - m), (200, 200, 200), 1)
    for v, colour, width in series:
        x = m + np.arange(len(v)) * (w - 2 * m) / max(len(v) - 1, 1)
        y = top + h - m - (v * 1000 - lo) / (hi - lo) * (h - 2 * m)
        cv2.polylines(img, [np.stack([x, y], 1).astype(np.int32)], False, colour, width, cv2.LINE_AA)
    cv2.putText(img, f"{label}, {lo:.1f}..{hi:.1f} mm", (m, top + h - 12), cv2.FONT_HERSHEY_SIMPLEX,
                0.45, (60, 60, 60), 1, cv2.LINE_AA)


def plot_png(path: Path, truth, raw, filt, title: str) -> None:
    """Two panels (cv2, no plotting library): one coordinate of a joint, truth black, raw red,
    adaptive blue; below, the error of raw and adaptive (the tracker's noise left)."""
    import cv2
    img = np.full((720, 900, 3), 255, np.uint8)
    red, blue = (60, 60, 230), (220, 120, 30)
    _panel(img, 0, [(raw, red, 1), (filt, blue, 1), (truth, (0, 0, 0), 2)],
           "truth (black), raw (red), adaptive filter (blue)")
    zero = np.zeros_like(truth)
    _panel(img, 360, [(zero, (180, 180, 180), 1), (raw - truth, red, 1), (filt - truth, blue, 2)],
           "error: raw (red), adaptive filter (blue)")
    cv2.putText(img, title, (40, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)


def load(takes) -> list:
    """(name, calibrated model, params, lost, true keypoints) of each (name, folder)."""
    out = []
    for name, path in takes:
        model, params, lost = track(path)
        with np.load(path / "gt.npz") as z:
            gt = z["keypoints"][:len(params)]
        out.append((f"{name} ({int(lost.sum())} lost)" if lost.any() else name, model, params,
                    lost, gt))
    return out


def table(title: str, tracked, butter_hz, euro) -> list:
    """Print one set's tables and its targets line; returns the per-take scores."""
    results = [(name, scores(model, smoothed(params, lost, butter_hz=butter_hz, euro=euro), gt), gt)
               for name, model, params, lost, gt in tracked]
    print(f"\n== {title}: {len(tracked)} takes tracked both ways ==")
    print("keypoint error, mean / worst frame (mm):")
    print(f"{'take':28s} " + " ".join(f"{f:>15s}" for f in FILTERS))
    for name, s_, _ in results:
        print(f"{name:28s} " + " ".join(f"{s_[f]['mean']:6.2f} / {s_[f]['worst']:6.2f}" for f in FILTERS))
    print(f"{'mean':28s} " + " ".join(
        f"{np.mean([r[1][f]['mean'] for r in results]):6.2f} / "
        f"{np.mean([r[1][f]['worst'] for r in results]):6.2f}" for f in FILTERS))
    print("jitter of the keypoints / of their error, the tracker's noise (mm/frame^2; the truth's "
          "own in the last column):")
    print(f"{'take':28s} " + " ".join(f"{f:>15s}" for f in FILTERS) + f" {'truth':>6s}")
    for name, s_, gt in results:
        print(f"{name:28s} " + " ".join(f"{s_[f]['jitter']:6.2f} / {s_[f]['noise']:6.2f}" for f in FILTERS)
              + f" {jitter_mm(gt):6.2f}")
    print(f"{'mean':28s} " + " ".join(
        f"{np.mean([r[1][f]['jitter'] for r in results]):6.2f} / "
        f"{np.mean([r[1][f]['noise'] for r in results]):6.2f}" for f in FILTERS)
        + f" {np.mean([jitter_mm(r[2]) for r in results]):6.2f}")
    print(targets(results))
    return results


def targets(results) -> str:
    """The issue's targets for the bake's adaptive filter (strength 0.5) on one set."""
    def mean(f, k):
        return float(np.mean([r[1][f][k] for r in results]))
    raw_m, ad_m = mean("raw", "mean"), mean("adaptive", "mean")
    raw_n, ad_n = mean("raw", "noise"), mean("adaptive", "noise")
    raw_j, ad_j = mean("raw", "jitter"), mean("adaptive", "jitter")
    fast = [r for r in results if r[0].startswith("fast")]
    worse = max((r[1]["adaptive"]["worst"] - r[1]["raw"]["worst"] for r in fast), default=float("nan"))
    return (f"targets (adaptive, strength 0.5): mean error {raw_m:.2f} -> {ad_m:.2f} mm "
            f"({'lower' if ad_m < raw_m else 'NOT lower'}); the error's jitter (noise) "
            f"x{ad_n / raw_n:.2f} ({'halved' if ad_n <= 0.5 * raw_n else 'NOT halved'}), the "
            f"keypoints' x{ad_j / raw_j:.2f}; fast takes' worst frame at most {worse:+.2f} mm "
            f"({'under' if worse < 2 else 'NOT under'} +2 mm)")


def main(argv=None) -> int:
    from bench.track_bench import take_path
    ap = argparse.ArgumentParser(prog="python -m bench.smoothing_bench", description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--motions", default="grasp,tap,fast,behind")
    ap.add_argument("--no-heldout", action="store_true", help="only the tuning set")
    ap.add_argument("--png", default=str(Path(__file__).resolve().parents[1] / "build" / "bench"
                                         / "smoothing.png"))
    args = ap.parse_args(argv)
    hands = (("built-in", {}), ("other hand", dict(hand_scale=0.9, perturb=0.06)))
    tuning = load([(f"{motion} {label}", take_path(motion, 320, 240, args.frames, **kw))
                   for motion in args.motions.split(",") for label, kw in hands])
    butter_hz = _best(tuning, lambda p, lost, c: butterworth(p, lost, 30.0, c), BUTTER_SWEEP)
    euro = _best(tuning, lambda p, lost, c: one_euro(p, lost, 30.0, *c), EURO_SWEEP)
    print(f"Smoothing ({args.frames} frames, 320x240). Butterworth {butter_hz:g} Hz and One Euro "
          f"(min {euro[0]:g} Hz, beta {euro[1]:g}) chosen on the tuning set, as were the adaptive "
          "filter's constants; the held-out set is only reported")
    results = table("tuning set", tuning, butter_hz, euro)
    if not args.no_heldout:
        table("held-out set", load(heldout_takes(args.frames)), butter_hz, euro)
        table("held-out set, scenes with props (frames lost)",
              load(heldout_takes(args.frames, props=True)), butter_hz, euro)
    fast = [r for r in results if r[0].startswith("fast")]
    if fast:
        name, s_, gt = fast[0]
        tip = dofs.KEYPOINT_NAMES.index("index_tip")
        plot_png(Path(args.png), gt[:, tip, 2], s_["raw"]["kp"][:, tip, 2], s_["adaptive"]["kp"][:, tip, 2],
                 f"{name}: index fingertip depth")
        print(f"plot: {args.png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
