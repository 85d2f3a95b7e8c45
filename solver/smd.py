"""Stochastic meta-descent (SMD) with constraints, after Bray et al. 2005, §4.

Each iteration follows §4.5 exactly:
  (1) g_i, H v_i   <- problem.evaluate(p_i, v_i)          eq. 9 / eq. 17 (one Jacobian)
  (2) a_i = a_{i-1} · max(½, 1 + μ v_i·g_i)                eq. 14
  (3) p_{i+1} = p_i − a_i·g_i                              eq. 11
  (4) p^c_{i+1} = constrain(p_{i+1})                       eq. 20
  (5) g^c_i = (p_i − p^c_{i+1}) / a_i                      eq. 21
  (6) H v_i (Gauss-Newton, already returned by step 1)    eq. 17
  (7) v_{i+1} = λ v_i + a_i·(g^c_i − λ H v_i)              eq. 16
(·, / component-wise). Step (6) is listed after (5) in the paper but only needs p_i and v_i,
so it is computed together with g_i from the same Jacobian: one Jacobian per iteration.

Choice for eq. 14: it uses the raw gradient g_i at p_i, not a constrained one. The
meta-gradient is ∂E(p_i)/∂ln a_{i-1} = g_i · ∂p_i/∂ln a_{i-1} = −g_i·v_i; the constraint
enters through ∂p_i/∂ln a (i.e. through v, which eq. 16 builds from g^c), not through
∂E/∂p_i. A constrained g_i is not even defined at step (2): eq. 21 needs a_i and p_{i+1}.
For a parameter pinned on a bound, g^c = 0 makes v decay, so g_i·v_i → 0 and its step size
stops changing instead of drifting.
"""
from __future__ import annotations

import math
from typing import Callable, Optional

import numpy as np

from .problem import Problem
from .result import Result, StepMonitor, as_scale


