"""The tracking loop: frame to frame with a motion prediction, convergence test, lost-track
detection and re-initialisation. The hand's calibration over the first frames is a mixin
(calibrating.py), as are the search for the hand (search.py) and the start from keypoints
(start.py).

Per frame: predict (damped constant velocity), segment the hand around the prediction,
build the frame's observation, minimise with the chosen optimiser (SMD by default; its
adapted step sizes carry over from frame to frame), check the fit. A frame whose residual
or coverage is bad is marked lost and the next one starts from the depth blob again.
Its settings are in settings.py, why each has its value in docs/tuning.md.
"""
from __future__ import annotations

import copy
import time
from dataclasses import replace

import numpy as np

from .._solver import solver
from ..depth import segment
from ..depth.camera import Intrinsics
from ..depth.observation import make_observation
from ..depth.planes import find_plane, remove_plane
from ..fit.calibration import keypoint_scale
from ..fit.objective import DepthProblem
from ..fit.polish import polish
from ..fit.sampling import Sampler, make_pool, posed_pool
from ..fit.terms.thumb_hold import THUMB_HOLD_SEEN
from ..model import dofs, kinematics
from ..model.hand_model import HandModel
from ..model.shape import NAMES as SHAPE_NAMES
from ..model.shape import Shape
from . import init
from .calibrating import HandCalibration
from .search import PALM_ONLY, HandSearch
from .settings import FrameResult, TrackerSettings
from .start import StartFromKeypoints

__all__ = ["FrameResult", "Tracker", "TrackerSettings"]

# a lost frame has no keypoints (its params are the last pose tracked, for continuity)
LOST_KEYPOINTS = np.full((21, 3), np.nan)
# one unit per parameter for step sizes and convergence: 1 mm, 1°
PARAM_SCALE = np.where(dofs.IS_ANGLE, np.deg2rad(1.0), 0.001)


