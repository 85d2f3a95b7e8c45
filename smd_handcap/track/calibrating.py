"""The hand's calibration while tracking: its size voted on over the first clear frames,
then each digit's length and (if asked) the palm's length, width and thickness, with what the
console is told of it. A mixin of `Tracker` (its state: model, pool, sampler, scale, shape,
digit lengths and the votes, made in `Tracker.__init__`); why each gate has its value:
docs/tuning.md, section 6.
"""
from __future__ import annotations

import numpy as np

from ..fit.calibration import DIGIT_LIMITS, SCALE_LIMITS, best_size, refine_digits
from ..fit.shape import SHAPE_LIMITS, palm_facing, refine_shape
from ..model import dofs, kinematics
from ..model.hand_model import HandModel
from ..model.shape import NAMES as SHAPE_NAMES
from ..model.shape import Shape
from . import init


class HandCalibration:
    """`Tracker`'s calibration methods (see the module's docstring)."""

    def use_hand(self, scale: float, shape: Shape, digit_scale: dict) -> None:
        """Track a hand of known proportions: size, palm shape and digit lengths set, none of
        them calibrated (`calibration` frames 0)."""
        self.settings = self.settings.without_calibration()
        self.scale = float(scale)
        self._scale_estimates = [self.scale]
        self.shape = shape
        self._set_digit_scale(dict(digit_scale))

    @property
    def calibrating(self) -> bool:
        """Still estimating the hand's size, its digits' lengths or its shape (`_sizing`,
        `_digit_sizing`, `_shape_sizing`)."""
        return not self._calibration_paused and (self._sizing or self._digit_sizing or self._shape_sizing)

    @property
    def _sizing(self) -> bool:
        """Fewer size votes than `size_frames`, unless the last `settled_votes` all lie
        within `settled_spread` of their median (a settled size need not be voted on further)."""
        votes, c = self._scale_estimates, self.settings.calibration
        if len(votes) >= c.size_frames:
            return False
        last = votes[-c.settled_votes:]
        return not (len(votes) >= 2 * c.settled_votes
                    and max(abs(v - float(np.median(votes))) for v in last) < c.settled_spread)

    @property
    def _shape_sizing(self) -> bool:
        """The size is known, fewer shape vote frames than `calibration.shape_frames`."""
        return (len(self._shape_estimates) < self.settings.calibration.shape_frames and bool(self._scale_estimates)
                and not self._proportions_kept)

    @property
    def _digit_sizing(self) -> bool:
        """The size is known, fewer digit votes than `calibration.digit_frames`."""
        return (len(self._digit_estimates) < self.settings.calibration.digit_frames and bool(self._scale_estimates)
                and not self._proportions_kept)

    def _calibrate(self, problem, p) -> np.ndarray:
        """Hand size: pose and size fitted together from the tracked pose (`fit_size`), then
        the sizes around that one compared with the pose fitted anew at each (`size_profile`);
        deterministic, on every visible model point and hand-pixel pairs (the stochastic
        45-point objective is too noisy to separate size from pose). Only a clearly tracked
        frame votes; the scale is the median of the votes. Then, with the size fixed and if
        asked for (`digit_frames`), each digit's length (`_digit_vote`): voted on alongside
        the size, at poses fitted with a hand of the wrong size, the lengths came out wrong.
        Returns p, its wrist moved if the size changed (`recentred`)."""
        c = self.settings.calibration
        if (self.frame - 1) % max(1, c.vote_every if self._sizing else c.digit_every):
            return p                   # (votes from every k-th frame: more varied poses, a k-th of the cost)
        vote_rms, keep_rms = (self.residual_gate(r, c.floor_ratio) for r in (c.vote_rms, c.keep_rms))
        fit = problem.fit_report(p)
        if self._sizing:
            self._size_looks.append(fit.rms)
        if not (fit.rms < vote_rms and fit.explained > c.vote_explained):
            if not self._sizing and self._shape_sizing:
                self._shape_looked(f"fit not clear (residual {fit.rms * 1000:.1f} mm, a vote needs under "
                                   f"{vote_rms * 1000:.1f} mm; {fit.explained:.0%} explained)")
            return p
        if not self._sizing:
            if fit.rms < keep_rms and fit.coverage > c.keep_coverage and fit.explained > c.keep_explained:
                if self._shape_sizing:
                    self._shape_vote(problem, p)
                if self._digit_sizing:
                    self._digit_vote(problem, p)
            elif self._shape_sizing:
                self._shape_looked(f"fit not clear (residual {fit.rms * 1000:.1f} mm, {fit.coverage:.0%} "
                                   f"on the hand, {fit.explained:.0%} explained)")
            return p
        s_new, p_new = best_size(problem, p, self.scale)
        problem.scale = s_new
        good = problem.fit_report(p_new)
        problem.scale = self.scale
        if good.rms < keep_rms and good.coverage > c.keep_coverage and good.explained > c.keep_explained:
            self._scale_estimates.append(float(np.clip(s_new, *SCALE_LIMITS)))
            old, self.scale = self.scale, float(np.median(self._scale_estimates))
            problem.scale = self.scale
            q = recentred(self.model, p, old, self.scale)
            self._moved += q[:3] - p[:3]
            p = q
        problem.update_visibility(p)       # its visibility and data pairs at the tracked pose again
        return p

    def _digit_vote(self, problem, p) -> None:
        """Each digit's length refined with the pose at p (`refine_digits`), kept for the
        digits straight enough and seen enough to show it (a finger curling away from the
        camera comes out short) and not stopped at a limit; a digit's
        length is the median of its votes once it has `digit_min_votes`. Only a hand whose
        palm faces the camera votes: seen from the back, fingers bending away show their
        tips at a grazing angle, and the lengths came out short; a frame that does not vote
        still counts."""
        s = self.settings
        if not init.palm_faces_camera(self.model, p):
            self._digit_estimates.append({})
            return
        est, _ = refine_digits(problem, p, self.digit_scale, self.base_model, self.base_pool, shape=self.shape)
        seen = problem.pool.digit_share @ problem.sampler.visible
        self._digit_estimates.append(est)
        for i, d in enumerate(dofs.DIGITS):
            flex = p[dofs.PARAM_INDEX[f"{d}_mcp_flex"]] + p[dofs.distal_flex(d)]
            if (flex < np.deg2rad(s.calibration.digit_max_flex) and seen[i] > s.calibration.digit_min_seen
                    and DIGIT_LIMITS[0] < est[d] < DIGIT_LIMITS[1]):
                self._digit_votes[d].append(est[d])
        new = {d: float(np.median(v)) if len(v) >= s.calibration.digit_min_votes else self.digit_scale[d]
               for d, v in self._digit_votes.items()}
        if new != self.digit_scale:
            self._set_digit_scale(new)

    def _shape_vote(self, problem, p) -> None:
        """Palm length, palm width and thickness refined with the pose at p (`refine_shape`),
        those this frame shows. Only with the palm towards the camera and the fingers
        straight on average (`digit_max_flex`): the built-in hand's votes came out 10 % wide
        from a grasp and 10 % thick from the back. Then the palm's length and width with the
        palm square enough to the camera (`shape_facing`) and enough of it in sight
        (`shape_palm_seen`), the thickness with the digits in sight (`digit_min_seen`), and
        not at a limit. A factor is the median of its votes once it has `shape_min_votes`
        (`_shape_value`)."""
        c = self.settings.calibration
        facing = palm_facing(self.model, p)
        visible = problem.sampler.visible
        palm_seen = float(visible[problem.pool.part == 0].mean())
        digits_seen = float((problem.pool.digit_share @ visible).mean())
        flex = np.rad2deg(np.mean([p[dofs.PARAM_INDEX[f"{d}_mcp_flex"]] + p[dofs.distal_flex(d)]
                                   for d in dofs.FINGERS]))
        frame_why = ("palm turned away" if not init.palm_faces_camera(self.model, p) else
                     f"fingers curled ({flex:.0f} deg)" if flex > c.digit_max_flex else None)
        palm_why = frame_why or (f"palm edge-on ({np.rad2deg(np.arccos(min(facing, 1.0))):.0f} deg from square)"
                                 if facing < c.shape_facing else
                                 f"palm hidden ({palm_seen:.0%} of it seen)" if palm_seen < c.shape_palm_seen
                                 else None)
        thick_why = frame_why or (f"digits hidden ({digits_seen:.0%} seen)" if digits_seen < c.digit_min_seen
                                  else None)
        why = {"palm_length": palm_why, "palm_width": palm_why, "thickness": thick_why}
        if palm_why and thick_why:
            self._shape_estimates.append(None)
        else:
            est, _ = refine_shape(problem, p, self.shape, self.digit_scale, self.base_model, self.base_pool,
                                  [k for k, n in enumerate(SHAPE_NAMES) if why[n] is None])
            self._shape_estimates.append(est)
            for name, value in zip(SHAPE_NAMES, est.as_array()):
                if why[name] is None and not SHAPE_LIMITS[0] < value < SHAPE_LIMITS[1]:   # (a wall, not a fit)
                    why[name] = f"at a limit ({value:.2f})"
                if why[name] is None:
                    self._shape_votes[name].append(float(value))
        for name in SHAPE_NAMES:
            if why[name] is not None:
                self._shape_skips[name].append(why[name])
        new = Shape(**{n: self._shape_value(n)[0] for n in SHAPE_NAMES})
        if new != self.shape:
            self.shape = new
            self._set_digit_scale(self.digit_scale)

    def _shape_looked(self, why: str) -> None:
        """A shape vote frame whose fit was not clear enough to refine on: it counts, no factor votes."""
        self._shape_estimates.append(None)
        for n in SHAPE_NAMES:
            self._shape_skips[n].append(why)

    def _shape_value(self, name: str) -> tuple[float, str]:
        """(factor, why): the median of the factor's votes once it has `shape_min_votes` and
        lies off 1 by more than `shape_noise` times its votes' own scatter (1.4826 × their
        median absolute deviation / √votes), else 1; why, a line for the report."""
        c = self.settings.calibration
        votes = np.array(self._shape_votes[name])
        if len(votes) < c.shape_min_votes:
            return 1.0, "too few votes"
        med = float(np.median(votes))
        noise = 1.4826 * float(np.median(np.abs(votes - med))) / np.sqrt(len(votes))
        if abs(med - 1.0) <= c.shape_noise * noise:
            return 1.0, f"median {med:.3f} within its votes' noise (±{noise:.3f})"
        return med, ""

    def _set_digit_scale(self, digit_scale: dict) -> None:
        """Use these digit lengths from now on: the model and its sample pool stretched."""
        self.digit_scale = digit_scale
        self.model = self.base_model.scaled(1.0, digit_scale, self.shape)
        self.pool = self.sampler.pool = self.base_pool.stretched(self.base_model, digit_scale, self.shape)

    def calibrated_model(self) -> HandModel:
        """The hand as calibrated so far: the given model resized by the voted hand size,
        reshaped by the voted palm length, width and thickness and stretched by the voted
        digit lengths. Tracking another take of the same person with
        it, calibration off (`calibration.size_frames=0`), starts from this hand: a take seen from
        the back, where the lengths cannot be voted on and the size comes out small, gets
        the ones a palm-facing take measured."""
        return self.base_model.scaled(self.scale, self.digit_scale, self.shape)

    def calibration_report(self) -> str:
        """What calibration found, or why it found nothing (one line per part, for the console)."""
        c = self.settings.calibration
        votes = self._scale_estimates
        if self._proportions_kept:
            size = f"hand size {self.scale:.3f} from the start pose's keypoints"
        elif self._size_given:
            size = f"hand size {self.scale:.3f} from the start pose's keypoints, fitted on its frame"
        elif c.size_frames == 0:
            size = f"hand size {self.scale:.3f} as given (calibration off)"
        elif votes:
            size = f"hand size {self.scale:.3f} from {len(votes)} frame votes"
        elif self._size_looks:
            gate = self.residual_gate(c.vote_rms, c.floor_ratio)
            size = (f"hand size not calibrated: no frame fitted well enough to vote (best residual "
                    f"{min(self._size_looks) * 1000:.1f} mm; a vote needs under {gate * 1000:.1f} mm and "
                    f"{c.vote_explained:.0%} of the hand explained)")
        else:
            size = "hand size not calibrated: no frame was tracked"
        return "; ".join([size, self._digit_report(), self._shape_report()])

    def _digit_report(self) -> str:
        c = self.settings.calibration
        if self._proportions_kept:
            lengths = ", ".join(f"{d} {self.digit_scale[d]:.3f}" for d in dofs.DIGITS)
            return f"digit lengths from the start pose's keypoints ({lengths})"
        if c.digit_frames == 0:
            return "digit lengths as given (calibration off)"
        counts = {d: len(v) for d, v in self._digit_votes.items()}
        if not any(counts.values()):
            looked = len(self._digit_estimates)
            why = self._size_pending() or (
                f"of the {looked} frames that fitted clearly after the size was fixed, none showed the palm "
                f"towards the camera with straight, visible digits" if looked else
                "no frame fitted clearly enough after the size was fixed")
            return f"digit lengths not calibrated: {why}"
        lengths = ", ".join(f"{d} {self.digit_scale[d]:.3f} ({counts[d]} votes)" for d in dofs.DIGITS)
        return f"digit lengths {lengths}"

    def _shape_report(self) -> str:
        """Each shape factor's value and votes, or why it was not calibrated: its votes
        against the ones needed and the commonest reason a frame did not vote."""
        c = self.settings.calibration
        if self._proportions_kept:
            return (f"palm length {self.shape.palm_length:.3f} and width {self.shape.palm_width:.3f} from the "
                    f"start pose's keypoints")
        if c.shape_frames == 0:
            return "palm and thickness as given (calibration off)"
        pending = self._size_pending()
        if pending:
            return f"palm and thickness not calibrated: {pending}"
        if not self._shape_estimates:
            return "palm and thickness not calibrated: no frame tracked after the size was fixed"
        parts = []
        for name in SHAPE_NAMES:
            votes, skips = self._shape_votes[name], self._shape_skips[name]
            label = name.replace("_", " ")
            if len(votes) >= c.shape_min_votes:
                note = self._shape_value(name)[1]
                parts.append(f"{label} {getattr(self.shape, name):.3f} ({len(votes)} votes"
                             + (f", {note})" if note else ")"))
                continue
            reasons = [w.split(" (")[0] for w in skips]
            common = max(set(reasons), key=reasons.count) if reasons else "too few frames"
            parts.append(f"{label}: {len(votes)} of {c.shape_min_votes} votes, {common} "
                         f"({reasons.count(common) if reasons else 0} of {len(self._shape_estimates)} frames)")
        return ", ".join(parts)

    def _size_pending(self) -> str | None:
        """Why the digits and the shape were not voted on because of the size (they are
        voted on once it is fixed: at poses fitted with a wrong size their votes came out
        wrong), or None once it is fixed."""
        c = self.settings.calibration
        if not self._scale_estimates:
            return "they follow the hand size"
        if self._sizing:
            return (f"they are voted on once the hand size is fixed, and it was still being voted on "
                    f"({len(self._scale_estimates)} of {c.size_frames} votes, or {2 * c.settled_votes} settled)")
        return None


def recentred(model: HandModel, p: np.ndarray, old_scale: float, new_scale: float) -> np.ndarray:
    """params (26,) p with the wrist moved so that the hand, resized from `old_scale` to
    `new_scale` (about the wrist, as everywhere), keeps its keypoints' centroid in place.
    The data fixes the middle of the hand, not its wrist: shrunk about a wrist fitted at the
    old size, the whole hand sat low for frames."""
    if new_scale == old_scale:
        return p
    out = np.array(p, float)
    out[:3] += (old_scale - new_scale) * (kinematics.keypoints(model, p) - p[:3]).mean(0)
    return out
