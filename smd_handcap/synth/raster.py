"""A vectorised z-buffer rasteriser for synthetic depth takes and tests (pure NumPy).

Camera convention: see `camera.py`. A pixel is covered by a triangle when its centre
(integer u, v) lies inside or on the triangle's edges in screen space. Depth is perspective
correct: 1/z is affine in screen coordinates over a planar triangle, so it is interpolated
with the screen-space barycentrics and inverted per pixel.

How it stays loop-free: the three edge functions are affine in (u, v), so on each pixel row
of a triangle the covered pixels form one interval of u. The intervals are solved for all
(triangle, row) pairs at once, then only covered pixels are enumerated with `np.repeat`, and
1/z (also affine in screen space) is evaluated per pixel. The z-buffer is a sort of int64
keys (pixel << 32 | float32 bits of z): positive floats order like their bit patterns, so the
first key of each pixel run is the nearest surface.
"""
from __future__ import annotations

import numpy as np

from ..depth.camera import Intrinsics


def rasterise(vertices_cam, triangles, intrinsics: Intrinsics, *, near: float = 1e-3,
              cull_backfaces: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Z-buffer a triangle mesh. vertices_cam (V,3) m, triangles (T,3) int.

    Returns (depth (H,W) float32 m with 0 = background, tri_index (H,W) int32 with -1 =
    background). Triangles with any vertex at z <= near are dropped (not clipped).
    `cull_backfaces` drops triangles whose vertices appear clockwise in the image, i.e. the
    far side of a mesh whose triangles are counter-clockwise seen from outside.
    """
    H, W = intrinsics.height, intrinsics.width
    depth = np.zeros(H * W, np.float32)
    tri_index = np.full(H * W, -1, np.int32)
    verts = np.asarray(vertices_cam, np.float64).reshape(-1, 3)
    tris = np.asarray(triangles, np.int64).reshape(-1, 3)
    if len(tris):
        uv, z = intrinsics.project_with_depth(verts)
        pix, zc, tc = _fragments(uv, z, tris, W, H, near, cull_backfaces)
        if len(pix):
            # Z-buffer: sort keys (pixel, depth bits); the first of each pixel run is nearest.
            key = (pix << 32) | zc.view(np.uint32).astype(np.int64)
            order = np.argsort(key)
            ps = pix[order]
            first = np.empty(len(ps), bool)
            first[0] = True
            np.not_equal(ps[1:], ps[:-1], out=first[1:])
            win = order[first]
            depth[pix[win]] = zc[win]
            tri_index[pix[win]] = tc[win]
    return depth.reshape(H, W), tri_index.reshape(H, W)


def render_depth(vertices_cam, triangles, intrinsics: Intrinsics, *, tri_label=None,
                 near: float = 1e-3, cull_backfaces: bool = False):
    """Depth image (H,W) float32 m (0 = background) of a mesh: vertices_cam (V,3) m,
    triangles (T,3) int.

    With `tri_label (T,) int` returns (depth, labels (H,W) int32) where labels holds the
    label of the visible triangle, -1 = background.
    """
    depth, tri_index = rasterise(vertices_cam, triangles, intrinsics, near=near,
                                 cull_backfaces=cull_backfaces)
    if tri_label is None:
        return depth
    tri_label = np.asarray(tri_label).reshape(-1)
    n_tris = len(np.asarray(triangles).reshape(-1, 3))
    if len(tri_label) != n_tris:
        raise ValueError(f"tri_label has {len(tri_label)} entries for {n_tris} triangles")
    labels = np.full(tri_index.shape, -1, np.int32)
    hit = tri_index >= 0
    labels[hit] = tri_label[tri_index[hit]]
    return depth, labels


def _fragments(uv, z, tris, W, H, near, cull_backfaces):
    """Every (pixel, depth, triangle) a mesh covers, before the z-buffer.

    uv (V,2) px, z (V,) m, tris (T,3). Returns (pix (N,) int64 flat index v*W+u,
    z (N,) float32 m, tri (N,) int64).

    Per triangle row the pixels inside all three edges form one interval of u, so the
    intervals are solved on (triangle, row) pairs and only covered pixels are enumerated.
    Per-vertex quantities are laid out (3, T) and combined row by row with np.minimum /
    np.maximum: much faster in NumPy than a reduction over a length-3 axis.
    """
    ti = np.ascontiguousarray(tris.T)                        # (3,T)
    px, py, zt = uv[:, 0][ti], uv[:, 1][ti], z[ti]           # (3,T) px, px, m
    # Signed doubled screen area; y points down, so > 0 is clockwise on screen.
    area2 = (px[1] - px[0]) * (py[2] - py[0]) - (py[1] - py[0]) * (px[2] - px[0])
    with np.errstate(invalid="ignore"):
        keep = (_min3(zt) > near) & (np.abs(area2) > 1e-12)
        if cull_backfaces:
            keep &= area2 < 0
        vlo = np.maximum(np.ceil(_min3(py)), 0)
        vhi = np.minimum(np.floor(_max3(py)), H - 1)
        keep &= (_max3(px) >= -0.5) & (_min3(px) <= W - 0.5) & (vhi >= vlo)
    ids = np.nonzero(keep)[0]
    px, py, zt, area2 = px[:, ids], py[:, ids], zt[:, ids], area2[ids]
    vlo = vlo[ids].astype(np.int64)
    nrows = vhi[ids].astype(np.int64) - vlo + 1

    # Barycentric of vertex k = edge function of the opposite edge (k+1 -> k+2) / area2,
    # written as b_k(u, v) = A_k u + B_k v + C_k, each (3,T').
    nxt, nxt2 = [1, 2, 0], [2, 0, 1]
    ax, ay, bx, by = px[nxt], py[nxt], px[nxt2], py[nxt2]
    A = (ay - by) / area2
    B = (bx - ax) / area2
    C = -(A * ax + B * ay)
    iz = 1.0 / zt                                            # (3,T') 1/m; 1/z is affine in (u, v)
    izA, izB, izC = (X[0] * iz[0] + X[1] * iz[1] + X[2] * iz[2] for X in (A, B, C))

    # Each edge k is the line u = slope_k v + icpt_k; it bounds the row's interval from
    # below where b_k grows with u (A_k > 0) and from above where A_k < 0. Edges along a
    # row (A_k = 0) lie at the triangle's top or bottom, already enforced by the row range.
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = (bx - ax) / (by - ay)
    icpt = ax - ay * slope
    # The 1e-7 px slack keeps centres exactly on a shared edge in both triangles (no cracks).
    lo_s, lo_i = np.where(A > 0, slope, 0.0), np.where(A > 0, icpt - 1e-7, -np.inf)
    hi_s, hi_i = np.where(A < 0, slope, 0.0), np.where(A < 0, icpt + 1e-7, np.inf)

    # (triangle, row) pairs.
    rt = np.repeat(np.arange(len(ids)), nrows)               # (R,) triangle of each row
    v = np.arange(len(rt)) - np.repeat(np.cumsum(nrows) - nrows, nrows) + vlo[rt]
    vf = v.astype(np.float64)
    lo = _max3([lo_s[k][rt] * vf + lo_i[k][rt] for k in range(3)])  # (R,) px
    hi = _min3([hi_s[k][rt] * vf + hi_i[k][rt] for k in range(3)])
    ulo = np.maximum(np.ceil(lo), 0)
    uhi = np.minimum(np.floor(hi), W - 1)
    width = np.where(uhi >= ulo, uhi - ulo + 1, 0).astype(np.int64)
    ulo = np.where(width > 0, ulo, 0)

    # Covered pixels: 1/z at each row's first pixel, then steps of izA along the row.
    n = int(width.sum())
    row = np.repeat(np.arange(len(rt)), width)               # (N,) row of each pixel
    du = np.arange(n) - np.repeat(np.cumsum(width) - width, width)
    iz_row = izA[rt] * ulo + izB[rt] * vf + izC[rt]          # (R,) 1/m
    t = rt[row]
    inv_z = iz_row[row] + izA[t] * du
    pix = (v * W + ulo.astype(np.int64))[row] + du
    return pix, (1.0 / inv_z).astype(np.float32), ids[t]


def _min3(x):
    """Element-wise minimum of three rows x[0], x[1], x[2]."""
    return np.minimum(np.minimum(x[0], x[1]), x[2])


def _max3(x):
    """Element-wise maximum of three rows x[0], x[1], x[2]."""
    return np.maximum(np.maximum(x[0], x[1]), x[2])


def render_plane(intrinsics: Intrinsics, point, normal) -> np.ndarray:
    """Depth (H,W) float32 m of the infinite plane through `point` (3,) m with `normal` (3,).

    Analytic ray-plane intersection per pixel centre; 0 where the plane is behind the camera
    or parallel to the ray.
    """
    n = np.asarray(normal, np.float64)
    rays = intrinsics.ray_directions()                       # (H,W,3), z = 1
    denom = rays @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        z = float(n @ np.asarray(point, np.float64)) / denom
    z = np.where(np.isfinite(z) & (z > 0), z, 0.0)
    return z.astype(np.float32)


def composite(*depths) -> np.ndarray:
    """Per pixel the nearest non-zero depth of several (H,W) m images (0 = nothing)."""
    if not depths:
        raise ValueError("composite needs at least one depth image")
    stack = np.stack([np.asarray(d, np.float32) for d in depths])
    stack = np.where(stack > 0, stack, np.inf)
    out = stack.min(axis=0)
    out[np.isinf(out)] = 0.0
    return out


def cylinder_mesh(p0, p1, r0: float, r1: float, segments: int = 16):
    """Closed tapered cylinder from p0 (3,) m (radius r0) to p1 (3,) m (radius r1).

    Returns (vertices (2*segments+2, 3) m, triangles (4*segments, 3) int64), wound
    counter-clockwise seen from outside (outward normals). Vertex layout: ring at p0, ring
    at p1, then the two cap centres.
    """
    p0 = np.asarray(p0, np.float64)
    p1 = np.asarray(p1, np.float64)
    axis = p1 - p0
    length = np.linalg.norm(axis)
    if length == 0:
        raise ValueError("cylinder_mesh: p0 and p1 coincide")
    if segments < 3:
        raise ValueError("cylinder_mesh: need at least 3 segments")
    a = axis / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)                                      # (e1, e2, a) right-handed
    t = np.arange(segments) * (2 * np.pi / segments)
    ring = np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2  # (S,3) unit
    verts = np.concatenate([p0 + r0 * ring, p1 + r1 * ring, [p0, p1]])
    S = segments
    i = np.arange(S)
    j = (i + 1) % S
    c0, c1 = 2 * S, 2 * S + 1
    side = np.concatenate([np.stack([i, j, S + j], 1), np.stack([i, S + j, S + i], 1)])
    cap0 = np.stack([np.full(S, c0), j, i], 1)                # faces -a
    cap1 = np.stack([np.full(S, c1), S + i, S + j], 1)        # faces +a
    return verts, np.concatenate([side, cap0, cap1]).astype(np.int64)
