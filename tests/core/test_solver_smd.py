"""SMD (solver/smd.py) and its GD special case against the paper's claims (§4, Fig. 7)."""
import numpy as np
import pytest

from solver import GD, SMD, LeastSquaresProblem
from tests.core.solver_problems import (
    C_VALLEY,
    X0_VALLEY,
    Recording,
    iterations_to,
    linear_ls,
    noisy_valley,
    rosenbrock,
    valley,
)

# Iteration counts to reach |x - x*|_inf < acc, recorded when these tests were written
# (SMD defaults μ=0.09, λ=1, eta0=1): deterministic valley SMD 26 vs GD 251;
# noisy valley (seeds 0,1,2) SMD 19/24/23 vs GD 165/176/164.


def test_valley_smd_needs_far_fewer_iterations_than_gd():
    acc = 1e-2
    n_smd = iterations_to(SMD(), valley(), X0_VALLEY, 0.0, acc, 5000)
    n_gd = iterations_to(GD(), valley(), X0_VALLEY, 0.0, acc, 5000)
    assert n_smd is not None and n_gd is not None
    assert 3 * n_smd <= n_gd, (n_smd, n_gd)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noisy_valley_smd_needs_far_fewer_iterations_than_gd(seed):
    acc = 0.15            # ~3x the spread of the half-sample minima around x*
    P, x_star = noisy_valley(seed)
    n_smd = iterations_to(SMD(), P, X0_VALLEY, x_star, acc, 3000)
    P, x_star = noisy_valley(seed)
    n_gd = iterations_to(GD(), P, X0_VALLEY, x_star, acc, 3000)
    assert n_smd is not None and n_gd is not None
    assert 3 * n_smd <= n_gd, (n_smd, n_gd)


def test_noisy_valley_smd_stays_near_minimum_and_step_sizes_stay_bounded():
    P, x_star = noisy_valley(seed=5)
    opt = SMD()
    errs = []
    opt.minimize(P, X0_VALLEY, max_iter=1500,
                 callback=lambda i, p, E: errs.append(np.max(np.abs(p - x_star))) and None)
    assert max(errs[300:]) < 0.2          # no late blow-up under gradient noise
    assert np.all(np.isfinite(opt.a)) and np.all(opt.a / opt.a_ref < 1e3)


def test_gd_is_smd_with_mu_and_lambda_zero():
    a = GD().minimize(valley(), X0_VALLEY, max_iter=40)
    b = SMD(mu=0.0, lam=0.0).minimize(valley(), X0_VALLEY, max_iter=40)
    assert np.array_equal(a.p, b.p)
    opt = GD()
    opt.minimize(valley(), X0_VALLEY, max_iter=40)
    # GD keeps the warm-up step sizes: a_k = eta0 / max_i |g_ik| over the first 3 iterations
    assert np.allclose(opt.a, 1.0 / np.sqrt(C_VALLEY))


def test_plain_fixed_step_gd():
    P = valley()
    opt = GD(step=1.5)
    r = opt.minimize(P, X0_VALLEY, max_iter=5)
    x = X0_VALLEY.copy()
    for _ in range(5):
        x = x - 1.5 * C_VALLEY * x
    assert np.allclose(r.p, x)


# ---- §4.5: one iteration after another, recomputed from the equations ---------------------

