"""Sensor artefacts of real depth cameras, beside sensor.py's noise model.

`RealSensorModel.apply(clean (H,W) m, rng, fx)` adds, on top of `SensorModel` (axial noise,
dropout, holes at silhouettes; its far-side band is kept, not removed, so that flying
pixels can be there):

1. ToF multipath near surfaces: light bounced off a nearby surface behind a pixel makes it
   read farther. Each pixel is pushed back by `multipath` × (the mean depth of the surface
   within `multipath_px` px that lies 0-`multipath_reach` m behind it − its own depth).
   Pixels with nothing close behind them are unchanged.
2. Flying pixels at depth edges: in the `flying_band`-px band on the far side of a step
   larger than `edge_threshold`, a pixel reads, with probability `flying_prob`, a depth
   drawn uniformly between the near and the far surface (mixed returns).
3. Structured-light depth steps: depth comes from disparity d = fx·b / z quantised to
   1/`subpixel` px, so z takes discrete values whose spacing grows as z² (about
   z² / (fx b subpixel): 4-9 mm at 1 m for fx 580-280 px, b = 5 cm, subpixel 8).
4. Holes on grazing surfaces: where the surface normal is more than `grazing_deg` from the
   viewing ray, the pixel reads 0 with probability rising linearly to 1 at 90°.
5. Holes on dark surfaces: a smooth random albedo field (blurred noise) below
   `dark_fraction`'s quantile marks dark patches (hair, a dark sleeve, a black object);
   they read 0 with probability `dark_hole_prob`.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from .sensor import SensorModel, edge_masks


@dataclass
class RealSensorModel:
    """Parameters of the artefacts (see the module docstring); `apply` returns depth (H,W) m."""

    base: SensorModel = field(default_factory=lambda: SensorModel(quantisation=0.0))
    multipath: float = 0.25            # share of the gap to the surface behind
    multipath_px: int = 9              # window half-size, px
    multipath_reach: float = 0.06      # m: surfaces farther behind do not count
    flying_prob: float = 0.3
    flying_band: int = 1               # px
    edge_threshold: float = 0.02       # m
    baseline: float = 0.05             # m (structured light); 0 = no disparity quantisation
    subpixel: float = 8.0              # disparity steps per px
    grazing_deg: float = 72.0
    dark_fraction: float = 0.04        # share of the image that is dark
    dark_hole_prob: float = 0.8
    dark_blob_px: float = 6.0          # blur sigma of the albedo field, px

    def apply(self, depth_m, rng: np.random.Generator, fx: float) -> np.ndarray:
        clean = np.nan_to_num(np.asarray(depth_m, np.float32), nan=0.0)
        valid = clean > 0
        shape = clean.shape
        u_fly = rng.random(shape, dtype=np.float32)
        u_mix = rng.random(shape, dtype=np.float32)
        u_graze = rng.random(shape, dtype=np.float32)
        u_dark = rng.random(shape, dtype=np.float32)
        albedo = cv2.GaussianBlur(rng.standard_normal(shape, dtype=np.float32), (0, 0), self.dark_blob_px)

        z = clean + multipath_bias(clean, self.multipath, self.multipath_px, self.multipath_reach)
        z = self.base_model().apply(z, rng)
        far_band, _ = edge_masks(clean, self.edge_threshold, self.flying_band)
        near = nearest_within(clean, self.flying_band)
        fly = far_band & (u_fly < self.flying_prob)
        z = np.where(fly, near + u_mix * (clean - near), z)
        if self.baseline > 0:
            z = disparity_steps(z, fx, self.baseline, self.subpixel)
        graze = grazing_angle_deg(clean, fx)
        p_graze = np.clip((graze - self.grazing_deg) / max(90.0 - self.grazing_deg, 1e-6), 0, 1)
        holes = u_graze < p_graze
        if self.dark_fraction > 0:
            dark = albedo < np.quantile(albedo, self.dark_fraction)
            holes |= dark & (u_dark < self.dark_hole_prob)
        return np.where(valid & ~holes & (z > 0), z, 0.0).astype(np.float32)

    def base_model(self) -> SensorModel:
        """The underlying noise model with its far-side band kept (flying pixels go there)."""
        return replace(self.base, flying_band=0)


def nearest_within(depth_m, band: int) -> np.ndarray:
    """(H,W) m the nearest valid depth within `band` px (8-connected), 0 where none."""
    d = np.asarray(depth_m, np.float32)
    far = np.where(d > 0, d, np.float32(1e9)).astype(np.float32)
    out = cv2.erode(far, np.ones((2 * band + 1, 2 * band + 1), np.uint8))
    return np.where(out < 1e8, out, 0.0).astype(np.float32)


def multipath_bias(depth_m, strength: float, half: int, reach: float) -> np.ndarray:
    """(H,W) m >= 0: `strength` × (mean depth of the pixels within `half` px lying 0-`reach`
    m behind each pixel − its depth); 0 where nothing is close behind."""
    d = np.asarray(depth_m, np.float32)
    if strength <= 0:
        return np.zeros_like(d)
    k = 2 * half + 1
    acc = np.zeros_like(d)
    cnt = np.zeros_like(d)
    pad = cv2.copyMakeBorder(d, half, half, half, half, cv2.BORDER_CONSTANT, value=0)
    h, w = d.shape
    for dy in range(0, k, 3):                 # a sparse window: 1/9 of the offsets is enough
        for dx in range(0, k, 3):
            nb = pad[dy:dy + h, dx:dx + w]
            gap = nb - d
            behind = (nb > 0) & (gap > 0.004) & (gap < reach)
            acc += np.where(behind, gap, 0.0)
            cnt += behind
    mean_gap = np.where(cnt > 0, acc / np.maximum(cnt, 1), 0.0)
    share = cnt / float(len(range(0, k, 3)) ** 2)
    return np.where(d > 0, strength * mean_gap * share, 0.0).astype(np.float32)


def disparity_steps(depth_m, fx: float, baseline: float, subpixel: float) -> np.ndarray:
    """(H,W) m depth re-quantised through disparity fx·b/z in steps of 1/subpixel px."""
    d = np.asarray(depth_m, np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        disp = np.round(fx * baseline / d * subpixel) / subpixel
        z = fx * baseline / disp
    return np.where((d > 0) & (disp > 0), z, 0.0).astype(np.float32)


def grazing_angle_deg(depth_m, fx: float) -> np.ndarray:
    """(H,W) deg between the surface normal (from the depth's gradient) and the viewing ray;
    0 where the gradient cannot be taken (no data next to the pixel)."""
    d = np.asarray(depth_m, np.float32)
    gy, gx = np.gradient(d)
    # a pixel step is z / fx metres across: the surface's slopes in depth per metre
    with np.errstate(divide="ignore", invalid="ignore"):
        sx, sy = gx * fx / d, gy * fx / d
    ang = np.degrees(np.arctan(np.hypot(sx, sy)))
    ok = cv2.erode((d > 0).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    return np.where(ok & np.isfinite(ang), ang, 0.0)
