"""Real rigs for the bake tests (helpers, not fixtures): a generated Rigify human, the
Rigify metarig as a full body, a Mixamo-named body built on the built-in hand's skeleton,
each with a simple skinned mesh (a box per deforming bone, weight 1), and the error of a
retargeted hand against the take in the character's own proportions."""
from __future__ import annotations

import numpy as np

from smd_handcap.model import dofs

DIGIT_RIGIFY = {"thumb": "thumb", "index": "f_index", "middle": "f_middle", "ring": "f_ring",
                "little": "f_pinky"}


def metarig_bones(side: str = "right", prefix: str = "") -> dict:
    """{model bone: Rigify metarig bone}, each name behind `prefix`."""
    s = ".R" if side == "right" else ".L"
    out = {"palm": f"{prefix}hand{s}"}
    for d in dofs.DIGITS:
        for k in (1, 2, 3):
            out[f"{d}{k}"] = f"{prefix}{DIGIT_RIGIFY[d]}.0{k}{s}"
    return out


def rigify_def_bones(side: str = "right") -> dict:
    """{model bone: Rigify deform bone} (the bones that move the mesh)."""
    return metarig_bones(side, prefix="DEF-")


def add_metarig():
    import addon_utils
    import bpy
    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    return bpy.context.view_layer.objects.active


def generate_rigify(path=None):
    """A generated Rigify human (metarig -> rig), saved to `path` when given; returns the rig."""
    import bpy
    meta = add_metarig()
    bpy.ops.pose.rigify_generate()
    rig = bpy.context.view_layer.objects.active
    meta.hide_set(True)
    if path is not None:
        bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return rig


def load_object(path, name: str):
    """Append the object `name` (with what it uses) from the .blend at `path`."""
    import bpy
    with bpy.data.libraries.load(str(path), link=False) as (src, dst):
        dst.objects = [name]
    ob = dst.objects[0]
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.update()
    return ob


def skin_boxes(arm, bone_names, name="Skin", half=0.006):
    """A mesh with one box around each bone (its vertices weighted 1 to it), deformed by
    `arm` through an Armature modifier; returns the mesh object."""
    import bpy
    verts, faces, groups = [], [], []
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (0, 1) for z in (-1, 1)], float)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    for bname in bone_names:
        b = arm.data.bones[bname]
        m = np.array(b.matrix_local)
        box = corners * [half, b.length, half]
        w = box @ m[:3, :3].T + m[:3, 3]
        base = len(verts)
        verts += w.tolist()
        faces += [tuple(base + i for i in q) for q in quads]
        groups.append((bname, list(range(base, base + 8))))
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    ob.matrix_world = arm.matrix_world
    for bname, idx in groups:
        vg = ob.vertex_groups.new(name=bname)
        vg.add(idx, 1.0, "REPLACE")
    mod = ob.modifiers.new("Armature", "ARMATURE")
    mod.object = arm
    return ob