@pytest.mark.parametrize("normalize_mu", [True, False])
def test_three_iterations_match_eqs_14_11_20_21_17_16_in_order(normalize_mu):
    A = np.array([[2.0, 0.5], [0.3, 1.0], [0.0, 0.7]])
    b = np.array([3.0, -1.0, 0.4])
    lo, hi = np.array([-5.0, -5.0]), np.array([0.5, 5.0])
    inner = LeastSquaresProblem(lambda p: A @ p - b, lambda p: A, 2, lower=lo, upper=hi)
    P = Recording(inner)
    mu, lam, eta0, s = 0.09, 0.9, 1.0, np.array([1.0, 2.0])
    opt = SMD(mu=mu, lam=lam, eta0=eta0, param_scale=s, n_init=1, max_step=1e9,
              normalize_mu=normalize_mu)
    p0 = np.array([0.0, 0.0])
    r = opt.minimize(P, p0, max_iter=3)

    grad = lambda p: A.T @ (A @ p - b)
    # iteration 0: warm-up a_0 = eta0 s² / (|g_0| s) (n_init=1), v_0 = 0
    p, v = p0, np.zeros(2)
    g = grad(p)
    G = np.abs(g) * s
    a = eta0 * s ** 2 / G
    p_new = np.clip(p - a * g, lo, hi)                  # eq. 11, eq. 20
    assert p_new[0] == hi[0], "the bound must be active in this test"
    gc = (p - p_new) / a                                # eq. 21
    v = lam * v + a * (gc - lam * (A.T @ A @ v))        # eq. 16 (Hv = 0 here)
    p = p_new
    expected_v_given = [np.zeros(2), v.copy()]
    for _ in range(2):                                  # iterations 1 and 2
        g = grad(p)                                     # (1) eq. 9
        Hv = A.T @ (A @ v)                              # (6) eq. 17, at p_i with v_i
        m = mu / G if normalize_mu else mu
        a = a * np.maximum(0.5, 1 + m * v * g)          # (2) eq. 14 with g_i, v_i
        p_new = np.clip(p - a * g, lo, hi)              # (3) eq. 11, (4) eq. 20
        gc = (p - p_new) / a                            # (5) eq. 21
        v = lam * v + a * (gc - lam * Hv)               # (7) eq. 16
        p = p_new
        expected_v_given.append(v.copy())

    assert np.allclose(r.p, p, rtol=1e-12, atol=1e-12)
    assert np.allclose(opt.a, a, rtol=1e-12)
    assert np.allclose(opt.v, v, rtol=1e-12, atol=1e-14)
    # evaluate was called once per iteration, at p_i with v_i (one Jacobian per iteration)
    assert len(P.calls) == 3
    for (_, v_given), v_exp in zip(P.calls, expected_v_given):
        assert np.allclose(v_given, v_exp, rtol=1e-12, atol=1e-14)
    assert r.n_evals == 3 and r.n_iter == 3            # E at the end is deferred (Result.value)


# ---- the H v path ----------------------------------------------------------------------

def test_hv_product_is_requested_and_consumed():
    P, *_ = linear_ls(seed=1)
    rec = Recording(P)
    SMD(lam=1.0).minimize(rec, np.zeros(6), max_iter=10)
    vs = [v for _, v in rec.calls]
    assert all(v is not None for v in vs)
    assert np.allclose(vs[0], 0) and all(np.linalg.norm(v) > 0 for v in vs[1:])

    # falsifying H v changes the trajectory, so SMD really uses it ...
    p_true = SMD().minimize(Recording(P), np.zeros(6), max_iter=15).p
    p_fake = SMD().minimize(Recording(P, hv_factor=0.0), np.zeros(6), max_iter=15).p
    assert np.max(np.abs(p_true - p_fake)) > 1e-6
    # ... and λ = 0 (no H v term) differs from λ = 1, and does not even ask for H v
    rec0 = Recording(P)
    p_l0 = SMD(lam=0.0).minimize(rec0, np.zeros(6), max_iter=15).p
    assert all(v is None for _, v in rec0.calls)
    assert np.max(np.abs(p_true - p_l0)) > 1e-6


# ---- constraints (§4.4) ----------------------------------------------------------------

def test_minimum_outside_box_ends_on_bound_with_finite_step_sizes():
    t = np.array([3.0, -2.0, 0.5, 0.2])
    c = np.array([1.0, 0.1, 1.0, 0.01])
    sc = np.sqrt(c)
    P = LeastSquaresProblem(lambda p: sc * (p - t), lambda p: np.diag(sc), 4,
                            lower=-1.0, upper=1.0)
    opt = SMD()
    seen = []
    r = opt.minimize(P, np.zeros(4), max_iter=300,
                     callback=lambda i, p, E: seen.append(p) and None)
    seen = np.array(seen + [r.p])
    assert seen.min() >= -1.0 and seen.max() <= 1.0           # p never leaves the box
    assert np.allclose(r.p, [1.0, -1.0, 0.5, 0.2], atol=1e-6)
    # eq. 21: pinned parameters get g^c = 0, so v decays there and eq. 14 stops changing a
    # (with the raw outward gradient in eq. 16, v·g > 0 forever and a would run away).
    assert np.all(np.isfinite(opt.a)) and np.all(opt.a / opt.a_ref < 10.0)
    assert np.all(np.abs(opt.v[:2]) < 1e-8)
    a_before = opt.a.copy()
    opt.minimize(P, r.p, max_iter=100)
    assert np.allclose(opt.a[:2], a_before[:2], rtol=1e-6)
    # and the step rule fires on the bound
    r2 = SMD().minimize(P, np.zeros(4), max_iter=3000, tol=1e-9)
    assert r2.converged and np.allclose(r2.p[:2], [1.0, -1.0])


