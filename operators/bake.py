"""Bake solved params onto the rig as a NEW action (Blender 5.0 layered actions).

`bake_action(armature_obj, model, params (F,26), frames, name, ...)` is the one function the
operator, the command line and the tests use; `rig_channels` computes the channels (also
for the solve's live preview, so preview and bake agree). The maths is bpy-free in
smd_handcap/bake/ (retarget.py: target poses, channels.py: Blender's pose chain, rotation
modes, keys.py: key reduction); this module reads the rig and writes the keys.

Two ways (rig_control.resolve_mode):
- MODEL: the rig is the tracker's model; every mapped bone, and every weighted bone that
  moves with one (a flat glTF rig's metacarpals and tips), follows the solved pose exactly.
- RETARGET: `model` is the performer's hand; joint rotations go bone to bone onto the
  mapped bones (Rigify: its FK controls), the character keeps its proportions (no location
  or scale keys on fingers), the wrist is relative to the forearm (`wrist='RELATIVE'`), in
  world space (`'WORLD'`: the palm's location too when it has no parent), in the space of a
  named bone or object (`'REFERENCE'` with `wrist_reference`: the chest, a prop; the wrist
  follows the take as seen from it and moves with it) or left alone (`'NONE'`, fingers
  only). In world and reference space the palm's parent is read as evaluated on each frame
  (an animated forearm is allowed for). The action goes on its own NLA track when the rig already has
  an action (the body's animation keeps playing).

Keys: each bone's own rotation mode (Euler curves continuous by Blender's Euler filter),
only the channels that leave their rest value, and with `tolerance_mm` > 0 only the frames
needed to stay within that many mm at the fingertips (LINEAR between them: the bound holds
exactly). Lost frames are keyed on the armature's `smd_handcap_lost` property (CONSTANT
0/1). An existing action is never overwritten or deleted.
"""
from __future__ import annotations

import inspect

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty

from ..smd_handcap.bake import channels as chan
from ..smd_handcap.bake import keys as keyred
from ..smd_handcap.bake import retarget
from ..smd_handcap.bake.rotations import continuous_quaternions, quaternions_from_matrices  # noqa: F401
from ..smd_handcap.model import dofs
from . import rig_control
from .rig_control import BakeError

LOST_PROP = "smd_handcap_lost"


def _matrix(x) -> np.ndarray:
    return np.array([list(row) for row in x], float)


def skeleton(armature_obj) -> chan.Skeleton:
    """The armature's bones as a bpy-free Skeleton (rest = matrix_local, armature units)."""
    bones = armature_obj.data.bones
    pose = armature_obj.pose.bones
    return chan.Skeleton(
        names=[b.name for b in bones],
        parents={b.name: (b.parent.name if b.parent else None) for b in bones},
        rest={b.name: _matrix(b.matrix_local) for b in bones},
        rotation_mode={p.name: p.rotation_mode for p in pose})


def _camera(camera_world) -> np.ndarray:
    if camera_world is None:
        return np.eye(4)
    if isinstance(camera_world, bpy.types.Object):
        from .take_import import camera_to_world
        return camera_to_world(camera_world)
    return np.asarray(camera_world, float).reshape(4, 4)


def _model_followers(armature_obj, model) -> dict:
    """{rig bone: mapped rig bone it moves with} for the weighted bones inside the hand
    that are not mapped (a flat glTF rig's metacarpals and tips; children of mapped bones
    follow them on their own and are listed too, their keys then drop as not moving)."""
    from . import rig_mapping, rig_read
    mapping = {m: (model.source_bones or {}).get(m, m) for m in model.bone_names}
    bones, _ = rig_read.rig_bones(armature_obj)
    parents, _ = rig_read.effective_parents(bones, mapping)
    fold = rig_mapping.fold_table(bones, mapping, parents)
    mapped = set(mapping.values())
    out = {}
    for b in bones:
        if b.name in mapped or not b.deform:
            continue
        bi, inside = fold.get(b.name, (0, False))
        if inside:
            out[b.name] = mapping[model.bone_names[bi]]
    return out


