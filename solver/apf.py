"""Annealed particle filter (Deutscher, Blake & Reid 2000), used as a global-search baseline.

Per layer m = 0 .. layers-1 (coarse to fine):
  1. problem.resample(m); E = problem.values(P)            P (N, n) particles, one batch call
  2. w ∝ exp(−β_m (E − min E)), β_m found by bisection so the survival rate
     α_m = 1 / (N Σ w²) (normalised w; = effective sample size / N) equals `alpha`
  3. last layer: estimate = Σ w P (weighted mean), stop
  4. systematic resampling of P by w, Gaussian diffusion, then P = constrain(P).
Diffusion (`diffusion=`): 'covariance' (default; Deutscher & Reid 2005) draws from
alpha × the weighted particle covariance (+ a floor of min_spread·param_scale), so the cloud
adapts to correlated and ill-conditioned directions; 'schedule' (Deutscher 2000) uses an
isotropic std spread · shrink^(m+1) · param_scale, shrink defaulting to sqrt(alpha)
(covariance schedule P_m ∝ α_M···α_m P_0). 'covariance' measured better than 'schedule'
on the 6-D test problem (docs/tuning.md). The first layer always uses `spread` around p0.
Everything is vectorised over particles; there is no per-particle Python loop.
"""
from __future__ import annotations

import numpy as np

from .result import Result, as_scale


def survival_rate(e: np.ndarray, beta: float) -> float:
    """α(β) = 1 / (N Σ ŵ²) for ŵ ∝ exp(−β e); e (N,) >= 0 with min 0."""
    w = np.exp(-beta * e)
    w /= w.sum()
    return 1.0 / (e.size * float(w @ w))


def choose_beta(e: np.ndarray, alpha: float, iters: int = 60) -> float:
    """β >= 0 with survival_rate(e, β) ≈ alpha (bisection in log β; α(β) is decreasing)."""
    spread = float(np.std(e))
    if not np.isfinite(spread) or spread <= 0:
        return 0.0                       # all particles equally good: keep them all
    lo, hi = np.log(1e-6 / spread), np.log(1e6 / spread)
    if survival_rate(e, np.exp(hi)) > alpha:
        return float(np.exp(hi))
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if survival_rate(e, np.exp(mid)) > alpha:
            lo = mid
        else:
            hi = mid
    return float(np.exp(0.5 * (lo + hi)))


def _constrain_batch(problem, P: np.ndarray) -> np.ndarray:
    """problem.constrain on (N, n); falls back to rows if constrain only takes (n,)."""
    try:
        out = np.asarray(problem.constrain(P), dtype=float)
        if out.shape == P.shape:
            return out
    except Exception:
        pass
    return np.stack([np.asarray(problem.constrain(p), dtype=float) for p in P])


