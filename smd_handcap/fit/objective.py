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

Options beyond the paper (`ObjectiveSettings`; `ObjectiveSettings.paper()` is the pure form):
- `robust` m: residuals longer than it are down-weighted (Huber, by IRLS weights);
- `edge_px`: a background point within this many pixels of the silhouette is not pulled
  (sensors lose the pixels at depth edges; without it the hand is fitted too small);
- `data_points`: a data -> model term (design notes): hand pixels drawn at every visibility
  pass are paired with the nearest visible model point, which is pulled onto them
  (point-to-point, H_E = I). It makes the model explain all of the data, so a finger
  cannot hide inside the palm's blob;
- `occlusion` m: a finger point lying more than this behind the observed surface is taken
  as hidden there (by something the model's own visibility missed) and not pulled;
- `background_front` m: a point on background more than this nearer the camera than the
  nearest pixel with depth is pulled back in depth too (to that depth less the margin;
  H_E = diag(1, 1, 1) there): with r_z = 0 a digit that overhangs the data's tip curls
  towards the camera, foreshortened into the silhouette at no cost (real SR305 thumbs);
- the energy terms beside the data term, one per file in fit/terms/ (prior and synergy,
  crossing, collision, thumb hold), summed here through one interface (`terms.Term`).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..depth.observation import Observation
from ..model import dofs, kinematics
from ..model.hand_model import HandModel
from .sampling import Sampler, SurfacePool, posed_pool, visible_points
from .settings import ObjectiveSettings
from .terms import StartHoldTerm, make_terms


def residuals(obs: Observation, x: np.ndarray, edge_px: float = 0.0, occlusion=None, front=None):
    """Residuals r (...,N,3) m, a flag (...,N) 'matched depth' and the observed unit normals
    (...,N,3) for points `x (...,N,3)` m in camera space (see `residuals_t`)."""
    r, matched, n = residuals_t(obs, np.swapaxes(x, -1, -2), edge_px, occlusion, front)
    return np.swapaxes(r, -1, -2), matched, np.swapaxes(n, -1, -2)


def residuals_t(obs: Observation, x: np.ndarray, edge_px: float = 0.0, occlusion=None, front=None):
    """`residuals` for points laid out component-major, `x (...,3,N)` m: returns r (...,3,N),
    matched (...,N), n (...,3,N). With `front` m, a background point more than that nearer
    the camera than the nearest pixel with depth gets r_z back to that depth less `front`
    (else r_z = 0, §3.2). With `occlusion` m (or (N,) m per point), a point lying more than that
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
    if front is None:
        r[..., 2, :] *= matched
    else:
        # (a digit overhanging the data folds towards the camera where r_z = 0 costs nothing)
        ahead = np.minimum(x[..., 2, :] - sn[..., 2, :] + front, 0.0)
        r[..., 2, :] = np.where(matched, r[..., 2, :], ahead)
    return r, matched, n


class DepthProblem:
    """One frame's objective over the 26 parameters of dofs.py, for the hand model resized by
    `scale` about the wrist (hand-size calibration, see tracker.py)."""

    def __init__(self, model: HandModel, pool: SurfacePool, sampler: Sampler, obs: Observation,
                 settings: ObjectiveSettings | None = None, *, scale: float = 1.0, seed: int = 0,
                 hold_pose: np.ndarray | None = None, start_keypoints: np.ndarray | None = None):
        """`settings`: the objective's (default ObjectiveSettings()); `hold_pose` (26,): the pose
        the thumb was last seen in (terms/thumb_hold.py), None: nothing to hold;
        `start_keypoints` (21,3) m: a start frame's given joints, held near (terms/start_hold.py)."""
        self.model, self.pool, self.sampler, self.obs = model, pool, sampler, obs
        self.settings = s = settings or ObjectiveSettings()
        self.scale = scale
        self.n_params = dofs.N_PARAMS
        # per pool point: the palm is never taken as hidden in the data (a finger in front
        # of it in the data is a finger the model must put there, not an occluder)
        self._occlusion_pool = np.where(pool.part == dofs.BONE_INDEX["palm"], np.inf, s.occlusion)
        self.data_points = s.data_points        # pairs per visibility pass (calibration asks for more)
        self.rng = np.random.default_rng(seed)
        self.idx = None
        self.last_p = None
        self._visible_at = None                         # (pose, scale, pairs) of the last visibility pass
        self._last_rows = None                          # jacobian_rows at last_p
        # the joint parameters' Jacobian blocks are recomputed on every `jacobian_every`-th
        # evaluation only, in between those of the last full one (a step moves a joint
        # axis by a degree or so; the skinning and the palm's rows are always exact)
        self.jacobian_every = max(1, int(s.jacobian_every))
        self._full_rows = None
        self._rows_ahead = None         # (pose, its jacobian_rows, model) from a visibility pass
        self._skinned = None            # (pose, skinning matrices, model) last made there
        self._n_evaluations = 0
        self.last_fit = None                           # FitReport of the solved pose, if known
        self.active = None                             # (n,) bool: parameters being solved
        self.terms = make_terms(s, model)              # summed in this order
        self.prior, self.crossing, self.collision, self.hold = self.terms
        self.hold.pose = hold_pose
        if start_keypoints is not None and s.start_hold > 0:
            self.terms.append(StartHoldTerm(s.start_hold, s.start_slack, model, start_keypoints))
        self.thumb_seen = 1.0                                   # share of the thumb's points seen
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
        if iteration % self.settings.visibility_every == 0 and p is not None and not self._visible_at_pose(p):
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
        r_model, matched, n = residuals_t(self.obs, np.ascontiguousarray(x[:, :n_model]),
                                           self.settings.edge_px, self.occlusion_of(self.idx),
                                           self.settings.background_front)
        r = np.concatenate([r_model, x[:, n_model:] - self._corr_target_t], axis=1)   # (3,N+M)
        wgt = self._robust_weights(r, axis=0)           # IRLS weights (N+M,), 1 = least squares
        if self.settings.data_weight != 1.0:
            wgt[n_model:] *= self.settings.data_weight
        wr = r * wgt
        value = 0.5 * float(np.vdot(wr, r))
        jflat = jac.reshape(len(jac), -1)                           # (P, 3·(N+M)), (i, n) order
        g = jflat @ wr.reshape(-1)
        hv = None
        if v is not None:
            hjv = (v @ jflat).reshape(3, -1)                        # (3,N+M) J v, then H_E J v
            jm = hjv[:, :n_model]                                   #   in place (pairs: H_E = I)
            along = n * np.add.reduce(n * jm, 0)
            jm[2] *= r_model[2] != 0.0                              # background: H_E = diag(1, 1, 0 or 1)
            np.copyto(jm, along, where=matched)                     # depth matched: n nᵀ
            hjv *= wgt
            hv = jflat @ hjv.reshape(-1)
        for term in self.terms:
            if term.on:
                value += term.add_to(p, v, g, hv)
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
        r_model, _, _ = residuals(self.obs, x[:, :n_model], self.settings.edge_px, self.occlusion_of(self.idx),
                                  self.settings.background_front)
        r = np.concatenate([r_model, x[:, n_model:] - self.corr_target], axis=1)
        wgt = self._robust_weights(r)
        wgt[:, n_model:] *= self.settings.data_weight
        out = 0.5 * np.sum(np.sum(r * r, -1) * wgt, -1)
        for term in self.terms:
            if term.on:
                out = out + term.values(pose)
        return out

    # -- helpers ---------------------------------------------------------------------------
    def occlusion_of(self, idx: np.ndarray):
        """Occlusion thresholds (N,) m of pool points `idx` (residuals_t), or None: off."""
        return self._occlusion_pool.take(idx) if self.settings.occlusion else None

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
        robust = self.settings.robust
        if robust is None:
            return np.ones(np.delete(r.shape, axis))
        return robust / np.maximum(np.sqrt(np.add.reduce(r * r, axis)), robust)

    def update_visibility(self, p: np.ndarray, skinning: np.ndarray | None = None,
                          posed=None, ahead: bool = False) -> np.ndarray:
        """Visibility pass at `p` (`skinning (B,3,4)` and `posed_pool`'s (points, normals,
        occluders) there if known): sets the sampler's visible points, the data pairs and
        the terms' state (terms.Term.update). `ahead`: the next evaluation is at p (SMD's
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
        self.thumb_seen = float(self.pool.digit_share[0] @ vis)
        for term in self.terms:
            term.update(self, p, vis, skinning, rows)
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
        depth-matched point along its normal, two per background point (three where `background_front`
        pulls it back in depth), three per pair);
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
        r_model, matched, n = residuals_t(self.obs, np.ascontiguousarray(x[:, :n_model]),
                                           self.settings.edge_px, self.occlusion_of(idx),
                                           self.settings.background_front)
        r = np.concatenate([r_model, x[:, n_model:] - self._corr_target_t], axis=1)
        wgt = self._robust_weights(r, axis=0)
        wgt[:n_model] *= point_weight
        wgt[n_model:] *= pair_weight * self.settings.data_weight
        value = 0.5 * float(np.vdot(r * wgt, r))
        blocks = [term.system(p, with_matrix) for term in self.terms if term.on]
        for block in blocks:
            value += block[0]
        if not with_matrix:
            return value, None, None
        g = jac.reshape(len(jac), -1) @ (r * wgt).reshape(-1)
        root = np.sqrt(wgt)
        jm = jac[:, :, :n_model]
        rows = np.concatenate([np.einsum("pin,in->pn", jm, n) * (root[:n_model] * matched),
                               (jm[:, :2] * (root[:n_model] * ~matched)).reshape(len(jac), -1),
                               jm[:, 2] * (root[:n_model] * (~matched & (r_model[2] != 0.0))),
                               (jac[:, :, n_model:] * root[n_model:]).reshape(len(jac), -1)], axis=1)
        h = rows @ rows.T
        for _, term_g, term_h in blocks:
            if term_g is not None:
                g += term_g
                h += term_h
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
        _, matched, n = residuals(self.obs, x_t.T, self.settings.edge_px, self.occlusion_of(idx))
        jn = jac.transpose(2, 1, 0)                                  # (N,3,26)
        along = np.einsum("ni,nip->np", n, jn) ** 2                  # |nᵀ J_k|² where matched
        lateral = jn[:, 0] ** 2 + jn[:, 1] ** 2                      # background: x, y only
        per_point = np.where(matched[:, None], along, lateral).mean(0)
        n_iter = self.sampler.n_points + self.data_points
        diag = n_iter * per_point
        for term in self.terms:
            extra = term.diagonal() if term.on else None
            if extra is not None:
                diag = diag + extra
        return diag

    def fit_report(self, p: np.ndarray) -> "FitReport":
        """How well the pose explains the frame, both ways (model -> data, data -> model)."""
        pts, nrm, occ = posed_pool(self.model, p, self.pool, self.scale, self.skinning_at(p))
        vis = visible_points(pts, nrm, occ, self.obs.intr)
        if not vis.any():
            return FitReport(np.inf, 0.0, 0.0)
        seen = pts[vis]
        # the paper's residual (no `background_front` pull: it steers the solve; the lost
        # and doubt gates, and the search's comparisons, were set on this one)
        r, matched, _ = residuals_t(self.obs, np.ascontiguousarray(seen.T), self.settings.edge_px,
                                    self.occlusion_of(np.flatnonzero(vis)))
        rms = float(np.sqrt(np.vdot(r, r) / len(seen)))
        # on the hand: on a hand pixel, or off the silhouette by less than coverage_px (the
        # residual past edge_px is what is left of the lateral distance off it)
        slack = max(self.settings.coverage_px - self.settings.edge_px, 0.0) / self.obs.intr.fx
        off = np.sqrt(r[0] * r[0] + r[1] * r[1]) > slack * seen[:, 2]
        on_hand = matched | ~off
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
        return FitReport(rms, float(on_hand.mean()), explained)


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
