"""The bake's smoothing, measured (paper §5.4; issue 19 item 7).

    .venv/bin/python -m bench.smoothing_bench [--frames 90] [--png build/bench/smoothing.png]

Synthetic takes with ground truth (build/bench/, as the tracking benchmark makes them) are
tracked both ways, as `track` does by default, with the built-in hand and with another hand
(0.9× size, digit lengths ±6 %). Each take's solved parameters are then smoothed four ways
and turned into keypoints with the hand the tracker calibrated:

- raw: as tracked;
- adaptive: the paper's adaptive linear filter at the bake's default strength 0.5
  (track/filter.py), and at strength 1.0;
- Butterworth: 2nd order, zero phase (filtfilt), cut-off `BUTTER_HZ`;
- One Euro (Casiez et al. 2012): min cut-off `EURO_MIN_HZ`, β `EURO_BETA`, run forward.

Per take: the mean keypoint error against the truth (mm), the jitter (the mean absolute
second difference of the keypoints over time, mm / frame², the truth's own alongside) and
the worst frame (the largest per-frame mean keypoint error). The targets: the adaptive
filter lowers the mean error, halves the jitter and raises the fast take's worst frame by
under 2 mm. A PNG plots one joint (the index fingertip's depth) raw / adaptive / truth.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from smd_handcap.model import dofs, kinematics  # noqa: E402

BUTTER_HZ = 6.0
EURO_MIN_HZ, EURO_BETA, EURO_D_HZ = 1.0, 0.5, 1.0
FILTERS = ("raw", "adaptive", "adaptive 1.0", "butterworth", "one euro")


def _prepare(params: np.ndarray, lost: np.ndarray) -> np.ndarray:
    """Lost frames filled by interpolation, palm Euler angles unwrapped: what the non-adaptive
    filters need (the adaptive filter does the same itself)."""
    p = np.array(params, float)
    good = ~np.asarray(lost, bool)
    if good.any() and not good.all():
        x = np.arange(len(p))
        for c in range(p.shape[1]):
            p[:, c] = np.interp(x, x[good], p[good, c])
    p[:, dofs.ROTATION] = np.unwrap(p[:, dofs.ROTATION], axis=0)
    return p


def butterworth(params, lost=None, fps: float = 30.0, cutoff: float = BUTTER_HZ) -> np.ndarray:
    from scipy.signal import butter, filtfilt
    p = _prepare(params, np.zeros(len(params), bool) if lost is None else lost)
    if len(p) < 10:
        return p
    b, a = butter(2, min(cutoff / (fps / 2), 0.99))
    return np.clip(filtfilt(b, a, p, axis=0), dofs.LOWER, dofs.UPPER)


def one_euro(params, lost=None, fps: float = 30.0, min_cutoff: float = EURO_MIN_HZ,
             beta: float = EURO_BETA, d_cutoff: float = EURO_D_HZ) -> np.ndarray:
    """The One Euro filter on every parameter (causal, run forward)."""
    p = _prepare(params, np.zeros(len(params), bool) if lost is None else lost)
    te = 1.0 / fps

    def alpha(cutoff):
        tau = 1.0 / (2 * np.pi * cutoff)
        return 1.0 / (1.0 + tau / te)

    out = np.empty_like(p)
    x_prev, dx_prev = p[0].copy(), np.zeros(p.shape[1])
    out[0] = x_prev
    for i in range(1, len(p)):
        dx = (p[i] - x_prev) / te
        a_d = alpha(d_cutoff)
        dx_hat = a_d * dx + (1 - a_d) * dx_prev
        cutoff = min_cutoff + beta * np.abs(dx_hat)
        a = alpha(cutoff)
        x_hat = a * p[i] + (1 - a) * x_prev
        out[i] = x_hat
        x_prev, dx_prev = x_hat, dx_hat
    return np.clip(out, dofs.LOWER, dofs.UPPER)


def adaptive(params, lost=None, fps: float = 30.0, strength: float = 1.0) -> np.ndarray:
    from smd_handcap.track.filter import adaptive_filter
    return adaptive_filter(params, lost, strength=strength, fps=fps)


def smoothed(params, lost, fps=30.0) -> dict:
    """Every filter of the table; 'adaptive' is the bake's default strength (0.5)."""
    return {"raw": np.asarray(params, float), "adaptive": adaptive(params, lost, fps, 0.5),
            "adaptive 1.0": adaptive(params, lost, fps, 1.0),
            "butterworth": butterworth(params, lost, fps), "one euro": one_euro(params, lost, fps)}


def jitter_mm(kp: np.ndarray) -> float:
    """Mean absolute second difference of (F,21,3) keypoints over time, mm / frame²."""
    if len(kp) < 3:
        return 0.0
    return float(np.linalg.norm(np.diff(kp, 2, axis=0), axis=-1).mean() * 1000)


