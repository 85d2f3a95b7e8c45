"""3D View > Sidebar (N) > Hand Capture: the workflow top to bottom, take -> rig -> solve -> bake -> export."""
from __future__ import annotations

import bpy


class _Base:
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Hand Capture"


class SMDHAND_PT_main(_Base, bpy.types.Panel):
    bl_label = "Hand Capture"

    def draw(self, context):
        pg = context.scene.smd_handcap
        if pg.solve_status:
            col = self.layout.column(align=True)
            col.progress(factor=pg.solve_progress, text=pg.solve_status)


class SMDHAND_PT_take(_Base, bpy.types.Panel):
    bl_label = "1. Take"
    bl_parent_id = "SMDHAND_PT_main"

    def draw(self, context):
        layout = self.layout
        pg = context.scene.smd_handcap
        layout.operator("smd_handcap.import_take", icon='IMPORT')
        if not pg.take_path:
            layout.label(text="No take imported", icon='INFO')
            return
        col = layout.column(align=True)
        col.label(text=bpy.path.basename(pg.take_path.rstrip("/\\")), icon='FILE_FOLDER')
        col.label(text=f"{pg.frame_count} frames from scene frame {pg.frame_start}")
        if pg.camera is not None:
            col.label(text=pg.camera.name, icon='CAMERA_DATA')
        if pg.preview is not None:
            row = layout.row(align=True)
            row.prop(pg.preview, "hide_viewport", text="Point Cloud", invert_checkbox=True,
                     toggle=True, icon='POINTCLOUD_DATA')
            if "smd_handcap_stride" in pg.preview:
                row.prop(pg.preview, '["smd_handcap_stride"]', text="Step")


class SMDHAND_PT_rig(_Base, bpy.types.Panel):
    bl_label = "2. Rig"
    bl_parent_id = "SMDHAND_PT_main"

    def draw(self, context):
        layout = self.layout
        rig = getattr(context.scene, "smd_handcap_rig", None)
        layout.label(text=f"Tracking with: {rig.name}" if rig else "No rig chosen",
                     icon='ARMATURE_DATA' if rig else 'INFO')
        try:
            from . import rig as rig_mod
        except ImportError:
            rig_mod = None
        if hasattr(rig_mod, "draw_mapping"):
            rig_mod.draw_mapping(layout, context)
        else:
            layout.label(text="Rig tools not available", icon='ERROR')


class SMDHAND_PT_solve(_Base, bpy.types.Panel):
    bl_label = "3. Solve"
    bl_parent_id = "SMDHAND_PT_main"

    def draw(self, context):
        layout = self.layout
        pg = context.scene.smd_handcap
        layout.use_property_split = True
        layout.prop(pg, "init_mode")
        layout.prop(pg, "both_ways")
        from . import preferences
        prefs = preferences.get(context)
        if prefs is not None:
            col = layout.column(align=True)
            col.prop(prefs, "iterations")
            col.prop(prefs, "points_per_phalanx")
            col.prop(prefs, "palm_points")
            col.prop(prefs, "stochastic")
        layout.operator("smd_handcap.solve", icon='PLAY')
        rig = getattr(context.scene, "smd_handcap_rig", None)
        from .solve import active_take, get_result, result_takes
        takes = result_takes(rig) if rig is not None else []
        if takes:
            box = layout.box()
            box.label(text="Results (one per take; Bake uses the checked one)")
            active = active_take(rig)
            for name in sorted(takes):
                res = get_result(rig, name)
                if res is None:
                    continue
                lost = int(res["lost"].sum())
                text = f"{name}: {len(res['frames'])} frames" + (f", {lost} lost" if lost else "")
                op = box.operator("smd_handcap.use_result", text=text, depress=name == active,
                                  icon='CHECKBOX_HLT' if name == active else 'CHECKBOX_DEHLT')
                op.take = name


class SMDHAND_PT_bake(_Base, bpy.types.Panel):
    bl_label = "4. Bake"
    bl_parent_id = "SMDHAND_PT_main"

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        from . import preferences
        prefs = preferences.get(context)
        if prefs is not None:
            layout.prop(prefs, "use_filter")
            row = layout.row()
            row.active = prefs.use_filter
            row.prop(prefs, "filter_strength")
        layout.prop(context.scene.smd_handcap, "use_nla")
        rig = getattr(context.scene, "smd_handcap_rig", None)
        if rig is not None and rig.smd_handcap_rig.mode != "MODEL":
            props = rig.smd_handcap_rig
            layout.prop(props, "wrist")              # the wrist's space for the bake
            if props.wrist == "REFERENCE":
                layout.prop(props, "wrist_reference")
        layout.operator("smd_handcap.bake", icon='ACTION')


class SMDHAND_PT_export(_Base, bpy.types.Panel):
    bl_label = "5. Export"
    bl_parent_id = "SMDHAND_PT_main"

    def draw(self, context):
        row = self.layout.row(align=True)
        for fmt, text in (('FBX', "FBX"), ('BVH', "BVH"), ('GLB', "glTF")):
            op = row.operator("smd_handcap.export", text=text, icon='EXPORT')
            op.file_format = fmt


classes = (SMDHAND_PT_main, SMDHAND_PT_take, SMDHAND_PT_rig, SMDHAND_PT_solve,
           SMDHAND_PT_bake, SMDHAND_PT_export)
