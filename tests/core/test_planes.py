"""Large planes taken out of the depth (depth/planes.py): a desk under the hand is found and
removed, the hand on it is kept, and a hand on a desk is tracked instead of the desk."""
import numpy as np
import pytest

from smd_handcap import synth
from smd_handcap.depth.camera import Intrinsics
from smd_handcap.depth.planes import find_plane, remove_plane
from smd_handcap.model.default_hand import default_hand
from smd_handcap.synth import raster

INTR = Intrinsics.default(160, 120)


def _hand_on_a_desk():
    model = default_hand()
    p = synth.motion_params("tap", 1)[0]
    hand = synth.render_frame(model, p, INTR, forearm=True, wall_z=None)
    # a desk tilted 30° to the view, just under the hand's deepest point
    normal = np.array([0.0, -np.sin(np.pi / 6), -np.cos(np.pi / 6)])
    point = np.array([0.0, 0.0, hand[hand > 0].max() + 0.005])
    return hand, raster.composite(hand, raster.render_plane(INTR, point, normal)), normal


def test_the_desk_is_found_and_taken_out_and_the_hand_kept():
    hand, depth, normal = _hand_on_a_desk()
    plane = find_plane(depth, INTR, np.random.default_rng(0))
    assert plane is not None and abs(plane[0] @ normal) > 0.999
    out = remove_plane(depth, INTR, plane)
    desk = (depth > 0) & (hand == 0)
    assert np.count_nonzero(out[desk]) < 0.01 * desk.sum()           # the desk is gone
    assert np.count_nonzero(out[hand > 0]) > 0.9 * np.count_nonzero(hand)   # the hand is not


def test_no_plane_where_none_holds_a_share_of_the_pixels():
    hand, _, _ = _hand_on_a_desk()
    rng = np.random.default_rng(1)
    noise = np.where(hand > 0, hand, 0).astype(np.float32)
    noise[hand == 0] = rng.uniform(0.5, 2.0, np.count_nonzero(hand == 0))   # no surface at all
    assert find_plane(noise, INTR, np.random.default_rng(0), min_share=0.2) is None


@pytest.mark.slow
def test_a_hand_on_a_desk_is_tracked_not_the_desk(tmp_path):
    """The evaluation's top-down desk scene (another hand, lying on the desk): with the desk
    in the depth every frame was lost on it (without plane removal: 3 of 3 lost)."""
    from pathlib import Path

    from smd_handcap.eval.splits import split_specs
    from smd_handcap.io.take import Take
    from smd_handcap.synth.scene_takes import write_eval_take
    from smd_handcap.track.session import track_take
    spec = split_specs("tuning", frames=3, scenes=("desk_top",))[0]
    assets = Path(__file__).resolve().parents[1] / "assets" / "webxr-generic-hand"
    path = write_eval_take(tmp_path / "desk", spec, assets)
    gt = np.load(path / "gt.npz")["keypoints"]
    res = list(track_take(Take.open(path), default_hand(spec.side)))
    assert not any(r.lost for r in res), [r.error for r in res]
    err = np.stack([np.linalg.norm(r.keypoints - k, axis=1).mean() for r, k in zip(res, gt)])
    assert err.max() < 0.02, err
