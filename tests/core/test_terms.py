"""Every energy term (fit/terms/) against finite differences of its own value: gradient,
Gauss-Newton block and H v, the SMD form against the Gauss-Newton form, the batch values,
the diagonal; at a pose where each is on (fingers crossed, the thumb pressed into the palm
and out of sight)."""
import numpy as np
import pytest

from smd_handcap.fit.terms import thumb_hold
from smd_handcap.model import dofs
from tests.core.support import check_term_forms, make_problem

TERMS = ("prior", "crossing", "collision", "thumb_hold")


@pytest.fixture()
def problem(frame, monkeypatch):
    monkeypatch.setattr(thumb_hold, "THUMB_HOLD_SEEN", 1.01)          # the thumb counts as hidden
    prob, p = make_problem(frame, prior=2e-5, synergy=3e-4, crossing=1e-2, collision=30.0,
                           thumb_hold=1e-2, hold_pose=frame[2].copy())
    q = p.copy()
    for name, value in (("thumb_tm_flex", 0.6), ("thumb_tm_abd", -0.1), ("thumb_ip_flex", 0.4),
                        ("index_mcp_abd", 0.2), ("middle_mcp_abd", -0.1), ("ring_pip_flex", 0.9)):
        q[dofs.PARAM_INDEX[name]] = value
    prob.update_visibility(q)
    return prob, q


@pytest.mark.parametrize("name", TERMS)
def test_term_derivatives_match_finite_differences(problem, name):
    prob, q = problem
    term = next(t for t in prob.terms if t.name == name)
    assert term.on, f"{name} is off at the test pose"
    rng = np.random.default_rng(3)
    v = rng.normal(size=26)
    g, hv, sys_h = check_term_forms(term, q, v)
    h = 1e-6

    def grad(x):
        out = np.zeros(26)
        term.add_to(x, None, out, None)
        return out
    fd_hv = (grad(q + h * v) - grad(q - h * v)) / (2 * h)
    np.testing.assert_allclose(hv, fd_hv, rtol=1e-5, atol=1e-10)
    diag = term.diagonal()
    if diag is not None:               # at least the curvature along each parameter
        assert np.all(diag >= np.diag(sys_h) - 1e-15)
        if name in ("prior", "thumb_hold"):
            np.testing.assert_allclose(diag, np.diag(sys_h), rtol=1e-12)


def test_the_problem_sums_the_terms(problem, frame):
    """The problem's value, gradient and H v less the bare data term's are the terms' sums."""
    prob, q = problem
    bare, _ = make_problem(frame)
    bare.update_visibility(q)
    for pr in (prob, bare):
        pr.resample(1)
        pr.idx = prob.idx
    v = np.linspace(-1, 1, 26)
    e, g, hv = prob.evaluate(q, v)
    e0, g0, hv0 = bare.evaluate(q, v)
    tg, thv = np.zeros(26), np.zeros(26)
    te = sum(t.add_to(q, v, tg, thv) for t in prob.terms)
    assert e - e0 == pytest.approx(te, rel=1e-9)
    np.testing.assert_allclose(g - g0, tg, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(hv - hv0, thv, rtol=1e-7, atol=1e-12)
