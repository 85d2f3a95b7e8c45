"""The objective interface the optimisers work against, and a least-squares adapter.

Shapes: n = number of parameters, m = number of residuals, M = batch size.
"""
from __future__ import annotations

from typing import Callable, Optional, Protocol, Tuple, runtime_checkable

import numpy as np


@runtime_checkable
class Problem(Protocol):
    """What every optimiser in `solver` needs from an objective E(p)."""

    n_params: int

    def evaluate(self, p: np.ndarray, v: np.ndarray | None = None
                 ) -> tuple[float, np.ndarray, np.ndarray | None]:
        """E(p), gradient g (n,), and if v is given the Gauss-Newton product J^T H_E J v (n,)
        — all from ONE Jacobian at p (eq. 9, eq. 17)."""
        ...

    def values(self, P: np.ndarray) -> np.ndarray:
        """E for a batch of parameter vectors P (M,n) -> (M,), on the current sample set
        (for Powell/APF)."""
        ...

    def constrain(self, p: np.ndarray) -> np.ndarray:
        """Map into the feasible region (eq. 20)."""
        ...

    def resample(self, iteration: int, p: np.ndarray | None = None) -> None:
        """Called by stochastic optimisers at the start of every iteration (new random sample
        set; the problem itself decides e.g. to refresh visibility every 5 iterations), `p`
        the iterate about to be evaluated if the optimiser has one (after a step taken back
        it is not the last point evaluated). Deterministic problems do nothing."""
        ...


class LeastSquaresProblem:
    """E(p) = ½ |r(p)|² from a residual r(p) (m,) and its Jacobian J(p) (m, n).

    g = J^T r, and the Gauss-Newton product is J^T (J v) (H_E = identity for ½|r|²), so a
    dense Hessian is never formed. `lower`/`upper` (scalars or (n,), ±inf allowed) define the
    box that `constrain` clips to. `residual_batch(P (M,n)) -> (M, m)` makes `values`
    vectorised; without it `values` loops over the rows of P. `on_resample(iteration)` is
    called by `resample` (used by tests to build stochastic variants).

    Counters `n_evaluate` / `n_values` (rows) are kept for tests and benchmarks.
    """

    def __init__(self, residual: Callable[[np.ndarray], np.ndarray],
                 jacobian: Callable[[np.ndarray], np.ndarray], n_params: int,
                 lower=None, upper=None,
                 residual_batch: Optional[Callable[[np.ndarray], np.ndarray]] = None,
                 on_resample: Optional[Callable[[int], None]] = None):
        self.residual = residual
        self.jacobian = jacobian
        self.n_params = int(n_params)
        n = self.n_params
        self.lower = np.broadcast_to(np.asarray(-np.inf if lower is None else lower, float), (n,)).copy()
        self.upper = np.broadcast_to(np.asarray(np.inf if upper is None else upper, float), (n,)).copy()
        if np.any(self.lower > self.upper):
            raise ValueError("lower > upper")
        self.residual_batch = residual_batch
        self.on_resample = on_resample
        self.n_evaluate = 0
        self.n_values = 0

    def evaluate(self, p: np.ndarray, v: np.ndarray | None = None
                 ) -> Tuple[float, np.ndarray, np.ndarray | None]:
        p = np.asarray(p, dtype=float)
        self.n_evaluate += 1
        r = np.asarray(self.residual(p), dtype=float).ravel()
        J = np.asarray(self.jacobian(p), dtype=float).reshape(r.size, self.n_params)
        E = 0.5 * float(r @ r)
        g = J.T @ r
        Hv = None if v is None else J.T @ (J @ np.asarray(v, dtype=float))
        return E, g, Hv

    def values(self, P: np.ndarray) -> np.ndarray:
        P = np.atleast_2d(np.asarray(P, dtype=float))
        self.n_values += P.shape[0]
        if self.residual_batch is not None:
            R = np.asarray(self.residual_batch(P), dtype=float).reshape(P.shape[0], -1)
            return 0.5 * np.einsum("ij,ij->i", R, R)
        out = np.empty(P.shape[0])
        for k, p in enumerate(P):
            r = np.asarray(self.residual(p), dtype=float).ravel()
            out[k] = 0.5 * float(r @ r)
        return out

    def constrain(self, p: np.ndarray) -> np.ndarray:
        # np.clip broadcasts over a batch (M, n) as well as a single (n,) vector.
        return np.clip(np.asarray(p, dtype=float), self.lower, self.upper)

    def resample(self, iteration: int, p: np.ndarray | None = None) -> None:
        if self.on_resample is not None:
            self.on_resample(iteration)

    @property
    def bounds(self) -> Tuple[np.ndarray, np.ndarray]:
        """(lower (n,), upper (n,)); read by Powell to pass finite bounds to SciPy."""
        return self.lower, self.upper
