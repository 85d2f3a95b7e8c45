"""Motions beyond takes.py's four, for the evaluation's report split (nothing was tuned on
them): pinch, count, spread. `any_motion_params` serves these and takes.py's MOTIONS."""
from __future__ import annotations

import numpy as np

from ..model import dofs
from .takes import MOTIONS, _smooth, motion_params

EVAL_MOTIONS = ("pinch", "count", "spread")
ALL_MOTIONS = MOTIONS + EVAL_MOTIONS
_P = dofs.PARAM_INDEX


def any_motion_params(motion: str, frames: int, fps: float = 30.0) -> np.ndarray:
    """(F,26) poses of one of ALL_MOTIONS; the hand about 0.45 m in front of the camera."""
    if motion in MOTIONS:
        return motion_params(motion, frames, fps)
    if motion not in EVAL_MOTIONS:
        raise ValueError(f"unknown motion {motion!r}; choose from {', '.join(ALL_MOTIONS)}")
    t = np.arange(frames) / fps
    p = motion_params("tap", frames, fps) * 0.0
    p[:, _P["palm_ty"]] = 0.03
    p[:, _P["palm_tz"]] = 0.47
    p[:, _P["palm_rx"]] = np.deg2rad(-15)
    p[:, _P["thumb_tm_abd"]] = 0.25
    for f in dofs.FINGERS:
        p[:, _P[f"{f}_mcp_flex"]] = 0.15
        p[:, _P[f"{f}_pip_flex"]] = 0.2
    if motion == "pinch":
        # thumb and index close towards each other, the others half curled
        c = _smooth(0.5 - 0.5 * np.cos(2 * np.pi * t / 2.2))
        p[:, _P["thumb_tm_flex"]] = 0.45 * c
        p[:, _P["thumb_tm_abd"]] = 0.25 + 0.35 * c
        p[:, _P["thumb_mcp_flex"]] = 0.35 * c
        p[:, _P["thumb_ip_flex"]] = 0.3 * c
        p[:, _P["index_mcp_flex"]] = 0.15 + 0.7 * c
        p[:, _P["index_pip_flex"]] = 0.2 + 0.6 * c
        for f in ("middle", "ring", "little"):
            p[:, _P[f"{f}_mcp_flex"]] = 0.3 + 0.3 * c
            p[:, _P[f"{f}_pip_flex"]] = 0.4 + 0.3 * c
        p[:, _P["palm_ry"]] = np.deg2rad(-30) * np.sin(2 * np.pi * t / 3.0)
    elif motion == "count":
        # little, ring, middle, index fold one after another, then all open (3 s)
        phase = (t / 3.0) % 1.0
        for k, f in enumerate(("little", "ring", "middle", "index")):
            fold = _smooth((phase - 0.12 * k) / 0.12) * (1 - _smooth((phase - 0.75) / 0.2))
            p[:, _P[f"{f}_mcp_flex"]] = 0.15 + 1.15 * fold
            p[:, _P[f"{f}_pip_flex"]] = 0.2 + 1.2 * fold
        p[:, _P["thumb_tm_flex"]] = 0.3 * _smooth((phase - 0.5) / 0.15) * (1 - _smooth((phase - 0.75) / 0.2))
        p[:, _P["palm_rz"]] = np.deg2rad(20) * np.sin(2 * np.pi * t / 4.0)
    elif motion == "spread":
        # fingers fan out and close while the wrist turns about the view axis and tilts
        s = np.sin(2 * np.pi * t / 1.8)
        for f, sign in zip(dofs.FINGERS, (-1.0, -0.3, 0.3, 1.0)):
            p[:, _P[f"{f}_mcp_abd"]] = sign * 0.22 * s
        p[:, _P["thumb_tm_abd"]] = 0.4 + 0.3 * s
        p[:, _P["palm_rz"]] = np.deg2rad(35) * np.sin(2 * np.pi * t / 3.5)
        p[:, _P["palm_rx"]] = np.deg2rad(-15) + np.deg2rad(20) * np.sin(2 * np.pi * t / 2.7)
        p[:, _P["palm_tx"]] = 0.04 * np.sin(2 * np.pi * t / 2.0)
    return dofs.constrain(p)
