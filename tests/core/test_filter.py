"""Tests for the §5.4 animation clean-up filter (smd_handcap.track.filter)."""
import numpy as np
import pytest

from smd_handcap.model import dofs
from smd_handcap.track.filter import adaptive_filter, filter_quaternions, smoothing_ratio

F = 300
FPS = 30.0
TAP_JOINT = dofs.PARAM_INDEX["index_mcp_flex"]   # limits -10°..90°, room for 1.2 rad
NOISE = np.r_[[0.003] * 3, [0.02] * 3, np.full(20, 0.02)]   # m, rad, rad


def smooth_truth(seed=0, n=F):
    """A smooth hand-like trajectory: slow sines on every parameter, joints well inside their
    limits (so clipping cannot help or hurt the comparison)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FPS
    mid = (dofs.LOWER[6:] + dofs.UPPER[6:]) / 2
    amp = (dofs.UPPER[6:] - dofs.LOWER[6:]) * 0.25
    P = np.zeros((n, 26))
    P[:, 0:3] = [0.0, 0.0, 0.5] + 0.04 * np.sin(2 * np.pi * 0.3 * t[:, None] + [0, 1, 2])
    P[:, 3:6] = 0.5 * np.sin(2 * np.pi * rng.uniform(0.2, 0.5, 3) * t[:, None] + [0, 1, 2])
    P[:, 6:] = mid + amp * np.sin(2 * np.pi * rng.uniform(0.2, 0.7, 20) * t[:, None]
                                  + rng.uniform(0, 2 * np.pi, 20))
    return P


def noisy(P, seed=1, scale=1.0):
    return P + np.random.default_rng(seed).normal(size=P.shape) * NOISE * scale


def tap_truth(n=80, start=40):
    """A fast finger tap: 0 -> 1.2 rad in 3 frames, held 3 frames, back in 3 frames."""
    x = np.zeros(n)
    x[start:start + 4] = np.linspace(0.0, 1.2, 4)
    x[start + 4:start + 6] = 1.2
    x[start + 5:start + 9] = np.linspace(1.2, 0.0, 4)
    P = np.zeros((n, 26))
    P[:, 2] = 0.5
    P[:, TAP_JOINT] = x
    return P, x


def box(x, width):
    """Plain moving average of the same support, edges held."""
    h = width // 2
    return np.convolve(np.pad(x, h, mode="edge"), np.ones(width) / width, mode="valid")


def rms(a):
    return float(np.sqrt(np.mean(np.square(a))))


# --- noise reduction -----------------------------------------------------------------------

def test_noise_reduction_on_smooth_trajectory():
    T = smooth_truth()
    X = noisy(T)
    Y = adaptive_filter(X, fps=FPS)
    err_raw = np.sqrt(np.mean((X - T) ** 2, axis=0)) / NOISE
    err_flt = np.sqrt(np.mean((Y - T) ** 2, axis=0)) / NOISE
    factor = rms(err_raw) / rms(err_flt)
    # ideal for pure noise with a 9-tap triangular window is ~2.7
    assert factor > 1.8, factor   # measured 2.19 (1.96..2.4 over seeds)
    assert np.all(err_flt < err_raw / 1.3), err_raw / err_flt   # every parameter improves (>=1.5x)


def test_the_ratio_follows_motion_over_noise():
    # a column that moves fast gets a wider band than one that only jitters, and more
    # noise on the same motion narrows it
    T = smooth_truth()
    T[:, TAP_JOINT] = 0.6 + 0.5 * np.sin(2 * np.pi * 2.0 * np.arange(F) / FPS)
    good = np.ones_like(T, bool)
    rho = smoothing_ratio(noisy(T), good)
    assert rho[TAP_JOINT] > 10 * np.median(rho)
    assert smoothing_ratio(noisy(T, scale=3.0), good)[TAP_JOINT] < rho[TAP_JOINT] / 3


def test_pure_jitter_is_smoothed_strongly():
    base = np.zeros((F, 26))
    base[:, :6] = [0, 0, 0.5, 0.1, 0.2, 0.3]
    base[:, 6:] = (dofs.LOWER[6:] + dofs.UPPER[6:]) / 2
    X = noisy(base, seed=3)
    Y = adaptive_filter(X)
    factor = np.mean(np.std(X, axis=0) / np.std(Y, axis=0))
    assert factor > 2.3, factor


def test_strength_controls_the_amount():
    T = smooth_truth()
    X = noisy(T)
    e = [rms((adaptive_filter(X, strength=s) - T) / NOISE) for s in (0.0, 0.5, 1.0)]
    assert e[0] > e[1] > e[2]


# --- preservation of fast motion ---------------------------------------------------------

@pytest.mark.parametrize("seed", range(5))
def test_fast_tap_keeps_peak_and_timing_box_does_not(seed):
    P, x = tap_truth()
    rng = np.random.default_rng(seed)
    Pn = P + rng.normal(size=P.shape) * NOISE
    y = adaptive_filter(Pn, fps=FPS)[:, TAP_JOINT]
    b = box(Pn[:, TAP_JOINT], 9)                          # same support as H = 4
    true_peak = x.max()
    assert abs(y.max() - true_peak) <= 0.1 * true_peak, y.max()
    # lag: time of the rising half-height crossing, and the plateau centre
    def rise(sig):
        i = np.argmax(sig > 0.6)
        return i - 1 + (0.6 - sig[i - 1]) / (sig[i] - sig[i - 1])
    assert abs(rise(y) - rise(x)) <= 1.0
    # the box filter of the same width flattens the tap far more
    assert abs(b.max() - true_peak) > 2 * abs(y.max() - true_peak)
    assert b.max() < 0.8 * true_peak
    # and away from the tap the jitter is still smoothed
    quiet = np.r_[5:30, 60:75]
    assert np.std(y[quiet]) < 0.6 * np.std(Pn[quiet, TAP_JOINT])


def test_fast_global_motion_has_no_lag():
    # palm sweeping 0.4 m in 0.4 s (1 m/s peak) along x, with jitter, ending at the take's end
    t = np.arange(90) / FPS
    T = np.zeros((90, 26))
    T[:, 2] = 0.5
    T[:, 0] = 0.2 * np.tanh((t - 1.5) / 0.12)
    T[:, 3] = 3.0 * t                                     # fast palm spin, 3 rad/s
    X = noisy(T, seed=4)
    Y = adaptive_filter(X)
    for c in (0, 3):
        # lag by least squares between the (sub-frame shifted) filtered and the true track
        fine = np.linspace(-5, 5, 1001)
        sse = [np.sum((np.interp(np.arange(90) + k, np.arange(90), Y[:, c]) - T[:, c])[10:-10] ** 2)
               for k in fine]
        assert abs(fine[int(np.argmin(sse))]) < 0.25, (c, fine[int(np.argmin(sse))])
    # the end of the take (still spinning) is not pulled back
    assert abs(Y[-1, 3] - T[-1, 3]) < 3 * NOISE[3]
    assert rms(Y[:, 0] - T[:, 0]) < rms(X[:, 0] - T[:, 0])


# --- lost frames --------------------------------------------------------------------------

def test_lost_frames_are_not_used_and_filled():
    T = smooth_truth(n=120)
    X = noisy(T)
    lost = np.zeros(120, bool)
    lost[[0, 1, 17, 50, 119]] = True
    lost[70:80] = True
    X[lost] = 100.0                                       # garbage the filter must ignore
    X[50, :] = np.nan
    Y = adaptive_filter(X, lost)
    assert Y.shape == X.shape and np.isfinite(Y).all()
    # filled values are close to the truth (interpolation from good neighbours)
    assert np.abs(Y[lost] - T[lost]).max() < 0.2
    assert np.abs(Y[[17, 50]] - T[[17, 50]]).max() < 5 * NOISE.max()
    # the garbage did not leak into neighbours
    good = ~lost
    assert np.abs(Y[good] - T[good]).max() < 5 * NOISE.max()
    # held at the ends: frames 0, 1 equal the first good filtered value
    np.testing.assert_allclose(Y[0], Y[2])
    np.testing.assert_allclose(Y[1], Y[2])
    # inside the gap: linear between the filtered frames around it
    w = (np.arange(70, 80) - 69) / 11.0
    np.testing.assert_allclose(Y[70:80], (1 - w)[:, None] * Y[69] + w[:, None] * Y[80], atol=1e-12)


def test_nan_values_count_as_lost():
    T = smooth_truth(n=60)
    X = noisy(T)
    X[30, 12] = np.nan
    Y = adaptive_filter(X)
    assert np.isfinite(Y).all()
    assert abs(Y[30, 12] - T[30, 12]) < 5 * NOISE[12]


def test_all_lost_returns_input_unchanged():
    X = noisy(smooth_truth(n=20))
    X[3] = np.nan
    Y = adaptive_filter(X, np.ones(20, bool))
    np.testing.assert_array_equal(Y, X)
    assert Y is not X


@pytest.mark.parametrize("n", [1, 2])
def test_tiny_takes(n):
    X = noisy(smooth_truth(n=n))
    Y = adaptive_filter(X)
    assert Y.shape == (n, 26) and np.isfinite(Y).all()
    np.testing.assert_allclose(Y, dofs.constrain(X))
    Y = adaptive_filter(X, np.r_[True, np.zeros(n - 1, bool)])
    np.testing.assert_allclose(Y, np.tile(dofs.constrain(X[-1]), (n, 1)) if n == 2 else X)


def test_bad_shapes_raise():
    with pytest.raises(ValueError):
        adaptive_filter(np.zeros((10, 25)))
    with pytest.raises(ValueError):
        adaptive_filter(np.zeros((10, 26)), np.zeros(9, bool))
    with pytest.raises(ValueError):
        adaptive_filter(np.zeros((10, 26)), strength=-1)


# --- angles and limits --------------------------------------------------------------------

def test_palm_rotation_crossing_pi_stays_continuous():
    n = 120
    T = np.zeros((n, 26))
    T[:, 2] = 0.5
    T[:, 3] = np.linspace(2.5, 4.0, n)                    # rz crosses +π
    T[:, 5] = np.linspace(-2.8, -3.6, n)                  # ry crosses -π
    X = noisy(T, seed=7)
    X[:, 3:6] = np.angle(np.exp(1j * X[:, 3:6]))          # tracker reports wrapped angles
    lost = np.zeros(n, bool)
    lost[55:65] = True                                    # the crossing happens while lost
    Y = adaptive_filter(X, lost)
    assert np.abs(np.diff(Y[:, 3:6], axis=0)).max() < 0.15
    # same rotations as the truth (modulo 2π), and smoothed
    d = np.angle(np.exp(1j * (Y[:, 3:6] - T[:, 3:6])))
    assert np.abs(d).max() < 5 * NOISE[3]
    assert rms(d[~lost]) < 0.6 * rms(np.angle(np.exp(1j * (X[~lost, 3:6] - T[~lost, 3:6]))))
    # starts on the input's branch
    assert abs(Y[0, 3] - X[0, 3]) < 5 * NOISE[3]


def test_joint_limits_respected():
    T = smooth_truth()
    T[:, 6:] = np.clip(T[:, 6:] * 1.0, dofs.LOWER[6:], dofs.UPPER[6:])
    T[100:200, 6:] = dofs.UPPER[6:]                       # resting on the upper limits
    T[200:, 6:] = dofs.LOWER[6:]                          # and on the lower ones
    X = noisy(T, scale=3.0)                               # noise pushes values outside
    assert (X[:, 6:] > dofs.UPPER[6:]).any() and (X[:, 6:] < dofs.LOWER[6:]).any()
    Y = adaptive_filter(X, strength=2.0)
    assert (Y >= dofs.LOWER).all() and (Y <= dofs.UPPER).all()


# --- strength 0 -----------------------------------------------------------------------------

def test_strength_zero_is_identity():
    T = smooth_truth(n=100)
    X = np.clip(noisy(T), dofs.LOWER, dofs.UPPER)
    np.testing.assert_array_equal(adaptive_filter(X, strength=0.0), X)
    lost = np.zeros(100, bool)
    lost[40:43] = True
    Y = adaptive_filter(X, lost, strength=0.0)
    np.testing.assert_array_equal(Y[~lost], X[~lost])
    w = np.array([1, 2, 3]) / 4.0
    np.testing.assert_allclose(Y[40:43], (1 - w)[:, None] * X[39] + w[:, None] * X[43])


def test_fps_scales_the_window():
    # the same motion sampled at 60 fps gets a window twice as long in frames: similar
    # noise reduction per second of signal, still no lag
    t60 = np.arange(600) / 60.0
    T = np.zeros((600, 26))
    T[:, 2] = 0.5
    T[:, 10] = 0.6 + 0.4 * np.sin(2 * np.pi * 0.5 * t60)
    X = noisy(T, seed=9)
    e60 = rms(adaptive_filter(X, fps=60.0)[:, 10] - T[:, 10])
    e30 = rms(adaptive_filter(X, fps=30.0)[:, 10] - T[:, 10])
    assert e60 < e30 < rms(X[:, 10] - T[:, 10])


# --- quaternions ----------------------------------------------------------------------------

def test_filter_quaternions_sign_continuity():
    rng = np.random.default_rng(11)
    n, B = 200, 3
    t = np.linspace(0, 4 * np.pi, n)
    axis = np.array([[0, 0, 1], [1, 0, 0], [0.6, 0.8, 0]])
    q = np.concatenate([np.cos(t / 2)[:, None, None] * np.ones((1, B, 1)),
                        np.sin(t / 2)[:, None, None] * axis[None]], axis=-1)    # (n,B,4)
    flips = rng.choice([-1.0, 1.0], size=(n, B))
    q_in = q * flips[..., None]
    q_out = filter_quaternions(q_in)
    assert q_out.shape == (n, B, 4)
    dots = np.sum(q_out[1:] * q_out[:-1], axis=-1)
    assert (dots >= 0).all()
    # each output is ± its input (same rotation), and the first frame is untouched
    same = np.sum(q_out * q_in, axis=-1)
    np.testing.assert_allclose(np.abs(same), 1.0)
    np.testing.assert_array_equal(q_out[0], q_in[0])
    # the input's flips are undone: the output matches the smooth track up to one global sign
    s = np.sign(np.sum(q_out[0] * q[0], axis=-1))
    np.testing.assert_allclose(q_out, q * s[None, :, None], atol=1e-12)
    # a single frame passes through
    np.testing.assert_array_equal(filter_quaternions(q_in[:1]), q_in[:1])


# --- the rule's properties on known signals ------------------------------------------------

def test_bake_default_halves_the_noise_and_keeps_slow_motion():
    # white noise on slow motion: its std halved on average (the kept ~4 Hz band bounds
    # it), its jitter (mean |second difference|, what the bench's target is on) cut 3x on
    # every parameter
    T = smooth_truth(seed=5)
    X = noisy(T, seed=6)
    Y = adaptive_filter(X, strength=0.5)
    factor = np.std(X - T, axis=0) / np.std(Y - T, axis=0)
    assert factor.mean() >= 2.0 and factor.min() >= 1.7, factor
    jitter = np.abs(np.diff(X - T, 2, axis=0)).mean(0) / np.abs(np.diff(Y - T, 2, axis=0)).mean(0)
    assert jitter.min() >= 3.0, jitter


def test_linear_ramp_is_reproduced_also_at_the_ends_and_across_a_gap():
    t = np.arange(60, dtype=float)
    P = np.zeros((60, 26))
    P[:, 2] = 0.4 + 0.002 * t
    P[:, 3] = -1.0 + 0.05 * t
    P[:, TAP_JOINT] = 0.1 + 0.01 * t
    lost = np.zeros(60, bool)
    lost[20:26] = True
    X = P.copy()
    X[lost] = 5.0
    np.testing.assert_allclose(adaptive_filter(X, lost), P, atol=1e-6)


def test_zero_phase_reading_backwards_gives_the_same_track():
    T = smooth_truth(seed=8, n=120)
    X = noisy(T, seed=9)
    np.testing.assert_allclose(adaptive_filter(X[::-1])[::-1], adaptive_filter(X), atol=1e-6)


def test_a_fast_step_is_kept_where_a_fixed_strong_low_pass_would_round_it():
    # the finger snaps 0 -> 1 rad in two frames and stays: within 0.15 rad of the truth two
    # frames either side of the step, noise on the plateaus still reduced
    n = 120
    x = np.where(np.arange(n) < 60, 0.0, 1.0)
    x[59:61] = [0.33, 0.67]
    P = np.zeros((n, 26))
    P[:, 2] = 0.5
    P[:, TAP_JOINT] = 0.1 + x
    X = noisy(P, seed=10)
    y = adaptive_filter(X, strength=0.5)[:, TAP_JOINT]
    assert np.abs(y[[57, 62]] - P[[57, 62], TAP_JOINT]).max() < 0.15
    flat = np.r_[5:50, 70:115]
    assert np.std(y[flat] - P[flat, TAP_JOINT]) < 0.75 * np.std(X[flat, TAP_JOINT] - P[flat, TAP_JOINT])


def test_a_take_that_starts_and_ends_lost_is_filtered_as_its_found_part():
    T = smooth_truth(seed=12, n=400)
    X = noisy(T, seed=13)
    lost = np.zeros(400, bool)
    lost[:150] = lost[-100:] = True
    Y = adaptive_filter(X, lost, strength=0.5)
    np.testing.assert_allclose(Y[150:300], adaptive_filter(X[150:300], strength=0.5), atol=1e-9)
    np.testing.assert_allclose(Y[:150], np.repeat(Y[150:151], 150, axis=0))
