"""The paper's 26 degrees of freedom (§2.1): names, order and anatomical hard limits.

Parameter vector `params (26,)`: metres for the three palm translations, radians for
everything else. The order below is the order of `params` everywhere (results, tracker,
Blender side). Zero is the model's rest pose (open hand), with the palm turned towards the
camera by the model's `canonical` rotation.

Palm rotation is R = Rz(rz) · Rx(rx) · Ry(ry) in camera axes, applied after `canonical`:
the singular middle angle (rx = ±90°) is fingers pointing straight at the camera, the pose
least seen in practice.

Sign conventions (the same for left and right hands):
- flexion > 0 curls a digit towards the palm side;
- finger MCP abduction > 0 spreads towards the little-finger side;
- thumb TM flexion > 0 swings the thumb across the palm towards the little finger,
  TM abduction > 0 lifts it out of the palm plane on the palm side.
The DIP joint is not a parameter: DIP = 2/3 PIP (`DIP_PER_PIP`).
"""
from __future__ import annotations

import numpy as np

FINGERS = ("index", "middle", "ring", "little")
DIGITS = ("thumb",) + FINGERS

DIP_PER_PIP = 2.0 / 3.0

# name, lower, upper (degrees for angles, metres for translations); one table, one place.
_LIMITS_TABLE = [
    ("palm_tx", -np.inf, np.inf),
    ("palm_ty", -np.inf, np.inf),
    ("palm_tz", -np.inf, np.inf),
    ("palm_rz", -np.inf, np.inf),
    ("palm_rx", -np.inf, np.inf),
    ("palm_ry", -np.inf, np.inf),
    ("thumb_tm_flex", -20.0, 60.0),
    ("thumb_tm_abd", -15.0, 70.0),
    ("thumb_mcp_flex", -10.0, 70.0),
    ("thumb_ip_flex", -15.0, 90.0),
]
for _finger in FINGERS:
    _LIMITS_TABLE += [
        (f"{_finger}_mcp_flex", -10.0, 90.0),
        (f"{_finger}_mcp_abd", -15.0, 15.0),
        (f"{_finger}_mcp_twist", -4.0, 4.0),   # McDonald et al.: twists within ±4°
        (f"{_finger}_pip_flex", 0.0, 110.0),
    ]

PARAM_NAMES: tuple[str, ...] = tuple(row[0] for row in _LIMITS_TABLE)
N_PARAMS = len(PARAM_NAMES)
assert N_PARAMS == 26
PARAM_INDEX = {name: i for i, name in enumerate(PARAM_NAMES)}

TRANSLATION = slice(0, 3)
ROTATION = slice(3, 6)
ARTICULATION = slice(6, 26)

_is_angle = np.array([not n.startswith("palm_t") for n in PARAM_NAMES])
LOWER = np.array([r[1] for r in _LIMITS_TABLE], dtype=float)   # (26,) m / rad
UPPER = np.array([r[2] for r in _LIMITS_TABLE], dtype=float)   # (26,) m / rad
LOWER[_is_angle] = np.deg2rad(LOWER[_is_angle])
UPPER[_is_angle] = np.deg2rad(UPPER[_is_angle])
IS_ANGLE = _is_angle


def constrain(params: np.ndarray) -> np.ndarray:
    """Map `params (...,26)` into the feasible box (eq. 20). Returns a new array."""
    return np.minimum(np.maximum(params, LOWER), UPPER)     # np.clip, at a third of the cost


def digit_params(digit: str) -> list[int]:
    """Indices of the parameters of one digit ('thumb', 'index', ...)."""
    return [i for i, n in enumerate(PARAM_NAMES) if n.startswith(digit + "_")]


# Model bones: the hand is 16 rigid parts. A user's rig maps onto these names; extra bones
# (metacarpals, tips, forearm) are folded into the mapped bone they move with.
MODEL_BONES: tuple[str, ...] = ("palm",) + tuple(
    f"{d}{k}" for d in DIGITS for k in (1, 2, 3)
)
BONE_INDEX = {name: i for i, name in enumerate(MODEL_BONES)}
N_BONES = len(MODEL_BONES)


def distal_flex(digit: str) -> int:
    """Index of a digit's distal flexion parameter: the thumb's IP, a finger's PIP (its DIP
    follows it), the joint that curls with the MCP."""
    return PARAM_INDEX[f"{digit}_{'ip' if digit == 'thumb' else 'pip'}_flex"]


def digit_bones(digit: str) -> list[int]:
    """Indices of the three bones of one digit ('thumb', 'index', ...), base first."""
    return [BONE_INDEX[f"{digit}{k}"] for k in (1, 2, 3)]

# Elemental joint rotations, applied left to right in each bone's rest frame:
# (bone, kind, parameter name, factor). `kind` selects how the axis is derived from the
# rig's geometry (hand_model.derive_dof_axes).
JOINTS: tuple[tuple[str, str, str, float], ...] = (
    ("thumb1", "thumb_swing", "thumb_tm_flex", 1.0),
    ("thumb1", "flex", "thumb_tm_abd", 1.0),
    ("thumb2", "thumb_flex", "thumb_mcp_flex", 1.0),
    ("thumb3", "thumb_flex", "thumb_ip_flex", 1.0),
) + tuple(
    j
    for f in FINGERS
    for j in (
        (f"{f}1", "abd", f"{f}_mcp_abd", 1.0),
        (f"{f}1", "flex", f"{f}_mcp_flex", 1.0),
        (f"{f}1", "twist", f"{f}_mcp_twist", 1.0),
        (f"{f}2", "flex", f"{f}_pip_flex", 1.0),
        (f"{f}3", "flex", f"{f}_pip_flex", DIP_PER_PIP),
    )
)

# 21 keypoints in MediaPipe order: (bone, at) with at = 'head' or 'tail' of that bone.
KEYPOINT_NAMES = ("wrist",) + tuple(
    f"{d}_{j}"
    for d, joints in (
        ("thumb", ("cmc", "mcp", "ip", "tip")),
        *((f, ("mcp", "pip", "dip", "tip")) for f in FINGERS),
    )
    for j in joints
)
KEYPOINT_SOURCE: tuple[tuple[str, str], ...] = (("palm", "head"),) + tuple(
    src
    for d in DIGITS
    for src in ((f"{d}1", "head"), (f"{d}2", "head"), (f"{d}3", "head"), (f"{d}3", "tail"))
)
FINGERTIPS = tuple(i for i, n in enumerate(KEYPOINT_NAMES) if n.endswith("_tip"))
PALM_KEYPOINTS = tuple(KEYPOINT_NAMES.index(n) for n in ("wrist",) + tuple(f"{f}_mcp" for f in FINGERS))  # the palm's
assert len(KEYPOINT_NAMES) == 21 and len(KEYPOINT_SOURCE) == 21
