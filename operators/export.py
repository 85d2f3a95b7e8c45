"""Export the baked rig through Blender's bundled exporters: FBX, BVH, glTF binary (.glb).

`export_rig(context, armature_obj, path)` picks the exporter from the file extension, exports
the armature (and, for FBX/glTF, the meshes it deforms) with its active action over the
action's frame range, and writes to a temporary name first, so a failed export never leaves
a half-written file under the real name. The user's selection, active object and frame range
are put back afterwards.
"""
from __future__ import annotations

import os
from pathlib import Path

import bpy
from bpy.props import EnumProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

FORMATS = {".fbx": "FBX", ".bvh": "BVH", ".glb": "GLB"}
_ADDONS = {"FBX": "io_scene_fbx", "BVH": "io_anim_bvh", "GLB": "io_scene_gltf2"}


class ExportError(Exception):
    """The export cannot be done; one line for the user."""


def _ensure_addon(module: str) -> None:
    import addon_utils
    loaded_default, loaded_state = addon_utils.check(module)
    if not loaded_state:
        if addon_utils.enable(module, default_set=False) is None:
            raise ExportError(f"Blender's exporter add-on {module} could not be enabled")


def _deformed_meshes(arm):
    try:
        from .rig_read import find_skinned_meshes
        return list(find_skinned_meshes(arm))
    except Exception:
        return [o for o in bpy.data.objects if o.type == 'MESH' and any(
            m.type == 'ARMATURE' and m.object == arm for m in o.modifiers)]


def action_frame_range(arm) -> tuple[int, int] | None:
    ad = arm.animation_data
    acts = [ad.action] if ad and ad.action else []
    if ad:
        acts += [s.action for t in ad.nla_tracks for s in t.strips if s.action]
    if not acts:
        return None
    lo = min(a.frame_range[0] for a in acts)
    hi = max(a.frame_range[1] for a in acts)
    return int(round(lo)), int(round(hi))


def _has_nla(arm) -> bool:
    ad = arm.animation_data
    return bool(ad and any(t.strips for t in ad.nla_tracks if not t.mute))


def export_rig(context, arm, path, fmt: str | None = None) -> Path:
    """Export `arm` (with its animation) to `path` (.fbx, .bvh or .glb); returns the path."""
    path = Path(bpy.path.abspath(str(path))).resolve()
    fmt = fmt or FORMATS.get(path.suffix.lower())
    if fmt not in _ADDONS:
        raise ExportError(f"{path.name}: unknown export format (use {', '.join(FORMATS)})")
    if arm is None or arm.type != 'ARMATURE':
        raise ExportError("nothing to export: no hand rig")
    if path.is_dir():
        raise ExportError(f"{path}: is a folder; give a file name ending in {', '.join(FORMATS)}")
    if not path.parent.is_dir():
        raise ExportError(f"{path.parent}: folder not found")
    _ensure_addon(_ADDONS[fmt])
    scene, view_layer = context.scene, context.view_layer
    rng = action_frame_range(arm) or (scene.frame_start, scene.frame_end)
    objs = [arm] + ([] if fmt == "BVH" else _deformed_meshes(arm))
    saved_sel = [o for o in view_layer.objects if o.select_get()]
    saved_active = view_layer.objects.active
    saved_range = scene.frame_start, scene.frame_end, scene.frame_current
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        if context.mode != 'OBJECT' and context.object is not None:
            bpy.ops.object.mode_set(mode='OBJECT')
        for o in saved_sel:
            o.select_set(False)
        for o in objs:
            o.select_set(True)
        view_layer.objects.active = arm
        scene.frame_start, scene.frame_end = rng
        if fmt == "FBX":
            res = bpy.ops.export_scene.fbx(
                filepath=str(tmp), use_selection=True, object_types={'ARMATURE', 'MESH'},
                bake_anim=True, bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False,
                add_leaf_bones=False, bake_anim_simplify_factor=0.0)
        elif fmt == "BVH":
            res = bpy.ops.export_anim.bvh(filepath=str(tmp), frame_start=rng[0], frame_end=rng[1],
                                          rotate_mode='NATIVE', root_transform_only=False)
        else:
            res = bpy.ops.export_scene.gltf(
                filepath=str(tmp), export_format='GLB', use_selection=True,
                export_animations=True, export_frame_range=True, export_force_sampling=True,
                # the capture on its own NLA track over the body's action: the scene as it plays
                export_animation_mode='SCENE' if _has_nla(arm) else 'ACTIVE_ACTIONS')
        if res != {'FINISHED'} or not tmp.is_file():
            raise ExportError(f"{fmt} export to {path.name} failed")
        os.replace(tmp, path)
    except RuntimeError as exc:
        raise ExportError(f"{fmt} export to {path.name} failed: {str(exc).strip().splitlines()[-1]}") \
            from None
    finally:
        if tmp.exists():
            tmp.unlink()
        scene.frame_start, scene.frame_end = saved_range[:2]
        scene.frame_set(saved_range[2])
        for o in view_layer.objects:
            o.select_set(o in saved_sel)
        view_layer.objects.active = saved_active
    return path


class SMDHAND_OT_export(bpy.types.Operator, ExportHelper):
    """Export the hand rig and its baked motion (FBX, BVH or glTF binary)"""
    bl_idname = "smd_handcap.export"
    bl_label = "Export Motion"
    bl_options = {'REGISTER'}

    file_format: EnumProperty(
        name="Format", default='FBX',
        items=(('FBX', "FBX", "Autodesk FBX: armature, skin and animation"),
               ('BVH', "BVH", "Biovision motion: skeleton and animation"),
               ('GLB', "glTF Binary", "glTF 2.0 binary: armature, skin and animation")))
    filename_ext = ".fbx"
    filter_glob: StringProperty(default="*.fbx;*.bvh;*.glb", options={'HIDDEN'})

    def check(self, context):
        ext = "." + self.file_format.lower()
        stem, old = os.path.splitext(self.filepath)
        if old.lower() != ext:
            self.filepath = (stem if old.lower() in FORMATS else self.filepath) + ext
            return True
        return False

    @classmethod
    def poll(cls, context):
        from .solve import scene_rig
        if scene_rig(context) is None:
            cls.poll_message_set("Choose the hand rig (Use Rig) first")
            return False
        return True

    def execute(self, context):
        from .solve import scene_rig
        self.check(context)
        try:
            path = export_rig(context, scene_rig(context), self.filepath, self.file_format)
        except ExportError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        self.report({'INFO'}, f"Exported {path}")
        return {'FINISHED'}


classes = (SMDHAND_OT_export,)
