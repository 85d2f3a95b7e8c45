"""The real-sensor artefacts change the depth as described (synth/real_sensor.py)."""
import numpy as np
import pytest

from smd_handcap.synth.real_sensor import (
    RealSensorModel,
    disparity_steps,
    grazing_angle_deg,
    multipath_bias,
)
from smd_handcap.synth.sensor import SensorModel

QUIET = SensorModel(sigma_at_half_metre=0.0, quantisation=0.0, dropout=0.0, edge_holes=False)
OFF = dict(base=QUIET, multipath=0.0, flying_prob=0.0, baseline=0.0, grazing_deg=89.9, dark_fraction=0.0)


def step(near=0.5, far=1.0, shape=(60, 80)):
    d = np.full(shape, far, np.float32)
    d[:, :40] = near
    return d


def test_all_off_leaves_depth_alone():
    d = step()
    out = RealSensorModel(**OFF).apply(d, np.random.default_rng(0), 300.0)
    np.testing.assert_allclose(out, d, atol=1e-6)


def test_flying_pixels_between_the_surfaces_on_the_far_side_of_an_edge():
    d = step()
    out = RealSensorModel(**{**OFF, "flying_prob": 1.0}).apply(d, np.random.default_rng(1), 300.0)
    between = (out > 0.51) & (out < 0.99)
    assert between[:, 40].mean() > 0.95           # the far-side column next to the edge
    assert not between[:, :40].any() and not between[:, 42:].any()


def test_multipath_pushes_pixels_near_a_surface_behind_them():
    d = np.full((80, 80), 0.80, np.float32)
    d[30:50, 10:30] = 0.77                        # 3 cm in front of the wall
    d[30:50, 50:70] = 0.30                        # 50 cm in front: no multipath
    bias = multipath_bias(d, 0.25, 9, 0.06)
    assert bias[30:50, 10:30].mean() > 0.001
    assert bias[30:50, 10:30].max() <= 0.25 * 0.03 + 1e-6
    assert np.all(bias[30:50, 50:70] == 0)
    assert np.all(bias[:5, :5] == 0)              # the wall itself: nothing behind it


def test_structured_light_steps_grow_as_z_squared():
    fx, b, sub = 300.0, 0.05, 8.0
    z = np.linspace(0.95, 1.05, 5000, dtype=np.float32)[None]
    q = disparity_steps(z, fx, b, sub)
    levels = np.unique(q)
    spacing = np.median(np.diff(levels))
    assert spacing == pytest.approx(1.0 ** 2 / (fx * b * sub), rel=0.1)     # ~8 mm at 1 m
    near = np.unique(disparity_steps(np.linspace(0.45, 0.55, 5000, dtype=np.float32)[None], fx, b, sub))
    assert np.median(np.diff(near)) == pytest.approx(spacing / 4, rel=0.15)


def test_grazing_surfaces_lose_pixels_facing_ones_do_not():
    fx = 300.0
    v = np.arange(100, dtype=np.float32)[:, None]
    flat = np.full((100, 100), 0.6, np.float32)
    steep = (0.6 * np.exp(6.0 * v / fx)) * np.ones((1, 100), np.float32)    # dz/dy = 6: ~80.5 deg
    assert np.median(grazing_angle_deg(steep, fx)) > 78
    sensor = RealSensorModel(**{**OFF, "grazing_deg": 72.0})
    assert (sensor.apply(flat, np.random.default_rng(2), fx) > 0).all()
    # the chance of a hole rises linearly from 72 deg to 1 at 90: (80.5 - 72) / 18 here
    holes = (sensor.apply(steep, np.random.default_rng(2), fx)[2:-2, 2:-2] == 0).mean()
    assert holes == pytest.approx((80.5 - 72) / 18, abs=0.05)


def test_dark_patches_are_holes_in_blobs():
    d = np.full((120, 160), 0.7, np.float32)
    out = RealSensorModel(**{**OFF, "dark_fraction": 0.05, "dark_hole_prob": 1.0}).apply(
        d, np.random.default_rng(3), 300.0)
    holes = out == 0
    assert holes.mean() == pytest.approx(0.05, abs=0.01)
    # blobs, not salt: most holes have a hole for a neighbour
    assert (holes[1:, :] & holes[:-1, :]).sum() > 0.7 * holes[1:, :].sum()


def test_deterministic_per_seed():
    d = step()
    a = RealSensorModel().apply(d, np.random.default_rng(5), 300.0)
    b = RealSensorModel().apply(d, np.random.default_rng(5), 300.0)
    np.testing.assert_array_equal(a, b)
