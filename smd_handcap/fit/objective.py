"""The point-to-tangent-plane objective of §3.2 (eqs. 3–8) for a perspective camera,
as a `solver.Problem` over the 26 pose parameters (plus, optionally, a global hand scale).

For a model point x̂ projecting to pixel (u, v):
- the pixel has hand depth: x' is the observed surface point on that pixel's ray and n its
  unit normal; the residual is r = n (n · (x̂ − x')), the offset to the tangent plane
  (eq. 5, with the camera's rays instead of the paper's pseudo-orthographic projection),
  and H_E = n nᵀ;
- the pixel is background: x_c is the nearest pixel with depth, at x̂'s own depth (no depth
  match, §3.2): r = (x̂ − x_c) with r_z = 0, H_E = diag(1, 1, 0).
E = ½ Σ |r|² (eq. 3), g = Σ Jᵀ r (eq. 9), Hv = Σ Jᵀ H_E J v (eq. 17).

Options beyond the paper (the paper's pure form: `robust=None, data_points=0, edge_px=0`):
- `robust` m: residuals longer than it are down-weighted (Huber, by IRLS weights);
- `edge_px`: a background point within this many pixels of the silhouette is not pulled
  (sensors lose the pixels at depth edges; without it the hand is fitted too small);
- `data_points`: a data -> model term (design notes): hand pixels drawn at every visibility
  pass are paired with the nearest visible model point, which is pulled onto them
  (point-to-point, H_E = I). It makes the model explain all of the data, so a finger
  cannot hide inside the palm's blob.
- `prior` m²/rad²: a finger's flexion is pulled towards the mean of its neighbours'
  (the long fingers move together), weakly while the finger is seen and `hidden_gain`
  times more while the visibility pass finds it hidden, so an occluded finger follows its
  neighbours instead of staying wherever it was lost; `synergy` m²/rad²: the distal joint
  of each digit follows its proximal one (PIP ~ 1.2 MCP, thumb IP ~ 1.5 MCP), with the same gain;
- `occlusion` m: a finger point lying more than this behind the observed surface is taken
  as hidden there (by something the model's own visibility missed) and not pulled;
- `crossing` m²/rad²: a one-sided cost on adjacent fingers abducted past each other
  (beyond `CROSSING_SLACK`), which a real hand cannot do;
- `collision`: ½ w Σ pen² for the thumb's phalanges inside the palm or the fingers (collision.py),
  linearised at each visibility pass;
- `hold` m²/rad² with `hold_pose`: while a visibility pass finds less than `THUMB_HOLD_SEEN`
  of the thumb in sight, ½ w Σ (θ − θ_seen)² over its 4 parameters, θ_seen the pose the
  tracker last saw it in. Hidden behind the back of a hand, nothing else holds the thumb:
  the data cannot, the synergy row lets MCP and IP curl together, and the collision cost
  only keeps it out of the palm. It curled into the palm's shadow within 3 frames (IP 90°,
  MCP 64°) and stayed there for the rest of a matched back-of-hand take (20 % of frames
  under 20 mm; held, 100 %).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..depth.observation import Observation
from ..model import dofs, kinematics
from ..model.collision import NEAR, capsules_of
from ..model.hand_model import HandModel
from .sampling import Sampler, SurfacePool, posed_pool, visible_points


def _prior_rows():
    """(8,26) rows r = θ_f − mean(θ_neighbours) for the MCP and PIP flexion of each long
    finger (neighbours in the hand: index-middle, middle-(index, ring), ...)."""
    fingers = dofs.FINGERS
    rows = []
    for i, f in enumerate(fingers):
        nb = [fingers[j] for j in (i - 1, i + 1) if 0 <= j < len(fingers)]
        for joint in ("mcp_flex", "pip_flex"):
            row = np.zeros(dofs.N_PARAMS)
            row[dofs.PARAM_INDEX[f"{f}_{joint}"]] = 1.0
            for n in nb:
                row[dofs.PARAM_INDEX[f"{n}_{joint}"]] -= 1.0 / len(nb)
            rows.append(row)
    return np.array(rows)


PIP_PER_MCP = 1.2      # a curling finger's PIP leads its MCP (power grasps: MCP ~60°, PIP
                       #   ~80°); 12 takes x 2 seeds: behind 7.8 -> 7.2 mm, tap 2.0 -> 2.5,
                       #   all 5.0 -> 4.9 (the synthetic motions use 0.9-1.2)


THUMB_IP_PER_MCP = 1.5  # a closing thumb's IP leads its MCP too (the IP's range is ~80°, the
                       #   MCP's ~50°; the synthetic grasp closes it at 2.5). At 1.0 the prior
                       #   held a fist's thumb 13-25° too straight: solved from the true pose it
                       #   drifted there (IP 28°, MCP 11°). With the visibility pass at SMD's
                       #   iterate (resample): 12 + 12 takes x 6 seeds 2.72 / 98.9 -> 2.67 /
                       #   99.3 (matched, mean mm / % frames < 20 mm), 3.17 / 97.1 -> 3.07 /
                       #   97.2 (mismatched); that fix alone, 3 seeds: 2.69 / 98.9 -> 2.85 /
                       #   97.3, 3.02 / 97.3 -> 3.02 / 98.6


def _synergy_rows():
    """(5,26) rows r = θ_distal − k θ_proximal per digit (thumb IP − THUMB_IP_PER_MCP · MCP,
    then PIP − PIP_PER_MCP · MCP of each long finger): the two flex together in grasps, and
    without this a digit seen end-on trades one joint for the other (a thumb with MCP 0°,
    IP 90°)."""
    rows = np.zeros((len(dofs.DIGITS), dofs.N_PARAMS))
    for i, d in enumerate(dofs.DIGITS):
        rows[i, dofs.distal_flex(d)] = 1.0
        rows[i, dofs.PARAM_INDEX[f"{d}_mcp_flex"]] = -(THUMB_IP_PER_MCP if d == "thumb" else PIP_PER_MCP)
    return rows


_PRIOR_ROWS = np.concatenate([_prior_rows(), _synergy_rows()])


def _crossing_rows():
    """(3,26) rows abd_f − abd_next for adjacent long fingers (index->middle, ...): > 0 when
    a finger has swung past its neighbour on the little-finger side (abduction > 0 spreads
    towards the little finger), which a real hand cannot do."""
    rows = np.zeros((len(dofs.FINGERS) - 1, dofs.N_PARAMS))
    for i, (f, nxt) in enumerate(zip(dofs.FINGERS, dofs.FINGERS[1:])):
        rows[i, dofs.PARAM_INDEX[f"{f}_mcp_abd"]] = 1.0
        rows[i, dofs.PARAM_INDEX[f"{nxt}_mcp_abd"]] = -1.0
    return rows


_CROSSING_ROWS = _crossing_rows()
# each row's +1 and −1 columns: the rows as two index lookups (evaluate runs every iteration)
_CROSSING_LEFT, _CROSSING_RIGHT = np.argmax(_CROSSING_ROWS, 1), np.argmin(_CROSSING_ROWS, 1)
CROSSING_SLACK = np.deg2rad(3.0)      # rad: fingers may overlap this much before it costs
_THUMB = dofs.digit_params("thumb")
THUMB_HOLD_SEEN = 0.2     # the thumb is out of sight below this share of its points visible
                          #   (a straight thumb seen from the back of the hand: ~0.27)
def residuals(obs: Observation, x: np.ndarray, edge_px: float = 0.0, occlusion=None):
    """Residuals r (...,N,3) m, a flag (...,N) 'matched depth' and the observed unit normals
    (...,N,3) for points `x (...,N,3)` m in camera space (see `residuals_t`)."""
    r, matched, n = residuals_t(obs, np.swapaxes(x, -1, -2), edge_px, occlusion)
    return np.swapaxes(r, -1, -2), matched, np.swapaxes(n, -1, -2)


def residuals_t(obs: Observation, x: np.ndarray, edge_px: float = 0.0, occlusion=None):
    """`residuals` for points laid out component-major, `x (...,3,N)` m: returns r (...,3,N),
    matched (...,N), n (...,3,N). With `occlusion` m (or (N,) m per point), a point lying more than that
    behind the observed surface is taken as hidden in the data (by a nearer part or object
    the model's own visibility missed): residual and normal 0, no pull. The inner loop's form: it
    runs on ~65 points, where a
    NumPy call costs more than its arithmetic, so every step is one plain ufunc or `take`
    on contiguous rows (np.clip, np.sum, np.stack cost several times more)."""
    intr = obs.intr
    w = obs.valid.shape[1]
    z = np.maximum(x[..., 2:3, :], 1e-3)                                  # (...,1,N)
    pix = x[..., :2, :] / z                                              # (...,2,N) (x/z, y/z)
    pix *= obs.focal
    pix += obs.pixel_offset_t                                            # ROI pixel coordinates
    # the pixel a point falls on; as unsigned integers, off the ROI either way fails one test
    ij = np.rint(pix).astype(np.int64)
    inside = ij.view(np.uint64) < obs.size_t
    matched = inside[..., 0, :] & inside[..., 1, :]
    np.minimum(np.maximum(ij, 0, out=ij), obs.size_t_max, out=ij)
    nearest = ij[..., 1, :] * w
    nearest += ij[..., 0, :]
    matched &= obs.valid_flat.take(nearest)
    # the tangent plane of the pixel the point falls on (its surface point and unit normal;
    # a bilinear blend of 4 pixels cost 20 more calls and tracked no better)
    sn = obs.surface_t.take(nearest, axis=-1)                            # (6,...,N)
    if sn.ndim > 2:
        sn = np.moveaxis(sn, 0, -2)                                      # (...,6,N)
    n = sn[..., 3:, :]
    offset = np.add.reduce(n * (x - sn[..., :3, :]), -2, keepdims=True)   # > 0: in front
    if occlusion is not None:                   # a float m, or (N,) m per point
        n *= offset >= -occlusion
    r = n * offset
    # background: the nearest pixel with depth, at the point's own depth (no depth match)
    ray = obs.nearest_ray_t.take(nearest, axis=-1)                       # (2,...,N)
    if ray.ndim > 2:
        ray = np.moveaxis(ray, 0, -2)
    lat = x[..., :2, :] - ray * z
    if edge_px:
        lateral = np.sqrt(np.add.reduce(lat * lat, -2, keepdims=True))
        keep = np.maximum(lateral - (edge_px / intr.fx) * z, 0.0)
        keep /= np.maximum(lateral, 1e-12)
        lat *= keep
    r[..., :2, :] = np.where(matched[..., None, :], r[..., :2, :], lat)
    r[..., 2, :] *= matched
    return r, matched, n


class DepthProblem:
    """One frame's objective over the 26 parameters of dofs.py, for the hand model resized by
    `scale` about the wrist (hand-size calibration, see tracker.py)."""

    def __init__(self, model: HandModel, pool: SurfacePool, sampler: Sampler, obs: Observation,
                 *, scale: float = 1.0, robust: float | None = 0.02,
                 visibility_every: int = 5, edge_px: float = 1.5, data_points: int = 0,
                 data_weight: float = 1.0, seed: int = 0, prior: float = 0.0,
                 hidden_gain: float = 30.0, synergy: float = 0.0, occlusion: float = 0.0,
                 crossing: float = 0.0, collision: float = 0.0, jacobian_every: int = 1,
                 hold: float = 0.0, hold_pose: np.ndarray | None = None):
        self.model, self.pool, self.sampler, self.obs = model, pool, sampler, obs
        self.scale = scale
        self.n_params = dofs.N_PARAMS
        self.robust = robust
        self.visibility_every = visibility_every
        self.edge_px = edge_px
        self.occlusion = occlusion
        # per pool point: the palm is never taken as hidden in the data (a finger in front
        # of it in the data is a finger the model must put there, not an occluder)
        self._occlusion_pool = np.where(pool.part == dofs.BONE_INDEX["palm"], np.inf, occlusion)
        self.data_points = data_points
        self.data_weight = data_weight
        self.rng = np.random.default_rng(seed)
        self.idx = None
        self.last_p = None
        self._visible_at = None                         # (pose, scale, pairs) of the last visibility pass
        self._last_rows = None                          # jacobian_rows at last_p
        # the joint parameters' Jacobian blocks are recomputed on every `jacobian_every`-th
        # evaluation only, in between those of the last full one (a step moves a joint
        # axis by a degree or so; the skinning and the palm's rows are always exact)
        self.jacobian_every = max(1, int(jacobian_every))
        self._full_rows = None
        self._rows_ahead = None         # (pose, its jacobian_rows, model) from a visibility pass
        self._skinned = None            # (pose, skinning matrices, model) last made there
        self._n_evaluations = 0
        self.last_fit = None                           # FitReport of the solved pose, if known
        self.active = None                             # (n,) bool: parameters being solved
        self.prior = prior
        self.hidden_gain = hidden_gain
        self.synergy = synergy
        self.crossing = crossing
        self.collision = collision
        self._capsules = capsules_of(model) if collision else None
        self._collision = None                         # (p0, pen0, d pen/dp) of the last pass
        self._set_prior_weight(self._row_weights(np.zeros(len(dofs.DIGITS), bool)))
        # the thumb held at the pose it was last seen in while it is out of sight (`hold`
        # m²/rad² on each of its parameters, from the visibility passes; None: no pose)
        self.hold, self.hold_pose = hold, hold_pose
        self.hold_weight = np.zeros(self.n_params)              # (26,) this pass's weights
        self.thumb_seen = 1.0                                   # share of the thumb's points seen
        self._hold_on = False                                   # the hold term is on (update_visibility)
        self._set_pairs(np.zeros(0, dtype=np.int64), np.zeros((0, 3)))   # none until visibility
        self._data_pixels = np.flatnonzero(obs.valid_flat)      # hand pixels, flat indices
        self._fit_data = None                                    # fit_report's sample of them

    # -- Problem interface -----------------------------------------------------------------
    def resample(self, iteration: int, p: np.ndarray | None = None) -> None:
        # the visibility pass at the iterate, not at the last pose evaluated: after SMD's
        # divergence guard took a step back, a pass at the rejected pose paired the data with
        # a hand that was not there, the guard fired at every iteration to the pass after
        # (step sizes quartered each time, 4^-6 carried into the next frames)
        p = self.last_p if p is None else p
        if iteration % self.visibility_every == 0 and p is not None and not self._visible_at_pose(p):
            self.update_visibility(p, ahead=True)     # (unless made there already: ~1 ms)
        self.idx = self.sampler.draw()

    def constrain(self, p: np.ndarray) -> np.ndarray:
        return dofs.constrain(p)

    def evaluate(self, p: np.ndarray, v: np.ndarray | None = None):
        # component-major throughout (points as columns, `jac (26,3,N)`): every product
        # below is one BLAS call and no step transposes
        self.last_p = p
        if self.idx is None:
            self.resample(0)
        n_model = len(self.idx)
        packed = self._packed_buffer(n_model)        # rows: this iteration's points, then pairs
        self.pool.packed.take(self.idx, axis=0, out=packed[:n_model])
        self._n_evaluations += 1
        ahead = self._take_rows_ahead(p)
        if (self._n_evaluations - 1) % self.jacobian_every and self._full_rows is not None:
            if ahead is None:
                rows = kinematics.jacobian_rows(self.model, p, self._full_rows)   # lagged fingers
            else:                       # the same rows: this pose's, the fingers' blocks lagged
                rows = ahead
                rows[kinematics.JOINT_ROWS:] = self._full_rows[kinematics.JOINT_ROWS:]
        else:
            rows = self._full_rows = ahead if ahead is not None else kinematics.jacobian_rows(self.model, p)
        self._last_rows = rows                          # the visibility pass reuses its skinning
        x, jac = kinematics.apply_rows(rows, packed.T)              # (3,N), (26,3,N)
        s = self.scale
        if s != 1.0:
            # scaling the hand about the wrist (at t) scales the posed offsets from t
            t = p[:3, None]
            x = t + s * (x - t)
            jac[3:] *= s
        # (contiguous rows: the residuals' two dozen ufuncs run faster on them)
        r_model, matched, n = residuals_t(self.obs, np.ascontiguousarray(x[:, :n_model]), self.edge_px,
                                           self.occlusion_of(self.idx))
        r = np.concatenate([r_model, x[:, n_model:] - self._corr_target_t], axis=1)   # (3,N+M)
        wgt = self._robust_weights(r, axis=0)           # IRLS weights (N+M,), 1 = least squares
        if self.data_weight != 1.0:
            wgt[n_model:] *= self.data_weight
        wr = r * wgt
        value = 0.5 * float(np.vdot(wr, r))
        jflat = jac.reshape(len(jac), -1)                           # (P, 3·(N+M)), (i, n) order
        g = jflat @ wr.reshape(-1)
        hv = None
        if v is not None:
            hjv = (v @ jflat).reshape(3, -1)                        # (3,N+M) J v, then H_E J v
            jm = hjv[:, :n_model]                                   #   in place (pairs: H_E = I)
            along = n * np.add.reduce(n * jm, 0)
            jm[2] *= 0.0                                            # background: H_E = diag(1, 1, 0)
            np.copyto(jm, along, where=matched)                     # depth matched: n nᵀ
            hjv *= wgt
            hv = jflat @ hjv.reshape(-1)
        if self.prior or self.synergy:
            qp = self._prior_q @ p
            value += 0.5 * float(qp @ p)
            g += qp
            if hv is not None:
                hv += self._prior_q @ v
        if self.crossing:
            d = p[_CROSSING_LEFT] - p[_CROSSING_RIGHT] - CROSSING_SLACK     # = _CROSSING_ROWS @ p − slack
            if (d > 0).any():
                d = np.maximum(d, 0.0)
                value += 0.5 * self.crossing * float(d @ d)
                g += self.crossing * (d @ _CROSSING_ROWS)
                if hv is not None:
                    hv += self.crossing * (((_CROSSING_ROWS @ v) * (d > 0)) @ _CROSSING_ROWS)
        if self._collision is not None:
            value += self._collision_terms(p, v, g, hv)
        if self._holding:
            held, held_g = self._hold_cost(p)
            value += held
            g += held_g
            if hv is not None:
                hv += self.hold_weight * v
        if self.active is not None:        # frozen parameters: no gradient, no curvature
            g = np.where(self.active, g, 0.0)
            if hv is not None:
                hv = np.where(self.active, hv, 0.0)
        return value, g, hv

    def values(self, P: np.ndarray) -> np.ndarray:
        if self.idx is None:
            self.resample(0)
        P = np.atleast_2d(P)
        pose = P
        n_model = len(self.idx)
        idx = np.concatenate([self.idx, self.corr_idx])
        x = kinematics.skin_points(self.model, pose, self.pool.rest[idx], self.pool.weights[idx])
        t = pose[:, None, :3]
        x = t + self.scale * (x - t)
        r_model, _, _ = residuals(self.obs, x[:, :n_model], self.edge_px, self.occlusion_of(self.idx))
        r = np.concatenate([r_model, x[:, n_model:] - self.corr_target], axis=1)
        wgt = self._robust_weights(r)
        wgt[:, n_model:] *= self.data_weight
        out = 0.5 * np.sum(np.sum(r * r, -1) * wgt, -1)
        if self.prior or self.synergy:
            rp = pose @ _PRIOR_ROWS.T                        # (M,R)
            out = out + 0.5 * np.sum(self.prior_weight * rp * rp, -1)
        if self.crossing:
            d = np.maximum(pose @ _CROSSING_ROWS.T - CROSSING_SLACK, 0.0)   # (M,3)
            out = out + 0.5 * self.crossing * np.sum(d * d, -1)
        if self._collision is not None:
            p0, pen0, grad = self._collision
            pen = np.maximum(pen0 + (pose - p0) @ grad, 0.0)                # (M,k)
            out = out + 0.5 * self.collision * np.sum(pen * pen, -1)
        if self._holding:
            d = pose - self.hold_pose
            out = out + 0.5 * np.sum(self.hold_weight * d * d, -1)
        return out

    # -- helpers ---------------------------------------------------------------------------
    def _linearise_collision(self, p: np.ndarray, skinning: np.ndarray,
                             rows: np.ndarray | None) -> None:
        """At a visibility pass: the thumb's pairs (collision.py) within NEAR of touching, their
        penetration (k,) m at p and its gradient (26,k); the iterations until the next pass
        use this linear model (p moves little in 5 iterations; a capsule test per iteration
        cost more than the rest of the priors together). `skinning (B,3,4)` at p, and p's
        `jacobian_rows` if already evaluated."""
        caps = self._capsules
        a = kinematics.scaled_skinning(skinning, p[:3], self.scale)
        pen, t, diff, dist = caps.penetration(a, self.scale)                  # (S,C) pairs, flattened
        pen, t, diff, dist = pen.ravel(), t.ravel(), diff.reshape(-1, 3), dist.ravel()
        near = np.flatnonzero(pen > -NEAR)
        if len(near) == 0:
            self._collision = None
            return
        if rows is None:                         # the Jacobian only when a pair is near
            rows = kinematics.jacobian_rows(self.model, p)
        k = len(near)
        _, jac = kinematics.apply_rows(rows, caps.packed_pairs(near, t[near]))
        if self.scale != 1.0:
            jac[3:] *= self.scale
        n = diff[near] / np.maximum(dist[near], 1e-9)[:, None]                # (k,3) capsule -> sphere
        grad = -np.einsum("pik,ki->pk", jac[:, :, :k] - jac[:, :, k:], n)    # d pen / dp (26,k)
        self._collision = (p.copy(), pen[near], grad)

    def _collision_terms(self, p, v, g, hv) -> float:
        """The thumb's collision cost ½ w Σ max(0, pen)² on the linear model of the last
        visibility pass: adds its gradient to g, its Gauss-Newton product to hv (in place)."""
        p0, pen0, grad = self._collision
        pen = pen0 + (p - p0) @ grad
        hit = pen > 0
        if not hit.any():
            return 0.0
        pen, grad = pen[hit], grad[:, hit]
        g += self.collision * (grad @ pen)
        if hv is not None:
            hv += self.collision * (grad @ (v @ grad))
        return 0.5 * self.collision * float(pen @ pen)

    def occlusion_of(self, idx: np.ndarray):
        """Occlusion thresholds (N,) m of pool points `idx` (residuals_t), or None: off."""
        return self._occlusion_pool.take(idx) if self.occlusion else None

    def _row_weights(self, hidden: np.ndarray) -> np.ndarray:
        """(R,) prior row weights for the digits `hidden (5,)` bool (dofs.DIGITS order)."""
        gain = np.where(hidden, self.hidden_gain, 1.0)
        return np.concatenate([self.prior * np.repeat(gain[1:], 2), self.synergy * gain])

    def _set_prior_weight(self, weight: np.ndarray) -> None:
        """(R,) weights of the prior rows; the prior is ½ pᵀ Q p with Q = Rᵀ diag(w) R."""
        self.prior_weight = weight
        self._prior_q = _PRIOR_ROWS.T @ (weight[:, None] * _PRIOR_ROWS)          # (26,26)

    def _set_pairs(self, idx: np.ndarray, target: np.ndarray) -> None:
        """Data -> model pairs: pool indices (M,) and hand pixels' points (M,3) m."""
        self.corr_idx, self.corr_target = idx, target
        self._corr_packed = self.pool.packed.take(idx, axis=0)
        self._corr_target_t = np.ascontiguousarray(target.T)
        self._packed = None

    def _packed_buffer(self, n_model: int) -> np.ndarray:
        """(N+M,4B) packed rows: N for the sample set (filled per iteration), M pairs (fixed
        until the next visibility pass)."""
        if self._packed is None or len(self._packed) != n_model + len(self._corr_packed):
            self._packed = np.empty((n_model + len(self._corr_packed), self.pool.packed.shape[1]))
            self._packed[n_model:] = self._corr_packed
        return self._packed

    def _robust_weights(self, r, axis=-1):
        """IRLS Huber weights min(1, robust / |r|) for residuals `r` whose 3 components lie
        along `axis` (-1: (...,N,3); 0: (3,N), the inner loop's layout)."""
        if self.robust is None:
            return np.ones(np.delete(r.shape, axis))
        return self.robust / np.maximum(np.sqrt(np.add.reduce(r * r, axis)), self.robust)

    def update_visibility(self, p: np.ndarray, skinning: np.ndarray | None = None,
                          posed=None, ahead: bool = False) -> np.ndarray:
        """Visibility pass at `p` (`skinning (B,3,4)` and `posed_pool`'s (points, normals,
        occluders) there if known): sets the sampler's visible points, the data pairs and
        the hidden fingers' prior weights. `ahead`: the next evaluation is at p (SMD's
        iterate), so the pass makes p's Jacobian rows, which that evaluation then reuses."""
        rows = self._last_rows if p is self.last_p else None       # this pose's, if evaluated
        if rows is None and skinning is None and ahead:
            rows = kinematics.jacobian_rows(self.model, p)
            self._rows_ahead = (p, rows, self.model)
        if skinning is None:
            skinning = (kinematics.skinning_from_rows(rows) if rows is not None
                        else kinematics.skinning_matrices(self.model, p))
        pts, nrm, occ = posed if posed is not None else posed_pool(self.model, p, self.pool,
                                                                   self.scale, skinning)
        vis = visible_points(pts, nrm, occ, self.obs.intr)
        self._visible_at = (np.array(p, float), self.scale, self.data_points)
        self.sampler.set_visibility(vis)
        if self.data_points:
            self._pair_data(pts, vis)
        if self.collision:
            self._linearise_collision(p, skinning, rows)
        if self.prior or self.synergy:
            seen = self.pool.digit_share @ vis                  # (5,) share of each digit seen
            hidden = seen < 0.15
            self._set_prior_weight(self._row_weights(hidden))
        self.thumb_seen = float(self.pool.digit_share[0] @ vis)
        if self.hold_pose is not None:
            self.hold_weight[_THUMB] = self.hold if self.thumb_seen < THUMB_HOLD_SEEN else 0.0
        # (read at every evaluation: kept, not recomputed)
        self._hold_on = self.hold_pose is not None and bool(self.hold_weight.any())
        return vis

    def _take_rows_ahead(self, p: np.ndarray) -> np.ndarray | None:
        """p's `jacobian_rows` if the last visibility pass made them for an evaluation at p
        (`update_visibility(ahead=True)`), else None; either way they are used up."""
        ahead, self._rows_ahead = self._rows_ahead, None
        if ahead is not None and ahead[2] is self.model and (ahead[0] is p or np.array_equal(ahead[0], p)):
            return ahead[1]
        return None

    def skinning_at(self, p: np.ndarray) -> np.ndarray:
        """(B,3,4) skinning matrices at p (those of the last `gauss_newton_system` without
        its matrix if made at p: polish.py's last step, then fit_report and the tracker's
        keypoints at its pose)."""
        known = self._skinned
        if known is not None and known[2] is self.model and np.array_equal(known[0], p):
            return known[1]
        return kinematics.skinning_matrices(self.model, p)

    @property
    def _holding(self) -> bool:
        return self._hold_on

    def _hold_cost(self, p: np.ndarray):
        """(value, gradient (26,)) of the hold term ½ Σ w (θ − θ_seen)² at p."""
        d = p - self.hold_pose
        g = self.hold_weight * d
        return 0.5 * float(g @ d), g

    def _visible_at_pose(self, p: np.ndarray) -> bool:
        """The last visibility pass was made at p with the problem's own scale and pair count
        (calibration and polish.py make theirs at another size or with more pairs)."""
        if self._visible_at is None:
            return False
        pose, scale, pairs = self._visible_at
        return scale == self.scale and pairs == self.data_points and np.array_equal(p, pose)

    def _pair_data(self, pts: np.ndarray, vis: np.ndarray) -> None:
        """Draw hand pixels and pair each with its nearest visible model point (ICP-style
        correspondences, refreshed at every visibility pass). Pairing hidden points too was
        measured and tracked worse."""
        pixels = self._data_pixels
        cand = np.flatnonzero(vis)
        if len(pixels) == 0 or len(cand) == 0:
            self._set_pairs(np.zeros(0, dtype=np.int64), np.zeros((0, 3)))
            return
        pick = pixels.take((self.rng.random(self.data_points) * len(pixels)).astype(np.int64))
        target = self.obs.surface_t[:3].take(pick, axis=1).T                  # (M,3)
        c = pts[cand]
        d2 = np.einsum("ij,ij->i", c, c)[None, :] - 2.0 * target @ c.T    # + |target|², same per row
        self._set_pairs(cand[np.argmin(d2, axis=1)], target)

    def gauss_newton_system(self, p: np.ndarray, idx: np.ndarray, point_weight: float = 1.0,
                            pair_weight: float = 1.0, with_matrix: bool = True):
        """(value, g (26,), H (26,26) or None) of this objective at p on a fixed point set:
        pool points `idx (N,)` and the current data pairs, each weighted `point_weight` and
        `pair_weight` (`evaluate` is the case of this iteration's sample set and weights 1),
        with the priors, crossing and collision terms. H is the Gauss-Newton matrix
        Σ w Jᵀ H_E J plus the terms' own, built as AᵀA from whitened rows (one per
        depth-matched point along its normal, two per background point, three per pair);
        the Huber weights are taken at p (IRLS), so `value` is the cost they stand for."""
        n_model = len(idx)
        packed = np.ascontiguousarray(np.concatenate([self.pool.packed.take(idx, axis=0),
                                                      self._corr_packed]).T)   # (4B,N+M)
        if with_matrix:
            rows = self._take_rows_ahead(p)
            rows = kinematics.jacobian_rows(self.model, p) if rows is None else rows
            x, jac = kinematics.apply_rows(rows, packed)
        else:                              # the points alone: skinning, no Jacobian rows
            a = kinematics.skinning_matrices(self.model, p)                    # (B,3,4)
            self._skinned = (np.array(p, float), a, self.model)
            x, jac = a.transpose(1, 0, 2).reshape(3, -1) @ packed, None        # (3,N+M)
        if self.scale != 1.0:
            t = p[:3, None]
            x = t + self.scale * (x - t)
            if jac is not None:
                jac[3:] *= self.scale
        r_model, matched, n = residuals_t(self.obs, np.ascontiguousarray(x[:, :n_model]), self.edge_px,
                                           self.occlusion_of(idx))
        r = np.concatenate([r_model, x[:, n_model:] - self._corr_target_t], axis=1)
        wgt = self._robust_weights(r, axis=0)
        wgt[:n_model] *= point_weight
        wgt[n_model:] *= pair_weight * self.data_weight
        value = 0.5 * float(np.vdot(r * wgt, r))
        qp = self._prior_q @ p if (self.prior or self.synergy) else None
        if qp is not None:
            value += 0.5 * float(qp @ p)
        cross = _CROSSING_ROWS @ p - CROSSING_SLACK if self.crossing else np.zeros(0)
        on = cross > 0
        value += 0.5 * self.crossing * float(cross[on] @ cross[on])
        hit = pen = None
        if self._collision is not None:
            p0, pen0, grad = self._collision
            pen = pen0 + (p - p0) @ grad
            hit = pen > 0
            value += 0.5 * self.collision * float(pen[hit] @ pen[hit])
        if self._holding:
            held, held_g = self._hold_cost(p)
            value += held
        if not with_matrix:
            return value, None, None
        g = jac.reshape(len(jac), -1) @ (r * wgt).reshape(-1)
        root = np.sqrt(wgt)
        jm = jac[:, :, :n_model]
        rows = np.concatenate([np.einsum("pin,in->pn", jm, n) * (root[:n_model] * matched),
                               (jm[:, :2] * (root[:n_model] * ~matched)).reshape(len(jac), -1),
                               (jac[:, :, n_model:] * root[n_model:]).reshape(len(jac), -1)], axis=1)
        h = rows @ rows.T
        if qp is not None:
            g += qp
            h += self._prior_q
        if on.any():
            c = _CROSSING_ROWS[on]
            g += self.crossing * (cross[on] @ c)
            h += self.crossing * (c.T @ c)
        if hit is not None and hit.any():
            grad = self._collision[2][:, hit]
            g += self.collision * (grad @ pen[hit])
            h += self.collision * (grad @ grad.T)
        if self._holding:
            g += held_g
            h += np.diag(self.hold_weight)
        if self.active is not None:        # frozen parameters: no gradient, no coupling
            g = np.where(self.active, g, 0.0)
            h = h * np.outer(self.active, self.active)
        return value, g, h

    def gn_diagonal(self, p: np.ndarray) -> np.ndarray:
        """(26,) diagonal of the Gauss-Newton matrix Σ Jᵀ H_E J over one iteration's worth of
        points, averaged over every visible pool point (deterministic): the curvature that
        sets sensible first step sizes (a ≈ 1 / curvature)."""
        vis = self.update_visibility(p)
        idx = np.flatnonzero(vis)
        if len(idx) == 0:
            return np.ones(self.n_params)
        x_t, jac = kinematics.skin_points_jacobian_t(self.model, p, self.pool.rest[idx], self.pool.weights[idx])
        if self.scale != 1.0:
            jac[3:] *= self.scale
            x_t = p[:3, None] + self.scale * (x_t - p[:3, None])
        _, matched, n = residuals(self.obs, x_t.T, self.edge_px, self.occlusion_of(idx))
        jn = jac.transpose(2, 1, 0)                                  # (N,3,26)
        along = np.einsum("ni,nip->np", n, jn) ** 2                  # |nᵀ J_k|² where matched
        lateral = jn[:, 0] ** 2 + jn[:, 1] ** 2                      # background: x, y only
        per_point = np.where(matched[:, None], along, lateral).mean(0)
        n_iter = self.sampler.n_points + self.data_points
        diag = n_iter * per_point
        if self.prior or self.synergy:
            diag = diag + np.sum(self.prior_weight[:, None] * _PRIOR_ROWS ** 2, 0)
        return diag + self.crossing * np.sum(_CROSSING_ROWS ** 2, 0) + self.hold_weight

    def fit_report(self, p: np.ndarray) -> "FitReport":
        """How well the pose explains the frame, both ways (model -> data, data -> model)."""
        pts, nrm, occ = posed_pool(self.model, p, self.pool, self.scale, self.skinning_at(p))
        vis = visible_points(pts, nrm, occ, self.obs.intr)
        if not vis.any():
            return FitReport(np.inf, 0.0, 0.0)
        seen = pts[vis]
        r, matched, _ = residuals_t(self.obs, np.ascontiguousarray(seen.T), self.edge_px,
                                    self.occlusion_of(np.flatnonzero(vis)))
        rms = float(np.sqrt(np.vdot(r, r) / len(seen)))
        # share of (a fixed sample of) hand pixels within 1 cm of the visible model surface
        pixels = self._data_pixels
        if len(pixels):
            if self._fit_data is None:
                step = max(1, len(pixels) // 300)
                self._fit_data = self.obs.surface_t[:3].take(pixels[::step], axis=1).T
            tree = cKDTree(seen, balanced_tree=False, compact_nodes=False)
            dist, _ = tree.query(self._fit_data, distance_upper_bound=0.01)
            explained = float(np.mean(np.isfinite(dist)))
        else:
            explained = 0.0
        return FitReport(rms, float(matched.mean()), explained)


class FitReport(tuple):
    """(rms m of model -> data residuals, coverage: share of visible model points on hand
    pixels, explained: share of hand pixels within 1 cm of the model)."""
    def __new__(cls, rms, coverage, explained):
        return super().__new__(cls, (rms, coverage, explained))

    rms = property(lambda self: self[0])
    coverage = property(lambda self: self[1])
    explained = property(lambda self: self[2])

    @property
    def badness(self) -> float:
        """One number to compare fits of a frame: rms over both shares (lower is better)."""
        return self.rms / max(self.coverage * self.explained, 1e-3)
