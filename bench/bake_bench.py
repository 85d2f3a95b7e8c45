"""Blender-side timings (bpy wheel): bake speed and a headless take end to end.

    .venv/bin/python -m bench.bake_bench            # both
    .venv/bin/python -m bench.bake_bench --bake     # bake of 1000 frames only (target < 1 s)
    .venv/bin/python -m bench.bake_bench --e2e --frames 300 --width 320 --height 240

1. Bake: 1000 frames of random params onto the built-in hand, every moving channel (the
   palm's location and rotation, every bone's rotation: 67 F-curves, 67k keys; no key
   reduction), through `bake_action`.
2. End to end: a synthetic take (smd_handcap.synth) imported, solved, baked and saved as
   .blend headless (operators/headless.job); prints the total time and the share spent
   outside the solver (import, rig reading, pose display, bake, save).
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from importlib import import_module
from pathlib import Path

os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="smd_handcap_bench_"))


def bench_bake(ext, frames: int = 1000) -> float:
    import bpy
    import numpy as np

    from smd_handcap.model import dofs
    from tests import blender_env

    blender_env.fresh_scene()
    arm = blender_env.builtin_hand()
    model = import_module(ext.__name__ + ".operators.rig_read").read_rig(arm)
    bake = import_module(ext.__name__ + ".operators.bake")
    rng = np.random.default_rng(0)
    lo = np.where(np.isfinite(dofs.LOWER), dofs.LOWER, -1.0)
    hi = np.where(np.isfinite(dofs.UPPER), dofs.UPPER, 1.0)
    params = rng.uniform(lo, hi, size=(frames, dofs.N_PARAMS))
    params[:, :3] = [0.0, 0.0, 0.6]
    t0 = time.perf_counter()
    action = bake.bake_action(arm, model, params, np.arange(1, frames + 1), "bench")
    seconds = time.perf_counter() - t0
    bag = action.layers[0].strips[0].channelbag(action.slots[0])
    keys = sum(len(fc.keyframe_points) for fc in bag.fcurves)
    print(f"bake: {frames} frames, {len(bag.fcurves)} F-curves, {keys} keys in {seconds:.3f} s "
          f"(target < 1 s)")
    bpy.data.actions.remove(action)
    return seconds


def bench_end_to_end(ext, frames: int, width: int, height: int) -> dict:
    from smd_handcap.synth import synth_take
    headless = import_module(ext.__name__ + ".operators.headless")
    with tempfile.TemporaryDirectory(prefix="smd_handcap_e2e_") as tmp:
        take = Path(tmp) / "bench_take"
        t0 = time.perf_counter()
        synth_take(take, motion="grasp", frames=frames, width=width, height=height)
        print(f"e2e: synthesised {frames} frames {width}x{height} in {time.perf_counter() - t0:.1f} s "
              f"(not counted)")
        args = headless.make_parser("bench").parse_args(
            [str(take), "--save", str(Path(tmp) / "out.blend"), "--quiet"])
        summary = headless.job(args, log=print)
    s = summary["seconds"]
    outside = s["total"] - s["solver"]
    print(f"e2e: {summary['frames']} frames ({summary['lost']} lost) in {s['total']:.1f} s: "
          f"solver {s['solver']:.1f} s, outside the solver {outside:.1f} s "
          f"({100 * outside / s['total']:.1f} %: setup {s['setup']:.2f}, solve loop overhead "
          f"{s['solve'] - s['solver']:.2f}, bake {s['bake']:.2f}, save {s['write']:.2f})")
    return summary


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--bake", action="store_true", help="only the bake benchmark")
    parser.add_argument("--e2e", action="store_true", help="only the end-to-end benchmark")
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--height", type=int, default=240)
    args = parser.parse_args(argv)
    from smd_handcap import bpy_bridge
    ext = bpy_bridge.enable_from_checkout()
    both = not (args.bake or args.e2e)
    if args.bake or both:
        bench_bake(ext)
    if args.e2e or both:
        bench_end_to_end(ext, args.frames, args.width, args.height)


if __name__ == "__main__":
    main()
