"""Bake solved params onto the rig as a NEW action (Blender 5.0 layered actions).

`bake_action(armature_obj, model, params (F,26), frames, name, ...)` is the one function the
operator, the command line and the tests use. Conversion params -> pose-bone channels (`pose_channels`):

- target pose of every mapped rig bone r (model bone b), armature space:
      Mpose_r = A⁻¹ · C · G_b · model_rest_b⁻¹ · R_r · S
  A = armature world matrix, C = camera_world · diag(1,-1,-1,1) (OpenCV -> world),
  G_b = `kinematics.pose_bones(model, params)[..., b]` (camera space), R_r the rig bone's
  rest in rig space, S = diag(s,s,s,1) with s the rig scale (`rig_read.rig_scale`: rig
  space = armature space × s metres). When model and rig frames agree (the built-in hand)
  the basis rotation of bones b >= 1 is the quaternion of `kinematics.local_rotations`.
- basis from Blender's chain  Mpose_r = Mpose_parent · M_parent⁻¹ · M_r · basis_r,
  parents first. Rig bones between mapped bones (metacarpals) keep identity (keyed so);
  bones above the palm (forearm) are taken at rest.

Keys are written with `keyframe_points.foreach_set` (no keyframe_insert), quaternions kept
continuous. An existing action is never overwritten or deleted: the new one gets a unique
name, and an action it replaces on the rig keeps a fake user.
"""
from __future__ import annotations

import inspect

import bpy
import numpy as np
from bpy.props import BoolProperty, StringProperty

from ..smd_handcap.model import dofs, kinematics

CHANNELS = (("location", 3), ("rotation_quaternion", 4), ("scale", 3))


# ---- maths ----------------------------------------------------------------------------------

def quaternions_from_matrices(rot: np.ndarray) -> np.ndarray:
    """(...,3,3) rotation matrices -> (...,4) unit quaternions (w, x, y, z), w >= 0 branch-free."""
    r = np.asarray(rot, float)
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    q = np.stack([
        np.sqrt(np.maximum(0.0, 1 + m00 + m11 + m22)) / 2,
        np.sqrt(np.maximum(0.0, 1 + m00 - m11 - m22)) / 2,
        np.sqrt(np.maximum(0.0, 1 - m00 + m11 - m22)) / 2,
        np.sqrt(np.maximum(0.0, 1 - m00 - m11 + m22)) / 2], -1)
    q[..., 1] = np.copysign(q[..., 1], r[..., 2, 1] - r[..., 1, 2])
    q[..., 2] = np.copysign(q[..., 2], r[..., 0, 2] - r[..., 2, 0])
    q[..., 3] = np.copysign(q[..., 3], r[..., 1, 0] - r[..., 0, 1])
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def continuous_quaternions(q: np.ndarray) -> np.ndarray:
    """(F,...,4): flip signs along axis 0 so consecutive quaternions have a dot >= 0."""
    q = np.array(q, float)
    if len(q) < 2:
        return q
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    q[1:] *= flips[..., None]
    return q


def _decompose(m: np.ndarray):
    """(F,4,4) -> location (F,3), quaternion (F,4), scale (F,3)."""
    loc = m[:, :3, 3]
    lin = m[:, :3, :3]
    scale = np.linalg.norm(lin, axis=1)                       # column norms
    u, _, vt = np.linalg.svd(lin / scale[:, None, :])
    rot = u @ vt                                              # nearest rotation
    return loc, quaternions_from_matrices(rot), scale


def _matrix(x) -> np.ndarray:
    return np.array([list(row) for row in x], float)


def _rig_rest(bone, s: float) -> np.ndarray:
    """(4,4) a rig bone's rest matrix in rig space (armature space, heads × s)."""
    m = _matrix(bone.matrix_local)
    m[:3, 3] *= s
    return m


def rig_pose_matrices(armature_obj, model, params: np.ndarray, camera_world=None,
                      rig_scale=1.0, hand_scale=None) -> dict:
    """{rig bone name: (F,4,4) pose matrix in armature space (pose_bone.matrix)} for every
    mapped rig bone, so that the rig's world pose matches `kinematics.pose_bones`.

    rig_pose_world = C · G_b · model_rest_b⁻¹ · rig_rest_r (rig_read's relation between model
    and rig frames), in armature space  Mpose_r = A⁻¹ · C · K · G_b · model_rest_b⁻¹ · R_r · S,
    K = the tracker's hand scale `hand_scale (F,)` about the wrist (identity when None)."""
    params = np.atleast_2d(np.asarray(params, float))
    if params.shape[1] != dofs.N_PARAMS:
        raise ValueError(f"params must be (F, {dofs.N_PARAMS}), got {params.shape}")
    if camera_world is None:
        cam = np.eye(4)
    elif isinstance(camera_world, bpy.types.Object):
        from .take_import import camera_to_world
        cam = camera_to_world(camera_world)
    else:
        cam = np.asarray(camera_world, float).reshape(4, 4)
    s = float(np.mean(rig_scale))
    source = model.source_bones or {b: b for b in model.bone_names}
    bones = armature_obj.data.bones
    names = [source.get(b, b) for b in model.bone_names]
    missing = [n for n in names if n not in bones]
    if missing:
        raise KeyError(f"rig {armature_obj.name!r} has no bone(s) {', '.join(missing[:4])}")
    g = kinematics.pose_bones(model, params)                          # (F,B,4,4) camera
    if hand_scale is not None:                # tracker's fitted hand size, about the wrist
        k = np.broadcast_to(np.asarray(hand_scale, float), (len(params),))
        scale_m = np.tile(np.eye(4), (len(params), 1, 1))
        scale_m[:, :3, :3] *= k[:, None, None]
        scale_m[:, :3, 3] = params[:, dofs.TRANSLATION] * (1.0 - k[:, None])
        g = scale_m[:, None] @ g
    left = np.linalg.inv(_matrix(armature_obj.matrix_world)) @ cam
    scale = np.diag([s, s, s, 1.0])
    out = {}
    for b, name in enumerate(names):
        right = np.linalg.inv(model.bone_rest[b]) @ _rig_rest(bones[name], s) @ scale
        out[name] = left[None] @ g[:, b] @ right[None]
    return out


