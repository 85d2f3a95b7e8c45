"""`blender -b -c smd_handcap track|bake TAKE ...`: the command-line entry (bpy.utils.register_cli_command).

Sub-commands: `track` and `bake` (operators/headless.py: import, solve or read --result,
bake, save, export; `bake` is `track`'s job under the core CLI's name). `--help`
prints the usage and returns 0; argparse's SystemExit becomes the return code, so Blender
exits with it.
"""
from __future__ import annotations

import sys

import bpy

COMMAND = "smd_handcap"
USAGE = f"""usage: blender -b -c {COMMAND} track|bake TAKE [--rig FILE.blend] [--result RES.npz] [--save OUT.blend]
           [--export OUT.fbx|.bvh|.glb] [--force]

Markerless hand motion capture from depth takes.

sub-commands:
  track     solve a take, bake it onto a rig, save / export ({COMMAND} track --help for options)
  bake      the same; with --result RES.npz it bakes a solved result without solving again
"""

_handle = None


def execute(argv) -> int:
    argv = list(argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(USAGE, end="")
        return 0 if argv else 2
    if argv[0] not in ("track", "bake"):
        print(USAGE, end="", file=sys.stderr)
        print(f"{COMMAND}: error: unknown sub-command {argv[0]!r} (expected: track or bake)",
              file=sys.stderr)
        return 2
    from . import headless
    try:
        return headless.run(argv[1:], prog=f"blender -c {COMMAND} {argv[0]}")
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else 1


classes = ()


def register_extra():
    global _handle
    if _handle is None:
        _handle = bpy.utils.register_cli_command(COMMAND, execute)


def unregister_extra():
    global _handle
    if _handle is not None:
        bpy.utils.unregister_cli_command(_handle)
        _handle = None
