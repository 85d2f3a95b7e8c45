"""Solve: track the imported take frame by frame with the core `Tracker`.

Interactive (`invoke`): a modal operator driven by a timer; each tick solves frames until
`tick_seconds` (preferences) have passed, so the UI stays responsive. Progress shows in the
status bar, the window's progress cursor and the panel; the scene follows the frame being
solved and the rig takes each solved pose at once. Esc stops and keeps every frame solved so
far. Headless (`execute`, the command line): all frames in one go.

The rig is `scene.smd_handcap_rig` (set by Use Rig, operators/rig.py) read as a HandModel
by `rig_read.read_rig`; the take is `scene.smd_handcap.take_path` (take_import.py).

Results live on the armature object as the ID property `smd_handcap_result` (saved in the
.blend, part of undo): params (F,26), keypoints (F,21,3), lost (F,), residual (F,), hand scale (F,),
scene frames (F,), the camera's OpenCV -> world matrix and the take. `get_result(arm)` reads it back
as numpy arrays; `result_to_npz` writes the core's .npz layout.
"""
from __future__ import annotations

import time
from pathlib import Path

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty

from ..smd_handcap.model import dofs

RESULT_PROP = "smd_handcap_result"


class SolveError(Exception):
    """Solve cannot start; the message is one line for the user."""


# ---- the rig as a model, or the performer's hand for a retarget ---------------------------

def scene_rig(context):
    """The armature the scene tracks with (Use Rig), or None."""
    return getattr(context.scene, "smd_handcap_rig", None)


def performer_hand(arm, side: str | None = None):
    """The hand that tracks a take to be retargeted onto `arm`: the saved hand chosen on the
    rig (`smd_handcap_rig.performer`, a HandModel .npz), else the built-in hand of the rig's
    side (calibrated to the performer by the tracker)."""
    from ..smd_handcap.model.default_hand import default_hand
    from ..smd_handcap.model.hand_model import HandModel
    from . import rig_control
    props = getattr(arm, "smd_handcap_rig", None)
    path = bpy.path.abspath(props.performer) if props is not None and props.performer else ""
    if path:
        try:
            return HandModel.load(path)
        except Exception as exc:
            raise SolveError(f"{path}: not a saved hand ({exc})") from None
    side = rig_control.stored_side(arm) or side
    if side is None:
        try:
            side = rig_control.rig_side_from_names(rig_control.retarget_mapping(arm, None))
        except ValueError:
            side = None
    return default_hand(side or "right")


def rig_use(arm, mode: str | None = None, side: str | None = None):
    """(HandModel that tracks/bakes, rig_scale (3,), mapping {model bone: rig bone}, mode):
    MODEL: the rig read as the model; RETARGET: the performer's hand and the bones to key."""
    from . import rig_control, rig_read
    mode = rig_control.resolve_mode(arm, mode)
    scale = rig_read.rig_scale(arm)
    if mode == "MODEL":
        props = getattr(arm, "smd_handcap_rig", None)
        mesh = props.mesh if props is not None else None
        side_ = props.side.lower() if props is not None and props.side in ("LEFT", "RIGHT") else None
        model = rig_read.read_rig(arm, mesh, side=side_)
        return model, scale, dict(model.source_bones), mode
    mapping = rig_control.retarget_mapping(arm, side)
    model = performer_hand(arm, side or rig_control.rig_side_from_names(mapping))
    return model, scale, mapping, mode


def model_for_rig(arm, mode: str | None = None, side: str | None = None):
    """(HandModel, rig_scale (3,)) of an armature: the model the take is tracked with (the
    rig itself, or the performer's hand when the rig is retargeted), rig_control's mode."""
    model, scale, _, _ = rig_use(arm, mode, side)
    return model, scale


# ---- results on the armature: one per take ----------------------------------------------------