def pose_channels(armature_obj, model, params: np.ndarray, camera_world=None,
                  rig_scale=1.0, hand_scale=None) -> dict:
    """{rig bone name: {'location': (F,3), 'rotation_quaternion': (F,4), 'scale': (F,3)}}:
    the pose-bone basis channels that put the rig in the pose `params (F,26)`.

    camera_world: (4,4) OpenCV camera space -> world (take_import.camera_to_world), or a camera
    object; None = identity. Mapped bones get the basis solving Blender's chain
    Mpose_r = Mpose_parent · M_parent⁻¹ · M_r · basis_r; bones between mapped bones
    (metacarpals) get identity; bones above the palm are taken at rest."""
    params = np.atleast_2d(np.asarray(params, float))
    n = len(params)
    target = rig_pose_matrices(armature_obj, model, params, camera_world, rig_scale, hand_scale)
    bones = armature_obj.data.bones
    rest = {b.name: _matrix(b.matrix_local) for b in bones}
    pose = {}                                    # (F,4,4) or (4,4) armature-space pose
    out = {}
    zeros, ones = np.zeros((n, 3)), np.ones((n, 3))
    identity_q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))

    def visit(bone, below_mapped: bool):
        name = bone.name
        parent = bone.parent
        parent_pose = pose[parent.name] if parent is not None else None
        if parent is None:
            chain = rest[name]                  # pose with identity basis
        else:
            chain = parent_pose @ (np.linalg.inv(rest[parent.name]) @ rest[name])
        if name in target:
            basis = np.linalg.inv(chain) @ target[name]
            loc, quat, scl = _decompose(np.broadcast_to(basis, (n, 4, 4)))
            out[name] = {"location": loc, "rotation_quaternion": continuous_quaternions(quat),
                         "scale": scl}
            pose[name] = target[name]
        else:
            pose[name] = chain
            has_mapped_below = any(c.name in target for c in bone.children_recursive)
            if below_mapped and has_mapped_below:
                out[name] = {"location": zeros, "rotation_quaternion": identity_q,
                             "scale": ones}
        for child in bone.children:
            visit(child, below_mapped or name in target)

    for bone in bones:
        if bone.parent is None:
            visit(bone, False)
    return out


# ---- smoothing ------------------------------------------------------------------------------

def smooth_params(params: np.ndarray, lost=None, strength: float = 1.0, fps: float | None = None):
    """The core adaptive filter when it exists (`smd_handcap.track.filter.adaptive_filter`), blended
    with the raw motion by `strength`; returns (params, used_filter: bool)."""
    try:
        from ..smd_handcap.track.filter import adaptive_filter
    except ImportError:
        return np.asarray(params, float), False
    params = np.asarray(params, float)
    lost = np.zeros(len(params), bool) if lost is None else np.asarray(lost, bool)
    kwargs = {}
    sig = inspect.signature(adaptive_filter).parameters
    if fps is not None and "fps" in sig:
        kwargs["fps"] = float(fps)
    if "strength" in sig:
        kwargs["strength"] = strength
        filtered = adaptive_filter(params, lost, **kwargs)
    else:
        filtered = params + strength * (adaptive_filter(params, lost, **kwargs) - params)
    return np.asarray(filtered, float), True


# ---- the action -----------------------------------------------------------------------------

def _fcurve(channelbag, data_path, index, group, frames, values):
    fc = channelbag.fcurves.new(data_path, index=index, group_name=group)
    kp = fc.keyframe_points
    kp.add(len(frames))
    co = np.empty((len(frames), 2), np.float32)
    co[:, 0], co[:, 1] = frames, values
    kp.foreach_set("co", co.ravel())
    kp.foreach_set("interpolation", np.full(len(frames), _LINEAR, np.int32))
    fc.update()
    return fc


_LINEAR = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value


