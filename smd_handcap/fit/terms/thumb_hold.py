"""A thumb out of sight is held at the pose it was last seen in: while a visibility pass
finds less than THUMB_HOLD_SEEN of its points in sight, ½ w Σ (θ − θ_seen)² over its 4
parameters. Hidden behind the back of a hand nothing else holds it: the data cannot, the
synergy lets MCP and IP curl together, and the collision cost only keeps it out of the palm."""
from __future__ import annotations

import numpy as np

from ...model import dofs
from .base import Term

THUMB_HOLD_SEEN = 0.2     # the thumb is out of sight below this share of its points visible
                          #   (a straight thumb seen from the back of the hand: ~0.27)
_THUMB = dofs.digit_params("thumb")


class ThumbHoldTerm(Term):
    """`weight` m²/rad² per thumb parameter (0 = off); `pose` (26,): where the tracker last
    saw the thumb (None: nothing to hold)."""

    name = "thumb_hold"

    def __init__(self, weight: float, pose: np.ndarray | None = None):
        self.w, self.pose = weight, pose
        self.weights = np.zeros(dofs.N_PARAMS)              # (26,) this pass's weights
        self._on = False

    @property
    def on(self) -> bool:
        return self._on

    def update(self, problem, p, visible, skinning, rows) -> None:
        if self.pose is not None:
            self.weights[_THUMB] = self.w if problem.thumb_seen < THUMB_HOLD_SEEN else 0.0
        # (read at every evaluation: kept, not recomputed)
        self._on = self.pose is not None and bool(self.weights.any())

    def _cost(self, p: np.ndarray):
        """(E, ∇E (26,)) at p."""
        d = p - self.pose
        g = self.weights * d
        return 0.5 * float(g @ d), g

    def add_to(self, p, v, g, hv) -> float:
        value, grad = self._cost(p)
        g += grad
        if hv is not None:
            hv += self.weights * v
        return value

    def system(self, p, with_matrix=True):
        value, grad = self._cost(p)
        return value, grad, np.diag(self.weights)

    def values(self, P):
        d = P - self.pose
        return 0.5 * np.sum(self.weights * d * d, -1)

    def diagonal(self):
        return self.weights
