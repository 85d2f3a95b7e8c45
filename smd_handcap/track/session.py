"""A take solved frame by frame, resumable: the one solve loop of the command line, the
bpy-wheel job and the Blender modal operator.

`TakeSolve.step()` solves the next frame: forward through the frames, then, both ways (the
default for a recorded take, two_pass.py), back from the forward pass's last pose, each
frame's result becoming the two passes' combination as the backward pass reaches it.
Stopping between steps keeps every frame solved so far (`results`): frames the backward
pass did not reach keep their forward result.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.hand_model import HandModel
from . import two_pass
from .settings import FrameResult, TrackerSettings
from .tracker import Tracker


@dataclass
class Step:
    """What one `TakeSolve.step()` did: the take frame `index`, the pass ('forward' |
    'backward') and that frame's result as it now stands (combined, going back)."""
    index: int
    direction: str
    result: FrameResult


class TakeSolve:
    """Solve the take frames `frames` (take indices, ascending; default all) with `model`.

    `settings`: the frame's budget as for one pass (default TrackerSettings()); both ways,
    the forward pass gets `two_pass.per_pass_settings` of it and the backward pass
    `two_pass.backward_settings`. `tracker`: a forward tracker made already (its settings
    are used as they are). A start pose for frame `init_frame` (a take index; default the
    first solved): `init_params (26,)` or `init_keypoints (21,3)` m."""

    def __init__(self, take, model: HandModel | None = None, settings: TrackerSettings | None = None, *,
                 both_ways: bool = True, frames=None, tracker: Tracker | None = None,
                 init_params=None, init_keypoints=None, init_frame: int | None = None):
        self.take = take
        self.both_ways = bool(both_ways)
        if tracker is None:
            settings = settings or TrackerSettings()
            tracker = Tracker(model, take.intrinsics,
                              two_pass.per_pass_settings(settings) if both_ways else settings)
        self.tracker = tracker                    # the forward pass's (holds the calibration)
        self.backward: Tracker | None = None
        self.frames = list(range(len(take)) if frames is None else frames)
        self._start = (init_params, init_keypoints)
        self._init_frame = self.frames[0] if init_frame is None and self.frames else init_frame
        self.ahead: list[FrameResult] = []        # forward results, in frame order
        self.behind: list[FrameResult] = []       # backward results, last frame first
        self.results: list[FrameResult] = []      # per solved frame, in frame order
        self._stream = None                       # the forward pass's frames, read ahead

    @property
    def total(self) -> int:
        """Steps to solve every frame (twice the frames both ways: each pass's)."""
        return len(self.frames) * (2 if self.both_ways else 1)

    @property
    def steps_done(self) -> int:
        return len(self.ahead) + len(self.behind)

    @property
    def finished(self) -> bool:
        return self.steps_done >= self.total

    @property
    def going_back(self) -> bool:
        return len(self.ahead) == len(self.frames) and self.both_ways

    @property
    def solved_frames(self) -> list[int]:
        """Take indices of `results` (in frame order)."""
        return self.frames[:len(self.results)]

    def _started_on(self, i: int) -> bool:
        """Whether take frame i is the one a start pose was given on."""
        return i == self._init_frame and any(x is not None for x in self._start)

    def _read(self, i: int):
        """(depth (H,W) m or None, error or None) of take frame i: going forward from the
        take's stream (which reads a few frames ahead), going back one at a time."""
        if len(self.ahead) < len(self.frames):
            if self._stream is None:
                contiguous = self.frames == list(range(i, i + len(self.frames) - len(self.ahead)))
                self._stream = self.take.frames(i, self.frames[-1] + 1) if contiguous else iter(())
            frame = next(self._stream, None)
            if frame is None or frame.index != i:
                self._stream = iter(())          # not a contiguous run: one at a time from here
                frame = next(self.take.frames(i, i + 1))
        else:
            frame = next(self.take.frames(i, i + 1))
        return frame.depth, frame.error

    def step(self) -> Step:
        """Solve the next frame (StopIteration once finished)."""
        if self.finished:
            raise StopIteration("every frame is solved")
        if len(self.ahead) < len(self.frames):
            i = self.frames[len(self.ahead)]
            if self._started_on(i):
                params, keypoints = self._start
                self.tracker.start(init_params=params, init_keypoints=keypoints)
            result = self.tracker.track(*self._read(i))
            self.ahead.append(result)
            self.results.append(result)
            return Step(i, "forward", result)
        if self.backward is None:
            self.backward = two_pass.backward_tracker(self.tracker, self.ahead, self.take.intrinsics)
        k = len(self.frames) - 1 - len(self.behind)
        i = self.frames[k]
        self.behind.append(self.backward.track(*self._read(i)))
        self.results[k] = two_pass.combine(self.ahead[k], self.behind[-1], self.tracker,
                                           keep_forward=self._started_on(i))
        return Step(i, "backward", self.results[k])

    def run(self, progress=None, should_stop=None) -> list[FrameResult]:
        """Step to the end (`progress(steps_done, total, step)` after each; `should_stop()`
        ends early); returns `results`."""
        while not self.finished:
            step = self.step()
            if progress is not None:
                progress(self.steps_done, self.total, step)
            if should_stop is not None and should_stop():
                break
        return self.results

    def keypoints(self) -> np.ndarray:
        """(F,21,3) m of the solved frames."""
        return np.stack([r.keypoints for r in self.results]) if self.results else np.zeros((0, 21, 3))


def run_tracker(tracker: Tracker, take, *, init_params=None, init_keypoints=None,
                init_frame: int = 0, progress=None, should_stop=None):
    """Track every frame of a `Take` forward with `tracker` (made for its intrinsics),
    streaming: yields one FrameResult per frame; the tracker holds the calibration afterwards
    (`Tracker.calibrated_model`). `progress(i, n, result)` is called after each frame;
    `should_stop()` ends early."""
    solve = TakeSolve(take, tracker=tracker, both_ways=False, init_params=init_params,
                      init_keypoints=init_keypoints, init_frame=init_frame)
    while not solve.finished:
        step = solve.step()
        if progress is not None:
            progress(step.index, len(take), step.result)
        yield step.result
        if should_stop is not None and should_stop():
            return


def track_take(take, model: HandModel, settings: TrackerSettings | None = None, **kw):
    """Track every frame of a `Take` forward, streaming (see `run_tracker`)."""
    return run_tracker(Tracker(model, take.intrinsics, settings), take, **kw)


def track_take_both_ways(take, model: HandModel, settings: TrackerSettings | None = None,
                         **kw) -> list[FrameResult]:
    """A `Take` solved both ways (`TakeSolve`, keywords `init_params`, `init_keypoints`,
    `init_frame`): one FrameResult per frame, in take order."""
    return TakeSolve(take, model, settings, both_ways=True, **kw).run()
