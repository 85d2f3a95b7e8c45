"""Armature + skinned mesh -> HandModel (the user's rig as the tracker's skinning model).

Rig space is the armature's own space scaled to metres: bone.matrix_local and the mesh's
rest vertices (brought into armature space) times the armature object's world scale and the
scene's unit scale. The armature's world rotation and location are not part of it.

Reading never changes the file: no data blocks are added or removed; when the mesh has
modifiers or shape keys the armature is put in its rest position for one evaluation and put
back at once.

Rest frames: a model bone keeps its rig bone's matrix_local unless the bone's tail misses
the next joint of its chain (the next mapped bone's head, or the tip bone's head for the last
one) by more than 5% of its length, as in glTF imports whose tails are arbitrary; then the
frame is turned by the smallest rotation that aims its +y at that joint and its length is
the distance. The palm is re-aimed at the middle finger's base only when its +y is more
than 60° off. So model frames equal rig frames up to a rigid per-bone offset; the rig's pose
follows from the model's as  rig_pose_world = model_world · model_rest⁻¹ · rig_rest.

Side ('left'/'right'): the `side` argument, else the side stored on the armature
(`obj.smd_handcap_rig.side`), else the mapped bones' names (.L/.R, _l/_r, Left/Right...),
else the armature object's or data's name, else geometry: the thumb and the fingertips lie
on the volar side of the palm plane, whose volar normal is (index MCP − wrist) × (little MCP −
wrist) for a right hand and the opposite for a left one (`rig_mapping.side_from_geometry`).

Weights: each vertex's vertex-group weights (groups named after deform bones) are summed per
model bone after folding (rig_mapping.fold_table), the 4 largest kept and renormalised to 1.
A vertex with no weight on the hand (the palm bone and below) farther than half a hand
length (wrist to middle tip) from the wrist is dropped: the forearm stub stays (rigid with
the palm), the rest of a body mesh goes. Unweighted vertices near the hand go to the palm.
"""
from __future__ import annotations

import numpy as np

from ..smd_handcap.model import dofs, hand_model
from ..smd_handcap.model.dofs import DIGITS, MODEL_BONES
from . import rig_mapping
from .rig_mapping import MappingError, RigBone


def _armature(obj):
    import bpy
    if isinstance(obj, bpy.types.Object):
        if obj.type != "ARMATURE":
            raise MappingError(f"{obj.name!r} is not an armature")
        return obj
    raise MappingError(f"expected an armature object, got {obj!r}")


def rig_scale(armature_obj) -> np.ndarray:
    """(3,) factors taking armature space to metres (world scale × unit scale)."""
    import bpy
    s = np.array(armature_obj.matrix_world.to_scale(), float)
    unit = bpy.context.scene.unit_settings.scale_length if bpy.context.scene else 1.0
    return s * (unit or 1.0)


def _scaled_matrix(m, s: np.ndarray) -> np.ndarray:
    """Bone matrix (armature space) -> rig space (metres): scale the head, keep the frame
    orthonormal (re-orthogonalised about +y when the scale is not uniform)."""
    a = np.array(m, float)
    out = np.eye(4)
    out[:3, 3] = a[:3, 3] * s
    r = a[:3, :3] * s[:, None]
    y = r[:, 1] / np.linalg.norm(r[:, 1])
    x = r[:, 0] - y * (r[:, 0] @ y)
    x /= np.linalg.norm(x)
    out[:3, :3] = np.stack([x, y, np.cross(x, y)], axis=1)
    if np.linalg.det(a[:3, :3]) < 0:       # mirrored frames stay mirrored
        out[:3, 2] *= -1
    return out


def rig_bones(armature_obj) -> tuple[list, dict]:
    """([RigBone ...] in rig space, {name: (4,4) rest matrix in rig space})."""
    arm = _armature(armature_obj)
    s = rig_scale(arm)
    bones, mats = [], {}
    for b in arm.data.bones:
        m = _scaled_matrix(b.matrix_local, s)
        head = np.array(b.head_local, float) * s
        tail = np.array(b.tail_local, float) * s
        bones.append(RigBone(b.name, b.parent.name if b.parent else None, head, tail,
                             bool(b.use_deform)))
        mats[b.name] = m
    return bones, mats


