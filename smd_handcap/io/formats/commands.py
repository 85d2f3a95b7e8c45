"""The take options on every command line that accepts a take, and `info` / `convert`.

    python -m smd_handcap info PATH [--json]
    python -m smd_handcap convert PATH OUT_TAKE [--overwrite]

`add_take_arguments(parser)` adds --format, --intrinsics, --depth-scale, --fps and
--confidence (used by `track`, `info`, `convert` and the Blender side's CLI);
`options_from_args(args)` turns them into (format, TakeOptions).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from ..take import DEPTH_DIR, TakeError, write_take
from . import FORMATS, PRESETS, TakeOptions, describe


def _positive(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return v


def add_take_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("take format (detected from the file or folder unless given)")
    g.add_argument("--format", choices=FORMATS, help="read the take as this format")
    g.add_argument("--intrinsics", metavar="FX,FY,CX,CY|PRESET|FILE.json",
                   help="the depth camera's intrinsics, for formats without them (TUM, image folders, "
                        f"stacks) or to override the file's; presets: {', '.join(PRESETS)}")
    g.add_argument("--depth-scale", type=_positive, metavar="M",
                   help="metres per stored depth unit of integer depth (default: the format's)")
    g.add_argument("--fps", type=_positive, help="frame rate (default: the recording's)")
    g.add_argument("--confidence", type=int, choices=(0, 1, 2), default=1,
                   help="keep pixels of at least this confidence (Record3D, Stray Scanner: 0 low, "
                        "1 medium, 2 high; default 1)")


def options_from_args(args) -> tuple[str | None, TakeOptions]:
    return getattr(args, "format", None), TakeOptions(
        intrinsics=getattr(args, "intrinsics", None), depth_scale=getattr(args, "depth_scale", None),
        fps=getattr(args, "fps", None), confidence=getattr(args, "confidence", 1))


def add_commands(sub) -> None:
    i = sub.add_parser("info", help="what a take is: format, frames, size, fps, intrinsics, depth range",
                       description="Describe a take in any supported format.")
    i.add_argument("take", metavar="PATH")
    i.add_argument("--json", action="store_true", help="one JSON object")
    i.add_argument("--max-frames", type=int, metavar="N",
                   help="depth range over the first N frames only (default: every frame)")
    add_take_arguments(i)
    c = sub.add_parser("convert", help="write a take in any format as the exchange folder",
                       description="Convert a take to the exchange format (intrinsics.json + depth/*.png), "
                                   "streaming. Lost frames are written as empty (all-zero) frames.")
    c.add_argument("take", metavar="PATH")
    c.add_argument("out", metavar="OUT_TAKE")
    c.add_argument("--overwrite", action="store_true", help="replace the frames of an existing OUT_TAKE")
    c.add_argument("--quiet", action="store_true")
    add_take_arguments(c)


def cmd_info(args) -> int:
    from ..take import Take
    fmt, opts = options_from_args(args)
    take = Take.open(args.take, fmt, opts)
    d = describe(take, args.max_frames)
    if args.json:
        keys = ("format", "frames", "width", "height", "fps", "fx", "fy", "cx", "cy", "depth_min_m", "depth_max_m")
        out = {k: d[k] for k in keys}
        out.update({k: d[k] for k in d if k not in keys})
        print(json.dumps(out))
        return 0
    rng = ("no depth in the frames read" if d["depth_min_m"] is None
           else f"{d['depth_min_m']:.3f}-{d['depth_max_m']:.3f} m over {d['frames_read'] - d['frames_lost']} frame(s)")
    unreadable = f" ({d['frames_lost']} unreadable)" if d["frames_lost"] else ""
    print(f"{d['path']}\n  format      {d['format']}\n  frames      {d['frames']}{unreadable}\n"
          f"  size        {d['width']}x{d['height']}\n  fps         {d['fps']:g}\n"
          f"  intrinsics  fx {d['fx']:.3f}  fy {d['fy']:.3f}  cx {d['cx']:.3f}  cy {d['cy']:.3f} (depth pixels)\n"
          f"  depth unit  {d['depth_unit_m']:g} m\n  depth range {rng}")
    return 0


def cmd_convert(args) -> int:
    import numpy as np

    from ..take import Take
    fmt, opts = options_from_args(args)
    take = Take.open(args.take, fmt, opts)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise TakeError(f"{out}: exists and is not a folder")
    if (out / DEPTH_DIR).is_dir() and any((out / DEPTH_DIR).iterdir()) and not args.overwrite:
        raise TakeError(f"{out}: already holds a take (--overwrite replaces it)")
    lost = []
    intr = take.intrinsics
    zero = np.zeros(intr.shape, np.float32)
    # millimetre PNGs keep 1 mm; finer units (L515's 0.25 mm) keep theirs
    unit = min(0.001, float(getattr(take, "depth_unit", intr.depth_scale)))
    from dataclasses import replace
    intr = replace(intr, depth_scale=unit)

    def depths():
        for fr in take.frames():
            if fr.depth is None:
                lost.append((fr.index, fr.error))
                yield zero
            else:
                yield fr.depth
    write_take(out, intr, depths(), overwrite=args.overwrite)
    if not args.quiet:
        print(f"wrote {len(take)} frames ({intr.width}x{intr.height}, {take.format}) to {out}"
              + (f"; {len(lost)} unreadable frame(s) written empty" if lost else ""))
        for i, err in lost[:5]:
            print(f"  frame {i}: {err}", file=sys.stderr)
    return 0
