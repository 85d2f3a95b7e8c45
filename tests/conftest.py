"""Shared test set-up: markers by folder, the bpy fixtures and the project's test assets.

Blender reads BLENDER_USER_RESOURCES when bpy is first imported, so it is pointed at a
throw-away folder here, before any test module can import bpy: tests never touch the
developer's own Blender preferences or extensions.
"""
import os
import tempfile
from pathlib import Path

os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="smd_handcap_bl_"))

import pytest  # noqa: E402

ASSETS = Path(__file__).resolve().parent / "assets"
WEBXR_HANDS = ASSETS / "webxr-generic-hand"        # MIT, see its LICENSE.md


class _CheckoutRootAsFolder:
    """The checkout's root holds the add-on's __init__.py (Blender's package), not tests: collect
    it as a plain folder, so pytest never imports that __init__.py on its own, which fails where
    the checkout's folder name is no Python identifier (a worktree such as `wt-formats`).
    Registered as a plugin, not a hook of this conftest: the root is collected above tests/."""

    @pytest.hookimpl(tryfirst=True)
    def pytest_collect_directory(self, path, parent):
        if Path(path).resolve() == ROOT:
            return pytest.Dir.from_parent(parent, path=Path(path))
        return None


ROOT = Path(__file__).resolve().parents[1]


def pytest_configure(config):
    if not config.pluginmanager.has_plugin("smd_handcap_root_as_folder"):
        config.pluginmanager.register(_CheckoutRootAsFolder(), "smd_handcap_root_as_folder")


def pytest_collection_modifyitems(config, items):
    """Everything under tests/blender/ needs the bpy wheel: marked `blender`."""
    blender = Path(__file__).resolve().parent / "blender"
    for item in items:
        if blender in Path(str(item.fspath)).resolve().parents:
            item.add_marker(pytest.mark.blender)


@pytest.fixture(scope="session")
def ext():
    """The extension enabled from this checkout inside the bpy wheel; returns its package
    (e.g. `ext.operators`, `ext.smd_handcap`)."""
    import bpy  # noqa: F401  (first: addon_utils is importable only once bpy is)

    from tests import blender_env
    return blender_env.enable_from_checkout()


@pytest.fixture()
def scene(ext):
    """An empty scene for one test (objects, actions and data blocks of earlier tests removed)."""
    from tests import blender_env
    return blender_env.fresh_scene()


@pytest.fixture()
def webxr_hand(scene):
    """`load(side)`: import the WebXR generic hand ('left' | 'right', a real third-party glTF
    rig copied into tests/assets/) into the test's scene; returns its armature object."""
    import bpy

    def load(side: str):
        bpy.ops.import_scene.gltf(filepath=str(WEBXR_HANDS / f"{side}.glb"))
        return next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    return load
