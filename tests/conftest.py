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