def store_result(arm, take_path: str, frames, params, keypoints, lost, residual, seconds,
                 camera_world, hand_scale=None, frame_offset: int = 1, side=None,
                 mode: str = "MODEL", model: str = "rig") -> None:
    """Keep a take's result on `arm` (beside the other takes' results) and make it the
    active one. `frames`: scene frames; `frame_offset`: the scene frame of take frame 0."""
    from ..smd_handcap.io.result_record import make_record
    rec = make_record(take_path, frames, params, keypoints, lost, residual, seconds,
                      camera_world, hand_scale, frame_offset, side=side, mode=mode, model=model)
    store_record(arm, rec)


def store_record(arm, rec: dict) -> None:
    takes = _takes(arm)
    takes[rec["take_name"]] = rec
    arm[RESULT_PROP] = {"active": rec["take_name"], "takes": takes}


def _takes(arm) -> dict:
    if arm is None or RESULT_PROP not in arm:
        return {}
    r = arm[RESULT_PROP]
    if "takes" not in r:                            # one result (files before many takes)
        return {str(r["take_name"]): r.to_dict()} if "frames" in r else {}
    return {k: v.to_dict() if hasattr(v, "to_dict") else v for k, v in r["takes"].items()}


def result_takes(arm) -> list:
    """Names of the takes solved onto `arm`, the active one first."""
    names = list(_takes(arm))
    active = active_take(arm)
    return ([active] if active in names else []) + [n for n in names if n != active]


def active_take(arm) -> str | None:
    if arm is None or RESULT_PROP not in arm:
        return None
    r = arm[RESULT_PROP]
    return str(r["active"]) if "active" in r else (str(r["take_name"]) if "take_name" in r else None)


def set_active_take(arm, name: str) -> None:
    takes = _takes(arm)
    if name not in takes:
        raise KeyError(f"{arm.name!r} has no result for take {name!r}")
    arm[RESULT_PROP] = {"active": name, "takes": takes}


def get_result(arm, take: str | None = None) -> dict | None:
    """The stored result of `take` (default: the active one) as numpy arrays, or None."""
    from ..smd_handcap.io.result_record import read_record
    takes = _takes(arm)
    name = take or active_take(arm)
    if name not in takes:
        return None
    return read_record(takes[name])


def result_to_npz(res: dict, path) -> Path:
    """Write a stored result as the core's result .npz (smd_handcap.io.results), atomically."""
    from ..smd_handcap.io.result_record import save_record_npz
    return save_record_npz(res, path)


# ---- the job ----------------------------------------------------------------------------------

def rig_keypoints_camera(arm, model, camera_world) -> np.ndarray:
    """(21,3) keypoints of the rig's current pose in OpenCV camera space, metres."""
    source = model.source_bones or {b: b for b in model.bone_names}
    if any(source.get(b, b) not in arm.pose.bones for b, _ in dofs.KEYPOINT_SOURCE):
        from . import rig_control  # retargeting: the performer's hand tracks
        source = rig_control.retarget_mapping(arm, model.side)
    to_cam = np.linalg.inv(camera_world) @ np.array(arm.matrix_world)
    pts = []
    for bone_name, at in dofs.KEYPOINT_SOURCE:
        pb = arm.pose.bones[source.get(bone_name, bone_name)]
        pts.append(list(pb.head if at == "head" else pb.tail) + [1.0])
    return (np.array(pts) @ to_cam.T)[:, :3]


