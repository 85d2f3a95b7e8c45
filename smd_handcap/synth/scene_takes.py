"""Write an evaluation take: a hand the tracker was not built from, in a scene, through the
real-sensor artefacts, with the hand's own joints as ground truth.

Layout: the take (intrinsics.json, depth/*.png), `gt.npz` (keypoints (F,21,3) m: the hand's
own joints, MediaPipe order; params (F,26); hand_mask (F,H,W) bool: where the hand is the
nearest surface in the clean render; scene, motion, hand, seed) and `start_pose.json` (the
`--init-keypoints` layout: frame 0's true keypoints).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..depth.camera import Intrinsics
from ..io.take import write_frame
from ..model.default_hand import default_hand
from .eval_motions import any_motion_params
from .other_hands import OtherHand, webxr_hand
from .real_sensor import RealSensorModel
from .scenes import SceneTake, scene_poses
from .varied import random_shape, varied_hand

EVAL_TAKES_VERSION = 2     # bumped when scenes, hands or the sensor change (caches renew)


def make_hand(hand: str, assets_dir) -> OtherHand:
    """'webxr:right' | 'webxr:left' (the glTF in `assets_dir`) | 'varied:SEED:SIDE' |
    'builtin:SIDE' (the tracker's own hand: a control for the scenes and the sensor)."""
    kind, *rest = hand.split(":")
    if kind == "webxr":
        return webxr_hand(Path(assets_dir) / f"{rest[0]}.glb")
    if kind == "builtin":
        return OtherHand(name=f"builtin-{rest[0]}", model=default_hand(rest[0]))
    if kind == "varied":
        seed, side = int(rest[0]), rest[1]
        return varied_hand(random_shape(np.random.default_rng(seed), name=f"shape{seed}"), side)
    raise ValueError(f"unknown hand {hand!r}")


def write_eval_take(out_dir, spec, assets_dir, sensor: RealSensorModel | None = None) -> Path:
    """Render `spec` (eval.splits.TakeSpec) into `out_dir`; returns the folder."""
    out = Path(out_dir)
    intr = Intrinsics.default(spec.width, spec.height)
    hand = make_hand(spec.hand, assets_dir)
    params = scene_poses(spec.scene, any_motion_params(spec.motion, spec.frames, intr.fps))
    scene = SceneTake(spec.scene, hand, params, intr, seed=spec.seed)
    sensor = sensor or RealSensorModel()
    rng = np.random.default_rng(spec.seed)
    (out / "depth").mkdir(parents=True, exist_ok=True)
    for old in (out / "depth").glob("*.png"):
        old.unlink()
    intr.save(out / "intrinsics.json")
    masks = []
    for i in range(len(scene)):
        clean, mask = scene.frame(i)
        write_frame(out / "depth" / f"{i:06d}.png", sensor.apply(clean, rng, intr.fx), intr)
        masks.append(mask)
    kp = scene.keypoints
    (out / "start_pose.json").write_text(json.dumps({"frame": 0, "keypoints": kp[0].tolist()}))
    np.savez_compressed(out / "gt.npz", keypoints=kp, params=params, hand_mask=np.stack(masks),
                        scene=spec.scene, motion=spec.motion, hand=spec.hand, seed=spec.seed,
                        side=hand.side, version=EVAL_TAKES_VERSION)
    return out
