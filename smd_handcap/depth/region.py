"""The hand as the part of the nearest surface within reach of its nearest point, measured
along the surface (geodesic), not in the image or in depth.

A hand held out in front of the body is one depth-continuous blob with its arm and the torso
behind (the arm joins them): the nearest blob is then the whole person, and its thickest
part the chest. Along the surface, though, the torso lies a forearm and an upper arm away
from the fingers: every pixel within `reach` of the nearest points, walking over neighbouring
pixels whose depths are continuous, is the hand with a little of its forearm.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse
from scipy.sparse.csgraph import dijkstra

from .camera import Intrinsics

JUMP = 0.04          # m: neighbouring pixels further apart in depth than this are not joined
                     #   (a wrist's step onto the forearm is ~3 cm; a hand before a body 10 or more)
_STEPS = ((0, 1), (1, 0), (1, 1), (1, -1))        # 8-neighbourhood, each pair once
# and the pixels two away, each pair once: sensors leave 1-px holes at depth edges (a wrist
# against its forearm) that the walk must step over
_REACH_STEPS = _STEPS + ((0, 2), (2, 0), (1, 2), (2, 1), (2, 2), (1, -2), (2, -1), (2, -2))


def surface_distance(depth: np.ndarray, mask: np.ndarray, seeds: np.ndarray, intr: Intrinsics,
                     reach: float) -> np.ndarray:
    """(H,W) m: the geodesic distance over the surface of `mask`'s pixels from the nearest of
    the `seeds (H,W) bool` pixels, inf beyond `reach` m or out of the mask."""
    h, w = depth.shape
    ys, xs = np.nonzero(mask)
    out = np.full((h, w), np.inf)
    if len(ys) == 0 or not (seeds & mask).any():
        return out
    index = np.full((h, w), -1, np.int64)
    index[ys, xs] = np.arange(len(ys))
    z = depth[ys, xs]
    pts = np.stack([(xs - intr.cx) * z / intr.fx, (ys - intr.cy) * z / intr.fy, z], -1)   # (N,3) m
    rows, cols, lengths = [], [], []
    for dy, dx in _REACH_STEPS:
        y2, x2 = ys + dy, xs + dx
        ok = (y2 >= 0) & (y2 < h) & (x2 >= 0) & (x2 < w)
        a = np.flatnonzero(ok)
        b = index[y2[ok], x2[ok]]
        a, b = a[b >= 0], b[b >= 0]
        step = pts[b] - pts[a]
        joined = np.abs(step[:, 2]) < JUMP
        rows.append(a[joined])
        cols.append(b[joined])
        lengths.append(np.linalg.norm(step[joined], axis=1) + 1e-9)   # (0 would be no edge)
    graph = scipy.sparse.csr_matrix((np.concatenate(lengths), (np.concatenate(rows), np.concatenate(cols))),
                                    shape=(len(ys), len(ys)))
    start = index[seeds & mask]
    dist = dijkstra(graph, directed=False, indices=start, min_only=True, limit=reach)
    out[ys, xs] = dist
    return out


def continued(depth: np.ndarray, region: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H,W) bool: the pixels of `region` with a neighbour in `mask` outside the region whose
    depth continues theirs (within JUMP): where a surface goes on beyond the region."""
    out = np.zeros_like(region)
    outside = mask & ~region
    h, w = depth.shape
    for dy, dx in _STEPS + tuple((-a, -b) for a, b in _STEPS):
        src = (slice(max(0, -dy), h - max(0, dy)), slice(max(0, -dx), w - max(0, dx)))
        dst = (slice(max(0, dy), h - max(0, -dy)), slice(max(0, dx), w - max(0, -dx)))
        out[src] |= region[src] & outside[dst] & (np.abs(depth[src] - depth[dst]) < JUMP)
    return out