class SolveJob:
    """A solve of the scene's take on its rig: the core's resumable `TakeSolve` (the same
    loop as the command line's) and what Blender needs around it (frames of the scene, the
    rig's start pose, the result kept on the armature, the rig shown in each solved pose)."""

    def __init__(self, context, init_mode: str = 'POSE', frame_start=None, frame_end=None,
                 settings=None, log=None, both_ways: bool = False):
        from ..smd_handcap.io.take import TakeError
        from . import preferences
        from .take_import import camera_to_world, open_take
        try:
            from ..smd_handcap.track.session import TakeSolve
        except ImportError as exc:
            raise SolveError(f"the tracker is not available ({exc})") from None
        scene = context.scene
        pg = scene.smd_handcap
        self.scene = scene
        self.arm = scene_rig(context)
        if not pg.take_path:
            raise SolveError("no take: import a depth take first")
        if self.arm is None:
            raise SolveError("no rig: choose the hand rig (Use Rig) first")
        if pg.camera is None:
            raise SolveError("the take's camera is gone: import the take again")
        try:
            self.take = open_take(pg.take_path)
        except TakeError as exc:
            raise SolveError(str(exc)) from None
        try:
            self.model, self.rig_scale = model_for_rig(self.arm)
        except Exception as exc:
            raise SolveError(f"cannot read the rig {self.arm.name!r}: {exc}") from None
        self.camera_world = camera_to_world(pg.camera)
        self.take_path = pg.take_path
        first = pg.frame_start
        last = pg.frame_start + len(self.take) - 1
        lo = max(first, scene.frame_start if frame_start is None else frame_start)
        hi = min(last, scene.frame_end if frame_end is None else frame_end)
        if hi < lo:
            raise SolveError(f"the frame range {lo}-{hi} holds no frame of the take "
                             f"(take frames {first}-{last})")
        self.frames = list(range(lo, hi + 1))
        self.offset = pg.frame_start
        self.log = log
        self.notes: list[str] = []
        init_keypoints = None
        if init_mode == 'POSE':
            # the animator's rough pose on the first frame: its keypoints in camera space
            # (the tracker fits the hand size and the 26 params to them, fit_to_keypoints)
            scene.frame_set(lo)
            kp = rig_keypoints_camera(self.arm, self.model, self.camera_world)
            if np.all(kp[:, 2] > 0.05):
                init_keypoints = kp
            else:
                self.notes.append("the rig is not in front of the camera on the first frame: "
                                  "starting automatically")
        self.solve = TakeSolve(self.take, self.model, settings or preferences.tracker_settings(context),
                               both_ways=both_ways, frames=[f - self.offset for f in self.frames],
                               init_keypoints=init_keypoints)
        self.tracker = self.solve.tracker
        self.both_ways = self.solve.both_ways

    @property
    def total(self) -> int:
        """Frames to solve (twice the range both ways: each pass's)."""
        return self.solve.total

    @property
    def steps_done(self) -> int:
        return self.solve.steps_done

    @property
    def finished(self) -> bool:
        return self.solve.finished

    @property
    def going_back(self) -> bool:
        return bool(self.solve.behind)

    @property
    def done(self) -> list[int]:
        """Scene frames solved so far."""
        return [i + self.offset for i in self.solve.solved_frames]

    @property
    def lost(self) -> list[bool]:
        return [bool(r.lost) for r in self.solve.results]

    @property
    def seconds(self) -> float:
        return float(sum(r.seconds for r in self.solve.results))

    # the solved frames' values, one per frame in `done`
    params = property(lambda self: [np.asarray(r.params, float) for r in self.solve.results])
    kps = property(lambda self: [np.asarray(r.keypoints, float) for r in self.solve.results])
    resid = property(lambda self: [float(r.residual_mm) for r in self.solve.results])
    secs = property(lambda self: [float(r.seconds) for r in self.solve.results])
    scales = property(lambda self: [float(r.scale) for r in self.solve.results])

    def step(self) -> int:
        """Solve the next frame (going back once the forward pass is done, both ways);
        returns its scene frame number."""
        step = self.solve.step()
        frame = step.index + self.offset
        if step.direction == "forward" and step.result.lost and step.result.error:
            self.notes.append(f"frame {frame}: {step.result.error}")
        if step.direction == "forward" and self.tracker.start_note and len(self.solve.ahead) == 1:
            self.notes.append(f"frame {frame}: {self.tracker.start_note}")    # the rig's pose kept
        return frame

    def calibration(self) -> str:
        """What the solve's calibration found, or why it found nothing (the console's line)."""
        return self.tracker.calibration_report()

    def store(self):
        if self.done:
            from . import rig_control
            mode = rig_control.resolve_mode(self.arm)
            store_result(self.arm, self.take_path, self.done, self.params, self.kps, self.lost,
                         self.resid, self.secs, self.camera_world, self.scales, self.offset,
                         side=self.model.side, mode=mode,
                         model="rig" if mode == "MODEL" else f"built-in {self.model.side} hand")

    def show(self, frame: int):
        """Move the scene to `frame` and put the rig in that frame's solved pose (the bake's
        own channels, in each bone's rotation mode)."""
        from . import rig_control
        from .bake import rig_channels
        self.scene.frame_set(frame)
        i = self.done.index(frame)
        mode = rig_control.resolve_mode(self.arm)
        mapping = None if mode == "MODEL" else rig_control.retarget_mapping(self.arm, self.model.side)
        ref = self.params[self.done.index(self.frames[0])][None] if self.frames[0] in self.done \
            else self.params[i][None]
        params = np.concatenate([ref, self.params[i][None]])
        chans = rig_channels(self.arm, self.model, params, mode=mode, mapping=mapping,
                             camera_world=self.camera_world, rig_scale=self.rig_scale,
                             hand_scale=np.r_[self.scales[i], self.scales[i]],
                             wrist=self.arm.smd_handcap_rig.wrist)
        for name, ch in chans.items():
            pb = self.arm.pose.bones[name]
            for prop, values in ch.items():
                setattr(pb, prop, values[-1])

    def summary(self, stopped: bool = False) -> str:
        n, lost = len(self.done), int(np.sum(self.lost))
        behind = len(self.solve.behind)
        if stopped and behind:
            what = (f"stopped going back after {behind} of {n} frames (kept: the "
                    "others as solved forward)")
        elif stopped:
            what = f"stopped after {n} of {len(self.frames)} frames (kept)"
        else:
            what = f"solved {n} frames" + (" both ways" if self.both_ways else "")
        lost_txt = f", {lost} lost" if lost else ""
        return f"{Path(self.take_path).name}: {what}{lost_txt}"


