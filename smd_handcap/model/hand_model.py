"""`HandModel`: the linear-blend-skinning hand of eq. 1 as plain arrays.

The same structure is filled by the procedural default hand (`default_hand.py`) and, on the
Blender side, from a user's armature + skinned mesh. Nothing here knows how it was made.

Spaces and units
- *Rig space*: the space the arrays are given in (for a Blender rig, armature space scaled
  to metres). Metres throughout.
- Bone frames follow Blender's convention: `bone_rest[b]` is the rest-pose matrix of bone b
  (columns x, y, z axes and head position), its +y axis runs from head to tail.
- *Camera space*: OpenCV pinhole, x right, y down, z forward, metres (see camera.py).
  A pose `params (26,)` (dofs.py) places the hand in camera space:
      x_cam = T(t) · Rz Rx Ry(r) · canonical · (x_rig − wrist)   for the palm,
  and every finger joint rotates about axes stored per elemental joint.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import dofs
from .shape import Shape, shaped_bones, shaped_points


class ModelError(ValueError):
    """A hand model whose arrays are inconsistent (wrong shapes, bad weights, bad tree)."""


@dataclass(frozen=True, eq=False)
class HandModel:
    side: str                    # 'left' | 'right'
    bone_parent: np.ndarray      # (B,) int, -1 for the root; parent index < child index
    bone_rest: np.ndarray        # (B,4,4) rest-pose bone matrices in rig space, m
    bone_length: np.ndarray      # (B,) head-to-tail length along local +y, m
    vertices: np.ndarray         # (V,3) rest skin vertices in rig space, m
    triangles: np.ndarray        # (T,3) int vertex indices
    skin_bones: np.ndarray       # (V,4) int bone indices
    skin_weights: np.ndarray     # (V,4) float, each row sums to 1
    joint_bone: np.ndarray       # (K,) int bone of each elemental joint rotation
    joint_axis: np.ndarray       # (K,3) unit axis in that bone's rest frame
    joint_param: np.ndarray      # (K,) int index into params (26)
    joint_factor: np.ndarray     # (K,) float, 1 or 2/3 (DIP follows PIP)
    keypoint_bone: np.ndarray    # (21,) int bone each keypoint moves with
    keypoint_rest: np.ndarray    # (21,3) rest keypoints in rig space, m
    canonical: np.ndarray        # (3,3) rig space -> camera axes at params == 0 (palm to camera)
    bone_names: tuple = dofs.MODEL_BONES
    source_bones: dict = field(default_factory=dict)   # model bone -> rig bone name (Blender side)
    shape: Shape = Shape()       # the shape factors applied to the model this one was made from

    # ---- derived, cached ------------------------------------------------------------
    @property
    def n_bones(self) -> int:
        return len(self.bone_parent)

    @property
    def wrist(self) -> np.ndarray:
        """(3,) rest wrist (root head) in rig space, m: the palm rotates about it."""
        return self.bone_rest[0, :3, 3]

    def dense_weights(self) -> np.ndarray:
        """(V,B) skin weights as a dense matrix (read-only, made once per model)."""
        w = self.__dict__.get("_dense_weights")
        if w is None:
            w = np.zeros((len(self.vertices), self.n_bones))
            np.add.at(w, (np.arange(len(self.vertices))[:, None], self.skin_bones), self.skin_weights)
            w.flags.writeable = False
            object.__setattr__(self, "_dense_weights", w)       # frozen: a cache, not a field
        return w

    def triangle_part(self) -> np.ndarray:
        """(T,) bone that dominates each triangle: the rigid part a sample point belongs to."""
        w = self.dense_weights()
        return np.argmax(w[self.triangles].sum(axis=1), axis=1)

    def descendants(self) -> np.ndarray:
        """(B,B) bool, [a, b] true when bone b is a or lies below a in the tree."""
        b = self.n_bones
        desc = np.eye(b, dtype=bool)
        for child in range(b):
            p = self.bone_parent[child]
            while p >= 0:
                desc[p, child] = True
                p = self.bone_parent[p]
        return desc

    def validate(self) -> "HandModel":
        """Raise ModelError naming the first inconsistency; return self when sound."""
        b = len(self.bone_parent)
        checks = [
            (self.bone_rest.shape == (b, 4, 4), f"bone_rest shape {self.bone_rest.shape}"),
            (self.bone_length.shape == (b,), "bone_length shape"),
            (self.vertices.ndim == 2 and self.vertices.shape[1] == 3, "vertices shape"),
            (self.triangles.ndim == 2 and self.triangles.shape[1] == 3, "triangles shape"),
            (self.skin_bones.shape == self.skin_weights.shape == (len(self.vertices), 4),
             "skin_bones/skin_weights must be (V,4)"),
            (self.keypoint_rest.shape == (21, 3), "keypoint_rest must be (21,3)"),
            (self.canonical.shape == (3, 3), "canonical must be (3,3)"),
            (self.side in ("left", "right"), f"side {self.side!r}"),
            (len(self.bone_names) == b, "bone_names length"),
        ]
        for ok, what in checks:
            if not ok:
                raise ModelError(f"hand model: {what}")
        if self.bone_parent[0] != -1 or np.any(self.bone_parent[1:] >= np.arange(1, b)):
            raise ModelError("hand model: bones must be ordered parents first, root at 0")
        if np.any(self.triangles < 0) or np.any(self.triangles >= len(self.vertices)):
            raise ModelError("hand model: triangle index out of range")
        if np.any(self.skin_bones < 0) or np.any(self.skin_bones >= b):
            raise ModelError("hand model: skin bone index out of range")
        sums = self.skin_weights.sum(axis=1)
        bad = np.flatnonzero(np.abs(sums - 1.0) > 1e-4)
        if len(bad):
            raise ModelError(f"hand model: weights of vertex {bad[0]} sum to {sums[bad[0]]:.4f}, not 1")
        if not np.all(np.isfinite(self.vertices)) or not np.all(np.isfinite(self.bone_rest)):
            raise ModelError("hand model: non-finite rest positions")
        return self

    # ---- persistence -----------------------------------------------------------------
    _ARRAYS = ("bone_parent", "bone_rest", "bone_length", "vertices", "triangles",
               "skin_bones", "skin_weights", "joint_bone", "joint_axis", "joint_param",
               "joint_factor", "keypoint_bone", "keypoint_rest", "canonical")

    def save(self, path: str | Path) -> None:
        arrays = {k: getattr(self, k) for k in self._ARRAYS}
        np.savez_compressed(path, side=self.side, bone_names=np.array(self.bone_names),
                            shape=self.shape.as_array(), **arrays)

    @classmethod
    def load(cls, path: str | Path) -> "HandModel":
        with np.load(path) as z:
            kw = {k: z[k] for k in cls._ARRAYS}
            shape = Shape.from_array(z["shape"]) if "shape" in z.files else Shape()   # (older files: none)
            return cls(side=str(z["side"]), bone_names=tuple(z["bone_names"].tolist()), shape=shape,
                       **kw).validate()

    def scaled(self, scale: float, digit_scale: dict | None = None, shape: Shape | None = None) -> "HandModel":
        """A copy resized about the wrist: `scale` overall, then `shape` (palm length and
        width, thickness: model/shape.py), then `digit_scale` {'index': 1.05, ...} lengthens a
        digit's bones (and the skin that moves with them) along their axes from its base."""
        w = self.wrist
        rest = self.bone_rest.copy()
        rest[:, :3, 3] = w + scale * (rest[:, :3, 3] - w)
        verts = w + scale * (self.vertices - w)
        kps = w + scale * (self.keypoint_rest - w)
        length = self.bone_length * scale
        model = _same_skin(replace(self, bone_rest=rest, vertices=verts, keypoint_rest=kps,
                                   bone_length=length), self)
        if shape is not None and not shape.is_identity:
            model = _reshape(model, shape)
        if digit_scale:
            model = _scale_digits(model, digit_scale)
        return model


