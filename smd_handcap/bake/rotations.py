"""Rotation conversions for the bake: (…,3,3) matrices <-> quaternions (w, x, y, z) and
Blender's Euler orders, with continuity along time (axis 0).

Blender's Euler convention: order 'XYZ' means R = Rz · Ry · Rx (X applied first), angles in
radians, channels stored as (x, y, z) whatever the order. `euler_filter` makes a sequence of
Euler triples continuous the way Blender's Euler filter and `Euler.make_compatible` do: each
angle moved by whole turns to the nearest of the previous frame's, and the other Euler
triple of the same rotation (a + π, π − b, c + π in the order's axes) taken when it is nearer.
"""
from __future__ import annotations

import numpy as np

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_AXIS = {"X": 0, "Y": 1, "Z": 2}


def quaternions_from_matrices(rot: np.ndarray) -> np.ndarray:
    """(...,3,3) rotation matrices -> (...,4) unit quaternions (w, x, y, z)."""
    r = np.asarray(rot, float)
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    q = np.stack([
        np.sqrt(np.maximum(0.0, 1 + m00 + m11 + m22)) / 2,
        np.sqrt(np.maximum(0.0, 1 + m00 - m11 - m22)) / 2,
        np.sqrt(np.maximum(0.0, 1 - m00 + m11 - m22)) / 2,
        np.sqrt(np.maximum(0.0, 1 - m00 - m11 + m22)) / 2], -1)
    q[..., 1] = np.copysign(q[..., 1], r[..., 2, 1] - r[..., 1, 2])
    q[..., 2] = np.copysign(q[..., 2], r[..., 0, 2] - r[..., 2, 0])
    q[..., 3] = np.copysign(q[..., 3], r[..., 1, 0] - r[..., 0, 1])
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def matrices_from_quaternions(q: np.ndarray) -> np.ndarray:
    """(...,4) quaternions (w, x, y, z), normalised first (as Blender does) -> (...,3,3)."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1
    ).reshape(q.shape[:-1] + (3, 3))


def continuous_quaternions(q: np.ndarray) -> np.ndarray:
    """(F,...,4): flip signs along axis 0 so consecutive quaternions have a dot >= 0."""
    q = np.array(q, float)
    if len(q) < 2:
        return q
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    q[1:] *= flips[..., None]
    return q


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(np.shape(angle) + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., j, i] = s
    out[..., i, j] = -s
    return out


def matrices_from_euler(e: np.ndarray, order: str = "XYZ") -> np.ndarray:
    """(...,3) Euler (x, y, z) radians in Blender's `order` -> (...,3,3)."""
    e = np.asarray(e, float)
    m = np.broadcast_to(np.eye(3), e.shape[:-1] + (3, 3))
    for ax in order:                       # first axis applied first: R = R3 · R2 · R1
        a = _AXIS[ax]
        m = _axis_rotation(a, e[..., a]) @ m
    return m


def euler_from_matrices(rot: np.ndarray, order: str = "XYZ") -> np.ndarray:
    """(...,3,3) -> (...,3) Euler (x, y, z) in Blender's `order` (the middle angle in
    [-π/2, π/2]); `euler_filter` makes a sequence continuous."""
    if order not in EULER_ORDERS:
        raise ValueError(f"unknown Euler order {order!r}")
    r = np.asarray(rot, float)
    i, j, k = (_AXIS[c] for c in order)    # R = Rk · Rj · Ri
    parity = 1.0 if (j - i) % 3 == 1 else -1.0
    # R[k,i] = -parity·sin(b) for R = Rk Rj Ri with (i,j,k) cyclic (parity +1)
    sb = np.clip(-parity * r[..., k, i], -1.0, 1.0)
    b = np.arcsin(sb)
    a = np.arctan2(parity * r[..., k, j], r[..., k, k])
    c = np.arctan2(parity * r[..., j, i], r[..., i, i])
    out = np.empty(r.shape[:-2] + (3,))
    out[..., i], out[..., j], out[..., k] = a, b, c
    return out


def _wrap_near(a: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return a + 2 * np.pi * np.round((ref - a) / (2 * np.pi))


def euler_filter(e: np.ndarray, order: str = "XYZ") -> np.ndarray:
    """(F,3) Euler triples of one rotation channel -> the same rotations, continuous in time
    (Blender's Euler filter: whole turns, and the flipped triple when nearer)."""
    e = np.array(e, float)
    if len(e) < 2:
        return e
    i, j, k = (_AXIS[c] for c in order)
    for f in range(1, len(e)):
        prev = e[f - 1]
        a = _wrap_near(e[f], prev)
        flip = e[f].copy()
        flip[i] += np.pi
        flip[j] = np.pi - flip[j]
        flip[k] += np.pi
        b = _wrap_near(flip, prev)
        e[f] = a if np.sum(np.abs(a - prev)) <= np.sum(np.abs(b - prev)) else b
    return e


def nearest_rotation(m: np.ndarray) -> np.ndarray:
    """(...,3,3) -> the nearest rotation (polar decomposition)."""
    u, _, vt = np.linalg.svd(np.asarray(m, float))
    r = u @ vt
    neg = np.linalg.det(r) < 0
    if np.any(neg):
        u = u.copy()
        u[neg, :, -1] *= -1
        r = u @ vt
    return r


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(...,3,3) x2 -> (...) the angle of a⁻¹·b, radians."""
    t = np.einsum("...ji,...ji->...", a, b)
    return np.arccos(np.clip((t - 1.0) / 2.0, -1.0, 1.0))
