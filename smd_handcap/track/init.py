"""Initialisation without help: the hand found in the depth map alone.

The hand is the nearest surface within reach of its nearest points, walking over the surface
(`hand_region`: the body behind it, joined by the arm, is far along the surface). Its
principal axis runs along the arm; the arm end is where the region was cut from the rest of
the blob (else where it leaves the image, else the lower end). One hand length
from the far end is kept; the palm centre is the deepest point of that region's 2-D
distance transform, its normal a plane fit around it, and the fingers point away from the
arm. Hypotheses (palm or back of the hand towards the camera) are tried by the tracker and
kept by residual. Where that fits doubtfully, `hand_regions` offers further places (the far
end past where the region's surface goes on, the next surfaces), and the part classifier
(`hand_share`) says how much of each is hand.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..depth.camera import Intrinsics
from ..depth.parts import PART_INDEX, PartClassifier, hand_probability, part_centres
from ..depth.region import continued, surface_distance
from ..model import dofs, kinematics
from ..model.hand_model import HandModel, palm_normal


@dataclass(frozen=True)
class BlobEstimate:
    mask: np.ndarray        # (H,W) bool hand pixels (forearm cut)
    centre: np.ndarray      # (3,) palm surface centre, camera space, m
    normal: np.ndarray      # (3,) unit plane normal towards the camera
    up: np.ndarray          # (3,) unit wrist -> fingers direction in the palm plane
    candidates: tuple = ()  # further palm-centre guesses (3,) along the hand's axis
    region: np.ndarray | None = None   # (H,W) bool the region it was made on (hand and arm)
    arm_guessed: bool = False   # no arm in view: the wrist end was a guess (the lower end)


def nearest_blob(depth: np.ndarray, depth_range: float = 0.35) -> np.ndarray:
    """(H,W) bool: the connected blob containing the nearest valid depth."""
    valid = depth > 0
    if not valid.any():
        return valid
    z0 = np.percentile(depth[valid], 0.5)
    band = valid & (depth <= z0 + depth_range)
    # bridge the 1-3 px holes a sensor leaves at depth edges (wrist, fingers against palm)
    bridged = cv2.dilate(band.astype(np.uint8), np.ones((5, 5), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(bridged, connectivity=8)
    if n <= 1:
        return band
    near = valid & (depth <= z0 + 0.01)
    hits = np.bincount(labels[near], minlength=n)
    hits[0] = 0
    return band & (labels == int(np.argmax(hits * (stats[:, cv2.CC_STAT_AREA] > 30))))


REACH = 3.0          # hand lengths over the surface from the nearest points: a hand and a forearm
                     #   (the torso lies an upper arm further)
HAND_REACH = 1.3     # hand lengths: of a region cut from a body, the hand with a little forearm


def hand_region(depth: np.ndarray, intr: Intrinsics, hand_length: float):
    """((H,W) bool the hand with some forearm, (H,W) bool where it was cut from the rest of
    the nearest blob, the arm's way to the body): the nearest blob's pixels within REACH hand
    lengths of its nearest points along the surface (depth/region.py) goes on into more
    surface (a body behind the hand), HAND_REACH of them; else all of them."""
    region, cut, _, _ = _grown(depth, intr, hand_length, nearest_blob(depth))
    return region, cut


def _grown(depth, intr, hand_length, blob):
    """(region, cut, every pixel reached, where the surface goes on past those) of
    `hand_region` on `blob`."""
    if not blob.any():
        return blob, blob, blob, blob
    z0 = np.percentile(depth[blob], 0.5)
    seeds = blob & (depth <= z0 + 0.01)
    dist = surface_distance(depth, blob, seeds, intr, REACH * hand_length)
    reached = np.isfinite(dist)
    cut = continued(depth, reached, blob)
    if cut.sum() < 10:             # the surface ends within reach: nothing behind it to cut off
        return reached, np.zeros_like(blob), reached, np.zeros_like(blob)
    near = dist <= HAND_REACH * hand_length
    return near, continued(depth, near, blob), reached, cut


REST_DEPTH = 0.15    # m: a surface not reached from the first this far behind it is the body, a head
                     #   or a wall, not a hand (boxes and sleeves in front of the hand are a few cm)
OPEN_SHARE = 0.3     # a region past a join whose outline goes on into more surface over this
                     #   share is a patch of a larger one (a body), not a hand
DEEP_BLOB = 0.7      # m: the depth range of the surface whose far ends are looked at
HAND_AREA = 0.3                  # in hand lengths²: a hand with a little forearm, seen from the front
MIN_AREA, MAX_AREA = 0.04, 0.8   # a candidate's area in the image plane, in hand lengths² (a
                                 #   hand seen edge-on is about 0.1, an open hand with a little forearm 0.3;
                                 #   larger is a patch of a body, which any flat hand fits)


def _outline(mask: np.ndarray) -> np.ndarray:
    """(H,W) bool: the pixels of `mask` with a 4-neighbour outside it."""
    return mask & ~cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)


def _area(depth, intr, mask) -> float:
    """m²: the image-plane area of `mask`'s pixels at their depths."""
    z = depth[mask]
    return float(np.sum(z * z) / (intr.fx * intr.fy))


def hand_regions(depth: np.ndarray, intr: Intrinsics, hand_length: float, most: int = 3):
    """Yields up to `most` (region, cut): where the hand may be, the likeliest first. First
    `hand_region`'s; then, where the surface goes on past it, the far end beyond each join
    with a hand's reach back from there (an arm nearest the camera: the hand is at its far
    end, not at its nearest points), the most hand-sized first; then the nearest surfaces
    not reached from the first (a sleeve, a box or a second hand in front of the hand), none
    more than REST_DEPTH behind it.
    Each candidate is a hand-sized area (MIN_AREA, MAX_AREA), at least a quarter of it new, or
    (a far end) with most of its tips new: an arm towards the camera, foreshortened, has the
    first region, grown from its elbow, reach over most of its hand, but not its fingertips."""
    seen = []

    def fresh(region_k, first=False, tips=None):
        """`region_k` is hand-sized and not one seen already; `tips` (H,W) bool: its far end."""
        area = _area(depth, intr, region_k) / hand_length ** 2
        if not region_k.any() or not (first or MIN_AREA <= area <= MAX_AREA):
            return False
        if seen:
            known = np.logical_or.reduce(seen)
            if (np.count_nonzero(region_k & ~known) < 0.25 * region_k.sum()
                    and (tips is None or np.count_nonzero(tips & ~known) <= 0.5 * tips.sum())):
                return False
        seen.append(region_k)
        return True

    blob = nearest_blob(depth)
    region, cut, reached, reach_cut = _grown(depth, intr, hand_length, blob)
    if fresh(region, first=True):
        yield region, cut
    if len(seen) >= most:
        return
    if cut.any():
        # the surface goes on past the region (an arm nearest the camera, its hand at the
        # far end; a body): the hand may be beyond each place it goes on, past the region or
        # past the reach
        deep = nearest_blob(depth, DEEP_BLOB) | blob   # (an arm towards the camera: its hand
                                                       #   is deeper than the blob's 35 cm)
        beyond = []
        for edge, inside in ((cut, region), (reach_cut, reached)):
            n, labels = cv2.connectedComponents(cv2.dilate(edge.astype(np.uint8), np.ones((7, 7), np.uint8)))
            for k in range(1, n):
                join = edge & (labels == k)
                if join.sum() < 5:
                    continue
                # the far end past the join, and a hand's reach back from there: the hand
                # with a little of its arm, as the first region has it
                away = surface_distance(depth, (deep & ~inside) | join, join, intr, HAND_REACH * hand_length)
                far = np.where(np.isfinite(away), away, -1.0)
                if far.max() < 0.25 * hand_length:
                    continue
                tips = far >= far.max() - 0.01
                end = np.isfinite(surface_distance(depth, deep, tips, intr, HAND_REACH * hand_length))
                goes_on = continued(depth, end, depth > 0)
                if goes_on.sum() < OPEN_SHARE * _outline(end).sum():   # a hand ends at depth edges
                    size = _area(depth, intr, end) / (HAND_AREA * hand_length ** 2)
                    beyond.append((abs(np.log(max(size, 1e-6))), end, goes_on, tips))
        for _, end, join, tips in sorted(beyond, key=lambda e: e[0]):     # the most hand-sized first
            if len(seen) >= most:
                return
            if fresh(end, tips=tips):
                yield end, join
    rest = depth.copy()
    rest[reached] = 0
    first_depth = float(np.median(depth[region])) if region.any() else np.inf
    for _ in range(4):                       # (each look a geodesic walk: a few at most)
        if len(seen) >= most or not np.any(rest > 0):
            break
        blob2 = nearest_blob(rest)
        region2, cut2, reached2, _ = _grown(rest, intr, hand_length, blob2)
        rest[reached2] = 0
        if region2.any() and np.median(depth[region2]) > first_depth + REST_DEPTH:
            break                            # (the next are deeper still)
        if fresh(region2):
            yield region2, cut2


def estimate_from_blob(depth: np.ndarray, intr: Intrinsics, hand_length: float) -> BlobEstimate | None:
    """The hand's palm centre, normal and direction on `hand_region`'s region."""
    return estimate_from_region(depth, intr, hand_length, *hand_region(depth, intr, hand_length))


def estimates(depth: np.ndarray, intr: Intrinsics, hand_length: float, most: int = 3):
    """Yields a `BlobEstimate` on each of `hand_regions`, the likeliest first (each made
    only when asked for: the search stops at the first that fits)."""
    for k, (region, cut) in enumerate(hand_regions(depth, intr, hand_length, most)):
        est = estimate_from_region(depth, intr, hand_length, region, cut)
        if est is not None:
            yield est
        if k == 0 and est is not None and est.arm_guessed:
            # a whole arm as the nearest surface, its elbow towards the camera (a real
            # take: no cut, no image border), has its hand at either end (not so a further
            # place's region: a forearm's end there fits a hand as well as the hand does)
            other = estimate_from_region(depth, intr, hand_length, region, cut, wrist_low=False)
            if other is not None and np.count_nonzero(other.mask & ~est.mask) >= 0.25 * other.mask.sum():
                yield other


def estimate_from_region(depth, intr, hand_length, blob, cut, wrist_low: bool = True) -> BlobEstimate | None:
    """The palm of a hand whose region (with some forearm) is `blob (H,W) bool`, `cut` where
    it was cut from more surface (the arm's way to the body). With no cut and no image
    border in it, the wrist is taken at the lower end in the image (`wrist_low`), else at the
    upper end."""
    ys, xs, pts = _back_projected(depth, intr, blob)
    if len(ys) < 50:
        return None
    mean = pts.mean(0)
    _, _, vt = np.linalg.svd(pts - mean, full_matrices=False)
    axis = vt[0]
    s = (pts - mean) @ axis
    h, w = depth.shape
    far = cut[ys, xs]                   # where the region was cut from the body: the arm
    border = (xs <= 1) | (ys <= 1) | (xs >= w - 2) | (ys >= h - 2)
    guessed = False
    if far.sum() >= 10:
        arm_side = np.sign(np.mean(s[far])) or 1.0
    elif border.any():
        arm_side = np.sign(np.mean(s[border])) or 1.0
    else:  # no arm in view: assume the wrist is the lower end in the image
        arm_side = 1.0 if (np.polyfit(s, ys, 1)[0] > 0) == wrist_low else -1.0
        guessed = True
    up = -arm_side * axis
    tip = (pts @ up).max()
    keep = pts @ up >= tip - 1.05 * hand_length
    if keep.sum() >= 50:
        # the hand's own axis (a bent wrist turns it from the forearm's), pointing the same way
        hand = pts[keep]
        axis = np.linalg.svd(hand - hand.mean(0), full_matrices=False)[2][0]
        up = axis if axis @ up > 0 else -axis
        tip = (pts @ up).max()
        keep = pts @ up >= tip - 1.05 * hand_length
    mask = np.zeros_like(blob)
    mask[ys[keep], xs[keep]] = True
    # the palm is the thickest part of the hand's silhouette
    dist = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5)
    cv, cu = np.unravel_index(np.argmax(dist), dist.shape)
    z = depth[cv, cu]
    centre = intr.backproject(cu, cv, z)
    # fingers held together can out-width the palm: also guess the palm centre at fixed
    # shares of a hand length below the far end, on the blob's middle line
    candidates = []
    along = pts @ up
    for share in (0.55, 0.72):
        slab = keep & (np.abs(along - (tip - share * hand_length)) < 0.01)
        if slab.sum() >= 10:
            c = pts[slab].mean(0)
            candidates.append(c)
    near = keep & (np.linalg.norm(pts - centre, axis=1) < 0.035)
    local = pts[near] if near.sum() >= 10 else pts[keep]
    if len(local) < 10:                 # (a sliver past a join, no hand)
        return None
    normal, up = _palm_plane(local, up)
    if up is None:                      # (the hand's axis square to its palm: no direction)
        return None
    return BlobEstimate(mask=mask, centre=centre, normal=normal, up=up, candidates=tuple(candidates),
                        region=blob, arm_guessed=guessed)


