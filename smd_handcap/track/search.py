"""The search for the hand on a frame with no track to follow: the places it may be
(`init.estimates`, the part classifier's palm), on each the blob hypotheses solved for the
palm alone, the best of each side solved in full and settled on its own segmentation, the
places compared by fit over the share the classifier calls hand. A mixin of `Tracker` (its
solves, segmentation, optimiser and settings); after a loss the last good pose is tried first.
Why each step is there: docs/tuning.md, section 5.
"""
from __future__ import annotations

import numpy as np

from ..depth.observation import make_observation
from ..fit.sampling import posed_pool
from ..model import dofs
from . import init

PALM_ONLY = np.arange(dofs.N_PARAMS) < 6       # the palm's 6 parameters (rotation, translation)


class HandSearch:
    """`Tracker`'s search methods (see the module's docstring)."""

    def _initialise(self, depth):
        """`_search` with the search's objective (`init.background_front`) in its solves."""
        searching, self._searching = self._searching, True
        try:
            return self._search(depth)
        finally:
            self._searching = searching

    def _search(self, depth):
        """From the start pose if one was given, else from the depth blob: each hypothesis
        solved for the palm alone, the best with the palm and the best with the back to the
        camera solved in full (and, while the fit is doubtful, `init.retries` more), the best
        fit then settled on its own segmentation (`init.settle`)."""
        if self._start is not None:
            return self._start_frame(depth)
        if self._last_good is not None:
            # the hand is usually still near where the track was lost: if a solve from there
            # fits well, that is the answer (blob hypotheses start from an open hand at the
            # blob's centre, and a forearm-sized blob can fit one well too). Tried: the last
            # pose as it was, with its digits curled and open.
            best = None
            self._calibration_paused = True
            for p0 in init.recovery_hypotheses(self._last_good) if self.settings.init.recover_fingers \
                    else [self._last_good]:
                self.opt.reset()
                p, iters, problem = self._solve(depth, p0, self.settings.init.iterations)
                if problem is None:
                    break
                fit = problem.fit_report(p)
                if best is None or fit.badness < best[0].badness:
                    best = (fit, p, iters, problem)
            self._calibration_paused = False
            if best is not None and not self._is_lost(best[0]):
                self._last_good = None
                return best[1], best[2], best[3]
        # the likeliest place first; if its fit is doubtful, the others too (a far end of the
        # arm, another surface) that the part classifier calls hand (any patch of a body, a
        # box, fits a flat hand somehow), the best kept by fit over that share
        s = self.settings.init
        best, total = None, 0
        for k, est in enumerate(self._places(depth)):
            share = init.hand_share(self._part_probs(depth, est.mask), est.mask) if s.regions > 1 else 1.0
            if k > 0 and share < s.other_share:
                continue
            got = self._initialise_on(depth, est)
            if got is None:
                continue
            total += got[2]
            # a clear fit on the likeliest place is the hand, if the classifier says so too
            # (a sleeve's or a box's end fits a hand clearly enough)
            if k == 0 and not self._is_doubtful(got[0]) and share >= s.hand_share:
                return got[1], total, got[3]
            score = _place_badness(got[0], share)
            if best is None or score < best[0]:
                best = (score, got)
        if best is None:
            return None, 0, None
        return best[1][1], total, best[1][3]

    def _places(self, depth):
        """Yields the search's places (`init.estimates`), the likeliest first; while
        `init.regions` > 1, the part classifier's palm on the likeliest place's region second
        (`init.estimate_from_parts`), asked for only if the first did not end the search."""
        length = self.hand_length * self.scale
        for k, est in enumerate(init.estimates(depth, self.intr, length, self.settings.init.regions)):
            yield est
            if k == 0 and self.settings.init.regions > 1 and est.region is not None:
                parts = init.estimate_from_parts(depth, self.intr, length, self._part_probs(depth), est.region)
                if parts is not None:
                    yield parts

    def _place_score(self, depth, p, problem, fit=None) -> float:
        """Lower is likelier the hand: the fit's badness at p (`fit`, its FitReport if made
        already) over the share of its segmentation's pixels the part classifier calls hand
        (`init.hand_share`)."""
        mask = self._mask_of(problem.obs)
        share = init.hand_share(self._part_probs(depth, mask), mask)
        return _place_badness(problem.fit_report(p) if fit is None else fit, share)

    def _part_probs(self, depth, mask=None) -> np.ndarray:
        """`init.part_probs` of this frame, made once per frame; with `mask` (H,W) bool, its
        pixels not classified yet added (`init.classify_more`)."""
        if self._parts is None or self._parts[0] is not depth:
            self._parts = (depth, init.part_probs(depth, self.intr))
        if mask is not None:
            init.classify_more(depth, self.intr, self._parts[1], mask)
        return self._parts[1]

    @staticmethod
    def _mask_of(obs) -> np.ndarray:
        """(H,W) bool: an observation's hand pixels in the full frame."""
        h, w = obs.valid.shape
        full = np.zeros((obs.intr.height, obs.intr.width), bool)
        full[obs.y0:obs.y0 + h, obs.x0:obs.x0 + w] = obs.valid
        return full

    def _share_on(self, obs, p) -> float:
        """Share (0-1) of the model's surface samples at p that project onto `obs`'s hand pixels."""
        points = posed_pool(self.model, p, self.pool, self.scale)[0]
        uv = np.rint(self.intr.project(points)).astype(int) - [obs.x0, obs.y0]
        h, w = obs.valid.shape
        ok = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        return float(np.mean(obs.valid[uv[ok, 1], uv[ok, 0]])) * ok.mean() if ok.any() else 0.0

    def _initialise_on(self, depth, est):
        """(fit, params, iterations, problem) of the blob search on one
        region's estimate (`init.hypotheses`), or None if no hypothesis could be solved."""
        # every hypothesis gets a short solve at the current scale; the best one a long one
        self._calibration_paused = True
        # the blob's own mask: a wrong hypothesis must not cut the hand at its wrist
        obs = make_observation(depth, est.mask, self.intr)
        scored = []
        for p0 in init.hypotheses(self.model, est, self.scale, self.settings.init.closed):
            self.opt.reset()
            # the palm alone first: fingers that start open stay open until the palm sits
            p, iters, problem = self._solve(depth, p0, self.settings.init.iterations // 2, obs,
                                            active=PALM_ONLY)
            if problem is None:
                continue
            scored.append((problem.fit_report(p).badness, p))
        if not scored:
            self._calibration_paused = False
            return None
        # the best with the palm towards the camera and the best with its back towards it
        # get a long solve (hand size still fixed: a pose that is not yet right would
        # shrink the hand), the better one is kept. Palm-only fits with open fingers do not
        # tell the two sides apart (a half-closed hand fits either way): the fingers do.
        scored.sort(key=lambda t: t[0])
        finalists = [next((sp for sp in scored if init.palm_faces_camera(self.model, sp[1]) == side), None)
                     for side in (True, False)]
        finalists = [f for f in finalists if f is not None]
        # a long solve from open fingers is chaotic: while the best fit is still doubtful,
        # the next hypotheses by palm-only fit get their long solve too
        extra = [sp for sp in scored if not any(sp is f for f in finalists)][:self.settings.init.retries]
        best, long_solves = None, 0
        for _, p0 in finalists + extra:
            if long_solves >= len(finalists) and not self._is_doubtful(best[0]):
                break
            self.opt.reset()
            p, iters, problem = self._solve(depth, p0, 2 * self.settings.init.iterations, obs)
            long_solves += 1
            fit = problem.fit_report(p)
            if best is None or fit.badness < best[0].badness:
                best = (fit, p, problem)
        total = (len(scored) * (self.settings.init.iterations // 2)
                 + 2 * long_solves * self.settings.init.iterations)
        fit, p, problem = best
        # then settled on its own segmentation, cut at its wrist: the blob's keeps the forearm,
        # which pulls the hand up the arm; kept if it fits the blob better
        q, own = p, None
        for _ in range(self.settings.init.settle):
            self.opt.reset()
            q, iters, settled = self._solve(depth, q, self.settings.init.iterations, near=True, within_reach=True)
            total += iters
            if settled is None:
                break
            own = settled
        self._calibration_paused = False
        if own is not None and problem.fit_report(q).badness < fit.badness:
            return own.fit_report(q), q, total, own
        return fit, p, total, problem


def _place_badness(fit, share: float) -> float:
    """A place's fit (FitReport) judged with the share of it the classifier calls hand: its
    badness over that share (lower is likelier the hand; a share near 0 counts as 0.05)."""
    return fit.badness / max(share, 0.05)


