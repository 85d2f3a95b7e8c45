"""The synthetic motions are poses a hand can take: the benchmark's ground truth must not
ask the tracker for a thumb through the palm or through curled fingers."""
import numpy as np
import pytest

from smd_handcap import synth
from smd_handcap.model import dofs, kinematics
from smd_handcap.model.collision import capsules_of
from smd_handcap.model.default_hand import default_hand


def _hands():
    base = default_hand()
    rng = np.random.default_rng(100)           # as bench/track_bench.py perturbs the digits
    return [base, base.scaled(0.9), base.scaled(1.1),
            base.scaled(1.0, {d: float(1 + rng.normal(0, 0.06)) for d in dofs.DIGITS})]


@pytest.mark.parametrize("motion", synth.MOTIONS)
def test_motion_keeps_the_thumb_out_of_palm_and_fingers(motion):
    params = synth.motion_params(motion, 90)
    for model in _hands():
        caps = capsules_of(model)
        worst = max(caps.penetration(kinematics.skinning_matrices(model, p))[0].max() for p in params)
        assert worst < 0, f"{motion}: thumb {worst * 1e3:.1f} mm into the hand"


def test_the_fist_closes():
    """Still a fist: fingers curled past 60° at the MCP, the thumb flexed."""
    p = synth.motion_params("grasp", 90)
    closed = p[np.argmax(p[:, dofs.PARAM_INDEX["index_mcp_flex"]])]
    assert all(closed[dofs.PARAM_INDEX[f"{f}_mcp_flex"]] > np.deg2rad(60) for f in dofs.FINGERS)
    assert closed[dofs.PARAM_INDEX["thumb_ip_flex"]] > np.deg2rad(20)
