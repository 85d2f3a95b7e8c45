"""Tracking benchmark: accuracy and speed on synthetic takes, and the paper's baselines.

    .venv/bin/python -m bench                 # everything (a few minutes)
    .venv/bin/python -m bench.track_bench --quick

Takes are synthesised once into build/bench/ (σ 1.5 mm at 0.5 m, 1 mm quantisation, 3 %
dropouts, edge holes, forearm and wall) and tracked from the depth alone (automatic
initialisation). Timings are wall-clock on one core (OpenBLAS single-threaded): median
per frame, 90th percentile, and the mean over the take (its first frame's search and the
calibration frames included).
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from smd_handcap import synth
from smd_handcap.io.take import Take  # noqa: E402
from smd_handcap.model import dofs  # noqa: E402
from smd_handcap.model.default_hand import default_hand  # noqa: E402
from smd_handcap.track.session import run_tracker, track_take, track_take_both_ways  # noqa: E402
from smd_handcap.track.tracker import Tracker, TrackerSettings  # noqa: E402
from smd_handcap.track.two_pass import backward_settings, per_pass_settings  # noqa: E402

ROOT = Path(__file__).resolve().parents[1] / "build" / "bench"


def take_path(motion, width, height, frames, hand_scale=1.0, perturb=0.0, seed=0) -> Path:
    name = (f"{motion}_{width}x{height}_{frames}f_s{hand_scale:g}_p{perturb:g}_seed{seed}"
            f"_v{synth.MOTIONS_VERSION}")
    path = ROOT / name
    if not (path / "gt.npz").exists():
        digit = None
        if perturb:
            rng = np.random.default_rng(seed + 100)
            digit = {d: float(1 + rng.normal(0, perturb)) for d in dofs.DIGITS}
        synth.synth_take(path, motion, frames=frames, width=width, height=height, seed=seed,
                         hand_scale=hand_scale, digit_scale=digit)
    return path


def run(path: Path, settings: TrackerSettings | None = None, frames: int | None = None,
        model=None, both_ways: bool = False):
    take = Take.open(path)
    gt = np.load(path / "gt.npz")
    results = []
    solve = track_take_both_ways if both_ways else track_take
    for r in solve(take, model or default_hand(str(gt["side"])), settings):
        results.append(r)
        if frames and len(results) >= frames:
            break
    n = len(results)
    kp = np.stack([r.keypoints for r in results])
    err = np.linalg.norm(kp - gt["keypoints"][:n], axis=-1) * 1000          # (F,21) mm
    tips = err[:, list(dofs.FINGERTIPS)]
    secs = np.array([r.seconds for r in results])
    return {
        "frames": n,
        "ms": float(np.median(secs) * 1000),
        "ms_p90": float(np.percentile(secs, 90) * 1000),
        "ms_avg": float(secs.mean() * 1000),        # the whole take: start-up and calibration too
        "iters": float(np.mean([r.iterations for r in results])),
        "mean": float(err.mean()), "median": float(np.median(err)),
        "tips": float(tips.mean()),
        "under20": float(np.mean(err.max(1) < 20) * 100),
        "lost": int(sum(r.lost for r in results)),
        "scale": float(results[-1].scale),
    }


HEADER = (f"{'take':34s} {'ms/f':>6s} {'p90':>6s} {'avg':>6s} {'iter':>5s} {'mean':>6s} {'med':>6s} "
          f"{'tips':>6s} {'<20mm':>6s} {'lost':>4s} {'scale':>5s}")


def row(name, m):
    return (f"{name:34s} {m['ms']:6.1f} {m['ms_p90']:6.1f} {m['ms_avg']:6.1f} {m['iters']:5.1f} {m['mean']:6.1f} "
            f"{m['median']:6.1f} {m['tips']:6.1f} {m['under20']:6.1f} {m['lost']:4d} {m['scale']:5.2f}")


MISMATCHED = (("0.9x size", dict(hand_scale=0.9)), ("1.1x size", dict(hand_scale=1.1)),
              ("fingers ±6%", dict(perturb=0.06)))


def bench_takes(frames: int, resolutions, motions, mismatched: bool = True):
    """(row name, take path) of the benchmark's takes: each motion at each resolution with
    the matched hand, then (320x240) with each of the MISMATCHED hands."""
    takes = [(f"{motion} {w}x{h}", take_path(motion, w, h, frames))
             for w, h in resolutions for motion in motions]
    if mismatched:
        takes += [(f"{motion} 320x240 {label}", take_path(motion, 320, 240, frames, **kw))
                  for label, kw in MISMATCHED for motion in motions]
    return takes


def accuracy_table(frames: int, resolutions, motions, mismatched: bool):
    print("Forward pass alone (`track --forward`, causal: as a live capture would be tracked; "
          "keypoint errors in mm, matched hand unless noted)")
    print(HEADER)
    for name, path in bench_takes(frames, resolutions, motions, mismatched):
        print(row(name, run(path)), flush=True)


def run_to_run(frames: int, resolutions, motions, seeds=(1, 2), mismatched: bool = True,
               both_ways: bool = False):
    """The takes again with other tracker seeds (the sample draws): tracking is
    path-dependent, one seed's row can be a few mm and many frames away from another's;
    a row that fails with every seed fails for a reason."""
    how = "both ways" if both_ways else "forward alone"
    print(f"\nRun to run, {how}: the takes with tracker seeds 0 (above), {', '.join(map(str, seeds))}"
          " (mean mm / % frames < 20 mm)")
    for name, path in bench_takes(frames, resolutions, motions, mismatched):
        cells = []
        for seed in seeds:
            m = run(path, TrackerSettings().changed(seed=seed), both_ways=both_ways)
            cells.append(f"{m['mean']:5.1f} / {m['under20']:5.1f}")
        print(f"{name:34s} " + "   ".join(cells), flush=True)


def digit_lengths(frames: int, motions, votes: int = 0):
    """The ±6 % finger takes and the matched ones without per-digit length calibration
    (`calibration.digit_frames=0`): what it gains where the proportions differ, what it costs
    where they do not (compare with the rows above)."""
    print(f"\nWithout per-digit lengths (calibration.digit_frames={votes}, 320x240)")
    print(HEADER)
    for label, kw in (("fingers ±6%", dict(perturb=0.06)), ("matched", {})):
        for motion in motions:
            m = run(take_path(motion, 320, 240, frames, **kw),
                    TrackerSettings().changed(calibration__digit_frames=votes))
            print(row(f"{motion} {label}", m), flush=True)


def both_ways(frames: int, resolutions, motions):
    """Every take solved both ways (`track`'s default: forward, back from the forward pass's
    last pose with its calibrated hand, the two averaged; two_pass.py's share of the
    iterations): ms are both passes'."""
    forward = per_pass_settings()
    print(f"Both ways (the default for a recorded take: forward at {forward.solve.iterations} iterations, "
          f"then backward from its last pose at {backward_settings(forward).solve.iterations}, averaged; "
          "ms: both passes; keypoint errors in mm, matched hand unless noted)")
    print(HEADER)
    for name, path in bench_takes(frames, resolutions, motions):
        print(row(name, run(path, both_ways=True)), flush=True)


