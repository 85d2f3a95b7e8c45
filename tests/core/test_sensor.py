"""Sensor noise model: sigma(z), dropout, quantisation, edge holes, determinism."""
import numpy as np
import pytest

from smd_handcap.synth.sensor import SensorModel, edge_masks


def plane(z, shape=(200, 200)):
    return np.full(shape, z, np.float32)


@pytest.mark.parametrize("z", [0.5, 1.0])
def test_sigma_on_flat_plane_matches_model(z):
    model = SensorModel(quantisation=0.0, dropout=0.0)
    out = model.apply(plane(z), np.random.default_rng(1))
    expected = 0.0015 * (z / 0.5) ** 2
    assert model.sigma(z) == pytest.approx(expected)
    assert out.std() == pytest.approx(expected, rel=0.03)      # 40k samples: ~0.4 % error
    assert abs(out.mean() - z) < 3 * expected / 200


def test_sigma_grows_quadratically_with_quantisation():
    model = SensorModel(dropout=0.0)
    s1 = model.apply(plane(0.6), np.random.default_rng(2)).std()
    s2 = model.apply(plane(1.2), np.random.default_rng(2)).std()
    assert s2 / s1 == pytest.approx(4.0, rel=0.08)


def test_dropout_fraction():
    model = SensorModel(dropout=0.1, edge_holes=False)
    d = plane(0.5)
    d[:, :50] = 0.0                                             # no-data stays no-data
    out = model.apply(d, np.random.default_rng(3))
    assert not out[:, :50].any()
    lost = (out[:, 50:] == 0).mean()
    assert lost == pytest.approx(0.1, abs=0.006)


def test_quantisation_steps_are_one_millimetre():
    model = SensorModel(dropout=0.0, edge_holes=False)
    v, u = np.mgrid[0:100, 0:100]
    out = model.apply((0.5 + 0.0003 * u).astype(np.float32), np.random.default_rng(4))
    values = np.unique(out[out > 0].astype(np.float64))
    steps = values / 0.001
    assert np.abs(steps - np.round(steps)).max() < 1e-3
    assert np.diff(values).min() == pytest.approx(0.001, abs=1e-6)
    assert len(values) > 10


def step_scene():
    """Near box (0.5 m) in front of a far wall (0.9 m), plus a flat region far from edges."""
    d = plane(0.9, (120, 160))
    d[30:90, 40:100] = 0.5
    return d


def test_holes_at_step_edge_not_on_flat_region():
    model = SensorModel(dropout=0.0, sigma_at_half_metre=0.0)
    d = step_scene()
    out = model.apply(d, np.random.default_rng(5))
    far_band, near_edge = edge_masks(d, 0.02, 1)
    # The 1-px band on the far side of the step is always removed ...
    assert far_band.sum() == 2 * (62 + 60)          # ring around the box, corners included
    assert not out[far_band].any()
    assert not out[29, 40:100].any() and not out[90, 40:100].any()
    # ... about half of the box's own boundary pixels are lost ...
    assert 0.3 < (out[near_edge] == 0).mean() < 0.7
    # ... and nothing is lost away from edges.
    interior = np.zeros(d.shape, bool)
    interior[33:87, 43:97] = True
    interior[:, 110:] = True
    assert np.all(out[interior] > 0)
    assert np.allclose(out[interior], d[interior], atol=0.0005 + 1e-6)


def test_silhouette_against_no_data_is_an_edge():
    d = np.zeros((50, 50), np.float32)
    d[10:40, 10:40] = 0.5
    far_band, near_edge = edge_masks(d, 0.02)
    assert not far_band.any()
    assert near_edge.sum() == 4 * 29 and near_edge[10, 20] and not near_edge[20, 20]


def test_range_limits():
    model = SensorModel(dropout=0.0, edge_holes=False, min_range=0.2, max_range=1.0)
    d = plane(0.5, (10, 30))
    d[:, :10] = 0.1
    d[:, 20:] = 1.5
    out = model.apply(d, np.random.default_rng(6))
    assert not out[:, :10].any() and not out[:, 20:].any() and (out[:, 10:20] > 0).all()


def test_deterministic_for_fixed_seed_and_input_untouched():
    d = step_scene()
    before = d.copy()
    model = SensorModel()
    a = model.apply(d, np.random.default_rng(7))
    b = model.apply(d, np.random.default_rng(7))
    c = model.apply(d, np.random.default_rng(8))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.array_equal(d, before) and a is not d
    assert a.dtype == np.float32


def test_nan_input_is_no_data():
    d = plane(0.5, (20, 20))
    d[5, 5] = np.nan
    out = SensorModel(dropout=0.0).apply(d, np.random.default_rng(0))
    assert out[5, 5] == 0 and np.isfinite(out).all()
