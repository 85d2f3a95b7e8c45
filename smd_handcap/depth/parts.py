"""A per-pixel hand-part classifier on depth alone: a randomised decision forest on depth-
difference features (Shotton et al. 2011, Keskin et al. 2012), and part centres from it.

Parts (`PARTS`): other (everything that is not the performer's hand or arm), forearm (the
arm and a sleeve), palm (carpus and the long fingers' metacarpals), thumb (its three bones,
the metacarpal included), fingers (the long fingers' phalanges).

Features: f(x) = d(x + u / d(x)) − d(x + v / d(x)), the offsets u, v (2,) m in the image
plane at the pixel's depth, so a pixel offset is fx·u / d(x): the same hand gives the same
features at any depth and any resolution. A probe out of the image or on an invalid pixel
reads `BACKGROUND_M`; differences are clipped to ±`CLIP_M`. The model's offsets (F,4) m are
stored with it.

The forest (`Forest`) is trained by synth/train_parts.py (OpenCV's random trees) and shipped
as plain arrays (smd_handcap/data/parts_forest.npz): nodes in pre-order (a node's left child
is the next node), per node the feature, threshold and right child, per leaf the class
distribution of the training pixels that reached it. `predict` walks all pixels and trees
level by level and reads only the feature each node asks for (no (N,F) feature matrix).

`part_centres` gives each part's centre (3,) m camera space (mean shift over the back-
projected pixels weighted by probability and pixel area, the densest of several modes), the
hand's axis (palm → fingers) and a thumb-side cue (`thumb_side`, `palm_towards_camera`).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from .camera import Intrinsics

PARTS = ("other", "forearm", "palm", "thumb", "fingers")
PART_INDEX = {p: i for i, p in enumerate(PARTS)}
HAND_PARTS = [PART_INDEX[p] for p in ("palm", "thumb", "fingers")]   # the parts that are hand

BACKGROUND_M = 100.0     # what a probe off the image or on an invalid pixel reads
CLIP_M = 0.3             # m: differences beyond are clipped (the far wall and the void alike)
DEFAULT_PATH = Path(__file__).resolve().parents[1] / "data" / "parts_forest.npz"
# mean-shift bandwidth per part, m (Shotton's per-part bandwidths: about a part's half size)
BANDWIDTH = {"hand": 0.06, "forearm": 0.05, "palm": 0.03, "thumb": 0.02, "fingers": 0.035}
HAND_REACH_M = 0.2       # m: a hand part's pixels lie within this of the hand's centre (0.15: fewer thumb sides right)
MAX_POINTS = 800         # a mode is sought over at most this many pixels (evenly picked)
MIN_AREA_M2 = 1.5e-4     # a part with less probability-weighted visible area (1.5 cm²) is not found
MIN_PROB = 0.3           # pixels below this probability of a part do not vote for its centre
SMOOTH_M = 0.01         # m: predict averages the probabilities over about this square (speckle out)
FILL_PX = 1              # a hole pixel reads the nearest valid depth within this many px (sensor dropout)


def hand_probability(probs: np.ndarray) -> np.ndarray:
    """(...) the probability of palm, thumb or fingers from part probabilities (..., P)."""
    return probs[..., HAND_PARTS].sum(-1)


def random_offsets(n: int, rng: np.random.Generator, reach_m: float = 0.15, unary: float = 0.5) -> np.ndarray:
    """(n,4) float32 m offsets (ux, uy, vx, vy): radii up to reach_m, denser near the pixel;
    a share `unary` has v = 0 (the probe against the pixel itself)."""
    r = reach_m * rng.random((n, 2)) ** 1.5
    a = rng.uniform(0, 2 * np.pi, (n, 2))
    off = np.stack([r[:, 0] * np.cos(a[:, 0]), r[:, 0] * np.sin(a[:, 0]),
                    r[:, 1] * np.cos(a[:, 1]), r[:, 1] * np.sin(a[:, 1])], 1)
    off[rng.random(n) < unary, 2:] = 0.0
    return off.astype(np.float32)


def fill_holes(depth: np.ndarray, px: int) -> np.ndarray:
    """(H,W) float32 m: each invalid pixel the nearest valid depth within px (8-connected),
    BACKGROUND_M where there is none. Why: a probe on one dropped pixel of a finger would read
    the void and flip a split; a real gap (wider than 2·px) stays."""
    far = np.where(depth > 0, depth, np.float32(BACKGROUND_M)).astype(np.float32)
    if px <= 0:
        return far
    return np.where(depth > 0, far, cv2.erode(far, np.ones((2 * px + 1, 2 * px + 1), np.uint8)))


class _Probe:
    """Reads depth at offsets from pixels: the image with a one-pixel border of BACKGROUND_M
    (invalid pixels read it too); a probe off the image is clipped onto the border. The same
    float32 arithmetic for training (`features`) and the walk (`Forest.leaves`)."""

    def __init__(self, depth: np.ndarray, intr: Intrinsics, ys: np.ndarray, xs: np.ndarray, repeat: int = 1):
        h, w = depth.shape
        pad = np.full((h + 2, w + 2), BACKGROUND_M, np.float32)
        pad[1:-1, 1:-1] = fill_holes(depth, FILL_PX)
        self.pad, self.w2 = pad.ravel(), w + 2
        self.hi_x, self.hi_y = np.float32(w + 1.5), np.float32(h + 1.5)
        d = depth[ys, xs].astype(np.float32)
        self.sx = np.tile(np.float32(intr.fx) / d, repeat)              # px per m at each pixel's depth
        self.sy = np.tile(np.float32(intr.fy) / d, repeat)
        self.x = np.tile(xs.astype(np.float32) + np.float32(1.5), repeat)   # + 1 border, + 0.5 rounds
        self.y = np.tile(ys.astype(np.float32) + np.float32(1.5), repeat)

    def __call__(self, ox: np.ndarray, oy: np.ndarray, rows=slice(None)) -> np.ndarray:
        """Depth m at offsets (ox, oy) m from pixels `rows` (ox, oy broadcast against them)."""
        u = self.sx[rows] * ox
        u += self.x[rows]
        np.maximum(u, 0.5, out=u)                        # in place: np.clip costs three times more
        np.minimum(u, self.hi_x, out=u)
        v = self.sy[rows] * oy
        v += self.y[rows]
        np.maximum(v, 0.5, out=v)
        np.minimum(v, self.hi_y, out=v)
        i = v.astype(np.int32)
        i *= self.w2
        i += u.astype(np.int32)
        return self.pad[i]


def features(depth: np.ndarray, intr: Intrinsics, ys: np.ndarray, xs: np.ndarray,
             offsets: np.ndarray) -> np.ndarray:
    """(N,F) float32 m clipped depth differences at pixels (ys, xs) (N,) of valid depth, for
    offsets (F,4) m. For training; `Forest.leaves` reads only what its nodes ask for."""
    probe = _Probe(np.asarray(depth, np.float32), intr, ys, xs)
    rows, off = (slice(None), None), offsets.astype(np.float32)
    diff = probe(off[:, 0], off[:, 1], rows) - probe(off[:, 2], off[:, 3], rows)
    return np.clip(diff, -CLIP_M, CLIP_M).astype(np.float32)


@dataclass(frozen=True, eq=False)
class Forest:
    """Trees as arrays over all nodes (pre-order per tree; node n's left child is n + 1).

    feature (N,) int16 (-1 = leaf), threshold (N,) float32 m (go left when f <= threshold),
    right (N,) int32 right child, leaf (N,) int32 row of `dist` (-1 = internal), dist (L,P)
    float32 class distribution per leaf, roots (T,) int32, offsets (F,4) float32 m."""

    feature: np.ndarray
    threshold: np.ndarray
    right: np.ndarray
    leaf: np.ndarray
    dist: np.ndarray
    roots: np.ndarray
    offsets: np.ndarray

    def __post_init__(self):
        # the walk's tables: offsets (4,) m, threshold and right child per node (the left is the
        # next node); a leaf's threshold is -inf and its right child itself, so it keeps every
        # pixel that reached it and all pixels take max_level steps with no masks
        n = np.arange(len(self.feature))
        inner = self.feature >= 0
        f = np.maximum(self.feature, 0)
        walk = [np.ascontiguousarray(np.where(inner, self.offsets[f, k], 0), np.float32) for k in range(4)]
        walk += [np.where(inner, self.threshold, -np.inf).astype(np.float32),
                 np.where(inner, self.right, n).astype(np.int32)]
        object.__setattr__(self, "_walk", walk)
        object.__setattr__(self, "max_level", _tree_depth(self))   # deepest leaf: the steps a walk takes

    def leaves(self, depth: np.ndarray, intr: Intrinsics, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
        """(T,N) leaf node reached by each pixel (ys, xs) (N,) of valid depth in each tree."""
        t = len(self.roots)
        probe = _Probe(np.asarray(depth, np.float32), intr, ys, xs, repeat=t)
        node = np.repeat(self.roots.astype(np.int32), len(ys))          # (T·N,)
        ux, uy, vx, vy, thr, right = self._walk
        for _ in range(self.max_level):
            # unclipped: every threshold lies within ±CLIP_M, so the comparison is the same
            val = probe(ux[node], uy[node])
            val -= probe(vx[node], vy[node])
            node = np.where(val <= thr[node], node + 1, right[node])
        return node.reshape(t, len(ys))

    def leaves_from_features(self, X: np.ndarray) -> np.ndarray:
        """(T,N) leaf node of each row of X (N,F) in each tree (training, scoring)."""
        n = len(X)
        node = np.repeat(self.roots.astype(np.intp), n)
        pix = np.tile(np.arange(n), len(self.roots))
        for _ in range(self.max_level + 1):
            f = self.feature[node]
            inner = f >= 0
            if not inner.any():
                break
            val = X[pix, np.maximum(f, 0)]
            step = np.where(val <= self.threshold[node], node + 1, self.right[node])
            node = np.where(inner, step, node)
        return node.reshape(len(self.roots), n)

    def probs(self, leaves: np.ndarray) -> np.ndarray:
        """(N,P) float32 mean class distribution over the trees of leaves (T,N)."""
        return self.dist[self.leaf[leaves]].mean(axis=0).astype(np.float32)

    def save(self, path, meta: dict | None = None) -> None:
        """Write a compressed .npz: the arrays, small dtypes (dist as uint8 /255), meta json."""
        q = np.rint(self.dist * 255).astype(np.uint8)
        np.savez_compressed(path, feature=self.feature.astype(np.int16), threshold=self.threshold.astype(np.float32),
                            right=self.right.astype(np.int32), leaf=self.leaf.astype(np.int32), dist=q,
                            roots=self.roots.astype(np.int32), offsets=self.offsets.astype(np.float32),
                            meta=json.dumps({"parts": PARTS, "clip_m": CLIP_M, "background_m": BACKGROUND_M,
                                             "fill_px": FILL_PX, **(meta or {})}))

    @classmethod
    def load(cls, path) -> tuple["Forest", dict]:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if (tuple(meta["parts"]) != PARTS or meta["clip_m"] != CLIP_M or meta["background_m"] != BACKGROUND_M
                    or meta.get("fill_px", 0) != FILL_PX):
                raise ValueError(f"{path}: trained for other parts or feature constants ({meta['parts']})")
            dist = z["dist"].astype(np.float32)
            dist /= np.maximum(dist.sum(1, keepdims=True), 1e-6)
            forest = cls(feature=z["feature"].astype(np.intp), threshold=z["threshold"],
                         right=z["right"].astype(np.intp), leaf=z["leaf"].astype(np.intp), dist=dist,
                         roots=z["roots"].astype(np.intp), offsets=z["offsets"])
        return forest, meta


def _tree_depth(forest: Forest) -> int:
    """The deepest level of any leaf (a walk over the pre-order arrays)."""
    level = np.zeros(len(forest.feature), np.int64)
    inner = np.nonzero(forest.feature >= 0)[0]
    for n in inner:                                       # pre-order: a parent before its children
        level[n + 1] = level[forest.right[n]] = level[n] + 1
    return int(level.max()) if len(level) else 0


class PartClassifier:
    """The forest with its provenance (`meta`); `predict` labels a depth map's pixels."""

    def __init__(self, forest: Forest, meta: dict | None = None):
        self.forest = forest
        self.meta = meta or {}

    @classmethod
    def load(cls, path=None) -> "PartClassifier":
        """The classifier at `path` (default: the shipped model, read once and cached)."""
        return _load_cached(str(Path(path or DEFAULT_PATH).resolve()))

    def predict(self, depth: np.ndarray, intr: Intrinsics, mask: np.ndarray | None = None,
                stride: int = 1, smooth_m: float = SMOOTH_M) -> tuple[np.ndarray, np.ndarray]:
        """(labels (H,W) int8 part index, -1 where not classified; probs (H,W,P) float32) for
        the valid pixels within `mask` (H,W) bool, every `stride`-th row and column. The
        probabilities are averaged over the classified pixels within a square of `smooth_m`
        m across (at the pixels' median depth; 0 = none) before the labels are taken."""
        depth = np.nan_to_num(np.asarray(depth, np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        h, w = depth.shape
        labels = np.full((h, w), -1, np.int8)
        probs = np.zeros((h, w, len(PARTS)), np.float32)
        sel = depth > 0
        if mask is not None:
            sel &= np.asarray(mask, bool)
        if stride > 1:
            grid = np.zeros_like(sel)
            grid[::stride, ::stride] = True
            sel &= grid
        ys, xs = np.nonzero(sel)
        if not len(ys):
            return labels, probs
        probs[ys, xs] = self.forest.probs(self.forest.leaves(depth, intr, ys, xs))
        k = int(round(intr.fx * smooth_m / float(np.median(depth[ys, xs])))) | 1 if smooth_m > 0 else 1
        if k > 1:
            # a box over the classified pixels only: the mask's edge is not diluted
            k = max(k, 2 * stride + 1) | 1
            size = (k, k)
            n = cv2.boxFilter(sel.astype(np.float32), -1, size, normalize=False, borderType=cv2.BORDER_CONSTANT)
            acc = np.stack([cv2.boxFilter(probs[..., c], -1, size, normalize=False, borderType=cv2.BORDER_CONSTANT)
                            for c in range(len(PARTS))], -1)
            probs[ys, xs] = acc[ys, xs] / n[ys, xs, None]
        labels[ys, xs] = np.argmax(probs[ys, xs], axis=1)
        return labels, probs


@lru_cache(maxsize=4)
def _load_cached(path: str) -> PartClassifier:
    forest, meta = Forest.load(path)
    return PartClassifier(forest, meta)


# ---- part centres ---------------------------------------------------------------------------

def mean_shift_mode(points: np.ndarray, weights: np.ndarray, bandwidth: float, seeds: int = 6,
                    iters: int = 8, max_points: int = MAX_POINTS) -> np.ndarray:
    """(3,) m the densest mode of points (N,3) weighted (N,): mean shift with a Gaussian of
    `bandwidth` m from the weighted mean and the `seeds` heaviest points, over at most
    `max_points` of them (every k-th: the cost is seeds x points x iterations)."""
    if len(points) > max_points:
        step = -(-len(points) // max_points)
        points, weights = points[::step], weights[::step]
    heavy = np.argpartition(-weights, seeds - 1)[:seeds] if len(weights) > seeds else np.arange(len(weights))
    mean = (weights @ points) / weights.sum()
    c = np.concatenate([mean[None], points[heavy]])                       # (S,3)
    inv = -0.5 / bandwidth ** 2
    pp = np.einsum("ij,ij->i", points, points)

    def kernel(c):                                                        # (S,N): |p - c|² by one product
        d2 = pp[None] - 2.0 * (c @ points.T) + np.einsum("ij,ij->i", c, c)[:, None]
        return weights[None] * np.exp(inv * np.maximum(d2, 0.0))

    for _ in range(iters):
        k = kernel(c)
        c = (k @ points) / np.maximum(k.sum(1, keepdims=True), 1e-12)
    return c[int(np.argmax(kernel(c).sum(1)))]


def thumb_side(palm, fingers, thumb) -> float:
    """Signed sine of the angle from the palm→fingers axis to palm→thumb in the image (x right,
    y down; points (3,) m camera space): > 0 the thumb lies clockwise of the axis on screen."""
    p, f, t = (np.asarray(q, float)[:2] / float(q[2]) for q in (palm, fingers, thumb))
    a, b = f - p, t - p
    n = np.linalg.norm(a) * np.linalg.norm(b)
    return float((a[0] * b[1] - a[1] * b[0]) / n) if n > 0 else 0.0


def palm_towards_camera(side: str, side_sine: float) -> bool | None:
    """Whether the palm faces the camera, from the hand's side and `thumb_side`: a right hand's
    thumb lies clockwise of its axis seen from the palm side (a left hand's anticlockwise)."""
    if side_sine == 0:
        return None
    return (side_sine > 0) == (side == "right")


def part_centres(depth: np.ndarray, intr: Intrinsics, probs: np.ndarray, mask: np.ndarray | None = None,
                 min_area_m2: float = MIN_AREA_M2, reach_m: float | None = HAND_REACH_M) -> dict:
    """{part: (3,) m camera-space centre or None} for 'hand' (palm, thumb and fingers
    together), forearm, palm, thumb and fingers (the visible surface's densest mode; the
    hand's parts only within `reach_m` of the hand's, None = anywhere), plus 'hand_axis' (3,) unit palm →
    fingers or None and 'thumb_side' float (`thumb_side` of the three centres, 0 when one is
    missing). probs (H,W,P) from `PartClassifier.predict`; mask (H,W) bool limits the pixels."""
    depth = np.asarray(depth, np.float32)
    sel = (depth > 0) & (probs.max(-1) > 0)
    if mask is not None:
        sel &= np.asarray(mask, bool)
    ys, xs = np.nonzero(sel)
    z = depth[ys, xs].astype(np.float64)
    pts = np.stack([(xs - intr.cx) / intr.fx * z, (ys - intr.cy) / intr.fy * z, z], 1)   # (N,3) m
    area = z ** 2 / (intr.fx * intr.fy)                                                 # m² per pixel
    p = probs[ys, xs].astype(np.float64)                                                # (N,P)

    def mode(prob, bandwidth, near=None):
        keep = prob >= MIN_PROB
        if near is not None and reach_m is not None:
            keep &= np.linalg.norm(pts - near, axis=1) < reach_m
        w = prob[keep] * area[keep]
        return mean_shift_mode(pts[keep], w, bandwidth) if w.sum() >= min_area_m2 else None

    # the hand first (a palm-like neck or a finger-like box away from it does not pull a part)
    hand = mode(hand_probability(p), BANDWIDTH["hand"])
    out: dict = {"hand": hand, "forearm": mode(p[:, PART_INDEX["forearm"]], BANDWIDTH["forearm"])}
    for part in ("palm", "thumb", "fingers"):
        out[part] = None if hand is None else mode(p[:, PART_INDEX[part]], BANDWIDTH[part], hand)
    palm, fingers, thumb = out["palm"], out["fingers"], out["thumb"]
    axis = None
    if palm is not None and fingers is not None and np.linalg.norm(fingers - palm) > 1e-6:
        axis = (fingers - palm) / np.linalg.norm(fingers - palm)
    out["hand_axis"] = axis
    out["thumb_side"] = thumb_side(palm, fingers, thumb) if axis is not None and thumb is not None else 0.0
    return out