def _scale_digits(model: HandModel, digit_scale: dict) -> HandModel:
    """Stretch each named digit's chain about its first joint: a digit's bones, keypoints and
    vertices (by their weight on that digit) move away from the digit's base."""
    rest = model.bone_rest.copy()
    kps = model.keypoint_rest.copy()
    length = model.bone_length.copy()
    for digit, s in digit_scale.items():
        bones = dofs.digit_bones(digit)
        base = model.bone_rest[bones[0], :3, 3]
        rest[bones, :3, 3] = base + s * (model.bone_rest[bones, :3, 3] - base)
        length[bones] *= s
        on = np.isin(model.keypoint_bone, bones)
        kps[on] = base + s * (model.keypoint_rest[on] - base)
    verts = stretch_digit_points(model, digit_scale, model.vertices, model.dense_weights())
    return _same_skin(replace(model, bone_rest=rest, vertices=verts, keypoint_rest=kps,
                              bone_length=length), model)


def _reshape(model: HandModel, shape: Shape) -> HandModel:
    """`model` with palm length, palm width and thickness changed (model/shape.py)."""
    rest, length, kps = shaped_bones(model, shape)
    verts = shaped_points(model, shape, model.vertices, model.dense_weights())
    return _same_skin(replace(model, bone_rest=rest, vertices=verts, keypoint_rest=kps, bone_length=length,
                              shape=model.shape.then(shape)), model)


def _same_skin(model: HandModel, source: HandModel) -> HandModel:
    """`model`, a resized copy of `source`, sharing its dense skin weights (the same skin)."""
    object.__setattr__(model, "_dense_weights", source.dense_weights())
    return model


def stretch_digit_points(model: HandModel, digit_scale: dict, points: np.ndarray,
                         weights: np.ndarray) -> np.ndarray:
    """Rest points (N,3) m with skin weights (N,B) moved as `model.scaled(1, digit_scale)`
    moves its vertices: away from each digit's base by (scale − 1) × their weight on it."""
    out = points.copy()
    for digit, s in digit_scale.items():
        bones = dofs.digit_bones(digit)
        base = model.bone_rest[bones[0], :3, 3]
        share = weights[:, bones].sum(axis=1, keepdims=True)     # (N,1)
        out += share * (s - 1.0) * (points - base)
    return out


