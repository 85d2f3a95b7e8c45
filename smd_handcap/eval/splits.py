"""The evaluation's two splits of other-world takes: tune on one, report on the other.

A take is a `TakeSpec`: a scene (synth/scenes.py), a hand (one of the WebXR glTF hands or a
varied hand drawn from a shape seed, synth/varied.py), a motion, and a seed for the scene's
props and the sensor's draws. The splits share none of them but the scenes: the tuning
split has the right WebXR hand, shape seeds 1-3 and takes.py's motions (the benchmark's,
the tracker was tuned on them); the report split has the left WebXR hand, shape seeds
11-13, the motions of eval_motions.py and seeds from 100. `check_disjoint` says so.
`more_tuning_specs` gives further takes of the tuning split's world (its hands and motions,
other pairings, seeds from MORE_SEED0): one take per scene judges a change by one draw of
each scene's search, which any change reshuffles; forty judge it by the count.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..synth.eval_motions import EVAL_MOTIONS
from ..synth.scenes import SCENES
from ..synth.takes import MOTIONS

SPLITS = {
    "tuning": dict(hands=("webxr:right", "varied:1:right", "varied:2:left", "varied:3:right"),
                   motions=MOTIONS, seed0=0),
    "report": dict(hands=("webxr:left", "varied:11:right", "varied:12:right", "varied:13:left"),
                   motions=EVAL_MOTIONS, seed0=100),
}
QUICK_SCENES = ("desk_top", "body", "object")
MORE_SEED0 = 200        # the further tuning takes' seeds (the splits' are 0-9 and 100-109)


@dataclass(frozen=True)
class TakeSpec:
    split: str
    scene: str
    hand: str          # "webxr:right" | "webxr:left" | "varied:SHAPE_SEED:SIDE"
    motion: str
    seed: int
    frames: int = 30
    width: int = 320
    height: int = 240

    @property
    def name(self) -> str:
        return (f"{self.split}_{self.scene}_{self.hand.replace(':', '-')}_{self.motion}_s{self.seed}"
                f"_{self.frames}f_{self.width}x{self.height}")

    @property
    def side(self) -> str:
        return self.hand.rsplit(":", 1)[-1]

    @property
    def shape_seed(self) -> int | None:
        kind, *rest = self.hand.split(":")
        return int(rest[0]) if kind == "varied" else None


def split_specs(split: str, frames: int = 30, scenes=SCENES) -> list[TakeSpec]:
    """One take per scene of `split`, cycling through its hands and motions."""
    cfg = SPLITS[split]
    hands, motions = cfg["hands"], cfg["motions"]
    return [TakeSpec(split, scene, hands[i % len(hands)], motions[i % len(motions)], cfg["seed0"] + i, frames)
            for i, scene in enumerate(scenes)]


def more_tuning_specs(count: int = 40, frames: int = 8, scenes=SCENES) -> list[TakeSpec]:
    """`count` further takes of the tuning split's hands and motions, scenes in turn, each
    round of the scenes with the hands shifted one on (over 40 takes each scene meets every
    hand, and two of the motions), the motions stepped by 7; seeds MORE_SEED0 on."""
    cfg = SPLITS["tuning"]
    hands, motions = cfg["hands"], cfg["motions"]
    return [TakeSpec("tuning", scenes[k % len(scenes)], hands[(k // len(scenes) + k) % len(hands)],
                     motions[(7 * k + 1) % len(motions)], MORE_SEED0 + k, frames) for k in range(count)]


def check_disjoint(a: list[TakeSpec], b: list[TakeSpec]) -> None:
    """Raise ValueError if two lists of takes share a seed, a motion or a hand shape."""
    for what in ("seed", "motion", "hand"):
        common = {getattr(s, what) for s in a} & {getattr(s, what) for s in b}
        if common:
            raise ValueError(f"splits share {what}(s) {sorted(map(str, common))}")