def _stored_side(armature_obj):
    props = getattr(armature_obj, "smd_handcap_rig", None)
    if props is not None and props.side in ("LEFT", "RIGHT"):
        return props.side.lower()
    return None


def stored_mapping(armature_obj) -> dict:
    """The mapping kept on the armature object (model bone -> rig bone), {} if none."""
    props = getattr(armature_obj, "smd_handcap_rig", None)
    if props is None:
        return {}
    return {item.model_bone: item.rig_bone for item in props.bones if item.rig_bone}


def auto_map(armature, side: str | None = None) -> dict:
    """Map the armature's bones onto MODEL_BONES by name (rig_mapping rules). Returns
    {model bone: rig bone name}; raises MappingError naming the missing model bones."""
    arm = _armature(armature)
    bones, _ = rig_bones(arm)
    side = side or _stored_side(arm)
    m = rig_mapping.auto_map_bones(bones, side)
    rig_mapping.validate_mapping(bones, m.bones, m.parents)
    return m.bones


def effective_parents(bones, mapping):
    """Rig parents, inferred when the hand's bones have none (flat glTF rigs): each digit's
    chain is its three mapped bones, with the unmapped bones named after that digit placed
    before them (metacarpals: nearer the wrist than digit1's head) or after them (tips), by
    distance from the wrist; other root bones go under the nearest head or tail
    (rig_mapping.infer_parents)."""
    parents = {b.name: b.parent for b in bones}
    hand = [mapping[m] for m in MODEL_BONES[1:] if m in mapping]
    if not hand or any(parents.get(n) is not None for n in hand) or "palm" not in mapping:
        return parents, False
    by_name = {b.name: b for b in bones}
    wrist = by_name[mapping["palm"]].head
    dist = {b.name: float(np.linalg.norm(b.head - wrist)) for b in bones}
    mapped = set(mapping.values())
    chains = {}
    for d in DIGITS:
        own = [mapping[f"{d}{k}"] for k in (1, 2, 3) if f"{d}{k}" in mapping]
        if not own:
            continue
        extra = [b.name for b in bones if b.name not in mapped and parents[b.name] is None
                 and rig_mapping.parse_name(b.name).digit == d]
        before = sorted((n for n in extra if dist[n] < dist[own[0]]), key=dist.get)
        after = sorted((n for n in extra if dist[n] > dist[own[-1]]), key=dist.get)
        chains[d] = before + own + after
    return rig_mapping.infer_parents(bones, mapping["palm"], chains, parents), True


def _aim(mat: np.ndarray, target: np.ndarray):
    """Rotate frame `mat` minimally so its +y points from its head to `target`."""
    head = mat[:3, 3]
    d = target - head
    dist = np.linalg.norm(d)
    y = mat[:3, 1] / np.linalg.norm(mat[:3, 1])
    t = d / dist
    v = np.cross(y, t)
    c = float(y @ t)
    if np.linalg.norm(v) < 1e-12:
        r = np.eye(3) if c > 0 else _rot_axis(mat[:3, 0], np.pi)
    else:
        vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        r = np.eye(3) + vx + vx @ vx * (1.0 / (1.0 + c))
    out = mat.copy()
    out[:3, :3] = r @ mat[:3, :3]
    return out, dist


def _rot_axis(axis, angle):
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def find_skinned_meshes(armature_obj) -> list:
    """Mesh objects deformed by this armature (Armature modifier or armature parenting)."""
    import bpy
    out = []
    for ob in bpy.data.objects:
        if ob.type != "MESH":
            continue
        mods = [m for m in ob.modifiers if m.type == "ARMATURE" and m.object == armature_obj]
        if mods or (ob.parent == armature_obj and ob.parent_type == "ARMATURE"):
            out.append(ob)
    return out


