"""The ONE place in the core that imports bpy (lazily, inside functions): the bridge from the
core's command line to the Blender side, for pipelines that have the bpy wheel but no Blender.

    python -m smd_handcap bake TAKE --save OUT.blend [--export OUT.fbx]
        -> bpy_bridge.run_bake(argv) -> operators.headless.run(argv)

`enable_from_checkout()` links this checkout into a private extension repository as
`smd_handcap` (so the add-on is imported as `bl_ext.smd_dev.smd_handcap` with its relative
imports, exactly like an installed extension) and enables it. When no Blender user folder is
set, a throw-away one is used (BLENDER_USER_RESOURCES), so a pipeline never changes the
user's own Blender preferences or extensions. Nothing else in smd_handcap/ may import bpy.
"""
from __future__ import annotations

import importlib
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]       # the checkout (the extension's root)
REPO_MODULE = "smd_dev"
ADDON = f"bl_ext.{REPO_MODULE}.smd_handcap"


def _raise(exc):
    raise exc


def _isolate_user_resources() -> None:
    # Must happen before bpy is first imported: Blender reads it at start-up.
    if "bpy" not in sys.modules:
        os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="smd_handcap_bl_"))


def enabled_addon():
    """The module of an already enabled smd_handcap extension (any repository), or None."""
    import bpy
    for name in bpy.context.preferences.addons.keys():
        if name.startswith("bl_ext.") and name.endswith(".smd_handcap"):
            return importlib.import_module(name)
    return None


def enable_from_checkout():
    """Enable the extension from this checkout inside bpy; returns its root package."""
    _isolate_user_resources()
    import bpy
    addon_utils = importlib.import_module("addon_utils")   # importable only once bpy is

    if ADDON not in bpy.context.preferences.addons:
        repo_dir = Path(tempfile.mkdtemp(prefix="smd_handcap_repo_"))
        (repo_dir / "smd_handcap").symlink_to(ROOT, target_is_directory=True)
        bpy.context.preferences.extensions.repos.new(
            name=REPO_MODULE, module=REPO_MODULE, custom_directory=str(repo_dir), source="USER")
        mod = addon_utils.enable(ADDON, default_set=True, handle_error=_raise)
        if mod is None:
            raise RuntimeError(f"could not enable {ADDON}")
    return importlib.import_module(ADDON)


def run_bake(argv: list[str], prog: str = "python -m smd_handcap bake") -> int:
    """`bake` sub-command of the core CLI: the Blender-side job through the bpy wheel."""
    try:
        _isolate_user_resources()
        import bpy  # noqa: F401
    except ImportError:
        print(f"{prog}: error: the bpy wheel is not installed (pip install bpy==5.0.1)",
              file=sys.stderr)
        return 1
    try:
        ext = enabled_addon() or enable_from_checkout()
    except Exception as exc:
        print(f"{prog}: error: cannot enable the extension: {exc}", file=sys.stderr)
        return 1
    headless = importlib.import_module(ext.__name__ + ".operators.headless")
    return headless.run(list(argv), prog=prog)


if __name__ == "__main__":
    sys.exit(run_bake(sys.argv[1:]))