def mixamo_body(side: str = "right"):
    """A Mixamo-named body (Hips, Spine, Shoulder, Arm, ForeArm, Hand, Hand<Digit>1..4)
    whose hand is the built-in hand's skeleton; returns the armature."""
    import bpy
    from mathutils import Vector

    from smd_handcap.model.default_hand import default_hand
    model = default_hand(side)
    S = "Right" if side == "right" else "Left"
    data = bpy.data.armatures.new("mixamo")
    arm = bpy.data.objects.new("mixamo_body", data)
    bpy.context.scene.collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    eb = data.edit_bones
    wrist = model.bone_rest[0, :3, 3]
    palm_y = model.bone_rest[0, :3, 1]

    def bone(name, head, tail, parent=None, matrix=None, length=None):
        b = eb.new(name)
        b.head, b.tail = Vector(head), Vector(tail)
        if matrix is not None:
            b.matrix = _mat(matrix)
            b.length = length
        if parent is not None:
            b.parent = eb[parent]
            b.use_connect = False
        return b

    fore = wrist - palm_y * 0.25
    shoulder = fore - palm_y * 0.28
    bone("mixamorig:Hips", shoulder + [0, 0, -0.5], shoulder + [0, 0, -0.4])
    bone("mixamorig:Spine", shoulder + [0, 0, -0.4], shoulder + [0, 0, -0.05], "mixamorig:Hips")
    bone(f"mixamorig:{S}Shoulder", shoulder + [0, 0, -0.05], shoulder, "mixamorig:Spine")
    bone(f"mixamorig:{S}Arm", shoulder, fore, f"mixamorig:{S}Shoulder")
    bone(f"mixamorig:{S}ForeArm", fore, wrist, f"mixamorig:{S}Arm")
    names = {"palm": f"mixamorig:{S}Hand"}
    digit_word = {"thumb": "Thumb", "index": "Index", "middle": "Middle", "ring": "Ring",
                  "little": "Pinky"}
    for d in dofs.DIGITS:
        for k in (1, 2, 3):
            names[f"{d}{k}"] = f"mixamorig:{S}Hand{digit_word[d]}{k}"
    for b, mb in enumerate(model.bone_names):
        parent = f"mixamorig:{S}ForeArm" if mb == "palm" else names[model.bone_names[model.bone_parent[b]]]
        bone(names[mb], (0, 0, 0), (0, 1, 0), parent, model.bone_rest[b], model.bone_length[b])
    for d in dofs.DIGITS:                                    # Mixamo's end bones
        last = eb[names[f"{d}3"]]
        tip = bone(f"mixamorig:{S}Hand{digit_word[d]}4", last.tail, last.tail + (last.tail - last.head) * 0.3,
                   names[f"{d}3"])
        tip.use_deform = False
    bpy.ops.object.mode_set(mode="OBJECT")
    return arm, names


def _mat(m):
    from mathutils import Matrix
    return Matrix([list(r) for r in m])


def key_body(arm, bone: str, frames=(1, 30), angle=0.4):
    """The body's own animation: an action rotating `bone` (quaternions) over `frames`."""
    import bpy
    from mathutils import Quaternion
    pb = arm.pose.bones[bone]
    pb.rotation_mode = "QUATERNION"
    ad = arm.animation_data_create()
    act = bpy.data.actions.new("body")
    ad.action = act
    for f, a in zip(frames, (0.0, angle)):
        pb.rotation_quaternion = Quaternion((0, 0, 1), a)
        pb.keyframe_insert("rotation_quaternion", frame=f)
    pb.rotation_quaternion = (1, 0, 0, 0)
    return act


def evaluated_heads(arm, names: dict) -> dict:
    """{model bone: (head, tail)} of the evaluated pose (armature space)."""
    import bpy
    ev = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
    return {m: (np.array(ev.pose.bones[n].head), np.array(ev.pose.bones[n].tail))
            for m, n in names.items()}


def _frame(wrist, index, middle, little):
    from smd_handcap.bake.retarget import hand_frame
    return hand_frame(wrist, index, middle, little)


def finger_error_mm(arm, names: dict, model_kp: np.ndarray) -> float:
    """Worst joint error (mm) of the rig's evaluated fingers against the take's keypoints
    (F=1: (21,3)) in the character's own proportions: each digit is rebuilt from its base
    on the rig with the rig's bone lengths along the take's bone directions, both hands
    seen in their own hand frame (wrist, index, middle and little bases)."""
    j = evaluated_heads(arm, names)
    k = dofs.KEYPOINT_NAMES
    hr = _frame(j["palm"][0], j["index1"][0], j["middle1"][0], j["little1"][0])
    hm = _frame(model_kp[0], model_kp[k.index("index_mcp")], model_kp[k.index("middle_mcp")],
                model_kp[k.index("little_mcp")])
    worst = 0.0
    for d in dofs.DIGITS:
        rig_pts = [j[f"{d}1"][0], j[f"{d}2"][0], j[f"{d}3"][0], j[f"{d}3"][1]]
        first = 1 + 4 * dofs.DIGITS.index(d)
        mk = model_kp[first:first + 4]
        want = [rig_pts[0]]
        for i in range(3):
            length = np.linalg.norm(rig_pts[i + 1] - rig_pts[i])
            dm = (mk[i + 1] - mk[i]) / np.linalg.norm(mk[i + 1] - mk[i])
            want.append(want[-1] + length * (hr @ (hm.T @ dm)))
        for a, b in zip(rig_pts[1:], want[1:]):
            worst = max(worst, 1000 * np.linalg.norm(a - b) * float(np.mean(arm.matrix_world.to_scale())))
    return worst
