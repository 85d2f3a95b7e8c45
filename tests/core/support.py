"""Helpers shared by the core tests (functions, not fixtures)."""
from dataclasses import replace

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
