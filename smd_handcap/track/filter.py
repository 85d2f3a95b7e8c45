"""Clean-up of tracked parameter tracks for animation (paper §5.4 "Animation").

Bray et al. smooth the noisy tracking results with "a simple linear adaptive filter that
substitutes each data value by a linear combination of itself and its neighbours" [35]
(Sudarsky & House, 'An integrated approach towards the representation, manipulation and
reuse of pre-recorded motion', CA 2000). The paper gives no weights; this module adapts
them to each parameter of each take:

Rule (`adaptive_filter`)
    Every parameter is smoothed by a fixed-interval Rauch–Tung–Striebel smoother with a
    constant-velocity model (track/rts.py): a linear combination of each value and its
    neighbours on both sides (zero-phase, no lag; a straight line passes unchanged). Its one
    knob per parameter, the ratio ρ of the motion's acceleration variance to the tracker's
    noise variance, is estimated from the take (a plug-in estimate):

    1. a pilot smooth at a fixed ratio `PILOT_RATIO` (about 6 Hz at 30 fps);
    2. the noise variance r: the mean square of the data minus the pilot; the motion's
       q = 1.5·mean((Δ²pilot)²) over runs of three good frames (for white acceleration
       of density q, Δ²x has variance ⅔·q);
    3. ρ = max(q / (r · `K_DEFAULT`), `MIN_RATIO`) / (strength / 0.5)²: at the bake's
       default strength 0.5 at least `MIN_RATIO` (a band of about 4 Hz is always kept),
       stronger smoothing for a larger strength.

    So a parameter that really moves fast (a tapping finger, the palm of a quick take)
    keeps a wide band, one that only jitters (the palm while the fingers tap) is smoothed
    strongly. The same weights on parameters whose errors are coupled are not forced: the
    measured tracks showed the per-parameter ratio lowers the keypoint error more.

Other rules
    - Lost frames (`lost`, or non-finite values) are never used as data; after filtering
      their values are linearly interpolated from the filtered good neighbours (held at the
      ends). All-lost input is returned unchanged.
    - Palm rotation Euler angles are unwrapped (over the good frames) before filtering; the
      output is that continuous track (no 2π jumps; it starts on the input's branch and may
      leave [-π, π]).
    - All parameters are clipped to `dofs.LOWER/UPPER` (joint limits) at the end.
    - `fps`: the pilot's and the floor's ratios are per frame at 30 fps and scaled by
      (30 / fps)⁴, so they keep their cut-off in Hz.
    - `strength` = 0 returns the (filled, clipped, unwrapped) input; larger smooths more.

Measured on tracked takes with ground truth: docs/method.md ("Smoothing").

`filter_quaternions` makes a quaternion track sign-continuous (q and -q are the same
rotation; Blender interpolates the components, so a sign flip would spin the bone).
"""
from __future__ import annotations

import numpy as np

from ..model.dofs import LOWER, N_PARAMS, ROTATION, UPPER
from .rts import cv_smooth

PILOT_RATIO = 5.0       # per frame at 30 fps: the pilot that separates noise from motion
K_DEFAULT = 5.0         # the noise weight at strength 0.5 (the bake's default)
MIN_RATIO = 0.5         # per frame at 30 fps: the strongest smoothing (about 4 Hz)
_MAX_RATIO = 1e6        # a noise-free column: the data as it is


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


def smoothing_ratio(x: np.ndarray, good: np.ndarray, *, strength: float = 0.5,
                    fps: float = 30.0) -> np.ndarray:
    """The per-column ratio ρ (P,) of the rule (module docstring) for x (F,P) with frames
    `good` (F,P): the motion's acceleration variance over K times the tracker's noise."""
    per_frame = (30.0 / fps) ** 4
    pilot = cv_smooth(x, good, np.full(x.shape[1], PILOT_RATIO * per_frame))
    res = np.where(good, x - pilot, 0.0)
    r = (res ** 2).sum(axis=0) / np.maximum(good.sum(axis=0), 1)
    d2 = np.diff(pilot, 2, axis=0)
    ok = good[:-2] & good[1:-1] & good[2:]          # a bridged gap is not the motion's
    q = 1.5 * (d2 ** 2 * ok).sum(axis=0) / np.maximum(ok.sum(axis=0), 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.where(r > 0, q / (r * K_DEFAULT), _MAX_RATIO)
    rho = np.clip(rho, MIN_RATIO * per_frame, _MAX_RATIO)
    return rho / (strength / 0.5) ** 2


def adaptive_filter(params: np.ndarray, lost: np.ndarray | None = None, *,
                    strength: float = 1.0, fps: float = 30.0) -> np.ndarray:
    """Adaptive linear smoothing of a parameter track (paper §5.4, [35]).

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
    if strength == 0 or F < 3:
        out = x
    else:
        rho = smoothing_ratio(x0, good, strength=strength, fps=fps)
        out = _fill(cv_smooth(x0, good, rho), good)   # lost frames from filtered good ones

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
