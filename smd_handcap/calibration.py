"""Hand-size calibration: how well a hand of a given size explains a frame, and the size
that explains it best.

The person is not the model: the tracker scales the model about the wrist by one global
factor (`Tracker.scale`), voted on over the first clearly tracked frames. A vote is a search
over the size cost at the tracked pose (`scale_search`), a Gauss-Newton refinement of pose
and size together (`refine_scale`), and a finer search there. With given keypoints the size
comes from their wrist-to-MCP spans instead (`keypoint_scale`).
"""
from __future__ import annotations

import numpy as np

from . import dofs, kinematics
from .hand_model import HandModel
from .objective import DepthProblem, residuals
from .sampling import SurfacePool, posed_pool

SCALE_LIMITS = (0.8, 1.25)      # hand size relative to the model


PAIRS = 300                     # hand pixels paired with the model for a size estimate


def dense_visibility(problem: DepthProblem, p: np.ndarray, posed=None, pixels=None,
                     pairs: int = PAIRS) -> np.ndarray:
    """The visibility pass at p (`posed`: posed_pool's arrays there, if known) with `pairs`
    data pairs instead of the tracker's few (a deterministic estimate on all of them: the
    size votes here, polish.py's finish); returns the visible pool points (P,) bool.
    `pixels`: a seed for drawing the paired hand pixels (the same for every call with it),
    else the problem's own draws."""
    saved = problem.data_points, problem.rng
    problem.data_points = pairs
    if pixels is not None:
        problem.rng = np.random.default_rng(pixels)
    vis = problem.update_visibility(p, posed=posed)
    problem.data_points, problem.rng = saved
    return vis


def size_cost(problem: DepthProblem, p: np.ndarray, scale: float) -> float:
    """How badly a hand of `scale` at pose p explains the frame, both ways: the mean robust
    squared residual of the visible model points (model -> data) plus that of PAIRS hand
    pixels paired with their nearest visible model point (data -> model), m²."""
    posed = posed_pool(problem.model, p, problem.pool, scale)
    saved = problem.scale
    problem.scale = scale
    vis = dense_visibility(problem, p, posed)
    problem.scale = saved
    idx = np.flatnonzero(vis)
    if len(idx) == 0 or len(problem.corr_idx) == 0:
        return np.inf
    r, _, _ = residuals(problem.obs, posed[0][idx], problem.edge_px, problem.occlusion_of(idx))
    data = posed[0][problem.corr_idx] - problem.corr_target
    return float(_huber(np.einsum("ij,ij->i", r, r), problem.robust).mean()
                 + _huber(np.einsum("ij,ij->i", data, data), problem.robust).mean())


def _huber(e2: np.ndarray, robust: float | None) -> np.ndarray:
    """Huber cost of squared residual lengths `e2` m² with threshold `robust` m (the cost
    whose IRLS weights are `DepthProblem._robust_weights`); None: plain squares."""
    if robust is None:
        return e2
    return np.where(e2 < robust ** 2, e2, 2 * robust * np.sqrt(e2) - robust ** 2)


def scale_search(problem: DepthProblem, p: np.ndarray, scale: float, span: float = 0.1,
                 steps: int = 7) -> float:
    """The hand scale minimising `size_cost` at pose p over scale · [1 − span, 1 + span]:
    a grid, then a parabola through the best point and its neighbours. A Gauss-Newton step
    on the scale barely moves it (the data pairs are made at the starting size, and the
    point-to-plane residuals slide along the surface); the cost itself has its minimum at
    the true size (checked at the true pose of 0.9x and 1.1x hands)."""
    grid = np.clip(scale * np.linspace(1 - span, 1 + span, steps), *SCALE_LIMITS)
    return _parabola_minimum(grid, np.array([size_cost(problem, p, s) for s in grid]))


def _gauss_newton_step(problem: DepthProblem, pts: np.ndarray, jac: np.ndarray, idx: np.ndarray,
                       n_model: int, damping: float = 1e-3) -> np.ndarray:
    """A damped Gauss-Newton step (K,) for pool points `idx` at `pts (N,3)` m with Jacobian
    `jac (K,3,N)`: the first `n_model` are visible model points (model -> data, point to
    plane), the rest are `problem`'s data pairs (data -> model, point to point), the two
    directions weighted equally: the first alone shrinks a hand into the silhouette, the
    second alone grows it."""
    k = jac.shape[0]
    balance = np.ones(len(idx))
    balance[n_model:] = 0.3 * n_model / max(len(idx) - n_model, 1)
    r_m, matched, n = residuals(problem.obs, pts[:n_model], problem.edge_px,
                                problem.occlusion_of(idx[:n_model]))
    r = np.concatenate([r_m, pts[n_model:] - problem.corr_target])
    w = problem._robust_weights(r) * balance
    jn = jac.transpose(2, 1, 0)                                       # (N,3,K)
    # H_E per point: n nᵀ where depth matched, diag(1,1,0) on background, I for data
    proj = np.where(matched[:, None, None], n[:, :, None] * n[:, None, :], np.diag([1.0, 1.0, 0.0]))
    proj = np.concatenate([proj, np.broadcast_to(np.eye(3), (len(r) - n_model, 3, 3))])
    hj = proj @ jn                                                    # (N,3,K)
    jw = (jn * w[:, None, None]).reshape(-1, k)
    h = jw.T @ hj.reshape(-1, k)
    g = jw.T @ r.reshape(-1)
    return np.linalg.solve(h + damping * np.diag(np.diag(h) + 1e-12), -g)


