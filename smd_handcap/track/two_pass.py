"""A recorded take solved both ways: forward, then backward from the forward pass's last
pose with the hand it calibrated, and the two poses of each frame averaged.

Where the depth hardly shows a joint (fingers curling away behind the back of the hand, a
thumb out of sight) the tracker follows it late: the priors and the motion prediction hold
the pose while the data pulls weakly. Run backward through time it is late the other way,
so the mean of the two passes is nearer the truth than either; where one pass fits
clearly worse, the other is kept. It is not causal: for takes already recorded (the
default for them: the CLI's `track`, the Blender solve), not for live tracking
(`track --forward`, the forward pass alone).

The forward pass gets half the frame's iteration budget (`per_pass_settings`), the backward
pass BACKWARD_SHARE of that (`backward_settings`, 16 + 8 by default): two short passes fit
better than one long one, and the backward pass, started from the forward pass's last pose
with the hand it calibrated, needs fewer still. Shorter forward passes lose fast hands
(docs/tuning.md).

The backward pass uses the forward pass's calibrated hand (`Tracker.calibrated_model`)
with calibration off, so both passes' parameters describe the same hand and average
directly: joint angles and palm translation as numbers, the palm rotation as rotations
(its Euler angles then unwrapped next to the forward pass's, so curves stay continuous).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from ..bake.rotations import angle_between
from ..model import dofs, kinematics
from .settings import FrameResult, TrackerSettings
from .tracker import LOST_KEYPOINTS, Tracker

BACKWARD_SHARE = 0.5        # the backward pass's iterations per frame, of the forward pass's


def per_pass_settings(settings: TrackerSettings | None = None) -> TrackerSettings:
    """The forward pass's settings of a take solved both ways: `settings` (default: the
    tracker's) with half its iterations per frame (rounded up); the backward pass's follow
    from them (`backward_settings`)."""
    settings = settings or TrackerSettings()
    return settings.changed(solve__iterations=max(1, (settings.solve.iterations + 1) // 2))


def backward_settings(forward: TrackerSettings) -> TrackerSettings:
    """The backward pass's settings: the forward pass's with calibration off (its hand is
    the forward pass's calibrated one) and BACKWARD_SHARE of its iterations (rounded up)."""
    return forward.changed(calibration__size_frames=0,
                           solve__iterations=max(1, math.ceil(BACKWARD_SHARE * forward.solve.iterations)))


CLEARLY_WORSE = 1.3    # a pass whose rms residual is this many times the other's gives way
FAR_APART = math.radians(45.0)   # palms turned further apart than this are two answers, not one


def backward_tracker(forward: Tracker, ahead: list[FrameResult], intrinsics) -> Tracker:
    """The tracker of the backward pass: `forward`'s calibrated hand, `backward_settings`,
    started at the last pose the forward pass did not lose (else from the depth alone)."""
    backward = Tracker(forward.calibrated_model(), intrinsics, backward_settings(forward.settings))
    backward._fits = list(forward._fits)                # the take's fit level (Tracker.fit_level)
    start = next((r.params for r in reversed(ahead) if not r.lost), None)
    if start is not None:
        backward.start(init_params=start)
    return backward


def combine(f: FrameResult, b: FrameResult, tracker: Tracker, keep_forward: bool = False) -> FrameResult:
    """One frame's forward and backward results as one: the mean pose, unless one pass fits
    clearly worse (`CLEARLY_WORSE`) or lost the frame, which then gives way to the other
    (a pass stuck in a wrong pose would drag the mean halfway there), or the two palms are
    turned more than `FAR_APART` from each other (two answers, the one with the lower rms
    residual kept: the mean of a palm towards the camera and one turned away is a hand
    edge-on, as on real SR305 230536 frame 4, 174° apart); keypoints from
    `tracker`'s calibrated hand at that pose. `keep_forward` (the frame a start pose was
    given on): the forward pose unless it was lost (the backward pass reaches that frame
    from another, and on frames far apart can arrive anywhere)."""
    if keep_forward and not f.lost:
        p = f.params
    elif f.lost or b.lost:
        p = (b if f.lost and not b.lost else f).params
    elif f.residual_mm > CLEARLY_WORSE * b.residual_mm:
        p = b.params
    elif b.residual_mm > CLEARLY_WORSE * f.residual_mm:
        p = f.params
    elif palm_turn(f.params, b.params) > FAR_APART:
        # (the mean of a palm towards the camera and one away from it is a hand edge-on)
        p = (b if b.residual_mm < f.residual_mm else f).params
    else:
        p = mean_pose(f.params, b.params)
    lost = bool(f.lost and b.lost)
    kept = [r for r in (f, b) if not r.lost] or [f, b]      # the residual of what was kept
    return FrameResult(params=p, keypoints=LOST_KEYPOINTS.copy() if lost else tracker.keypoints(p), lost=lost,
                       seconds=f.seconds + b.seconds, iterations=f.iterations + b.iterations,
                       residual_mm=float(np.mean([r.residual_mm for r in kept])), scale=tracker.scale,
                       error=f.error if f.lost and b.lost else None)


def palm_turn(p: np.ndarray, q: np.ndarray) -> float:
    """rad: the angle of the rotation between two poses' palms."""
    a, b = kinematics.palm_rotation(np.stack([p[dofs.ROTATION], q[dofs.ROTATION]]))
    return float(angle_between(a, b))


def mean_pose(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(26,) halfway between two poses: the palm rotations' mean rotation, Euler angles
    unwrapped to lie within π of p's; everything else the plain mean."""
    out = 0.5 * (p + q)
    rot = Rotation.from_matrix(kinematics.palm_rotation(np.stack([p[dofs.ROTATION], q[dofs.ROTATION]])))
    angles = kinematics.palm_euler(rot.mean().as_matrix())
    ref = p[dofs.ROTATION]
    out[dofs.ROTATION] = ref + (angles - ref + np.pi) % (2 * np.pi) - np.pi
    return dofs.constrain(out)
