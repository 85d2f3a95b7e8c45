"""The built-in hand: a procedural, anthropometric rigged hand (armature + skin + weights).

Bone lengths follow Buchholz, Armstrong & Goldstein (1992), segment length / hand length,
scaled by `hand_length` (wrist crease to middle fingertip). The skin is one closed mesh
around a smooth union of tapered capsules (surface nets), weighted to the nearest bones with
at most 3 influences.

Rig space (Blender-like): wrist at the origin, fingers along +y, back of the hand +z, so the
palm faces −z; a right hand has its thumb towards −x, a left hand is its mirror image.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import dofs
from .hand_model import HandModel, assemble
from .surface_nets import surface_nets

# Buchholz et al. 1992: (metacarpal, proximal, middle, distal) / hand length; thumb has 3.
SEGMENT_RATIOS = {
    "thumb": (0.251, 0.196, 0.158),
    "index": (0.374, 0.265, 0.143, 0.097),
    "middle": (0.373, 0.277, 0.170, 0.108),
    "ring": (0.336, 0.259, 0.165, 0.107),
    "little": (0.295, 0.206, 0.117, 0.093),
}
# palm layout for a 0.19 m right hand: MCP x (m) and finger fan angle (deg, about +z)
_MCP_X = {"index": -0.026, "middle": -0.008, "ring": 0.010, "little": 0.026}
_FAN_DEG = {"index": 4.0, "middle": 0.0, "ring": -4.0, "little": -9.0}
# digit radius at the proximal phalanx for a 0.19 m hand, m; tapers towards the tip
_RADIUS = {"thumb": 0.0105, "index": 0.0095, "middle": 0.0097, "ring": 0.0090, "little": 0.0080}
_CARPUS = 0.07          # share of hand length from the wrist crease to the metacarpal bases


def _frame(y: np.ndarray, head: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Bone matrix (4,4): +y along the bone, +z as close to `up` as possible (dorsal)."""
    y = y / np.linalg.norm(y)
    x = np.cross(y, up)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, head
    return m


def _skeleton(hand_length: float):
    """Right-hand skeleton: bone_parent (16,), bone_rest (16,4,4), bone_length (16,), radii (16,2)."""
    s = hand_length / 0.19
    rest, length, parent, radii = {}, {}, {}, {}
    # the palm bone runs from the wrist to the middle MCP
    mid_mcp_y = (_CARPUS + SEGMENT_RATIOS["middle"][0]) * hand_length
    rest["palm"] = _frame(np.array([0, 1.0, 0]), np.zeros(3))
    length["palm"] = mid_mcp_y
    parent["palm"] = None
    for f in dofs.FINGERS:
        ratios = SEGMENT_RATIOS[f]
        fan = np.deg2rad(_FAN_DEG[f])
        direction = np.array([-np.sin(fan), np.cos(fan), 0.0])
        head = np.array([_MCP_X[f] * s, (_CARPUS + ratios[0]) * hand_length, 0.0])
        # a gentle natural curl in the rest pose keeps the mesh and joints realistic
        for k, (ratio, droop) in enumerate(zip(ratios[1:], (0.0, -0.06, -0.06)), start=1):
            direction = direction + np.array([0, 0, droop])
            name = f"{f}{k}"
            rest[name] = _frame(direction, head)
            length[name] = ratio * hand_length
            parent[name] = "palm" if k == 1 else f"{f}{k - 1}"
            radii[name] = _RADIUS[f] * s * np.array([1.0 - 0.08 * (k - 1), 0.92 - 0.08 * (k - 1)])
            head = head + rest[name][:3, 1] * length[name]
    # thumb: metacarpal from the carpus, out towards -x, forward and a little palmar
    head = np.array([-0.018, 0.022, -0.006]) * s
    direction = np.array([-0.62, 0.75, -0.22])
    for k, (ratio, turn) in enumerate(zip(SEGMENT_RATIOS["thumb"], (0.0, 0.22, 0.12)), start=1):
        direction = direction / np.linalg.norm(direction) + np.array([turn, 0.0, -0.05 * k])
        name = f"thumb{k}"
        rest[name] = _frame(direction, head, up=(0.35, 0.0, 1.0))
        length[name] = ratio * hand_length
        parent[name] = "palm" if k == 1 else f"thumb{k - 1}"
        radii[name] = _RADIUS["thumb"] * s * np.array([1.25 if k == 1 else 1.0 - 0.07 * (k - 2),
                                                       1.0 - 0.07 * (k - 1)])
        head = head + rest[name][:3, 1] * length[name]
    names = dofs.MODEL_BONES
    bone_parent = np.array([-1 if parent[n] is None else names.index(parent[n]) for n in names])
    bone_rest = np.stack([rest[n] for n in names])
    bone_length = np.array([length[n] for n in names])
    return bone_parent, bone_rest, bone_length, radii


