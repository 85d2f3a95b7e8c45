"""Import depth take: a camera matching the intrinsics and a live point-cloud preview.

Camera convention (see smd_handcap/camera.py): camera space is OpenCV (x right, y down,
z forward). A Blender camera looks down its local -z with +y up, so

    OpenCV point p  ->  camera object local  diag(1, -1, -1) · p  ->  world  camera.matrix_world · (...)

`camera_to_world(camera)` is that 4x4 (OpenCV camera space -> world). The imported camera sits
at the world origin looking along +Y with Z up.

The take path and the scene frame of take frame 0 are kept in `scene.smd_handcap`
(`SMDHAND_PG_scene`) and as custom properties on the camera and preview objects, so Solve,
Bake and the preview handler find the take again after a file reload.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import bpy
import numpy as np
from bpy.app.handlers import persistent
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty
from bpy_extras.io_utils import ImportHelper
from mathutils import Matrix

from ..smd_handcap.io.formats import FILE_SUFFIXES, FORMATS, TakeOptions
from ..smd_handcap.io.take import FrameError, Take, TakeError

PROP_TAKE = "smd_handcap_take"            # custom property: take folder (absolute path)
PROP_START = "smd_handcap_frame_start"    # custom property: scene frame of take frame 0
PROP_PREVIEW = "smd_handcap_preview"      # custom property marking a preview object
OPENCV_TO_BLENDER_CAMERA = Matrix.Diagonal((1.0, -1.0, -1.0, 1.0))
POINTS_NODE_GROUP = "SMD Handcap Depth Points"


class SMDHAND_PG_scene(bpy.types.PropertyGroup):
    """Per-scene state of the capture workflow (take -> rig -> solve -> bake -> export)."""
    take_path: StringProperty(name="Take", subtype='DIR_PATH',
                              description="Folder of the depth take (intrinsics.json + depth/)")
    frame_start: IntProperty(name="Start Frame", default=1,
                             description="Scene frame showing the take's first depth frame")
    camera: PointerProperty(name="Camera", type=bpy.types.Object,
                            description="Camera made by Import Depth Take")
    preview: PointerProperty(name="Preview", type=bpy.types.Object,
                             description="Point cloud of the current frame's depth")
    init_mode: EnumProperty(
        name="Start Pose", default='POSE',
        items=(('POSE', "Rig Pose", "Start from the rig's pose on the first frame "
                                    "(pose the hand roughly over the point cloud)"),
               ('AUTO', "Automatic", "Let the tracker find the hand on the first frame")))
    both_ways: BoolProperty(
        name="Both Ways", default=True,
        description="Solve forward, then backward from the last frame, and keep the mean of the "
                    "two: more accurate where the depth shows a joint poorly (fingers curling "
                    "away from the camera), about the same time. Off: forward only, each frame "
                    "from the ones before it")
    frame_count: IntProperty(name="Frames", default=0, min=0,
                             description="Frames in the take (0: none imported)")
    solve_status: StringProperty(name="Status", default="")
    solve_progress: FloatProperty(name="Progress", default=0.0, min=0.0, max=1.0, subtype='FACTOR')
    use_nla: BoolProperty(name="Push to NLA", default=False,
                          description="Also put the baked action on an NLA strip named after the take")


# ---- camera ---------------------------------------------------------------------------------

def apply_intrinsics(cam: bpy.types.Camera, scene: bpy.types.Scene, intr) -> None:
    """Set lens, sensor, shift and the scene's resolution / pixel aspect from intrinsics.

    Horizontal sensor fit: Blender's shift is in units of the image width for both axes.
    OpenCV pixel centres sit at integers, so the image centre is ((W-1)/2, (H-1)/2)."""
    w, h = intr.width, intr.height
    render = scene.render
    render.resolution_x, render.resolution_y = w, h
    render.resolution_percentage = 100
    # Blender: pixel_aspect_y / pixel_aspect_x = fx / fy (taller pixels -> fewer per metre).
    if intr.fx >= intr.fy:
        render.pixel_aspect_x, render.pixel_aspect_y = 1.0, intr.fx / intr.fy
    else:
        render.pixel_aspect_x, render.pixel_aspect_y = intr.fy / intr.fx, 1.0
    ycor = render.pixel_aspect_y / render.pixel_aspect_x
    cam.type = 'PERSP'
    cam.sensor_fit = 'HORIZONTAL'
    cam.sensor_width = 36.0
    cam.lens_unit = 'MILLIMETERS'
    cam.lens = intr.fx * cam.sensor_width / w
    cam.shift_x = -(intr.cx - (w - 1) / 2.0) / w
    cam.shift_y = (intr.cy - (h - 1) / 2.0) * ycor / w
    cam.clip_start, cam.clip_end = 0.01, 20.0


def camera_to_world(camera_obj) -> np.ndarray:
    """(4,4) OpenCV camera space -> world, for a camera object."""
    return np.array(camera_obj.matrix_world @ OPENCV_TO_BLENDER_CAMERA)


def make_camera(context, intr, name: str) -> bpy.types.Object:
    cam = bpy.data.cameras.new(name)
    apply_intrinsics(cam, context.scene, intr)
    obj = bpy.data.objects.new(name, cam)
    obj.rotation_mode = 'XYZ'
    obj.rotation_euler = (math.pi / 2.0, 0.0, 0.0)        # looks along +Y, Z up
    context.scene.collection.objects.link(obj)
    context.view_layer.update()              # matrix_world is read at once (camera_to_world)
    return obj


# ---- point-cloud preview --------------------------------------------------------------------

_takes: dict[str, Take] = {}


PROP_OPTIONS = "smd_handcap_take_options"  # scene custom property: {take path: its --format/options JSON}


def _saved_options(key: str):
    """The format and options a take was imported with (kept in the scenes), or (None, None)."""
    import json
    for scene in bpy.data.scenes:
        saved = json.loads(scene.get(PROP_OPTIONS, "{}")).get(key)
        if saved:
            return saved.pop("format", None), TakeOptions(**saved)
    return None, None


def open_take(path: str) -> Take:
    """Take.open with a small cache (the preview handler runs every frame change); a take
    imported with a --format or options is reopened with them (kept in the scene)."""
    key = os.path.abspath(bpy.path.abspath(path))
    take = _takes.get(key)
    if take is None:
        take = _takes[key] = Take.open(key, *_saved_options(key))
    return take


def depth_points(take: Take, index: int, stride: int = 2) -> np.ndarray:
    """(N,3) OpenCV camera-space points of frame `index`, every `stride`-th pixel, depth > 0."""
    try:
        depth = take.read(index)
    except FrameError:
        return np.zeros((0, 3), np.float32)
    intr = take.intrinsics
    d = depth[::stride, ::stride]
    v, u = np.mgrid[0:intr.height:stride, 0:intr.width:stride]
    ok = d > 0
    z = d[ok].astype(np.float64)
    pts = np.stack(((u[ok] - intr.cx) * z / intr.fx, (v[ok] - intr.cy) * z / intr.fy, z), -1)
    return pts.astype(np.float32)


def _points_node_group() -> bpy.types.NodeTree:
    ng = bpy.data.node_groups.get(POINTS_NODE_GROUP)
    if ng is not None:
        return ng
    ng = bpy.data.node_groups.new(POINTS_NODE_GROUP, 'GeometryNodeTree')
    ng.interface.new_socket("Geometry", in_out='INPUT', socket_type='NodeSocketGeometry')
    ng.interface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
    gin, gout = ng.nodes.new('NodeGroupInput'), ng.nodes.new('NodeGroupOutput')
    to_points = ng.nodes.new('GeometryNodeMeshToPoints')
    to_points.inputs["Radius"].default_value = 0.0015
    gin.location, to_points.location, gout.location = (-300, 0), (0, 0), (300, 0)
    ng.links.new(gin.outputs[0], to_points.inputs["Mesh"])
    ng.links.new(to_points.outputs["Points"], gout.inputs[0])
    return ng


def make_preview(context, camera_obj, take_path: str, frame_start: int, name: str):
    mesh = bpy.data.meshes.new(name)
    obj = bpy.data.objects.new(name, mesh)
    obj[PROP_PREVIEW] = True
    obj[PROP_TAKE] = take_path
    obj[PROP_START] = frame_start
    obj["smd_handcap_stride"] = 2
    obj.parent = camera_obj                      # points are given in camera-object space
    obj.hide_select = True
    mod = obj.modifiers.new("Depth Points", 'NODES')
    mod.node_group = _points_node_group()
    context.scene.collection.objects.link(obj)
    return obj


def update_preview(obj, frame: int) -> int:
    """Fill the preview mesh with the depth points of scene `frame`; returns the point count."""
    mesh = obj.data
    try:
        take = open_take(obj[PROP_TAKE])
    except (TakeError, KeyError):
        take = None
    index = frame - int(obj.get(PROP_START, 1))
    if take is None or not 0 <= index < len(take):
        pts = np.zeros((0, 3), np.float32)
    else:
        pts = depth_points(take, index, max(1, int(obj.get("smd_handcap_stride", 2))))
    pts = pts * np.array([1.0, -1.0, -1.0], np.float32)       # OpenCV -> Blender camera local
    mesh.clear_geometry()
    mesh.vertices.add(len(pts))
    mesh.vertices.foreach_set("co", pts.ravel())
    mesh.update()
    obj["smd_handcap_frame"] = frame
    return len(pts)


@persistent
def _on_frame_change(scene, depsgraph=None):
    for obj in scene.objects:
        if obj.type == 'MESH' and obj.get(PROP_PREVIEW) and obj.visible_get():
            try:
                update_preview(obj, scene.frame_current)
            except Exception as exc:        # a handler must never break playback
                print(f"smd_handcap: preview of {obj.name}: {exc}")


@persistent
def _on_load(_filepath=None):
    _takes.clear()
    for scene in bpy.data.scenes:
        _on_frame_change(scene)


# ---- import ---------------------------------------------------------------------------------

def _existing(scene, path: str):
    """(camera, preview) an earlier import of the take at `path` left in `scene`, or None."""
    camera = next((o for o in scene.objects if o.type == 'CAMERA' and o.get(PROP_TAKE) == path),
                  None)
    preview = None
    if camera is not None:
        preview = next((o for o in camera.children if o.get(PROP_PREVIEW) and
                        o.get(PROP_TAKE) == path), None)
    return camera, preview


def import_take(context, path, frame_start: int | None = None, match_scene: bool = True,
                format: str | None = None, options: TakeOptions | None = None):
    """Open the take at `path` (any format of io/formats, detected unless `format` is given)
    and add its camera and preview; returns (take, camera, preview).

    Raises TakeError (one clear line) for a take that cannot be used."""
    import dataclasses
    import json
    path = os.path.abspath(bpy.path.abspath(str(path)))
    _takes.pop(path, None)
    take = Take.open(path, format, options)
    _takes[path] = take
    scene = context.scene
    saved = json.loads(scene.get(PROP_OPTIONS, "{}"))      # a JSON string: paths are too long for keys
    if format or (options and options != TakeOptions()):
        opts = dataclasses.asdict(options or TakeOptions())
        opts["intrinsics"] = None if opts["intrinsics"] is None else str(opts["intrinsics"])
        saved[path] = {"format": format, **opts}
    else:
        saved.pop(path, None)
    scene[PROP_OPTIONS] = json.dumps(saved)
    intr = take.intrinsics
    start = scene.frame_start if frame_start is None else int(frame_start)
    name = Path(path).stem if Path(path).is_file() else (Path(path).name or "Take")
    camera, preview = _existing(scene, path)       # one camera and preview per take, reused
    if camera is None:
        camera = make_camera(context, intr, f"{name} Camera")
    else:
        apply_intrinsics(camera.data, scene, intr)
    camera[PROP_TAKE] = path
    camera[PROP_START] = start
    if preview is None:
        preview = make_preview(context, camera, path, start, f"{name} Depth")
    preview[PROP_START] = start
    if match_scene:
        scene.frame_start = start
        scene.frame_end = start + len(take) - 1
        fps = intr.fps
        scene.render.fps = max(1, round(fps))
        scene.render.fps_base = scene.render.fps / fps
        scene.camera = camera
    pg = scene.smd_handcap
    pg.take_path, pg.frame_start, pg.frame_count = path, start, len(take)
    pg.camera, pg.preview = camera, preview
    update_preview(preview, scene.frame_current)
    return take, camera, preview


class SMDHAND_OT_import_take(bpy.types.Operator, ImportHelper):
    """Import a depth take (a take folder, a camera's .bag / .mkv / .r3d, a Stray Scanner, TUM or image
    folder, a .npy / .npz stack): camera and point-cloud preview"""
    bl_idname = "smd_handcap.import_take"
    bl_label = "Import Depth Take"
    bl_options = {'REGISTER', 'UNDO', 'PRESET'}

    filename_ext = ""
    use_filter_folder = True
    filter_glob: StringProperty(default="*.json;*.png;*.tif;*.tiff;*.npy;*.npz;*.bag;*.mkv;*.r3d;*.exr;*.pgm;"
                                        "*.txt;*.csv",
                                options={'HIDDEN'})
    take_format: EnumProperty(
        name="Format", default='AUTO',
        items=[('AUTO', "Detect", "Detect the format from the file or folder")]
        + [(f.upper().replace("-", "_"), f, f"Read as {f}") for f in FORMATS])
    intrinsics: StringProperty(
        name="Intrinsics", default="",
        description="For formats without them (TUM, image folders, stacks): FX,FY,CX,CY, a preset "
                    "(tum-fr1, tum-fr2, tum-fr3, tum-ros, nyu) or an intrinsics .json; empty: the file's")
    directory: StringProperty(subtype='DIR_PATH', options={'HIDDEN', 'SKIP_SAVE'})
    frame_start: IntProperty(name="Start Frame", default=1,
                             description="Scene frame that shows the take's first frame")
    match_scene: BoolProperty(
        name="Match Scene", default=True,
        description="Set the scene's frame range, frame rate and active camera from the take")

    def _take_dir(self) -> str:
        """The take folder from the browser: the folder itself, or the folder of a picked file
        (intrinsics.json, or a frame inside depth/)."""
        f = bpy.path.abspath(self.filepath) if self.filepath else ""
        if self.directory and not os.path.isfile(f):
            return bpy.path.abspath(self.directory)
        if os.path.isfile(f) and f.lower().endswith(FILE_SUFFIXES) and os.path.basename(
                os.path.dirname(f)) != "depth":
            return f                        # a single-file take: .bag, .mkv, .r3d, .npz ...
        if os.path.isfile(f):
            d = os.path.dirname(f)
            return os.path.dirname(d) if os.path.basename(d) == "depth" else d
        return f

    def execute(self, context):
        path = self._take_dir().rstrip("/\\") or self.directory
        try:
            fmt = None if self.take_format == 'AUTO' else self.take_format.lower().replace("_", "-")
            options = TakeOptions(intrinsics=self.intrinsics.strip() or None)
            take, camera, _preview = import_take(context, path, self.frame_start, self.match_scene,
                                                 format=fmt, options=options)
        except TakeError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        self.report({'INFO'}, f"Imported {len(take)} frames from {take.root.name} "
                              f"({take.intrinsics.width}x{take.intrinsics.height}) as {camera.name}")
        return {'FINISHED'}


def menu_func_import(self, context):
    self.layout.operator(SMDHAND_OT_import_take.bl_idname, text="Depth Take (SMD Hand Capture)")


classes = (SMDHAND_PG_scene, SMDHAND_OT_import_take)


def register_extra():
    bpy.types.Scene.smd_handcap = PointerProperty(type=SMDHAND_PG_scene)
    bpy.types.TOPBAR_MT_file_import.append(menu_func_import)
    if _on_frame_change not in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.append(_on_frame_change)
    if _on_load not in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.append(_on_load)


def unregister_extra():
    for handlers, fn in ((bpy.app.handlers.frame_change_post, _on_frame_change),
                         (bpy.app.handlers.load_post, _on_load)):
        # match by name too: a reloaded module has new function objects
        for h in [h for h in handlers if h is fn or getattr(h, "__qualname__", "") == fn.__qualname__
                  and getattr(h, "__module__", "") == fn.__module__]:
            handlers.remove(h)
    bpy.types.TOPBAR_MT_file_import.remove(menu_func_import)
    del bpy.types.Scene.smd_handcap
    _takes.clear()
