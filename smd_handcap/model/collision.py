"""The thumb may not go through the palm or the fingers: spheres, capsules and a penetration cost.

The depth objective only sees surfaces, so a thumb out of sight (behind the palm of a hand
seen from the back, inside a fist) can swing *into* the palm or the curled fingers and stay
there: its points are hidden, nothing pulls them out. The thumb's two phalanges are three
spheres each (head, middle, tail of the bone, with the bone's radius); the palm is four
capsules from the wrist to the finger MCPs, each finger phalanx one capsule on its bone
(the last one stops a radius short of the tip, which is the skin's end); radii are
measured on the rig's own mesh. A penetration p = r_sphere + r_capsule − |c − x| − slack
of a sphere centre c into a capsule (closest point x on its segment) costs ½ w p²; both
points are rigid on their bones, so their Jacobians come from the same
`kinematics.jacobian_rows` as the surface points.

`slack` per pair is whatever the rig already overlaps in the rest pose (+2 mm), so a rig
whose thumb sits close to the palm or the index is not pushed away from its own rest shape.
Shapes: spheres S = 6, capsules C = 4 palm + 12 finger, pairs S·C flattened sphere-major.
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
    """Thumb spheres against palm and finger capsules, in rest pose and packed for posing."""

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
        heads, tails, cap_bone, cap_radius = _capsule_segments(model)
        self.capsule_rest = np.stack([heads, tails], 1)                       # (C,2,3) rig m
        self.capsule_bone = cap_bone
        self.capsule_radius = cap_radius
        self.sphere_radius = np.array([_radius(model, b) for b in self.sphere_bone])
        # the rest points packed once (kinematics.pack_points): spheres, capsule heads, tails
        pts = np.concatenate([self.sphere_rest, heads, tails])
        bones = np.concatenate([self.sphere_bone, cap_bone, cap_bone])
        self._packed = kinematics.pack_points(pts, np.eye(model.n_bones)[bones])   # (4B,S+2C)
        self._packed_t = np.ascontiguousarray(self._packed.T)
        self.slack = np.zeros((len(centres), len(cap_bone)))
        rest = self.penetration(kinematics.skinning_matrices(model, np.zeros(dofs.N_PARAMS)))[0]
        self.slack = np.maximum(rest, 0.0) + SLACK

    def penetration(self, skinning: np.ndarray, scale: float = 1.0):
        """(pen (S,C) m, t (S,C) place of the closest capsule point (0 = wrist), c − x
        (S,C,3) m, |c − x| (S,C) m) at skinning matrices (B,3,4) (of the scaled hand)."""
        pts = self._packed_t @ skinning.transpose(0, 2, 1).reshape(-1, 3)      # (S+2C,3) posed
        s, n_caps = len(self.sphere_bone), len(self.capsule_bone)
        c, q0, q1 = pts[:s], pts[s:s + n_caps], pts[s + n_caps:]
        d = q1 - q0                                                            # (C,3)
        r = c[:, None, :] - q0[None]                                           # (S,C,3)
        t = np.add.reduce(r * d, -1) / np.add.reduce(d * d, -1)
        t = np.minimum(np.maximum(t, 0.0), 1.0)
        diff = r - t[..., None] * d
        dist = np.sqrt(np.add.reduce(diff * diff, -1))
        pen = scale * (self.sphere_radius[:, None] + self.capsule_radius[None]) - dist - self.slack
        return pen, t, diff, dist

    def packed_pairs(self, flat: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(4B,2K) packed rest points of pairs `flat` (K,) (indices into (S,C)): the sphere
        centres, then the closest capsule points (head + t (tail − head) packs as the
        same blend of the packed head and tail: both are on the capsule's bone)."""
        s, n_caps = len(self.sphere_bone), len(self.capsule_bone)
        i, j = np.divmod(flat, n_caps)
        head, tail = self._packed[:, s + j], self._packed[:, s + n_caps + j]
        return np.concatenate([self._packed[:, i], head + t * (tail - head)], axis=1)


def _capsule_segments(model: HandModel):
    """Palm capsules (wrist to each finger MCP) and one capsule per finger phalanx:
    heads (C,3), tails (C,3) rig m, bones (C,), radii (C,) m."""
    kp = model.keypoint_rest
    k = dofs.KEYPOINT_NAMES
    wrist = kp[k.index("wrist")]
    mcps = kp[[k.index(f"{f}_mcp") for f in dofs.FINGERS]]
    heads, tails = list(np.broadcast_to(wrist, mcps.shape)), list(mcps)
    bones = [dofs.BONE_INDEX["palm"]] * len(mcps)
    radii = list(_palm_radii(model, np.stack([heads, tails], 1)))
    for f in dofs.FINGERS:
        joints = [kp[k.index(f"{f}_{j}")] for j in ("mcp", "pip", "dip", "tip")]
        for n in range(3):
            bone = dofs.BONE_INDEX[f"{f}{n + 1}"]
            r = _radius(model, bone)
            head, tail = joints[n], joints[n + 1]
            if n == 2:                                   # the tip keypoint is the skin's end
                d = tail - head
                tail = tail - d * min(r / max(float(np.linalg.norm(d)), 1e-9), 0.5)
            heads.append(head)
            tails.append(tail)
            bones.append(bone)
            radii.append(r)
    return np.array(heads), np.array(tails), np.array(bones), np.array(radii)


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