# ---- building blocks shared by every way of making a model ------------------------------

def palm_normal(keypoints_rest: np.ndarray, side: str) -> np.ndarray:
    """(3,) unit normal out of the palm (volar side), from wrist, index and little MCPs."""
    k = dofs.KEYPOINT_NAMES
    wrist = keypoints_rest[k.index("wrist")]
    index = keypoints_rest[k.index("index_mcp")]
    little = keypoints_rest[k.index("little_mcp")]
    n = np.cross(index - wrist, little - wrist)
    n = n if side == "right" else -n
    return n / np.linalg.norm(n)


def canonical_rotation(keypoints_rest: np.ndarray, side: str) -> np.ndarray:
    """(3,3) rotation taking rig space to camera axes with the palm facing the camera
    (volar normal -> -z) and the fingers up (wrist -> middle MCP -> -y)."""
    k = dofs.KEYPOINT_NAMES
    n = palm_normal(keypoints_rest, side)
    up = keypoints_rest[k.index("middle_mcp")] - keypoints_rest[k.index("wrist")]
    up = up - n * (up @ n)
    up /= np.linalg.norm(up)
    # rows: where rig-space vectors land. camera -y = up, camera -z = n, x = y × z.
    y_cam, z_cam = -up, -n
    x_cam = np.cross(y_cam, z_cam)
    return np.stack([x_cam, y_cam, z_cam])


def derive_joint_axes(bone_rest: np.ndarray, keypoints_rest: np.ndarray, side: str):
    """Joint tables (joint_bone, joint_axis, joint_param, joint_factor) for `dofs.JOINTS`,
    with axes from the rig's geometry (never from bone roll), in each bone's rest frame.

    flex: long × n (curls towards the palm); abd/thumb_swing: s·n made orthogonal to the
    bone (s = +1 right, -1 left); twist: the bone's long axis; thumb_flex: halfway between
    flex and swing (the thumb's flexion plane is turned by its pronated metacarpal)."""
    n = palm_normal(keypoints_rest, side)
    s = 1.0 if side == "right" else -1.0
    bones, axes, params, factors = [], [], [], []
    for bone_name, kind, param, factor in dofs.JOINTS:
        b = dofs.BONE_INDEX[bone_name]
        long = bone_rest[b, :3, 1] / np.linalg.norm(bone_rest[b, :3, 1])
        flex = np.cross(long, n)
        flex /= np.linalg.norm(flex)
        swing = s * (n - long * (n @ long))
        swing /= np.linalg.norm(swing)
        axis = {
            "flex": flex,
            "abd": swing,
            "thumb_swing": swing,
            "twist": long,
            "thumb_flex": (flex + swing) / np.linalg.norm(flex + swing),
        }[kind]
        r = bone_rest[b, :3, :3]
        local = r.T @ axis / np.linalg.norm(r.T @ axis)   # world -> bone rest frame
        bones.append(b)
        axes.append(local)
        params.append(dofs.PARAM_INDEX[param])
        factors.append(factor)
    return (np.array(bones), np.array(axes), np.array(params), np.array(factors))


def keypoints_from_bones(bone_rest: np.ndarray, bone_length: np.ndarray):
    """(keypoint_bone (21,), keypoint_rest (21,3)) from bone heads and tails (dofs.KEYPOINT_SOURCE)."""
    kb, kp = [], []
    for bone_name, at in dofs.KEYPOINT_SOURCE:
        b = dofs.BONE_INDEX[bone_name]
        head = bone_rest[b, :3, 3]
        kb.append(b)
        axis = bone_rest[b, :3, 1]
        kp.append(head if at == "head" else head + axis * bone_length[b] / np.linalg.norm(axis))
    return np.array(kb), np.array(kp)


def assemble(side, bone_parent, bone_rest, bone_length, vertices, triangles, skin_bones,
             skin_weights, source_bones=None) -> HandModel:
    """Build a validated HandModel from the rig arrays alone: keypoints, joint axes and the
    canonical rotation are derived from geometry. Used by the default hand and by rigs."""
    kb, kp = keypoints_from_bones(bone_rest, bone_length)
    jb, ja, jp, jf = derive_joint_axes(bone_rest, kp, side)
    return HandModel(
        side=side, bone_parent=np.asarray(bone_parent), bone_rest=np.asarray(bone_rest, float),
        bone_length=np.asarray(bone_length, float), vertices=np.asarray(vertices, float),
        triangles=np.asarray(triangles), skin_bones=np.asarray(skin_bones),
        skin_weights=np.asarray(skin_weights, float), joint_bone=jb, joint_axis=ja,
        joint_param=jp, joint_factor=jf, keypoint_bone=kb, keypoint_rest=kp,
        canonical=canonical_rotation(kp, side), source_bones=dict(source_bones or {}),
    ).validate()
