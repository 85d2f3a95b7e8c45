"""solver — the optimisers of smd_handcap (pure NumPy/SciPy, no bpy, no repo imports).

Interface
---------
An objective implements `Problem` (problem.py): `evaluate(p, v=None) -> (E, g, Hv|None)`
(gradient and Gauss-Newton product from one Jacobian), `values(P (M,n)) -> (M,)`,
`constrain(p)`, `resample(iteration)`, `n_params`. `LeastSquaresProblem(r, J, n, lower,
upper)` adapts a residual function for tests and small problems.

Every optimiser: `Opt(**settings).minimize(problem, p0, *, max_iter, tol=0.0, callback=None)
-> Result(p, value, n_iter, n_evals, converged, history, message)`, `reset()`.
`callback(iteration, p, value) -> bool|None`; True stops. `make(name, **settings)` builds
one of 'smd', 'gd', 'bfgs', 'powell', 'apf'.

Convergence rule (all but APF): max_k |p_{i+1,k} − p_{i,k}| / param_scale_k < tol for
`patience` (default 3) consecutive iterations; tol = 0 runs to max_iter. A single small
step proves nothing with a fresh random sample set each iteration. APF instead stops when
the weighted particle std falls below tol (in param_scale units).

SMD (smd.py) — Bray et al. 2005 §4, iteration order of §4.5
-----------------------------------------------------------
* eq. 14 uses the raw gradient g_i at p_i (the meta-gradient is ∂E/∂p_i · ∂p_i/∂ln a; the
  constraints reach it through v, built from the constrained gradient g^c of eq. 21).
* μ is normalised per parameter (`normalize_mu=True`): a_i = a_{i-1}·max(½, 1 + μ v·g / G)
  with G_k = |g_k|·param_scale_k from the warm-up (units of E). §5.1 says μ "is scalable
  depending on the application, i.e. the gradient of the cost function": this makes that
  scaling automatic, so μ = 0.09 means the same whether E is in m² or mm². Raw eq. 14 with a
  hand-tuned μ: `normalize_mu=False`.
* a_0 (§5.1, "observe the value of the gradient in the first few iterations"): during the
  first `n_init`=3 iterations a_k = eta0·s_k² / max_i |g_ik| s_k (floored at 1e-3 of the
  largest), so each parameter first moves ≈ eta0 (default 1) param_scale units. max, not
  mean: overshoot shrinks a at once and an accidental g≈0 does not inflate it.
* Guards: a_k <= max_step·s_k/|g_k| (no parameter moves more than max_step=100 units per
  iteration; applied to a, not the step, so eqs. 11–16 stay exact), a within
  [1e-10, 1e6]·a_0 (no underflow in eq. 21, no runaway), non-finite E/g/Hv -> step back,
  halve a, zero v.
* λ default 1.0 (paper); 0.99 measured no better (docs/tuning.md).
* State: a (and its reference a_0, G) persist across `minimize` calls — one call per video
  frame — and v is reset per call unless keep_v=True. `reset()` forgets them.
* Cost: one `evaluate(p_i, v_i)` per iteration + one `values` for the final E.

GD (gd.py): SMD with μ = λ = 0 (paper §5.2), i.e. fixed per-parameter a from the same
warm-up; `GD(step=a)` is plain fixed-step GD.
BFGS, Powell: SciPy on a fixed sample set, in scaled coordinates p / param_scale.
APF (apf.py): annealed particle filter, batched `values`, seeded Generator.
"""
from .apf import APF
from .bfgs import BFGS
from .gd import GD
from .powell import Powell
from .problem import LeastSquaresProblem, Problem
from .result import Result, StepMonitor
from .smd import SMD

OPTIMISERS = {"smd": SMD, "gd": GD, "bfgs": BFGS, "powell": Powell, "apf": APF}


def make(name: str, **settings):
    """Optimiser by name ('smd', 'gd', 'bfgs', 'powell', 'apf'), settings -> its __init__."""
    try:
        cls = OPTIMISERS[name.lower()]
    except KeyError:
        raise ValueError(f"unknown optimiser {name!r}; choose from {sorted(OPTIMISERS)}") from None
    return cls(**settings)


__all__ = ["APF", "BFGS", "GD", "LeastSquaresProblem", "OPTIMISERS", "Powell", "Problem",
           "Result", "SMD", "StepMonitor", "make"]
