"""The whole job without a UI: import a take, solve it (or read its --result), bake, save
and export.

    blender -b -c smd_handcap track|bake TAKE [--rig FILE.blend] [--save OUT.blend] [--export OUT.fbx]
    .venv/bin/python -m smd_handcap bake TAKE --result RES.npz --save OUT.blend [--export OUT.glb]
    .venv/bin/python -m smd_handcap bake T1 T2 --result R1.npz --result R2.npz --export "{take}.fbx"

The rig is used the way it asks (rig_control.resolve_mode; --mode to choose): a lone hand
rig is the model, a character or a Rigify rig is retargeted (--wrist-space, --fingers-only,
--performer HAND.npz). `run(argv, prog)` is shared by the `-c` command (cli.py) and the
bpy-wheel path (smd_handcap/bpy_bridge.py). Exit codes: 0 done, 1 failed (one line on
stderr saying why: also more than --max-lost % of a take's frames lost, an output that
exists without --force, the source rig as an output, a take and a rig of different
hands), 2 bad arguments (argparse's usage), 0 for --help. Every output of a run is written
under a temporary name and all are renamed together once each is complete: a failed run
leaves nothing new behind and the files that were there as they were.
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
    p.add_argument("take", metavar="TAKE", nargs="+",
                   help="take: folder (intrinsics.json + depth/*.png) or a camera's recording (.bag, "
                        ".mkv, .r3d, Stray Scanner / TUM / image folder, .npy/.npz); several takes are "
                        "baked one after the other onto the same rig, an action each ({take} in an "
                        "--export or --npz name stands for each take's name)")
    p.add_argument("--start-frame", type=int, default=1, metavar="N",
                   help="scene frame of each take's first frame (default 1)")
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
    p.add_argument("--result", metavar="RES.npz", action="append", default=[],
                   help="bake this solved result (`python -m smd_handcap track --out`) "
                        "instead of solving the take again (one per TAKE, in their order)")
    p.add_argument("--mode", choices=("auto", "model", "retarget"), default="auto",
                   help="how the rig is used: track with its own mesh (model), or track with "
                        "the performer's hand and retarget onto it; auto follows the rig "
                        "(a character or a control rig is retargeted)")
    p.add_argument("--wrist", choices=("auto", "relative", "world", "none"), default="auto",
                   help="retarget: the wrist relative to the forearm, in world space, or not "
                        "keyed (auto: relative when the hand has a parent bone)")
    p.add_argument("--wrist-space", metavar="SPACE",
                   help="retarget: the wrist's space: parent (relative to the hand's parent "
                        "bone, the forearm), world, fingers-only (not keyed), auto, or the name "
                        "of a bone of the rig or of an object (the chest, a prop): the wrist "
                        "follows the take as seen from it and moves with it (overrides --wrist)")
    p.add_argument("--fingers-only", action="store_true", help="retarget the fingers only (= --wrist none)")
    p.add_argument("--performer", metavar="HAND.npz",
                   help="retarget: track with this saved hand (track --save-hand) instead of "
                        "the built-in one")
    p.add_argument("--tolerance", type=float, default=0.5, metavar="MM",
                   help="key reduction: keep only the keys needed to stay within MM at the "
                        "fingertips (0 = a key every frame; default 0.5)")
    p.add_argument("--max-lost", type=float, default=20.0, metavar="PCT",
                   help="fail (exit 1, nothing written) when more than PCT %% of the frames are "
                        "lost (default 20)")
    p.add_argument("--force", action="store_true", help="replace outputs that already exist")
    p.add_argument("--no-smooth", action="store_true", help="bake the raw motion, unfiltered")
    p.add_argument("--filter", choices=("adaptive", "lowpass"), default="adaptive",
                   help="smoothing: the paper's adaptive filter (default; closest to the truth "
                        "in bench.smoothing_bench) or a zero-phase 6 Hz low-pass on every parameter")
    p.add_argument("--action", metavar="NAME", help="name of the baked action (default: the take's)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    from ..smd_handcap.io.formats.commands import add_take_arguments
    add_take_arguments(p)                      # --format, --intrinsics ... (as the core's track)
    return p


def take_name(take_dir: str) -> str:
    return Path(str(take_dir).rstrip("/\\")).name


def per_take(pattern: str, take_dir: str) -> str:
    """An --export/--npz name for one take: {take} replaced by the take's folder name."""
    return pattern.replace("{take}", take_name(take_dir))