def rig_pose_matrices(armature_obj, model, params: np.ndarray, camera_world=None,
                      rig_scale=1.0, hand_scale=None) -> dict:
    """MODEL mode: {rig bone: (F,4,4) pose in armature space} for every mapped rig bone, so
    that the rig's world pose matches `kinematics.pose_bones` (smd_handcap.bake.retarget)."""
    source = model.source_bones or {b: b for b in model.bone_names}
    bones = armature_obj.data.bones
    names = [source.get(b, b) for b in model.bone_names]
    missing = [n for n in names if n not in bones]
    if missing:
        raise BakeError(f"rig {armature_obj.name!r} has no bone(s) {', '.join(missing[:4])} "
                        "(renamed since it was mapped?): map it again (Auto-map, Use Rig)")
    rest = {n: _matrix(bones[n].matrix_local) for n in names}
    return retarget.model_targets(model, params, rest, _matrix(armature_obj.matrix_world),
                                  _camera(camera_world), rig_scale, hand_scale)


def rig_channels(armature_obj, model, params, *, mode: str = "MODEL", mapping=None,
                 camera_world=None, rig_scale=1.0, hand_scale=None, wrist: str = "AUTO",
                 reference: int = 0, parent_pose=None, reference_world=None) -> dict:
    """{rig bone: {channel data path suffix: (F,k)}} putting the rig in the pose `params`,
    in each bone's rotation mode; MODEL: location, rotation and scale of every mapped and
    following bone; RETARGET: rotations of the mapped bones (`mapping` model -> rig bone),
    the palm's per `wrist`. `parent_pose` (F,4,4): the palm's parent's evaluated pose
    (armature space; default its rest chain); `reference_world` (F,4,4): the wrist
    reference's world matrices for 'REFERENCE' (default: held still, i.e. as 'WORLD')."""
    params = np.atleast_2d(np.asarray(params, float))
    if params.shape[1] != dofs.N_PARAMS:
        raise ValueError(f"params must be (F, {dofs.N_PARAMS}), got {params.shape}")
    skel = skeleton(armature_obj)
    if mode == "MODEL":
        targets = rig_pose_matrices(armature_obj, model, params, camera_world, rig_scale,
                                    hand_scale)
        follow = _model_followers(armature_obj, model)
        pose = chan.poses_from_targets(skel, targets, follow, len(params))
        for name in follow:
            targets[name] = pose[name]
        basis = chan.basis_from_targets(skel, targets)
        return {n: chan.channels_from_basis(b, skel.rotation_mode.get(n, "QUATERNION"))
                for n, b in basis.items()}
    if mapping is None:
        raise ValueError("RETARGET needs the rig's mapping")
    heads = {b.name: np.array(b.head_local, float) for b in armature_obj.data.bones}
    rest = skel.rest
    targets = retarget.retarget_targets(model, params, mapping, rest, heads)
    palm = mapping["palm"]
    wrist = resolve_wrist(armature_obj, palm, wrist)
    basis = chan.basis_from_targets(skel, targets)
    out = {n: chan.channels_from_basis(b, skel.rotation_mode.get(n, "QUATERNION"),
                                       parts=("rotation",)) for n, b in basis.items()}
    if wrist == "RELATIVE":
        rot = retarget.palm_rotation_relative(model, params, mapping, rest, heads, reference)
        m = np.tile(np.eye(4), (len(params), 1, 1))
        m[:, :3, :3] = rot
        out[palm] = chan.channels_from_basis(m, skel.rotation_mode.get(palm, "QUATERNION"),
                                             parts=("rotation",))
    elif wrist in ("WORLD", "REFERENCE"):
        world = _matrix(armature_obj.matrix_world)
        target = retarget.palm_pose_world(model, params, mapping, rest, heads, world,
                                          _camera(camera_world))
        if wrist == "REFERENCE" and reference_world is not None:
            target = retarget.follow_reference(target, reference_world, world)
        parent = skel.parents.get(palm)
        given = {palm: target}
        if parent is not None and parent_pose is not None:
            given[parent] = np.broadcast_to(np.asarray(parent_pose, float), (len(params), 4, 4))
        b = chan.basis_from_targets(skel, given)[palm]
        parts = ("rotation",) if skel.parents.get(palm) else ("location", "rotation")
        out[palm] = chan.channels_from_basis(b, skel.rotation_mode.get(palm, "QUATERNION"),
                                             parts=parts)
    return out