def refine_scale(problem: DepthProblem, p: np.ndarray, scale: float, iterations: int = 4):
    """(scale, params) after damped Gauss-Newton on pose + hand scale about the wrist, with
    all visible pool points and PAIRS hand pixels paired with their nearest visible model
    point (`_gauss_newton_step`)."""
    model, pool = problem.model, problem.pool
    vis = dense_visibility(problem, p)
    idx = np.concatenate([np.flatnonzero(vis), problem.corr_idx])
    n_model = int(vis.sum())
    x = np.append(p, scale)
    for _ in range(iterations):
        pose, s = x[:26], x[26]
        x_t, jac = kinematics.skin_points_jacobian_t(model, pose, pool.rest[idx], pool.weights[idx])
        t = pose[:3, None]
        offset = x_t - t
        jac[3:] *= s
        jac = np.concatenate([jac, offset[None]], axis=0)             # (27,3,N)
        x = x + _gauss_newton_step(problem, (t + s * offset).T, jac, idx, n_model)
        x[:26] = dofs.constrain(x[:26])
        x[26] = np.clip(x[26], *SCALE_LIMITS)
    return float(x[26]), x[:26]


DIGIT_LIMITS = (0.85, 1.15)     # a digit's length relative to the (globally scaled) model


def refine_digits(problem: DepthProblem, p: np.ndarray, digit_scale: dict, base: HandModel,
                  base_pool: SurfacePool, iterations: int = 6):
    """(digit_scale, params) after damped Gauss-Newton on the pose and each digit's length
    together, the data pairs and visibility made anew at every iteration (a lengthening
    finger takes up the hand pixels beyond its old tip). `problem`'s model and pool are
    `base` and `base_pool` stretched by `digit_scale`; they are put back.
    A digit's length moves every point on it away from its base (posed), so its Jacobian
    column is share × (x − base) / length. Known limit: the true lengths are a minimum
    (started there they stay), but from 1.0 a noise-free frame's 1.1 index stops at 1.03–1.04
    (the hand pixels beyond a short index's tip are nearer the longer middle finger, and
    pair with it), while a 0.92 little finger comes out 0.90–0.95. Measuring the data pairs
    along the model's normals instead moved the minimum (1.1 -> 1.06)."""
    saved = problem.model, problem.pool
    ds = dict(digit_scale)
    pose = np.array(p, float)
    scale = problem.scale
    for _ in range(iterations):
        model, pool = base.scaled(1.0, ds), base_pool.stretched(base, ds)
        problem.model, problem.pool = model, pool
        vis = dense_visibility(problem, pose, pixels=0)
        idx = np.concatenate([np.flatnonzero(vis), problem.corr_idx])
        n_model = int(vis.sum())
        if n_model == 0:
            break
        a = kinematics.skinning_matrices(model, pose)
        weights = pool.weights[idx]                                   # (N,B)
        x_t, jac = kinematics.skin_points_jacobian_t(model, pose, pool.rest[idx], weights)
        t = pose[:3, None]
        pts_t = t + scale * (x_t - t)                                 # (3,N) camera m
        jac[3:] *= scale
        cols = []
        for digit in dofs.DIGITS:
            bones = dofs.digit_bones(digit)
            head = a[bones[0]] @ np.append(model.bone_rest[bones[0], :3, 3], 1.0)
            foot = t[:, 0] + scale * (head - t[:, 0])
            share = weights[:, bones].sum(1)
            cols.append(share * (pts_t - foot[:, None]) / ds[digit])
        jac = np.concatenate([jac, np.array(cols)], axis=0)           # (31,3,N)
        step = _gauss_newton_step(problem, pts_t.T, jac, idx, n_model)
        pose = dofs.constrain(pose + step[:26])
        for i, digit in enumerate(dofs.DIGITS):
            ds[digit] = float(np.clip(ds[digit] + step[26 + i], *DIGIT_LIMITS))
    problem.model, problem.pool = saved
    return ds, pose


def _parabola_minimum(grid: np.ndarray, cost: np.ndarray) -> float:
    """The minimum of a cost sampled on an even grid: the best point moved to the vertex of
    the parabola through it and its neighbours (kept between them)."""
    i = int(np.argmin(cost))
    if 0 < i < len(grid) - 1 and np.all(np.isfinite(cost[i - 1:i + 2])):
        c0, c1, c2 = cost[i - 1:i + 2]
        curv = c0 - 2 * c1 + c2
        if curv > 0:
            return float(np.clip(grid[i] + 0.5 * (c0 - c2) / curv * (grid[1] - grid[0]),
                                 grid[i - 1], grid[i + 1]))
    return float(grid[i])


def keypoint_scale(model: HandModel, kp: np.ndarray) -> float:
    """Hand scale from given keypoints: wrist-to-MCP spans against the model's."""
    idx = [dofs.KEYPOINT_NAMES.index(n) for n in ("index_mcp", "middle_mcp", "ring_mcp", "little_mcp")]
    seen = np.linalg.norm(kp[idx] - kp[0], axis=1).sum()
    rest = np.linalg.norm(model.keypoint_rest[idx] - model.wrist, axis=1).sum()
    return float(np.clip(seen / rest, *SCALE_LIMITS))