def solve_all(context, init_mode='POSE', frame_start=None, frame_end=None, progress=None,
              settings=None, both_ways: bool = False) -> SolveJob:
    """Solve every frame synchronously (headless); the result is stored on the rig.
    `settings`: a core TrackerSettings (default: from the preferences); `both_ways`: also
    back from the last frame, and the mean kept (progress counts both passes' frames)."""
    job = SolveJob(context, init_mode, frame_start, frame_end, settings=settings, both_ways=both_ways)
    while not job.finished:
        frame = job.step()
        if progress is not None:
            progress(job.steps_done, job.total, frame)
    job.store()
    if job.done:
        job.show(job.done[-1])
    return job


class SMDHAND_OT_solve(bpy.types.Operator):
    """Track the hand through the take frame by frame (Esc stops and keeps the solved frames)"""
    bl_idname = "smd_handcap.solve"
    bl_label = "Solve"
    bl_options = {'REGISTER', 'UNDO'}

    init_mode: EnumProperty(
        name="Start Pose", default='POSE',
        items=(('POSE', "Rig Pose", "Start from the rig's pose on the first frame"),
               ('AUTO', "Automatic", "Let the tracker find the hand on the first frame")))
    use_scene_range: BoolProperty(name="Scene Range", default=True,
                                  description="Solve the scene's frame range (else the whole take)")

    _timer = None
    _job = None
    _notes_shown = 0            # the job's notes reported when it started

    @classmethod
    def poll(cls, context):
        pg = context.scene.smd_handcap
        if not pg.take_path:
            cls.poll_message_set("Import a depth take first")
            return False
        if scene_rig(context) is None:
            cls.poll_message_set("Choose the hand rig (Use Rig) first")
            return False
        return True

    @staticmethod
    def _check_side(context):
        from .rig_control import check_take_side
        try:
            check_take_side(scene_rig(context), context.scene.smd_handcap.take_path)
        except ValueError as exc:
            raise SolveError(str(exc)) from None

    def _make_job(self, context):
        self._check_side(context)
        if not self.properties.is_property_set("init_mode"):
            self.init_mode = context.scene.smd_handcap.init_mode
        rng = (None, None) if self.use_scene_range else (-10**9, 10**9)
        return SolveJob(context, self.init_mode, *rng, both_ways=context.scene.smd_handcap.both_ways)

    def execute(self, context):
        try:
            self._check_side(context)
            if not self.properties.is_property_set("init_mode"):
                self.init_mode = context.scene.smd_handcap.init_mode
            rng = (None, None) if self.use_scene_range else (-10**9, 10**9)
            job = solve_all(context, self.init_mode, *rng, both_ways=context.scene.smd_handcap.both_ways)
        except SolveError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        for note in job.notes[:3]:
            self.report({'WARNING'}, note)
        self._set_status(context, job.summary(), 1.0)
        self.report({'INFO'}, job.summary())
        self.report({'INFO'}, job.calibration())
        return {'FINISHED'}

    def invoke(self, context, event):
        if context.window is None:
            return self.execute(context)
        try:
            self._job = self._make_job(context)
        except SolveError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        for note in self._job.notes:
            self.report({'WARNING'}, note)
        self._notes_shown = len(self._job.notes)
        wm = context.window_manager
        wm.progress_begin(0, self._job.total)
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.modal_handler_add(self)
        self._set_status(context, f"Solving {self._job.total} frames... (Esc to stop)", 0.0)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        if event.type == 'ESC' and event.value == 'PRESS':
            return self._finish(context, stopped=True)
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        from . import preferences
        prefs = preferences.get(context)
        budget = prefs.tick_seconds if prefs else 0.1
        job = self._job
        t0 = time.perf_counter()
        frame = None
        try:
            while not job.finished and (frame is None or time.perf_counter() - t0 < budget):
                frame = job.step()
            if frame is not None:
                job.store()
                job.show(frame)
        except Exception as exc:                  # keep what is solved, say what went wrong
            at = job.frames[min(len(job.done), len(job.frames) - 1)]
            self.report({'ERROR'}, f"Solve failed at frame {at}: {exc}")
            return self._finish(context, stopped=True)
        n = job.steps_done
        context.window_manager.progress_update(n)
        going = " going back" if job.going_back else ""
        self._set_status(context, f"Solving frame {frame}{going} ({n}/{job.total}), "
                                  f"{job.seconds / max(n, 1):.2f} s/frame, Esc to stop",
                         n / job.total)
        if job.finished:
            return self._finish(context, stopped=False)
        return {'RUNNING_MODAL'}

    def _finish(self, context, stopped: bool):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        job = self._job
        try:
            job.store()
        except Exception as exc:                  # the rig was deleted meanwhile
            self.report({'ERROR'}, f"Could not keep the result: {exc}")
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        msg = job.summary(stopped)
        self._set_status(context, msg, job.steps_done / max(job.total, 1), status_bar=False)
        for note in job.notes[self._notes_shown:][:3]:     # those of the frames solved
            self.report({'WARNING'}, note)
        self.report({'WARNING' if stopped else 'INFO'}, msg)
        if job.done:
            self.report({'INFO'}, job.calibration())
        return {'FINISHED'} if job.done else {'CANCELLED'}

    @staticmethod
    def _set_status(context, text: str, progress: float, status_bar: bool = True):
        pg = context.scene.smd_handcap
        pg.solve_status, pg.solve_progress = text, progress
        if status_bar and context.workspace is not None:
            context.workspace.status_text_set(text)
        for area in (context.screen.areas if context.screen else ()):
            if area.type == 'VIEW_3D':
                area.tag_redraw()


class SMDHAND_OT_use_result(bpy.types.Operator):
    """Make this take's solved result the one Bake uses (each take keeps its own)"""
    bl_idname = "smd_handcap.use_result"
    bl_label = "Use Result"
    bl_options = {'REGISTER', 'UNDO'}

    take: bpy.props.StringProperty(name="Take")

    @classmethod
    def poll(cls, context):
        return bool(result_takes(scene_rig(context)))

    def execute(self, context):
        arm = scene_rig(context)
        try:
            set_active_take(arm, self.take)
        except KeyError as exc:
            self.report({'ERROR'}, str(exc.args[0]))
            return {'CANCELLED'}
        res = get_result(arm)
        self.report({'INFO'}, f"Bake uses {self.take!r} ({len(res['frames'])} frames)")
        return {'FINISHED'}


classes = (SMDHAND_OT_solve, SMDHAND_OT_use_result)