def wrist_spaces(armature_obj, palm: str, frames, wrist: str, reference: str = ""):
    """(parent_pose (F,4,4) armature space or None, reference_world (F,4,4) or None) for
    `rig_channels`: the palm's parent as evaluated on each scene frame of `frames` and, for
    'REFERENCE', the world matrix of the bone (of this armature) or object named
    `reference`. Steps the scene's frames (and puts the frame back) only when something can
    move. BakeError when the reference does not exist or is inside the hand."""
    if wrist not in ("WORLD", "REFERENCE"):
        return None, None
    bones = armature_obj.pose.bones
    ref_bone = ref_obj = None
    if wrist == "REFERENCE":
        reference = (reference or "").strip()
        if not reference:
            raise BakeError("wrist space 'reference': name the bone or object it is relative to")
        if reference in bones:
            ref_bone = bones[reference]
            hand = bones[palm]
            if ref_bone == hand or hand in ref_bone.parent_recursive:
                raise BakeError(f"wrist reference bone {reference!r} is the hand or inside it: "
                                "choose a bone above the wrist (the chest, the forearm)")
        else:
            ref_obj = bpy.data.objects.get(reference)
            if ref_obj is None:
                raise BakeError(f"wrist reference {reference!r}: no bone of that name in "
                                f"{armature_obj.name!r} and no object of that name")
    parent = bones[palm].parent
    ad = armature_obj.animation_data
    still = (ref_bone is None and ref_obj is None
             and (ad is None or (ad.action is None and not len(ad.nla_tracks))))
    scene = bpy.context.scene
    here = (scene.frame_current, scene.frame_subframe)
    steps = [None] if still else list(np.asarray(frames, float).ravel())
    par, ref = [], []
    try:
        for f in steps:
            if f is not None:
                whole = int(np.floor(f))
                scene.frame_set(whole, subframe=float(f - whole))
            if parent is not None:
                par.append(_matrix(parent.matrix))
            if ref_bone is not None:
                ref.append(_matrix(armature_obj.matrix_world) @ _matrix(ref_bone.matrix))
            elif ref_obj is not None:
                ref.append(_matrix(ref_obj.matrix_world))
    finally:
        if not still:
            scene.frame_set(here[0], subframe=here[1])
    n = len(np.asarray(frames).ravel())
    par_m = np.broadcast_to(np.array(par), (n, 4, 4)) if par else None
    return par_m, (np.array(ref) if ref else None)


def resolve_wrist(armature_obj, palm: str, wrist: str) -> str:
    wrist = (wrist or "AUTO").upper()
    if wrist == "AUTO":
        return "RELATIVE" if armature_obj.data.bones[palm].parent is not None else "WORLD"
    if wrist not in retarget.WRIST_MODES:
        raise BakeError(f"unknown wrist mode {wrist!r} (use AUTO, {', '.join(retarget.WRIST_MODES)})")
    return wrist


def pose_channels(armature_obj, model, params: np.ndarray, camera_world=None,
                  rig_scale=1.0, hand_scale=None) -> dict:
    """MODEL mode channels (kept for callers of the old name)."""
    return rig_channels(armature_obj, model, params, camera_world=camera_world,
                        rig_scale=rig_scale, hand_scale=hand_scale)


# ---- smoothing ------------------------------------------------------------------------------

SMOOTHERS = ("ADAPTIVE", "BUTTERWORTH")


def smooth_params(params: np.ndarray, lost=None, strength: float = 1.0, fps: float | None = None,
                  method: str = "ADAPTIVE"):
    """The core adaptive filter when it exists (`smd_handcap.track.filter.adaptive_filter`), blended
    with the raw motion by `strength`, or (`method='BUTTERWORTH'`) the zero-phase low-pass of
    smd_handcap/bake/smoothing.py blended the same way; returns (params, used_filter: bool)."""
    if method == "BUTTERWORTH":
        from ..smd_handcap.bake.smoothing import butterworth
        params = np.asarray(params, float)
        lost = np.zeros(len(params), bool) if lost is None else np.asarray(lost, bool)
        low = butterworth(params, lost, fps=fps or 30.0)
        base = params.copy()
        base[:, dofs.ROTATION] = np.unwrap(base[:, dofs.ROTATION], axis=0)
        return base + strength * (low - base), True
    if method != "ADAPTIVE":
        raise ValueError(f"unknown smoothing {method!r} (use {', '.join(SMOOTHERS)})")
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

def _enum(name):
    return bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items[name].value


_LINEAR, _CONSTANT, _BEZIER = _enum("LINEAR"), _enum("CONSTANT"), _enum("BEZIER")


