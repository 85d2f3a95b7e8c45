"""Procedurally varied hands, far from the built-in one, for evaluation renders.

The built-in hand (model/default_hand.py) has one set of proportions. `HandShape` changes
them: palm length and width, each digit's length, digit thickness, the fan of the fingers,
the line the knuckles sit on (an arched or flat MCP row) and knuckles that bulge. The mesh is
built the built-in hand's way (a smooth union of capsules, surface nets, weights to the
nearest bones; its helpers are reused), plus a sphere at every knuckle for `knuckle_bulge`,
so a varied hand is skinned, posed and keypointed like any rig. Its keypoints are its own
bones' heads and tips.

`random_shape(rng)` draws one: each factor uniform in ±`spread` (0.25: ±25 %).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from functools import lru_cache

import numpy as np

from ..model import default_hand as dh
from ..model import dofs
from ..model.surface_nets import surface_nets
from .other_hands import OtherHand, rig_from_joints


@dataclass(frozen=True)
class HandShape:
    """Factors on the built-in hand's proportions (1 = the built-in hand)."""

    hand_length: float = 0.19             # m, wrist crease to middle fingertip before the factors
    palm_length: float = 1.0              # metacarpals and carpus
    palm_width: float = 1.0               # MCP spread across the palm
    finger_length: tuple = (1.0, 1.0, 1.0, 1.0, 1.0)   # per digit (thumb, index, .., little)
    thickness: float = 1.0                # digit radii
    fan: float = 1.0                      # the fingers' splay angles
    knuckle_arch: float = 0.0             # m at 0.19: the middle MCP ahead of a straight index-little line
    knuckle_bulge: float = 0.0            # extra knuckle sphere radius, share of the digit radius
    thumb_base: tuple = (0.0, 0.0, 0.0)   # m at 0.19: the thumb's CMC moved
    name: str = field(default="varied", compare=False)

    def describe(self) -> str:
        d = asdict(self)
        fl = "/".join(f"{x:.2f}" for x in self.finger_length)
        return (f"palm {d['palm_length']:.2f}x{d['palm_width']:.2f}, digits {fl}, thick "
                f"{self.thickness:.2f}, fan {self.fan:.2f}, arch {self.knuckle_arch * 1000:+.0f} mm, "
                f"bulge {self.knuckle_bulge:.2f}")


def random_shape(rng: np.random.Generator, spread: float = 0.25, name: str = "varied") -> HandShape:
    """A hand with each proportion drawn uniform within ±spread of the built-in one, and
    knuckles arched or flat, bulging or not."""
    def u(n=None):
        return 1.0 + rng.uniform(-spread, spread, n)
    return HandShape(hand_length=float(0.19 * rng.uniform(0.9, 1.1)), palm_length=float(u()),
                     palm_width=float(u()), finger_length=tuple(float(x) for x in u(5)),
                     thickness=float(u()), fan=float(rng.uniform(0.5, 1.8)),
                     knuckle_arch=float(rng.uniform(-0.004, 0.008)),
                     knuckle_bulge=float(rng.uniform(0.0, 0.35)),
                     thumb_base=tuple(float(x) for x in rng.uniform(-0.006, 0.006, 3)), name=name)


def _skeleton(shape: HandShape):
    """Right-hand bone heads and tails {name: (3,)} m and digit radii {name: (2,)} m."""
    L = shape.hand_length
    s = L / 0.19
    fl = dict(zip(dofs.DIGITS, shape.finger_length))
    carpus = dh._CARPUS * shape.palm_length
    heads, tails, radii = {}, {}, {}
    mid_mcp = None
    for f in dofs.FINGERS:
        ratios = dh.SEGMENT_RATIOS[f]
        fan = np.deg2rad(dh._FAN_DEG[f] * shape.fan)
        direction = np.array([-np.sin(fan), np.cos(fan), 0.0])
        arch = shape.knuckle_arch * s * (1.0 - (dh._MCP_X[f] / 0.026) ** 2)
        head = np.array([dh._MCP_X[f] * s * shape.palm_width,
                         (carpus + ratios[0] * shape.palm_length) * L + arch, 0.0])
        if f == "middle":
            mid_mcp = head
        for k, (ratio, droop) in enumerate(zip(ratios[1:], (0.0, -0.06, -0.06)), start=1):
            direction = direction + np.array([0, 0, droop])
            name = f"{f}{k}"
            heads[name] = head
            tails[name] = head = head + direction / np.linalg.norm(direction) * ratio * L * fl[f]
            radii[name] = dh._RADIUS[f] * s * shape.thickness * np.array(
                [1.0 - 0.08 * (k - 1), 0.92 - 0.08 * (k - 1)])
    heads["palm"], tails["palm"] = np.zeros(3), mid_mcp
    head = (np.array([-0.018 * shape.palm_width, 0.022 * shape.palm_length, -0.006])
            + np.asarray(shape.thumb_base)) * s
    direction = np.array([-0.62, 0.75, -0.22])
    for k, (ratio, turn) in enumerate(zip(dh.SEGMENT_RATIOS["thumb"], (0.0, 0.22, 0.12)), start=1):
        direction = direction / np.linalg.norm(direction) + np.array([turn, 0.0, -0.05 * k])
        name = f"thumb{k}"
        heads[name] = head
        tails[name] = head = head + direction / np.linalg.norm(direction) * ratio * L * fl["thumb"]
        radii[name] = dh._RADIUS["thumb"] * s * shape.thickness * np.array(
            [1.25 if k == 1 else 1.0 - 0.07 * (k - 2), 1.0 - 0.07 * (k - 1)])
    return heads, tails, radii