def test_constrain_is_applied_to_p0():
    P = valley(lower=-0.5, upper=0.5)
    r = SMD().minimize(P, X0_VALLEY, max_iter=1)
    assert np.all(np.abs(r.p) <= 0.5)


# ---- persistent state ------------------------------------------------------------------

def test_step_sizes_carry_over_between_calls_and_reset_forgets_them():
    opt = SMD()
    opt.minimize(valley(), X0_VALLEY, max_iter=60)
    a_adapted = opt.a.copy()
    assert not np.allclose(a_adapted, opt.a_ref)               # SMD did adapt
    # next "frame": no warm-up, v restarts at 0 so eq. 14's factor is exactly 1 at first
    opt.minimize(valley(), X0_VALLEY, max_iter=1)
    assert np.allclose(opt.a, a_adapted)
    opt.reset()
    assert opt.a is None and opt.v is None
    opt.minimize(valley(), X0_VALLEY, max_iter=1)
    assert np.allclose(opt.a, 1.0 / np.sqrt(C_VALLEY))          # fresh a_0 from g_0


def test_carried_step_sizes_make_the_next_frame_faster():
    # frame 1 and frame 2: the same valley, the minimum moved (target shift)
    def frame(shift):
        sc = np.sqrt(C_VALLEY)
        return LeastSquaresProblem(lambda x: sc * (x - shift), lambda x: np.diag(sc), len(sc))
    shift = 0.5 * X0_VALLEY
    warm = SMD()
    warm.minimize(frame(0.0), X0_VALLEY, max_iter=200)
    n_warm = iterations_to(warm, frame(shift), np.zeros_like(shift), shift, 1e-2, 2000)
    n_cold = iterations_to(SMD(), frame(shift), np.zeros_like(shift), shift, 1e-2, 2000)
    assert n_warm is not None and n_cold is not None and n_warm < n_cold, (n_warm, n_cold)


# ---- other problems and guards ---------------------------------------------------------

def test_rosenbrock_converges():
    r = SMD().minimize(rosenbrock(), [-1.2, 1.0], max_iter=30000, tol=1e-9)
    assert r.converged
    assert np.max(np.abs(r.p - 1.0)) < 1e-4 and r.value < 1e-8
    g = GD().minimize(rosenbrock(), [-1.2, 1.0], max_iter=r.n_iter)
    assert np.max(np.abs(g.p - 1.0)) > 10 * np.max(np.abs(r.p - 1.0))


def test_convergence_rule_needs_consecutive_small_steps():
    r = SMD().minimize(valley(), X0_VALLEY, max_iter=5000, tol=1e-8)
    assert r.converged and r.n_iter < 5000
    assert np.max(np.abs(r.p)) < 1e-5
    assert len(r.history) == r.n_iter and r.history[-1] < r.history[0]


def test_callback_stops_early():
    r = SMD().minimize(valley(), X0_VALLEY, max_iter=100, callback=lambda i, p, E: i == 4)
    assert r.n_iter == 4 and not r.converged and r.message == "stopped by callback"


def test_nonfinite_objective_is_survived():
    # E is undefined (nan) for p > 2; the unconstrained minimum is at 3 and eta0 = 3 makes
    # the first step jump over the edge.
    def res(p):
        return np.where(p > 2.0, np.nan, p - 3.0)
    P = LeastSquaresProblem(res, lambda p: np.eye(1), 1)
    r = SMD(eta0=3.0).minimize(P, [0.0], max_iter=50)
    assert np.all(np.isfinite(r.p)) and r.p[0] <= 2.0


