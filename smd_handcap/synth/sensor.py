"""A depth-camera noise model that turns clean rendered depth into sensor-like depth.

Effects, in the order applied (all vectorised; depth in metres, 0 = no data):

1. Edge artefacts, found on the clean input. Across a depth step larger than
   `edge_threshold` a real sensor returns 'flying pixels' between the two surfaces; drivers
   filter them out, so the `flying_band`-pixel band on the far side of the step is removed.
   Pixels on the near side (including a silhouette against no data) are dropped with
   probability `edge_hole_prob`, as structured-light and ToF sensors lose them.
2. Axial noise: z + N(0, sigma(z)^2), sigma(z) = sigma_at_half_metre * (z / 0.5)^2, the
   quadratic growth of structured-light / ToF sensors.
3. Quantisation to steps of `quantisation` metres (1 mm = a millimetre PNG).
4. Range: readings outside [min_range, max_range] become 0.
5. Random dropout: each remaining pixel is set to 0 with probability `dropout`.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

_FAR = np.float32(1e9)  # stands in for 'no data' in the min/max filters (finite for cv2)


@dataclass
class SensorModel:
    """Parameters of the noise model; `apply(depth_m, rng)` returns noisy depth (H,W) m."""

    sigma_at_half_metre: float = 0.0015   # m, axial noise sigma at z = 0.5 m
    quantisation: float = 0.001           # m per step; 0 = none
    dropout: float = 0.03                 # probability a valid pixel reads 0
    edge_holes: bool = True
    edge_threshold: float = 0.02          # m, a neighbour step larger than this is an edge
    edge_hole_prob: float = 0.5           # probability a near-side edge pixel reads 0
    flying_band: int = 1                  # px removed on the far side of an edge
    min_range: float = 0.1                # m
    max_range: float = 4.0                # m

    def sigma(self, z):
        """Axial noise sigma (m) at depth z (m)."""
        return self.sigma_at_half_metre * (np.asarray(z) / 0.5) ** 2

    def apply(self, depth_m, rng: np.random.Generator) -> np.ndarray:
        """Clean depth (H,W) m (0 or NaN = no data) -> new noisy depth (H,W) float32 m.

        Deterministic for a given generator state: the same arrays are drawn every call.
        """
        clean = np.nan_to_num(np.asarray(depth_m, np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        if clean.ndim != 2:
            raise ValueError(f"depth must be (H,W), got shape {clean.shape}")
        valid = clean > 0
        # Fixed-shape draws in a fixed order keep results reproducible per seed.
        gauss = rng.standard_normal(clean.shape, dtype=np.float32)
        u_edge = rng.random(clean.shape, dtype=np.float32)
        u_drop = rng.random(clean.shape, dtype=np.float32)

        drop = np.zeros(clean.shape, bool)
        if self.edge_holes:
            far_band, near_edge = edge_masks(clean, self.edge_threshold, self.flying_band)
            drop |= far_band | (near_edge & (u_edge < self.edge_hole_prob))

        z = clean + gauss * self.sigma(clean).astype(np.float32)
        if self.quantisation > 0:
            z = np.round(z / self.quantisation) * self.quantisation
        drop |= (z < self.min_range) | (z > self.max_range)
        drop |= u_drop < self.dropout
        return np.where(valid & ~drop, z, 0.0).astype(np.float32)


def edge_masks(depth_m, threshold: float, band: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Depth-discontinuity masks of depth (H,W) m (0 = no data).

    Returns (far_band, near_edge), both (H,W) bool over valid pixels:
    far_band - within `band` px (8-connected) of a surface nearer by more than `threshold`;
    near_edge - next to a surface farther by more than `threshold`, or to a no-data pixel.
    """
    d = np.asarray(depth_m, np.float32)
    valid = d > 0
    as_far = np.where(valid, d, _FAR).astype(np.float32)
    far_band = np.zeros(d.shape, bool)
    if band > 0:
        nearest = cv2.erode(as_far, np.ones((2 * band + 1, 2 * band + 1), np.uint8))
        far_band = valid & (d - nearest > threshold)
    # No-data neighbours count as infinitely far, so silhouettes are near-side edges.
    farthest = cv2.dilate(as_far, np.ones((3, 3), np.uint8))
    near_edge = valid & (farthest - d > threshold)
    return far_band, near_edge
