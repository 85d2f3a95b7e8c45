"""Helpers shared by the core tests (functions, not fixtures)."""
from smd_handcap.depth.observation import make_observation
from smd_handcap.fit.objective import DepthProblem
from smd_handcap.fit.sampling import Sampler, make_pool


def make_problem(frame, **kw):
    """(DepthProblem on the `frame` fixture's depth, its true params): a 40-point-per-part
    pool, sampler seed 1, objective keywords `kw`."""
    model, intr, p, depth = frame
    obs = make_observation(depth, depth > 0, intr)
    pool = make_pool(model, 40)
    sampler = Sampler(pool, model.n_bones, seed=1)
    return DepthProblem(model, pool, sampler, obs, **kw), p