def reused_hand(frames: int, motions, calibrate_on: str = "tap"):
    """Each mismatched hand calibrated once on its `calibrate_on` take (palm to the camera:
    size and digit lengths voted), then reused with calibration off on all its takes
    (`track --save-hand`, then `--model HAND --size-frames 0`): what a pipeline tracking
    many takes of one person gets, the back of the hand included."""
    print(f"\nHand calibrated once on the {calibrate_on} take, reused with calibration off (320x240)")
    print(HEADER)
    for label, kw in MISMATCHED:
        path = take_path(calibrate_on, 320, 240, frames, **kw)
        tracker = Tracker(default_hand(str(np.load(path / "gt.npz")["side"])), Take.open(path).intrinsics)
        for _ in run_tracker(tracker, Take.open(path)):
            pass
        hand = tracker.calibrated_model()
        lengths = " ".join(f"{v:.2f}" for v in tracker.digit_scale.values())
        print(f"  {label}: size {tracker.scale:.3f}, digit lengths {lengths}")
        for motion in motions:
            m = run(take_path(motion, 320, 240, frames, **kw),
                    TrackerSettings().changed(calibration__size_frames=0), model=hand)
            print(row(f"{motion} {label} reused", m), flush=True)


def baselines(frames: int):
    """The paper's comparison (§5.2, Table 1) on one grasp take: same tracker, other optimisers,
    without the deterministic finish (polish.py would finish every one of them alike); the
    product's default, SMD and the finish, as the last row."""
    path = take_path("grasp", 320, 240, max(frames, 30))
    print(f"\nBaselines on {path.name}, first {frames} frames (ratio = ms per frame / SMD's)")
    print(f"{'optimiser':12s} {'ms/f':>8s} {'ratio':>6s} {'mean mm':>8s} {'<20mm':>6s} {'lost':>5s}")
    configs = [
        ("smd", TrackerSettings()),
        ("smd μ=.09", TrackerSettings().changed(solve__mu=0.09)),       # the paper's meta step size
        ("gd", TrackerSettings().changed(solve__optimiser="gd")),
        ("bfgs", TrackerSettings().changed(solve__optimiser="bfgs")),
        ("powell", TrackerSettings().changed(solve__optimiser="powell",
                                             solve__iterations=4)),
        ("apf", TrackerSettings().changed(solve__optimiser="apf", sampling__palm_points=60,
                                          sampling__points_per_phalanx=10, solve__iterations=12,
                                          solve__optimiser_settings=dict(particles=300, layers=12))),
        ("smd determ.", TrackerSettings().changed(sampling__stochastic=False)),
        # equal, small budgets: where adaptive step sizes should show (paper: 7 vs 23 its)
        ("smd 12 it", TrackerSettings().changed(solve__iterations=12)),
        ("gd 12 it", TrackerSettings().changed(solve__optimiser="gd", solve__iterations=12)),
        ("smd 20 it", TrackerSettings().changed(solve__iterations=20)),
        ("gd 20 it", TrackerSettings().changed(solve__optimiser="gd", solve__iterations=20)),
        ("smd+polish", TrackerSettings()),
    ]
    base = None
    for name, s in configs:
        # a matched hand, no size calibration: its search would cost the same on every row
        finish = s.solve.polish_steps if name.endswith("+polish") else 0
        m = run(path, s.changed(calibration__size_frames=0, solve__polish_steps=finish), frames)
        base = base or m["ms"]
        print(f"{name:12s} {m['ms']:8.1f} {m['ms'] / base:6.2f} {m['mean']:8.1f} {m['under20']:6.1f} "
              f"{m['lost']:5d}", flush=True)


