"""The thumb kept out of the palm and the fingers: ½ w Σ max(0, pen)² over the sphere-capsule
pairs of model/collision.py, linearised at each visibility pass (p moves little in the 5
iterations to the next; a capsule test per iteration cost more than all the priors)."""
from __future__ import annotations

import numpy as np

from ...model import kinematics
from ...model.collision import NEAR, capsules_of
from .base import Term


class CollisionTerm(Term):
    """`weight` on ½ Σ pen² (0 = off); capsules measured on `model`'s mesh."""

    name = "collision"

    def __init__(self, weight: float, model):
        self.w = weight
        self.capsules = capsules_of(model) if weight else None
        self.linear = None              # (p0 (26,), pen0 (k,) m, d pen/dp (26,k)) of the last pass

    @property
    def on(self) -> bool:
        return self.linear is not None

    def update(self, problem, p, visible, skinning, rows) -> None:
        """The thumb's pairs within NEAR of touching, their penetration at p and its gradient
        (the Jacobian only when a pair is near)."""
        if not self.w:
            return
        scale = problem.scale
        caps = self.capsules
        a = kinematics.scaled_skinning(skinning, p[:3], scale)
        pen, t, diff, dist = caps.penetration(a, scale)                  # (S,C) pairs, flattened
        pen, t, diff, dist = pen.ravel(), t.ravel(), diff.reshape(-1, 3), dist.ravel()
        near = np.flatnonzero(pen > -NEAR)
        if len(near) == 0:
            self.linear = None
            return
        if rows is None:
            rows = kinematics.jacobian_rows(problem.model, p)
        k = len(near)
        _, jac = kinematics.apply_rows(rows, caps.packed_pairs(near, t[near]))
        if scale != 1.0:
            jac[3:] *= scale
        n = diff[near] / np.maximum(dist[near], 1e-9)[:, None]                # (k,3) capsule -> sphere
        grad = -np.einsum("pik,ki->pk", jac[:, :, :k] - jac[:, :, k:], n)    # d pen / dp (26,k)
        self.linear = (p.copy(), pen[near], grad)

    def _hits(self, p: np.ndarray):
        """(pen (h,) m, d pen/dp (26,h)) of the pairs penetrating at p on the linear model."""
        p0, pen0, grad = self.linear
        pen = pen0 + (p - p0) @ grad
        hit = pen > 0
        return pen[hit], grad[:, hit]

    def add_to(self, p, v, g, hv) -> float:
        pen, grad = self._hits(p)
        if not len(pen):
            return 0.0
        g += self.w * (grad @ pen)
        if hv is not None:
            hv += self.w * (grad @ (v @ grad))
        return 0.5 * self.w * float(pen @ pen)

    def system(self, p, with_matrix=True):
        pen, grad = self._hits(p)
        value = 0.5 * self.w * float(pen @ pen)
        if not with_matrix or not len(pen):
            return value, None, None
        return value, self.w * (grad @ pen), self.w * (grad @ grad.T)

    def values(self, P):
        p0, pen0, grad = self.linear
        pen = np.maximum(pen0 + (P - p0) @ grad, 0.0)                     # (M,k)
        return 0.5 * self.w * np.sum(pen * pen, -1)
