"""Shape calibration: palm length, palm width and thickness (model/shape.py) refined with
the pose on one tracked frame, as `calibration.refine_digits` refines the digit lengths.

One factor at a time, a 1-D profile: the hand with the factor at each point of a grid
around its current value, the pose fitted anew on each (`fit_size`, the size held), and
the factor moved to the vertex of the parabola through the best grid point's `size_cost`
and its neighbours'; a coarse sweep over all three, then a fine one. Gauss-Newton on the
pose and the factors together was tried first: at the true pose of a noise-free frame of
the built-in hand it made the hand 9 % thinner and its palm 5 % shorter (the model-to-data
term alone pulls skin off the silhouette's edge); `size_cost`, both ways and to the
tangent plane, was built for the size's same bias.
"""
from __future__ import annotations

import numpy as np

from ..model import dofs, kinematics
from ..model.hand_model import HandModel, palm_normal
from ..model.shape import NAMES, Shape
from .calibration import _parabola_minimum, fit_size, size_cost
from .objective import DepthProblem
from .sampling import SurfacePool

SHAPE_LIMITS = (0.75, 1.25)     # each factor relative to the model's proportions
COARSE = (-0.1, -0.05, 0.0, 0.05, 0.1)   # the sweeps' grids, relative to the current factor
FINE = (-0.025, 0.0, 0.025)


def shape_profile(problem: DepthProblem, p: np.ndarray, shape: Shape, k: int, digit_scale: dict,
                  base: HandModel, base_pool: SurfacePool, grid=FINE, iterations: int = 3):
    """(shape, params): factor `k` (NAMES order) moved to the best of factor · (1 + grid),
    each with the pose fitted anew on that hand, by the parabola through the best one's
    `size_cost` and its neighbours'. The problem's model and pool are put back."""
    saved = problem.model, problem.pool
    f = shape.as_array()
    values = np.clip(f[k] * (1.0 + np.asarray(grid)), *SHAPE_LIMITS)
    fits, cost = [], []
    for g in values:
        trial = Shape.from_array(np.where(np.arange(len(NAMES)) == k, g, f))
        problem.model = base.scaled(1.0, digit_scale, trial)
        problem.pool = base_pool.stretched(base, digit_scale, trial)
        q = fit_size(problem, p, problem.scale, iterations, fit_scale=False)[1]
        fits.append(q)
        cost.append(size_cost(problem, q, problem.scale))
    problem.model, problem.pool = saved
    cost = np.array(cost)
    f[k] = _parabola_minimum(values, cost) if len(np.unique(values)) == len(values) else values[np.argmin(cost)]
    return Shape.from_array(f), fits[int(np.argmin(cost))]


def refine_shape(problem: DepthProblem, p: np.ndarray, shape: Shape, digit_scale: dict, base: HandModel,
                 base_pool: SurfacePool, factors=range(len(NAMES))):
    """(shape, params): the `factors` (indices into NAMES) refined from `shape` with the pose
    at p, a coarse sweep (COARSE) then a fine one (FINE), the digit lengths held at
    `digit_scale`; `problem`'s model, pool and scale are left as they were."""
    q = np.array(p, float)
    for grid in (COARSE, FINE):
        for k in factors:
            shape, q = shape_profile(problem, q, shape, k, digit_scale, base, base_pool, grid)
    return shape, q


def palm_facing(model: HandModel, p: np.ndarray) -> float:
    """|cos| of the angle between the palm's normal and the camera's axis at params p (26,):
    1 with the palm (or its back) square to the camera, 0 edge-on."""
    rot = kinematics.palm_rotation(p[dofs.ROTATION]) @ model.canonical
    return float(abs((rot @ palm_normal(model.keypoint_rest, model.side))[2]))