class SMD:
    """Stochastic meta-descent with per-parameter step sizes a (n,) that persist across calls.

    Settings
      mu:          meta step size μ (eq. 14). Paper §5.1: ≈0.09.
      lam:         λ in eq. 16, 0 ≤ λ ≤ 1. Paper §5.1: close to 1; default 1.0 (see README
                   in solver/__init__.py for the measured effect of 0.99).
      eta0:        initial step per parameter, in units of param_scale: a_0 is chosen so that
                   the first steps move every parameter by about eta0·param_scale.
      param_scale: (n,) or scalar, typical size of one unit of each parameter (e.g. 1 mm,
                   1°, in the parameters' own units). Used for a_0, the step cap and the
                   convergence rule.
      n_init:      number of first iterations whose |g| is averaged for a_0 (§5.1: "observe
                   the value of the gradient in the first few iterations").
      g_floor:     relative floor of the averaged scaled gradient when forming a_0, so a
                   parameter whose gradient happens to be ~0 at the start does not get a huge
                   step size.
      max_step:    cap on |step_k| per iteration, in units of param_scale. A blow-up guard:
                   a wild step (bad gradient from a degenerate sample set, a too-large a) is
                   limited before constrain; eq. 21 then sees the clipped step, so the cap acts
                   like a constraint and v/a stay consistent with what p actually did.
      a_range:     (lo, hi) bounds of a relative to a_0: hi stops runaway growth from a long
                   run of aligned noisy gradients; lo stops underflow, which would make
                   g^c = Δp / a divide by zero.
      patience:    consecutive small steps needed for convergence (StepMonitor).
      blowup:      divergence guard (0 = off, the paper's form): an iteration whose E exceeds
                   `blowup` times the lowest E of the call so far goes back to that iterate,
                   with step sizes quartered and v forgotten. On a stochastic objective E
                   jitters with the sample set by a factor of 2-3, never 10; a step-size
                   runaway that hits the step cap in a limit cycle shows as E up 100-fold.
                   If E is still that high back at the best iterate, the objective moved
                   under it (a problem's visibility pass), and that E is the new reference
                   (taken back again and again, the steps would shrink for good).
      keep_v:      also carry v over between calls. Default False: a new call is a new
                   frame, v describes how the *previous* frame's p depended on a.

    State: `a` (n,) or None, `v` (n,) or None; `reset()` forgets both.
    """

    def __init__(self, mu: float = 0.09, lam: float = 1.0, eta0: float = 1.0,
                 param_scale=None, n_init: int = 3, g_floor: float = 1e-3,
                 max_step: float = 100.0, a_range=(1e-10, 1e6), patience: int = 3,
                 keep_v: bool = False, max_failures: int = 10, normalize_mu: bool = True,
                 blowup: float = 0.0):
        if mu < 0 or not (0.0 <= lam <= 1.0):
            raise ValueError("need mu >= 0 and 0 <= lam <= 1")
        self.mu, self.lam, self.eta0 = float(mu), float(lam), float(eta0)
        self.param_scale = param_scale
        self.n_init = max(1, int(n_init))
        self.g_floor = float(g_floor)
        self.max_step = float(max_step)
        self.a_range = (float(a_range[0]), float(a_range[1]))
        self.patience = patience
        self.keep_v = keep_v
        self.normalize_mu = bool(normalize_mu)
        self.max_failures = int(max_failures)
        self.blowup = float(blowup)
        self.reset()

    # -- state ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the adapted step sizes (and v); the next call re-initialises a_0."""
        self.a: Optional[np.ndarray] = None
        self.a_ref: Optional[np.ndarray] = None   # a_0, the reference for a_range
        self.v: Optional[np.ndarray] = None
        self.g_ref: Optional[np.ndarray] = None   # G: warm-up max of |g|·scale (units of E)
        self._gmax = None        # running max of |g|·scale during the n_init warm-up
        self._gcount = 0

    def _warmup(self, g: np.ndarray, s: np.ndarray) -> None:
        """Take the largest scaled gradient magnitude G_k = max |g_k|·s_k (units of E) seen in
        the first n_init iterations and set a_k = eta0·s_k² / G_k, so a_k·|g_k| <= eta0·s_k.

        The max, not the mean: it is the conservative order-of-magnitude estimate. If the first
        step overshoots, |g| grows and a shrinks at once; a mean would also count iterations
        where g happened to be ~0 (e.g. one exact Newton-like step) and then set a well above
        2/H, where eq. 16 is unstable. SMD grows a quickly when it is too small, but recovers
        from a too-large a only by halving per iteration after the damage."""
        gs = np.abs(g) * s
        if not np.any(gs > 0):
            # Zero gradient (exactly at an optimum, or no samples): nothing to learn from;
            # a unit-curvature guess keeps a finite and does not count as a warm-up sample.
            if self.a is None:
                self.a = self.eta0 * s * s
                self.a_ref = self.a.copy()
                self.g_ref = np.ones_like(s)
            return
        self._gmax = gs if self._gmax is None else np.maximum(self._gmax, gs)
        self._gcount += 1
        G = np.maximum(self._gmax, self.g_floor * self._gmax.max())
        self.a = self.eta0 * s * s / G
        self.a_ref = self.a.copy()
        self.g_ref = G

    def set_step_sizes(self, a0: np.ndarray) -> None:
        """Start from known step sizes a0 (n,) instead of the gradient warm-up, e.g. from a
        curvature estimate when the start is already near the optimum (where |g| is only
        noise and the warm-up would make the steps far too long). G follows from
        a = eta0·s²/G, so μ stays normalised the same way."""
        s = as_scale(self.param_scale, len(a0))
        self.a = np.asarray(a0, dtype=float).copy()
        self.a_ref = self.a.copy()
        self.g_ref = self.eta0 * s * s / self.a
        self.v = None
        self._gmax = None
        self._gcount = self.n_init

    def _shorten_steps(self, factor: float) -> None:
        """a ← a · factor, no lower than its bound: the retreat after a bad step."""
        if self.a is not None:
            self.a = np.maximum(self.a * factor, self.a_range[0] * self.a_ref)

    @property
    def warming_up(self) -> bool:
        return self._gcount < self.n_init

    # -- main loop -----------------------------------------------------------------------
    def minimize(self, problem: Problem, p0, *, max_iter: int, tol: float = 0.0,
                 callback: Optional[Callable] = None) -> Result:
        n = problem.n_params
        s = as_scale(self.param_scale, n)
        p = np.asarray(problem.constrain(np.asarray(p0, dtype=float).copy()), dtype=float)
        if self.a is not None and self.a.shape != (n,):
            raise ValueError("stored step sizes have the wrong size; call reset()")
        v = self.v if (self.keep_v and self.v is not None) else np.zeros(n)
        use_hv = self.lam != 0.0        # with λ = 0, H v is multiplied by 0: skip it
        monitor = StepMonitor(tol, s, self.patience)
        history, n_evals, failures = [], 0, 0
        p_prev, converged, message, it = None, False, "max_iter reached", 0

        a_ref = None                    # the a_0 that mu, a_lo, a_hi and cap were derived from
        best = (math.inf, p)            # (lowest E, its p): the blow-up guard's fallback
        retreated = False               # the last iteration went back to best
        while it < max_iter:
            problem.resample(it, p)
            # (1) + (6): g_i and H v_i from one Jacobian at p_i.
            E, g, Hv = problem.evaluate(p, v if use_hv else None)
            n_evals += 1
            if Hv is None:
                Hv = np.zeros(n)
            # one finiteness test for all three (NaN and inf survive the dot products; a
            # gradient too large to square is caught here too, and not a warning)
            with np.errstate(over="ignore", invalid="ignore"):
                blown = not math.isfinite(E + float(g @ g) + float(Hv @ Hv))
            if blown:
                # The last step landed where the objective is undefined (e.g. the model left
                # the depth map). Go back, halve the step sizes, forget v: a bad step must not
                # propagate into a and v.
                failures += 1
                if p_prev is None or failures > self.max_failures:
                    message = "non-finite objective"
                    break
                p, v = p_prev, np.zeros(n)
                self._shorten_steps(0.5)
                it += 1
                continue
            failures = 0
            if self.blowup:
                if E < best[0] or (retreated and E > self.blowup * best[0]):
                    # (at the best iterate again and still that high: the objective moved
                    # under it, new samples or pairs, not p; its E is the new reference)
                    best = (E, p)
                elif E > self.blowup * best[0] and self.a is not None and not self.warming_up:
                    # diverging: back to the best iterate with shorter steps
                    p, v = best[1], np.zeros(n)
                    self._shorten_steps(0.25)
                    history.append(float(E))
                    retreated = True
                    it += 1
                    continue
                retreated = False
            history.append(float(E))
            if callback is not None and callback(it, p.copy(), float(E)):
                message = "stopped by callback"
                break

            # (2) step sizes: warm-up estimate from |g| (§5.1), afterwards eq. 14.
            warming = self.a is None or self.warming_up
            if warming:
                self._warmup(g, s)
            if self.a_ref is not a_ref:     # a_0 (re)set: the constants that follow from it
                a_ref = self.a_ref
                mu = self.mu / self.g_ref if (self.normalize_mu and self.g_ref is not None) else self.mu
                a_lo, a_hi = self.a_range[0] * a_ref, self.a_range[1] * a_ref
                cap = self.max_step * s
            if not warming:
                gain = mu * v
                gain *= g
                gain += 1.0
                self.a = np.minimum(self.a * np.maximum(gain, 0.5), a_hi)   # a_lo applied below
            # Blow-up guard: no parameter may move more than max_step·param_scale in one
            # iteration. It is applied to a itself (a_k <= max_step·s_k/|g_k|), not to the
            # step: then eqs. 11-16 stay exact for the a actually used, and an oscillation
            # that hits the cap still shows up as v·g < 0 and shrinks a. (Clipping only
            # the step left a at its upper bound in a ±max_step limit cycle on the Fig. 7
            # valley, with v growing by |1 − aH| per iteration.) g = 0 gives no cap.
            a_cap = cap / np.maximum(np.abs(g), 1e-200)
            self.a = a = np.minimum(np.maximum(self.a, a_lo), a_cap)
            # (3) eq. 11 (the cap above already bounds |a·g|).
            step = a * g
            # (4) eq. 20
            p_new = np.asarray(problem.constrain(p - step), dtype=float)
            # (5) eq. 21: the gradient that, unconstrained, would have produced this move.
            gc = (p - p_new) / a
            # (7) eq. 16 with the Gauss-Newton H v_i of step (6).
            if self.lam == 1.0:
                gc -= Hv
                gc *= a
                v = v + gc
            else:
                v = self.lam * v + a * (gc - self.lam * Hv)

            done = monitor.update(p, p_new)
            p_prev, p = p, p_new
            it += 1
            if done:
                converged, message = True, "step below tol"
                break

        self.v = v
        # E at the final p costs one more evaluation: done only if somebody reads it
        value = lambda: float(problem.values(p[None, :])[0])      # noqa: E731
        return Result(p=p, value=value, n_iter=it, n_evals=n_evals, converged=converged,
                      history=history, message=message)
