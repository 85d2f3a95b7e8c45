"""Stochastic sub-sampling of model surface points (§3.4) and the visibility pass.

A *pool* of surface points is drawn once per model (area-uniform on each part's triangles,
each point = rest position, blended skin weights, rest normal). Every iteration draws the
45 points of the paper from it — 2 per phalanx, 15 on the palm — among the points the last
visibility pass found visible; a hidden part's quota goes to random visible points of other
parts (Fig. 6). The visibility pass (every 5 iterations) skins the pool, keeps a low-
resolution z-buffer of it and marks points that face the camera and lie on top.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
import scipy.sparse

from ..depth.camera import Intrinsics
from ..model import dofs, kinematics
from ..model.hand_model import HandModel, stretch_digit_points
from ..model.shape import Shape, shaped_bones, shaped_points

# Visibility (z-buffer of occluder points), at the tracking resolution (<= 320 px wide):
VIS_CELL = 3                  # px per z-buffer cell (about 5 mm at 0.45 m)
VIS_TOLERANCE = 0.008         # m: this far behind the nearest surface still counts as seen
OCCLUDER_SPACING = 0.006      # m between occluder points, about a cell: few holes


@dataclass(frozen=True)
class SurfacePool:
    """Candidate sample points on the skin, grouped by part (bone)."""
    rest: np.ndarray          # (P,3) rest positions, rig space, m
    weights: np.ndarray       # (P,B) blended skin weights
    normals: np.ndarray       # (P,3) rest outward normals, rig space
    part: np.ndarray          # (P,) bone index of the part the point belongs to
    packed: np.ndarray = None  # (P,4B) rest position and weights packed for the inner loop
                               # (kinematics.pack_points, transposed: one row per point)
    packed_posing: object = None  # (2P+Q,4B) sparse: `packed`, the same for the normals
                                  # (w = 0: rotation only), then the Q occluders; a point
                                  # has 2-3 bones, not B
    n_occluders: int = 0      # Q: evenly spaced skin points that z-buffer the visibility pass
    occluder_rest: np.ndarray = None     # (Q,3) their rest positions, rig space, m
    occluder_weights: np.ndarray = None  # (Q,B) their skin weights

    def stretched(self, model: HandModel, digit_scale: dict, shape: Shape | None = None) -> "SurfacePool":
        """The same points on `model.scaled(1, digit_scale, shape)` (model: the one this pool
        was made from): positions moved with the skin, normals kept (a digit is stretched
        evenly about its base, which turns no normal; a shape's ±25 % turns them little, and
        visibility reads only which way they face)."""
        rest, occ = self.rest, self.occluder_rest
        if shape is not None and not shape.is_identity:
            rest = shaped_points(model, shape, rest, self.weights)
            occ = shaped_points(model, shape, occ, self.occluder_weights)
            bones, length, kps = shaped_bones(model, shape)
            model = replace(model, bone_rest=bones, bone_length=length, keypoint_rest=kps)   # the digits' bases
        rest = stretch_digit_points(model, digit_scale, rest, self.weights)
        occ = stretch_digit_points(model, digit_scale, occ, self.occluder_weights)
        out = replace(self, rest=rest, packed=_pack(rest, self.weights, 1.0), occluder_rest=occ,
                      packed_posing=self._posing_layout.matrix(rest, occ))
        for same in ("digit_share", "_posing_layout"):      # parts and weights are unchanged
            out.__dict__[same] = getattr(self, same)
        return out

    @cached_property
    def _posing_layout(self) -> "_PosingLayout":
        return _PosingLayout(self.weights, self.normals, self.occluder_weights)

    @cached_property
    def digit_share(self) -> np.ndarray:
        """(5,P) rows averaging a per-point mask over each digit's points (dofs.DIGITS order)."""
        masks = np.array([np.isin(self.part, dofs.digit_bones(d)) for d in dofs.DIGITS], float)
        return masks / masks.sum(1, keepdims=True)


def make_pool(model: HandModel, per_part: int = 120, seed: int = 0) -> SurfacePool:
    """`per_part` area-uniform points on each part's triangles (the part = dominant bone)."""
    rng = np.random.default_rng(seed)
    v, t = model.vertices, model.triangles
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    cross = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    normal = cross / np.maximum(2 * area[:, None], 1e-15)
    tri_part = model.triangle_part()
    dense = model.dense_weights()
    tris, parts = [], []
    for part in range(model.n_bones):
        idx = np.flatnonzero(tri_part == part)
        if len(idx) == 0:
            continue
        n = per_part * (3 if part == 0 else 1)            # the palm is large: more candidates
        cum = np.cumsum(area[idx])
        tris.append(idx[np.searchsorted(cum, rng.uniform(0, cum[-1], n))])
        parts.append(np.full(n, part))
    tri = np.concatenate(tris)
    r1, r2 = rng.uniform(size=(2, len(tri)))
    s1 = np.sqrt(r1)
    bary = np.stack([1 - s1, s1 * (1 - r2), s1 * r2], 1)      # uniform on the triangle
    verts = t[tri]                                             # (P,3)
    rest = np.einsum("pk,pki->pi", bary, v[verts])
    weights = np.einsum("pk,pkb->pb", bary, dense[verts])
    occ_rest, occ_weights = _occluders(model, rng)
    return SurfacePool(rest=rest, weights=weights, normals=normal[tri], part=np.concatenate(parts),
                       packed=_pack(rest, weights, 1.0),
                       packed_posing=_PosingLayout(weights, normal[tri], occ_weights).matrix(rest, occ_rest),
                       n_occluders=len(occ_rest), occluder_rest=occ_rest, occluder_weights=occ_weights)


