"""The test objectives of solver_problems.py and the least-squares adapter themselves."""
import numpy as np

from solver import LeastSquaresProblem
from tests.core.solver_problems import X0_VALLEY, linear_ls, noisy_valley


def _fd_grad(problem, p, h=1e-6):
    return np.array([(problem.values((p + h * e)[None])[0] - problem.values((p - h * e)[None])[0])
                     / (2 * h) for e in np.eye(problem.n_params)])


def test_least_squares_gradient_and_gauss_newton_product():
    P, A, b, _ = linear_ls(seed=3)
    p = np.linspace(-0.5, 0.7, 6)
    v = np.arange(6.0) - 2.5
    E, g, Hv = P.evaluate(p, v)
    r = A @ p - b
    assert np.isclose(E, 0.5 * r @ r)
    assert np.allclose(g, _fd_grad(P, p), atol=1e-5)
    assert np.allclose(Hv, A.T @ A @ v)
    assert P.evaluate(p)[2] is None


def test_least_squares_values_batch_and_constrain():
    P, A, b, _ = linear_ls(seed=4, lower=-0.2, upper=0.3)
    X = np.random.default_rng(1).normal(size=(5, 6))
    looped = LeastSquaresProblem(P.residual, P.jacobian, 6).values(X)
    assert np.allclose(P.values(X), looped)
    assert np.allclose(P.values(X)[2], P.evaluate(X[2])[0])
    C = P.constrain(X)
    assert C.shape == X.shape and C.min() >= -0.2 and C.max() <= 0.3
    assert np.allclose(P.constrain(np.full(6, 0.1)), 0.1)


def test_noisy_valley_is_really_stochastic():
    P, x_star = noisy_valley(seed=0)
    x = X0_VALLEY * 0.1
    gs = []
    for it in range(3):
        P.resample(it)
        gs.append(P.evaluate(x)[1])
    assert not np.allclose(gs[0], gs[1])
    # the full-sample minimum is not the origin (noisy targets) but close to it
    assert 0 < np.max(np.abs(x_star)) < 0.3