def _mesh_rest(mesh_obj, armature_obj):
    """(vertices (V,3) in mesh object space, triangles (T,3), per-vertex [(group name, w)])
    of the evaluated mesh with the armature in rest position."""
    import bpy
    needs_eval = any(m.type != "ARMATURE" for m in mesh_obj.modifiers) or \
        (mesh_obj.data.shape_keys is not None)
    group_names = [g.name for g in mesh_obj.vertex_groups]
    if not needs_eval:
        me = mesh_obj.data
        return _mesh_arrays(me, group_names)
    arm_data = armature_obj.data
    old = arm_data.pose_position
    try:
        if old != "REST":
            arm_data.pose_position = "REST"
        depsgraph = bpy.context.evaluated_depsgraph_get()
        depsgraph.update()
        ob_eval = mesh_obj.evaluated_get(depsgraph)
        me = ob_eval.to_mesh()
        try:
            if len(me.vertices) == len(mesh_obj.data.vertices):
                v, t, _ = _mesh_arrays(me, group_names, groups=False)
                _, _, g = _mesh_arrays(mesh_obj.data, group_names, triangles=False)
                return v, t, g
            return _mesh_arrays(me, group_names)
        finally:
            ob_eval.to_mesh_clear()
    finally:
        if arm_data.pose_position != old:
            arm_data.pose_position = old
            bpy.context.evaluated_depsgraph_get().update()


def _mesh_arrays(me, group_names, groups=True, triangles=True):
    n = len(me.vertices)
    co = np.empty(n * 3, np.float32)
    me.vertices.foreach_get("co", co)
    tris = np.zeros((0, 3), int)
    if triangles:
        me.calc_loop_triangles()
        tv = np.empty(len(me.loop_triangles) * 3, np.int32)
        me.loop_triangles.foreach_get("vertices", tv)
        tris = tv.reshape(-1, 3).astype(int)
    g = None
    if groups:
        g = [[(group_names[e.group], e.weight) for e in v.groups
              if e.group < len(group_names) and e.weight > 0.0] for v in me.vertices]
    return co.reshape(-1, 3).astype(float), tris, g


