"""The smoothing bench's filters and measures (bench/smoothing_bench.py) on a known signal:
the truth plus tracker-like noise, so each claim can fail without tracking a take."""
import numpy as np

from bench import smoothing_bench as sb
from smd_handcap.model import dofs, kinematics
from smd_handcap.model.default_hand import default_hand
from smd_handcap.synth.takes import motion_params


def _noisy(motion="grasp", frames=90, sigma=0.01, seed=0):
    truth = motion_params(motion, frames)
    rng = np.random.default_rng(seed)
    noise = rng.normal(0, sigma, truth.shape)
    noise[:, dofs.TRANSLATION] *= 0.1                        # ~1 mm on the position
    return truth, np.clip(truth + noise, dofs.LOWER, dofs.UPPER)


def test_jitter_of_a_straight_line_is_zero_and_of_noise_is_not():
    kp = np.linspace(0, 1, 20)[:, None, None] * np.ones((20, 21, 3))
    assert sb.jitter_mm(kp) < 1e-9
    assert sb.jitter_mm(kp + np.random.default_rng(0).normal(0, 1e-3, kp.shape)) > 1.0


def test_every_filter_lowers_the_jitter_and_the_adaptive_one_the_error():
    model = default_hand("right")
    truth, noisy = _noisy()
    lost = np.zeros(len(noisy), bool)
    lost[40] = True
    s = sb.scores(model, sb.smoothed(noisy, lost), kinematics.keypoints(model, truth))
    for f in ("adaptive", "adaptive 1.0", "butterworth", "one euro"):
        assert s[f]["jitter"] < s["raw"]["jitter"], f
    assert s["adaptive 1.0"]["jitter"] <= 0.5 * s["raw"]["jitter"]
    assert s["adaptive 1.0"]["mean"] < s["raw"]["mean"]


def test_butterworth_is_zero_phase_and_one_euro_is_causal():
    t = np.arange(120) / 30.0
    p = np.zeros((120, dofs.N_PARAMS))
    j = dofs.PARAM_INDEX["index_mcp_flex"]
    p[:, j] = 0.6 + 0.5 * np.sin(2 * np.pi * 0.5 * t)          # slow: passes unchanged, no lag
    b = sb.butterworth(p)
    assert np.abs(b[20:-20, j] - p[20:-20, j]).max() < 0.01
    later = p.copy()
    later[80:, j] += 0.3                                        # the future does not change the past
    np.testing.assert_allclose(sb.one_euro(later)[:80], sb.one_euro(p)[:80])


def test_plot_is_written(tmp_path):
    import cv2
    x = np.sin(np.linspace(0, 6, 50))
    sb.plot_png(tmp_path / "p.png", x, x + 0.01, x, "test")
    img = cv2.imread(str(tmp_path / "p.png"))
    assert img is not None and img.shape == (720, 900, 3) and (img < 128).any()


def test_the_bakes_lowpass_option_is_the_benchs_butterworth():
    from smd_handcap.bake.smoothing import butterworth
    truth, noisy = _noisy(seed=3)
    lost = np.zeros(len(noisy), bool)
    np.testing.assert_allclose(sb.butterworth(noisy, lost), butterworth(noisy, lost))
    model = default_hand("right")
    s = sb.scores(model, {"raw": noisy, "low": butterworth(noisy, lost)},
                  kinematics.keypoints(model, truth))
    assert s["low"]["noise"] < 0.5 * s["raw"]["noise"]


def test_the_held_out_set_shares_no_take_with_the_tuning_set():
    # tuning: takes.py's motions at seed 0 with the built-in hand (1, 0) and the 0.9x hand
    tuning = {(1.0, 0.0, 0), (0.9, 0.06, 0)}
    assert not {(sc, pe, sd) for _, sc, pe, sd in sb.HELDOUT_PLAIN} & tuning
    assert all(sd != 0 for *_, sd in sb.HELDOUT_PLAIN)
    from smd_handcap.synth.eval_motions import EVAL_MOTIONS
    scene = sb.HELDOUT_SCENE + tuple((m, h, s) for m, h, _, s in sb.HELDOUT_PROPS)
    assert set(EVAL_MOTIONS) <= {m for m, _, _ in scene}
    assert not any(h.startswith("builtin") for _, h, _ in scene)
    # the fast take's worst-frame target can be read on every held-out set
    assert any(m == "fast" for m, *_ in sb.HELDOUT_PLAIN) and any(m == "fast" for m, *_ in sb.HELDOUT_SCENE)
    assert any(m == "fast" for m, *_ in sb.HELDOUT_PROPS)
