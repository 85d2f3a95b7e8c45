"""Intrinsics: JSON round trip, validation messages, projection conventions."""
import json

import numpy as np
import pytest

from smd_handcap.depth.camera import JSON_KEYS, Intrinsics, IntrinsicsError


def test_default_is_plausible_60_degree_camera():
    K = Intrinsics.default()
    assert (K.width, K.height) == (320, 240)
    hfov = 2 * np.degrees(np.arctan(K.width / 2 / K.fx))
    assert hfov == pytest.approx(60.0)
    assert K.fx == K.fy
    assert (K.cx, K.cy) == (159.5, 119.5)
    assert K.depth_scale == 0.001 and K.fps == 30.0


def test_json_roundtrip_exact_keys(tmp_path):
    K = Intrinsics(640, 480, 600.0, 601.0, 320.5, 240.25, depth_scale=0.0002, fps=60.0)
    path = tmp_path / "intrinsics.json"
    K.save(path)
    data = json.loads(path.read_text())
    assert set(data) == set(JSON_KEYS)
    assert Intrinsics.from_json(path) == K
    assert Intrinsics.load(path) == K
    assert not [p for p in tmp_path.iterdir() if p.name != "intrinsics.json"]  # no temp left


@pytest.mark.parametrize("field,value,words", [
    ("fx", 0, "focal"), ("fy", -3.0, "focal"), ("width", 0, "size"),
    ("height", 240.5, "size"), ("cx", "abc", "number"), ("depth_scale", 0, "> 0"),
    ("width", True, "number"),
])
def test_bad_field_names_file_and_field(tmp_path, field, value, words):
    data = Intrinsics.default().to_dict()
    data[field] = value
    path = tmp_path / "intrinsics.json"
    path.write_text(json.dumps(data))
    with pytest.raises(IntrinsicsError) as exc:
        Intrinsics.from_json(path)
    msg = str(exc.value)
    assert str(path) in msg and f"'{field}'" in msg and words in msg


def test_missing_key_and_missing_file_and_bad_json(tmp_path):
    data = Intrinsics.default().to_dict()
    del data["cy"]
    path = tmp_path / "intrinsics.json"
    path.write_text(json.dumps(data))
    with pytest.raises(IntrinsicsError, match=r"intrinsics\.json.*missing key.*cy"):
        Intrinsics.from_json(path)
    with pytest.raises(IntrinsicsError, match="not found"):
        Intrinsics.from_json(tmp_path / "nope.json")
    path.write_text("{not json")
    with pytest.raises(IntrinsicsError, match="not valid JSON"):
        Intrinsics.from_json(path)


def test_constructor_validates():
    with pytest.raises(IntrinsicsError, match="fx"):
        Intrinsics(320, 240, -1.0, 1.0, 0, 0)


def test_project_backproject_roundtrip_and_convention():
    K = Intrinsics.default(640, 480)
    # A point on the optical axis lands on the principal point; +x right, +y down.
    uv = K.project([0.0, 0.0, 1.0])
    assert np.allclose(uv, [K.cx, K.cy])
    uv = K.project([[0.1, 0.0, 1.0], [0.0, 0.1, 1.0]])
    assert uv[0, 0] > K.cx and uv[1, 1] > K.cy
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.3, -0.2, 0.3], [0.3, 0.2, 2.0], size=(4, 5, 3))
    uv, z = K.project_with_depth(pts)
    assert uv.shape == (4, 5, 2) and z.shape == (4, 5)
    back = K.backproject(uv[..., 0], uv[..., 1], z)
    assert np.allclose(back, pts)


def test_depth_to_points_formula():
    K = Intrinsics(4, 3, 2.0, 4.0, 1.5, 1.0)
    depth = np.full((3, 4), 2.0)
    pts = K.depth_to_points(depth)
    assert pts.shape == (3, 4, 3)
    v, u = 2, 3
    assert np.allclose(pts[v, u], [(u - 1.5) * 2.0 / 2.0, (v - 1.0) * 2.0 / 4.0, 2.0])
    with pytest.raises(ValueError):
        K.depth_to_points(np.zeros((4, 3)))


def test_scaled_keeps_field_of_view_and_centre():
    K = Intrinsics.default(640, 480)
    k = K.scaled(160, 120)
    assert (k.width, k.height) == (160, 120)
    assert k.fx == pytest.approx(K.fx / 4)
    assert (k.cx, k.cy) == pytest.approx((79.5, 59.5))
    # The same 3D point lands on the corresponding low-res pixel.
    p = np.array([0.05, -0.03, 0.6])
    assert np.allclose((K.project(p) + 0.5) / 4 - 0.5, k.project(p))
