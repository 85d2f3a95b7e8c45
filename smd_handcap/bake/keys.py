"""Key reduction: the fewest frames whose linear interpolation stays within a tolerance.

`reduce_frames(error_of, n, tol)` is Douglas-Peucker on time: start from the first and last
frame, and while some frame's error exceeds `tol`, split its segment there. `error_of(keep)`
returns every frame's error (F,) for a sorted list of kept frame indices; `bone_error`
measures it for one pose bone's channels as the displacement, in mm, of a point `lever`
metres from the bone's head (its digit's tip): the rotation's angle error × lever, plus the
location error. Keys written LINEAR between the kept frames then hold the bound exactly.
"""
from __future__ import annotations

import numpy as np

from . import channels


def interpolate(frames_kept: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """(K,) kept indices, (F,C) values -> (F,C) piecewise linear through the kept ones."""
    x = np.arange(n)
    return np.column_stack([np.interp(x, frames_kept, values[frames_kept, c])
                            for c in range(values.shape[1])])


def reduce_frames(error_of, n: int, tol: float) -> np.ndarray:
    """Sorted frame indices to keep (always the first and last)."""
    if n <= 2 or tol <= 0:
        return np.arange(n)
    keep = {0, n - 1}
    while True:
        k = np.array(sorted(keep))
        err = np.asarray(error_of(k), float)
        err[k] = 0.0
        worst = int(np.argmax(err))
        if err[worst] <= tol:
            return k
        # split every segment whose worst frame is over tolerance (fewer error passes)
        seg = np.searchsorted(k, np.arange(n))
        over = err > tol
        for s in np.unique(seg[over]):
            in_seg = np.flatnonzero((seg == s) & over)
            keep.add(int(in_seg[np.argmax(err[in_seg])]))


def bone_error(chans: dict, rotation_mode: str, lever: float, unit: float = 1.0):
    """`error_of` for one bone's {prop: (F,k)} channels (the ones that will be keyed):
    mm at `lever` metres from its head; `unit` = metres per rig unit for locations."""
    items = list(chans.items())
    n = len(items[0][1])

    def error_of(keep):
        err = np.zeros(n)
        for prop, values in items:
            approx = interpolate(keep, values, n)
            if prop.startswith("rotation"):
                mode = rotation_mode
                a = channels.rotation_matrices(values, mode)
                b = channels.rotation_matrices(approx, mode)
                err += 1000.0 * lever * np.abs(2 * np.sin(0.5 * _angles(a, b)))
            elif prop == "location":
                err += 1000.0 * unit * np.linalg.norm(approx - values, axis=1)
            else:                                  # scale about the head: lever × Δs
                err += 1000.0 * lever * np.abs(approx - values).max(axis=1)
        return err
    return error_of


def _angles(a, b):
    from .rotations import angle_between
    return angle_between(a, b)
