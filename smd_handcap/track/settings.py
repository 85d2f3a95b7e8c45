"""What the tracker can be told (`TrackerSettings`, one dataclass per stage, each passed
whole to the part that uses it) and what it hands back per frame (`FrameResult`).

One line of why per field; the measurements behind the tuned values are in docs/tuning.md.
The Blender preferences and both command lines start from these defaults.
"""
from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field

import numpy as np

from ..fit.settings import ObjectiveSettings, SamplingSettings


@dataclass
class SolveSettings:
    optimiser: str = "smd"            # 'smd' | 'gd' | 'bfgs' | 'powell' | 'apf'
    iterations: int = 32              # at most, per frame (both ways: half forward, fewer backward)
    tol: float = 0.5                  # converged when the pose drifts < tol·PARAM_SCALE over
    drift_window: int = 5             #   this many iterations (net drift, not the noisy steps)
    min_iterations: int = 10          #   and at least this many were done
    average_last: int = 6             # the result is the mean of the last iterates (Polyak)
    polish_steps: int = 2             # then Levenberg-Marquardt steps over a fixed point set (0: off)
    first_step: float = 0.3           # fresh SMD step sizes: this share of a Gauss-Newton step
    reset_steps_after_init: bool = True   # tracking after a (re-)initialisation starts from them
    max_step: float = 10.0            # no parameter moves more than this many mm / degrees an iteration
    mu: float = 0.03                  # SMD meta step, normalised per parameter (§5.1 has 0.09)
    lam: float = 1.0                  # SMD decay (§5.1)
    blowup: float = 10.0              # SMD divergence guard: E this many times the best (0: off)
    recheck_rms: float = 0.005        # m: a fit worse than this (or explaining less than
    recheck_explained: float = 0.8    #   this share) is compared with its prediction, and
    recheck_worse: float = 2.0        #   solved again fresh if this many times worse
    recheck_margin: float = 0.003     #   and by this much
    optimiser_settings: dict = field(default_factory=dict)


@dataclass
class MotionSettings:
    digits: float = 0.5               # damping of the constant-velocity prediction, digits
    palm: float = 0.8                 #   and palm (a rigid hand keeps its speed)


@dataclass
class SegmentSettings:
    wrist_margin: float = 0.0075      # m of hand pixels kept behind the predicted wrist plane
    max_width: int = 320              # frames wider than this are tracked on every k-th pixel
    reach: float | None = None        # m across the image from the predicted hand: farther is not hand
                                      #   while tracking (a box touching a fingertip); off: it moved
                                      #   real frames onto a head and a forearm (docs/tuning.md)
    plane_share: float = 0.2          # a plane over this share of the image (a desk, a wall) is
    plane_tol: float = 0.01           #   taken out of the depth within this many m (0 share: off)


@dataclass
class InitSettings:
    iterations: int = 60              # per hypothesis at (re-)initialisation
    closed: bool = True               # closed-hand hypotheses beside the open ones
    retries: int = 2                  # while the best fit is doubtful, this many more get a long solve
    settle: int = 2                   # then solves on the pose's own segmentation (0: off)
    recover_fingers: bool = True      # after a loss, also try the last palm with digits curled / open
    regions: int = 4                  # places the hand may be (init.hand_regions), tried while the fit is doubtful
    hand_share: float = 0.6           #   the likeliest place's clear fit is taken if the part classifier
                                      #   calls this much of it hand
    other_share: float = 0.5          # another place is tried if it calls this much of it hand
    background_front: float | None = 0.01   # m: the search's solves pull a point off the silhouette
                                      #   this much nearer than the data back in depth (objective.
                                      #   background_front; tracking keeps the paper's r_z = 0)