def bake_action(armature_obj, model, params, frames, name: str, *, camera_world=None,
                rig_scale=1.0, hand_scale=None, lost=None, smooth: bool = False,
                strength: float = 1.0,
                nla: bool = False, nla_name: str | None = None, assign: bool = True):
    """Write a NEW action keying the rig to `params (F,26)` at scene `frames (F,)`.

    Returns the action (its name is `name`, made unique by Blender if taken). With `assign`
    the action and its slot become the rig's active action (a replaced action keeps a fake
    user); with `nla` the action is put on a new NLA track/strip named `nla_name` instead."""
    params = np.atleast_2d(np.asarray(params, float))
    frames = np.asarray(frames, float).ravel()
    if len(frames) != len(params):
        raise ValueError(f"{len(frames)} frames for {len(params)} parameter rows")
    if len(frames) == 0:
        raise ValueError("nothing to bake: no solved frames")
    if smooth:
        render = bpy.context.scene.render
        params, _ = smooth_params(params, lost, strength, fps=render.fps / render.fps_base)
    channels = pose_channels(armature_obj, model, params, camera_world, rig_scale, hand_scale)

    action = bpy.data.actions.new(name)          # a unique name: never replaces an action
    slot = action.slots.new(id_type='OBJECT', name=armature_obj.name)
    layer = action.layers.new("Hand Capture")
    strip = layer.strips.new(type='KEYFRAME')
    bag = strip.channelbag(slot, ensure=True)
    for bone_name, chans in channels.items():
        pbone = armature_obj.pose.bones[bone_name]
        if pbone.rotation_mode != 'QUATERNION':
            pbone.rotation_mode = 'QUATERNION'
        for prop, size in CHANNELS:
            base = f'pose.bones["{bpy.utils.escape_identifier(bone_name)}"].{prop}'
            values = chans[prop]
            for i in range(size):
                _fcurve(bag, base, i, bone_name, frames, values[:, i])
    action["smd_handcap_frames"] = [float(frames[0]), float(frames[-1])]

    if assign or nla:
        ad = armature_obj.animation_data or armature_obj.animation_data_create()
        old = ad.action
        if old is not None and old != action and not old.use_fake_user:
            old.use_fake_user = True             # never lose the user's action
        if nla:
            track = ad.nla_tracks.new()
            track.name = nla_name or name
            nla_strip = track.strips.new(nla_name or name, int(round(frames[0])), action)
            nla_strip.action_slot = slot         # the user's active action stays as it was
        else:
            ad.action = action
            ad.action_slot = slot
    return action


def unique_action_name(base: str) -> str:
    """`base`, or `base.001`, ... : the name bake_action's new action will get."""
    if base not in bpy.data.actions:
        return base
    i = 1
    while f"{base}.{i:03d}" in bpy.data.actions:
        i += 1
    return f"{base}.{i:03d}"


class SMDHAND_OT_bake(bpy.types.Operator):
    """Bake the solved motion onto the rig as a new action (the rig's existing actions are kept)"""
    bl_idname = "smd_handcap.bake"
    bl_label = "Bake Action"
    bl_options = {'REGISTER', 'UNDO'}

    action_name: StringProperty(name="Action Name", default="",
                                description="Name of the new action (default: the take's name)")
    smooth: BoolProperty(name="Smooth", default=True,
                         description="Smooth with the adaptive filter before baking (when available)")
    nla: BoolProperty(name="Push to NLA", default=False,
                      description="Put the action on a new NLA strip named after the take")

    @classmethod
    def poll(cls, context):
        from .solve import RESULT_PROP, scene_rig
        arm = scene_rig(context)
        if arm is None:
            cls.poll_message_set("Choose the hand rig (Use Rig) first")
            return False
        if RESULT_PROP not in arm:
            cls.poll_message_set("Solve the take first")
            return False
        return True

    def invoke(self, context, event):
        from . import preferences
        prefs = preferences.get(context)
        if prefs is not None and not self.properties.is_property_set("smooth"):
            self.smooth = prefs.use_filter
        if not self.properties.is_property_set("nla"):
            self.nla = context.scene.smd_handcap.use_nla
        return self.execute(context)

    def execute(self, context):
        from . import preferences
        from .solve import get_result, model_for_rig, scene_rig
        arm = scene_rig(context)
        res = get_result(arm)
        if res is None:
            self.report({'ERROR'}, "Nothing solved yet: run Solve first")
            return {'CANCELLED'}
        try:
            model, rig_scale = model_for_rig(arm)
        except Exception as exc:
            self.report({'ERROR'}, f"Cannot read the rig {arm.name!r}: {exc}")
            return {'CANCELLED'}
        prefs = preferences.get(context)
        strength = prefs.filter_strength if prefs else 0.5
        take_name = res["take_name"] or "Hand Capture"
        name = self.action_name or take_name
        try:
            action = bake_action(arm, model, res["params"], res["frames"], name,
                                 camera_world=res["camera_world"], rig_scale=rig_scale,
                                 hand_scale=res["hand_scale"],
                                 lost=res["lost"], smooth=self.smooth, strength=strength,
                                 nla=self.nla, nla_name=take_name)
        except (ValueError, KeyError) as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        self.report({'INFO'}, f"Baked {len(res['frames'])} frames to action {action.name!r}")
        return {'FINISHED'}


classes = (SMDHAND_OT_bake,)
