"""A closed triangle mesh from an implicit surface (naive surface nets), vectorised.

Used to make the default hand's skin: one watertight mesh around a smooth union of
capsules, no per-cell Python loops.
"""
from __future__ import annotations

import numpy as np

# the 12 cube edges as corner pairs; corner c = (c & 1, c >> 1 & 1, c >> 2 & 1) in (x, y, z)
_EDGES = np.array([(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7),
                   (0, 4), (1, 5), (2, 6), (3, 7)])
_CORNERS = np.array([(c & 1, c >> 1 & 1, c >> 2 & 1) for c in range(8)])


def surface_nets(sdf, lo: np.ndarray, hi: np.ndarray, step: float, project_iters: int = 4):
    """Mesh of {x : sdf(x) = 0} inside the box [lo, hi].

    sdf: callable (N,3) m -> (N,) signed distance, negative inside. The box must enclose the
    surface with a margin. Returns vertices (V,3) m and outward-facing triangles (T,3)."""
    axes = [np.arange(lo[i], hi[i] + step, step) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1)          # (nx,ny,nz,3)
    flat = grid.reshape(-1, 3)
    # in chunks: an SDF of many primitives makes (points × primitives × 3) temporaries
    f = np.concatenate([sdf(flat[i:i + 16384]) for i in range(0, len(flat), 16384)]).reshape(grid.shape[:3])
    inside = f < 0
    n = np.array(f.shape)

    # a vertex in every cell whose corners change sign, at the mean of its edge crossings
    cf = np.stack([f[c[0]:n[0] - 1 + c[0], c[1]:n[1] - 1 + c[1], c[2]:n[2] - 1 + c[2]]
                   for c in _CORNERS], -1)                           # (cx,cy,cz,8)
    active = (cf.min(-1) < 0) & (cf.max(-1) >= 0)
    cell_idx = np.argwhere(active)                                   # (M,3)
    vals = cf[active]                                                # (M,8)
    fa, fb = vals[:, _EDGES[:, 0]], vals[:, _EDGES[:, 1]]            # (M,12)
    crosses = (fa < 0) != (fb < 0)
    t = np.where(crosses, fa / np.where(crosses, fa - fb, 1.0), 0.0)
    pa = _CORNERS[_EDGES[:, 0]]                                      # (12,3)
    pb = _CORNERS[_EDGES[:, 1]]
    local = pa[None] + t[..., None] * (pb - pa)[None]                # (M,12,3) in cell units
    local = (local * crosses[..., None]).sum(1) / crosses.sum(1, keepdims=True)
    verts = lo + (cell_idx + local) * step
    vid = -np.ones(active.shape, dtype=np.int64)
    vid[active] = np.arange(len(cell_idx))

    # a quad around every grid edge that changes sign, joining the 4 cells sharing it
    quads = []
    for axis in range(3):
        o1, o2 = [a for a in range(3) if a != axis]
        sl_a = [slice(None)] * 3
        sl_b = [slice(None)] * 3
        sl_a[axis] = slice(0, -1)
        sl_b[axis] = slice(1, None)
        ia, ib = inside[tuple(sl_a)], inside[tuple(sl_b)]
        edge = ia != ib
        idx = np.argwhere(edge)
        ok = (idx[:, o1] >= 1) & (idx[:, o2] >= 1) & (idx[:, o1] < n[o1] - 1) & (idx[:, o2] < n[o2] - 1)
        idx = idx[ok]
        flip = ia[edge][ok]
        cells = []
        for d1, d2 in ((1, 1), (0, 1), (0, 0), (1, 0)):
            c = idx.copy()
            c[:, o1] -= d1
            c[:, o2] -= d2
            cells.append(vid[c[:, 0], c[:, 1], c[:, 2]])
        q = np.stack(cells, 1)
        q[flip] = q[flip][:, ::-1]
        if axis == 1:                       # (x, z) is a left-handed pair around y
            q = q[:, ::-1]
        quads.append(q)
    quads = np.concatenate(quads)

    for _ in range(project_iters):          # pull vertices onto the surface (Newton steps)
        verts = verts - _newton_step(sdf, verts, step * 0.05)

    # split each quad along its shorter diagonal
    d02 = np.linalg.norm(verts[quads[:, 0]] - verts[quads[:, 2]], axis=1)
    d13 = np.linalg.norm(verts[quads[:, 1]] - verts[quads[:, 3]], axis=1)
    a = np.where((d02 <= d13)[:, None], quads[:, [0, 1, 2]], quads[:, [0, 1, 3]])
    b = np.where((d02 <= d13)[:, None], quads[:, [0, 2, 3]], quads[:, [1, 2, 3]])
    tris = np.concatenate([a, b])
    if signed_volume(verts, tris) < 0:
        tris = tris[:, ::-1]
    return verts, tris


def _newton_step(sdf, x: np.ndarray, h: float) -> np.ndarray:
    f0 = sdf(x)
    grad = np.stack([(sdf(x + h * e) - sdf(x - h * e)) / (2 * h) for e in np.eye(3)], -1)
    g2 = np.maximum((grad ** 2).sum(1, keepdims=True), 1e-12)
    return np.clip(f0[:, None] * grad / g2, -h * 10, h * 10)


def signed_volume(verts: np.ndarray, tris: np.ndarray) -> float:
    """Volume enclosed by a closed mesh (positive when triangles face outwards), m³."""
    a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)