def _occluders(model: HandModel, rng, spacing: float = OCCLUDER_SPACING):
    """(rest (Q,3) m, weights (Q,B)): skin points about `spacing` apart, whatever the
    rig's mesh resolution: dense area samples averaged per part on a `spacing` grid."""
    v, t = model.vertices, model.triangles
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    n = int(min(4e5, max(1000, 16 * area.sum() / spacing ** 2)))    # ~16 samples per cell
    tri = np.searchsorted(np.cumsum(area), rng.uniform(0, area.sum(), n))
    tri = np.minimum(tri, len(t) - 1)
    r1, r2 = rng.uniform(size=(2, n))
    s1 = np.sqrt(r1)
    bary = np.stack([1 - s1, s1 * (1 - r2), s1 * r2], 1)
    rest = np.einsum("pk,pki->pi", bary, v[t[tri]])
    weights = np.einsum("pk,pkb->pb", bary, model.dense_weights()[t[tri]])
    cell = np.floor(rest / spacing).astype(np.int64)
    cell -= cell.min(0)
    span = cell.max(0) + 1
    key = ((model.triangle_part()[tri] * span[0] + cell[:, 0]) * span[1] + cell[:, 1]) * span[2] + cell[:, 2]
    _, group = np.unique(key, return_inverse=True)
    count = np.bincount(group)[:, None]
    mean = lambda x: np.stack([np.bincount(group, col) for col in x.T], 1) / count   # noqa: E731
    return mean(rest), mean(weights)


class _PosingLayout:
    """Where `SurfacePool.packed_posing` (2P+Q,4B) has entries, fixed by the skin weights
    alone: the pool points' rows, their normals' (w = 0: rotation only), the occluders'.
    `matrix` fills it for given positions (a stretched pool has new positions and the same
    weights; the digit-length refinement makes one at each of its steps). The same matrix
    as converting the dense `_pack` rows, entry for entry, without the dense matrix."""

    def __init__(self, weights, normals, occ_weights):
        self._points = _SparseRows(weights, homogeneous=True)
        self._occluders = _SparseRows(occ_weights, homogeneous=True)
        normal_rows = _SparseRows(weights, homogeneous=False)
        self._normal_data = normal_rows.data(normals)
        self._cols = np.concatenate([self._points.cols, normal_rows.cols, self._occluders.cols])
        self._indptr = np.concatenate([[0], np.cumsum(np.concatenate(
            [self._points.counts, normal_rows.counts, self._occluders.counts]))])
        self._shape = (len(self._indptr) - 1, 4 * weights.shape[1])

    def matrix(self, rest, occ_rest) -> scipy.sparse.csr_matrix:
        """The CSR matrix for pool points `rest (P,3)` m and occluders `occ_rest (Q,3)` m."""
        data = np.concatenate([self._points.data(rest), self._normal_data, self._occluders.data(occ_rest)])
        return scipy.sparse.csr_matrix((data, self._cols, self._indptr), shape=self._shape)


class _SparseRows:
    """The non-zero entries of `_pack(vectors, weights, w)`: w_pb · (vector, 1) at columns
    4b..4b+3 (homogeneous), else w_pb · vector at 4b..4b+2, row by row, columns ascending."""

    def __init__(self, weights, homogeneous: bool):
        self._p, b = np.nonzero(weights)                          # row-major order
        self._w = weights[self._p, b][:, None]
        self._homogeneous = homogeneous
        k = 4 if homogeneous else 3
        self.cols = (4 * b[:, None] + np.arange(k)).ravel()
        self.counts = np.bincount(self._p, minlength=len(weights)) * k

    def data(self, vectors) -> np.ndarray:
        vals = vectors[self._p]
        if self._homogeneous:
            vals = np.concatenate([vals, np.ones((len(vals), 1))], axis=1)
        return (self._w * vals).ravel()


def _pack(vectors, weights, w):
    """(P,4B) rows w_pb · (vector, w): points (w = 1) or directions (w = 0), see pack_points."""
    packed = kinematics.pack_points(vectors, weights)                  # (4B,P)
    if w != 1.0:
        packed[3::4] *= w
    return np.ascontiguousarray(packed.T)


