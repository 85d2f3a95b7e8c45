"""Shared test objectives for tests/test_solver_*.py (pure NumPy)."""
from __future__ import annotations

import numpy as np

from solver import LeastSquaresProblem

# Fig. 7: an axis-aligned valley, curvatures c_k spanning three decades.
N_VALLEY = 10
C_VALLEY = np.logspace(-3, 0, N_VALLEY)
# Start where the scaled gradient does not reveal the curvature: g_k = sqrt(c_k), so the
# per-parameter a_0 from the first gradient still leaves GD with a 30:1 conditioning.
X0_VALLEY = 1.0 / np.sqrt(C_VALLEY)


def valley(c=C_VALLEY, lower=None, upper=None) -> LeastSquaresProblem:
    """E = ½ Σ c_k x_k², minimum at 0."""
    sc = np.sqrt(c)
    return LeastSquaresProblem(lambda x: sc * x, lambda x: np.diag(sc), len(c),
                               lower=lower, upper=upper, residual_batch=lambda X: X * sc)


def noisy_valley(seed: int, rows: int = 16, sigma: float = 0.2):
    """Stochastic valley: each coordinate k has `rows` residuals sqrt(c_k/rows)(x_k − t_kj)
    with fixed noisy targets t_kj ~ N(0, sigma). resample() keeps a random half of all
    residuals (weight 2, so E is unbiased): both the curvature and the minimum of the
    sampled objective change every iteration. Returns (problem, x_star = full minimum)."""
    c, n = C_VALLEY, N_VALLEY
    rng = np.random.default_rng(seed)
    T = rng.normal(0.0, sigma, (n, rows))
    mask = np.ones((n, rows))

    def on_resample(_it):
        m = np.zeros(n * rows)
        m[rng.choice(n * rows, n * rows // 2, replace=False)] = 2.0
        mask[:] = m.reshape(n, rows)

    def weights():
        return np.sqrt(c[:, None] / rows * mask)                      # (n, rows)

    def residual(x):
        return (weights() * (x[:, None] - T)).ravel()

    def jacobian(x):
        J = np.zeros((n, rows, n))
        J[np.arange(n), :, np.arange(n)] = weights()
        return J.reshape(n * rows, n)

    def residual_batch(X):
        return (weights()[None] * (X[:, :, None] - T[None])).reshape(len(X), -1)

    P = LeastSquaresProblem(residual, jacobian, n, residual_batch=residual_batch,
                            on_resample=on_resample)
    return P, T.mean(axis=1)


def rosenbrock() -> LeastSquaresProblem:
    """E = ½(100 (y − x²)² + (1 − x)²), minimum (1, 1)."""
    return LeastSquaresProblem(
        lambda p: np.array([10.0 * (p[1] - p[0] ** 2), 1.0 - p[0]]),
        lambda p: np.array([[-20.0 * p[0], 10.0], [-1.0, 0.0]]), 2)


def linear_ls(seed: int = 0, m: int = 12, n: int = 6, lower=None, upper=None):
    """r = A p − b with b = A p*; returns (problem, A, b, p_star)."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(m, n))
    p_star = rng.uniform(-1.0, 1.0, n)
    b = A @ p_star
    P = LeastSquaresProblem(lambda p: A @ p - b, lambda p: A, n, lower=lower, upper=upper,
                            residual_batch=lambda X: X @ A.T - b)
    return P, A, b, p_star


def iterations_to(opt, problem, x0, x_star, acc, max_iter):
    """First iteration index whose p_i is within acc (max-norm) of x_star, else None."""
    hit = [None]

    def cb(i, p, _E):
        if np.max(np.abs(p - x_star)) < acc:
            hit[0] = i
            return True
        return None

    opt.minimize(problem, x0, max_iter=max_iter, callback=cb)
    return hit[0]


class Recording:
    """Wraps a problem and records every evaluate(p, v) call: (p copy, v copy or None)."""

    def __init__(self, inner, hv_factor: float = 1.0):
        self.inner = inner
        self.n_params = inner.n_params
        self.calls = []
        self.hv_factor = hv_factor        # != 1 falsifies H v, to prove it is consumed

    def evaluate(self, p, v=None):
        self.calls.append((np.array(p), None if v is None else np.array(v)))
        E, g, Hv = self.inner.evaluate(p, v)
        return E, g, None if Hv is None else self.hv_factor * Hv

    def values(self, P):
        return self.inner.values(P)

    def constrain(self, p):
        return self.inner.constrain(p)

    def resample(self, iteration, p=None):
        self.inner.resample(iteration, p)