def _outputs_ok(args) -> None:
    if len(args.take) > 1:
        for o in list(args.export) + ([args.npz] if args.npz else []):
            if "{take}" not in o:
                raise JobError(f"{o}: {len(args.take)} takes would write it over each other: "
                               "put {take} in the name")
        if args.action:
            raise JobError("--action names one action: with several takes each is named after its take")
    if args.save and "{take}" in args.save:
        raise JobError(f"--save {args.save}: one .blend holds every take's action; no {{take}}")
    if args.result and len(args.result) != len(args.take):
        raise JobError(f"{len(args.result)} --result for {len(args.take)} takes: give one per take")
    outs = ([args.save] if args.save else []) + [
        per_take(o, t) for t in args.take for o in list(args.export) + ([args.npz] if args.npz else [])]
    if not outs:
        raise JobError("nothing to write: give --save OUT.blend and/or --export OUT.fbx|.bvh|.glb")
    from .export import FORMATS
    if args.save and not args.save.lower().endswith(".blend"):
        raise JobError(f"--save {args.save}: must end in .blend")
    for e in args.export:
        if Path(e).suffix.lower() not in FORMATS:
            raise JobError(f"--export {e}: unknown format (use {', '.join(FORMATS)})")
    seen = {}
    rig = Path(args.rig).resolve() if args.rig else None
    for o in outs:
        path = Path(o).resolve()
        parent = path.parent
        if not parent.is_dir():
            raise JobError(f"{o}: folder {parent} not found")
        if path.is_dir():
            raise JobError(f"{o}: is a folder; give a file name")
        if rig is not None and path == rig:
            raise JobError(f"{o}: is the source rig --rig {args.rig}; it is never overwritten")
        if path in seen:
            raise JobError(f"{o}: given twice ({seen[path]} and {o})")
        seen[path] = o
        if path.exists() and not args.force:
            raise JobError(f"{o}: exists (use --force to replace it)")
    if args.rig and not Path(args.rig).is_file():
        raise JobError(f"--rig {args.rig}: file not found")
    for r in args.result:
        if not Path(r).is_file():
            raise JobError(f"--result {r}: file not found")
    if args.performer and not Path(args.performer).is_file():
        raise JobError(f"--performer {args.performer}: file not found")
    if not 0.0 <= args.max_lost <= 100.0:
        raise JobError(f"--max-lost {args.max_lost:g}: must be a percentage, 0 to 100")
    if args.tolerance < 0:
        raise JobError(f"--tolerance {args.tolerance:g}: must be >= 0 mm")
    for t in args.take:
        if not Path(t).exists():
            raise JobError(f"{t}: take not found")
    names = [take_name(t) for t in args.take]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise JobError(f"two takes named {sorted(dup)[0]!r}: their results and actions would clash")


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
    generated = [a for a in arms if "rig_id" in a.data]      # a Rigify rig beside its metarig
    if len(generated) == 1:
        return generated[0]
    if not arms:
        raise JobError("the --rig file has no armature in its scene")
    raise JobError(f"the --rig file has {len(arms)} armatures ({', '.join(a.name for a in arms[:4])}): "
                   f"choose one with --rig-object")


_SPACES = {"auto": "AUTO", "parent": "RELATIVE", "relative": "RELATIVE", "world": "WORLD",
           "fingers-only": "NONE", "none": "NONE"}


def wrist_space(args) -> tuple[str, str]:
    """(rig wrist mode, reference name) from --fingers-only, --wrist-space and --wrist."""
    if args.fingers_only:
        return "NONE", ""
    space = args.wrist_space
    if space is None:
        return args.wrist.upper(), ""
    if space.lower() in _SPACES:
        return _SPACES[space.lower()], ""
    return "REFERENCE", space


def _use_rig(context, arm, args) -> str:
    """Choose `arm` as the scene's rig with the mode, wrist and performer asked; returns the
    resolved mode ('MODEL' or 'RETARGET')."""
    from . import rig, rig_control, rig_read
    props = arm.smd_handcap_rig
    props.mode = args.mode.upper()
    props.wrist, props.wrist_reference = wrist_space(args)
    if args.performer:
        props.performer = str(Path(args.performer).resolve())
    try:
        mode = rig_control.resolve_mode(arm)
        if mode == "MODEL" and not rig.get_mapping(arm):
            rig.set_mapping(arm, rig_read.auto_map(arm))
        elif mode == "RETARGET":
            rig_control.check_driven(arm, rig_control.retarget_mapping(arm, None).values())
    except Exception as exc:
        raise JobError(f"rig {arm.name!r}: {exc}") from None
    context.scene.smd_handcap_rig = arm
    return mode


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


