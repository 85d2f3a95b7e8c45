"""The constant-velocity RTS smoother (smd_handcap.track.rts) against its stated response."""
import numpy as np

from smd_handcap.track.rts import cv_smooth


def test_steady_response_is_the_smoothing_splines():
    # a sinusoid far from the ends comes out scaled by 1 / (1 + (2 - 2cos w)^2 / rho)
    n, w = 600, 2 * np.pi * 0.08
    t = np.arange(n)
    y = np.sin(w * t)[:, None] * np.ones((1, 3))
    rho = np.array([0.5, 5.0, 50.0])
    out = cv_smooth(y, np.ones_like(y, bool), rho)
    mid = slice(150, 450)
    gain = np.sum(out[mid] * y[mid], axis=0) / np.sum(y[mid] ** 2, axis=0)
    np.testing.assert_allclose(gain, 1 / (1 + (2 - 2 * np.cos(w)) ** 2 / rho), rtol=0.02)


def test_missing_values_are_bridged_not_used():
    y = np.linspace(0, 1, 50)[:, None]
    good = np.ones_like(y, bool)
    good[10:20] = False
    bad = y.copy()
    bad[10:20] = 99.0
    np.testing.assert_allclose(cv_smooth(bad, good, np.array([1.0])), y, atol=1e-6)