def test_a_gradient_too_large_to_square_is_a_blown_step_not_a_warning():
    # beyond p = 2 the Jacobian is 1e200: E stays finite, g·g overflows; the step is taken
    # back as for a non-finite objective, with no RuntimeWarning from the solver on the
    # user's console (this test problem's own Hv product overflows too: not the solver's)
    import warnings
    P = LeastSquaresProblem(lambda p: p - 3.0, lambda p: np.eye(1) * (1e200 if p[0] > 2.0 else 1.0), 1)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=RuntimeWarning, module=r"solver\.problem")
        warnings.filterwarnings("error", category=RuntimeWarning, module=r"solver\.smd")
        r = SMD(eta0=3.0).minimize(P, [0.0], max_iter=50)
    assert np.all(np.isfinite(r.p)) and r.p[0] <= 2.0


class _OneBadSample:
    """E = ½|p|² (n = 6), except that one iteration's sample set (iteration `bad`) gives
    a huge gradient pointing the wrong way, as a degenerate sample set can in tracking."""
    n_params = 6

    def __init__(self, bad: int = 12):
        self.bad, self.iteration = bad, 0
        self.resampled_at = {}          # iteration -> the iterate resample was given

    def resample(self, iteration, p=None):
        self.iteration = iteration
        self.resampled_at[iteration] = None if p is None else p.copy()

    def evaluate(self, p, v=None):
        g = p.copy() if self.iteration != self.bad else -1e3 * np.ones(6)
        return 0.5 * float(p @ p), g, None if v is None else v.copy()

    def values(self, P):
        P = np.atleast_2d(P)
        return 0.5 * np.einsum("ij,ij->i", P, P)

    def constrain(self, p):
        return p


@pytest.mark.parametrize("blowup", [0.0, 10.0])
def test_blowup_guard_returns_to_the_best_iterate(blowup):
    seen = []
    opt = SMD(max_step=1.0, param_scale=1.0, blowup=blowup)
    opt.minimize(_OneBadSample(), np.full(6, 0.5), max_iter=30,
                 callback=lambda i, p, E: seen.append(E) and None)
    before = min(seen[:12])
    jumped = max(seen[12:]) > 10 * before
    # without the guard the bad step's landing point is an iterate; with it, never
    assert jumped == (blowup == 0.0)
    if blowup:
        assert seen[-1] < before            # and it goes on descending from there


def test_after_a_step_taken_back_the_next_resample_is_at_the_best_iterate():
    # a problem refreshes its visibility and data pairs in resample: at the rejected point
    # they would describe a pose that is not the iterate any more
    problem = _OneBadSample(bad=12)
    opt = SMD(max_step=1.0, param_scale=1.0, blowup=10.0)
    opt.minimize(problem, np.full(6, 0.5), max_iter=20)
    rejected, after = problem.resampled_at[13], problem.resampled_at[14]
    assert np.linalg.norm(rejected) > 1.0                  # the bad step's landing point
    assert np.linalg.norm(after) < 0.5 * np.linalg.norm(rejected)
    assert np.linalg.norm(after) <= np.linalg.norm(problem.resampled_at[12]) + 1e-12


class _LevelShift(_OneBadSample):
    """½|p|² plus a constant that rises 1000-fold from iteration `shift` on: the objective
    moving under the iterate (a new visibility pass), not the iterate diverging."""

    def __init__(self, shift: int = 10):
        super().__init__(bad=-1)
        self.shift = shift

    def evaluate(self, p, v=None):
        E, g, hv = super().evaluate(p, v)
        return E + (1.0 if self.iteration >= self.shift else 1e-3), g, hv


def test_blowup_guard_takes_a_level_shift_as_the_new_reference():
    seen = []
    opt = SMD(max_step=1.0, param_scale=1.0, blowup=10.0)
    p = opt.minimize(_LevelShift(), np.full(6, 0.5), max_iter=30,
                     callback=lambda i, p, E: seen.append(E) and None).p
    # one step taken back at the shift, then the new level is the reference: every other
    # iteration reaches the callback and the descent goes on (before, every later iteration
    # was taken back, its step sizes quartered each time)
    assert len(seen) == 29
    assert np.linalg.norm(p) < 0.05