class _Staged:
    """All outputs of a run, all or nothing: each is written under a temporary name in its
    own folder, and they are renamed together once every one is complete (any failure
    removes the temporary files and leaves what was there before)."""

    def __init__(self):
        self.items: list[tuple[Path, Path]] = []

    def temp(self, final: Path) -> Path:
        tmp = final.with_name(f".{final.stem}.part{os.getpid()}{final.suffix}")
        self.items.append((tmp, final))
        return tmp

    def commit(self) -> list[str]:
        for tmp, final in self.items:
            if not tmp.is_file():
                raise JobError(f"{final}: was not written")
        for tmp, final in self.items:
            os.replace(tmp, final)
        done = [str(final) for _, final in self.items]
        self.items = []
        return done

    def discard(self) -> None:
        for tmp, _ in self.items:
            if tmp.exists():
                tmp.unlink()
        self.items = []


def job(args, log) -> dict:
    """Run the job for parsed `args`; returns a summary dict. Raises JobError."""
    from ..smd_handcap.io.take import TakeError
    from .export import ExportError, export_rig
    from .solve import result_to_npz
    from .take_import import import_take

    _outputs_ok(args)
    if args.forward and args.both_ways:
        raise JobError("--forward and --both-ways: choose one (both ways is the default)")
    if args.result and (args.frames or args.iterations or args.init or args.forward or args.both_ways):
        raise JobError("--result bakes a solved take: --frames, --iterations, --init, "
                       "--forward and --both-ways are for solving")
    t_start = time.perf_counter()
    if args.rig:
        res = bpy.ops.wm.open_mainfile(filepath=str(Path(args.rig).resolve()), load_ui=False)
        if res != {'FINISHED'}:
            raise JobError(f"--rig {args.rig}: could not open")
    else:
        _new_file(bpy.context)
    context = bpy.context
    arm = None
    notes: list[str] = []
    totals = {"frames": 0, "lost": 0, "solver": 0.0}
    actions = []
    staged = _Staged()
    t_setup = t_solve = time.perf_counter()
    try:
        from ..smd_handcap.io.formats.commands import options_from_args
        fmt, options = options_from_args(args)
        for i, take_dir in enumerate(args.take):
            try:
                take, camera, _preview = import_take(context, take_dir, frame_start=args.start_frame,
                                                     format=fmt, options=options)
            except TakeError as exc:
                raise JobError(str(exc)) from None
            if arm is None:
                arm = _pick_rig(context, args.rig_object) if args.rig else \
                    armature_from_builtin(context, args.side)
                mode = _use_rig(context, arm, args)
                t_setup = time.perf_counter()
            result, secs = _take_result(context, args, i, take, camera, arm, mode, log, notes)
            totals["solver"] += secs
            n, lost = len(result["frames"]), int(result["lost"].sum())
            if 100.0 * lost > args.max_lost * n:
                raise JobError(f"{take_name(take_dir)}: {lost} of {n} frames lost "
                               f"({100.0 * lost / n:.0f} % > --max-lost {args.max_lost:g} %); nothing written")
            t_solve = time.perf_counter()
            action = _bake_take(context, args, arm, result, take_dir, notes)
            actions.append(action)
            totals["frames"] += n
            totals["lost"] += lost
            if args.npz:
                result_to_npz(result, staged.temp(Path(per_take(args.npz, take_dir)).resolve()))
            for e in args.export:
                try:
                    export_rig(context, arm, staged.temp(Path(per_take(e, take_dir)).resolve()))
                except ExportError as exc:
                    raise JobError(str(exc)) from None
            if i < len(args.take) - 1:
                _set_aside(arm, action)             # the next take plays alone
        t_bake = time.perf_counter()
        if args.save:
            _save_blend(staged.temp(Path(args.save).resolve()))
        written = staged.commit()
    finally:
        staged.discard()
    t_end = time.perf_counter()
    return {"frames": totals["frames"], "lost": totals["lost"],
            "action": ", ".join(a.name for a in actions), "written": written,
            "mode": actions[-1].get("smd_handcap_mode", mode) if actions else None,
            "seconds": {"total": t_end - t_start, "setup": t_setup - t_start,
                        "solve": t_solve - t_setup, "solver": totals["solver"],
                        "bake": t_bake - t_solve, "write": t_end - t_bake},
            "notes": notes}


