"""Clean-up of tracked parameter tracks for animation (paper §5.4 "Animation").

Bray et al. smooth the noisy tracking results with "a simple linear adaptive filter that
substitutes each data value by a linear combination of itself and its neighbours" [35]
(Sudarsky & House, 'An integrated approach towards the representation, manipulation and
reuse of pre-recorded motion', CA 2000). The paper gives no weights; this module implements
that idea as a locally adaptive linear smoother:

Rule (`adaptive_filter`)
    For every parameter and frame, candidate estimates are computed at window half-widths
    h = 0, 1, ..., H: each is a weighted local-linear fit over the good frames within ±h
    (triangular weights), i.e. a linear combination of the value and its neighbours (h = 0
    is the value itself). Each estimate has a known noise std σ_h = σ·‖ℓ_h‖ (ℓ_h its
    equivalent weights, σ the parameter's tracker-noise std, estimated robustly from the
    MAD of second differences, σ = 1.4826·MAD(Δ²x)/√6). The window used is the largest h
    whose confidence interval [ŷ_h ± Γσ_h] still intersects those of all smaller windows
    (the "intersection of confidence intervals" rule, Katkovnik's LPA-ICI): where the
    signal only jitters the intervals overlap and the widest window wins (strong
    smoothing); where it really moves fast (a finger tap, the corner of a quick step) a wide
    window would be biased by more than the noise explains, the intervals separate and a
    narrow window (little or no smoothing) is kept. The selected half-width map is then
    eroded by one frame (min filter) so no frame smooths across a neighbouring
    detected motion event.

    Symmetric windows and the local-linear fit mean no lag on fast global motion (a linear
    ramp is reproduced exactly, also at the ends of the take); the window only shrinks, so
    peaks are not flattened.

Other rules
    - Lost frames (`lost`, or non-finite values) are never used as data; after filtering
      their values are linearly interpolated from the filtered good neighbours (held at the
      ends). All-lost input is returned unchanged.
    - Palm rotation Euler angles are unwrapped (over the good frames) before filtering; the
      output is that continuous track (no 2π jumps; it starts on the input's branch and may
      leave [-π, π]).
    - All parameters are clipped to `dofs.LOWER/UPPER` (joint limits) at the end.
    - `strength` scales the largest half-width H (H = round(strength · 4 · fps/30), at
      least 1 for strength > 0); strength = 0 returns the (filled, clipped, unwrapped)
      input.

`filter_quaternions` makes a quaternion track sign-continuous (q and -q are the same
rotation; Blender interpolates the components, so a sign flip would spin the bone).
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import correlate1d, minimum_filter1d

from ..model.dofs import LOWER, N_PARAMS, ROTATION, UPPER

# ICI threshold: a window is rejected when its estimate departs from a smaller window's by
# more than GAMMA times their noise stds (summed).
GAMMA = 1.5
_BASE_HALF_WIDTH = 4.0      # frames at 30 fps for strength = 1
_MAD_TO_STD = 1.4826


def _fill(values: np.ndarray, good: np.ndarray) -> np.ndarray:
    """Per column: linear interpolation of `values` over the frames where `good`, held at
    the ends. Columns without any good frame are left as they are."""
    out = values.copy()
    t = np.arange(values.shape[0], dtype=float)
    for j in range(values.shape[1]):
        g = good[:, j]
        if g.all() or not g.any():
            continue
        out[~g, j] = np.interp(t[~g], t[g], values[g, j])
    return out


def noise_sigma(x: np.ndarray, good: np.ndarray) -> np.ndarray:
    """Robust per-column noise std of `x (F,P)` from the second differences over runs of
    three consecutive good frames: σ = 1.4826·MAD(Δ²x)/√6 (white noise of std σ gives
    Δ²x of std √6·σ). Falls back to the RMS of Δ²x when the MAD is 0; 0 when there are
    fewer than three usable second differences."""
    F, P = x.shape
    sig = np.zeros(P)
    if F < 3:
        return sig
    d2 = x[:-2] - 2.0 * x[1:-1] + x[2:]
    ok = good[:-2] & good[1:-1] & good[2:]
    for j in range(P):
        v = d2[ok[:, j], j]
        if v.size < 3:
            continue
        mad = np.median(np.abs(v - np.median(v)))
        s = _MAD_TO_STD * mad
        if s <= 0.0:
            s = float(np.sqrt(np.mean(v * v)))
        sig[j] = s / np.sqrt(6.0)
    return sig


def _local_linear(x: np.ndarray, m: np.ndarray, h: int) -> tuple[np.ndarray, np.ndarray]:
    """Weighted local-linear fit at every frame over ±h frames with triangular weights,
    using only frames with m = 1. Returns (estimate (F,P), ‖equivalent weights‖² (F,P));
    where no fit is possible the estimate is x and the norm is inf (never selected)."""
    j = np.arange(-h, h + 1, dtype=float)
    w = 1.0 - np.abs(j) / (h + 1.0)

    def corr(a, k):
        return correlate1d(a, k, axis=0, mode="constant", cval=0.0)

    xm = x * m
    S0, S1, S2 = corr(m, w), corr(m, w * j), corr(m, w * j * j)
    T0, T1 = corr(xm, w), corr(xm, w * j)
    Q0, Q1, Q2 = corr(m, w * w), corr(m, w * w * j), corr(m, w * w * j * j)

    D = S0 * S2 - S1 * S1
    lin = D > 1e-9 * np.maximum(S0 * S2, 1e-300)
    const = ~lin & (S0 > 0)
    est = x.copy()
    var = np.full(x.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        est_lin = (S2 * T0 - S1 * T1) / D
        var_lin = (S2 * S2 * Q0 - 2.0 * S2 * S1 * Q1 + S1 * S1 * Q2) / (D * D)
        est_c = T0 / S0
        var_c = Q0 / (S0 * S0)
    est[lin], var[lin] = est_lin[lin], var_lin[lin]
    est[const], var[const] = est_c[const], var_c[const]
    return est, var


def adaptive_filter(params: np.ndarray, lost: np.ndarray | None = None, *,
                    strength: float = 1.0, fps: float = 30.0) -> np.ndarray:
    """Locally adaptive linear smoothing of a parameter track (paper §5.4, [35]).

    params (F,26) in the `dofs` order (m / rad); lost (F,) bool, frames whose tracking
    failed (not used as data, filled by interpolation). Returns a new (F,26) array: palm
    rotation unwrapped and continuous, joint angles within `dofs.LOWER/UPPER`, no NaN
    (unless every frame is lost, then the input is returned unchanged as a copy).
    See the module docstring for the rule.
    """
    x = np.array(params, dtype=float, copy=True)
    if x.ndim != 2 or x.shape[1] != N_PARAMS:
        raise ValueError(f"params must be (F, {N_PARAMS}), got {x.shape}")
    F = x.shape[0]
    lost_f = np.zeros(F, bool) if lost is None else np.asarray(lost, bool).reshape(-1)
    if lost_f.shape[0] != F:
        raise ValueError(f"lost must be ({F},), got {np.shape(lost)}")
    if strength < 0 or not np.isfinite(strength):
        raise ValueError("strength must be >= 0")
    if F == 0 or lost_f.all():
        return x

    good = ~lost_f[:, None] & np.isfinite(x)
    has_data = good.any(axis=0)             # columns with no good value are left alone

    # Unwrap palm rotation over the good frames (lost frames are filled afterwards).
    for c in range(ROTATION.start, ROTATION.stop):
        g = good[:, c]
        if g.sum() > 1:
            x[g, c] = np.unwrap(x[g, c])

    x = _fill(x, good)
    x0 = np.where(np.isfinite(x), x, 0.0)  # stand-in for no-data columns
    m = good.astype(float)

    H = int(round(strength * _BASE_HALF_WIDTH * fps / 30.0))
    if strength > 0:
        H = max(H, 1)
    sigma = noise_sigma(x0, good)
    if H == 0 or F < 3 or not (sigma > 0).any():
        out = x
    else:
        # Candidate estimates at h = 0..H and the ICI rule.
        lo = np.where(good, x0, -np.inf)     # h = 0: the value itself (σ_0 = σ)
        hi = np.where(good, x0, np.inf)
        lo = lo - GAMMA * sigma
        hi = hi + GAMMA * sigma
        est = [x0]
        alive = good.copy()
        h_sel = np.zeros(x0.shape, dtype=np.int64)
        for h in range(1, H + 1):
            e, v = _local_linear(x0, m, h)
            s = np.where(np.isfinite(v), sigma * np.sqrt(np.where(np.isfinite(v), v, 0.0)),
                         np.inf)
            lo = np.maximum(lo, e - GAMMA * s)
            hi = np.minimum(hi, e + GAMMA * s)
            alive &= (lo <= hi) & np.isfinite(s)
            h_sel[alive] = h
            est.append(e)
        # Erode the window map by one frame: never smooth wide right next to a frame that
        # needed a narrow window (keeps both sides of a sharp event sharp).
        if F > 2:
            h_sel = np.where(good, h_sel, H)              # lost frames do not constrain
            h_sel = minimum_filter1d(h_sel, size=3, axis=0, mode="nearest")
        stack = np.stack(est)                             # (H+1, F, P)
        out = np.take_along_axis(stack, h_sel[None], axis=0)[0]
        out[:, sigma <= 0] = x0[:, sigma <= 0]
        out = _fill(out, good)                            # lost frames from filtered good ones

    out = np.where(has_data[None, :], out, np.asarray(params, dtype=float))
    return np.clip(out, LOWER, UPPER)


def filter_quaternions(q: np.ndarray) -> np.ndarray:
    """Make a quaternion track sign-continuous: q[t] is negated whenever its dot product
    with the (already corrected) q[t-1] is negative. q (F,...,4), frames on axis 0 (e.g.
    (F,B,4) for B bones); components otherwise unchanged. Returns a new array."""
    q = np.array(q, dtype=float, copy=True)
    if q.ndim < 2 or q.shape[-1] != 4:
        raise ValueError(f"q must be (F,...,4), got {q.shape}")
    if q.shape[0] < 2:
        return q
    d = np.sum(q[1:] * q[:-1], axis=-1)                  # raw consecutive dot products
    step = np.where(d < 0, -1.0, 1.0)                    # NaN / 0 count as continuous
    sign = np.concatenate([np.ones((1,) + step.shape[1:]), np.cumprod(step, axis=0)])
    return q * sign[..., None]