def _fcurve(channelbag, data_path, index, group, frames, values, interpolation=None):
    fc = channelbag.fcurves.new(data_path, index=index, group_name=group)
    kp = fc.keyframe_points
    kp.add(len(frames))
    co = np.empty((len(frames), 2), np.float32)
    co[:, 0], co[:, 1] = frames, values
    kp.foreach_set("co", co.ravel())
    kp.foreach_set("interpolation", np.full(len(frames), _LINEAR if interpolation is None
                                            else interpolation, np.int32))
    fc.update()
    return fc


def _levers(armature_obj, bone_names, mapping: dict, rig_scale) -> dict:
    """{rig bone: metres from its head to the farthest tip of its digit} (the palm and the
    bones it carries: the whole hand)."""
    bones = armature_obj.data.bones
    s = float(np.mean(rig_scale))
    by_model = {v: k for k, v in mapping.items()}
    tips = {}
    for d in dofs.DIGITS:
        b3 = bones.get(mapping.get(f"{d}3", ""))
        if b3 is not None:
            tips[d] = np.array(b3.tail_local, float)
    palm = bones.get(mapping.get("palm", ""))
    hand = max((np.linalg.norm(t - np.array(palm.head_local)) for t in tips.values()),
               default=0.2 / s) if palm is not None else 0.2 / s
    out = {}
    for n in bone_names:
        m = by_model.get(n)
        b = bones[n]
        if m and m != "palm" and m[:-1] in tips:
            out[n] = s * max(np.linalg.norm(tips[m[:-1]] - np.array(b.head_local)), b.length)
        else:
            out[n] = s * hand
    return out


def bake_action(armature_obj, model, params, frames, name: str, *, camera_world=None,
                rig_scale=1.0, hand_scale=None, lost=None, smooth: bool = False,
                strength: float = 1.0, smoothing: str = "ADAPTIVE",
                nla: bool | None = False, nla_name: str | None = None,
                assign: bool = True, mode: str = "MODEL", mapping: dict | None = None,
                wrist: str = "AUTO", wrist_reference: str = "", tolerance_mm: float = 0.0,
                notes: list | None = None):
    """Write a NEW action keying the rig to `params (F,26)` at scene `frames (F,)`.

    Returns the action (its name is `name`, made unique by Blender if taken). With `assign`
    the action and its slot become the rig's active action (a replaced action keeps a fake
    user); with `nla` (None: when the rig already has an action, so the body keeps it) the
    action is put on a new NLA track/strip named `nla_name` instead. `mode`/`mapping`/
    `wrist` (and `wrist_reference`, the bone or object for 'REFERENCE'): see the module doc;
    `tolerance_mm` > 0 reduces the keys; `notes` collects what the user should know."""
    params = np.atleast_2d(np.asarray(params, float))
    frames = np.asarray(frames, float).ravel()
    if len(frames) != len(params):
        raise ValueError(f"{len(frames)} frames for {len(params)} parameter rows")
    if len(frames) == 0:
        raise ValueError("nothing to bake: no solved frames")
    if mode == "RETARGET" and mapping is None:
        raise ValueError("RETARGET needs the rig's mapping")
    lost = np.zeros(len(frames), bool) if lost is None else np.asarray(lost, bool).ravel()
    if smooth:
        render = bpy.context.scene.render
        params, _ = smooth_params(params, lost, strength, fps=render.fps / render.fps_base,
                                  method=smoothing)
    parent_pose = reference_world = None
    if mode == "RETARGET":
        wrist = resolve_wrist(armature_obj, mapping["palm"], wrist)
        parent_pose, reference_world = wrist_spaces(armature_obj, mapping["palm"], frames, wrist,
                                                    wrist_reference)
    keyed = rig_channels(armature_obj, model, params, mode=mode, mapping=mapping,
                         camera_world=camera_world, rig_scale=rig_scale, hand_scale=hand_scale,
                         wrist=wrist, parent_pose=parent_pose, reference_world=reference_world)
    rig_control.check_driven(armature_obj, list(keyed))
    if mapping is None:
        mapping = {m: (model.source_bones or {}).get(m, m) for m in model.bone_names}
    levers = _levers(armature_obj, keyed, mapping, rig_scale)

    action = bpy.data.actions.new(name)          # a unique name: never replaces an action
    slot = action.slots.new(id_type='OBJECT', name=armature_obj.name)
    layer = action.layers.new("Hand Capture")
    strip = layer.strips.new(type='KEYFRAME')
    bag = strip.channelbag(slot, ensure=True)
    n_keys = 0
    unit = float(np.mean(rig_scale))
    for bone_name, chans in keyed.items():
        pbone = armature_obj.pose.bones[bone_name]
        rot_mode = pbone.rotation_mode
        moving = {}
        for prop, values in chans.items():
            idx = np.flatnonzero(chan.moving(prop, values))
            if len(idx):
                moving[prop] = (values, idx)
        if not moving:
            continue
        keep = np.arange(len(frames))
        if tolerance_mm > 0 and len(frames) > 2:
            err = keyred.bone_error({p: v for p, (v, _) in moving.items()}, rot_mode,
                                    levers[bone_name], unit)
            keep = keyred.reduce_frames(err, len(frames), tolerance_mm / 4.0)
        keep = np.union1d(keep, _lost_edges(lost))
        base_path = f'pose.bones["{bpy.utils.escape_identifier(bone_name)}"]'
        for prop, (values, idx) in moving.items():
            for i in idx:
                _fcurve(bag, f"{base_path}.{prop}", int(i), bone_name, frames[keep], values[keep, i])
                n_keys += len(keep)
    if lost.any():
        armature_obj[LOST_PROP] = 0
        edges = _lost_edges(lost)
        _fcurve(bag, f'["{LOST_PROP}"]', 0, "Hand Capture", frames[edges],
                lost[edges].astype(float), _CONSTANT)
    action["smd_handcap_frames"] = [float(frames[0]), float(frames[-1])]
    action["smd_handcap_mode"] = mode
    action["smd_handcap_lost_frames"] = [int(f) for f in frames[lost]]

    ad = armature_obj.animation_data or armature_obj.animation_data_create()
    old = ad.action
    if nla is None:
        nla = old is not None
    if assign or nla:
        if old is not None and old != action and not old.use_fake_user:
            old.use_fake_user = True             # never lose the user's action
        if nla:
            track = ad.nla_tracks.new()
            track.name = nla_name or name
            nla_strip = track.strips.new(nla_name or name, int(round(frames[0])), action)
            nla_strip.action_slot = slot         # the user's active action stays as it was
            if old is not None and notes is not None:
                over = _overlap(old, keyed)
                if over:
                    notes.append(f"the active action {old.name!r} also keys {', '.join(over[:3])}"
                                 " and overrides the capture there")
        else:
            ad.action = action
            ad.action_slot = slot
    return action


