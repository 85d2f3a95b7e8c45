"""What the tracker can be told (`TrackerSettings`) and what it hands back per frame
(`FrameResult`). Each setting's comment says what it does and, for the tuned ones, what the
benchmark measured when it was set (12 synthetic takes, several tracker seeds)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class TrackerSettings:
    optimiser: str = "smd"            # 'smd' | 'gd' | 'bfgs' | 'powell' | 'apf'
    iterations: int = 32              # at most, per frame (12 takes x 2 seeds: 40 -> 38 the same
                                      #   accuracy, 5.1 vs 4.8 mm, and 2 ms per frame less; 38 -> 34
                                      #   to pay for polish_steps, see there: the benchmark's median
                                      #   was 32.1-33.6 ms a frame at 36). 34 -> 32 when SMD's step
                                      #   sizes no longer collapsed (solver/smd.py: most frames had
                                      #   stopped at 10 iterations, now nearly all run to the cap;
                                      #   the benchmark's median 31.8-33.6 ms at 34): 12 + 12 takes
                                      #   x 6 seeds 2.84 / 98.6 -> 2.88 / 98.2 (matched, mean mm /
                                      #   % frames < 20 mm), 3.05 / 98.0 -> 3.11 / 97.2, ~1 ms less
                                      #   Solved both ways (the default for a take): half of them
                                      #   forward, fewer backward (two_pass.py)
    tol: float = 0.5                  # converged when the pose drifts < tol·PARAM_SCALE over
    drift_window: int = 5             #   this many iterations (net drift, not the noisy steps)
    min_iterations: int = 10          #   and at least this many were done
    average_last: int = 6             # the result is the mean of the last iterates
    polish_steps: int = 2             # then Levenberg-Marquardt steps on the same objective over a
                                      #   fixed point set, the thumb held (polish.py; 0 = the paper's
                                      #   SMD alone). 12 tuning + 12 mismatched takes x 3 seeds, mean
                                      #   mm / % frames < 20 mm: SMD alone 3.41 / 97.2 and 4.06 / 95.8;
                                      #   2 steps 3.07 / 98.5, 3.77 / 97.1 at 38 iterations (+3 ms a
                                      #   frame), 3.17 / 98.0, 3.99 / 96.4 at 36, 3.20 / 97.4, 3.78 /
                                      #   96.0 at 35, 3.47 / 98.3, 3.90 / 96.5 at 34 (one seed's tap
                                      #   take 16 mm, a few frames far off); 1 step 3.06 / 98.2,
                                      #   3.91 / 96.4; the thumb finished too 3.03 / 98.6, 3.87 /
                                      #   94.4; the palm alone no gain
    first_step: float = 0.3           # fresh SMD step sizes: this share of a Gauss-Newton step
    reset_steps_after_init: bool = True   # tracking after a (re-)initialisation starts from them
    jacobian_every: int = 2           # finger Jacobian blocks fresh every k-th iteration, lagged
                                      #   in between (1 = eq. 9 exactly). 12 takes x 5 seeds:
                                      #   mean 3.5 mm and 95 % of frames < 20 mm either way,
                                      #   1.2 ms per frame faster
    points_per_phalanx: int = 2       # §3.4
    palm_points: int = 15             # §3.4
    stochastic: bool = True           # False: the deterministic sampling of §5.3
    mu: float = 0.03                  # §5.1 has 0.09; with μ normalised per parameter (solver/smd.py)
                                      # 0.03 tracks better here (bench: 8 takes, 15.1 -> 11.4 mm)
    lam: float = 1.0                  # §5.1
    blowup: float = 10.0              # SMD divergence guard (solver/smd.py; 0 = the paper's form)
    visibility_every: int = 5         # §3.4
    robust: float | None = 0.02       # Huber threshold on residuals, m; None = paper's pure form
    occlusion: float = 0.02           # m: a model point this far behind the observed surface is
                                      #   taken as hidden in the data, no pull (0: off); 12 takes:
                                      #   mean 9.8 -> 5.2 mm (1.2 cm: 11.1, 3 cm: 6.4)
    edge_px: float = 1.5              # no background pull within this many px of the silhouette
    data_points: int = 20             # data -> model pairs per visibility pass (0 = paper's form)
    pool_per_part: int = 60           # candidate surface points per phalanx (3x on the palm)
    prior: float = 2e-5               # neighbour-finger prior, m²/rad² (0 = paper's form)
    synergy: float = 3e-4             # PIP-follows-MCP prior per finger, m²/rad² (0 = off);
                                      #   12-take set: mean 10.7 -> 10.6 mm, median 7.1 -> 4.9,
                                      #   frames < 20 mm 59 -> 73 % (the synthetic motions all
                                      #   flex PIP with MCP: the benchmark flatters it)
    crossing: float = 1e-2            # adjacent fingers swung past each other, m²/rad² (0 = off);
                                      #   12 takes: fast 5-9 -> 4-6 mm, frames < 20 mm 28-83 -> 92-99 %
    collision: float = 30.0           # thumb into the palm or fingers (collision.py), weight on ½ Σ pen² (0 = off);
                                      #   12 takes x 2 seeds: behind 7-10 -> 5-7 mm, frames < 20 mm
                                      #   33-57 -> 60-79 %, all frames < 20 mm 75-81 -> 83-85 % (palm
                                      #   only; the fingers added with the valid fists: no change)
    thumb_hold: float = 1e-2          # a thumb out of sight is held at the pose it was last seen in,
                                      #   m²/rad² per parameter (0 = off; objective.py). With a new
                                      #   size keeping the hand centred (tracker.recentred), 12 + 12
                                      #   takes x 6 seeds, mean mm / % frames < 20 mm (runs < 95 %
                                      #   of 72): matched 2.87 / 98.2 (7) -> 2.87 / 98.8 (4), mismatched
                                      #   3.11 / 97.2 (14) -> 2.95 / 98.0 (7); 3e-3: 2.93 / 98.0 (5),
                                      #   2.96 / 98.1 (6); recentring alone 2.97 / 97.3 (6), 3.00 /
                                      #   97.0 (9): back-of-hand thumbs still curled out of sight
    wrist_margin: float = 0.0075      # hand pixels kept behind the predicted wrist plane, m
    prediction: float = 0.5           # damping of the constant-velocity prediction, digits
    prediction_palm: float = 0.8      #   and palm (a rigid hand keeps its speed: 0.5 -> 0.8 on
                                      #   12 takes x 3 seeds mean 3.9/3.7/4.2 -> 3.5/3.5/3.2 mm,
                                      #   fast 4-6 -> 3-4; 1.0 overshoots; digits at 0.8 lose taps)
    calibrate_frames: int = 10        # frames whose votes fix the hand scale (0: off); 20 -> 10
                                      #   (later votes come from more curled, less certain poses):
                                      #   12 takes x 4 seeds 3.6 -> 3.4 mm, mismatched x 3 seeds
                                      #   4.4 -> 4.3 mm, and ~0.45 s less per take
    calibrate_digits: int = 16        # then frames whose votes fix each digit's length (0: off):
                                      #   the ±6 % takes track at 3.1 instead of 4.8 mm (90 -> 98 %
                                      #   < 20 mm) with the true lengths given; voted (12 takes x
                                      #   3 seeds) mismatched hands 4.32 -> 4.06 mm (94.4 -> 95.8 %),
                                      #   matched 3.39 -> 3.41 mm (96.9 -> 97.2 %); 8 votes: fewer
                                      #   gains. Each vote ~75 ms (median per frame +1-2 ms on
                                      #   60-frame takes, none on long ones)
    digit_max_flex: float = 30.0      # deg: a digit votes while its two flexions sum to less
    digit_min_seen: float = 0.3       # and this share of its points is visible (a straight
                                      #   finger facing the camera: ~0.45)
    init_iterations: int = 60         # per hypothesis at (re-)initialisation
    init_closed: bool = True          # closed-hand hypotheses beside the open ones
    init_retries: int = 2             # while the initial fit is doubtful, this many more hypotheses
                                      #   get the long solve (by their palm-only fit): 12 + 12 takes
                                      #   x 3 seeds 3.31 / 97.8 -> 2.88 / 98.9 (matched), 3.21 / 97.3
                                      #   -> 3.10 / 97.6 (mismatched); a 60-frame tap take's first
                                      #   frame was fitted back to front, 13 frames lost to it.
                                      #   Again with SMD's visibility fix, 3 seeds: 0 retries 2.87 /
                                      #   99.2, 3.16 / 96.7; 2 retries 2.69 / 99.3, 3.02 / 97.2
    init_settle: int = 2              # then solves on the pose's own segmentation (0 = off): 12 + 12
                                      #   takes x 3 seeds 2.88 / 98.9 -> 2.69 / 98.9 (matched), 3.10 /
                                      #   97.6 -> 3.02 / 97.3 (mismatched); 1 solve: 2.69 / 98.1,
                                      #   3.25 / 97.0; with SMD's visibility fix 3 solves 2.82 /
                                      #   98.0, 3.07 / 97.8 (2: 2.69 / 99.3, 3.02 / 97.2)
    recover_fingers: bool = True      # after a loss, also try the last palm with digits curled / open
    lost_residual_mm: float = 8.0     # rms residual of visible model points above this: lost
    lost_coverage: float = 0.55       # share of visible model points on hand pixels below this: lost
    lost_explained: float = 0.6       # share of hand pixels within 1 cm of the model below this: lost
    doubt_frames: int = 3             # this many doubtful frames in a row: a second opinion from
                                      #   the blob (0 = never); doubtful: rms residual above
    doubt_residual_mm: float = 4.5    #   this or hand pixels explained below this
    doubt_explained: float = 0.8      #   or less of the visible model on hand pixels than
    doubt_coverage: float = 0.85      #   this (fingers left sticking out of the silhouette)
    doubt_cooldown: int = 10          # doubtful frames before asking again after a lost opinion
                                      #   (12 takes: 30 -> 10 mean 3.97 -> 3.89 mm, seed 2 the same)
    doubt_turn: float = 20.0          # degrees: the second opinion also tries the tracked pose
                                      #   with its palm turned this much about each axis (0 = off)
    seed: int = 0
    max_width: int = 320              # frames wider than this are tracked on every k-th pixel
    optimiser_settings: dict = field(default_factory=dict)


@dataclass
class FrameResult:
    params: np.ndarray          # (26,) m / rad
    keypoints: np.ndarray       # (21,3) m camera space
    lost: bool
    seconds: float
    iterations: int
    residual_mm: float
    scale: float = 1.0
    error: str | None = None
