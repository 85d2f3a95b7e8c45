"""A one-sided cost on adjacent long fingers abducted past each other, which a real hand
cannot do: ½ w Σ max(0, abd_f − abd_next − CROSSING_SLACK)²."""
from __future__ import annotations

import numpy as np

from ...model import dofs
from .base import Term

CROSSING_SLACK = np.deg2rad(3.0)      # rad: fingers may overlap this much before it costs


def _rows() -> np.ndarray:
    """(3,26) rows abd_f − abd_next for adjacent long fingers (index->middle, ...): > 0 when
    a finger has swung past its neighbour on the little-finger side (abduction > 0 spreads
    towards the little finger)."""
    rows = np.zeros((len(dofs.FINGERS) - 1, dofs.N_PARAMS))
    for i, (f, nxt) in enumerate(zip(dofs.FINGERS, dofs.FINGERS[1:])):
        rows[i, dofs.PARAM_INDEX[f"{f}_mcp_abd"]] = 1.0
        rows[i, dofs.PARAM_INDEX[f"{nxt}_mcp_abd"]] = -1.0
    return rows


ROWS = _rows()
# each row's +1 and −1 columns: the rows as two index lookups (evaluated every iteration)
_LEFT, _RIGHT = np.argmax(ROWS, 1), np.argmin(ROWS, 1)


class CrossingTerm(Term):
    """`weight` m²/rad² (0 = off)."""

    name = "crossing"

    def __init__(self, weight: float):
        self.w = weight

    @property
    def on(self) -> bool:
        return bool(self.w)

    def _excess(self, p: np.ndarray) -> np.ndarray:
        """(3,) rad each pair is abducted past the slack (= ROWS @ p − slack)."""
        return p[_LEFT] - p[_RIGHT] - CROSSING_SLACK

    def add_to(self, p, v, g, hv) -> float:
        d = self._excess(p)
        if not (d > 0).any():
            return 0.0
        d = np.maximum(d, 0.0)
        g += self.w * (d @ ROWS)
        if hv is not None:
            hv += self.w * (((ROWS @ v) * (d > 0)) @ ROWS)
        return 0.5 * self.w * float(d @ d)

    def system(self, p, with_matrix=True):
        d = self._excess(p)
        crossed = d > 0
        d = np.maximum(d, 0.0)
        value = 0.5 * self.w * float(d @ d)
        if not with_matrix or not crossed.any():
            return value, None, None
        c = ROWS[crossed]
        return value, self.w * (d[crossed] @ c), self.w * (c.T @ c)

    def values(self, P):
        d = np.maximum(P[:, _LEFT] - P[:, _RIGHT] - CROSSING_SLACK, 0.0)      # (M,3)
        return 0.5 * self.w * np.sum(d * d, -1)

    def diagonal(self):
        return self.w * np.sum(ROWS ** 2, 0)
