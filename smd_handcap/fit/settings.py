"""What the fit of one frame can be told: the sample sets (`SamplingSettings`) and the
objective (`ObjectiveSettings`). One line of why per field; the measurements behind the
values are in docs/tuning.md."""
from __future__ import annotations

from dataclasses import dataclass, replace


@dataclass
class SamplingSettings:
    points_per_phalanx: int = 2       # §3.4
    palm_points: int = 15             # §3.4
    stochastic: bool = True           # False: the deterministic sampling of §5.3
    pool_per_part: int = 60           # candidate surface points per phalanx (3x on the palm)


@dataclass
class ObjectiveSettings:
    robust: float | None = 0.02       # Huber threshold on residuals, m; None = least squares
    edge_px: float = 1.5              # no background pull within this many px of the silhouette
    coverage_px: float = 2.5          # a model point this near a hand pixel counts as on the hand
                                      #   (fit reports: sensors lose a hand's rim, 1-2 px)
    occlusion: float = 0.02           # m: a model point this far behind the observed surface is
                                      #   taken as hidden in the data, no pull (0: off)
    background_front: float | None = None  # m: a point off the silhouette this much nearer than
                                      #   the nearest depth is pulled back to it (None: r_z = 0, §3.2;
                                      #   the search sets it, init.background_front)
    data_points: int = 20             # data -> model pairs per visibility pass (0: off)
    data_weight: float = 1.0          # of the pairs against the model points
    prior: float = 2e-5               # neighbour-finger prior, m²/rad² (0: off)
    synergy: float = 3e-4             # distal-follows-proximal prior per digit, m²/rad² (0: off)
    hidden_gain: float = 30.0         # both priors this much stronger on a digit out of sight
    crossing: float = 1e-2            # adjacent fingers swung past each other, m²/rad² (0: off)
    collision: float = 30.0           # thumb into the palm or fingers, weight on ½ Σ pen² (0: off)
    thumb_hold: float = 1e-2          # a thumb out of sight held where last seen, m²/rad² (0: off)
    start_hold: float = 1.0           # a start frame's joints held near the keypoints given for it, per
    start_slack: float = 0.005        #   joint as a data point's weight, beyond this many m (0: off)
    visibility_every: int = 5         # §3.4: iterations between visibility passes
    jacobian_every: int = 2           # finger Jacobian blocks fresh every k-th evaluation (1 = eq. 9)

    @classmethod
    def paper(cls) -> "ObjectiveSettings":
        """The paper's pure objective (§3.2): least squares, model -> data only, no terms."""
        return replace(cls(), robust=None, edge_px=0.0, occlusion=0.0, background_front=None, data_points=0, prior=0.0,
                       synergy=0.0, crossing=0.0, collision=0.0, thumb_hold=0.0, start_hold=0.0,
                       jacobian_every=1)
