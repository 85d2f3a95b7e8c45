"""A solved take as a plain record (lists and numbers: what a Blender ID property holds),
and back to NumPy arrays; the Blender side keeps one record per take on the rig.

    record = make_record(take_path, frames, params, keypoints, lost, residual, seconds,
                         camera_world, hand_scale, frame_offset, side=..., mode=...)
    res = read_record(record)        # numpy arrays; None when it holds no frame
    res = result_from_npz(path, camera_world, frame_offset)   # a core `track` result
    save_record_npz(res, path)       # the core's .npz layout (io/results.py)

`frames` are scene frames; take frame i is scene frame `frame_offset + i`. `side` is the
side of the hand that tracked the take, `mode` how the rig was used ('MODEL' or
'RETARGET'), `model` what tracked ('rig' or a description of the performer's hand).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..model import dofs
from .results import ResultError, load_result, save_result


def make_record(take_path, frames, params, keypoints, lost, residual, seconds, camera_world,
                hand_scale=None, frame_offset: int = 1, side: str | None = None,
                mode: str = "MODEL", model: str = "rig") -> dict:
    n = len(frames)
    params = np.asarray(params, float).reshape(n, dofs.N_PARAMS)
    return {
        "frame_offset": int(frame_offset),
        "take": str(take_path),
        "take_name": take_name(take_path),
        "frames": [int(f) for f in frames],
        "params": params.ravel().tolist(),
        "keypoints": np.asarray(keypoints, float).reshape(n, 21, 3).ravel().tolist(),
        "lost": [int(bool(x)) for x in lost],
        "residual_mm": [float(x) for x in residual],
        "seconds": [float(x) for x in seconds],
        "camera_world": np.asarray(camera_world, float).reshape(16).tolist(),
        "hand_scale": [1.0] * n if hand_scale is None else [float(x) for x in hand_scale],
        "side": side or "",
        "mode": str(mode),
        "model": str(model),
    }


def take_name(take_path) -> str:
    return Path(str(take_path).rstrip("/\\")).name or str(take_path)


def read_record(r) -> dict | None:
    """A record (dict or Blender ID property group) -> numpy arrays, None when empty."""
    frames = np.array(list(r["frames"]), int)
    n = len(frames)
    if n == 0:
        return None
    get = (lambda k, d: r[k] if k in r else d)
    return {
        "take": str(r["take"]), "take_name": str(r["take_name"]), "frames": frames,
        "params": np.array(list(r["params"]), float).reshape(n, dofs.N_PARAMS),
        "keypoints": np.array(list(r["keypoints"]), float).reshape(n, 21, 3),
        "lost": np.array(list(r["lost"]), bool),
        "residual_mm": np.array(list(r["residual_mm"]), float),
        "seconds": np.array(list(r["seconds"]), float),
        "camera_world": np.array(list(r["camera_world"]), float).reshape(4, 4),
        "hand_scale": np.array(list(get("hand_scale", [1.0] * n)), float),
        "frame_offset": int(get("frame_offset", 1)),
        "side": str(get("side", "")) or None,
        "mode": str(get("mode", "MODEL")),
        "model": str(get("model", "rig")),
    }


def result_from_npz(path, camera_world, frame_offset: int = 1, take_path=None) -> dict:
    """A core result .npz -> the arrays of `read_record` (scene frames = offset + take frame).
    Raises ResultError naming the file when it holds no frame."""
    raw = load_result(path)
    if len(raw["frames"]) == 0:
        raise ResultError(f"{path}: holds no frames")
    meta = raw.get("meta", {})
    take = take_path if take_path is not None else meta.get("take", str(path))
    rec = make_record(take, raw["frames"] + int(frame_offset), raw["params"], raw["keypoints"],
                      raw["lost"], raw["residual_mm"], raw["seconds"], camera_world,
                      raw["scale"], frame_offset, side=meta.get("side"), mode="RETARGET",
                      model=str(meta.get("model", "the performer's hand")))
    out = read_record(rec)
    out["meta"] = meta
    return out


def save_record_npz(res: dict, path, extra_meta: dict | None = None) -> Path:
    """Write arrays from `read_record` as the core's result .npz, atomically."""
    return save_result(
        Path(path), keypoints=res["keypoints"], params=res["params"], lost=res["lost"],
        seconds=res["seconds"], residual_mm=res["residual_mm"], scale=res["hand_scale"],
        frames=res["frames"] - res["frame_offset"],
        meta={"take": res["take"], "scene_frames": [int(f) for f in res["frames"]],
              "side": res.get("side"), "model": res.get("model"),
              "source": "smd_handcap Blender", **(extra_meta or {})})


def take_side(take_path) -> str | None:
    """The side of the hand a take shows when the take says so ('left'/'right'): a synthetic
    take's gt.npz, or a "side" (or "hand") entry in its intrinsics.json; else None."""
    import json
    root = Path(str(take_path))
    gt = root / "gt.npz"
    try:
        if gt.is_file():
            with np.load(gt, allow_pickle=False) as z:
                if "side" in z.files:
                    side = str(z["side"])
                    return side if side in ("left", "right") else None
        intr = root / "intrinsics.json"
        if intr.is_file():
            data = json.loads(intr.read_text(encoding="utf-8"))
            side = str(data.get("side", data.get("hand", ""))).lower()
            return side if side in ("left", "right") else None
    except (OSError, ValueError, KeyError):
        return None
    return None
