"""Synthetic takes with known poses: the hand model rendered by the z-buffer rasteriser,
with a forearm, a background wall and a depth-sensor noise model.

Motions (params over time, 26 DOF):
- grasp:  the hand closes and opens while the wrist turns (self-occlusion);
- tap:    fingers tap one after another;
- behind: back of the hand to the camera, fingers bending behind the palm;
- fast:   fast global motion (translation and rotation), fingers half bent.
`gt.npz` holds `keypoints (F,21,3)` m camera space, `params (F,26)` and `scale`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..depth.camera import Intrinsics
from ..io.take import write_frame
from ..model import dofs, kinematics
from ..model.default_hand import default_hand
from ..model.hand_model import HandModel
from . import raster
from .sensor import SensorModel

MOTIONS = ("grasp", "tap", "behind", "fast")
# bumped whenever a motion changes, so cached takes (bench/) are made anew. 2: the thumb of
# the grasp and behind fists no longer passes through the curled fingers (it went 12-17 mm in)
MOTIONS_VERSION = 2
_P = dofs.PARAM_INDEX


def _smooth(x):
    """0..1 -> 0..1 with zero slope at both ends."""
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(x, 0, 1))


def motion_params(motion: str, frames: int, fps: float = 30.0) -> np.ndarray:
    """(F,26) poses of a motion; the hand about 0.45 m in front of the camera."""
    if motion not in MOTIONS:
        raise ValueError(f"unknown motion {motion!r}; choose from {', '.join(MOTIONS)}")
    t = np.arange(frames) / fps
    p = np.zeros((frames, dofs.N_PARAMS))
    p[:, _P["palm_tx"]] = 0.0
    p[:, _P["palm_ty"]] = 0.04
    p[:, _P["palm_tz"]] = 0.45
    p[:, _P["palm_rx"]] = np.deg2rad(-10)            # fingers tilted a little away
    p[:, _P["thumb_tm_abd"]] = 0.2
    for f in dofs.FINGERS:
        p[:, _P[f"{f}_mcp_flex"]] = 0.1
        p[:, _P[f"{f}_pip_flex"]] = 0.15
    if motion == "grasp":
        close = _smooth(0.5 - 0.5 * np.cos(2 * np.pi * t / 3.0))     # 3 s period
        for f in dofs.FINGERS:
            p[:, _P[f"{f}_mcp_flex"]] = 0.1 + 1.2 * close
            p[:, _P[f"{f}_pip_flex"]] = 0.15 + 1.3 * close
        # the thumb closes beside the index finger: one that swings further across the
        # palm goes through the curled fingers of this hand (test_synth checks the fist)
        p[:, _P["thumb_tm_abd"]] = 0.2 - 0.08 * close
        p[:, _P["thumb_mcp_flex"]] = 0.2 * close
        p[:, _P["thumb_ip_flex"]] = 0.5 * close
        p[:, _P["palm_ry"]] = np.deg2rad(45) * np.sin(2 * np.pi * t / 4.0)
        p[:, _P["palm_rz"]] = np.deg2rad(15) * np.sin(2 * np.pi * t / 5.0)
    elif motion == "tap":
        for k, f in enumerate(dofs.FINGERS):
            phase = (t * 1.5 - k / 4.0) % 1.0
            bump = np.clip(np.sin(2 * np.pi * phase), 0, None) ** 2
            p[:, _P[f"{f}_mcp_flex"]] = 0.1 + 0.9 * bump
            p[:, _P[f"{f}_pip_flex"]] = 0.15 + 0.8 * bump
        p[:, _P["palm_rx"]] = np.deg2rad(-35)
    elif motion == "behind":
        p[:, _P["palm_ry"]] = np.pi + np.deg2rad(20) * np.sin(2 * np.pi * t / 4.0)
        bend = _smooth(0.5 - 0.5 * np.cos(2 * np.pi * t / 2.5))
        for f in dofs.FINGERS:
            p[:, _P[f"{f}_mcp_flex"]] = 0.1 + 1.0 * bend
            p[:, _P[f"{f}_pip_flex"]] = 0.15 + 1.2 * bend
        p[:, _P["thumb_tm_flex"]] = 0.15 * bend          # behind the palm, clear of the curl
        p[:, _P["thumb_tm_abd"]] = 0.2 - 0.08 * bend
    elif motion == "fast":
        p[:, _P["palm_tx"]] = 0.07 * np.sin(2 * np.pi * t / 1.2)
        p[:, _P["palm_ty"]] = 0.04 + 0.04 * np.sin(2 * np.pi * t / 0.9)
        p[:, _P["palm_tz"]] = 0.45 + 0.05 * np.sin(2 * np.pi * t / 1.5)
        p[:, _P["palm_rz"]] = np.deg2rad(25) * np.sin(2 * np.pi * t / 1.1)
        p[:, _P["palm_ry"]] = np.deg2rad(30) * np.sin(2 * np.pi * t / 1.7)
        for f in dofs.FINGERS:
            p[:, _P[f"{f}_mcp_flex"]] = 0.5
            p[:, _P[f"{f}_pip_flex"]] = 0.6
    return dofs.constrain(p)


def render_frame(model: HandModel, params: np.ndarray, intr: Intrinsics, *, scale: float = 1.0,
                 forearm: bool = True, wall_z: float | None = 0.9) -> np.ndarray:
    """Noise-free depth (H,W) m of the hand at `params`, with forearm and background wall."""
    verts = kinematics.skin(model, params)
    depth = raster.render_depth(verts, model.triangles, intr, cull_backfaces=True)
    layers = [depth]
    if forearm:
        kp = kinematics.keypoints(model, params)
        wrist = kp[0]
        back = wrist - kp[dofs.KEYPOINT_NAMES.index("middle_mcp")]
        back /= np.linalg.norm(back)
        v, t = raster.cylinder_mesh(wrist + back * 0.012 * scale, wrist + back * 0.30,
                                    0.025 * scale, 0.035 * scale, segments=20)
        layers.append(raster.render_depth(v, t, intr))
    if wall_z is not None:
        layers.append(raster.render_plane(intr, np.array([0.0, 0.0, wall_z]), np.array([0.1, -0.15, -1.0])))
    return raster.composite(*layers)


def synth_take(out_dir, motion: str = "grasp", frames: int = 60, width: int = 320, height: int = 240,
               side: str = "right", seed: int = 0, hand_scale: float = 1.0,
               digit_scale: dict | None = None, sensor: SensorModel | None = None,
               overwrite: bool = True, progress=None) -> Path:
    """Write a take (intrinsics.json, depth/*.png, gt.npz) to `out_dir`; frames are rendered
    and written one at a time (memory flat in take length)."""
    out = Path(out_dir)
    intr = Intrinsics.default(width, height)
    base = default_hand(side)
    model = base.scaled(hand_scale, digit_scale) if (hand_scale != 1.0 or digit_scale) else base
    sensor = sensor or SensorModel()
    rng = np.random.default_rng(seed)
    params = motion_params(motion, frames, intr.fps)
    (out / "depth").mkdir(parents=True, exist_ok=True)
    if overwrite:
        for old in (out / "depth").glob("*.png"):
            old.unlink()
    intr.save(out / "intrinsics.json")
    for i, p in enumerate(params):
        depth = sensor.apply(render_frame(model, p, intr, scale=hand_scale), rng)
        write_frame(out / "depth" / f"{i:06d}.png", depth, intr)
        if progress:
            progress(i, frames)
    kps = kinematics.keypoints(model, params)
    np.savez(out / "gt.npz", keypoints=kps, params=params, scale=hand_scale, motion=motion, side=side,
             motions_version=MOTIONS_VERSION)
    return out
