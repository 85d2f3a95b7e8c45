"""Helpers shared by the core tests (functions, not fixtures)."""
from dataclasses import replace

import numpy as np
import pytest

from smd_handcap.depth.observation import make_observation
from smd_handcap.fit.objective import DepthProblem
from smd_handcap.fit.sampling import Sampler, make_pool
from smd_handcap.fit.settings import ObjectiveSettings

# the data term as the tracker has it (robust, edge tolerance), every other option and term off
BARE = replace(ObjectiveSettings(), occlusion=0.0, data_points=0, prior=0.0, synergy=0.0, crossing=0.0,
               collision=0.0, thumb_hold=0.0, jacobian_every=1)


def make_problem(frame, hold_pose=None, **kw):
    """(DepthProblem on the `frame` fixture's depth, its true params): a 40-point-per-part
    pool, sampler seed 1, the BARE objective with the ObjectiveSettings fields `kw`."""
    model, intr, p, depth = frame
    obs = make_observation(depth, depth > 0, intr)
    pool = make_pool(model, 40)
    sampler = Sampler(pool, model.n_bones, seed=1)
    return DepthProblem(model, pool, sampler, obs, replace(BARE, **kw), hold_pose=hold_pose), p


def check_term_forms(term, q, v, h=1e-6):
    """An energy term's three forms agree at pose q (26,) and its gradient matches central
    differences of its value: (g, H v, H) of `add_to` / `system` along v (26,)."""
    g, hv = np.zeros(26), np.zeros(26)
    value = term.add_to(q, v, g, hv)
    assert value > 0
    assert term.values(q[None])[0] == pytest.approx(value, rel=1e-12)
    sys_value, sys_g, sys_h = term.system(q)
    assert sys_value == pytest.approx(value, rel=1e-12)
    np.testing.assert_allclose(sys_g, g, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(sys_h @ v, hv, rtol=1e-10, atol=1e-15)
    fd_g = np.array([(term.values((q + h * e)[None])[0] - term.values((q - h * e)[None])[0]) / (2 * h)
                     for e in np.eye(26)])
    np.testing.assert_allclose(g, fd_g, rtol=1e-5, atol=1e-11)
    return g, hv, sys_h