class Tracker(HandCalibration, HandSearch, StartFromKeypoints):
    def __init__(self, model: HandModel, intrinsics: Intrinsics, settings: TrackerSettings | None = None):
        self.base_model = model     # as given; `model` is it with the calibrated digit lengths
        self.model = model
        self.settings = s = settings or TrackerSettings()
        # large frames are tracked on every k-th pixel: 45 sample points need no more, and
        # segmentation and per-frame maps then cost the same at 640x480 as at 320x240
        self.stride = max(1, -(-intrinsics.width // s.segment.max_width))
        k = self.stride
        self.intr = replace(intrinsics, width=-(-intrinsics.width // k), height=-(-intrinsics.height // k),
                            fx=intrinsics.fx / k, fy=intrinsics.fy / k, cx=intrinsics.cx / k, cy=intrinsics.cy / k)
        self.pool = self.base_pool = make_pool(model, per_part=s.sampling.pool_per_part, seed=s.seed)
        self.sampler = Sampler(self.pool, model.n_bones, s.sampling.points_per_phalanx, s.sampling.palm_points,
                               s.sampling.stochastic, seed=s.seed)
        self.opt = self._make_optimiser()
        self.hand_length = float(np.linalg.norm(
            model.keypoint_rest[dofs.KEYPOINT_NAMES.index("middle_tip")] - model.wrist))
        self.scale = 1.0
        self._scale_estimates: list[float] = []
        self.digit_scale = {d: 1.0 for d in dofs.DIGITS}     # length factor per digit
        self._digit_estimates: list[dict] = []        # one per digit vote frame
        self._digit_votes = {d: [] for d in dofs.DIGITS}  # the kept ones, per digit
        self.shape = Shape()                          # palm length, width, thickness (model/shape.py)
        self._shape_estimates: list[Shape | None] = []    # one per shape vote frame (None: not refined)
        self._shape_votes = {n: [] for n in SHAPE_NAMES}  # the kept ones, per factor
        self._shape_skips = {n: [] for n in SHAPE_NAMES}  # why a frame's estimate was not kept
        self.params = None          # (26,) last good pose
        self.previous = None        # (26,) the pose before it
        self.frame = 0
        self._start = None
        self._calibration_paused = False
        self._searching = False     # inside `_initialise`: problems get the search's objective
        self._last_good = None      # (26,) the pose before the track was lost
        self._parts = None          # (depth, part probabilities) of the frame last classified
        self._thumb_pose = None     # (26,) the last tracked pose with the thumb in sight
        self._doubt = 0             # doubtful frames in a row (see _second_opinion)
        self._doubt_needed = self.settings.doubt.frames
        self._opinions_lost = 0     # second opinions lost in a row (each doubles the wait)
        self._fits: list[float] = []     # rms m of the frames that fit (`fit_level`)
        self._plane_rng = np.random.default_rng(s.seed)      # RANSAC's draws (depth/planes.py)
        self._size_looks: list[float] = []   # rms m of the frames looked at for a size vote
        self._size_given = False             # the size came with the start pose's keypoints
        self._proportions_given = None       # the start keypoints' proportions until tried on frame 0
        self._proportions_kept = False       # palm and digits from the start keypoints: not calibrated
        self._start_keypoints = None         # (21,3) m the start pose's keypoints, if it was given so
        self._held_keypoints = None          # (21,3) m: the solves' joints held near these (start.py)
        self._start_trusted = False          # the start frame's pose is the given one: not lost (start.py)
        self.start_note: str | None = None   # why the start pose was kept as given, if it was

    def _make_optimiser(self):
        s = self.settings
        scale = PARAM_SCALE
        # a bad sample set must not throw the hand off the data: steps capped (in PARAM_SCALE units)
        kw = dict(param_scale=scale, max_step=s.solve.max_step) if s.solve.optimiser in ("smd", "gd") \
            else dict(param_scale=scale)
        if s.solve.optimiser in ("smd",):
            kw.update(mu=s.solve.mu, lam=s.solve.lam, blowup=s.solve.blowup)
        if s.solve.optimiser == "apf":
            kw.update(seed=s.seed)
        kw.update(s.solve.optimiser_settings)
        return solver.make(s.solve.optimiser, **kw)

    # -- public ----------------------------------------------------------------------------
    def start(self, init_params: np.ndarray | None = None, init_keypoints: np.ndarray | None = None,
              scale: float | None = None) -> np.ndarray | None:
        """Start from a known pose (params, or 21 keypoints in camera space, m) instead of
        finding the hand automatically on the first frame; returns the pose (26,) the next
        frame is solved from (the keypoints' fit), or None. Keypoints also give the hand's
        proportions, tried on the first frame (`calibration.from_keypoints`)."""
        self._proportions_given = self._start_keypoints = None
        if init_keypoints is not None:
            kp = np.asarray(init_keypoints, float)
            if kp.shape != (21, 3) or not np.all(np.isfinite(kp)):
                raise ValueError("init keypoints must be 21 finite (x, y, z) points in metres")
            if scale is None:                 # hand size from the keypoints' wrist-to-MCP spans
                scale = keypoint_scale(self.model, kp)
                if self.settings.calibration.from_keypoints:
                    self._proportions_given = self._proportions_from(kp, scale)
            model = self.model.scaled(scale)
            init_params = kinematics.fit_to_keypoints(model, kp)
            self._start_keypoints = kp
        if scale is not None:
            self.scale = float(scale)
            self._scale_estimates = [self.scale] * max(1, self.settings.calibration.size_frames)
            self._size_given = init_keypoints is not None
        self._start = None if init_params is None else dofs.constrain(np.asarray(init_params, float))
        if self._start is not None:           # the given pose replaces whatever was tracked
            self.params = self.previous = None
        return None if self._start is None else self._start.copy()

    def track(self, depth: np.ndarray | None, error: str | None = None) -> FrameResult:
        """Track one frame (`depth (H,W)` m, 0 = no data; None for an unreadable frame)."""
        t0 = time.perf_counter()
        self.frame += 1
        self._moved = np.zeros(3)         # the wrist moved by a size change (_calibrate)
        if depth is not None:
            depth = self.working_depth(depth)
        if depth is None or not np.any(depth > 0):
            return self._lost(t0, error or "no depth in frame")
        if self.params is None:
            p, iters, problem = self._initialise(depth)
            if problem is not None and self.calibrating:
                p = self._calibrate(problem, p)       # the first size vote: the search's own pose
            if problem is not None and self.settings.solve.reset_steps_after_init:
                # tracking goes on from a pose near the optimum: step sizes from the
                # curvature there, not whatever the search from far away adapted to
                self._steps_from_curvature(problem, p)
        else:
            p, iters, problem = self._track_step(depth, self._predict())
            if problem is not None and self.settings.doubt.frames > 0:
                p, iters, problem = self._second_opinion(depth, p, iters, problem)
        if problem is None and self.params is not None and self.settings.lost.search_again:
            # nothing where the hand was predicted (it moved further than the hand's reach)
            p, _, _, problem, more = self._search_again(depth, p, None, "hand not found", None)
            iters += more
        if problem is None:
            return self._lost(t0, "hand not found")
        fit = getattr(problem, "last_fit", None) or problem.fit_report(p)
        why = self._lost_reason(fit)
        if self._start_trusted:                   # the start pose as given (`_kept_given`)
            why, self._start_trusted = None, False
        if why is not None and self.params is not None and self.settings.lost.search_again:
            p, fit, why, problem, more = self._search_again(depth, p, fit, why, problem)
            iters += more
        rms = fit.rms
        lost = why is not None
        if not lost and fit.coverage >= self.settings.doubt.coverage and fit.explained >= self.settings.doubt.explained:
            self._fits.append(rms)
        if lost:
            if self.params is not None:
                self._last_good = self.params               # a re-initialisation hypothesis
            self.previous = self.params = None          # next frame re-initialises
            self._thumb_pose = None
        else:
            if problem.thumb_seen >= THUMB_HOLD_SEEN:
                self._thumb_pose = np.array(p, float)
            # (the last pose moved with the resized hand: no velocity from a size change)
            self.previous = self.params + np.pad(self._moved, (0, dofs.N_PARAMS - 3)) \
                if self.params is not None else p
            self.params = p
        # (the skinning at p if the problem made it there: polish.py's last step)
        skinning = problem.skinning_at(p) if problem.model is self.model else None
        keypoints = LOST_KEYPOINTS.copy() if lost else self.keypoints(p, skinning)
        return FrameResult(params=p, keypoints=keypoints, lost=bool(lost),
                           seconds=time.perf_counter() - t0, iterations=iters,
                           residual_mm=rms * 1000, scale=self.scale, error=why)

    def working_depth(self, depth: np.ndarray) -> np.ndarray:
        """(h,w) m: a frame `depth (H,W)` m as the tracker works on it: every `stride`-th
        pixel, the large plane it shows taken out (`segment.plane_share`; one RANSAC draw)."""
        if self.stride > 1:
            # a copy, not a strided view: every per-frame map is then made from contiguous rows
            depth = np.ascontiguousarray(depth[::self.stride, ::self.stride])
        if self.settings.segment.plane_share > 0 and np.any(depth > 0):
            depth = self._without_planes(depth)
        return depth

    def pose_score(self, depth: np.ndarray, p: np.ndarray):
        """(score, FitReport) of pose p on `depth` (a `working_depth`) as the search compares
        its places: segmented around p, the fit's badness over the share of those pixels the
        part classifier calls hand (lower is likelier); (inf, None) if p segments nothing."""
        obs, _, _ = self._segment(depth, p)
        if obs is None:
            return np.inf, None
        problem = self._problem(obs)
        fit = problem.fit_report(p)
        return self._place_score(depth, p, problem, fit), fit

    def _search_again(self, depth, p, fit, why, problem):
        """A tracked frame that came out lost (the hand moved further than the prediction
        follows: real takes kept every 20th frame) searched for on the same frame as after a
        loss: the last pose with its digits as they were, curled and open, then the blob.
        (p, fit, why, problem, iterations): the search's if it is not lost; else the tracked
        frame kept (`_kept_as_best`) or as given."""
        last, previous = self.params, self.previous
        self._last_good, self.params, self.previous = last, None, None
        q, more, found = self._initialise(depth)
        if found is not None:
            fit2 = getattr(found, "last_fit", None) or found.fit_report(q)
            if self._lost_reason(fit2) is None:
                self._last_good = None
                return q, fit2, None, found, more
        self.params, self.previous = last, previous
        if self._kept_as_best(depth, p, fit, problem, q, found):
            self._last_good = None
            return p, fit, None, problem, more
        return p, fit, why, problem, more

    def _kept_as_best(self, depth, p, fit, problem, q, found) -> bool:
        """Whether a tracked pose p that the gates call lost is kept all the same: its model
        lies on the hand (`lost.coverage`) and the search's pose q on `found` is no likelier
        as places are compared (`lost.kept_if_best`). The gates' residual and explained share
        are fixed numbers; a pose that misses them while nothing on the frame fits better is
        the frame's best answer, and called lost it would carry no keypoints and send the next
        frame to a search from scratch."""
        s = self.settings.lost
        if not s.kept_if_best or problem is None or fit is None or fit.coverage < s.coverage:
            return False
        return found is None or self._place_score(depth, p, problem, fit) <= self._place_score(depth, q, found)

    def _without_planes(self, depth: np.ndarray) -> np.ndarray:
        """The frame with the large plane it shows (a desk under the hand, a wall behind it)
        taken out (depth/planes.py): the hand is then the nearest surface that is left."""
        s = self.settings.segment
        plane = find_plane(depth, self.intr, self._plane_rng, min_share=s.plane_share)
        return depth if plane is None else remove_plane(depth, self.intr, plane, s.plane_tol)

    def _second_opinion(self, depth, p, iters, problem):
        """A track that fits doubtfully frame after frame (a hand fitted back to front, a
        palm slid onto the forearm or lagging a turning fist, fingers left behind as they
        curl out of sight) is not lost by the thresholds, yet wrong: after `doubt.frames`
        such frames in a row the blob initialisation runs on this frame as well, and so do
        solves from the tracked pose with its palm turned (`doubt.turn`) and with its long
        fingers curled and open; the best replaces the tracked pose if it fits clearly better (all
        judged on the blob's own segmentation, which does not depend on the tracked pose).
        A second opinion that loses waits `doubt.cooldown` doubtful frames before the next,
        twice as long after each more lost in a row (`doubt.backoff` times), until a clear frame."""
        s = self.settings
        if self._is_doubtful(problem.last_fit):
            self._doubt += 1
        else:
            self._doubt = 0
            if self._opinions_lost:
                self._opinions_lost = 0
                self._doubt_needed = min(self._doubt_needed, s.doubt.cooldown)
        if self._doubt < self._doubt_needed:
            return p, iters, problem
        self._doubt = 0
        last_good, self._last_good = self._last_good, None     # blob hypotheses only
        optimiser = copy.deepcopy(self.opt)                    # its adapted step sizes
        q, more, blob = self._initialise(depth)
        self._last_good = last_good
        if blob is None:
            self.opt = optimiser
            return p, iters, problem
        if self._share_on(blob.obs, p) < 0.5:
            # the search found the hand elsewhere (another of init.hand_regions): the two
            # compared as the search compares its places, each on its own segmentation
            taken = self._place_score(depth, q, blob) < s.doubt.margin * self._place_score(depth, p, problem)
            return self._opinion_taken(taken, q, blob, p, problem, iters + more, optimiser)
        best = (blob.fit_report(q).badness, q, blob)
        # the long fingers curled / opened, the thumb left as tracked: a thumb curled out of
        # sight behind the palm costs nothing there, and once swapped in it stayed curled
        local = [init.closed(p, thumb=False), init.opened(p, thumb=False)]
        if s.doubt.turn > 0:
            local += init.turned_hypotheses(p, np.deg2rad(s.doubt.turn))
        self._calibration_paused = True
        for p0 in local:
            self.opt.reset()
            # each on its own segmentation (cut at its wrist): on the blob's, which keeps
            # the forearm, a solve from the true pose drifts 10 mm up the arm
            q2, it2, own = self._solve(depth, p0, s.init.iterations, near=True)
            more += it2
            score = blob.fit_report(q2).badness if own is not None else np.inf
            if score < best[0]:
                best = (score, q2, own)
        self._calibration_paused = False
        theirs, q, winner = best
        taken = theirs < s.doubt.margin * blob.fit_report(p).badness
        return self._opinion_taken(taken, q, winner, p, problem, iters + more, optimiser)

    def _opinion_taken(self, taken, q, winner, p, problem, iters, optimiser):
        """(params, iterations, problem) after a second opinion: its pose q on `winner` if
        `taken`, else the tracked p with the optimiser's step sizes as before it was asked;
        then the wait before the next (`doubt.frames`, or after a lost one `doubt.cooldown`,
        doubled for each lost before it in a row, `doubt.backoff` times at most)."""
        d = self.settings.doubt
        if taken:
            self._doubt_needed = d.frames
            self._opinions_lost = 0
            self._steps_from_curvature(winner, q)
            self.params = None                     # no velocity from the pose it replaces
            winner.last_fit = winner.fit_report(q)
            return q, iters, winner
        # a track that keeps winning is right and its doubt is the data's (a hand that is not
        # the model, a body behind it): the wait doubles with each opinion lost in a row
        self._doubt_needed = d.cooldown * 2 ** min(self._opinions_lost, d.backoff)
        self._opinions_lost += 1
        self.opt = optimiser                       # the track goes on as if never asked
        return p, iters, problem

    def _is_doubtful(self, fit) -> bool:
        d = self.settings.doubt
        return (fit.rms > self.residual_gate(d.residual_mm / 1000, d.residual_ratio)
                or fit.explained < d.explained or fit.coverage < d.coverage)

    def _is_lost(self, fit) -> bool:
        return self._lost_reason(fit) is not None

    def _lost_reason(self, fit) -> str | None:
        """Why `fit` (FitReport) is a lost track, or None."""
        s = self.settings.lost
        gate = self.residual_gate(s.residual_mm / 1000, s.residual_ratio)
        if fit.rms > gate:
            why = f"residual {fit.rms * 1000:.1f} mm over {gate * 1000:.1f} mm"
        elif fit.coverage < s.coverage:
            why = f"{fit.coverage:.0%} of the model on the hand (under {s.coverage:.0%})"
        elif fit.explained < s.explained:
            why = f"{fit.explained:.0%} of the hand explained (under {s.explained:.0%})"
        else:
            return None
        return (f"track lost: {why}; residual {fit.rms * 1000:.1f} mm, {fit.coverage:.0%} of the model "
                f"on the hand, {fit.explained:.0%} of the hand explained")

    @property
    def fit_level(self) -> float | None:
        """m: the take's own fit level, the median rms residual of its last frames that fit
        (`lost.floor_frames`; coverage and explained share as a clear track has them), at most
        `lost.floor_max`; None before `lost.floor_min_frames` such frames. A hand that is not the model (a
        real one) fits a few mm worse on every frame, right or wrong: the residual gates follow."""
        s = self.settings.lost
        fits = self._fits[-s.floor_frames:]
        # (a level of a few frames is theirs, not the take's: a hand started back to front
        # fits at 5-6 mm with 90 % coverage, and made its own gates within two frames)
        return min(float(np.median(fits)), s.floor_max) if len(fits) >= s.floor_min_frames else None

    def residual_gate(self, absolute: float, ratio: float) -> float:
        """m: a residual threshold, `absolute` m or `ratio` times the take's fit level."""
        level = self.fit_level
        return absolute if level is None else max(absolute, ratio * level)

    def keypoints(self, p: np.ndarray, skinning: np.ndarray | None = None) -> np.ndarray:
        """(21,3) keypoints at p for the calibrated hand size (`skinning` at p if known)."""
        kp = (kinematics.keypoints(self.model, p) if skinning is None
              else kinematics.keypoints_from_skinning(self.model, skinning))
        return p[:3] + self.scale * (kp - p[:3])

    # -- internals -------------------------------------------------------------------------
    def _lost(self, t0, why):
        p = self.params if self.params is not None else np.zeros(dofs.N_PARAMS)
        if self.params is not None:
            self._last_good = self.params       # an unreadable frame: resume from here
        self.previous = self.params = None
        return FrameResult(params=p.copy(), keypoints=LOST_KEYPOINTS.copy(), lost=True,
                           seconds=time.perf_counter() - t0, iterations=0,
                           residual_mm=float("nan"), scale=self.scale, error=why)

    def _predict(self) -> np.ndarray:
        if self.previous is None:
            return self.params
        s = self.settings
        gain = np.where(PALM_ONLY, s.motion.palm, s.motion.digits)
        return dofs.constrain(self.params + gain * (self.params - self.previous))

    def _segment(self, depth, p, reach=None):
        """(observation of the hand around pose p, the skinning matrices at p (B,3,4), the
        posed pool at p (`posed_pool`): the first visibility pass is at this pose too).
        `reach` (m): no pixel farther across the image from the posed model: for a pose
        fitted or predicted on this frame (tracking, the search's settling), where a box
        touching a fingertip is not hand; not for a pose from an earlier frame (a recovery
        from the last good pose), which would cut a hand that moved to what it reaches."""
        a = kinematics.skinning_matrices(self.model, p)              # once per pose
        posed = posed_pool(self.model, p, self.pool, self.scale, a)
        pts = posed[0]
        kp = self.keypoints(p, a)
        wrist = kp[0]
        forward = kp[dofs.KEYPOINT_NAMES.index("middle_mcp")] - wrist
        forward /= np.linalg.norm(forward)
        mask = segment.segment_predicted(depth, self.intr, pts, wrist, forward,
                                         wrist_margin=self.settings.segment.wrist_margin,
                                         reach=reach)
        return make_observation(depth, mask, self.intr), a, posed

    def _problem(self, obs):
        objective = self.settings.objective
        front = self.settings.init.background_front
        if self._searching and front is not None:
            # the search's solves start from open hands far from the data, where a digit that
            # overhangs the data folds towards the camera into the silhouette (r_z = 0 costs
            # nothing) and stays folded: they pull such points back in depth
            objective = replace(objective, background_front=front)
        return DepthProblem(self.model, self.pool, self.sampler, obs, objective, scale=self.scale,
                            seed=self.settings.seed + self.frame, hold_pose=self._thumb_pose,
                            start_keypoints=self._held_keypoints)

    def _convergence(self):
        """Stop rule for a stochastic objective: each step jitters with the sample set, so
        convergence is judged by the net drift of the pose over a window of iterations."""
        s = self.settings
        inv_scale = 1.0 / PARAM_SCALE
        history = []
        start = max(s.solve.min_iterations, s.solve.drift_window)

        def callback(iteration, p, value):
            history.append(p)
            # (the solver skips the callback on a step it takes back: count what is here)
            if iteration < start or s.solve.tol <= 0 or len(history) <= s.solve.drift_window:
                return False
            drift = p - history[-1 - s.solve.drift_window]
            drift *= inv_scale
            return float(np.max(np.abs(drift))) < s.solve.tol
        callback.history = history
        return callback

    def _steps_from_curvature(self, problem, p) -> None:
        """Fresh SMD step sizes a share of a Gauss-Newton step at p. Near the optimum the
        gradient is only sampling noise, and §5.1's "observe the gradient" warm-up would
        make the first steps far too long. (From a rough blob hypothesis, far away, the
        gradient warm-up is the better start and stays.)"""
        if hasattr(self.opt, "set_step_sizes"):
            diag = problem.gn_diagonal(p)
            self.opt.set_step_sizes(self.settings.solve.first_step / np.maximum(diag, 1e-12 * diag.max()))

    def _track_step(self, depth, p0):
        """Solve a tracking frame; if the fit ends clearly worse than the prediction (a bad
        sample set sent the adapted step sizes off), solve again from the prediction with
        fresh step sizes and keep the better fit."""
        p, iters, problem = self._solve(depth, p0, finish=True, within_reach=True)
        if problem is None:
            return p, iters, problem
        fit = problem.fit_report(p)
        s = self.settings.solve
        if fit.rms > s.recheck_rms or fit.explained < s.recheck_explained:   # only a doubtful fit
            before, after = problem.fit_report(p0).badness, fit.badness
            if after > max(s.recheck_worse * before, before + s.recheck_margin):
                self.opt.reset()
                p2, iters2, problem2 = self._solve(depth, p0, obs=problem.obs, finish=True)
                fit2 = problem2.fit_report(p2)
                if fit2.badness < after:
                    p, problem, fit = p2, problem2, fit2
                iters += iters2
        problem.last_fit = fit
        return p, iters, problem

    def _solve(self, depth, p0, iterations=None, obs=None, active=None, near=False, finish=False,
               within_reach=False):
        """(params, iterations, problem) of an SMD solve from p0 on this frame (`obs`: its
        observation if made already; `active`: the parameters solved, None all; `near`: step
        sizes fresh from the curvature at p0); `finish`: a tracking solve, whose pose the
        deterministic steps of polish.py finish (`solve.polish_steps`) before it votes on the
        size; `within_reach`: segmented within `segment.reach` of p0 (`_segment`)."""
        skinning = posed = None
        if obs is None:
            obs, skinning, posed = self._segment(depth, p0, self.settings.segment.reach if within_reach else None)
        if obs is None:
            return p0, 0, None
        problem = self._problem(obs)
        problem.active = active
        if near:
            self._steps_from_curvature(problem, p0)
        problem.update_visibility(p0, skinning, posed)
        stop = self._convergence()
        res = self.opt.minimize(problem, p0, max_iter=iterations or self.settings.solve.iterations, callback=stop)
        # iterate averaging (Polyak): the stochastic steps jitter around the optimum, their
        # mean over the last iterations is closer to it than the last iterate
        tail = stop.history[-self.settings.solve.average_last:] + [res.p]
        averaged = len(stop.history) >= 2 * self.settings.solve.average_last
        p = problem.constrain(np.mean(tail, axis=0)) if averaged else res.p
        if finish and self.settings.solve.polish_steps:
            p = polish(problem, p, self.settings.solve.polish_steps)
        if self.calibrating and active is None:
            p = self._calibrate(problem, p)
        return p, res.n_iter, problem
