"""Whose failure is each wrong first frame: the search's or the objective's (eval/attribution.py).

    .venv/bin/python -m bench.attribution_bench                  # both splits
    .venv/bin/python -m bench.attribution_bench --splits tuning

Frame 0 of every take of bench/real_bench.py's splits, from the depth alone: the searched
pose, the true pose (the true keypoints as the built-in hand poses them) and that pose
solved, each scored as the search compares places; first with the built-in hand's
proportions, then with the hand's own (size, palm, digit lengths fitted to its joints).
Columns per pose: mean keypoint error mm / score (lower is likelier the hand). Verdict:
right (searched pose under 20 mm), search (a true pose scores better: the objective knew
the hand, the search did not find it), objective (the wrong pose scores better), tie (the
scores within 10 % of each other).
Then the same verdicts over tracker seeds 0..n-1 (`--seeds`), counted per take, and on the
real takes' frame 0 with the pose placed by eye as the true one.
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # one core, as the other benches

import numpy as np  # noqa: E402

from bench.real_bench import eval_take, real_takes  # noqa: E402
from smd_handcap.eval import other_world  # noqa: E402
from smd_handcap.eval.attribution import VERDICTS, first_frame  # noqa: E402
from smd_handcap.eval.splits import split_specs  # noqa: E402
from smd_handcap.io.take import Take  # noqa: E402
from smd_handcap.model.default_hand import default_hand  # noqa: E402
from smd_handcap.track.settings import TrackerSettings  # noqa: E402

POSES = ("searched", "true", "true_solved")
REAL_WRONG_MM = 30.0   # the real takes' truth is a pose placed by eye


def counted(runs: list[dict], total: dict) -> dict:
    """{verdict: count} of `runs` (first_frame's results), each also added to `total`."""
    got = {v: sum(r["verdict"] == v for r in runs) for v in VERDICTS}
    for v in VERDICTS:
        total[v] += got[v]
    return got


def cell(row: tuple) -> str:
    error, score, _ = row
    return f"{error:5.0f} {score * 1000:6.1f}" if np.isfinite(score) else f"{error:5.0f}    inf"


def attribution_table(split: str, frames: int = 8) -> dict:
    """Prints the split's table (seed 0); returns {own_shape: {verdict: count}}."""
    print(f"\nFrame 0 of the {split} split, from the depth alone: search or objective "
          f"(error mm / score x 1000 of the searched, true and true-solved poses)")
    print(f"{'take':40s} | {'built-in proportions':44s} | {'the hand own proportions':44s}")
    print(f"{'':40s} | {'searched':>12s} {'true':>12s} {'solved':>12s} {'':5s}"
          f" | {'searched':>12s} {'true':>12s} {'solved':>12s}")
    counts = {False: {}, True: {}}
    for spec in split_specs(split, frames):
        path = eval_take(spec)
        take, gt = Take.open(path), np.load(path / "gt.npz")
        line = f"{spec.scene + ' ' + spec.hand + ' ' + spec.motion:40s}"
        for own in (False, True):
            out = first_frame(take.read(0), take.intrinsics, default_hand(spec.side), gt["keypoints"][0],
                              own_shape=own)
            counts[own][out["verdict"]] = counts[own].get(out["verdict"], 0) + 1
            line += " | " + " ".join(f"{cell(out[p]):>12s}" for p in POSES) + f" {out['verdict']:9s}"
        print(line, flush=True)
    for own in (False, True):
        print(f"  {'own' if own else 'built-in'} proportions: "
              + ", ".join(f"{k} {v}" for k, v in sorted(counts[own].items())))
    return counts


def seeds_table(split: str, seeds, frames: int = 8) -> dict:
    """Frame 0 over tracker seeds, the built-in proportions: per take how often the search
    is right, the search's failure, the objective's, a tie; the median searched error. A search
    change is judged on these counts (one seed's take flips on a small change)."""
    print(f"\nFrame 0 of the {split} split over seeds {', '.join(map(str, seeds))}, the built-in "
          f"proportions: right / search / objective / tie, median searched error mm")
    total = dict.fromkeys(VERDICTS, 0)
    for spec in split_specs(split, frames):
        path = eval_take(spec)
        take, gt = Take.open(path), np.load(path / "gt.npz")
        runs = [first_frame(take.read(0), take.intrinsics, default_hand(spec.side), gt["keypoints"][0],
                            TrackerSettings(seed=seed)) for seed in seeds]
        got = counted(runs, total)
        print(f"{spec.scene + ' ' + spec.hand + ' ' + spec.motion:40s} {got['right']:3d} {got['search']:3d} "
              f"{got['objective']:3d} {got['tie']:3d}  {np.median([r['searched'][0] for r in runs]):6.1f}", flush=True)
    print(f"  {split}: right {total['right']}, search {total['search']}, objective {total['objective']}, "
          f"tie {total['tie']} of {sum(total.values())}")
    return total


def real_table(seeds, wrong_mm: float = REAL_WRONG_MM) -> dict:
    """The real takes' frame 0 over tracker seeds, the pose placed by eye as the true one
    (a rough truth: wrong over `wrong_mm`, its own fit to the model is 10-15 mm off it)."""
    print(f"\nReal takes, frame 0 over seeds {', '.join(map(str, seeds))}, the pose by eye as the "
          f"true one (wrong over {wrong_mm:.0f} mm): right / search / objective / tie; median "
          f"searched error, searched and by-eye-solved scores x 1000")
    total = dict.fromkeys(VERDICTS, 0)
    for path in real_takes():
        take = Take.open(path)
        eye = other_world.pose_by_eye(path)
        runs = [first_frame(take.read(0), take.intrinsics, default_hand("right"), eye,
                            TrackerSettings(seed=seed), wrong_mm=wrong_mm) for seed in seeds]
        got = counted(runs, total)
        scores = " ".join(f"{r['searched'][1] * 1000:.1f}/{r['true_solved'][1] * 1000:.1f}" for r in runs)
        print(f"{path.name:40s} {got['right']:3d} {got['search']:3d} {got['objective']:3d} {got['tie']:3d}  "
              f"{np.median([r['searched'][0] for r in runs]):6.1f}  {scores}", flush=True)
    return total


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--splits", default="tuning,report")
    ap.add_argument("--frames", type=int, default=8, help="frames per take (the takes real_bench renders)")
    ap.add_argument("--seeds", type=int, default=4, help="tracker seeds of the seeds table (0: none)")
    args = ap.parse_args(argv)
    t0 = time.time()
    for split in args.splits.split(","):
        attribution_table(split, args.frames)
        if args.seeds:
            seeds_table(split, range(args.seeds), args.frames)
    if args.seeds:
        real_table(range(args.seeds))
    print(f"\n(attribution took {time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
