"""Rig <-> model operators: add the built-in hand, auto-map a rig, use a rig for tracking.

The bone mapping lives on the armature object as `obj.smd_handcap_rig` (SMDHAND_PG_rig):
`bones` (one item per model bone: model_bone, rig_bone), `side` (AUTO/LEFT/RIGHT) and
`mesh` (the skinned mesh, empty = every mesh the armature deforms). `draw_mapping` draws it
for the panel; `smd_handcap.use_rig` validates it and sets `scene.smd_handcap_rig`, the rig
the rest of the add-on tracks with (`rig_model(context)` reads it as a HandModel).
"""
from __future__ import annotations

import bpy
from bpy.props import CollectionProperty, EnumProperty, PointerProperty, StringProperty

from ..smd_handcap.model.dofs import MODEL_BONES
from . import rig_build, rig_mapping, rig_read
from .rig_mapping import MappingError
from .rig_read import auto_map, read_rig

__all__ = ["auto_map", "read_rig", "MappingError", "draw_mapping", "get_mapping",
           "set_mapping", "rig_objects", "rig_model"]

_SIDES = [("AUTO", "Auto", "From bone names, then the hand's geometry"),
          ("LEFT", "Left", "A left hand"), ("RIGHT", "Right", "A right hand")]


class SMDHAND_PG_bone_map(bpy.types.PropertyGroup):
    model_bone: StringProperty(name="Model Bone")
    rig_bone: StringProperty(name="Rig Bone", description="The rig's bone for this part of the hand")


def _poll_mesh(self, obj):
    return obj.type == "MESH"


_MODES = [("AUTO", "Auto", "Follow the rig: a control rig or a hand inside a character is "
                           "retargeted, a lone hand rig with its own skinned mesh is the model"),
          ("MODEL", "Rig Is the Model", "Track with this rig's own skinned mesh and bake exactly"),
          ("RETARGET", "Retarget", "Track with the performer's hand (built-in, calibrated) and "
                                   "retarget the joint rotations onto this rig")]
WRISTS = [("AUTO", "Auto", "Relative to the forearm when the hand has a parent bone, else world"),
          ("RELATIVE", "Relative to Parent", "The take's wrist motion since its first frame, "
                                             "relative to the hand's parent bone (the forearm)"),
          ("WORLD", "World", "The wrist's orientation as seen by the camera"),
          ("REFERENCE", "Reference", "In the space of a chosen bone or object (the chest, a "
                                     "prop): the wrist follows the take as seen from it and "
                                     "moves with it"),
          ("NONE", "Fingers Only", "Leave the wrist alone")]


class SMDHAND_PG_rig(bpy.types.PropertyGroup):
    bones: CollectionProperty(type=SMDHAND_PG_bone_map)
    side: EnumProperty(name="Side", items=_SIDES, default="AUTO")
    mesh: PointerProperty(name="Skin", type=bpy.types.Object, poll=_poll_mesh,
                          description="The hand's skinned mesh (empty: every mesh the armature deforms)")
    mode: EnumProperty(name="Use", items=_MODES, default="AUTO",
                       description="How the rig is used: as the tracker's model, or retargeted")
    wrist: EnumProperty(name="Wrist", items=WRISTS, default="AUTO",
                        description="What the retarget does with the wrist")
    wrist_reference: StringProperty(name="Wrist Reference", default="",
                                    description="For Reference: a bone of this rig or an object "
                                                "the wrist is relative to (e.g. the chest)")
    performer: StringProperty(name="Performer Hand", subtype="FILE_PATH", default="",
                              description="A saved hand (.npz, track --save-hand) to track with "
                                          "when retargeting (empty: the built-in hand, calibrated)")


def _poll_armature(self, obj):
    return obj.type == "ARMATURE"


# ---- mapping storage ------------------------------------------------------------------------

def get_mapping(arm_obj) -> dict:
    """Stored mapping {model bone: rig bone} (only the filled entries)."""
    return rig_read.stored_mapping(arm_obj)


