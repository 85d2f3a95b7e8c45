"""The hand's own habits as a quadratic prior ½ pᵀ Q p, Q = Rᵀ diag(w) R over rows R:
a long finger's MCP and PIP flexion pulled towards the mean of its neighbours' (`prior`;
the long fingers move together), and each digit's distal joint following its proximal one
(`synergy`: PIP ~ PIP_PER_MCP · MCP, thumb IP ~ THUMB_IP_PER_MCP · MCP). A digit the
visibility pass finds hidden gets `hidden_gain` times the weight, so an occluded finger
follows its neighbours instead of staying where it was lost."""
from __future__ import annotations

import numpy as np

from ...model import dofs
from .base import Term

PIP_PER_MCP = 1.2       # a curling finger's PIP leads its MCP (power grasps: MCP ~60°, PIP ~80°)
THUMB_IP_PER_MCP = 1.5  # a closing thumb's IP leads its MCP (ranges ~80° and ~50°)
HIDDEN_SEEN = 0.15      # a digit is hidden below this share of its pool points visible


def _neighbour_rows() -> np.ndarray:
    """(8,26) rows r = θ_f − mean(θ_neighbours) for the MCP and PIP flexion of each long
    finger (neighbours in the hand: index-middle, middle-(index, ring), ...)."""
    fingers = dofs.FINGERS
    rows = []
    for i, f in enumerate(fingers):
        nb = [fingers[j] for j in (i - 1, i + 1) if 0 <= j < len(fingers)]
        for joint in ("mcp_flex", "pip_flex"):
            row = np.zeros(dofs.N_PARAMS)
            row[dofs.PARAM_INDEX[f"{f}_{joint}"]] = 1.0
            for n in nb:
                row[dofs.PARAM_INDEX[f"{n}_{joint}"]] -= 1.0 / len(nb)
            rows.append(row)
    return np.array(rows)


def _synergy_rows() -> np.ndarray:
    """(5,26) rows r = θ_distal − k θ_proximal per digit (thumb IP − THUMB_IP_PER_MCP · MCP,
    then PIP − PIP_PER_MCP · MCP of each long finger): the two flex together in grasps, and
    without this a digit seen end-on trades one joint for the other (a thumb with MCP 0°,
    IP 90°)."""
    rows = np.zeros((len(dofs.DIGITS), dofs.N_PARAMS))
    for i, d in enumerate(dofs.DIGITS):
        rows[i, dofs.distal_flex(d)] = 1.0
        rows[i, dofs.PARAM_INDEX[f"{d}_mcp_flex"]] = -(THUMB_IP_PER_MCP if d == "thumb" else PIP_PER_MCP)
    return rows


ROWS = np.concatenate([_neighbour_rows(), _synergy_rows()])      # (13,26)


class PriorTerm(Term):
    """`prior`, `synergy` m²/rad²: the weights of the neighbour and synergy rows."""

    name = "prior"

    def __init__(self, prior: float, synergy: float, hidden_gain: float):
        self.prior, self.synergy, self.hidden_gain = prior, synergy, hidden_gain
        self._on = bool(prior or synergy)
        self._set_weight(self._row_weights(np.zeros(len(dofs.DIGITS), bool)))

    @property
    def on(self) -> bool:
        return self._on

    def _row_weights(self, hidden: np.ndarray) -> np.ndarray:
        """(13,) row weights for the digits `hidden (5,)` bool (dofs.DIGITS order)."""
        gain = np.where(hidden, self.hidden_gain, 1.0)
        return np.concatenate([self.prior * np.repeat(gain[1:], 2), self.synergy * gain])

    def _set_weight(self, weight: np.ndarray) -> None:
        self.weight = weight
        self.q = ROWS.T @ (weight[:, None] * ROWS)                            # (26,26)

    def update(self, problem, p, visible, skinning, rows) -> None:
        if self._on:
            seen = problem.pool.digit_share @ visible                  # (5,) share of each digit seen
            self._set_weight(self._row_weights(seen < HIDDEN_SEEN))

    def add_to(self, p, v, g, hv) -> float:
        qp = self.q @ p
        g += qp
        if hv is not None:
            hv += self.q @ v
        return 0.5 * float(qp @ p)

    def system(self, p, with_matrix=True):
        qp = self.q @ p
        return 0.5 * float(qp @ p), qp, self.q

    def values(self, P):
        rp = P @ ROWS.T                                                   # (M,13)
        return 0.5 * np.sum(self.weight * rp * rp, -1)

    def diagonal(self):
        return np.sum(self.weight[:, None] * ROWS ** 2, 0)
