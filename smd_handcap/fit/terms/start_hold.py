"""A start frame's joints held near the keypoints the user gave for it (`Tracker.start(
init_keypoints=...)`, track/start.py): a joint j farther than `slack` from its given place
k*_j costs ½ w e_j², e_j = |k_j(p) − k*_j| − slack (0 within the slack). Within the slack
the depth refines a rough start; beyond it the solve no longer carries a joint away where
the depth alone prefers another pose (a finger curled out of sight, a palm slid along the
arm). `w` weighs a joint as the data term weighs a point (m²). H is Gauss-Newton's: the
e_j's gradients' outer products."""
from __future__ import annotations

import numpy as np

from ...model import kinematics
from .base import Term


class StartHoldTerm(Term):
    """`weight` (per joint, the data term's unit), `slack` m; `keypoints` (21,3) m camera
    space, for `model` resized by the problem's scale about the wrist (read at each pass)."""

    name = "start_hold"

    def __init__(self, weight: float, slack: float, model, keypoints: np.ndarray):
        self.w, self.slack, self.model = weight, slack, model
        self.keypoints = np.asarray(keypoints, float)
        self.scale = 1.0

    @property
    def on(self) -> bool:
        return self.w > 0

    def update(self, problem, p, visible, skinning, rows) -> None:
        self.scale = problem.scale

    def _excess(self, p):
        """(e (21,) m beyond the slack, de/dp (26,21)) at p."""
        kp, jac = kinematics.keypoints_with_jacobian(self.model, p)               # (21,3), (21,3,26)
        t = p[:3]
        r = t + self.scale * (kp - t) - self.keypoints                             # (21,3)
        jac[..., 3:] *= self.scale               # (offsets from the wrist scale, its translation not)
        d = np.linalg.norm(r, axis=1)
        unit = r / np.maximum(d, 1e-12)[:, None]
        return np.maximum(d - self.slack, 0.0), np.einsum("jik,ji->kj", jac, unit)

    def add_to(self, p, v, g, hv) -> float:
        e, de = self._excess(p)
        g += self.w * (de @ e)
        if hv is not None:
            held = de[:, e > 0]
            hv += self.w * (held @ (held.T @ v))
        return 0.5 * self.w * float(e @ e)

    def system(self, p, with_matrix=True):
        e, de = self._excess(p)
        held = de[:, e > 0]
        return 0.5 * self.w * float(e @ e), self.w * (de @ e), self.w * (held @ held.T) if with_matrix else None

    def values(self, P):
        P = np.atleast_2d(P)
        t = P[:, None, :3]
        k = t + self.scale * (kinematics.keypoints(self.model, P) - t)           # (M,21,3)
        e = np.maximum(np.linalg.norm(k - self.keypoints, axis=-1) - self.slack, 0.0)
        return 0.5 * self.w * np.sum(e * e, -1)