def set_mapping(arm_obj, mapping: dict, side: str | None = None) -> None:
    """Store `mapping` on the armature object (all 16 model bones get an entry)."""
    props = arm_obj.smd_handcap_rig
    _ensure_items(props)
    for item in props.bones:
        item.rig_bone = mapping.get(item.model_bone, "")
    if side in ("left", "right"):
        props.side = side.upper()


def _ensure_items(props) -> None:
    if [i.model_bone for i in props.bones] != list(MODEL_BONES):
        old = {i.model_bone: i.rig_bone for i in props.bones}
        props.bones.clear()
        for m in MODEL_BONES:
            item = props.bones.add()
            item.model_bone = m
            item.rig_bone = old.get(m, "")


def rig_objects(context):
    """(armature object, mesh object or None) from the active object: an armature, or a
    mesh deformed by one; falls back to scene.smd_handcap_rig."""
    obj = context.object
    arm = None
    if obj is not None and obj.type == "ARMATURE":
        arm = obj
    elif obj is not None and obj.type == "MESH":
        arm = next((m.object for m in obj.modifiers if m.type == "ARMATURE" and m.object), None)
        if arm is None and obj.parent is not None and obj.parent.type == "ARMATURE":
            arm = obj.parent
    if arm is None:
        arm = getattr(context.scene, "smd_handcap_rig", None)
    if arm is None:
        return None, None
    mesh = arm.smd_handcap_rig.mesh
    if mesh is None and obj is not None and obj.type == "MESH" and obj in rig_read.find_skinned_meshes(arm):
        mesh = obj
    return arm, mesh


def rig_model(context):
    """HandModel of scene.smd_handcap_rig (its stored mapping, side and mesh)."""
    arm = context.scene.smd_handcap_rig
    if arm is None:
        raise MappingError("no rig chosen: use Use Rig on an armature first")
    return read_rig(arm, arm.smd_handcap_rig.mesh)


def _side_arg(arm):
    s = arm.smd_handcap_rig.side
    return s.lower() if s in ("LEFT", "RIGHT") else None


# ---- operators ------------------------------------------------------------------------------

class SMDHAND_OT_add_builtin_hand(bpy.types.Operator):
    """Add the built-in rigged hand (armature + skinned mesh) at the 3D cursor"""
    bl_idname = "smd_handcap.add_builtin_hand"
    bl_label = "Add Built-in Hand"
    bl_options = {"REGISTER", "UNDO"}

    side: EnumProperty(name="Side", items=[("RIGHT", "Right", ""), ("LEFT", "Left", "")],
                       default="RIGHT")

    def execute(self, context):
        from ..smd_handcap.model.default_hand import default_hand
        side = self.side.lower()
        if context.mode != "OBJECT" and context.object is not None:
            bpy.ops.object.mode_set(mode="OBJECT")
        model = default_hand(side)
        name = "Hand.R" if side == "right" else "Hand.L"
        arm, mesh = rig_build.build_hand(model, name=name, collection=context.collection,
                                         location=tuple(context.scene.cursor.location))
        set_mapping(arm, {m: m for m in model.bone_names}, side)
        arm.smd_handcap_rig.mesh = mesh
        for ob in context.selected_objects:
            ob.select_set(False)
        arm.select_set(True)
        context.view_layer.objects.active = arm
        self.report({"INFO"}, f"Added the built-in {side} hand ({len(model.vertices)} vertices)")
        return {"FINISHED"}


class _NeedsRig:
    """Operators that act on the rig: the active armature, a mesh it deforms, or the scene's rig."""
    @classmethod
    def poll(cls, context):
        return rig_objects(context)[0] is not None


class SMDHAND_OT_auto_map(_NeedsRig, bpy.types.Operator):
    """Map the rig's bones onto the hand model's 16 bones by their names"""
    bl_idname = "smd_handcap.auto_map"
    bl_label = "Auto-map"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        arm, _ = rig_objects(context)
        bones, _ = rig_read.rig_bones(arm)
        try:
            m = rig_mapping.auto_map_bones(bones, _side_arg(arm))
            rig_mapping.validate_mapping(bones, m.bones, m.parents)
        except MappingError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        set_mapping(arm, m.bones)
        note = ("; " + "; ".join(m.notes)) if m.notes else ""
        self.report({"INFO"}, f"Mapped 16 bones of {arm.name!r}{note}")
        return {"FINISHED"}