def posed_pool(model: HandModel, params: np.ndarray, pool: SurfacePool, scale: float = 1.0,
               skinning: np.ndarray | None = None):
    """Pool points (P,3) m, their outward normals (P,3) and the occluders (Q,3) m in camera
    space at `params`, for the hand resized by `scale` about the wrist (eq. 1 on the packed
    pool: one sparse product for all three). The normals are blended, not unit: visibility
    reads only their direction. `skinning (B,3,4)`: the skinning matrices at `params` if
    already known."""
    a = kinematics.skinning_matrices(model, params) if skinning is None else skinning
    a = kinematics.scaled_skinning(a, params[:3], scale)
    posed = pool.packed_posing @ a.transpose(0, 2, 1).reshape(-1, 3)  # rows 4b+j of A_bᵀ
    n = len(pool.part)
    return posed[:n], posed[n:2 * n], posed[2 * n:]


def visible_points(points: np.ndarray, normals: np.ndarray, occluders: np.ndarray,
                   intr: Intrinsics, cell: int = VIS_CELL, tolerance: float = VIS_TOLERANCE) -> np.ndarray:
    """(P,) bool: the point faces the camera and is within `tolerance` m of the nearest
    occluder (Q,3) in its cell of a z-buffer `cell` pixels wide. The occluders are the
    evenly spaced skin points of the pool (`posed_pool`), not the sparse sample pool
    itself: a cell that no front point happens to fall in would show what is behind it,
    e.g. the inside of a curled finger, which then pulls hard on the pose."""
    w, h = -(-intr.width // cell), -(-intr.height // cell)
    n = len(points)
    both = np.concatenate([points, occluders]).T                     # (3,P+Q): contiguous rows
    x, y, z = both
    ok = z > 1e-3
    iz = 1.0 / np.maximum(z, 1e-3)
    # cell coordinates (truncated: the half cell left of / above the image counts as its
    # first one); negative ones wrap to huge unsigned values: one test per axis
    u = (x * iz * (intr.fx / cell) + intr.cx / cell).astype(np.int64)   # >= 0: floor
    v = (y * iz * (intr.fy / cell) + intr.cy / cell).astype(np.int64)
    ok &= u.view(np.uint64) < w
    ok &= v.view(np.uint64) < h
    cellid = v * w + u
    cellid *= ok
    zbuf = np.full(w * h, np.inf)
    occ_ok = ok[n:]
    np.minimum.at(zbuf, cellid[n:][occ_ok], z[n:][occ_ok])
    seen = ok[:n]
    seen &= (normals * points) @ _ONES3 < 0                        # facing the camera
    seen &= z[:n] <= zbuf.take(cellid[:n]) + tolerance
    return seen


_ONES3 = np.ones(3)


class Sampler:
    """Draws the per-iteration sample set from the pool (indices into it)."""

    def __init__(self, pool: SurfacePool, n_bones: int, points_per_phalanx: int = 2,
                 palm_points: int = 15, stochastic: bool = True, seed: int = 0):
        if np.any(np.diff(pool.part) < 0):
            raise ValueError("the surface pool must be ordered by part (make_pool)")
        self.pool = pool
        self.quota = np.full(n_bones, points_per_phalanx)
        self.quota[dofs.BONE_INDEX["palm"]] = palm_points
        self.stochastic = stochastic
        self.rng = np.random.default_rng(seed)
        self.visible = np.ones(len(pool.part), dtype=bool)
        self._fixed = None

    @property
    def n_points(self) -> int:
        return int(self.quota.sum())

    def set_visibility(self, visible: np.ndarray) -> None:
        """New visibility (P,) bool: each part's quota is drawn from its visible points;
        parts with too few go to random visible points anywhere (Fig. 6)."""
        self.visible = visible
        self._fixed = None
        # the pool is ordered by part, so the visible indices come grouped by part
        seen = np.flatnonzero(visible)
        counts = np.bincount(self.pool.part[seen], minlength=len(self.quota))
        ok = counts >= np.maximum(self.quota, 3)
        spare = int(self.quota[~ok].sum())
        flat = seen[ok[self.pool.part[seen]]]
        sizes, quotas = counts[ok], self.quota[ok]
        if spare:
            anywhere = seen if len(seen) else np.arange(len(visible))
            flat = np.concatenate([flat, anywhere])
            sizes, quotas = np.append(sizes, len(anywhere)), np.append(quotas, spare)
        # one flat table: slot j draws uniformly from segment [start_j, start_j + size_j)
        self._flat = flat
        self._slot_start = np.repeat(np.cumsum(sizes) - sizes, quotas)
        self._slot_size = np.repeat(sizes, quotas)

    def draw(self) -> np.ndarray:
        """(N,) pool indices for one iteration (a fixed set when not stochastic)."""
        if not hasattr(self, "_flat"):
            self.set_visibility(self.visible)
        if not self.stochastic and self._fixed is not None:
            return self._fixed
        rng = self.rng if self.stochastic else np.random.default_rng(0)
        pick = (rng.random(len(self._slot_size)) * self._slot_size).astype(np.int64)
        out = self._flat[self._slot_start + pick]
        if not self.stochastic:
            self._fixed = out
        return out
