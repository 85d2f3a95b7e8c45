"""Pose-bone channels from target poses, Blender's chain without bpy.

A `Skeleton` is what the bake reads from an armature: bone names, parents and rest
matrices (`bone.matrix_local`, armature space, orthonormal). Blender poses a bone as

    pose_r = pose_parent · rest_parent⁻¹ · rest_r · basis_r        (parents first)

`basis_from_targets` inverts it for the bones given a target pose (F,4,4); bones listed
in `follow` move rigidly with another bone's pose (helpers a control rig drives through
constraints, the metacarpals of a flat glTF rig), every other bone keeps its basis at
identity. `channels_from_basis` splits a basis into the channels of the bone's own rotation
mode (quaternions kept continuous, Euler triples through `rotations.euler_filter`), and
`moving` says whether a channel leaves its rest value (constant rest channels are not keyed).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import rotations

QUATERNION, AXIS_ANGLE = "QUATERNION", "AXIS_ANGLE"
ROTATION_PROP = {QUATERNION: "rotation_quaternion", AXIS_ANGLE: "rotation_axis_angle"}
REST_VALUE = {"location": 0.0, "scale": 1.0}


@dataclass
class Skeleton:
    names: list
    parents: dict                    # name -> parent name or None
    rest: dict                       # name -> (4,4) armature space
    rotation_mode: dict = field(default_factory=dict)   # name -> Blender rotation mode

    def children_first_order(self) -> list:
        """Names, every parent before its children."""
        out, seen = [], set()

        def visit(n):
            if n in seen:
                return
            p = self.parents.get(n)
            if p is not None:
                visit(p)
            seen.add(n)
            out.append(n)
        for n in self.names:
            visit(n)
        return out

    def ancestors(self, name: str) -> list:
        out, p = [], self.parents.get(name)
        while p is not None and p not in out:
            out.append(p)
            p = self.parents.get(p)
        return out


def affine_inverse(m: np.ndarray) -> np.ndarray:
    """(...,4,4) inverse of affine matrices (last row 0 0 0 1), by the 3×3 adjugate: no
    LAPACK call per matrix (np.linalg.inv on a batch of small matrices is slow)."""
    m = np.asarray(m, float)
    a = m[..., :3, :3]
    c0 = np.cross(a[..., :, 1], a[..., :, 2])
    c1 = np.cross(a[..., :, 2], a[..., :, 0])
    c2 = np.cross(a[..., :, 0], a[..., :, 1])
    det = np.sum(a[..., :, 0] * c0, axis=-1)
    inv_a = np.stack([c0, c1, c2], axis=-2) / det[..., None, None]
    out = np.zeros(m.shape)
    out[..., :3, :3] = inv_a
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", inv_a, m[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def poses_from_targets(skel: Skeleton, targets: dict, follow: dict | None = None,
                       n: int | None = None) -> dict:
    """{name: (F,4,4) pose} for every bone: targets as given, `follow` bones rigid with the
    pose of the bone they follow (pose_f · rest_f⁻¹ · rest_u), the others on the chain with
    an identity basis."""
    follow = follow or {}
    if n is None:
        n = len(next(iter(targets.values()))) if targets else 1
    pose = {}
    pending_follow = {}
    for name in skel.children_first_order():
        if name in targets:
            pose[name] = np.broadcast_to(targets[name], (n, 4, 4))
            continue
        if name in follow and follow[name] in targets:
            f = follow[name]
            pose[name] = pose_or_target(pose, targets, f, n) @ (
                np.linalg.inv(skel.rest[f]) @ skel.rest[name])
            continue
        if name in follow:
            pending_follow[name] = follow[name]
        p = skel.parents.get(name)
        if p is None:
            pose[name] = np.broadcast_to(skel.rest[name], (n, 4, 4))
        else:
            pose[name] = pose[p] @ (np.linalg.inv(skel.rest[p]) @ skel.rest[name])
    for name, f in pending_follow.items():          # following a bone that is not targeted
        pose[name] = pose[f] @ (np.linalg.inv(skel.rest[f]) @ skel.rest[name])
    return pose


def pose_or_target(pose: dict, targets: dict, name: str, n: int) -> np.ndarray:
    return pose[name] if name in pose else np.broadcast_to(targets[name], (n, 4, 4))


def basis_from_targets(skel: Skeleton, targets: dict, follow: dict | None = None) -> dict:
    """{targeted bone: (F,4,4) basis} solving Blender's chain for each target pose."""
    if not targets:
        return {}
    n = len(next(iter(targets.values())))
    pose = poses_from_targets(skel, targets, follow, n)
    out = {}
    for name in targets:
        p = skel.parents.get(name)
        if p is None:
            chain = np.broadcast_to(skel.rest[name], (n, 4, 4))
        else:
            chain = pose[p] @ (np.linalg.inv(skel.rest[p]) @ skel.rest[name])
        out[name] = affine_inverse(chain) @ pose[name]
    return out