def _lost_edges(lost: np.ndarray) -> np.ndarray:
    """Frame indices where the lost flag changes (and the first): what its CONSTANT curve
    and the reduced keys must hold."""
    lost = np.asarray(lost, bool)
    if len(lost) == 0:
        return np.zeros(0, int)
    return np.flatnonzero(np.r_[True, lost[1:] != lost[:-1]])


def _overlap(action, keyed) -> list:
    names = set()
    for layer in action.layers:
        for st in layer.strips:
            for bag in st.channelbags:
                for fc in bag.fcurves:
                    if fc.data_path.startswith('pose.bones["'):
                        names.add(fc.data_path.split('"')[1])
    return sorted(names & set(keyed))


def unique_action_name(base: str) -> str:
    """`base`, or `base.001`, ... : the name bake_action's new action will get."""
    if base not in bpy.data.actions:
        return base
    i = 1
    while f"{base}.{i:03d}" in bpy.data.actions:
        i += 1
    return f"{base}.{i:03d}"


def check_side(res: dict, rig_side: str | None, rig_name: str, take_side: str | None = None):
    """BakeError when the take's hand and the rig's differ (a mirrored hand would bake a
    quietly wrong pose)."""
    sides = {"result": res.get("side"), "take": take_side}
    for what, side in sides.items():
        if side and rig_side and side != rig_side:
            raise BakeError(f"the {what} {res.get('take_name', '')!r} is a {side} hand but the "
                            f"rig {rig_name!r} is a {rig_side} hand: use a {side}-hand rig, or "
                            f"the built-in {side} hand")


