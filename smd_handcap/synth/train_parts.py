"""Train the hand-part forest (depth/parts.py) on our own labelled scene renders.

    python -m smd_handcap.synth.train_parts                  # the shipped model (smd_handcap/data/)
    python -m smd_handcap.synth.train_parts --tiny --out X   # seconds: a smoke test

What it renders (never the evaluation's report split, eval/splits.py: no left WebXR hand, no
shape seeds 11-13, no eval_motions.py motion, no seed of its takes):
- hands: the built-in hand of both sides, the right WebXR hand, varied shapes 1-3 and
  `--shapes` more from seed 1000 on, both sides of each varied shape;
- poses: takes.py's MOTIONS at random frames, most with their digits varied (the thumb
  within its limits, the fingers spread, one curled alone), the palm turned at random (palm
  or back to the camera, wrist rolls, fingers up, down or sideways), 0.3-0.8 m away; the desk and ego
  scenes keep their own palm placement (scenes.scene_poses) turned and moved a little;
- all ten scenes (synth/scenes.py), the real-sensor artefacts (real_sensor.py) with their
  strengths drawn per frame, 320x240 and 640x480.
Per frame up to `--per-class` pixels of each part are drawn ('other' mostly within 0.15-0.3 m
of the hand, where it matters), then every class is cut to the rarest class's count (balanced).
Two options, off for the shipped model (docs/tuning.md: what they did on renders and on the
real takes): `--clutter-share`, that share of the other scenes' frames with 1-4 boxes or
cylinders beside the hand (a small thing at the hand's depth is what the forest calls
fingers); `--hard-frames`, a
second round: that many new frames' pixels the first forest labels wrongly join the samples
and the forest is trained again on all of them (hard examples, as a bootstrapped detector's).
OpenCV's random trees (cv2.ml.RTrees) are trained on the features; their nodes are read
from the saved model, and each leaf's class distribution is counted from the training
pixels that reach it (Shotton et al.: a distribution per leaf, not one vote).
Seeded: the same arguments give the same file. One thread (cv2.setNumThreads(1)).
"""
from __future__ import annotations

import argparse
import os
import re
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from ..depth.camera import Intrinsics
from ..depth.parts import DEFAULT_PATH, PARTS, Forest, features, random_offsets
from ..model import dofs
from .part_labels import labelled_frame
from .real_sensor import RealSensorModel
from .scene_takes import make_hand
from .scenes import SCENES, SceneTake, scene_poses
from .takes import MOTIONS, motion_params

ASSETS = Path(__file__).resolve().parents[2] / "tests" / "assets" / "webxr-generic-hand"
TRAIN_HANDS = ("builtin:right", "builtin:left", "webxr:right") + tuple(
    f"varied:{s}:{side}" for s in (1, 2, 3) for side in ("right", "left"))
_P = dofs.PARAM_INDEX
_OWN_PLACEMENT = ("desk_top", "desk_oblique", "ego")      # scenes that set the palm themselves


def hand_specs(shapes: int) -> tuple[str, ...]:
    """The training hands: TRAIN_HANDS and `shapes` varied shapes from seed 1000, both sides."""
    return TRAIN_HANDS + tuple(f"varied:{1000 + k}:{side}" for k in range(shapes) for side in ("right", "left"))