def scores(model, tracks: dict, gt_kp: np.ndarray) -> dict:
    out = {}
    for name, p in tracks.items():
        kp = kinematics.keypoints(model, p)
        per_frame = np.linalg.norm(kp - gt_kp, axis=-1).mean(axis=1) * 1000
        out[name] = {"mean": float(per_frame.mean()), "jitter": jitter_mm(kp),
                     "worst": float(per_frame.max()), "kp": kp}
    return out


def track(path: Path):
    """(calibrated model, params (F,26), lost (F,)) of a take tracked both ways; kept beside
    the take (smoothing_track.npz, smoothing_hand.npz) so the filters can be re-run."""
    from smd_handcap.io.take import Take
    from smd_handcap.model.default_hand import default_hand
    from smd_handcap.model.hand_model import HandModel
    from smd_handcap.track.tracker import Tracker, TrackerSettings
    from smd_handcap.track.two_pass import per_pass_settings, run_both_ways
    cache, hand = path / "smoothing_track.npz", path / "smoothing_hand.npz"
    if cache.is_file() and hand.is_file():
        with np.load(cache) as z:
            return HandModel.load(hand), z["params"], z["lost"]
    take = Take.open(path)
    with np.load(path / "gt.npz") as z:
        side = str(z["side"])
    tracker = Tracker(default_hand(side), take.intrinsics, per_pass_settings(TrackerSettings()))
    results = list(run_both_ways(tracker, take))
    model = tracker.calibrated_model()
    params = np.array([r.params for r in results])
    lost = np.array([r.lost for r in results], bool)
    model.save(hand)
    np.savez(cache, params=params, lost=lost)
    return model, params, lost


def plot_png(path: Path, truth, raw, filt, title: str) -> None:
    """A line plot (cv2, no plotting library): truth black, raw red, adaptive blue."""
    import cv2
    w, h, m = 900, 360, 40
    img = np.full((h, w, 3), 255, np.uint8)
    allv = np.concatenate([truth, raw, filt]) * 1000
    lo, hi = float(allv.min()), float(allv.max())
    hi = hi if hi > lo else lo + 1

    def pts(v):
        x = m + np.arange(len(v)) * (w - 2 * m) / max(len(v) - 1, 1)
        y = h - m - (v * 1000 - lo) / (hi - lo) * (h - 2 * m)
        return np.stack([x, y], 1).astype(np.int32)

    cv2.rectangle(img, (m, m), (w - m, h - m), (200, 200, 200), 1)
    for v, colour in ((raw, (60, 60, 230)), (filt, (220, 120, 30)), (truth, (0, 0, 0))):
        cv2.polylines(img, [pts(v)], False, colour, 2 if v is truth else 1, cv2.LINE_AA)
    cv2.putText(img, title, (m, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "truth (black), raw (red), adaptive filter (blue); depth in mm, "
                     f"{lo:.0f}..{hi:.0f}", (m, h - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                (60, 60, 60), 1, cv2.LINE_AA)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)


def main(argv=None) -> int:
    from bench.track_bench import take_path
    ap = argparse.ArgumentParser(prog="python -m bench.smoothing_bench", description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--motions", default="grasp,tap,fast,behind")
    ap.add_argument("--png", default=str(Path(__file__).resolve().parents[1] / "build" / "bench"
                                         / "smoothing.png"))
    args = ap.parse_args(argv)
    hands = (("built-in", {}), ("other hand", dict(hand_scale=0.9, perturb=0.06)))
    print(f"Smoothing (both ways tracked, {args.frames} frames, 320x240): keypoint error mean / "
          "worst frame (mm), jitter (mm/frame²)")
    print(f"{'take':24s} " + " ".join(f"{f:>22s}" for f in FILTERS) + f" {'truth jitter':>13s}")
    totals = {f: [] for f in FILTERS}
    plotted = False
    for motion in args.motions.split(","):
        for label, kw in hands:
            path = take_path(motion, 320, 240, args.frames, **kw)
            model, params, lost = track(path)
            with np.load(path / "gt.npz") as z:
                gt = z["keypoints"][:len(params)]
            s = scores(model, smoothed(params, lost), gt)
            cells = " ".join(f"{s[f]['mean']:6.2f} /{s[f]['worst']:6.2f} j{s[f]['jitter']:5.2f}"
                             for f in FILTERS)
            print(f"{motion + ' ' + label:24s} {cells} {jitter_mm(gt):13.2f}", flush=True)
            for f in FILTERS:
                totals[f].append(s[f])
            if motion == "fast" and not plotted:
                tip = dofs.KEYPOINT_NAMES.index("index_tip")
                plot_png(Path(args.png), gt[:, tip, 2], s["raw"]["kp"][:, tip, 2],
                         s["adaptive"]["kp"][:, tip, 2], f"fast take, {label}: index fingertip depth")
                plotted = True
    print(f"{'mean over takes':24s} " + " ".join(
        f"{np.mean([t['mean'] for t in totals[f]]):6.2f} /{np.mean([t['worst'] for t in totals[f]]):6.2f} "
        f"j{np.mean([t['jitter'] for t in totals[f]]):5.2f}" for f in FILTERS))
    if plotted:
        print(f"plot: {args.png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