def _capsules(shape: HandShape, heads, tails, radii):
    """(a (C,3), b (C,3), ra (C,), rb (C,)) m: digits, palm, thenar and knuckle spheres."""
    s = shape.hand_length / 0.19
    a, b, ra, rb = [], [], [], []
    for name, (r0, r1) in radii.items():
        tail = tails[name]
        if name.endswith("3"):
            axis = (tails[name] - heads[name]) / np.linalg.norm(tails[name] - heads[name])
            tail = tail - axis * r1 * 0.9
        a.append(heads[name]), b.append(tail), ra.append(r0), rb.append(r1)
        if shape.knuckle_bulge > 0 and not name.startswith("thumb1"):
            a.append(heads[name]), b.append(heads[name] + 1e-4), ra.append(r0 * (1 + shape.knuckle_bulge))
            rb.append(r0 * (1 + shape.knuckle_bulge))
    w = shape.palm_width
    pt = 0.0125 * s * np.sqrt(shape.thickness)
    for f in dofs.FINGERS:
        mcp = heads[f"{f}1"]
        base = np.array([mcp[0] * 0.7, 0.012 * s * shape.palm_length, 0.0])
        a.append(base), b.append(mcp - np.array([0, 0.004 * s, 0])), ra.append(pt), rb.append(pt * 0.88)
    a.append(np.array([-0.020 * w, 0.006, 0.0]) * s), b.append(np.array([0.020 * w, 0.006, 0.0]) * s)
    ra.append(pt), rb.append(pt)
    t_head, t_tail = heads["thumb1"], tails["thumb1"]
    a.append(t_head + np.array([0.008, 0.0, 0.0]) * s)
    b.append(t_head + (t_tail - t_head) * 0.7 + np.array([0.006, 0, -0.002]) * s)
    ra.append(0.0145 * s * shape.thickness), rb.append(0.011 * s * shape.thickness)
    return np.array(a), np.array(b), np.array(ra), np.array(rb)


@lru_cache(maxsize=16)
def varied_hand(shape: HandShape, side: str = "right", voxel: float = 0.0032) -> OtherHand:
    """The hand of `shape` for `side`, rigged, skinned and posable (cached per shape)."""
    heads, tails, radii = _skeleton(shape)
    s = shape.hand_length / 0.19
    caps = _capsules(shape, heads, tails, radii)

    def sdf(p):
        d, _ = dh._capsule_distance(dh._palm_flatten(p, s * shape.palm_length), *caps)
        return dh._smooth_min(d, 0.0035 * s)

    lo = np.array([-0.11, -0.03, -0.075]) * s * max(1.0, shape.palm_width, max(shape.finger_length))
    hi = np.array([0.07, 0.25, 0.04]) * s * max(1.0, shape.palm_length, max(shape.finger_length))
    verts, tris = surface_nets(sdf, lo, hi, voxel * s)
    names = dofs.MODEL_BONES
    rest = np.stack([np.eye(4)] * len(names))
    for i, n in enumerate(names):
        rest[i] = dh._frame(tails[n] - heads[n], heads[n])
    length = np.array([np.linalg.norm(tails[n] - heads[n]) for n in names])
    bones, weights = dh._skin_weights(verts, rest, length, shape.hand_length)
    if side == "left":
        flip = np.array([-1.0, 1.0, 1.0])
        heads = {k: v * flip for k, v in heads.items()}
        tails = {k: v * flip for k, v in tails.items()}
        verts, tris = verts * flip, tris[:, ::-1]
    model = rig_from_joints(side, heads, tails, verts, tris, bones, weights)
    return OtherHand(name=f"{shape.name}-{side}", model=model)