def decompose(m: np.ndarray):
    """(F,4,4) -> location (F,3), rotation (F,3,3), scale (F,3) (column norms)."""
    m = np.asarray(m, float)
    loc = m[:, :3, 3]
    lin = m[:, :3, :3]
    scale = np.linalg.norm(lin, axis=1)
    rot = rotations.nearest_rotation(lin / scale[:, None, :])
    return loc, rot, scale


def rotation_channels(rot: np.ndarray, mode: str):
    """(F,3,3) -> (data path suffix, (F,k) values) in Blender rotation `mode`, continuous."""
    if mode == QUATERNION:
        return "rotation_quaternion", rotations.continuous_quaternions(
            rotations.quaternions_from_matrices(rot))
    if mode == AXIS_ANGLE:
        q = rotations.continuous_quaternions(rotations.quaternions_from_matrices(rot))
        s = np.linalg.norm(q[:, 1:], axis=1)
        angle = 2 * np.arctan2(s, q[:, 0])
        axis = np.where(s[:, None] > 1e-12, q[:, 1:] / np.maximum(s, 1e-12)[:, None], [0, 1, 0])
        return "rotation_axis_angle", np.column_stack([angle, axis])
    return "rotation_euler", rotations.euler_filter(rotations.euler_from_matrices(rot, mode), mode)


def rotation_matrices(values: np.ndarray, mode: str) -> np.ndarray:
    """Inverse of `rotation_channels`: (F,k) channel values -> (F,3,3)."""
    values = np.asarray(values, float)
    if mode == QUATERNION:
        return rotations.matrices_from_quaternions(values)
    if mode == AXIS_ANGLE:
        angle, axis = values[:, 0], values[:, 1:]
        axis = axis / np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-12)
        q = np.column_stack([np.cos(angle / 2), axis * np.sin(angle / 2)[:, None]])
        return rotations.matrices_from_quaternions(q)
    return rotations.matrices_from_euler(values, mode)


def rest_rotation_value(prop: str, size: int) -> np.ndarray:
    if prop == "rotation_quaternion":
        return np.array([1.0, 0.0, 0.0, 0.0])
    if prop == "rotation_axis_angle":
        return np.array([0.0, 0.0, 1.0, 0.0])
    return np.full(size, REST_VALUE.get(prop, 0.0))


def channels_from_basis(basis: np.ndarray, mode: str = QUATERNION,
                        parts=("location", "rotation", "scale")) -> dict:
    """(F,4,4) basis -> {data path suffix: (F,k)} for the `parts` asked, the rotation in
    the bone's own rotation `mode` (QUATERNION, AXIS_ANGLE or an Euler order)."""
    loc, rot, scale = decompose(basis)
    out = {}
    if "location" in parts:
        out["location"] = loc
    if "rotation" in parts:
        prop, values = rotation_channels(rot, mode)
        out[prop] = values
    if "scale" in parts:
        out["scale"] = scale
    return out


def moving(prop: str, values: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """(k,) bool: which components of a channel ever leave their rest value by > tol (a
    quaternion or axis-angle channel moves as a whole: all components or none)."""
    values = np.asarray(values, float)
    rest = rest_rotation_value(prop, values.shape[1]) if prop.startswith("rotation") \
        else np.full(values.shape[1], REST_VALUE.get(prop, 0.0))
    if prop == "rotation_axis_angle":
        moves = np.abs(values[:, 0]).max() > tol
        return np.full(4, moves)
    dev = np.abs(values - rest).max(axis=0) > tol
    if prop == "rotation_quaternion":
        return np.full(4, bool(dev.any()))
    return dev