@dataclass
class CalibrationSettings:
    size_frames: int = 10             # frames whose votes fix the hand size (0: off)
    vote_every: int = 2               # the size is looked at on every k-th frame (its votes cost a frame 2-3x)
    digit_frames: int = 16            # then frames whose votes fix each digit's length (0: off)
    digit_every: int = 4              #   looked at on every k-th frame (and the shape's)
    digit_max_flex: float = 30.0      # deg: a digit votes while its two flexions sum to less
    digit_min_seen: float = 0.3       #   and this share of its points is visible
    digit_min_votes: int = 3          # a digit's length changes once it has this many votes
    shape_frames: int = 0             # frames looked at after the size (a frame that fits badly counts)
                                      #   for votes on palm length, width, thickness (fit/shape.py; 0: off;
                                      #   ~0.5 s a voting frame, and no tracking gain measured)
    shape_min_votes: int = 3          # a shape factor changes once it has this many votes,
    shape_noise: float = 2.0          #   their median off 1 by this many times its own noise
    shape_facing: float = 0.7         # palm length and width vote with the palm within acos(this) of
                                      #   square to the camera (edge-on it shows neither)
    shape_palm_seen: float = 0.3      #   and this share of the palm's points visible
    settled_votes: int = 4            # the size is settled once this many last votes lie
    settled_spread: float = 0.01      #   within this of their median
    vote_rms: float = 0.006           # m: a frame is looked at for a vote below this residual
    vote_explained: float = 0.8       #   and above this share of hand pixels explained
    keep_rms: float = 0.005           # m: a vote (and a digit vote's frame) counts below this,
    keep_coverage: float = 0.8        #   with this share of the model on the hand
    keep_explained: float = 0.85      #   and this share of the hand explained
    floor_ratio: float = 1.2          # both residual gates at least this many times the take's fit level
    from_keypoints: bool = True       # a start pose's keypoints give the palm and digit proportions too
                                      #   (fit/proportions.py), kept if they fit its frame better


@dataclass
class LostSettings:
    residual_mm: float = 8.0          # rms residual of visible model points above this: lost,
    residual_ratio: float = 2.0       #   and above this many times the take's fit level
    floor_frames: int = 15            # the take's fit level: the median rms of its last frames that
    floor_max: float = 0.007          #   fit (coverage, explained), m at most (a hand that is not the
                                      #   model's fits a few mm worse everywhere: its gates follow),
    floor_min_frames: int = 5         #   once this many fitted (a few frames' level is not the take's)
    coverage: float = 0.55            # share of visible model points on hand pixels below this: lost
    explained: float = 0.6            # share of hand pixels within 1 cm of the model below this: lost
    search_again: bool = True         # a tracked frame that comes out lost is searched for afresh at once
    kept_if_best: bool = True         #   and kept if the search found nothing likelier (its model on the hand)


@dataclass
class DoubtSettings:
    frames: int = 3                   # this many doubtful frames in a row: a second opinion (0: never)
    residual_mm: float = 4.5          # doubtful: rms residual above this (and above
    residual_ratio: float = 1.4       #   this many times the take's fit level),
    explained: float = 0.8            #   or hand pixels explained below this,
    coverage: float = 0.85            #   or less of the visible model on hand pixels than this
    cooldown: int = 10                # doubtful frames before asking again after a lost opinion,
    backoff: int = 3                  #   doubled after each of this many more lost in a row (0: off)
    turn: float = 20.0                # degrees: also the tracked palm turned this much about each axis
    margin: float = 0.7               # a second opinion replaces the track this much better


@dataclass
class TrackerSettings:
    sampling: SamplingSettings = field(default_factory=SamplingSettings)
    objective: ObjectiveSettings = field(default_factory=ObjectiveSettings)
    solve: SolveSettings = field(default_factory=SolveSettings)
    motion: MotionSettings = field(default_factory=MotionSettings)
    segment: SegmentSettings = field(default_factory=SegmentSettings)
    init: InitSettings = field(default_factory=InitSettings)
    calibration: CalibrationSettings = field(default_factory=CalibrationSettings)
    lost: LostSettings = field(default_factory=LostSettings)
    doubt: DoubtSettings = field(default_factory=DoubtSettings)
    seed: int = 0

    def changed(self, **changes) -> "TrackerSettings":
        """A copy with fields changed, stage and field joined by a double underscore
        (`changed(solve__iterations=10, calibration__size_frames=0, seed=2)`); nothing is
        shared with this one."""
        stages: dict[str, dict] = {}
        top = {}
        for key, value in changes.items():
            stage, sep, name = key.partition("__")
            if not sep:
                top[key] = value
                continue
            part = getattr(self, stage, None)
            if not dataclasses.is_dataclass(part) or name not in {f.name for f in dataclasses.fields(part)}:
                raise TypeError(f"TrackerSettings has no setting {key!r}")
            stages.setdefault(stage, {})[name] = value
        out = dataclasses.replace(copy.deepcopy(self), **top)
        for stage, values in stages.items():
            out = dataclasses.replace(out, **{stage: dataclasses.replace(getattr(out, stage), **values)})
        return out

    def without_calibration(self) -> "TrackerSettings":
        """A copy that calibrates nothing (size, digit and shape frames 0): a hand whose
        proportions are given."""
        return self.changed(calibration__size_frames=0, calibration__digit_frames=0, calibration__shape_frames=0)

    def get(self, key: str):
        """A setting by its `changed` name (`get("solve__iterations")`)."""
        stage, sep, name = key.partition("__")
        return getattr(getattr(self, stage), name) if sep else getattr(self, key)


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
