"""HandModel -> Blender armature + skinned mesh.

Bone names are the model's bone names, edit-bone matrices its `bone_rest` (matrix_local),
lengths its `bone_length`, parents its tree (not connected, so heads stay exact). The mesh
holds the model's rest vertices and triangles, one vertex group per bone with the skin
weights, an Armature modifier, and is parented to the armature (object parenting). The
armature has unit scale, so reading it back (`rig_read.read_rig`) gives the same model.
"""
from __future__ import annotations

import numpy as np

from ..smd_handcap.model.hand_model import HandModel


def build_hand(model: HandModel, name: str = "Hand", collection=None, location=(0.0, 0.0, 0.0)):
    """Create the armature and mesh objects for `model` in `collection` (default: the
    scene's active collection). Returns (armature_obj, mesh_obj). Leaves object mode."""
    import bpy
    from mathutils import Matrix

    collection = collection or bpy.context.collection
    arm_data = bpy.data.armatures.new(name)
    arm = bpy.data.objects.new(name, arm_data)
    arm.location = location
    collection.objects.link(arm)

    view_layer = bpy.context.view_layer
    if bpy.context.mode != "OBJECT" and bpy.context.object is not None:
        bpy.ops.object.mode_set(mode="OBJECT")
    view_layer.objects.active = arm
    with bpy.context.temp_override(active_object=arm, object=arm, selected_objects=[arm]):
        bpy.ops.object.mode_set(mode="EDIT")
        try:
            ebs = []
            for i, bone_name in enumerate(model.bone_names):
                eb = arm_data.edit_bones.new(bone_name)
                eb.head = (0.0, 0.0, 0.0)
                eb.tail = (0.0, float(model.bone_length[i]), 0.0)
                eb.matrix = Matrix(np.asarray(model.bone_rest[i], float).tolist())
                p = int(model.bone_parent[i])
                if p >= 0:
                    eb.parent = ebs[p]
                    eb.use_connect = False
                ebs.append(eb)
        finally:
            bpy.ops.object.mode_set(mode="OBJECT")

    me = bpy.data.meshes.new(name + " Skin")
    me.from_pydata(np.asarray(model.vertices, float).tolist(), [],
                   np.asarray(model.triangles, int).tolist())
    me.validate(clean_customdata=False)
    me.update()
    mesh = bpy.data.objects.new(name + " Skin", me)
    collection.objects.link(mesh)
    groups = [mesh.vertex_groups.new(name=n) for n in model.bone_names]
    for v in range(len(model.vertices)):
        for b, w in zip(model.skin_bones[v], model.skin_weights[v]):
            if w > 0.0:
                groups[int(b)].add([v], float(w), "ADD")
    mod = mesh.modifiers.new("Armature", "ARMATURE")
    mod.object = arm
    mesh.parent = arm
    mesh.matrix_parent_inverse = Matrix.Identity(4)
    view_layer.objects.active = arm
    return arm, mesh
