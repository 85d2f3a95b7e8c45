"""Target poses of a rig's bones from a solved take, both ways of using a rig.

`model_targets`: the rig *is* the tracker's model (read_rig). Every mapped rig bone r of
model bone b gets, in armature space,

    pose_r = A⁻¹ · C · K · G_b · model_rest_b⁻¹ · R_r · S

A = armature world matrix, C = OpenCV camera -> world, K = the tracker's hand scale about
the wrist, G_b the model's posed bone (camera space), R_r the rig bone's rest (heads × s),
S = diag(s,s,s,1), s = metres per armature unit.

`retarget_targets`: the take was tracked with the performer's hand (another model) and is
put onto the character's skeleton as joint rotations; the character keeps its proportions.
Both hands are compared in a hand frame H (wrist -> middle base = +y, little -> index base
in the palm plane = +x): Q = H_rig · H_model⁻¹ takes model directions to rig directions.
With the palm held at its rest pose, a finger bone's rig orientation is

    T_r(t) = Q · M_palm · P(t)⁻¹ · O_b(t) · (Q · M_b)⁻¹ · Aim_r · R_r

(O_b, P: the model bone's and palm's posed rotations; M: model rest; Aim_r: the smallest
rotation turning the rig bone's rest +y onto Q · M_b's +y): the rig bone points the way the
performer's does, relative to the palm. The palm's own rotation is either relative to the
forearm (the take's motion since its first frame, in the palm's frame:
`palm_rotation_relative`), in world space (`palm_pose_world`, with location for a palm
without a parent), in a chosen reference's space (a bone or an object, e.g. the chest or a
prop: `follow_reference`, the world pose carried along as the reference moves from its
pose on the first frame), or not keyed (fingers only).
"""
from __future__ import annotations

import numpy as np

from ..model import dofs, kinematics
from ..model.hand_model import keypoints_from_bones

WRIST_MODES = ("RELATIVE", "WORLD", "REFERENCE", "NONE")


def hand_frame(wrist, index_base, middle_base, little_base) -> np.ndarray:
    """(3,3) columns x, y, z of the hand frame from four joint positions."""
    y = np.asarray(middle_base, float) - wrist
    y /= np.linalg.norm(y)
    x = np.asarray(index_base, float) - little_base
    x = x - y * (x @ y)
    nx = np.linalg.norm(x)
    if nx < 1e-9:
        raise ValueError("the hand's index and little bases coincide: no hand frame")
    x /= nx
    return np.column_stack([x, y, np.cross(x, y)])


def model_hand_frame(model) -> np.ndarray:
    """The hand frame of a HandModel's rest pose."""
    kp = keypoints_from_bones(model.bone_rest, model.bone_length)[1]
    k = dofs.KEYPOINT_NAMES
    return hand_frame(kp[0], kp[k.index("index_mcp")], kp[k.index("middle_mcp")],
                      kp[k.index("little_mcp")])


def smallest_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3,3) the smallest rotation taking direction a onto direction b."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if np.linalg.norm(v) < 1e-12:
        if c > 0:
            return np.eye(3)
        axis = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def model_targets(model, params, rig_rest: dict, armature_world, camera_world, rig_scale=1.0,
                  hand_scale=None) -> dict:
    """{rig bone: (F,4,4) pose in armature space} for the rig that is the model.
    `rig_rest`: {rig bone: (4,4) matrix_local} of the mapped bones (model.source_bones)."""
    params = np.atleast_2d(np.asarray(params, float))
    if params.shape[1] != dofs.N_PARAMS:
        raise ValueError(f"params must be (F, {dofs.N_PARAMS}), got {params.shape}")
    s = float(np.mean(rig_scale))
    source = model.source_bones or {b: b for b in model.bone_names}
    g = kinematics.pose_bones(model, params)                          # (F,B,4,4) camera
    if hand_scale is not None:
        k = np.broadcast_to(np.asarray(hand_scale, float), (len(params),))
        scale_m = np.tile(np.eye(4), (len(params), 1, 1))
        scale_m[:, :3, :3] *= k[:, None, None]
        scale_m[:, :3, 3] = params[:, dofs.TRANSLATION] * (1.0 - k[:, None])
        g = scale_m[:, None] @ g
    left = np.linalg.inv(np.asarray(armature_world, float)) @ np.asarray(camera_world, float)
    scale = np.diag([s, s, s, 1.0])
    out = {}
    for b, bone in enumerate(model.bone_names):
        name = source.get(bone, bone)
        r = np.array(rig_rest[name], float)
        r[:3, 3] *= s
        out[name] = left[None] @ g[:, b] @ (np.linalg.inv(model.bone_rest[b]) @ r @ scale)[None]
    return out


