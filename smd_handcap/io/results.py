"""Tracking results on disk: one `.npz` per tracked take.

Arrays (F = frames tracked, in take order):

    keypoints    (F,21,3) float64  m, camera space (camera.py), MediaPipe order (dofs.KEYPOINT_NAMES)
    params       (F,26)   float64  m / rad, dofs.PARAM_NAMES order
    lost         (F,)     bool     the tracker lost the hand (or could not read the frame)
    seconds      (F,)     float64  tracker time per frame, s
    iterations   (F,)     int64    optimiser iterations
    residual_mm  (F,)     float64  rms residual of the fit, mm (NaN when nothing was fitted)
    scale        (F,)     float64  hand scale the keypoints were computed with
    errors       (F,)     str      why a frame is lost, naming its file; '' when none
    frames       (F,)     int64    position of each frame in the take (0-based)
    param_names  (26,)    str      dofs.PARAM_NAMES, so a file says its own parameter order
    meta         ()       str      JSON object (take, model, settings, ...)
    version      ()       int      layout version (1)

Only keypoints, params, lost and seconds are required by `load_result`; the others get
their defaults (0, NaN, 1, '', 0..F-1, dofs.PARAM_NAMES, {}) so files written by older or
other tools still load. Files are written atomically: a temp file in the same folder, then
`os.replace`, so a crash never leaves a half-written result under the real name.
"""
from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np

from ..model import dofs

VERSION = 1
REQUIRED = ("keypoints", "params", "lost", "seconds")


class ResultError(ValueError):
    """A result file or array set is unusable; the message names the file and the problem."""


def _defaults(n: int) -> dict:
    return {
        "iterations": np.zeros(n, np.int64),
        "residual_mm": np.full(n, np.nan),
        "scale": np.ones(n),
        "errors": np.array([""] * n, dtype=str),
        "frames": np.arange(n, dtype=np.int64),
    }


def _check(arrays: dict, source: str) -> dict:
    """Coerce dtypes, fill defaults and check every shape against F; returns clean arrays."""
    missing = [k for k in REQUIRED if k not in arrays]
    if missing:
        raise ResultError(f"{source}: missing array(s) {', '.join(missing)}")
    kp = np.asarray(arrays["keypoints"], np.float64)
    if kp.ndim != 3 or kp.shape[1:] != (21, 3):
        raise ResultError(f"{source}: keypoints must be (F,21,3), got {kp.shape}")
    n = kp.shape[0]
    defaults = _defaults(n)
    out = {**defaults, **{k: v for k, v in arrays.items() if k in defaults or k in REQUIRED}}
    out["keypoints"] = kp
    want = {"params": (n, dofs.N_PARAMS), "lost": (n,), "seconds": (n,), "iterations": (n,),
            "residual_mm": (n,), "scale": (n,), "errors": (n,), "frames": (n,)}
    dtypes = {"params": np.float64, "lost": bool, "seconds": np.float64, "iterations": np.int64,
              "residual_mm": np.float64, "scale": np.float64, "errors": str, "frames": np.int64}
    for key, shape in want.items():
        try:
            arr = np.asarray(out[key]).astype(dtypes[key])
        except (TypeError, ValueError) as exc:
            raise ResultError(f"{source}: {key} has the wrong type ({exc})") from None
        if arr.shape != shape:
            raise ResultError(f"{source}: {key} has shape {arr.shape}, expected {shape} "
                              f"(keypoints say {n} frames)")
        out[key] = arr
    names = tuple(str(x) for x in np.asarray(arrays.get("param_names", dofs.PARAM_NAMES)).tolist())
    if names != dofs.PARAM_NAMES:
        # a different order would silently swap joints; refuse rather than guess
        raise ResultError(f"{source}: param_names differ from this version's 26 DOF order")
    out["param_names"] = np.array(dofs.PARAM_NAMES)
    return out


def _arrays_from_results(results) -> dict:
    results = list(results)
    n = len(results)
    return {
        "keypoints": np.array([r.keypoints for r in results], np.float64).reshape(n, 21, 3),
        "params": np.array([r.params for r in results], np.float64).reshape(n, dofs.N_PARAMS),
        "lost": np.array([r.lost for r in results], bool),
        "seconds": np.array([r.seconds for r in results], np.float64),
        "iterations": np.array([r.iterations for r in results], np.int64),
        "residual_mm": np.array([r.residual_mm for r in results], np.float64),
        "scale": np.array([r.scale for r in results], np.float64),
        "errors": np.array([r.error or "" for r in results], dtype=str),
    }


def save_result(path, results=None, *, meta: dict | None = None, **arrays) -> Path:
    """Write a result `.npz` atomically; returns the path.

    Either `results`, a list of tracker.FrameResult (frame i = take position i unless
    `frames=` is given), or the arrays themselves as keywords (keypoints=, params=, lost=,
    seconds=, and optionally the others in the module docstring), as the Blender side does.
    `meta` must be JSON-serialisable. The file is written under exactly `path` (numpy's
    habit of appending '.npz' is avoided by writing through a file object).
    """
    path = Path(path)
    if results is not None:
        extra = {k: v for k, v in arrays.items() if k == "frames"}
        arrays = {**_arrays_from_results(results), **extra}
    clean = _check(arrays, str(path))
    try:
        meta_json = json.dumps(meta or {})
    except (TypeError, ValueError) as exc:
        raise ResultError(f"{path}: meta is not JSON-serialisable ({exc})") from None
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, meta=np.array(meta_json), version=np.array(VERSION), **clean)
        os.replace(tmp, path)
    finally:
        if tmp.exists():          # failed before the replace: leave no temp file behind
            tmp.unlink()
    return path


def load_result(path) -> dict:
    """Read a result `.npz` -> dict of the arrays in the module docstring, `meta` as a dict.

    Raises FileNotFoundError when absent and ResultError naming the file for anything else.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: result file not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise ResultError(f"{path}: not a readable .npz result ({exc})") from None
    out = _check(arrays, str(path))
    try:
        meta = json.loads(str(arrays["meta"])) if "meta" in arrays else {}
    except json.JSONDecodeError as exc:
        raise ResultError(f"{path}: meta is not valid JSON ({exc.msg})") from None
    out["meta"] = meta if isinstance(meta, dict) else {}
    return out


class ResultWriter:
    """Collect FrameResults as they stream from the tracker; `close()` writes the file.

    Keeps only the per-frame numbers (63 + 26 floats and a few scalars), never depth, so
    memory grows by well under 1 kB a frame. As a context manager it writes on exit even
    after an exception (with meta['complete'] = False), so frames already tracked are kept.
    """

    def __init__(self, path, meta: dict | None = None):
        self.path = Path(path)
        self.meta = dict(meta or {})
        self._rows: list = []
        self._frames: list[int] = []
        self.closed = False

    def __len__(self) -> int:
        return len(self._rows)

    def append(self, result, frame: int | None = None) -> None:
        """Add one FrameResult; `frame` is its position in the take (default: next one)."""
        if self.closed:
            raise ResultError(f"{self.path}: writer already closed")
        self._rows.append(result)
        self._frames.append(len(self._frames) if frame is None else int(frame))

    def close(self, complete: bool = True) -> Path:
        """Write the file (once); returns its path."""
        if not self.closed:
            self.closed = True
            save_result(self.path, self._rows, frames=np.array(self._frames, np.int64),
                        meta={**self.meta, "complete": bool(complete)})
        return self.path

    def __enter__(self) -> "ResultWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self.closed and (exc_type is None or self._rows):
            self.close(complete=exc_type is None)
