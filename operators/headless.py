"""The whole job without a UI: import a take, solve it, bake, save and export.

    blender -b -c smd_handcap track TAKE [--rig FILE.blend] [--save OUT.blend] [--export OUT.fbx]
    .venv/bin/python -m smd_handcap bake TAKE --save OUT.blend [--export OUT.glb]

`run(argv, prog)` is shared by the `-c` command (cli.py) and the bpy-wheel path
(smd_handcap/bpy_bridge.py). Exit codes: 0 done, 1 failed (one line on stderr saying why),
2 bad arguments (argparse's usage), 0 for --help. Outputs are written under a temporary
name and renamed when complete, so a failed run never leaves a half-written file.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import bpy

DESCRIPTION = ("Track a hand through a depth take (folder with intrinsics.json and depth/), "
               "bake the motion onto a rig and save / export it.")


class JobError(Exception):
    """A failure to report as one line."""


def make_parser(prog: str) -> argparse.ArgumentParser:
    from ..smd_handcap.cli import add_pass_arguments  # the core `track`'s own, as it has them
    p = argparse.ArgumentParser(prog=prog, description=DESCRIPTION)
    p.add_argument("take", metavar="TAKE", help="take: folder (intrinsics.json + depth/*.png) or a camera's "
                   "recording (.bag, .mkv, .r3d, Stray Scanner / TUM / image folder, .npy/.npz)")
    p.add_argument("--rig", metavar="FILE.blend",
                   help="a .blend holding the hand rig (its scene's chosen rig, or its only "
                        "armature); default: the built-in hand")
    p.add_argument("--rig-object", metavar="NAME", help="the armature object to use in --rig")
    p.add_argument("--side", choices=("right", "left"), default="right",
                   help="side of the built-in hand (without --rig; default right)")
    p.add_argument("--save", metavar="OUT.blend", help="save the result as a .blend")
    p.add_argument("--export", metavar="OUT", action="append", default=[],
                   help="export the baked rig: .fbx, .bvh or .glb (may be repeated)")
    p.add_argument("--npz", metavar="OUT.npz", help="also write the solved result as .npz")
    p.add_argument("--init", choices=("auto", "pose"), default=None,
                   help="start pose: the rig's pose on the first frame, or automatic "
                        "(default: pose with --rig, auto without)")
    p.add_argument("--frames", metavar="A-B", help="take frames to solve (0-based, inclusive)")
    p.add_argument("--iterations", type=int, help="optimiser iterations per frame")
    add_pass_arguments(p)                      # --forward (both ways is the default)
    p.add_argument("--no-smooth", action="store_true", help="bake the raw motion, unfiltered")
    p.add_argument("--action", metavar="NAME", help="name of the baked action (default: the take's)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    from ..smd_handcap.io.formats.commands import add_take_arguments
    add_take_arguments(p)                      # --format, --intrinsics ... (as the core's track)
    return p


def _outputs_ok(args) -> None:
    outs = ([args.save] if args.save else []) + list(args.export) + ([args.npz] if args.npz else [])
    if not outs:
        raise JobError("nothing to write: give --save OUT.blend and/or --export OUT.fbx|.bvh|.glb")
    from .export import FORMATS
    if args.save and not args.save.lower().endswith(".blend"):
        raise JobError(f"--save {args.save}: must end in .blend")
    for e in args.export:
        if Path(e).suffix.lower() not in FORMATS:
            raise JobError(f"--export {e}: unknown format (use {', '.join(FORMATS)})")
    for o in outs:
        parent = Path(o).resolve().parent
        if not parent.is_dir():
            raise JobError(f"{o}: folder {parent} not found")
    if args.rig and not Path(args.rig).is_file():
        raise JobError(f"--rig {args.rig}: file not found")
    if not Path(args.take).exists():
        raise JobError(f"{args.take}: take folder not found")


def _pick_rig(context, name: str | None):
    arms = [o for o in context.scene.objects if o.type == 'ARMATURE']
    if name:
        obj = bpy.data.objects.get(name)
        if obj is None or obj.type != 'ARMATURE':
            raise JobError(f"--rig-object {name}: no armature of that name in the file")
        return obj
    chosen = getattr(context.scene, "smd_handcap_rig", None)
    if chosen is not None:
        return chosen
    if len(arms) == 1:
        return arms[0]
    if not arms:
        raise JobError("the --rig file has no armature in its scene")
    raise JobError(f"the --rig file has {len(arms)} armatures ({', '.join(a.name for a in arms[:4])}): "
                   f"choose one with --rig-object")


def _use_rig(context, arm) -> None:
    from . import rig, rig_read
    if not rig.get_mapping(arm):
        try:
            rig.set_mapping(arm, rig_read.auto_map(arm))
        except Exception as exc:
            raise JobError(f"rig {arm.name!r}: {exc}") from None
    context.scene.smd_handcap_rig = arm


def _new_file(context) -> None:
    """An empty scene (no factory cube/camera/light) without touching preferences."""
    for coll in (bpy.data.objects, bpy.data.meshes, bpy.data.cameras, bpy.data.lights,
                 bpy.data.materials):
        for block in list(coll):
            coll.remove(block)


def armature_from_builtin(context, side: str):
    """The built-in hand rig (rig colleague's `add_builtin_hand`)."""
    res = bpy.ops.smd_handcap.add_builtin_hand(side=side.upper())
    if res != {'FINISHED'}:
        raise JobError("could not add the built-in hand")
    return context.view_layer.objects.active


def _save_blend(path: Path) -> None:
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}.blend")
    try:
        res = bpy.ops.wm.save_as_mainfile(filepath=str(tmp), copy=True, compress=True)
        if res != {'FINISHED'} or not tmp.is_file():
            raise JobError(f"could not save {path}")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def job(args, log) -> dict:
    """Run the job for parsed `args`; returns a summary dict. Raises JobError."""
    from ..smd_handcap.io.take import TakeError
    from . import preferences
    from .bake import bake_action
    from .export import ExportError, export_rig
    from .solve import SolveError, get_result, model_for_rig, result_to_npz, solve_all
    from .take_import import import_take

    _outputs_ok(args)
    if args.forward and args.both_ways:
        raise JobError("--forward and --both-ways: choose one (both ways is the default)")
    t_start = time.perf_counter()
    if args.rig:
        res = bpy.ops.wm.open_mainfile(filepath=str(Path(args.rig).resolve()), load_ui=False)
        if res != {'FINISHED'}:
            raise JobError(f"--rig {args.rig}: could not open")
    else:
        _new_file(bpy.context)
    context = bpy.context
    try:
        from ..smd_handcap.io.formats.commands import options_from_args
        fmt, options = options_from_args(args)
        take, camera, _preview = import_take(context, args.take, frame_start=1, format=fmt, options=options)
    except TakeError as exc:
        raise JobError(str(exc)) from None
    if args.rig:
        arm = _pick_rig(context, args.rig_object)
    else:
        arm = armature_from_builtin(context, args.side)
    _use_rig(context, arm)
    scene = context.scene
    if args.frames:
        try:
            a, _, b = args.frames.partition("-")
            lo, hi = int(a), int(b or a)
        except ValueError:
            raise JobError(f"--frames {args.frames}: expected A-B (take frames, 0-based)") from None
        scene.frame_start, scene.frame_end = 1 + lo, 1 + hi
    init = (args.init or ("pose" if args.rig else "auto")).upper()
    t_setup = time.perf_counter()
    prefs = preferences.get(context)
    settings = preferences.tracker_settings(context, iterations=args.iterations)

    step = max(1, len(take) // 10)

    def progress(done, total, frame):
        if not args.quiet and (done % step == 0 or done == total):
            log(f"solved {done}/{total} frames")

    try:
        solved = solve_all(context, init, progress=progress, settings=settings, both_ways=not args.forward)
    except SolveError as exc:
        raise JobError(str(exc)) from None
    t_solve = time.perf_counter()
    solver_seconds = float(sum(solved.secs))
    result = get_result(arm)
    model, rig_scale = model_for_rig(arm)
    smooth = not args.no_smooth and (prefs.use_filter if prefs is not None else True)
    action = bake_action(arm, model, result["params"], result["frames"],
                         args.action or Path(args.take.rstrip("/\\")).name,
                         camera_world=result["camera_world"], rig_scale=rig_scale,
                         hand_scale=result["hand_scale"],
                         lost=result["lost"], smooth=smooth,
                         strength=prefs.filter_strength if prefs is not None else 0.5)
    scene.frame_start, scene.frame_end = int(result["frames"][0]), int(result["frames"][-1])
    scene.frame_set(scene.frame_start)
    t_bake = time.perf_counter()
    written = []
    if args.npz:
        written.append(str(result_to_npz(result, Path(args.npz).resolve())))
    for e in args.export:
        try:
            written.append(str(export_rig(context, arm, e)))
        except ExportError as exc:
            raise JobError(str(exc)) from None
    if args.save:
        path = Path(args.save).resolve()
        _save_blend(path)
        written.append(str(path))
    t_end = time.perf_counter()
    return {"frames": len(result["frames"]), "lost": int(result["lost"].sum()),
            "action": action.name, "written": written,
            "seconds": {"total": t_end - t_start, "setup": t_setup - t_start,
                        "solve": t_solve - t_setup, "solver": solver_seconds,
                        "bake": t_bake - t_solve, "write": t_end - t_bake},
            "notes": list(solved.notes)}


def run(argv: list[str], prog: str = "smd_handcap track") -> int:
    """Parse `argv` (after the command name), run the job, return the exit code."""
    def log(msg):
        print(f"{prog.split()[0]}: {msg}", file=sys.stderr, flush=True)

    parser = make_parser(prog)
    try:
        args = parser.parse_args(list(argv))
    except SystemExit as exc:              # --help (0) or a usage error (2)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    try:
        summary = job(args, log)
    except JobError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr, flush=True)
        return 1
    except Exception as exc:               # unexpected: still one line, non-zero
        msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else ""
        print(f"{prog}: error: {type(exc).__name__}: {msg}", file=sys.stderr, flush=True)
        return 1
    s = summary["seconds"]
    for note in summary["notes"][:5]:
        log(f"note: {note}")
    lost = f", {summary['lost']} lost" if summary["lost"] else ""
    print(f"{prog.split()[0]}: {summary['frames']} frames{lost} -> action {summary['action']!r}; "
          f"wrote {', '.join(summary['written'])} ({s['total']:.1f} s, solver {s['solver']:.1f} s)",
          flush=True)
    return 0
