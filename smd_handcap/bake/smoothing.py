"""Smoothing filters beside the paper's adaptive one (track/filter.py), for the bake and the
smoothing bench (bench/smoothing_bench.py): a zero-phase Butterworth low-pass and the One
Euro filter, on (F,26) parameter tracks. Lost frames are filled by interpolation and the
palm's Euler angles unwrapped first; the output is clipped to the joint limits.

Measured by the bench (python -m bench.smoothing_bench; docs/method.md "Smoothing"): on its
tuning and held-out sets Butterworth at 6 Hz lowers the mean keypoint error and cuts the
jitter of the error to a third or less; the adaptive filter lowers both further.
"""
from __future__ import annotations

import numpy as np

from ..model import dofs

BUTTER_HZ = 6.0
EURO_MIN_HZ, EURO_BETA, EURO_D_HZ = 8.0, 10.0, 1.0


def _prepare(params: np.ndarray, lost: np.ndarray) -> np.ndarray:
    """Lost frames filled by interpolation, palm Euler angles unwrapped: what the non-adaptive
    filters need (the adaptive filter does the same itself)."""
    p = np.array(params, float)
    good = ~np.asarray(lost, bool)
    if good.any() and not good.all():
        x = np.arange(len(p))
        for c in range(p.shape[1]):
            p[:, c] = np.interp(x, x[good], p[good, c])
    p[:, dofs.ROTATION] = np.unwrap(p[:, dofs.ROTATION], axis=0)
    return p


def butterworth(params, lost=None, fps: float = 30.0, cutoff: float = BUTTER_HZ) -> np.ndarray:
    from scipy.signal import butter, filtfilt
    p = _prepare(params, np.zeros(len(params), bool) if lost is None else lost)
    if len(p) < 10:
        return p
    b, a = butter(2, min(cutoff / (fps / 2), 0.99))
    return np.clip(filtfilt(b, a, p, axis=0), dofs.LOWER, dofs.UPPER)


def one_euro(params, lost=None, fps: float = 30.0, min_cutoff: float = EURO_MIN_HZ,
             beta: float = EURO_BETA, d_cutoff: float = EURO_D_HZ) -> np.ndarray:
    """The One Euro filter on every parameter (causal, run forward)."""
    p = _prepare(params, np.zeros(len(params), bool) if lost is None else lost)
    te = 1.0 / fps

    def alpha(cutoff):
        tau = 1.0 / (2 * np.pi * cutoff)
        return 1.0 / (1.0 + tau / te)

    out = np.empty_like(p)
    x_prev, dx_prev = p[0].copy(), np.zeros(p.shape[1])
    out[0] = x_prev
    for i in range(1, len(p)):
        dx = (p[i] - x_prev) / te
        a_d = alpha(d_cutoff)
        dx_hat = a_d * dx + (1 - a_d) * dx_prev
        cutoff = min_cutoff + beta * np.abs(dx_hat)
        a = alpha(cutoff)
        x_hat = a * p[i] + (1 - a) * x_prev
        out[i] = x_hat
        x_prev, dx_prev = x_hat, dx_hat
    return np.clip(out, dofs.LOWER, dofs.UPPER)
