"""The energy terms beside the data term, one per file, one interface (`base.Term`), summed
by `DepthProblem` in this order (the order of their floating-point sums)."""
from .base import Term
from .collision import CollisionTerm
from .crossing import CrossingTerm
from .prior import PriorTerm
from .start_hold import StartHoldTerm
from .thumb_hold import ThumbHoldTerm

__all__ = ["CollisionTerm", "CrossingTerm", "PriorTerm", "StartHoldTerm", "Term", "ThumbHoldTerm",
           "make_terms"]


def make_terms(settings, model) -> list[Term]:
    """The terms of `settings` (ObjectiveSettings) for `model`, in summation order (a start
    frame's `StartHoldTerm` follows them, `DepthProblem(start_keypoints=)`)."""
    return [PriorTerm(settings.prior, settings.synergy, settings.hidden_gain),
            CrossingTerm(settings.crossing),
            CollisionTerm(settings.collision, model),
            ThumbHoldTerm(settings.thumb_hold)]