def jitter_digits(p: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(26,) the motion frame p (26,) with its digits varied: the thumb anywhere within 70 % of
    its limits, the fingers spread, and each finger curled at random 30 % of the time (the four
    motions alone never spread the fingers, nor curl one alone)."""
    q = p.copy()
    for i in dofs.digit_params("thumb"):
        mid, half = (dofs.LOWER[i] + dofs.UPPER[i]) / 2, (dofs.UPPER[i] - dofs.LOWER[i]) / 2
        q[i] = mid + 0.7 * half * rng.uniform(-1, 1)
    for f in dofs.FINGERS:
        q[_P[f"{f}_mcp_abd"]] = rng.uniform(-0.25, 0.25)
        if rng.random() < 0.3:
            q[_P[f"{f}_mcp_flex"]], q[_P[f"{f}_pip_flex"]] = rng.uniform(0.0, 1.4), rng.uniform(0.0, 1.6)
    return q


def random_pose(rng: np.random.Generator, scene: str, library: dict) -> np.ndarray:
    """(1,26) a motion frame placed for `scene`: a random palm turn and distance, or the
    scene's own placement turned and moved a little; 60 % of them with `jitter_digits`."""
    motion = MOTIONS[rng.integers(len(MOTIONS))]
    p = library[motion][rng.integers(len(library[motion]))].copy()
    p = (jitter_digits(p, rng) if rng.random() < 0.6 else p)[None]
    if scene in _OWN_PLACEMENT:
        p = scene_poses(scene, p)
        p[0, _P["palm_rz"]] += rng.uniform(-0.7, 0.7)
        p[0, _P["palm_rx"]] += rng.uniform(-0.25, 0.25)
        p[0, _P["palm_tz"]] *= rng.uniform(0.75, 1.45)
        p[0, _P["palm_tx"]] += rng.uniform(-0.05, 0.05)
        return dofs.constrain(p)
    z = rng.uniform(0.3, 0.8)
    p[0, dofs.TRANSLATION] = (z * rng.uniform(-0.18, 0.18), z * rng.uniform(-0.12, 0.14), z)
    back = rng.random() < 0.5
    p[0, dofs.ROTATION] = (rng.uniform(-np.pi, np.pi), rng.uniform(-0.9, 0.7),
                           (np.pi if back else 0.0) + rng.uniform(-1.0, 1.0))
    return dofs.constrain(p)


def random_sensor(rng: np.random.Generator) -> RealSensorModel:
    """The real-sensor artefacts with strengths drawn around their defaults."""
    return RealSensorModel(multipath=rng.uniform(0.0, 0.4), flying_prob=rng.uniform(0.1, 0.5),
                           dark_fraction=rng.uniform(0.0, 0.08), grazing_deg=rng.uniform(65, 80))


def labelled_pixels(depth: np.ndarray, labels: np.ndarray, intr: Intrinsics, centre: np.ndarray):
    """(ys, xs, parts, dist) (N,) of the valid labelled pixels: rows, columns, part index and
    distance m of the surface point to `centre` (3,) m (the hand's keypoint mean)."""
    ys, xs = np.nonzero((depth > 0) & (labels >= 0))
    z = depth[ys, xs]
    dist = np.linalg.norm(np.stack([(xs - intr.cx) / intr.fx * z, (ys - intr.cy) / intr.fy * z, z], 1) - centre,
                          axis=1)
    return ys, xs, labels[ys, xs], dist


def sample_pixels(depth: np.ndarray, labels: np.ndarray, intr: Intrinsics, centre: np.ndarray,
                  per_class: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(ys, xs) (N,) of up to per_class valid pixels of each part; 'other' half from within
    0.15 m of `centre` (3,) m (the hand's keypoint mean: a held object, clutter, the torso
    just behind), 30 % within 0.3 m, 20 % from anywhere."""
    ys, xs, lab, dist = labelled_pixels(depth, labels, intr, centre)
    picks = []
    for k in range(len(PARTS)):
        if k == 0:
            n_near, n_mid = int(per_class * 0.5), int(per_class * 0.3)
            pools = [(np.nonzero((lab == 0) & (dist < 0.15))[0], n_near),
                     (np.nonzero((lab == 0) & (dist < 0.3))[0], n_mid),
                     (np.nonzero(lab == 0)[0], per_class - n_near - n_mid)]
        else:
            pools = [(np.nonzero(lab == k)[0], per_class)]
        for pool, n in pools:
            if len(pool):
                picks.append(rng.choice(pool, min(n, len(pool)), replace=False))
    idx = np.concatenate(picks) if picks else np.zeros(0, np.intp)
    return ys[idx], xs[idx]


def mistaken_pixels(depth: np.ndarray, labels: np.ndarray, intr: Intrinsics, centre: np.ndarray,
                    per_class: int, rng: np.random.Generator, forest: Forest) -> tuple[np.ndarray, np.ndarray]:
    """(ys, xs) (N,) of up to per_class pixels of each part that `forest` labels wrongly (its
    leaves' distributions, unsmoothed), of the valid pixels within 0.3 m of `centre` (3,) m
    and every hand and forearm pixel: the boxes it calls fingers, the curled fingers it calls
    other (hard examples, as a bootstrapped detector's)."""
    ys, xs, lab, dist = labelled_pixels(depth, labels, intr, centre)
    near = (dist < 0.3) | (lab > 0)
    ys, xs, lab = ys[near], xs[near], lab[near]
    if not len(ys):
        return ys, xs
    wrong = np.argmax(forest.probs(forest.leaves(depth, intr, ys, xs)), axis=1) != lab
    picks = [rng.choice(pool, min(per_class, len(pool)), replace=False)
             for pool in (np.nonzero(wrong & (lab == k))[0] for k in range(len(PARTS))) if len(pool)]
    idx = np.concatenate(picks) if picks else np.zeros(0, np.intp)
    return ys[idx], xs[idx]


def render_samples(n_frames: int, hands: tuple, offsets: np.ndarray, per_class: int, seed: int,
                   hires_share: float = 1 / 3, clutter_share: float = 0.0, mistakes_of: Forest | None = None,
                   log=print) -> tuple[np.ndarray, np.ndarray]:
    """(X (N,F) float32 features, y (N,) int32 parts) from n_frames random labelled renders;
    `clutter_share` of the frames of scenes other than clutter get 1-4 boxes or cylinders
    beside the hand (`SceneTake.add_clutter`); with `mistakes_of`, the pixels that forest
    labels wrongly (`mistaken_pixels`) instead of `sample_pixels`' draw."""
    rng = np.random.default_rng(seed)
    models = [make_hand(h, ASSETS) for h in hands]
    library = {m: motion_params(m, 120) for m in MOTIONS}
    X, y = [], []
    t0 = time.time()
    for i in range(n_frames):
        hand = models[i % len(models)]
        scene = SCENES[rng.integers(len(SCENES))]
        intr = Intrinsics.default(640, 480) if rng.random() < hires_share else Intrinsics.default(320, 240)
        take = SceneTake(scene, hand, random_pose(rng, scene, library), intr, seed=int(rng.integers(1 << 30)))
        if clutter_share and scene != "clutter" and rng.random() < clutter_share:
            take.add_clutter(rng, int(rng.integers(1, 5)))
        clean, labels = labelled_frame(take, 0)
        depth = random_sensor(rng).apply(clean, rng, intr.fx)
        centre = take.keypoints[0].mean(0)
        ys, xs = (sample_pixels(depth, labels, intr, centre, per_class, rng) if mistakes_of is None else
                  mistaken_pixels(depth, labels, intr, centre, per_class, rng, mistakes_of))
        if len(ys):
            X.append(features(depth, intr, ys, xs, offsets))
            y.append(labels[ys, xs].astype(np.int32))
        if log and (i + 1) % max(1, n_frames // 10) == 0:
            log(f"  {i + 1}/{n_frames} frames rendered ({time.time() - t0:.0f} s)")
    return np.concatenate(X), np.concatenate(y)


def balance(X: np.ndarray, y: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Every class cut to the rarest present class's count (random rows)."""
    counts = np.bincount(y, minlength=len(PARTS))
    n = counts[counts > 0].min()
    keep = np.concatenate([rng.choice(np.nonzero(y == k)[0], n, replace=False) for k in range(len(PARTS))
                           if counts[k]])
    keep.sort()
    return X[keep], y[keep]


_NODE = re.compile(r"depth:\s*(\d+)\s+value:\s*\S+\s+norm_class_idx:\s*\d+"
                   r"(?:\s+splits:\s+-\s*\{\s*var:\s*(\d+),\s*quality:\s*[^,]+,\s*(le|ge):\s*([^\s}]+)\s*\})?")


def forest_from_rtrees(rtrees, offsets: np.ndarray, X: np.ndarray, y: np.ndarray) -> Forest:
    """The trained cv2.ml.RTrees as a Forest: nodes read from its saved YAML (pre-order,
    left subtree first), leaf distributions counted from (X, y) through our own walk."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "rtrees.yml"
        rtrees.save(str(path))
        text = path.read_text()
    feature, threshold, levels, roots = [], [], [], []
    for tree in text.split("nodes:")[1:]:
        roots.append(len(feature))
        for m in _NODE.finditer(tree):
            levels.append(int(m.group(1)))
            if m.group(3) == "ge":              # OpenCV's inverted split (left when f > c): categorical only
                raise ValueError("an inverted split in the trained trees: not expected for ordered features")
            feature.append(-1 if m.group(2) is None else int(m.group(2)))
            threshold.append(0.0 if m.group(2) is None else float(m.group(4)))
    feature = np.array(feature, np.intp)
    right = _right_children(np.array(levels), feature)
    leaf = np.where(feature < 0, np.cumsum(feature < 0) - 1, -1)
    n_leaves = int((feature < 0).sum())
    kw = dict(feature=feature, threshold=np.array(threshold, np.float32), right=right, leaf=leaf,
              roots=np.array(roots, np.intp), offsets=offsets)
    leaves = Forest(dist=np.zeros((n_leaves, len(PARTS)), np.float32), **kw).leaves_from_features(X)  # (T,N)
    counts = np.zeros((n_leaves, len(PARTS)))
    for t in range(len(roots)):
        np.add.at(counts, (leaf[leaves[t]], y), 1.0)
    counts += 0.5                               # a little smoothing for leaves of few pixels
    return Forest(dist=(counts / counts.sum(1, keepdims=True)).astype(np.float32), **kw)


def _right_children(levels: np.ndarray, feature: np.ndarray) -> np.ndarray:
    """(N,) right child of each internal node of pre-order trees (left subtree first; levels
    (N,) each node's depth, 0 at a root), -1 for leaves."""
    right = np.full(len(levels), -1, np.intp)
    waiting: list[int] = []                     # internal nodes whose right child is still to come
    for n, lev in enumerate(levels):
        if lev == 0:
            waiting = []
        elif feature[n - 1] < 0:                # after a leaf: the right child of the deepest waiting node
            parent = waiting.pop()
            if levels[parent] != lev - 1:
                raise ValueError(f"node {n}: not a pre-order tree")
            right[parent] = n
        if feature[n] >= 0:
            waiting.append(n)
    return right


def fit_forest(X: np.ndarray, y: np.ndarray, offsets: np.ndarray, trees: int, max_depth: int, min_samples: int,
               active_vars: int, seed: int) -> Forest:
    """cv2.ml.RTrees trained on (X, y), as a Forest (`forest_from_rtrees`)."""
    rt = cv2.ml.RTrees_create()
    rt.setMaxDepth(max_depth)
    rt.setMinSampleCount(min_samples)
    rt.setActiveVarCount(min(active_vars, X.shape[1]))
    rt.setCalculateVarImportance(False)
    rt.setTermCriteria((cv2.TERM_CRITERIA_MAX_ITER, trees, 0))
    cv2.setRNGSeed(seed)
    rt.train(X, cv2.ml.ROW_SAMPLE, y)
    return forest_from_rtrees(rt, offsets, X, y)


def train(out: Path, frames: int = 3000, hands: tuple = hand_specs(8), trees: int = 5, max_depth: int = 18,
          n_features: int = 200, per_class: int = 60, min_samples: int = 20, active_vars: int = 30,
          seed: int = 0, clutter_share: float = 0.0, hard_frames: int = 0, log=print) -> Path:
    """Render, train, write the model to `out` (.npz); returns the path. With `hard_frames`,
    a second round: that many new frames' pixels the first forest labels wrongly
    (`mistaken_pixels`) join the samples and the forest is trained again on all of them."""
    cv2.setNumThreads(1)
    t0 = time.time()
    rng = np.random.default_rng(seed)
    offsets = random_offsets(n_features, rng)
    log(f"rendering {frames} frames of {len(hands)} hands ...")
    X, y = render_samples(frames, hands, offsets, per_class, seed + 1, clutter_share=clutter_share, log=log)
    X, y = balance(X, y, rng)
    log(f"{len(y)} balanced samples x {n_features} features ({time.time() - t0:.0f} s); training {trees} trees ...")
    forest = fit_forest(X, y, offsets, trees, max_depth, min_samples, active_vars, seed)
    if hard_frames:
        log(f"rendering {hard_frames} more frames for the pixels that forest labels wrongly ...")
        Xh, yh = render_samples(hard_frames, hands, offsets, per_class, seed + 2, clutter_share=clutter_share,
                                mistakes_of=forest, log=log)
        log(f"{len(yh)} hard samples ({np.bincount(yh, minlength=len(PARTS)).tolist()} per part); training again ...")
        X, y = balance(np.concatenate([X, Xh]), np.concatenate([y, yh]), rng)
        forest = fit_forest(X, y, offsets, trees, max_depth, min_samples, active_vars, seed)
    t_all = time.time() - t0
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    forest.save(out, meta=dict(
        trained_on="smd_handcap synth renders (synth/train_parts.py) of the built-in hand, varied hands and the "
                   "MIT WebXR generic right hand (tests/assets/webxr-generic-hand)",
        hands=list(hands), frames=frames, samples=int(len(y)), trees=trees, max_depth=max_depth,
        min_samples=min_samples, active_vars=active_vars, per_class=per_class, seed=seed,
        scenes=list(SCENES), motions=list(MOTIONS), train_seconds=round(t_all, 1),
        **{k: v for k, v in (("clutter_share", clutter_share), ("hard_frames", hard_frames)) if v}))
    log(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB, {len(forest.feature)} nodes, "
        f"depth {forest.max_level}; {t_all:.0f} s)")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_PATH)
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--shapes", type=int, default=8, help="varied shapes from seed 1000 (each both sides)")
    ap.add_argument("--trees", type=int, default=5)
    ap.add_argument("--depth", type=int, default=18)
    ap.add_argument("--features", type=int, default=200)
    ap.add_argument("--per-class", type=int, default=60)
    ap.add_argument("--min-samples", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--clutter-share", type=float, default=0.0,
                    help="share of the other scenes' frames with boxes and cylinders beside the hand")
    ap.add_argument("--hard-frames", type=int, default=0,
                    help="frames of the second round (the pixels the first forest labels wrongly; 0: one round)")
    ap.add_argument("--tiny", action="store_true",
                    help="a smoke test: 6 frames of the built-in right hand, 1 tree of depth 6, 32 features")
    a = ap.parse_args(argv)
    hands = hand_specs(a.shapes)
    if a.tiny:
        hands, a.frames, a.trees, a.depth, a.features, a.per_class, a.min_samples, a.hard_frames = \
            ("builtin:right",), 6, 1, 6, 32, 40, 5, 3
    train(a.out, a.frames, hands, a.trees, a.depth, a.features, a.per_class, a.min_samples, seed=a.seed,
          clutter_share=a.clutter_share, hard_frames=a.hard_frames)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    raise SystemExit(main())
