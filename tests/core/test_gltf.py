"""The bpy-free glTF reader against known numbers of the WebXR generic hands."""
from pathlib import Path

import numpy as np
import pytest

from smd_handcap.synth.gltf import GltfError, load_skinned_mesh, read_glb

ASSETS = Path(__file__).resolve().parents[1] / "assets" / "webxr-generic-hand"


@pytest.mark.parametrize("side", ["left", "right"])
def test_counts_and_weights(side):
    m = load_skinned_mesh(ASSETS / f"{side}.glb")
    assert m.positions.shape == (1360, 3)
    assert m.triangles.shape == (2314, 3)
    assert len(m.joint_names) == 25 and m.inverse_bind.shape == (25, 4, 4)
    assert "wrist" in m.joint_names and "pinky-finger-tip" in m.joint_names
    assert m.triangles.min() == 0 and m.triangles.max() == 1359
    assert m.joints.max() < 25
    np.testing.assert_allclose(m.weights.sum(1), 1.0, atol=1e-6)
    # a hand about 18 cm from wrist to middle fingertip, in metres
    length = np.linalg.norm(m.bind_world[m.joint_index("middle-finger-tip"), :3, 3]
                            - m.bind_world[m.joint_index("wrist"), :3, 3])
    assert 0.16 < length < 0.20


def test_bind_pose_known_numbers():
    m = load_skinned_mesh(ASSETS / "right.glb")
    # the node hierarchy at rest is the bind pose: world matrices = inv(inverse bind)
    np.testing.assert_allclose(m.joint_world, m.bind_world, atol=1e-5)
    # the wrist node's translation in the file (the armature node has no transform)
    np.testing.assert_allclose(m.bind_world[m.joint_index("wrist"), :3, 3],
                               [0.039126083, 0.055775471, 0.009157167], atol=1e-6)
    # bind matrices are rigid (rotation + translation)
    rot = m.bind_world[:, :3, :3]
    np.testing.assert_allclose(rot @ rot.transpose(0, 2, 1), np.broadcast_to(np.eye(3), rot.shape), atol=1e-5)
    np.testing.assert_allclose(m.positions.min(0), [-0.018640433, -0.133907825, -0.078467324], atol=1e-7)


def test_json_chunk_and_not_a_glb(tmp_path):
    doc, binary = read_glb(ASSETS / "left.glb")
    assert doc["asset"]["version"] == "2.0" and len(binary) == doc["buffers"][0]["byteLength"]
    bad = tmp_path / "x.glb"
    bad.write_bytes(b"not a glb file at all")
    with pytest.raises(GltfError, match="x.glb"):
        read_glb(bad)