def memory(frames: int):
    """Peak traced memory while tracking the first 20 frames vs the whole take, forward and
    (a 20-frame take against the whole one) both ways: frames are streamed, read again going
    back, so the peak must not grow with take length."""
    import tracemalloc
    path = take_path("tap", 320, 240, frames)
    run(path, TrackerSettings(), 2)           # model, caches and imports outside the measurement
    print(f"\nMemory (tracemalloc peak while tracking {path.name})")
    for both in (False, True):
        for n in (20, frames):
            # (both ways solves a whole take before it returns: a 20-frame take of its own)
            take = take_path("tap", 320, 240, n) if both else path
            tracemalloc.start()
            run(take, TrackerSettings(), None if both else n, both_ways=both)
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            print(f"  {'both ways' if both else 'forward':9s} {n:4d} frames: peak {peak / 2**20:6.1f} MiB",
                  flush=True)


def reference_ms(repeats: int = 5) -> float:
    """Best of `repeats` timings of a fixed mix of small NumPy calls and Python loops, the
    tracker's kind of work: this machine's speed today (shared machines vary by 20 %)."""
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(81, 64)), rng.normal(size=(64, 65))
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(2000):
            c = a @ b
            c = np.sqrt(np.add.reduce(c * c, 0)).take(np.arange(0, 65, 2))
            sum(float(x) for x in c[:8])
        best = min(best, time.perf_counter() - t)
    return best * 1000


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="320x240 only, 30 frames, no baselines")
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--motions", default=",".join(synth.MOTIONS))
    ap.add_argument("--no-baselines", action="store_true")
    args = ap.parse_args(argv)
    motions = args.motions.split(",")
    t0 = time.time()
    before = reference_ms()
    print(f"Machine: reference workload {before:.0f} ms (the same Python and NumPy work every "
          "run; timed again at the end: a shared machine's speed drifts by 20 % within minutes)\n")
    if args.quick:
        accuracy_table(30, [(320, 240)], motions, mismatched=False)
    else:
        both_ways(args.frames, [(320, 240), (640, 480)], motions)
        run_to_run(args.frames, [(320, 240), (640, 480)], motions, both_ways=True)
        print()
        accuracy_table(args.frames, [(320, 240), (640, 480)], motions, mismatched=True)
        run_to_run(args.frames, [(320, 240), (640, 480)], motions)
        digit_lengths(args.frames, motions)
        reused_hand(args.frames, motions)
        memory(args.frames)
        if not args.no_baselines:
            baselines(20)
    print(f"\n(benchmark took {time.time() - t0:.0f} s; reference workload {before:.0f} ms at "
          f"the start, {reference_ms():.0f} ms at the end)")


if __name__ == "__main__":
    main()
