"""The interface of an energy term: a cost on the 26 pose parameters beside the data term.

A term may depend on the posed hand (what is visible, which capsules nearly touch): it is
then refreshed at each visibility pass (`update`) and is a function of the parameters alone
until the next. The problem sums, over the terms that are `on`:
- `add_to(p, v, g, hv)`: an SMD iteration's value, gradient and Gauss-Newton product H v;
- `system(p, with_matrix)`: value, gradient and Gauss-Newton block H (polish.py's steps);
- `values(P)`: the value at many poses (the baselines' line searches and particles);
- `diagonal()`: diag H, for the first step sizes.
All in m² (the data term's unit) and rad / m of the parameters.
"""
from __future__ import annotations

import numpy as np


class Term:
    """Base class: a term that is off and costs nothing."""

    name = "term"

    @property
    def on(self) -> bool:
        """The term contributes now (weights set, and whatever its last update found)."""
        return False

    def update(self, problem, p: np.ndarray, visible: np.ndarray, skinning: np.ndarray,
               rows: np.ndarray | None) -> None:
        """At a visibility pass of `problem` at pose p (26,): `visible` (P,) bool pool points
        in sight, `skinning` (B,3,4) at p, p's `jacobian_rows` if already made (else None)."""

    def add_to(self, p: np.ndarray, v: np.ndarray | None, g: np.ndarray, hv: np.ndarray | None) -> float:
        """E at p; adds ∇E to g (26,) and, with v (26,), H v to hv (26,), in place."""
        return 0.0

    def system(self, p: np.ndarray, with_matrix: bool = True):
        """(E, ∇E (26,) or None, H (26,26) or None) at p; None where it adds nothing."""
        return 0.0, None, None

    def values(self, P: np.ndarray) -> np.ndarray:
        """E at each pose of P (M,26): (M,)."""
        return np.zeros(len(P))

    def diagonal(self) -> np.ndarray | None:
        """diag H (26,), or None where it adds nothing."""
        return None
