"""Result record and the shared convergence rule of every optimiser in `solver`."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Result:
    """Outcome of one `minimize` call.

    p:         (n,) final parameters, already mapped through `problem.constrain`.
    value:     E at `p` (on the sample set current at the end of the run). An optimiser may
               hand over a zero-argument function instead of the number: it is called on
               first read (SMD: the inner loop never needs E at its last p, a tracker
               rarely does, and it costs one more evaluation).
    n_iter:    iterations done (SMD/GD/BFGS/Powell iterations, APF layers).
    n_evals:   objective evaluations; one `evaluate` or one row of `values` counts as one
               (a deferred value is not counted).
    converged: True if the tolerance rule (see `StepMonitor`) fired, False if the run ended
               on `max_iter`, on the callback or on a numerical failure.
    history:   E per iteration, as already computed by the optimiser (no extra evaluations).
    message:   short human-readable reason for stopping.
    """
    p: np.ndarray
    value: float
    n_iter: int
    n_evals: int
    converged: bool
    history: list = field(default_factory=list)
    message: str = ""

    def __getattribute__(self, name):
        v = object.__getattribute__(self, name)
        if name == "value" and callable(v):
            v = float(v())
            object.__setattr__(self, "value", v)
        return v


class StepMonitor:
    """Robust step-size convergence rule shared by the optimisers.

    A run has converged when the scaled step max_k |p_{i+1,k} - p_{i,k}| / param_scale_k stays
    below `tol` for `patience` consecutive iterations. A single small step is not enough: with
    a stochastic objective (a fresh random sample set every iteration) one step can be tiny by
    chance, or because SMD just halved its step sizes after an overshoot, while the next step
    is large again. tol <= 0 disables the rule (run to max_iter).
    """

    def __init__(self, tol: float, scale: np.ndarray, patience: int = 3):
        self.tol = float(tol)
        self.scale = np.asarray(scale, dtype=float)
        self.patience = max(1, int(patience))
        self.count = 0

    def update(self, p_old: np.ndarray, p_new: np.ndarray) -> bool:
        """Record one step (both (n,)); return True once the rule has fired."""
        if self.tol <= 0.0:
            return False
        step = float(np.max(np.abs(p_new - p_old) / self.scale)) if p_new.size else 0.0
        self.count = self.count + 1 if step < self.tol else 0
        return self.count >= self.patience


def as_scale(param_scale, n: int) -> np.ndarray:
    """param_scale (None, scalar or (n,)) -> strictly positive (n,) float array."""
    if param_scale is None:
        return np.ones(n)
    s = np.broadcast_to(np.asarray(param_scale, dtype=float), (n,)).copy()
    if np.any(~np.isfinite(s)) or np.any(s <= 0):
        raise ValueError("param_scale must be finite and > 0")
    return s
