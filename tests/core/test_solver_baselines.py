"""BFGS, Powell and APF baselines (paper §5.2) and the `make` factory."""
import numpy as np
import pytest

import solver
from solver import APF, BFGS, GD, SMD, Powell, Result, make
from tests.core.solver_problems import linear_ls, noisy_valley


def test_bfgs_solves_6d_least_squares():
    P, _, _, p_star = linear_ls(seed=0)
    r = BFGS().minimize(P, np.zeros(6), max_iter=200)
    assert isinstance(r, Result) and r.converged
    assert np.max(np.abs(r.p - p_star)) < 1e-5
    assert r.n_evals == P.n_evaluate + 1 and r.n_iter == len(r.history)


def test_bfgs_uses_one_fixed_sample_set():
    P, _ = noisy_valley(seed=0)
    calls = []
    P.on_resample, inner = (lambda it: (calls.append(it), inner(it))), P.on_resample
    BFGS().minimize(P, np.ones(10), max_iter=20)
    assert calls == [0]


def test_bfgs_result_respects_bounds():
    P, _, _, p_star = linear_ls(seed=0, lower=-0.3, upper=0.3)
    r = BFGS().minimize(P, np.zeros(6), max_iter=200)
    assert np.all(np.abs(r.p) <= 0.3)
    assert r.value <= P.values(np.clip(p_star, -0.3, 0.3)[None])[0] + 1e-9


def test_powell_solves_6d_least_squares():
    P, _, _, p_star = linear_ls(seed=0)
    r = Powell().minimize(P, np.zeros(6), max_iter=200)
    assert np.max(np.abs(r.p - p_star)) < 1e-4
    assert r.n_evals == P.n_values and r.n_evals > 6 * r.n_iter     # derivative-free
    assert P.n_evaluate == 0


def test_powell_with_bounds_ends_on_bound():
    P, _, _, p_star = linear_ls(seed=2, lower=-0.2, upper=0.2)
    r = Powell().minimize(P, np.zeros(6), max_iter=200)
    assert np.all(np.abs(r.p) <= 0.2 + 1e-12)
    outside = np.abs(p_star) > 0.5
    assert np.any(outside)
    # the same box problem solved by SMD (projection) as a reference
    ref = SMD().minimize(P, np.zeros(6), max_iter=3000, tol=1e-10)
    assert np.max(np.abs(r.p - ref.p)) < 1e-3


def test_apf_solves_6d_least_squares_and_is_deterministic():
    P, _, _, p_star = linear_ls(seed=0)
    p0 = np.zeros(6)
    E0 = P.values(p0[None])[0]
    r1 = APF(seed=7, spread=1.0).minimize(P, p0, max_iter=100)
    r2 = APF(seed=7, spread=1.0).minimize(P, p0, max_iter=100)
    r3 = APF(seed=8, spread=1.0).minimize(P, p0, max_iter=100)
    assert np.array_equal(r1.p, r2.p) and r1.history == r2.history
    assert not np.array_equal(r1.p, r3.p)
    assert r1.n_iter == 12 and r1.n_evals == 12 * 300 + 1
    assert np.max(np.abs(r1.p - p_star)) < 0.2 and r1.value < E0 / 50
    # the same with a Generator passed in
    r4 = APF(rng=np.random.default_rng(7), spread=1.0).minimize(P, p0, max_iter=100)
    assert np.array_equal(r1.p, r4.p)


def test_apf_schedule_diffusion_also_descends():
    P, _, _, p_star = linear_ls(seed=0)
    r = APF(seed=0, spread=0.5, diffusion="schedule").minimize(P, np.zeros(6), max_iter=100)
    assert r.value < P.values(np.zeros((1, 6)))[0] / 20
    assert np.max(np.abs(r.p - p_star)) < 0.3


def test_apf_batches_values_and_keeps_particles_in_box():
    P, _, _, _ = linear_ls(seed=1, lower=-0.5, upper=0.5)
    opt = APF(particles=64, layers=4, seed=0, keep_particles=True)
    r = opt.minimize(P, np.zeros(6), max_iter=10)
    assert r.n_iter == 4 and P.n_values == 4 * 64 + 1          # one batch per layer
    assert np.all(np.abs(opt.P) <= 0.5) and np.all(np.abs(r.p) <= 0.5)
    P0 = opt.P.copy()
    opt.minimize(P, r.p, max_iter=2)                            # reuses the stored set
    assert opt.P.shape == P0.shape
    opt.reset()
    assert opt.P is None


def test_apf_survival_rate_hits_target():
    e = np.random.default_rng(0).exponential(size=300)
    e -= e.min()
    beta = solver.apf.choose_beta(e, 0.5)
    assert abs(solver.apf.survival_rate(e, beta) - 0.5) < 1e-3


@pytest.mark.parametrize("name,cls", [("smd", SMD), ("gd", GD), ("bfgs", BFGS),
                                      ("powell", Powell), ("apf", APF)])
def test_make_factory(name, cls):
    opt = make(name, param_scale=np.ones(6))
    assert isinstance(opt, cls)
    P, _, _, p_star = linear_ls(seed=0)
    r = opt.minimize(P, np.zeros(6), max_iter=3)
    assert r.p.shape == (6,) and np.isfinite(r.value) and r.n_evals >= 1


def test_make_rejects_unknown_name():
    with pytest.raises(ValueError):
        make("lbfgs")


def test_solver_package_has_no_bpy_or_repo_imports():
    import pathlib
    import re
    root = pathlib.Path(solver.__file__).parent
    for f in root.glob("*.py"):
        text = f.read_text()
        assert not re.search(r"^\s*(import|from)\s+bpy", text, re.M), f
        assert not re.search(r"^\s*from\s+(smd_handcap|operators|solver)\b", text, re.M), f
