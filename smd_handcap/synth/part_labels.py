"""Per-pixel hand-part labels for scene renders: the training and scoring truth of the part
classifier (depth/parts.py).

Every surface of a scene (synth/scenes.py) gets one of `PARTS`: the hand's triangles by
their dominant skinning bone (`hand_triangle_parts`: the thumb's three bones, its
metacarpal included, are the thumb; the long fingers' phalanges the fingers; the palm bone,
which carries the long fingers' metacarpals and the carpus, the palm), the forearm, the upper
arm and a sleeve 'forearm', everything else (desk, torso, head, held object, a second hand,
clutter, the wall) 'other'. `labelled_frame` composites them as the scene does (nearest wins),
so its depth is the scene's frame exactly.
"""
from __future__ import annotations

import numpy as np

from ..depth.parts import PART_INDEX
from ..model import dofs
from ..model.hand_model import HandModel
from .scenes import SceneTake


def bone_parts() -> np.ndarray:
    """(B,) part index of each model bone (dofs.MODEL_BONES)."""
    return np.array([PART_INDEX["palm"] if b == "palm" else PART_INDEX["thumb"] if b.startswith("thumb")
                     else PART_INDEX["fingers"] for b in dofs.MODEL_BONES], np.int32)


def hand_triangle_parts(model: HandModel) -> np.ndarray:
    """(T,) int32 part index of each triangle: the part of its dominant skinning bone."""
    return bone_parts()[model.triangle_part()]


def labelled_frame(take: SceneTake, i: int) -> tuple[np.ndarray, np.ndarray]:
    """(depth (H,W) float32 m clean, the same as take.frame(i)[0]; labels (H,W) int8 part
    index of the nearest surface, -1 where there is none)."""
    layers = take.layers(i, hand_labels=hand_triangle_parts(take.hand.model))
    depth = np.stack([np.asarray(d, np.float32) for d, _ in layers])          # (L,H,W)
    near = np.argmin(np.where(depth > 0, depth, np.inf), axis=0)              # first of ties: the hand
    per = np.empty(depth.shape, np.int8)
    for k, (_, lab) in enumerate(layers):
        per[k] = lab if isinstance(lab, np.ndarray) else PART_INDEX[lab]
    labels = np.take_along_axis(per, near[None], 0)[0]
    out = np.take_along_axis(depth, near[None], 0)[0]
    labels[out <= 0] = -1
    return out, labels