def _take_result(context, args, i, take, camera, arm, mode, log, notes):
    """(the take's result on `arm`, solver seconds): read from --result, or solved."""
    from ..smd_handcap.io.result_record import make_record, result_from_npz
    from ..smd_handcap.io.results import ResultError
    from . import preferences
    from .solve import SolveError, get_result, solve_all, store_record
    from .take_import import camera_to_world
    scene = context.scene
    take_dir = args.take[i]
    if args.result:
        path = args.result[i]
        try:
            result = result_from_npz(path, camera_to_world(camera), frame_offset=args.start_frame,
                                     take_path=scene.smd_handcap.take_path)
        except (ResultError, OSError) as exc:
            raise JobError(str(exc)) from None
        if result["frames"].max() - args.start_frame >= len(take):
            raise JobError(f"--result {path}: frames go up to {result['frames'].max() - args.start_frame} "
                           f"but the take {take_dir} has {len(take)}; is it this take's result?")
        store_record(arm, make_record(
            result["take"], result["frames"], result["params"], result["keypoints"],
            result["lost"], result["residual_mm"], result["seconds"], result["camera_world"],
            result["hand_scale"], args.start_frame, side=result["side"], mode="",
            model=result["model"]))
        result = get_result(arm)
        result["mode"] = None                   # tracked outside: bake as the rig asks
        return result, 0.0
    from .rig_control import BakeError, check_take_side
    try:
        check_take_side(arm, take_dir)             # before minutes of solving
    except BakeError as exc:
        raise JobError(str(exc)) from None
    if args.frames:
        try:
            a, _, b = args.frames.partition("-")
            lo, hi = int(a), int(b or a)
        except ValueError:
            raise JobError(f"--frames {args.frames}: expected A-B (take frames, 0-based)") from None
        scene.frame_start, scene.frame_end = args.start_frame + lo, args.start_frame + hi
    init = (args.init or ("pose" if args.rig and mode == "MODEL" else "auto")).upper()
    settings = preferences.tracker_settings(context, iterations=args.iterations)
    step = max(1, len(take) // 10)
    label = f"{take_name(take_dir)}: " if len(args.take) > 1 else ""

    def progress(done, total, frame):
        if not args.quiet and (done % step == 0 or done == total):
            log(f"{label}solved {done}/{total} frames")

    try:
        solved = solve_all(context, init, progress=progress, settings=settings,
                           both_ways=not args.forward)
    except SolveError as exc:
        raise JobError(str(exc)) from None
    notes += solved.notes
    return get_result(arm), float(sum(solved.secs))


def _bake_take(context, args, arm, result, take_dir, notes):
    from . import preferences
    from .bake import bake_result
    prefs = preferences.get(context)
    smooth = not args.no_smooth and (prefs.use_filter if prefs is not None else True)
    try:
        action = bake_result(context, arm, result, name=args.action or take_name(take_dir),
                             smooth=smooth, strength=prefs.filter_strength if prefs is not None else 0.5,
                             wrist=arm.smd_handcap_rig.wrist,
                             wrist_reference=arm.smd_handcap_rig.wrist_reference,
                             tolerance_mm=args.tolerance,
                             notes=notes,
                             smoothing="BUTTERWORTH" if args.filter == "lowpass" else "ADAPTIVE")
    except ValueError as exc:
        raise JobError(str(exc)) from None
    scene = context.scene
    scene.frame_start, scene.frame_end = int(result["frames"][0]), int(result["frames"][-1])
    scene.frame_set(scene.frame_start)
    return action


def _set_aside(arm, action) -> None:
    """After a take is exported: its NLA track muted (kept in the file), so the next take's
    capture plays alone; an assigned action stays in the file (the next replaces it)."""
    ad = arm.animation_data
    if ad is None:
        return
    for track in ad.nla_tracks:
        if any(st.action == action for st in track.strips):
            track.mute = True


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
