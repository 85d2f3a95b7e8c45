"""Hand-size calibration: how well a hand of a given size explains a frame, and the size
that explains it best.

The person is not the model: the tracker scales the model about the wrist by one global
factor (`Tracker.scale`), voted on over the first clearly tracked frames. A vote fits pose
and size together by Gauss-Newton (`fit_size`), then compares the sizes just around that one
with the pose fitted anew at each (`size_profile`). With given keypoints the size comes from
their wrist-to-MCP spans instead (`keypoint_scale`).

Why not a search over the size at the tracked pose: that pose was fitted at the current
size, so the search found the current size again (its fingers curled a little more to make
up the length). And the size cost is taken with care for two biases it had (`size_cost`).
"""
from __future__ import annotations

import numpy as np

from ..model import dofs, kinematics
from ..model.hand_model import HandModel
from ..model.shape import Shape
from .objective import DepthProblem, residuals
from .sampling import SurfacePool, posed_pool

SCALE_LIMITS = (0.8, 1.25)      # hand size relative to the model


PAIRS = 300                     # hand pixels paired with the model for a size estimate
WRIST_ZONE = 0.02               # m: model points and hand pixels this near the wrist plane do not
                                #   count for the size (the segmentation cuts the forearm off at
                                #   the tracked wrist, so there the data follow the model)
_MIDDLE_MCP = dofs.KEYPOINT_NAMES.index("middle_mcp")


def dense_visibility(problem: DepthProblem, p: np.ndarray, posed=None, pixels=None,
                     pairs: int = PAIRS, ahead: bool = False) -> np.ndarray:
    """The visibility pass at p (`posed`: posed_pool's arrays there, if known) with `pairs`
    data pairs instead of the tracker's few (a deterministic estimate on all of them: the
    size votes here, polish.py's finish); returns the visible pool points (P,) bool.
    `pixels`: a seed for drawing the paired hand pixels (the same for every call with it),
    else the problem's own draws. `ahead`: as `DepthProblem.update_visibility`'s."""
    saved = problem.data_points, problem.rng
    problem.data_points = pairs
    if pixels is not None:
        problem.rng = np.random.default_rng(pixels)
    vis = problem.update_visibility(p, posed=posed, ahead=ahead)
    problem.data_points, problem.rng = saved
    return vis


def _size_set(problem: DepthProblem, p: np.ndarray, scale: float):
    """What a size is judged on at pose p for a hand of `scale` (left set on the problem,
    with its visibility, data pairs and `problem.scale`): (posed_pool's arrays, the visible
    pool points (N,) and pair normals (M,3), unit, of the pairs kept). The pairs are drawn
    from the same hand pixels for every size and pose compared; neither pool points nor
    pixels within WRIST_ZONE of the wrist plane count."""
    posed = posed_pool(problem.model, p, problem.pool, scale)
    problem.scale = scale
    vis = dense_visibility(problem, p, posed, pixels=0)
    kp = kinematics.keypoints(problem.model, p)
    wrist = kp[0]
    forward = kp[_MIDDLE_MCP] - wrist                     # the wrist keypoint does not scale
    forward /= np.linalg.norm(forward)
    idx = np.flatnonzero(vis)
    idx = idx[(posed[0][idx] - wrist) @ forward > WRIST_ZONE]
    keep = (problem.corr_target - wrist) @ forward > WRIST_ZONE
    problem._set_pairs(problem.corr_idx[keep], problem.corr_target[keep])
    normals = posed[1][problem.corr_idx]
    normals = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    return posed, idx, normals


def size_cost(problem: DepthProblem, p: np.ndarray, scale: float) -> float:
    """How badly a hand of `scale` at pose p explains the frame, both ways: the mean robust
    squared residual of the visible model points (model -> data) plus that of PAIRS hand
    pixels from their nearest visible model point's tangent plane (data -> model), m².
    Measured to the plane, not to the point: the distance to the nearest of the pool's
    sparse points has a floor that grows with the hand (its points spread out), and was
    most of the cost; to the plane the true size costs least. Leaves `problem.scale` as it was."""
    saved = problem.scale
    posed, idx, normals = _size_set(problem, p, scale)
    problem.scale = saved
    if len(idx) == 0 or len(problem.corr_idx) == 0:
        return np.inf
    r, _, _ = residuals(problem.obs, posed[0][idx], problem.settings.edge_px, problem.occlusion_of(idx))
    gap = np.einsum("ij,ij->i", posed[0][problem.corr_idx] - problem.corr_target, normals)
    return float(_huber(np.einsum("ij,ij->i", r, r), problem.settings.robust).mean()
                 + _huber(gap * gap, problem.settings.robust).mean())


def _huber(e2: np.ndarray, robust: float | None) -> np.ndarray:
    """Huber cost of squared residual lengths `e2` m² with threshold `robust` m (the cost
    whose IRLS weights are `DepthProblem._robust_weights`); None: plain squares."""
    if robust is None:
        return e2
    return np.where(e2 < robust ** 2, e2, 2 * robust * np.sqrt(e2) - robust ** 2)