def _back_projected(depth, intr, mask):
    """(rows, cols, (N,3) m camera-space points) of `mask`'s pixels at their depths."""
    ys, xs = np.nonzero(mask)
    return ys, xs, intr.backproject(xs, ys, depth[ys, xs])


def _palm_plane(local, up):
    """(unit normal towards the camera of the plane through `local (N,3)` m, `up (3,)` made
    unit in that plane), or (normal, None) if up is square to it."""
    _, _, vt = np.linalg.svd(local - local.mean(0), full_matrices=False)
    normal = vt[2] if vt[2, 2] < 0 else -vt[2]
    up = up - normal * (up @ normal)
    size = np.linalg.norm(up)
    return normal, (up / size if size > 1e-6 else None)


PARTS_WRIST = 0.45   # hand lengths below the palm's centre: where estimate_from_parts cuts the arm
PARTS_REACH = 0.8    # hand lengths around it: the whole hand, open


def estimate_from_parts(depth, intr, hand_length, probs, region) -> BlobEstimate | None:
    """The palm where the part classifier puts it in `region (H,W) bool`: its palm centre,
    the direction from the forearm pixels next to it (else the axis palm -> fingers), the
    normal a plane fit around the centre; the mask the region's pixels within PARTS_REACH
    hand lengths of the centre, above a cut PARTS_WRIST below it, joined to the centre.
    Where the blob's geometry puts the palm on the thickest part, a limb beside the hand (an
    upper arm) can be thicker; the classifier tells arm from hand. None when it finds no
    palm or no direction."""
    c = part_centres(depth, intr, probs, mask=region)
    centre = c["palm"] if c["palm"] is not None else c["hand"]
    if centre is None:
        return None
    ys, xs, pts = _back_projected(depth, intr, region & (depth > 0))
    dist = np.linalg.norm(pts - centre, axis=1)
    # the direction from the arm next to the palm (curled fingers put their centre beside or
    # below the palm's; an upper arm further off has forearm pixels too)
    arm = (probs[ys, xs, PART_INDEX["forearm"]] >= 0.5) & (dist < PARTS_REACH * hand_length)
    up = c["hand_axis"]
    if arm.sum() >= 20:
        from_arm = centre - pts[arm].mean(0)
        if np.linalg.norm(from_arm) > 0.02:
            up = from_arm / np.linalg.norm(from_arm)
    if up is None:
        return None
    keep = (dist < PARTS_REACH * hand_length) & ((pts - centre) @ up > -PARTS_WRIST * hand_length)
    mask = np.zeros_like(region)
    mask[ys[keep], xs[keep]] = True
    n, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    near = keep & (dist < 0.02)
    if n < 2 or not near.any():
        return None
    hits = np.bincount(labels[ys[near], xs[near]], minlength=n)
    hits[0] = 0
    mask &= labels == int(np.argmax(hits))
    local = pts[mask[ys, xs] & (dist < 0.035)]
    if len(local) < 10 or mask.sum() < 50:
        return None
    normal, up = _palm_plane(local, up)
    if up is None:
        return None
    return BlobEstimate(mask=mask, centre=centre, normal=normal, up=up, region=region)


