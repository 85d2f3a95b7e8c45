"""Fixtures of the core tests (no bpy)."""
import pytest

from smd_handcap import synth
from smd_handcap.depth.camera import Intrinsics
from smd_handcap.model.default_hand import default_hand


@pytest.fixture(scope="module")
def frame():
    """(model, intrinsics, params (26,), depth (H,W) m): the built-in hand's first grasp
    pose rendered at 160x120, no forearm, no wall."""
    model = default_hand()
    intr = Intrinsics.default(160, 120)
    p = synth.motion_params("grasp", 1)[0]
    depth = synth.render_frame(model, p, intr, forearm=False, wall_z=None)
    return model, intr, p, depth