def retarget_targets(model, params, mapping: dict, rig_rest: dict, rig_heads: dict) -> dict:
    """{rig bone: (F,4,4)} finger-bone poses (armature space) with the palm held at its rest
    pose; `mapping` model bone -> rig bone (all 16), `rig_rest` their matrix_local,
    `rig_heads` their heads (armature space). Rotations only: heads follow the rig's chain."""
    params = np.atleast_2d(np.asarray(params, float))
    q = rig_alignment(model, mapping, rig_heads)
    g = kinematics.pose_bones(model, params)[..., :3, :3]            # (F,B,3,3)
    m = model.bone_rest[:, :3, :3]
    palm = dofs.BONE_INDEX["palm"]
    rel = m[palm][None, None] @ np.swapaxes(g[:, palm:palm + 1], -1, -2) @ g   # palm at rest
    out = {}
    for b, bone in enumerate(model.bone_names):
        if bone == "palm":
            continue
        r_rest = np.asarray(rig_rest[mapping[bone]], float)
        model_dir = q @ m[b]
        aim = smallest_rotation(r_rest[:3, 1], model_dir[:, 1])
        corr = np.linalg.inv(model_dir) @ aim @ r_rest[:3, :3]
        t = np.tile(r_rest, (len(params), 1, 1))
        t[:, :3, :3] = q[None] @ rel[:, b] @ corr[None]
        out[mapping[bone]] = t
    return out


def rig_alignment(model, mapping: dict, rig_heads: dict) -> np.ndarray:
    """Q (3,3): model directions -> rig armature directions (hand frames at rest)."""
    h_model = model_hand_frame(model)
    h_rig = hand_frame(*(np.asarray(rig_heads[mapping[b]], float)
                         for b in ("palm", "index1", "middle1", "little1")))
    return h_rig @ h_model.T


def palm_rotation_relative(model, params, mapping: dict, rig_rest: dict, rig_heads: dict,
                           reference: int = 0) -> np.ndarray:
    """(F,3,3) the palm's basis rotation: the tracked palm's rotation since frame
    `reference`, in the rig palm's own frame (relative to its parent, the forearm)."""
    params = np.atleast_2d(np.asarray(params, float))
    q = rig_alignment(model, mapping, rig_heads)
    palm = dofs.BONE_INDEX["palm"]
    p = kinematics.pose_bones(model, params)[:, palm, :3, :3]
    delta = p[reference].T[None] @ p                                  # model palm local
    k = np.linalg.inv(q @ model.bone_rest[palm, :3, :3]) @ np.asarray(
        rig_rest[mapping["palm"]], float)[:3, :3]
    return np.linalg.inv(k)[None] @ delta @ k[None]


def palm_pose_world(model, params, mapping: dict, rig_rest: dict, rig_heads: dict,
                    armature_world, camera_world) -> np.ndarray:
    """(F,4,4) the palm's pose in armature space following the tracked palm in world space
    (its head on the tracked wrist; rotation mapped through the hand frames)."""
    params = np.atleast_2d(np.asarray(params, float))
    q = rig_alignment(model, mapping, rig_heads)
    palm = dofs.BONE_INDEX["palm"]
    g = kinematics.pose_bones(model, params)[:, palm]                 # camera
    left = np.linalg.inv(np.asarray(armature_world, float)) @ np.asarray(camera_world, float)
    world = left[None] @ g
    r_rest = np.asarray(rig_rest[mapping["palm"]], float)
    corr = np.linalg.inv(q @ model.bone_rest[palm, :3, :3]) @ r_rest[:3, :3]
    out = np.tile(np.eye(4), (len(params), 1, 1))
    rot = world[:, :3, :3]
    rot = rot / np.linalg.norm(rot, axis=1, keepdims=True)
    out[:, :3, :3] = rot @ corr[None]
    out[:, :3, 3] = world[:, :3, 3]
    return out


def follow_reference(target: np.ndarray, reference_world: np.ndarray,
                     armature_world) -> np.ndarray:
    """(F,4,4) armature-space poses: `target` (F,4,4, armature space, as `palm_pose_world`)
    carried along by a reference whose world matrices per frame are `reference_world`
    (F,4,4): A⁻¹ · R_t · R_0⁻¹ · A · target_t. So the wrist follows the take as seen from the
    reference (the camera rides with it from the first frame) and moves with it."""
    a = np.asarray(armature_world, float)
    r = np.asarray(reference_world, float)
    carry = np.linalg.inv(a)[None] @ r @ np.linalg.inv(r[0])[None] @ a[None]
    return carry @ np.asarray(target, float)
