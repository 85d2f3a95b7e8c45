"""Hand shape beyond size and digit lengths: palm length, palm width and thickness.

`Shape` holds three factors on a model's proportions (1 = as the model is):
- `palm_length`: the wrist → MCP row distance along the hand axis (`palm_frame`'s u);
- `palm_width`: the MCP row's spread across the palm (v): finger bases, the thumb's base
  and the palm skin move with it;
- `thickness`: the skin's extent across each digit bone (about its axis line) and along
  the palm normal (n, about the palm plane through the wrist); no bone, no keypoint moves.

The palm part moves by the linear map P = I + (L−1) u uᵀ + (W−1) v vᵀ about the wrist; each
digit rides rigidly on its base (the head of its first bone) moved by P. A skin point moves
by its skin weights' blend of its bones' moves (as `hand_model.stretch_digit_points` for
digit lengths), so one function serves vertices, pool points and occluders alike.
"""
from __future__ import annotations

from dataclasses import astuple, dataclass

import numpy as np

from . import dofs

NAMES = ("palm_length", "palm_width", "thickness")
_PALM = 0


@dataclass(frozen=True)
class Shape:
    """Factors on a hand's proportions, 1 = unchanged (see the module docstring)."""

    palm_length: float = 1.0
    palm_width: float = 1.0
    thickness: float = 1.0

    @property
    def is_identity(self) -> bool:
        return astuple(self) == (1.0, 1.0, 1.0)

    def as_array(self) -> np.ndarray:
        """(3,) the factors in NAMES order."""
        return np.array(astuple(self), float)

    @classmethod
    def from_array(cls, a) -> "Shape":
        return cls(*(float(x) for x in np.asarray(a, float).ravel()[:3]))

    def then(self, other: "Shape") -> "Shape":
        """This shape followed by `other` (the factors multiply)."""
        return Shape.from_array(self.as_array() * other.as_array())


def palm_frame(keypoint_rest: np.ndarray, side: str, wrist: np.ndarray):
    """(u, v, n) unit (3,) each, rig space: the hand axis (wrist → middle MCP, in the palm
    plane), across the palm (n × u) and the palm's volar normal."""
    from .hand_model import palm_normal  # (hand_model imports this module)
    n = palm_normal(keypoint_rest, side)
    up = keypoint_rest[dofs.KEYPOINT_NAMES.index("middle_mcp")] - wrist
    u = up - n * (up @ n)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u), n


def _palm_map(model, shape: Shape, thick: bool) -> np.ndarray:
    """(3,3) P − I of the palm part (with (T−1) n nᵀ when `thick`: skin, not bones)."""
    u, v, n = palm_frame(model.keypoint_rest, model.side, model.wrist)
    d = (shape.palm_length - 1) * np.outer(u, u) + (shape.palm_width - 1) * np.outer(v, v)
    return d + (shape.thickness - 1) * np.outer(n, n) if thick else d


def digit_offsets(model, shape: Shape) -> np.ndarray:
    """(5,3) m: how far each digit (dofs.DIGITS order) moves with its base."""
    d = _palm_map(model, shape, thick=False)
    bases = model.bone_rest[[dofs.digit_bones(g)[0] for g in dofs.DIGITS], :3, 3]     # (5,3)
    return (bases - model.wrist) @ d.T


def bone_offsets(model, shape: Shape) -> np.ndarray:
    """(B,3) m: each bone's move (its digit's offset; the palm bone's head stays)."""
    out = np.zeros((model.n_bones, 3))
    for g, off in zip(dofs.DIGITS, digit_offsets(model, shape)):
        out[dofs.digit_bones(g)] = off
    return out


def shaped_bones(model, shape: Shape):
    """(bone_rest (B,4,4), bone_length (B,), keypoint_rest (21,3)) m of `model` reshaped:
    digit bones and their keypoints moved with their bases, the palm bone's length and the
    palm's keypoints mapped by P about the wrist; bone orientations kept."""
    w = model.wrist
    d = _palm_map(model, shape, thick=False)
    off = bone_offsets(model, shape)
    rest = model.bone_rest.copy()
    rest[:, :3, 3] += off
    length = model.bone_length.copy()
    axis = model.bone_rest[_PALM, :3, 1] / np.linalg.norm(model.bone_rest[_PALM, :3, 1])
    tail = model.bone_rest[_PALM, :3, 3] + axis * length[_PALM]
    length[_PALM] = float(np.linalg.norm(tail + d @ (tail - w) - rest[_PALM, :3, 3]))
    on_palm = model.keypoint_bone == _PALM
    kps = model.keypoint_rest + off[model.keypoint_bone]
    kps[on_palm] = model.keypoint_rest[on_palm] + (model.keypoint_rest[on_palm] - w) @ d.T
    return rest, length, kps


def shaped_points(model, shape: Shape, points: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Rest points (N,3) m with skin weights (N,B) moved as `model`'s skin is by `shape`:
    Σ_b w_nb · (bone b's move of the point): the palm's P (with thickness along n), a digit
    bone's offset plus (T − 1) × the point's offset from the bone's axis line."""
    w = model.wrist
    out = points + weights[:, _PALM:_PALM + 1] * ((points - w) @ _palm_map(model, shape, thick=True).T)
    out += weights @ bone_offsets(model, shape)
    if shape.thickness != 1.0:
        digit = np.arange(model.n_bones) != _PALM
        heads = model.bone_rest[digit, :3, 3]                                  # (D,3)
        axes = model.bone_rest[digit, :3, 1]
        axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
        rel = points[:, None, :] - heads[None]                                 # (N,D,3)
        perp = rel - np.einsum("ndi,di->nd", rel, axes)[..., None] * axes[None]
        out += (shape.thickness - 1) * np.einsum("nd,ndi->ni", weights[:, digit], perp)
    return out