def _gauss_newton_step(problem: DepthProblem, pts: np.ndarray, jac: np.ndarray, idx: np.ndarray,
                       n_model: int, balance: float = 0.3, pair_normals: np.ndarray | None = None,
                       damping: float = 1e-3) -> np.ndarray:
    """A damped Gauss-Newton step (K,) for pool points `idx` at `pts (N,3)` m with Jacobian
    `jac (K,3,N)`: the first `n_model` are visible model points (model -> data, point to
    plane), the rest are `problem`'s data pairs (data -> model: point to point, or to the
    model's tangent plane with `pair_normals (M,3)`), weighing `balance` times as much as the
    model points together: the first alone shrinks a hand into the silhouette, the second
    alone grows it."""
    k = jac.shape[0]
    weight = np.ones(len(idx))
    weight[n_model:] = balance * n_model / max(len(idx) - n_model, 1)
    r_m, matched, n = residuals(problem.obs, pts[:n_model], problem.settings.edge_px,
                                problem.occlusion_of(idx[:n_model]))
    r = np.concatenate([r_m, pts[n_model:] - problem.corr_target])
    w = problem._robust_weights(r) * weight
    jn = jac.transpose(2, 1, 0)                                       # (N,3,K)
    # H_E per point: n nᵀ where depth matched, diag(1,1,0) on background, I (or the model's
    # n nᵀ) for data
    proj = np.where(matched[:, None, None], n[:, :, None] * n[:, None, :], np.diag([1.0, 1.0, 0.0]))
    if pair_normals is None:
        pair_proj = np.broadcast_to(np.eye(3), (len(r) - n_model, 3, 3))
    else:
        pair_proj = pair_normals[:, :, None] * pair_normals[:, None, :]
        r[n_model:] = np.einsum("mij,mj->mi", pair_proj, r[n_model:])
    proj = np.concatenate([proj, pair_proj])
    hj = proj @ jn                                                    # (N,3,K)
    jw = (jn * w[:, None, None]).reshape(-1, k)
    h = jw.T @ hj.reshape(-1, k)
    g = jw.T @ r.reshape(-1)
    return np.linalg.solve(h + damping * np.diag(np.diag(h) + 1e-12), -g)


def fit_size(problem: DepthProblem, p: np.ndarray, scale: float, iterations: int = 6,
             fit_scale: bool = True):
    """(scale, params) after damped Gauss-Newton on the pose and (`fit_scale`) the hand's
    scale about the wrist on `size_cost`'s terms, the visibility and data pairs made anew at
    every iteration (`_size_set`): a hand grown at a fixed pairing only stretches onto the
    pixels it was paired with. Leaves `problem.scale` as it was."""
    model, pool = problem.model, problem.pool
    saved = problem.scale
    x, s = np.array(p, float), float(scale)
    for _ in range(iterations):
        _, idx, normals = _size_set(problem, x, s)
        n_model = len(idx)
        if n_model == 0:
            break
        idx = np.concatenate([idx, problem.corr_idx])
        x_t, jac = kinematics.skin_points_jacobian_t(model, x, pool.rest[idx], pool.weights[idx])
        t = x[:3, None]
        offset = x_t - t                                              # (3,N) about the wrist
        jac[3:] *= s
        if fit_scale:
            jac = np.concatenate([jac, offset[None]], axis=0)         # (27,3,N)
        step = _gauss_newton_step(problem, (t + s * offset).T, jac, idx, n_model, balance=1.0,
                                  pair_normals=normals, damping=1e-2)
        x = dofs.constrain(x + step[:26])
        if fit_scale:
            s = float(np.clip(s + step[26], *SCALE_LIMITS))
    problem.scale = saved
    return s, x


def size_profile(problem: DepthProblem, p: np.ndarray, scale: float, span: float = 0.03,
                 iterations: int = 3):
    """(scale, params): the best of scale · (1 − span, 1, 1 + span), each with the pose
    fitted at that size (`fit_size`, the size held), moved to the vertex of the parabola
    through their `size_cost`s. Gauss-Newton on pose and size together stops short
    of the size; this profile does not."""
    grid = np.clip(scale * np.array([1 - span, 1.0, 1 + span]), *SCALE_LIMITS)
    fits = [fit_size(problem, p, s, iterations, fit_scale=False)[1] for s in grid]
    cost = np.array([size_cost(problem, q, s) for q, s in zip(fits, grid)])
    return _parabola_minimum(grid, cost), fits[int(np.argmin(cost))]


def best_size(problem: DepthProblem, p: np.ndarray, scale: float):
    """(scale, params): pose and size fitted together from `scale` (`fit_size`), then the
    sizes around that one compared with the pose fitted anew at each (`size_profile`)."""
    s, q = fit_size(problem, p, scale)
    return size_profile(problem, q, s)


DIGIT_LIMITS = (0.85, 1.15)     # a digit's length relative to the (globally scaled) model


def refine_digits(problem: DepthProblem, p: np.ndarray, digit_scale: dict, base: HandModel,
                  base_pool: SurfacePool, iterations: int = 6, shape: Shape | None = None):
    """(digit_scale, params) after damped Gauss-Newton on the pose and each digit's length
    together, the data pairs and visibility made anew at every iteration (a lengthening
    finger takes up the hand pixels beyond its old tip). `problem`'s model and pool are
    `base` and `base_pool` (reshaped by `shape`, model/shape.py) stretched by `digit_scale`;
    they are put back.
    A digit's length moves every point on it away from its base (posed), so its Jacobian
    column is share × (x − base) / length. Known limit: a digit longer than the model's
    stops short where a longer neighbour takes its tip's pixels (docs/tuning.md)."""
    saved = problem.model, problem.pool
    ds = dict(digit_scale)
    pose = np.array(p, float)
    scale = problem.scale
    for _ in range(iterations):
        model, pool = base.scaled(1.0, ds, shape), base_pool.stretched(base, ds, shape)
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
