"""The start from a pose given as keypoints (`Tracker.start(init_keypoints=...)`), on its
frame: the pose solved with the built-in proportions at the keypoints' span size, that size
refitted on the frame, the keypoints' own proportions tried (fit/proportions.py), and the
frame solved again where the size was refitted. Each alternative is kept only if it fits
the frame better, is not lost and stays on the keypoints' hand; otherwise the track goes on
as if it had not been tried. Then, with the hand so chosen, the frame is solved once more
from the keypoints with its joints held near them (`objective.start_hold`,
fit/terms/start_hold.py), kept unless it comes out lost. A mixin of `Tracker` (its state:
model, pool, scale, shape, digit lengths, sampler and optimiser); why each rule is there:
docs/method.md, docs/tuning.md.
"""
from __future__ import annotations

import copy

import numpy as np

from ..fit.calibration import SCALE_LIMITS, best_size
from ..fit.proportions import JOINTS_MM, fit_proportions
from ..model import dofs, kinematics

START_KEPT = 0.02     # m: a start frame solved again is kept only if it ends this near the keypoints
RESOLVED_SIZE = 0.03  # a start size refitted by more than this share is solved again at the new size


class StartFromKeypoints:
    """`Tracker`'s start-frame methods (see the module's docstring)."""

    def _start_frame(self, depth):
        """(params, iterations, problem) on the frame a start pose was given for: solved from it,
        its size refitted (`_resize_given`), the keypoints' proportions tried
        (`_check_proportions`), where the size was refitted the frame solved again at it, and
        from keypoints the frame solved held near them (`_held_start`)."""
        p, self._start = self._start, None
        kp = self._start_keypoints
        self._last_good = p          # a given start that fits badly is recovered from, not
        p, iters, problem = self._solve(depth, p, self.settings.init.iterations, near=True)  # dropped
        fitted = span = self.scale
        if problem is not None and self._size_given:
            p, fitted = self._resize_given(problem, p)
        if problem is not None and self._proportions_given is not None:
            p, more, problem = self._check_proportions(depth, p, problem)
            iters += more
        if (problem is not None and not self._proportions_kept and fitted is not None
                and abs(fitted / span - 1.0) > RESOLVED_SIZE):
            # solved at the spans' size, the fingers curled into a hand too large (or
            # stretched out of one too small), and at that pose the size fitted may not
            # fit better: the frame solved again from the keypoints at that size
            p, more, problem, _ = self._try_start(depth, kp, p, problem, self.shape, self.digit_scale, fitted)
            iters += more
        if problem is not None and kp is not None and self.settings.objective.start_hold > 0:
            p, more, problem = self._held_start(depth, kp, p, problem)
            iters += more
        if problem is not None and kp is not None:
            p = self._kept_given(problem, p, kp)
        return p, iters, problem

    def _held_start(self, depth, kp, p, problem):
        """(params, iterations, problem): the start frame solved once more from keypoints `kp
        (21,3)` m at the hand chosen, each joint held within `objective.start_hold`'s slack of
        them (fit/terms/start_hold.py); kept unless it comes out lost. The solves before it
        follow the depth alone, and where the depth hardly shows a digit (a finger curled out
        of sight, a palm along the arm) their pose left the start's by 10-15 mm on frame 0;
        the choices between them (size, proportions) are made as before, on the depth's fit.
        The user's keypoints may be rough: within the slack the depth still decides. Not kept,
        the track goes on as if it had not been tried (the same sample draws and step sizes)."""
        draws = self._draws()
        self._held_keypoints = kp
        self._calibration_paused = True
        try:
            self.opt.reset()
            q, iters, theirs = self._solve(depth, self._pose_on(kp), self.settings.init.iterations, near=True)
        finally:
            self._held_keypoints = None
            self._calibration_paused = False
        fit = theirs.fit_report(q) if theirs is not None else None
        if fit is None or self._lost_reason(fit) is not None:
            self._draws_back(draws)
            return p, iters, problem
        theirs.last_fit = fit
        return q, iters, theirs

    def _kept_given(self, problem, p, kp):
        """The start frame's pose: the solved one p, unless it came out lost; then the pose
        fitted to the start keypoints `kp` (21,3) m at the hand's size, its frame not called
        lost (`start_note` says so), if that pose lies on the frame's surface (its model on
        hand pixels as a frame not lost has it, `lost.coverage`). The user placed the hand
        there: beside a held cylinder every solve from the true pose left it (26 mm, 30 % of
        the pixels explained: lost), and the frame had no pose at all. A solve that fits is
        kept however far it moved (a rough pose, an animator's, is there to be refined), and a
        start off the hand (a rig left where it was) is lost as before. Not for a start from
        params (the backward pass's, from the forward pass's last pose)."""
        # (the fit the tracker then judges the frame by: its last one, made at p if at all)
        problem.last_fit = solved = getattr(problem, "last_fit", None) or problem.fit_report(p)
        why = self._lost_reason(solved)
        if why is None:
            return p
        q = self._pose_on(kp)
        problem.update_visibility(q)
        fit = problem.fit_report(q)
        if fit.coverage < self.settings.lost.coverage:
            problem.update_visibility(p)
            return p
        problem.last_fit = fit
        self._start_trusted = True
        self.start_note = ("the start pose kept as given on its frame: the solve from it came out lost ("
                           + why.removeprefix("track lost: ") + ")")
        return q

    def _pose_on(self, kp: np.ndarray) -> np.ndarray:
        """(26,) the pose that puts the hand, at its current size, on keypoints `kp (21,3)` m."""
        return dofs.constrain(kinematics.fit_to_keypoints(self.model.scaled(self.scale), kp))

    def _proportions_from(self, kp: np.ndarray, scale: float):
        """`fit_proportions`' dict of start keypoints `kp (21,3)` m, fitted from size `scale`:
        the hand's proportions, to be tried on the start frame (`_check_proportions`); None
        where they are the model's own or no hand's joints (JOINTS_MM)."""
        found = fit_proportions(self.base_model, kp, scale)
        if found["mean_mm"] > JOINTS_MM:
            # no hand's joints: clicked by eye, a real take's gave a palm of 1.25 x 1.25 and
            # fingers so short that 20 % less of its hand was explained
            return None
        if found["shape"] == self.shape and all(abs(v - self.digit_scale[d]) < 1e-6
                                                for d, v in found["digit_scale"].items()):
            return None
        return found

    def _check_proportions(self, depth, p, problem):
        """(params, iterations, problem) on the start frame: the pose solved with the built-in
        proportions (p on `problem`) against the keypoints' own (`_proportions_from`), solved
        from the same keypoints (`_try_start`); kept, the size, digit and shape calibration is
        off (their fit to all 21 joints is the hand's)."""
        found, self._proportions_given = self._proportions_given, None
        p, iters, problem, taken = self._try_start(depth, self._start_keypoints, p, problem, found["shape"],
                                                   found["digit_scale"], found["scale"])
        self._proportions_kept = taken
        return p, iters, problem

    def _try_start(self, depth, kp, p, problem, shape, digit_scale, scale):
        """(params, iterations, problem, taken): the start frame solved again from keypoints
        `kp (21,3)` m with the hand of `shape`, `digit_scale` and `scale`, taken if it fits
        better than p on `problem`, is not lost and ends within START_KEPT of the keypoints;
        else the hand and the track as before (the same sample draws and step sizes: the
        track goes on as if this solve had not been made)."""
        before = (self.model, self.pool, self.shape, dict(self.digit_scale), self.scale)
        draws = self._draws()
        self.shape = shape
        self._set_digit_scale(dict(digit_scale))
        self.scale = float(scale)
        self.opt.reset()
        q0 = self._pose_on(kp)
        self._calibration_paused = True           # (the frame votes once, on the pose kept)
        q, iters, theirs = self._solve(depth, q0, self.settings.init.iterations, near=True)
        self._calibration_paused = False
        # (a fit the tracker keeps, on the keypoints' hand: beside a held cylinder one was
        # called lost, and the search that followed found a mirrored hand 73 mm away)
        fit = theirs.fit_report(q) if theirs is not None else None
        if (fit is not None and self._lost_reason(fit) is None and fit.badness < problem.fit_report(p).badness
                and np.linalg.norm(self.keypoints(q) - kp, axis=1).mean() < START_KEPT):
            self._scale_estimates = [self.scale] * max(1, self.settings.calibration.size_frames)
            self._last_good = q0
            return q, iters, theirs, True
        self.model, self.pool, self.shape, self.digit_scale, self.scale = before
        self._draws_back(draws)
        return p, iters, problem, False

    def _draws(self):
        """The sampler's state and the optimiser as they are now (copies): a start-frame solve
        tried and not kept puts them back (`_draws_back`), so the track goes on with the same
        sample draws and step sizes as if it had not been tried."""
        return copy.deepcopy(self.sampler.__dict__), copy.deepcopy(self.opt)

    def _draws_back(self, draws) -> None:
        sampler, optimiser = draws
        self.sampler.__dict__.update(sampler)
        self.sampler.pool, self.opt = self.pool, optimiser          # (the pool is the hand's, not a copy)

    def _resize_given(self, problem, p):
        """The size the start pose's keypoints gave, fitted with the pose on the first frame
        (`best_size`): keypoints placed by eye or by another hand's joints put
        the wrist elsewhere, and the size from their spans was 16 % too large on a real take
        (the frame then lost). Kept only if it fits the frame better; returns (the pose, the
        size fitted, None at a limit)."""
        s_new, p_new = best_size(problem, p, self.scale)
        before = problem.fit_report(p).badness
        at_limit = not SCALE_LIMITS[0] < s_new < SCALE_LIMITS[1]     # (a wall, not a fit: an
        problem.scale = s_new = float(np.clip(s_new, *SCALE_LIMITS))  #  object in the hand)
        after = problem.fit_report(p_new)
        if at_limit or after.badness >= before:
            problem.scale = self.scale
            problem.update_visibility(p)
            return p, None if at_limit else s_new
        self.scale = s_new
        self._scale_estimates = [s_new] * max(1, self.settings.calibration.size_frames)
        problem.last_fit = after
        problem.update_visibility(p_new)
        return p_new, s_new