PARTS_STRIDE = 2     # the part classifier looks at every k-th pixel's row and column (the smoothing fills in)


def part_probs(depth: np.ndarray, intr: Intrinsics, clf: PartClassifier | None = None) -> np.ndarray:
    """(H,W,P) the part classifier's probabilities (depth/parts.py; `clf`, default the shipped
    one) over the surface the hand may be on (`nearest_blob` DEEP_BLOB deep), on the
    PARTS_STRIDE grid."""
    blob = nearest_blob(depth, DEEP_BLOB)
    return (clf or PartClassifier.load()).predict(depth, intr, blob, stride=PARTS_STRIDE)[1]


def classify_more(depth: np.ndarray, intr: Intrinsics, probs: np.ndarray, mask: np.ndarray) -> None:
    """Add to `probs` (H,W,P), `part_probs`' of this frame, the pixels of `mask` (H,W) bool it
    has none for (its grid's): a place off the nearest surface (the hand beside a box that is
    nearer the camera) would otherwise have no share to be judged by."""
    todo = mask & (probs.max(-1) <= 0) & (depth > 0)
    if not todo[::PARTS_STRIDE, ::PARTS_STRIDE].any():
        return
    more = PartClassifier.load().predict(depth, intr, todo, stride=PARTS_STRIDE)[1]
    new = more.max(-1) > 0
    probs[new] = more[new]


