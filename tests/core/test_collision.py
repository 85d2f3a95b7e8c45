"""collision.py: the thumb-sphere / capsule penetrations against a direct computation."""
import numpy as np

from smd_handcap import synth
from smd_handcap.model import dofs, kinematics
from smd_handcap.model.collision import _point_segment_distance, capsules_of
from smd_handcap.model.default_hand import default_hand


def test_penetration_matches_point_segment_distances():
    model = default_hand()
    caps = capsules_of(model)
    rng = np.random.default_rng(0)
    poses = synth.motion_params("grasp", 30) + rng.normal(0, 0.2, (30, dofs.N_PARAMS)) * dofs.IS_ANGLE
    for p in dofs.constrain(poses)[::5]:
        a = kinematics.skinning_matrices(model, p)
        pen, t, diff, dist = caps.penetration(a, 1.1)
        pts = kinematics.skin_points(model, p, caps.sphere_rest, np.eye(model.n_bones)[caps.sphere_bone])
        for j, (bone, (head, tail)) in enumerate(zip(caps.capsule_bone, caps.capsule_rest)):
            h, tl = (a[bone] @ np.append(x, 1.0) for x in (head, tail))
            direct = _point_segment_distance(pts, h, tl)
            want = 1.1 * (caps.sphere_radius + caps.capsule_radius[j]) - direct - caps.slack[:, j]
            assert np.allclose(pen[:, j], want, atol=1e-9)
        assert np.allclose(np.linalg.norm(diff, axis=-1), dist)
        assert np.all((t >= 0) & (t <= 1))
