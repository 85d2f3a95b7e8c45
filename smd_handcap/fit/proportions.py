"""A hand's proportions from its 21 keypoints: the model's size, palm length and width
(model/shape.py) and five digit lengths that put its joints where the keypoints are.

Depth shows a hand's outline and surface, which a wrong size and a wrong palm explain
almost as well as the right ones (docs/tuning.md: the size voted 0.83-1.00 for a hand of
1.08 with a narrow palm); keypoints show the joints themselves. A start pose given as
keypoints (`Tracker.start`) therefore gives the proportions too; the evaluation's shape
floor (`eval/other_world.py`) is this fit to a hand's true joints.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..model import dofs, kinematics
from ..model.hand_model import HandModel
from ..model.shape import Shape
from .calibration import DIGIT_LIMITS, SCALE_LIMITS
from .shape import SHAPE_LIMITS

JOINTS_MM = 4.5     # mm: keypoints fitted this well (mean) are a hand's joints, whose proportions
                    #   hold (other rigs' joints: 0.4-3.8 mm, their keypoint definitions; clicked by
                    #   eye on the real takes, each joint +-5 px: 5.5-5.7 mm)


def fit_proportions(model: HandModel, keypoints: np.ndarray, start_scale: float = 1.0,
                    max_evaluations: int = 60) -> dict:
    """Size, palm length and width and the five digit lengths, within the tracker's
    calibration limits, fitted with the pose to `keypoints (21,3)` m (least squares on the
    keypoints, the pose refitted at every trial; thickness moves no keypoint), from
    `start_scale` and the model's proportions. Returns scale, palm_length, palm_width (and
    shape: the two as a `Shape`, thickness 1), digit_scale {digit: factor}, and the fit's
    mean_mm, max_mm and worst_keypoint."""
    from scipy.optimize import least_squares
    # keypoints need no skin: a one-vertex copy keeps every trial's reshaping cheap
    light = replace(model, vertices=model.vertices[:1], triangles=model.triangles[:0],
                    skin_bones=model.skin_bones[:1], skin_weights=model.skin_weights[:1])

    def hand(x):
        return light.scaled(float(x[0]), dict(zip(dofs.DIGITS, map(float, x[3:]))), Shape(x[1], x[2], 1.0))

    def error(x):
        m = hand(x)
        return (kinematics.keypoints(m, kinematics.fit_to_keypoints(m, keypoints)) - keypoints).ravel()

    lo = [SCALE_LIMITS[0], SHAPE_LIMITS[0], SHAPE_LIMITS[0]] + [DIGIT_LIMITS[0]] * 5
    hi = [SCALE_LIMITS[1], SHAPE_LIMITS[1], SHAPE_LIMITS[1]] + [DIGIT_LIMITS[1]] * 5
    x0 = np.clip([start_scale] + [1.0] * 7, lo, hi)
    x = least_squares(error, x0, bounds=(lo, hi), diff_step=1e-3, max_nfev=max_evaluations).x
    err = np.linalg.norm(error(x).reshape(21, 3), axis=1) * 1000
    return {"scale": float(x[0]), "palm_length": float(x[1]), "palm_width": float(x[2]),
            "shape": Shape(float(x[1]), float(x[2]), 1.0),
            "digit_scale": dict(zip(dofs.DIGITS, map(float, x[3:]))), "mean_mm": float(err.mean()),
            "max_mm": float(err.max()), "worst_keypoint": dofs.KEYPOINT_NAMES[int(err.argmax())]}
