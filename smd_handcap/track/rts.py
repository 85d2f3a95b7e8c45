"""A fixed-interval Rauch–Tung–Striebel smoother for a constant-velocity model, per column.

Each column of y (F,P) is read as a position x_t seen with white noise (variance 1) and
moving with white acceleration of variance density `ratio` (per frame): state [x, v],
x_{t+1} = x_t + v_t, the process noise q·[[1/3, 1/2], [1/2, 1]]. The smoothed position is a
linear combination of every good value (weights falling off on both sides), zero-phase
(the same read forwards or backwards), and a straight line passes unchanged (no
acceleration). Only the ratio matters: at a steady ratio ρ the smoother's response is
1 / (1 + (2 - 2cos ω)² / ρ) for ω in rad / frame, the cubic smoothing spline's, close to
a zero-phase 2nd-order Butterworth low-pass with its −6 dB point where 2 − 2cos ω = √ρ.
"""
from __future__ import annotations

import numpy as np

_DIFFUSE = 1e8      # the first state's variance: no prior on where the take starts


def cv_smooth(y: np.ndarray, good: np.ndarray, ratio: np.ndarray) -> np.ndarray:
    """Smoothed positions (F,P) of y (F,P); frames where `good` (F,P) is False are not used
    as data (the model bridges them; before a column's first good value it is held at its
    first estimate); ratio (P,) or (F,P): process / measurement noise variance, per frame
    (larger follows the data more closely)."""
    y = np.asarray(y, float)
    F, P = y.shape
    g = np.asarray(good, bool)
    q = np.broadcast_to(np.asarray(ratio, float), (F, P))
    yv = np.where(g, y, 0.0)
    # forward Kalman filter; covariance as (a, b, c) = [[a, b], [b, c]], vectorised over P
    xf, vf = np.zeros((F, P)), np.zeros((F, P))
    af, bf, cf = np.zeros((F, P)), np.zeros((F, P)), np.zeros((F, P))
    ap, bp, cp = np.zeros((F, P)), np.zeros((F, P)), np.zeros((F, P))
    x, v = np.zeros(P), np.zeros(P)
    a, b, c = np.full(P, _DIFFUSE), np.zeros(P), np.full(P, _DIFFUSE)
    seen = np.zeros(P, bool)
    for t in range(F):
        if t:
            x = x + v
            a, b, c = (a + 2 * b + c + q[t] / 3, b + c + q[t] / 2, c + q[t])
            # no data yet: stay diffuse (a grown diffuse prior loses the velocity's variance
            # to cancellation at the first measurement)
            x, v = np.where(seen, x, 0.0), np.where(seen, v, 0.0)
            a, b, c = (np.where(seen, a, _DIFFUSE), np.where(seen, b, 0.0),
                       np.where(seen, c, _DIFFUSE))
        ap[t], bp[t], cp[t] = a, b, c
        k = np.where(g[t], 1.0 / (a + 1.0), 0.0)          # measurement variance 1
        ka, kb = k * a, k * b
        innov = yv[t] - x
        x, v = x + ka * innov, v + kb * innov
        a, b, c = a - ka * a, b - ka * b, c - kb * b
        xf[t], vf[t], af[t], bf[t], cf[t] = x, v, a, b, c
        seen |= g[t]
    # backward pass: gain G = P_t Aᵀ P⁻_{t+1}⁻¹, A = [[1, 1], [0, 1]]
    xs, vs = xf.copy(), vf.copy()
    for t in range(F - 2, -1, -1):
        a1, b1, c1 = ap[t + 1], bp[t + 1], cp[t + 1]
        det = a1 * c1 - b1 * b1
        pa, pb, pc = af[t] + bf[t], bf[t], bf[t] + cf[t]   # P_t Aᵀ rows: [a+b, b], [b+c, c]
        g00, g01 = (pa * c1 - pb * b1) / det, (pb * a1 - pa * b1) / det
        g10, g11 = (pc * c1 - cf[t] * b1) / det, (cf[t] * a1 - pc * b1) / det
        dx, dv = xs[t + 1] - (xf[t] + vf[t]), vs[t + 1] - vf[t]
        xs[t] = xf[t] + g00 * dx + g01 * dv
        vs[t] = vf[t] + g10 * dx + g11 * dv
    # before a column's first good value nothing is estimated: held at its first estimate
    first = np.where(g.any(axis=0), np.argmax(g, axis=0), 0)
    before = np.arange(F)[:, None] < first[None, :]
    return np.where(before, xs[first, np.arange(P)][None, :], xs)
