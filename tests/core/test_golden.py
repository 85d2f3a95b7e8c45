"""Golden tracking: a few takes x tracker seeds solved as the CLI and the Blender solve do,
their params, keypoints and lost flags compared to the bit with what was recorded before the
structure refactor (tests/golden/tracking.npz). A change that means to move results records
them anew (`python -m tests.core.test_golden`) and says why in its commit. On one BLAS thread,
as the CLI runs and `make test` sets (another thread count rounds differently in the 6th
digit, and the results are compared to the bit).
"""
import os

if __name__ == "__main__":          # recording: one BLAS thread, set before NumPy is imported
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from smd_handcap import synth  # noqa: E402
from smd_handcap.io.take import Take  # noqa: E402
from smd_handcap.model.default_hand import default_hand  # noqa: E402
from smd_handcap.track.session import track_take, track_take_both_ways  # noqa: E402
from smd_handcap.track.settings import TrackerSettings  # noqa: E402

pytestmark = pytest.mark.slow      # tracks whole takes: left out by `make test-fast`

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "tracking.npz"
FRAMES = 20

# name: (motion, synth kwargs, tracker seed, both ways, start from the true first pose)
CASES = {
    "grasp_s0": ("grasp", {}, 0, True, False),
    "grasp_s1": ("grasp", {}, 1, True, False),
    "behind_0.9": ("behind", {"hand_scale": 0.9}, 0, True, False),
    "tap_1.1_forward": ("tap", {"hand_scale": 1.1, "digit_scale": {"index": 1.06, "little": 0.94}}, 2,
                        False, False),
    "fast_init_keypoints": ("fast", {}, 0, True, True),
}


def solve_case(root: Path, name: str) -> dict:
    motion, kw, seed, both, start = CASES[name]
    out = root / name
    synth.synth_take(out, motion, frames=FRAMES, width=320, height=240, seed=7, **kw)
    take = Take.open(out)
    settings = TrackerSettings().changed(seed=seed)
    init = {}
    if start:
        init = {"init_keypoints": np.load(out / "gt.npz")["keypoints"][0]}
    if both:
        results = track_take_both_ways(take, default_hand(), settings, **init)
    else:
        results = list(track_take(take, default_hand(), settings, **init))
    return {"params": np.stack([r.params for r in results]),
            "keypoints": np.stack([r.keypoints for r in results]),
            "lost": np.array([r.lost for r in results])}


@pytest.fixture(scope="module")
def golden():
    if os.environ.get("OPENBLAS_NUM_THREADS") != "1":
        pytest.fail("the golden results are one BLAS thread's: run `make test`, or set OPENBLAS_NUM_THREADS=1 "
                    "before Python starts (NumPy is loaded before any conftest runs)")
    if not GOLDEN.exists():
        pytest.fail(f"{GOLDEN} missing: record it with `python -m tests.core.test_golden`")
    return np.load(GOLDEN)


@pytest.mark.parametrize("name", sorted(CASES))
def test_tracking_is_identical_to_the_recorded_results(name, golden, tmp_path):
    got = solve_case(tmp_path, name)
    for key, value in got.items():
        want = golden[f"{name}/{key}"]
        assert value.shape == want.shape, key
        assert np.array_equal(value, want), (
            f"{name} {key}: max diff {np.nanmax(np.abs(value.astype(float) - want.astype(float)))}")


def record() -> None:
    import tempfile
    arrays = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in sorted(CASES):
            for key, value in solve_case(Path(tmp), name).items():
                arrays[f"{name}/{key}"] = value
            print(name, "lost", int(arrays[f"{name}/lost"].sum()))
    GOLDEN.parent.mkdir(exist_ok=True)
    np.savez_compressed(GOLDEN, **arrays)
    print("->", GOLDEN)


if __name__ == "__main__":
    record()