def read_rig(armature_obj, mesh_obj=None, mapping: dict | None = None,
             side: str | None = None) -> hand_model.HandModel:
    """The rig as a HandModel. `mesh_obj`: a mesh object, a list of them, or None for every
    mesh the armature deforms. `mapping`: model bone -> rig bone; None uses the mapping
    stored on the armature when complete, else `auto_map`. `side`: 'left'/'right'; None
    takes the stored side, then bone names, then the armature's name, then geometry."""
    arm = _armature(armature_obj)
    if arm.mode == "EDIT":
        arm.update_from_editmode()
    bones, mats = rig_bones(arm)
    by_name = {b.name: b for b in bones}
    side = side or _stored_side(arm)
    if mapping is None:
        mapping = stored_mapping(arm)
        if len(mapping) < len(MODEL_BONES):
            mapping = rig_mapping.auto_map_bones(bones, side).bones
    mapping = {m: mapping[m] for m in MODEL_BONES if m in mapping}
    parents, _ = effective_parents(bones, mapping)
    rig_mapping.validate_mapping(bones, mapping, parents)

    # ---- rest frames ---------------------------------------------------------------------
    children = {}
    for n, p in parents.items():
        if p is not None:
            children.setdefault(p, []).append(n)
    rest = np.zeros((len(MODEL_BONES), 4, 4))
    length = np.zeros(len(MODEL_BONES))
    for i, m in enumerate(MODEL_BONES):
        r = mapping[m]
        rest[i] = mats[r]
        length[i] = np.linalg.norm(by_name[r].tail - by_name[r].head)
    for d in DIGITS:
        for k in (1, 2, 3):
            i = dofs.BONE_INDEX[f"{d}{k}"]
            r = by_name[mapping[f"{d}{k}"]]
            if k < 3:
                target = by_name[mapping[f"{d}{k + 1}"]].head
            else:
                kids = [by_name[c] for c in children.get(r.name, [])
                        if np.linalg.norm(by_name[c].head - r.head) > 1e-6]
                target = min((c.head for c in kids), key=lambda h: np.linalg.norm(h - r.tail),
                             default=None)
                if target is None:
                    continue
            dist = np.linalg.norm(target - r.head)
            if dist < 1e-9:
                raise MappingError(f"{d}{k} ({r.name!r}) has zero length to its next joint",
                                   missing=[f"{d}{k}"], tried=[r.name])
            if np.linalg.norm(r.tail - target) > 0.05 * dist:
                rest[i], length[i] = _aim(rest[i], target)
    mid = by_name[mapping["middle1"]].head
    y = rest[0, :3, 1]
    to_mid = mid - rest[0, :3, 3]
    if y @ to_mid < np.cos(np.deg2rad(60)) * np.linalg.norm(y) * np.linalg.norm(to_mid):
        rest[0], length[0] = _aim(rest[0], mid)

    parent_idx = np.array([-1] + [dofs.BONE_INDEX["palm" if m[-1] == "1" else f"{m[:-1]}{int(m[-1]) - 1}"]
                                  for m in MODEL_BONES[1:]])

    # ---- side ----------------------------------------------------------------------------
    kb, kp = hand_model.keypoints_from_bones(rest, length)
    if side is None:
        side = rig_mapping.side_from_name(arm.name) or rig_mapping.side_from_name(arm.data.name)
        names_side = {rig_mapping.side_from_name(mapping[m]) for m in MODEL_BONES} - {None}
        if len(names_side) == 1:
            side = names_side.pop()
        if side is None:
            side, _ = rig_mapping.side_from_geometry(kp)

    # ---- skin ----------------------------------------------------------------------------
    meshes = mesh_obj if isinstance(mesh_obj, (list, tuple)) else \
        ([mesh_obj] if mesh_obj is not None else find_skinned_meshes(arm))
    if not meshes:
        raise MappingError(f"no mesh is deformed by {arm.name!r}: give the hand mesh")
    fold = rig_mapping.fold_table(bones, mapping, parents)
    deform = {b.name for b in bones if b.deform}
    hand_len = np.linalg.norm(kp[dofs.KEYPOINT_NAMES.index("middle_tip")] - kp[0])
    s = rig_scale(arm)
    arm_inv = np.array(arm.matrix_world.inverted(), float)
    all_v, all_t, all_b, all_w = [], [], [], []
    offset = 0
    finger_weighted = 0
    for ob in meshes:
        if ob.mode == "EDIT":
            ob.update_from_editmode()
        v, t, groups = _mesh_rest(ob, arm)
        to_arm = arm_inv @ np.array(ob.matrix_world, float)
        v = (v @ to_arm[:3, :3].T + to_arm[:3, 3]) * s
        dense = np.zeros((len(v), len(MODEL_BONES)))
        inside = np.zeros(len(v))
        for vi, gs in enumerate(groups):
            for g, w in gs:
                if g in fold and g in deform:
                    bi, ins = fold[g]
                    dense[vi, bi] += w
                    if ins:
                        inside[vi] += w
        keep = (inside > 0) | (np.linalg.norm(v - kp[0], axis=1) <= 0.5 * hand_len)
        finger_weighted += int(np.count_nonzero(dense[keep, 1:].sum(axis=1) > 0))
        none = dense.sum(axis=1) <= 0
        dense[none, 0] = 1.0
        new_index = -np.ones(len(v), int)
        new_index[keep] = np.arange(keep.sum()) + offset
        t_keep = t[np.all(keep[t], axis=1)] if len(t) else t
        order = np.argsort(-dense[keep], axis=1, kind="stable")[:, :4]
        w4 = np.take_along_axis(dense[keep], order, axis=1)
        w4 /= w4.sum(axis=1, keepdims=True)
        order[w4 <= 0] = 0
        all_v.append(v[keep])
        all_t.append(new_index[t_keep])
        all_b.append(order)
        all_w.append(w4)
        offset += int(keep.sum())
    vertices = np.concatenate(all_v)
    if finger_weighted == 0:
        names = ", ".join(repr(ob.name) for ob in meshes[:3])
        raise MappingError(f"mesh {names} has no vertex groups weighting the fingers of "
                           f"{arm.name!r}: skin it (Parent > With Automatic Weights), or "
                           "retarget onto the rig instead of tracking with it")
    if len(vertices) == 0:
        raise MappingError(f"the mesh deformed by {arm.name!r} has no vertices on the hand")
    return hand_model.assemble(
        side, parent_idx, rest, length, vertices, np.concatenate(all_t).reshape(-1, 3),
        np.concatenate(all_b), np.concatenate(all_w), source_bones=dict(mapping))