def bake_result(context, arm, res: dict, *, name: str | None = None, smooth: bool = True,
                strength: float = 0.5, nla: bool | None = None, mode: str | None = None,
                wrist: str = "AUTO", wrist_reference: str = "", tolerance_mm: float = 0.0,
                notes: list | None = None, smoothing: str = "ADAPTIVE"):
    """Bake a stored or loaded result onto `arm` the way the rig is used; returns the action."""
    from ..smd_handcap.io.result_record import take_side
    from .solve import rig_use
    mode = res.get("mode") if mode is None else mode
    mode = rig_control.resolve_mode(arm, mode if mode in ("MODEL", "RETARGET") else None)
    model, rig_scale, mapping, mode = rig_use(arm, mode=mode, side=res.get("side"))
    check_side(res, model.side if mode == "MODEL" else _retarget_side(arm, mapping, model),
               arm.name, take_side(res["take"]))
    if mode == "RETARGET" and res.get("mode") == "MODEL":
        raise BakeError(f"the result of {res['take_name']!r} was tracked with the rig "
                        f"{arm.name!r} itself: bake it as the model, or track it again")
    take_name = res["take_name"] or "Hand Capture"
    return bake_action(arm, model, res["params"], res["frames"], name or take_name,
                       camera_world=res["camera_world"], rig_scale=rig_scale,
                       hand_scale=res["hand_scale"] if mode == "MODEL" else None,
                       lost=res["lost"], smooth=smooth, strength=strength, smoothing=smoothing,
                       # a hand rig's takes replace each other as its action; a character's
                       # capture goes on its own NLA track when the body has an action
                       nla=bool(nla) if mode == "MODEL" else nla,
                       nla_name=take_name, mode=mode,
                       mapping=mapping if mode == "RETARGET" else None, wrist=wrist,
                       wrist_reference=wrist_reference, tolerance_mm=tolerance_mm, notes=notes)


def _retarget_side(arm, mapping, model):
    return rig_control.stored_side(arm) or rig_control.rig_side_from_names(mapping) or model.side


def wrist_items():
    """The bake's wrist choices: the rig's setting, or one of the rig's own (rig.py)."""
    from .rig import WRISTS
    return [("RIG", "As the Rig", "The rig's Wrist setting")] + list(WRISTS)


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
    smoothing: EnumProperty(
        name="Filter", default='ADAPTIVE',
        items=(('ADAPTIVE', "Adaptive", "The paper's adaptive linear filter: each parameter's band "
                                        "estimated from the take, fast motion kept (measured "
                                        "closest to the truth)"),
               ('BUTTERWORTH', "Low-pass", "Zero-phase Butterworth at 6 Hz on every parameter, "
                                           "blended with the raw motion by the strength")))
    tolerance_mm: FloatProperty(name="Key Tolerance (mm)", default=0.5, min=0.0, soft_max=5.0,
                                description="Keep only the keys needed to stay within this "
                                            "distance at the fingertips (0: every frame)")
    wrist: EnumProperty(name="Wrist", default="RIG", items=wrist_items(),
                        description="Retarget: the wrist's space for this bake (default: the "
                                    "rig's setting)")
    wrist_reference: StringProperty(name="Wrist Reference", default="",
                                    description="For Reference: the bone of the rig or the object "
                                                "the wrist is relative to (default: the rig's)")

    @classmethod
    def poll(cls, context):
        from .solve import get_result, scene_rig
        arm = scene_rig(context)
        if arm is None:
            cls.poll_message_set("Choose the hand rig (Use Rig) first")
            return False
        if get_result(arm) is None:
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
        from .solve import get_result, scene_rig
        arm = scene_rig(context)
        res = get_result(arm)
        if res is None:
            self.report({'ERROR'}, "Nothing solved yet: run Solve first")
            return {'CANCELLED'}
        prefs = preferences.get(context)
        notes = []
        try:
            action = bake_result(context, arm, res, name=self.action_name or None,
                                 smooth=self.smooth,
                                 strength=prefs.filter_strength if prefs else 0.5,
                                 nla=True if self.nla else None,
                                 wrist=(arm.smd_handcap_rig.wrist if self.wrist == "RIG"
                                        else self.wrist),
                                 wrist_reference=(self.wrist_reference
                                                  or arm.smd_handcap_rig.wrist_reference),
                                 tolerance_mm=self.tolerance_mm, notes=notes,
                                 smoothing=self.smoothing)
        except (ValueError, KeyError) as exc:
            self.report({'ERROR'}, str(exc.args[0]) if isinstance(exc, KeyError) and exc.args
                        else str(exc))
            return {'CANCELLED'}
        for n in notes:
            self.report({'WARNING'}, n)
        lost = int(res["lost"].sum())
        self.report({'INFO'}, f"Baked {len(res['frames'])} frames of {res['take_name']!r} to "
                              f"action {action.name!r}" + (f" ({lost} lost)" if lost else ""))
        return {'FINISHED'}


classes = (SMDHAND_OT_bake,)
