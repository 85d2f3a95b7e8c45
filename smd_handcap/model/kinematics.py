"""Forward kinematics, linear blend skinning (eq. 1) and the analytic Jacobian.

Everything is batched: `params (...,26)` may carry leading batch dimensions (particles,
frames). Matrices are 4×4 homogeneous, metres; camera space is OpenCV (camera.py).

The Jacobian of a skinned point is the blend, by its skin weights, of the rigid-body
derivatives a_k × (x − o_k) of every bone below joint k (design notes): no finite differences.
"""
from __future__ import annotations

import math
import weakref

import numpy as np

from . import dofs
from .hand_model import HandModel


def rodrigues(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (...,3,3) about unit `axis (...,3)` by `angle (...)` radians:
    R = c·I + s·[a]× + (1 − c)·a aᵀ (built from its 9 entries: cheapest for small batches)."""
    angle = np.asarray(angle, float)
    axis = np.broadcast_to(axis, angle.shape + (3,))
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    c, s = np.cos(angle), np.sin(angle)
    t = 1.0 - c
    tx, ty, tz = t * x, t * y, t * z
    sx, sy, sz = s * x, s * y, s * z
    txy, txz, tyz = tx * y, tx * z, ty * z
    return np.stack([tx * x + c, txy - sz, txz + sy,
                     txy + sz, ty * y + c, tyz - sx,
                     txz - sy, tyz + sx, tz * z + c], -1).reshape(angle.shape + (3, 3))


# skew(a) flattened = a @ _SKEW: (3,) -> (9,) row-major [a]×
_SKEW = np.zeros((3, 9))
for _i, _j, _k, _s in ((0, 1, 2, -1), (0, 2, 1, 1), (1, 0, 2, 1), (1, 2, 0, -1), (2, 0, 1, -1), (2, 1, 0, 1)):
    _SKEW[_k, 3 * _i + _j] = _s


def skew(a: np.ndarray) -> np.ndarray:
    """(...,3,3) cross-product matrices: skew(a) @ b = a × b."""
    return (a @ _SKEW).reshape(a.shape[:-1] + (3, 3))




def palm_rotation(r: np.ndarray) -> np.ndarray:
    """(...,3,3) R = Rz(rz) · Rx(rx) · Ry(ry) from `r (...,3)` = (rz, rx, ry) radians."""
    cz, sz = np.cos(r[..., 0]), np.sin(r[..., 0])
    cx, sx = np.cos(r[..., 1]), np.sin(r[..., 1])
    cy, sy = np.cos(r[..., 2]), np.sin(r[..., 2])
    out = np.empty(r.shape[:-1] + (3, 3))
    out[..., 0, 0] = cz * cy - sz * sx * sy
    out[..., 0, 1] = -sz * cx
    out[..., 0, 2] = cz * sy + sz * sx * cy
    out[..., 1, 0] = sz * cy + cz * sx * sy
    out[..., 1, 1] = cz * cx
    out[..., 1, 2] = sz * sy - cz * sx * cy
    out[..., 2, 0] = -cx * sy
    out[..., 2, 1] = sx
    out[..., 2, 2] = cx * cy
    return out


def palm_axes(r: np.ndarray) -> np.ndarray:
    """(3,3) rows: world axes of the rz, rx, ry rotations at `r (3,)` (z, Rz·x, Rz·Rx·y)."""
    cz, sz = math.cos(r[0]), math.sin(r[0])
    cx, sx = math.cos(r[1]), math.sin(r[1])
    return np.array([0.0, 0.0, 1.0, cz, sz, 0.0, -sz * cx, cz * cx, sx]).reshape(3, 3)


def palm_euler(rot: np.ndarray) -> np.ndarray:
    """Inverse of `palm_rotation`: (rz, rx, ry) (3,) from a rotation matrix (3,3)."""
    rx = np.arcsin(np.clip(rot[2, 1], -1.0, 1.0))
    rz = np.arctan2(-rot[0, 1], rot[1, 1])
    ry = np.arctan2(-rot[2, 0], rot[2, 2])
    return np.array([rz, rx, ry])


class _Plan:
    """Per-model constants for fast evaluation (computed once per HandModel)."""

    def __init__(self, model: HandModel):
        b = model.n_bones
        self.parent = model.bone_parent
        self.rest = model.bone_rest
        self.rest_inv = np.linalg.inv(model.bone_rest)
        self.rest_local = self.rest.copy()                      # (B,4,4) parent-rest -> bone-rest
        for i in range(1, b):
            self.rest_local[i] = self.rest_inv[self.parent[i]] @ self.rest[i]
        self.joints_of_bone = [np.flatnonzero(model.joint_bone == i) for i in range(b)]
        # every bone gets 3 joint slots (identity where it has fewer): local = S0·S1·S2
        k = len(model.joint_bone)
        self.slots = np.full((b, 3), k)                          # k = the identity slot
        for i, joints in enumerate(self.joints_of_bone):
            self.slots[i, :len(joints)] = joints
        self.slot_axis = np.concatenate([model.joint_axis, np.zeros((1, 3))])[self.slots]  # (B,3,3)
        depth = np.zeros(b, dtype=int)
        for i in range(1, b):
            depth[i] = depth[self.parent[i]] + 1
        self.levels = [np.flatnonzero(depth == d) for d in range(1, depth.max() + 1)]
        # single-pose fast path (one frame's iterations): per-level constants, skew matrices
        self.level_parent = [self.parent[lv] for lv in self.levels]
        # the same as slices where evenly spaced (every mapped hand: 5 chains of 3 bones):
        # basic slicing is a view, fancy indexing a copy
        self.level_slices = [(_as_slice(lv), _as_slice(pa)) for lv, pa in zip(self.levels, self.level_parent)]
        # per bone [frame before the joints | posed bone] relative to the parent's posed bone,
        # side by side (B,4,8) so that one product gives both; _forward_single sets the right
        # half's rotation, this is its start
        self.rest_local_wide = np.concatenate([self.rest_local, self.rest_local], axis=2)   # (B,4,8)
        self.rest_local_rot = self.rest_local[:, :3, :3].copy()
        # Rodrigues per slot (B·3 of them, bone-major), so the rotations come out already in
        # slot order: angle = p[slot_param]·slot_factor; an identity slot has factor 0 and
        # [a]× = 0, so its rotation is exactly I for any finite pose
        has_joint = self.slots.reshape(-1) < k
        self.slot_param = np.zeros(b * 3, dtype=int)                     # (3B,)
        self.slot_param[has_joint] = model.joint_param[self.slots.reshape(-1)[has_joint]]
        self.slot_factor = np.zeros(b * 3)                               # (3B,)
        self.slot_factor[has_joint] = model.joint_factor[self.slots.reshape(-1)[has_joint]]
        slot_skew = skew(self.slot_axis.reshape(-1, 3))                   # (3B,3,3), 0 for identity slots
        self.slot_rodrigues = np.stack([np.broadcast_to(np.eye(3), slot_skew.shape),   # (3B,3,9)
                                        slot_skew, slot_skew @ slot_skew], 1).reshape(-1, 3, 9)
        self.rodrigues_coef = np.zeros((b * 3, 1, 3))     # (3B,1,3) start of (1, sin, 1 − cos): the 1s
        self.rodrigues_coef[:, 0, 0] = 1.0
        self.prefix_init = np.zeros((b, 3, 3, 3))         # (B,3,3,3) start of the slot prefixes: [:, 0] = I
        self.prefix_init[:, 0] = np.eye(3)
        self.joint_axis_col = model.joint_axis[..., None].copy()   # (K,3,1) joint axes as columns (matvecs)
        self.n_bones = b
        # root_transform without the palm's own T(t)·R(r): canonical · T(−wrist), then the
        # palm bone's rest matrix
        fixed = np.eye(4)
        fixed[:3, :3] = model.canonical
        fixed[:3, 3] = -model.canonical @ model.wrist
        self.palm_rest = fixed @ self.rest[0]
        # (4,8) it twice: the palm has no joints, its frame before them is its pose
        self.palm_rest_wide = np.concatenate([self.palm_rest, self.palm_rest], axis=1)
        self.desc = model.descendants()                          # (B,B)
        self.joint_desc = self.desc[model.joint_bone].astype(float)   # (K,B)
        k = len(model.joint_bone)
        self.coupling = np.zeros((k, dofs.N_PARAMS))             # (K,26) d angle_k / d param
        self.coupling[np.arange(k), model.joint_param] = model.joint_factor
        self.coupling_t = np.ascontiguousarray(self.coupling[:, 6:].T)   # (20,K) -> params 6..25
        self.dense_weights = model.dense_weights()               # (V,B)
        # joint k's world axis is slot (b, j) of the per-bone slot axes: flat index b·3 + j
        flat = np.full(k + 1, -1)
        flat[self.slots.reshape(-1)] = np.arange(b * 3)
        self.joint_slot = flat[:k]
        # finger parameter p moves bone b by Σ_k C_pk D_kb (a_k × ·): C = coupling, D = bone b
        # below joint k. Only (p, b) pairs q on one finger are non-zero: kept as a list
        cd = self.coupling_t[:, None, :] * self.joint_desc.T[None, :, :]        # (20,B,K)
        self.pair_param, self.pair_bone = np.nonzero(np.any(cd != 0, axis=-1))
        self.pair_cd = np.ascontiguousarray(cd[self.pair_param, self.pair_bone])  # (Q,K)
        # the pairs grouped by the M moved bones, each bone's pairs padded to the most any
        # has (n), so that their blocks are one (3n,3) @ (3,4) product per bone; padding
        # repeats pair 0 and its result is discarded
        moved = np.unique(self.pair_bone)
        self.moved_bones = _as_slice(moved)               # the bones some finger parameter moves
        per_bone = [np.flatnonzero(self.pair_bone == i) for i in moved]
        n = max(len(qs) for qs in per_bone)
        self.bone_pair = np.zeros((len(moved), n), dtype=int)          # (M,n) pair q in slot (m, i)
        # jacobian_rows' start (27,3,B,4): zeros but the palm translations' blocks,
        # d x / d t_i = e_i, as Σ_b w_b = 1 (the w slots)
        self.rows_init = np.zeros((dofs.N_PARAMS + 1, 3, b, 4))
        self.rows_init[[1, 2, 3], [0, 1, 2], :, 3] = 1.0
        # where each (3,4) block of bone_pair lands in the flat rows (row block p + 7, bone
        # b); padding lands in the palm rotations' rows 4..6, which are written afterwards
        flat = np.arange(self.rows_init.size).reshape(self.rows_init.shape)
        self.bone_pair_flat = np.broadcast_to(flat[4, :, 0, :], (len(moved), n, 3, 4)).copy()   # (M,n,3,4)
        for m, qs in enumerate(per_bone):
            self.bone_pair[m, :len(qs)] = qs
            self.bone_pair_flat[m, :len(qs)] = flat[self.pair_param[qs] + 7, :, self.pair_bone[qs], :]
        self.bone_pair_flat = self.bone_pair_flat.reshape(-1)          # (M·n·12,) flat index in the rows
        self.bone_pair = self.bone_pair.reshape(-1)                    # (M·n,)
        self.kp_rest_h = np.concatenate([model.keypoint_rest, np.ones((len(model.keypoint_rest), 1))], 1)


_plans: "weakref.WeakKeyDictionary[HandModel, _Plan]" = weakref.WeakKeyDictionary()


def plan(model: HandModel) -> _Plan:
    p = _plans.get(model)
    if p is None:
        p = _plans[model] = _Plan(model)
    return p


def _as_slice(idx: np.ndarray):
    """`idx` (n,) int as a slice if it is an arithmetic progression, else itself; one
    repeated index becomes a length-1 slice (it broadcasts)."""
    if len(idx) and np.all(idx == idx[0]):
        return slice(int(idx[0]), int(idx[0]) + 1)
    step = idx[1] - idx[0] if len(idx) > 1 else 1
    if step > 0 and np.all(np.diff(idx) == step):
        return slice(int(idx[0]), int(idx[-1]) + 1, int(step))
    return idx


def root_transform(model: HandModel, params: np.ndarray) -> np.ndarray:
    """(...,4,4) rig space -> camera space for the palm: T(t) · R(r) · canonical · T(−wrist)."""
    params = np.asarray(params, float)
    out = np.zeros(params.shape[:-1] + (4, 4))
    rot = palm_rotation(params[..., dofs.ROTATION]) @ model.canonical
    out[..., :3, :3] = rot
    out[..., :3, 3] = params[..., dofs.TRANSLATION] - rot @ model.wrist
    out[..., 3, 3] = 1.0
    return out


def joint_angles(model: HandModel, params: np.ndarray) -> np.ndarray:
    """(...,K) angle of every elemental joint rotation (DIP = 2/3 PIP included)."""
    return params[..., model.joint_param] * model.joint_factor


def _slot_rotations(model: HandModel, params: np.ndarray):
    """Joint rotations arranged as 3 slots per bone (...,B,3,3,3) and their prefix products
    (...,B,3,3,3): prefix[..., j] = S0 ··· S(j−1), the frame in which slot j's axis lives."""
    pl = plan(model)
    rots = rodrigues(model.joint_axis, joint_angles(model, params))      # (...,K,3,3)
    eye = np.broadcast_to(np.eye(3), rots.shape[:-3] + (1, 3, 3))
    slot = np.concatenate([rots, eye], axis=-3)[..., pl.slots, :, :]      # (...,B,3,3,3)
    prefix = np.empty_like(slot)
    prefix[..., 0, :, :] = np.eye(3)
    prefix[..., 1, :, :] = slot[..., 0, :, :]
    prefix[..., 2, :, :] = slot[..., 0, :, :] @ slot[..., 1, :, :]
    return slot, prefix


def local_rotations(model: HandModel, params: np.ndarray, _slots=None) -> np.ndarray:
    """(...,B,3,3) each bone's rotation from its rest pose, in its own rest frame.
    For bones b >= 1 this is Blender's pose-bone basis rotation; the palm's is identity
    (the palm moves by `root_transform`)."""
    slot, prefix = _slots if _slots is not None else _slot_rotations(model, np.asarray(params, float))
    return prefix[..., 2, :, :] @ slot[..., 2, :, :]


def pose_bones(model: HandModel, params: np.ndarray, *, _frames=None, _slots=None) -> np.ndarray:
    """(...,B,4,4) posed bone matrices in camera space. Bones of one tree level are composed
    together (3 levels below the palm), not one by one."""
    params = np.asarray(params, float)
    pl = plan(model)
    local = local_rotations(model, params, _slots)
    g = np.empty(params.shape[:-1] + (model.n_bones, 4, 4))
    g[..., 0, :, :] = root_transform(model, params) @ pl.rest[0]
    for bones in pl.levels:
        m = g[..., pl.parent[bones], :, :] @ pl.rest_local[bones]   # frames before the joints
        if _frames is not None:
            _frames[..., bones, :, :] = m
        g[..., bones, :, :3] = m[..., :, :3] @ local[..., bones, :, :]
        g[..., bones, :, 3:] = m[..., :, 3:]
    return g


def _forward_single(model: HandModel, p: np.ndarray):
    """One pose (26,): posed bones g (B,4,4), the frames before each bone's joints (B,4,4)
    and the slot rotations' prefixes (B,3,3,3). Same maths as pose_bones in fewer NumPy
    calls (the inner loop's cost is their count, not their arithmetic). g and the frames
    are views of one new (B,4,8) array, the prefixes a new array: nothing is reused."""
    return _forward(plan(model), p)


def _forward(pl: _Plan, p: np.ndarray):
    """`_forward_single` given the model's plan. Products write straight into the arrays
    they belong to (out=) instead of being copied there; every product has the operands,
    and so the rounding, it had when it was copied."""
    b = pl.n_bones
    ang = p[pl.slot_param] * pl.slot_factor                         # (3B,) rad, 0 in identity slots
    # Rodrigues R = I + sin·[a]× + (1 − cos)·[a]×², row-major, as one batched product
    s, c = np.sin(ang), np.cos(ang)
    coef = pl.rodrigues_coef.copy()                                 # (3B,1,3)
    coef[:, 0, 1] = s
    np.subtract(1.0, c, out=coef[:, 0, 2])
    slot = (coef @ pl.slot_rodrigues).reshape(b, 3, 3, 3)          # (B,3,3,3)
    prefix = pl.prefix_init.copy()                                  # I, S0, S0·S1
    prefix[:, 1] = slot[:, 0]
    pre1 = np.matmul(slot[:, 0], slot[:, 1], out=prefix[:, 2])
    t0, t1, t2, rz, rx, ry = p[:6].tolist()
    cz, sz = math.cos(rz), math.sin(rz)             # palm_rotation for one pose, in floats
    cx, sx = math.cos(rx), math.sin(rx)
    cy, sy = math.cos(ry), math.sin(ry)
    palm = np.array([cz * cy - sz * sx * sy, -sz * cx, cz * sy + sz * sx * cy, t0,
                     sz * cy + cz * sx * sy, cz * cx, sz * sy - cz * sx * cy, t1,
                     -cx * sy, sx, cx * cy, t2,
                     0.0, 0.0, 0.0, 1.0]).reshape(4, 4)
    # per bone: [frame before the joints | posed bone] relative to the parent's posed bone
    step = pl.rest_local_wide.copy()                                # (B,4,8)
    np.matmul(pl.rest_local_rot, pre1 @ slot[:, 2], out=step[:, :3, 4:7])
    # each level's bones: parent's posed bone @ [frame | bone], one 4×8 product per bone.
    # (The 4-term products give each element as one fused multiply-add chain whatever the
    # operands' shapes, here as when [frame] and [bone] were separate 4×4 products:
    # checked to the bit; not so for the longer sums in jacobian_rows.)
    posed = np.empty((b, 4, 8))                                     # [..., :4] frames, [..., 4:] g
    palm.dot(pl.palm_rest_wide, out=posed[0])        # = root_transform · rest of the palm, twice
    for bones, parents in pl.level_slices:
        np.matmul(posed[parents, :, 4:], step[bones], out=posed[bones])
    return posed[:, :, 4:], posed[:, :, :4], prefix


def skinning_matrices(model: HandModel, params: np.ndarray) -> np.ndarray:
    """(...,B,3,4) A_b = M_{b,c} · M_{b,b}^-1 of eq. 1 (rest rig space -> camera space)."""
    params = np.asarray(params, float)
    g = _forward_single(model, params)[0] if params.ndim == 1 else pose_bones(model, params)
    return g[..., :3, :] @ plan(model).rest_inv


def scaled_skinning(a: np.ndarray, wrist: np.ndarray, scale: float) -> np.ndarray:
    """Skinning matrices `a (B,3,4)` of the hand resized by `scale` about the posed wrist
    `wrist (3,)` (params[:3]): t + s (A x − t) = (s A + (1 − s) t e4ᵀ) x, as Σ_b w_b = 1."""
    if scale == 1.0:
        return a
    out = a * scale
    out[:, :, 3] += (1.0 - scale) * wrist
    return out


def skin_points(model: HandModel, params: np.ndarray, points_rest: np.ndarray,
                weights: np.ndarray) -> np.ndarray:
    """Eq. 1 for arbitrary points: `points_rest (N,3)` m with `weights (N,B)` -> (...,N,3)."""
    a = skinning_matrices(model, params)                         # (...,B,3,4)
    per_bone = np.einsum("...bij,nj->...nbi", a[..., :3], points_rest) + a[..., None, :, :, 3]
    return np.einsum("nb,...nbi->...ni", weights, per_bone)


def skin(model: HandModel, params: np.ndarray) -> np.ndarray:
    """(...,V,3) every mesh vertex in camera space."""
    return skin_points(model, params, model.vertices, plan(model).dense_weights)


def keypoints(model: HandModel, params: np.ndarray) -> np.ndarray:
    """(...,21,3) keypoints in camera space (MediaPipe order, dofs.KEYPOINT_NAMES)."""
    return keypoints_from_skinning(model, skinning_matrices(model, params))


def keypoints_from_skinning(model: HandModel, a: np.ndarray) -> np.ndarray:
    """(...,21,3) keypoints from the skinning matrices `a (...,B,3,4)` of a pose: each is
    rigid on its bone, A_b (x_rest, 1)."""
    return (a[..., model.keypoint_bone, :, :] @ plan(model).kp_rest_h[..., None])[..., 0]


def skin_points_with_jacobian(model: HandModel, params: np.ndarray, points_rest: np.ndarray,
                              weights: np.ndarray):
    """Skinned points (N,3) and their Jacobian (N,3,26) w.r.t. params, analytic
    (see `skin_points_jacobian_t`, which the tracker's inner loop calls directly)."""
    x_t, jac_t = skin_points_jacobian_t(model, params, points_rest, weights)
    return x_t.T, jac_t.transpose(2, 1, 0)


def pack_points(points_rest: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(4B,N) points with their skin weights folded in: row 4b + j is w_nb · (x_n, 1)_j for
    `points_rest (N,3)` m and `weights (N,B)`. Skinning (eq. 1) and its Jacobian are then
    one matrix product each (`skin_packed_jacobian_t`); a fixed point set packs once."""
    ph = np.concatenate([points_rest, np.ones((len(points_rest), 1))], axis=1)     # (N,4)
    return (weights.T[:, None, :] * ph.T[None, :, :]).reshape(-1, len(points_rest))


def skin_points_jacobian_t(model: HandModel, params: np.ndarray, points_rest: np.ndarray,
                           weights: np.ndarray):
    """Skinned points, transposed (3,N) m, and the transposed Jacobian (26,3,N)."""
    return skin_packed_jacobian_t(model, params, pack_points(points_rest, weights))


def skin_packed_jacobian_t(model: HandModel, params: np.ndarray, packed: np.ndarray):
    """Skinned points, transposed (3,N) m, and the transposed Jacobian (26,3,N) of the
    `packed (4B,N)` points (`pack_points`).

    For elemental joint k with world axis a_k through o_k, a point's derivative is
    a_k × Σ_b w_b [b below k] (A_b x − o_k); palm rotations act on every bone (axes through
    the wrist t); the palm translations are identity columns (Σ_b w_b = 1, so they are rows
    on the w slots); DIP's column is added to PIP's with factor 2/3. All are linear in the
    packed w_nb (x_n, 1), so x and the Jacobian are one (81,4B) matrix, built from the pose
    alone, times `packed`: few NumPy calls per iteration, whatever the point count."""
    return apply_rows(jacobian_rows(model, np.asarray(params, float)), packed)


def apply_rows(rows: np.ndarray, packed: np.ndarray):
    """(x (3,N), jac (26,3,N)) from `jacobian_rows (81,4B)` and `packed (4B,N)` points:
    one product, both results views of it."""
    out = rows @ packed                                              # (81,N)
    return out[:3], out[3:].reshape(dofs.N_PARAMS, 3, packed.shape[1])


def skinning_from_rows(rows: np.ndarray) -> np.ndarray:
    """(B,3,4) skinning matrices A_b held in the first 3 rows of `jacobian_rows`."""
    return rows[:3].reshape(3, -1, 4).transpose(1, 0, 2)


JOINT_ROWS = 3 * (1 + 6)    # jacobian_rows: the joint parameters' blocks start here (after the
                            #   skinning rows and the 6 palm parameters')


def jacobian_rows(model: HandModel, params: np.ndarray, finger_rows: np.ndarray | None = None) -> np.ndarray:
    """(81,4B) rows for packed points: 0..2 skin them (eq. 1), then 3 rows per parameter
    (see `skin_packed_jacobian_t`). `finger_rows`: earlier rows whose joint-parameter
    blocks (rows JOINT_ROWS..80) are reused instead of recomputed (the tracker's lagged Jacobian,
    DepthProblem.jacobian_every); the skinning and the palm rows are always this pose's."""
    pl = plan(model)
    b = pl.n_bones
    g, frames, prefix = _forward(pl, params)
    out = (pl.rows_init if finger_rows is None else finger_rows.reshape(pl.rows_init.shape)).copy()
    # the skinning matrices A_b (B,3,4), written where they go: rows 0..2, as (3,B,4)
    a = np.matmul(g[:, :3, :], pl.rest_inv, out=out[0].transpose(1, 0, 2))
    if finger_rows is None:
        # world axes of the elemental joints: joint k in slot j of bone b turns about
        # frame_b · prefix_j · axis_k through o_k, frame_b's origin
        frames_k = frames.take(model.joint_bone, 0)                     # (K,4,4)
        prefix_k = prefix.reshape(-1, 3, 3).take(pl.joint_slot, 0)      # (K,3,3)
        axes_k = frames_k[:, :3, :3] @ (prefix_k @ pl.joint_axis_col)   # (K,3,1): matvecs
        skew9 = axes_k.reshape(-1, 3).dot(_SKEW)                        # (K,9) [a_k]× (skew)
        # Σ_k C_pk D_kb [a_k]× (A_b − o_k e4ᵀ) for the (param, bone) pairs q of one finger.
        # The Σ_k (K terms) keep the pair order and count they always had: a longer BLAS
        # sum may round differently by where its row falls (the last of 53 does). The
        # 3-term products by A_b do not, and go by bone: (M,3n,3) @ (M,3,4)
        a_moved = a[pl.moved_bones]
        f_q = pl.pair_cd.dot(skew9).take(pl.bone_pair, 0).reshape(len(a_moved), -1, 3) @ a_moved   # (M,3n,4)
        a_cross_o = (skew9.reshape(-1, 3, 3) @ frames_k[:, :3, 3:])[:, :, 0]   # (K,3) a_k × o_k
        o_q = pl.pair_cd.dot(a_cross_o).take(pl.bone_pair, 0)          # (M·n,3)
        f_w = f_q.reshape(-1, 4)[:, 3]                                  # the w column
        f_w -= o_q.ravel()
        out.ravel()[pl.bone_pair_flat] = f_q.ravel()                    # padding into rows 4..6
    # palm rotations r: [ω_r]× (A_b x − t) on every bone = [ω_r]× A_b, less ω_r × t on w
    skew_r = palm_axes(params[3:6]).dot(_SKEW).reshape(9, 3)          # rows (r, i)
    palm = skew_r.dot(out[0].reshape(3, 4 * b), out=out[4:7].reshape(9, 4 * b))   # (9,4B)
    palm_w = palm[:, 3::4]
    np.subtract(palm_w, skew_r.dot(params[:3])[:, None], out=palm_w)
    return out.reshape(3 * (dofs.N_PARAMS + 1), 4 * b)


def keypoints_with_jacobian(model: HandModel, params: np.ndarray):
    """Keypoints (21,3) and Jacobian (21,3,26): keypoints are rigid on their bones."""
    w = np.zeros((21, model.n_bones))
    w[np.arange(21), model.keypoint_bone] = 1.0
    return skin_points_with_jacobian(model, params, model.keypoint_rest, w)


def fit_to_keypoints(model: HandModel, keypoints_cam: np.ndarray, p0: np.ndarray | None = None,
                     iterations: int = 30) -> np.ndarray:
    """params (26,) whose keypoints best match `keypoints_cam (21,3)` m (least squares,
    within the limits): palm by Kabsch on wrist + MCPs, then damped Gauss-Newton."""
    target = np.asarray(keypoints_cam, float)
    if target.shape != (21, 3) or not np.all(np.isfinite(target)):
        raise ValueError("keypoints must be 21 finite (x, y, z) points in metres")
    p = palm_from_keypoints(model, target) if p0 is None else np.array(p0, float)
    damping = 1e-4
    for _ in range(iterations):
        kp, jac = keypoints_with_jacobian(model, p)
        r = (kp - target).reshape(-1)
        j = jac.reshape(-1, dofs.N_PARAMS)
        h = j.T @ j
        step = np.linalg.solve(h + damping * np.diag(np.diag(h) + 1e-9), -j.T @ r)
        p_new = dofs.constrain(p + step)
        if np.sum((keypoints(model, p_new) - target) ** 2) < np.sum(r ** 2):
            p, damping = p_new, max(damping / 3, 1e-7)
        else:
            damping *= 10
        if np.max(np.abs(step)) < 1e-7:
            break
    return p


_PALM_KEYPOINTS = list(dofs.PALM_KEYPOINTS)


def palm_from_keypoints(model: HandModel, keypoints_cam: np.ndarray) -> np.ndarray:
    """params (26,) with the palm placed by Kabsch on wrist + finger MCPs, fingers at rest."""
    src = model.keypoint_rest[_PALM_KEYPOINTS] - model.wrist
    dst = keypoints_cam[_PALM_KEYPOINTS]
    rot, t = kabsch(src, dst)
    p = np.zeros(dofs.N_PARAMS)
    p[dofs.ROTATION] = palm_euler(rot @ model.canonical.T)
    p[dofs.TRANSLATION] = t
    return p


def kabsch(src: np.ndarray, dst: np.ndarray):
    """Rotation (3,3) and translation (3,) minimising |R src + t − dst|² over points (N,3)."""
    cs, cd = src.mean(0), dst.mean(0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1, 1, d]) @ u.T
    return rot, cd - rot @ cs