class SMDHAND_OT_use_rig(_NeedsRig, bpy.types.Operator):
    """Check the rig's bone mapping (auto-mapping it when empty) and track with this rig"""
    bl_idname = "smd_handcap.use_rig"
    bl_label = "Use Rig"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        from . import rig_control
        arm, mesh = rig_objects(context)
        props = arm.smd_handcap_rig
        try:
            mode = rig_control.resolve_mode(arm)
            if mode == "RETARGET":
                mapping = rig_control.retarget_mapping(arm, _side_arg(arm))
                if not rig_control.is_rigify(arm):
                    set_mapping(arm, mapping)
                rig_control.check_driven(arm, list(mapping.values()))
            else:
                mapping = get_mapping(arm)
                if not mapping:
                    mapping = auto_map(arm, _side_arg(arm))
                    set_mapping(arm, mapping)
                model = read_rig(arm, mesh, mapping=mapping, side=_side_arg(arm))
                rig_control.check_driven(arm, list(mapping.values()))
        except (MappingError, ValueError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        if mesh is not None and props.mesh is None:
            props.mesh = mesh
        context.scene.smd_handcap_rig = arm
        if mode == "RETARGET":
            kind = "control rig" if rig_control.is_rigify(arm) else "rig"
            self.report({"INFO"}, f"Using {arm.name!r}: retargeting onto the {kind}'s "
                                  f"{mapping['palm']!r} and its fingers")
        else:
            self.report({"INFO"}, f"Using {arm.name!r}: {model.side} hand, {len(model.vertices)} "
                                  f"vertices, {len(model.triangles)} triangles")
        return {"FINISHED"}


# ---- UI -------------------------------------------------------------------------------------

def draw_mapping(layout, context) -> None:
    """Draw the active rig's bone mapping: side, skin, one bone field per model bone, and
    the Auto-map / Use Rig buttons. For the panel module."""
    arm, _ = rig_objects(context)
    if arm is None:
        layout.label(text="Select an armature (or its mesh)", icon="INFO")
        layout.operator(SMDHAND_OT_add_builtin_hand.bl_idname, icon="ARMATURE_DATA")
        return
    props = arm.smd_handcap_rig
    col = layout.column(align=True)
    col.label(text=arm.name, icon="ARMATURE_DATA")
    col.prop(props, "side")
    col.prop(props, "mode")
    if props.mode != "MODEL":
        col.prop(props, "wrist")
        if props.wrist == "REFERENCE":
            col.prop(props, "wrist_reference")
        col.prop(props, "performer")
    col.prop(props, "mesh")
    row = layout.row(align=True)
    row.operator(SMDHAND_OT_auto_map.bl_idname, icon="AUTO")
    row.operator(SMDHAND_OT_use_rig.bl_idname, icon="CHECKMARK")
    if len(props.bones) != len(MODEL_BONES):
        layout.label(text="No mapping yet: Auto-map, or Use Rig", icon="INFO")
        return
    box = layout.box()
    for item in props.bones:
        row = box.row(align=True)
        row.prop_search(item, "rig_bone", arm.data, "bones", text=item.model_bone,
                        icon="BONE_DATA" if item.rig_bone in arm.data.bones else "ERROR")


classes = (SMDHAND_PG_bone_map, SMDHAND_PG_rig, SMDHAND_OT_add_builtin_hand,
           SMDHAND_OT_auto_map, SMDHAND_OT_use_rig)


def register_extra():
    bpy.types.Object.smd_handcap_rig = PointerProperty(type=SMDHAND_PG_rig)
    bpy.types.Scene.smd_handcap_rig = PointerProperty(
        name="Rig", type=bpy.types.Object, poll=_poll_armature,
        description="The rigged hand the tracker uses")


def unregister_extra():
    del bpy.types.Scene.smd_handcap_rig
    del bpy.types.Object.smd_handcap_rig
