"""The thumb may not go through the palm: spheres, capsules and a penetration cost.

The depth objective only sees surfaces, so a thumb out of sight (behind the palm of a hand
seen from the back) can swing *into* the palm and stay there: its points are hidden,
nothing pulls them out. The thumb's two phalanges are three spheres each (head, middle,
tail of the bone, with the bone's radius), the palm four capsules from the wrist to the
finger MCPs; radii are measured on the rig's own mesh. A penetration
p = r_sphere + r_capsule − |c − x| − slack of a sphere centre c into a capsule (closest
point x on its segment) costs ½ w p²; both points are rigid on their bones, so their
Jacobians come from the same `kinematics.jacobian_rows` as the surface points.

`slack` per pair is whatever the rig already overlaps in the rest pose (+2 mm), so a rig
whose thumb sits close to the palm is not pushed away from its own rest shape. The thumb
against the fingers is left out: the benchmark's synthetic fists have the thumb 12-15 mm
inside the curled fingers, a pose such a cost would rightly refuse.
Shapes: spheres S = 6, capsules C = 4, pairs S·C flattened sphere-major.
"""
from __future__ import annotations

import weakref

import numpy as np

from . import dofs, kinematics
from .hand_model import HandModel

SLACK = 0.002          # m of overlap allowed beyond the rest pose's own
NEAR = 0.005           # m: pairs closer than this at a visibility pass are linearised there
_ALONG = (0.0, 0.5, 1.0)   # sphere centres along each thumb phalanx

_CACHE: "weakref.WeakKeyDictionary[HandModel, Capsules]" = weakref.WeakKeyDictionary()


def capsules_of(model: HandModel) -> "Capsules":
    """The model's spheres and capsules, built once per model (radii from its mesh)."""
    caps = _CACHE.get(model)
    if caps is None:
        caps = _CACHE[model] = Capsules(model)
    return caps


class Capsules:
    """Thumb spheres against palm capsules, in rest pose and packed for posing."""

    def __init__(self, model: HandModel):
        kp = model.keypoint_rest
        k = dofs.KEYPOINT_NAMES
        centres, sphere_bone = [], []
        for bone, head_name, tail_name in (("thumb2", "thumb_mcp", "thumb_ip"),
                                           ("thumb3", "thumb_ip", "thumb_tip")):
            head, tail = kp[k.index(head_name)], kp[k.index(tail_name)]
            for f in _ALONG:
                centres.append(head + f * (tail - head))
                sphere_bone.append(dofs.BONE_INDEX[bone])
        self.sphere_rest = np.array(centres)                                  # (S,3) rig m
        self.sphere_bone = np.array(sphere_bone)
        wrist = kp[k.index("wrist")]
        mcps = kp[[k.index(f"{f}_mcp") for f in dofs.FINGERS]]
        self.palm_rest = np.stack([np.broadcast_to(wrist, mcps.shape), mcps], 1)   # (C,2,3)
        self.sphere_radius = np.array([_radius(model, b) for b in self.sphere_bone])
        palm = dofs.BONE_INDEX["palm"]
        self.palm_radius = _palm_radii(model, self.palm_rest)
        # the rest points packed once (kinematics.pack_points): spheres, palm heads, tails
        pts = np.concatenate([self.sphere_rest, self.palm_rest[:, 0], self.palm_rest[:, 1]])
        bones = np.concatenate([self.sphere_bone, np.full(2 * len(mcps), palm)])
        self._packed = kinematics.pack_points(pts, np.eye(model.n_bones)[bones])   # (4B,S+2C)
        self._packed_t = np.ascontiguousarray(self._packed.T)
        self.slack = np.zeros((len(centres), len(mcps)))
        rest = self.penetration(kinematics.skinning_matrices(model, np.zeros(dofs.N_PARAMS)))[0]
        self.slack = np.maximum(rest, 0.0) + SLACK

    def penetration(self, skinning: np.ndarray, scale: float = 1.0):
        """(pen (S,C) m, t (S,C) place of the closest capsule point (0 = wrist), c − x
        (S,C,3) m, |c − x| (S,C) m) at skinning matrices (B,3,4) (of the scaled hand)."""
        pts = self._packed_t @ skinning.transpose(0, 2, 1).reshape(-1, 3)      # (S+2C,3) posed
        s, n_caps = len(self.sphere_bone), len(self.palm_rest)
        c, q0, q1 = pts[:s], pts[s:s + n_caps], pts[s + n_caps:]
        d = q1 - q0                                                            # (C,3)
        r = c[:, None, :] - q0[None]                                           # (S,C,3)
        t = np.add.reduce(r * d, -1) / np.add.reduce(d * d, -1)
        t = np.minimum(np.maximum(t, 0.0), 1.0)
        diff = r - t[..., None] * d
        dist = np.sqrt(np.add.reduce(diff * diff, -1))
        pen = scale * (self.sphere_radius[:, None] + self.palm_radius[None]) - dist - self.slack
        return pen, t, diff, dist

    def packed_pairs(self, flat: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(4B,2K) packed rest points of pairs `flat` (K,) (indices into (S,C)): the sphere
        centres, then the closest capsule points (head + t (tail − head) packs as the
        same blend of the packed head and tail)."""
        s, n_caps = len(self.sphere_bone), len(self.palm_rest)
        i, j = np.divmod(flat, n_caps)
        head, tail = self._packed[:, s + j], self._packed[:, s + n_caps + j]
        return np.concatenate([self._packed[:, i], head + t * (tail - head)], axis=1)


def _radius(model: HandModel, bone: int) -> float:
    """Median distance m of the vertices dominated by `bone` to the bone's segment."""
    dominant = np.argmax(model.dense_weights(), axis=1) == bone
    if not dominant.any():
        return 0.0
    return float(np.median(_point_segment_distance(model.vertices[dominant], *_bone_segment(model, bone))))


def _bone_segment(model: HandModel, bone: int):
    """(head, tail) rest positions m of a bone from its rest matrix and length."""
    m = model.bone_rest[bone]
    return m[:3, 3], m[:3, 3] + m[:3, 1] * model.bone_length[bone]


def _palm_radii(model: HandModel, segments: np.ndarray) -> np.ndarray:
    """(C,) median distance of the palm's vertices to their nearest palm segment, m."""
    palm = np.argmax(model.dense_weights(), axis=1) == dofs.BONE_INDEX["palm"]
    v = model.vertices[palm]
    dist = np.stack([_point_segment_distance(v, a, b) for a, b in segments], 1)
    nearest = np.argmin(dist, 1)
    return np.array([np.median(dist[nearest == c, c]) if np.any(nearest == c) else 0.0
                     for c in range(len(segments))])


def _point_segment_distance(x, a, b):
    """(N,) distance of points x (N,3) to segment a-b."""
    d = b - a
    t = np.clip((x - a) @ d / max(float(d @ d), 1e-12), 0, 1)
    return np.linalg.norm(x - (a + t[:, None] * d), axis=1)
