"""Whose failure is a wrong first frame: the search's or the objective's?

On a rendered take's first frame, three poses are scored the way the search compares its
places (`Tracker.pose_score`: the fit's badness on the pose's own segmentation over the share
the part classifier calls hand; lower is likelier):
- `searched`: the tracker's answer from the depth alone;
- `true`: the true keypoints as the tracker's model can pose them (`Tracker.start`'s fit);
- `true_solved`: the tracker's answer from that start pose (its first frame solved).
If the searched pose is wrong (mean keypoint error over `WRONG_MM`) and one of the true
poses scores better (the solved one while it is within `WRONG_MM` of the truth), the
objective would have known the hand and the search did not find it (`search`); if the
wrong pose scores better than both, the objective itself prefers it (`objective`): more
hypotheses cannot help, a better energy or segmentation must; scores within `TIE` of each
other are a `tie` (the frame alone hardly tells the two apart: an ambiguity of the data).
With `own_shape`, both trackers are given the hand's own proportions first (size, palm length
and width, digit lengths fitted to the true keypoints, `other_world.shape_floor`): a failure
that goes from `objective` to `search` then is the built-in hand's shape, not the scene.
Errors in mm, scores as `pose_score` gives them (1/m).
"""
from __future__ import annotations

import numpy as np

from ..model.hand_model import HandModel
from ..track.tracker import Tracker, TrackerSettings
from .other_world import shape_floor

WRONG_MM = 20.0        # a first frame whose mean keypoint error is above this is wrong
TIE = 0.1              # scores within this share of each other: a tie (the frame hardly tells)
VERDICTS = ("right", "search", "objective", "tie")


def first_frame(depth: np.ndarray, intrinsics, model: HandModel, keypoints: np.ndarray,
                settings: TrackerSettings | None = None, own_shape: bool = False,
                wrong_mm: float = WRONG_MM) -> dict:
    """Attribution of the first frame `depth (H,W)` m of a take whose true keypoints are
    `keypoints (21,3)` m (camera space): {pose: (error mm, score, FitReport or None)} for
    'searched', 'true' and 'true_solved', and 'verdict': 'right' (searched error under
    `wrong_mm`), 'search', 'objective' or 'tie' (module docstring)."""
    shape = shape_floor(model, keypoints) if own_shape else None

    def tracker() -> Tracker:
        t = Tracker(model, intrinsics, settings)
        if shape is not None:
            t.use_hand(shape["scale"], shape["shape"], shape["digit_scale"])
        return t

    def row(t: Tracker, p: np.ndarray) -> tuple:
        if not np.any(p):           # (a frame with no hand found carries the zero pose)
            return np.nan, np.inf, None
        error = float(np.linalg.norm(t.keypoints(p) - keypoints, axis=-1).mean() * 1000)
        score, fit = t.pose_score(work, p)
        return error, score, fit

    # the frame as both trackers see it: a fresh tracker's first plane draw is theirs
    work = Tracker(model, intrinsics, settings).working_depth(depth)
    searcher = tracker()
    found = searcher.track(depth)
    out = {"searched": row(searcher, found.params)}
    given = tracker()
    start = given.start(init_keypoints=keypoints, scale=given.scale if shape is not None else None)
    out["true"] = row(given, start)
    out["true_solved"] = row(given, given.track(depth).params)
    out["verdict"] = verdict(out["searched"], out["true"], out["true_solved"], wrong_mm)
    return out


def verdict(searched: tuple, true: tuple, true_solved: tuple, wrong_mm: float = WRONG_MM) -> str:
    """One of VERDICTS from the three poses' (error mm, score, ...)."""
    error, score = searched[:2]
    if error < wrong_mm:
        return "right"
    # (the solved pose counts while it is still the true one: from a start off the hand the
    # solve can go where the searched pose is)
    truth = min([true[1]] + [true_solved[1]] * (true_solved[0] < wrong_mm))
    return "search" if truth < (1 - TIE) * score else "objective" if truth > (1 + TIE) * score else "tie"