class APF:
    """Annealed particle filter.

    settings: particles N (300), layers (12; paper §5.2), alpha (target survival rate 0.5),
    spread (initial diffusion std, in units of param_scale), shrink (per-layer std factor,
    default sqrt(alpha)), param_scale, keep_particles (reuse the last call's particle set,
    shifted to the new p0, instead of a fresh cloud), rng (numpy Generator) or seed,
    diffusion ('covariance' | 'schedule', see module docstring), min_spread (covariance
    floor, units of param_scale). `problem.constrain` should accept (N, n); a constrain that
    only takes (n,) is applied row by row as a fallback.
    `minimize(max_iter=...)` runs min(layers, max_iter) layers. n_evals counts particle
    evaluations (N per layer) + 1 for the final value. history: lowest particle E per layer.
    Convergence (tol > 0): the weighted particle std, max over parameters in units of
    param_scale, falls below tol; the run then stops at that layer.
    """

    def __init__(self, particles: int = 300, layers: int = 12, alpha: float = 0.5,
                 spread: float = 5.0, shrink: float | None = None, param_scale=None,
                 keep_particles: bool = False, rng: np.random.Generator | None = None,
                 seed: int | None = None, diffusion: str = "covariance",
                 min_spread: float = 1e-3):
        if diffusion not in ("covariance", "schedule"):
            raise ValueError("diffusion must be 'covariance' or 'schedule'")
        self.diffusion = diffusion
        self.min_spread = float(min_spread)
        if not (0.0 < alpha < 1.0):
            raise ValueError("alpha must be in (0, 1)")
        self.particles, self.layers, self.alpha = int(particles), int(layers), float(alpha)
        self.spread = float(spread)
        self.shrink = float(np.sqrt(alpha) if shrink is None else shrink)
        self.param_scale = param_scale
        self.keep_particles = keep_particles
        self.rng = rng if rng is not None else np.random.default_rng(seed)
        self.reset()

    def reset(self) -> None:
        """Forget the stored particle set."""
        self.P = None
        self.estimate = None

    def _initial(self, problem, p0: np.ndarray, s: np.ndarray) -> np.ndarray:
        N, n = self.particles, p0.size
        if self.keep_particles and self.P is not None and self.P.shape == (N, n):
            base = self.P + (p0 - self.estimate)
        else:
            base = np.broadcast_to(p0, (N, n))
        P = base + self.rng.standard_normal((N, n)) * (self.spread * s)
        P[0] = p0                 # the start point itself is always a hypothesis
        return _constrain_batch(problem, P)

    def _systematic(self, w: np.ndarray) -> np.ndarray:
        """Low-variance resampling: N indices drawn with probabilities w (N,)."""
        N = w.size
        u = (self.rng.random() + np.arange(N)) / N
        idx = np.searchsorted(np.cumsum(w), u, side="right")
        return np.minimum(idx, N - 1)

    def minimize(self, problem, p0, *, max_iter: int, tol: float = 0.0, callback=None) -> Result:
        n = problem.n_params
        s = as_scale(self.param_scale, n)
        p0 = np.asarray(problem.constrain(np.asarray(p0, float)), float)
        P = self._initial(problem, p0, s)
        n_layers = max(1, min(self.layers, int(max_iter)))
        history, n_evals, converged, message = [], 0, False, "all layers done"
        est = p0
        for m in range(n_layers):
            problem.resample(m)
            E = np.asarray(problem.values(P), dtype=float)
            n_evals += P.shape[0]
            E = np.where(np.isfinite(E), E, np.inf)
            ok = np.isfinite(E)
            if not np.any(ok):
                message = "no particle with a finite objective"
                break
            e = np.where(ok, E - E[ok].min(), 0.0)
            beta = choose_beta(e[ok], self.alpha)
            w = np.where(ok, np.exp(-beta * e), 0.0)
            w /= w.sum()
            est = w @ P
            history.append(float(E[ok].min()))
            if callback is not None and callback(m, est.copy(), history[-1]):
                message = "stopped by callback"
                break
            std = np.sqrt(np.maximum(w @ (P - est) ** 2, 0.0)) / s
            if tol > 0 and float(std.max()) < tol:
                converged, message = True, "particle spread below tol"
                break
            if m == n_layers - 1:
                break
            noise = self.rng.standard_normal(P.shape)
            if self.diffusion == "covariance":
                # Deutscher & Reid 2005: diffuse with the weighted covariance of the current
                # particle set times alpha, so the cloud follows the shape of the valley
                # (correlated, ill-conditioned directions) instead of an isotropic schedule.
                # A floor keeps the Cholesky factor defined when the cloud collapses.
                D = (P - est) / s
                cov = self.alpha * (D.T * w) @ D + (self.min_spread ** 2) * np.eye(n)
                noise = (noise @ np.linalg.cholesky(cov).T) * s
            else:
                noise = noise * (self.spread * self.shrink ** (m + 1) * s)
            P = P[self._systematic(w)]
            P = _constrain_batch(problem, P + noise)
        p = np.asarray(problem.constrain(est), float)
        self.P, self.estimate = P, p
        value = float(problem.values(p[None, :])[0])
        return Result(p=p, value=value, n_iter=len(history), n_evals=n_evals + 1,
                      converged=converged, history=history, message=message)