def hand_share(probs: np.ndarray, mask: np.ndarray) -> float:
    """Mean probability (0-1) of palm, thumb or fingers over `mask`'s classified pixels."""
    sel = mask & (probs.max(-1) > 0)
    if not sel.any():
        return 0.0
    return float(hand_probability(probs[sel]).mean())


def _rotation_from_pairs(a1, a2, b1, b2) -> np.ndarray:
    """Rotation (3,3) taking the orthonormal frame of (a1, a2) onto that of (b1, b2)."""
    def frame(x, y):
        x = x / np.linalg.norm(x)
        y = y - x * (x @ y)
        y /= np.linalg.norm(y)
        return np.stack([x, y, np.cross(x, y)], 1)
    return frame(b1, b2) @ frame(a1, a2).T


_CLOSED = {f"{f}_{j}": v for f in dofs.FINGERS for j, v in (("mcp_flex", 1.1), ("pip_flex", 1.2))}
_CLOSED.update(thumb_tm_flex=0.5, thumb_mcp_flex=0.5, thumb_ip_flex=0.6)


def closed(p: np.ndarray, thumb: bool = True) -> np.ndarray:
    """params (26,) with the palm of `p` and every digit curled (a fist); `thumb=False`:
    the long fingers only, the thumb as in `p`."""
    out = np.array(p, float)
    for name, value in _CLOSED.items():
        if thumb or not name.startswith("thumb"):
            out[dofs.PARAM_INDEX[name]] = value
    return out