def _capsules(bone_rest, bone_length, radii, hand_length):
    """Tapered capsules (a (C,3), b (C,3), ra (C,), rb (C,)) whose smooth union is the hand."""
    s = hand_length / 0.19
    a, b, ra, rb = [], [], [], []
    names = dofs.MODEL_BONES
    for name, (r0, r1) in radii.items():
        i = names.index(name)
        head = bone_rest[i, :3, 3]
        tail = head + bone_rest[i, :3, 1] * bone_length[i]
        if name.endswith("3"):                      # round fingertip inside the capsule cap
            tail = tail - bone_rest[i, :3, 1] * r1 * 0.9
        a.append(head), b.append(tail), ra.append(r0), rb.append(r1)
    # palm: flattened metacarpal capsules from the carpus to each MCP, plus a wrist bar
    for f in dofs.FINGERS:
        mcp = bone_rest[names.index(f"{f}1"), :3, 3]
        base = np.array([mcp[0] * 0.7, 0.012 * s, 0.0])
        a.append(base), b.append(mcp - np.array([0, 0.004 * s, 0])), ra.append(0.0125 * s), rb.append(0.011 * s)
    a.append(np.array([-0.020, 0.006, 0.0]) * s), b.append(np.array([0.020, 0.006, 0.0]) * s)
    ra.append(0.0125 * s), rb.append(0.0125 * s)
    # thenar eminence: a fat capsule along the thumb metacarpal
    t1 = names.index("thumb1")
    head = bone_rest[t1, :3, 3]
    a.append(head + np.array([0.008, 0.0, 0.0]) * s)
    b.append(head + bone_rest[t1, :3, 1] * bone_length[t1] * 0.7 + np.array([0.006, 0, -0.002]) * s)
    ra.append(0.0145 * s), rb.append(0.011 * s)
    return np.array(a), np.array(b), np.array(ra), np.array(rb)


def _capsule_distance(p, a, b, ra, rb):
    """(N,C) signed distance of points (N,3) to tapered capsules; also the segment t (N,C)."""
    ab = b - a
    t = np.clip(np.einsum("nci,ci->nc", p[:, None] - a[None], ab) / np.einsum("ci,ci->c", ab, ab), 0, 1)
    closest = a[None] + t[..., None] * ab[None]
    d = np.linalg.norm(p[:, None] - closest, axis=-1) - (ra + t * (rb - ra))
    return d, t


def _smooth_min(d: np.ndarray, k: float) -> np.ndarray:
    """Soft minimum over the last axis (exponential smooth union), m."""
    m = d.min(-1, keepdims=True)
    return (m - k * np.log(np.exp(-(d - m) / k).sum(-1, keepdims=True)))[..., 0]


def _palm_flatten(p: np.ndarray, s: float) -> np.ndarray:
    """Squash the palm in z so it is a slab, not a bundle of tubes (p in rig space)."""
    q = p.copy()
    in_palm = np.clip(1.0 - (p[:, 1] - 0.085 * s) / (0.02 * s), 0, 1)   # 1 in the palm, 0 on fingers
    q[:, 2] = p[:, 2] * (1.0 + 0.35 * in_palm)
    return q


def _skin_weights(verts, bone_rest, bone_length, hand_length):
    """(V,4) bones and weights: a blend of the nearest bone segments, at most 3 influences."""
    names = dofs.MODEL_BONES
    heads = bone_rest[:, :3, 3]
    tails = heads + bone_rest[:, :3, 1] * bone_length[:, None]
    heads = heads.copy()
    # the palm bone's segment spans the palm crosswise, so MCP skin blends with the palm
    pal = names.index("palm")
    heads[pal] = np.array([0.0, 0.03, 0.0]) * hand_length / 0.19
    tails[pal] = np.array([0.0, 0.07, 0.0]) * hand_length / 0.19
    d, t = _capsule_distance(verts, heads, tails, np.zeros(len(names)), np.zeros(len(names)))
    # vertices beyond a bone's head belong to the parent side: penalise t == 0 overshoot
    rel = (verts[:, None] - heads[None])
    behind = np.maximum(-np.einsum("nci,ci->nc", rel, bone_rest[:, :3, 1]), 0)
    d = d + 1.5 * behind * (np.arange(len(names)) != pal)
    tau = 0.0025 * hand_length / 0.19
    w = np.exp(-(d - d.min(1, keepdims=True)) / tau)
    top = np.argsort(-w, axis=1)[:, :3]
    tw = np.take_along_axis(w, top, 1)
    tw[tw < 0.02 * tw[:, :1]] = 0.0
    tw /= tw.sum(1, keepdims=True)
    bones = np.concatenate([top, top[:, :1]], 1)
    weights = np.concatenate([tw, np.zeros((len(verts), 1))], 1)
    return bones, weights


def _mirror(m: np.ndarray) -> np.ndarray:
    """Mirror bone matrices (...,4,4) across x = 0, keeping them right-handed rotations."""
    f = np.diag([-1.0, 1.0, 1.0, 1.0])
    out = f @ m @ f     # mirrors position and axes; flipping x and keeping y, z stays proper
    return out


@lru_cache(maxsize=8)
def default_hand(side: str = "right", hand_length: float = 0.19, voxel: float = 0.0028) -> HandModel:
    """The built-in rigged hand for `side` ('right'|'left'), `hand_length` m (wrist crease to
    middle fingertip). Cached: the same arguments return the same (immutable) model."""
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', not {side!r}")
    bone_parent, bone_rest, bone_length, radii = _skeleton(hand_length)
    s = hand_length / 0.19
    caps = _capsules(bone_rest, bone_length, radii, hand_length)

    def sdf(p):
        d, _ = _capsule_distance(_palm_flatten(p, s), *caps)
        return _smooth_min(d, 0.0035 * s)

    lo = np.array([-0.1, -0.025, -0.07]) * s
    hi = np.array([0.06, 0.21, 0.035]) * s
    verts, tris = surface_nets(sdf, lo, hi, voxel * s)
    skin_bones, skin_weights = _skin_weights(verts, bone_rest, bone_length, hand_length)
    if side == "left":
        bone_rest = _mirror(bone_rest)
        verts = verts * np.array([-1.0, 1.0, 1.0])
        tris = tris[:, ::-1]                       # mirroring flips the winding
    return assemble(side, bone_parent, bone_rest, bone_length, verts, tris, skin_bones, skin_weights,
                    source_bones={n: n for n in dofs.MODEL_BONES})
