"""A deterministic finish for a tracking solve: Levenberg-Marquardt steps on the frame's
objective over one fixed point set.

SMD on 45 points drawn anew every iteration (§3.4) ends in the noise of its own sampling:
the solved poses explained the frame clearly worse than the true ones. A step over every
visible model point (evenly thinned to `points`) and `pairs` hand pixels, fixed for the
finish, takes the pose the rest of the way: no sampling noise, and the 26x26 Gauss-Newton
system the SMD iterations only approximate solved outright. It is the same objective: the
priors, the crossing and collision terms keep their weights, because the data points
together weigh as much as one iteration's sample set (`DepthProblem.gauss_newton_system`).

The thumb is left as SMD solved it. Seen from the back it is mostly hidden, its
deterministic data term then small against the other digits' (SMD's sampler gives it its
own quota of points whatever its share), and finished along with the rest it curled into
the palm's shadow and stayed there (docs/tuning.md).
"""
from __future__ import annotations

import numpy as np

from ..model import dofs
from .calibration import dense_visibility
from .objective import DepthProblem

POINTS = 150        # visible model points at most (every k-th)
PAIRS = 100         # hand pixels paired with the model (the solve's own 20 over-fit)
DAMPING = 1e-2      # Levenberg-Marquardt: times the diagonal; ×10 after a step that does not pay
_FINISHED = ~np.isin(np.arange(dofs.N_PARAMS), dofs.digit_params("thumb"))   # (26,) bool


def polish(problem: DepthProblem, p: np.ndarray, steps: int, points: int = POINTS,
           pairs: int = PAIRS) -> np.ndarray:
    """params (26,) after up to `steps` Levenberg-Marquardt steps from p on `problem`'s
    objective, the thumb's parameters (and any the problem freezes) held (a step that does
    not lower the objective is not taken). Leaves the problem's visibility, data pairs and
    collision model made at p."""
    if steps <= 0:
        return p
    visible = dense_visibility(problem, p, pairs=pairs, ahead=True)     # (its rows: the first system's)
    idx = np.flatnonzero(visible)
    idx = idx[::max(1, -(-len(idx) // points))]
    if len(idx) == 0:
        return p
    # the data terms weigh as much as one SMD iteration's: its sample set and data pairs
    point_weight = problem.sampler.n_points / len(idx)
    pair_weight = problem.data_points / max(len(problem.corr_idx), 1)
    given = problem.active
    problem.active = _FINISHED if given is None else (given & _FINISHED)
    held = np.diag((~problem.active).astype(float))     # identity rows: held parameters stay
    x = np.array(p, float)
    value, g, h = problem.gauss_newton_system(x, idx, point_weight, pair_weight)
    damping = DAMPING
    for step in range(steps):
        a = h + damping * np.diag(np.diag(h) + 1e-12) + held
        y = dofs.constrain(x + np.linalg.solve(a, -g))
        last = step == steps - 1
        value_y, g_y, h_y = problem.gauss_newton_system(y, idx, point_weight, pair_weight,
                                                        with_matrix=not last)
        if value_y < value:
            x, value, g, h = y, value_y, g_y, h_y
            damping = max(damping / 3.0, 1e-4)
        else:
            damping *= 10.0
    problem.active = given
    return x