def opened(p: np.ndarray, thumb: bool = True) -> np.ndarray:
    """params (26,) with the palm of `p` and the digits at rest (open); `thumb=False`: the
    long fingers only."""
    out = np.array(p, float)
    out[6 if thumb else dofs.digit_params("index")[0]:] = 0.0
    return dofs.constrain(out)


def recovery_hypotheses(p: np.ndarray) -> list[np.ndarray]:
    """Starting params around a pose the track was lost from: as it was, its palm with the
    digits curled, and with them open. A hand is lost mostly by its fingers (curling out of
    sight, a fist closing) while the palm is still about right."""
    return [np.array(p, float), closed(p), opened(p)]


def turned_hypotheses(p: np.ndarray, angle: float) -> list[np.ndarray]:
    """Starting params around a pose whose palm may have drifted: p with its palm turned by
    ±`angle` rad about each rotation parameter in turn (6 poses), digits as they are."""
    out = []
    for i in range(dofs.ROTATION.start, dofs.ROTATION.stop):
        for sign in (-1.0, 1.0):
            q = np.array(p, float)
            q[i] += sign * angle
            out.append(q)
    return out


def palm_faces_camera(model: HandModel, p: np.ndarray) -> bool:
    """Whether the volar side of the palm at params `p (26,)` faces the camera."""
    rot = kinematics.palm_rotation(p[dofs.ROTATION]) @ model.canonical
    return bool((rot @ palm_normal(model.keypoint_rest, model.side))[2] < 0)


def hypotheses(model: HandModel, est: BlobEstimate, scale: float = 1.0,
               closed_too: bool = True) -> list[np.ndarray]:
    """Starting params (26,) on the blob: palm towards the camera or the back of the hand
    towards it, for each palm-centre guess, with the hand open and closed (a track lost in
    a fist is found again as a fist, not by opening a model hand inside it)."""
    k = dofs.KEYPOINT_NAMES
    kp = model.keypoint_rest
    up_rig = kp[k.index("middle_mcp")] - model.wrist
    n_rig = palm_normal(kp, model.side)
    centre_rig = kp[[k.index(n) for n in ("wrist", "index_mcp", "little_mcp", "middle_mcp")]].mean(0)
    out = []
    for centre in (est.centre,) + tuple(est.candidates):
        for facing in (1.0, -1.0):     # volar normal towards the camera, or away
            rot = _rotation_from_pairs(up_rig, n_rig, est.up, facing * est.normal)
            centre_cam = centre - est.normal * 0.012 * scale      # from the skin to the palm's middle
            p = np.zeros(dofs.N_PARAMS)
            p[dofs.ROTATION] = kinematics.palm_euler(rot @ model.canonical.T)
            p[dofs.TRANSLATION] = centre_cam - scale * rot @ (centre_rig - model.wrist)
            out += [p, closed(p)] if closed_too else [p]
    return out
