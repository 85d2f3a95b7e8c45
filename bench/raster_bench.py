"""Milliseconds per `render_depth` of a hand-sized mesh (~3000 vertices, ~6000 triangles).

Run: .venv/bin/python bench/raster_bench.py   (from the repo root)
The mesh is a palm ellipsoid plus five finger ellipsoids at 0.45 m, about the size of a
hand in front of a depth camera, with a label per part.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from smd_handcap.depth.camera import Intrinsics  # noqa: E402
from smd_handcap.synth.raster import render_depth  # noqa: E402


def ellipsoid(centre, radii, n_lat, n_lon):
    """Closed lat-long ellipsoid: vertices (V,3) m, triangles (T,3)."""
    lat = np.linspace(0, np.pi, n_lat)[1:-1]
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    ring = np.stack([np.sin(la) * np.cos(lo), np.sin(la) * np.sin(lo), np.cos(la)], -1)
    v = np.concatenate([[[0, 0, 1.0]], ring.reshape(-1, 3), [[0, 0, -1.0]]])
    v = v * radii + centre
    R, L = len(lat), n_lon
    idx = 1 + np.arange(R * L).reshape(R, L)
    i, j = idx[:-1], np.roll(idx[:-1], -1, axis=1)
    k, m = idx[1:], np.roll(idx[1:], -1, axis=1)
    quads = np.concatenate([np.stack([i, k, j], -1).reshape(-1, 3),
                            np.stack([j, k, m], -1).reshape(-1, 3)])
    top = np.stack([np.zeros(L, int), idx[0], np.roll(idx[0], -1)], -1)
    bot = np.stack([np.full(L, len(v) - 1), np.roll(idx[-1], -1), idx[-1]], -1)
    return v, np.concatenate([quads, top, bot])


def hand_mesh():
    parts = [((0.0, 0.0, 0.45), (0.045, 0.05, 0.015), 36, 40)]
    for k, x in enumerate((-0.035, -0.012, 0.01, 0.03)):
        parts.append(((x, -0.09, 0.445), (0.009, 0.045, 0.009), 22, 16))
    parts.append(((-0.06, 0.0, 0.44), (0.03, 0.012, 0.011), 22, 16))
    verts, tris, labels, off = [], [], [], 0
    for lab, (c, r, nl, nn) in enumerate(parts):
        v, t = ellipsoid(np.array(c), np.array(r), nl, nn)
        verts.append(v)
        tris.append(t + off)
        labels.append(np.full(len(t), lab))
        off += len(v)
    return np.concatenate(verts), np.concatenate(tris), np.concatenate(labels)


def bench(width, height, repeats=50, cull_backfaces=False):
    V, T, L = hand_mesh()
    K = Intrinsics.default(width, height)
    render_depth(V, T, K, tri_label=L)  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        d, lab = render_depth(V, T, K, tri_label=L, cull_backfaces=cull_backfaces)
        times.append(time.perf_counter() - t0)
    ms = 1000 * np.array(times)
    print(f"{width}x{height}{' culled' if cull_backfaces else ''}: {len(V)} vertices, "
          f"{len(T)} triangles, {int((d > 0).sum())} px covered: "
          f"median {np.median(ms):.2f} ms, min {ms.min():.2f} ms per render")
    return float(np.median(ms))


if __name__ == "__main__":
    for w, h in ((320, 240), (640, 480)):
        bench(w, h)
        bench(w, h, cull_backfaces=True)
