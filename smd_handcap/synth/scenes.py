"""Scenes as real captures have them, around any posable hand (other_hands.OtherHand).

A scene is the hand and its forearm plus the layers a real capture puts near them, each
rendered to depth and composited (raster.composite: the nearest surface wins):

- plain:        forearm and a far wall (the benchmark's world, for comparison);
- desk_top:     a desk under the palm, touching the hand at its lowest point over the take,
                the forearm lying on it, the camera looking straight down;
- desk_oblique: the same desk and hand tilted 50° to the camera;
- body:         the torso 5-30 cm behind the hand, the upper arm joining the forearm to it;
- object:       a held cylinder (a bottle) across the palm, between thumb and fingers;
- ego:          an egocentric camera above and behind the hand: back of the hand to the
                camera, fingers pointing away, the forearm running out of the image's
                bottom edge, a table below with things on it;
- sleeve:       a loose sleeve over the forearm up to 2-4 cm from the wrist;
- head:         a head (ellipsoid) 8-15 cm beside and 5-15 cm behind the hand;
- second_hand:  another hand, open, 12-16 cm beside this one;
- clutter:      boxes and cylinders at the hand's depth, 9-20 cm from it in the image.

`scene_poses(scene, params)` sets the hand's global pose for the scene (desk and ego
scenes hold the palm as they need it and keep the motion's wrist turns as a small wobble),
`SceneTake` renders one frame at a time. All geometry in camera space, metres.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..depth.camera import Intrinsics
from ..model import dofs, kinematics
from ..model.default_hand import default_hand
from ..model.hand_model import palm_normal
from . import raster
from .other_hands import OtherHand

SCENES = ("plain", "desk_top", "desk_oblique", "body", "object", "ego", "sleeve", "head",
          "second_hand", "clutter")
_P = dofs.PARAM_INDEX
_K = dofs.KEYPOINT_NAMES

# the hand's base palm rotation (rz, rx, ry) rad and translation m per scene; None keeps the motion's
_BASE = {
    "desk_top": ((0.0, np.deg2rad(-5), np.pi), (0.0, 0.02, 0.50)),
    "desk_oblique": ((0.0, np.deg2rad(-50), np.pi), (0.0, 0.04, 0.50)),
    "ego": ((0.0, np.deg2rad(-40), np.pi), (0.0, 0.05, 0.40)),
}
WOBBLE = 0.3     # share of the motion's own wrist turns kept where a scene sets the palm


def scene_poses(scene: str, params: np.ndarray) -> np.ndarray:
    """(F,26) the motion's poses `params (F,26)` placed for `scene`."""
    if scene not in SCENES:
        raise ValueError(f"unknown scene {scene!r}; choose from {', '.join(SCENES)}")
    p = np.array(params, float)
    if scene in _BASE:
        rot, t = _BASE[scene]
        wobble = p[:, dofs.ROTATION] - p[:, dofs.ROTATION].mean(0)
        p[:, dofs.ROTATION] = np.asarray(rot) + WOBBLE * wobble
        p[:, dofs.TRANSLATION] = np.asarray(t) + WOBBLE * (p[:, dofs.TRANSLATION] - p[:, dofs.TRANSLATION].mean(0))
    return dofs.constrain(p)


# ---- mesh primitives ---------------------------------------------------------------------

def box_mesh(centre, half, rotation=None):
    """Closed box: vertices (8,3) m, triangles (12,3), counter-clockwise from outside."""
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    rot = np.eye(3) if rotation is None else np.asarray(rotation, float)
    verts = np.asarray(centre, float) + (signs * np.asarray(half, float)) @ rot.T
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tris = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    return verts, np.array(tris, np.int64)


def ellipsoid_mesh(centre, radii, rings: int = 16, segments: int = 24):
    """UV ellipsoid: vertices (V,3) m, triangles (T,3)."""
    th = np.linspace(0, np.pi, rings + 1)
    ph = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    t, f = np.meshgrid(th, ph, indexing="ij")
    unit = np.stack([np.sin(t) * np.cos(f), np.sin(t) * np.sin(f), np.cos(t)], -1).reshape(-1, 3)
    verts = np.asarray(centre, float) + unit * np.asarray(radii, float)
    i, j = np.meshgrid(np.arange(rings), np.arange(segments), indexing="ij")
    a = i * segments + j
    b = i * segments + (j + 1) % segments
    tris = np.concatenate([np.stack([a, a + segments, b], -1).reshape(-1, 3),
                           np.stack([b, a + segments, b + segments], -1).reshape(-1, 3)])
    return verts, tris.astype(np.int64)


def render_disc_plane(intr: Intrinsics, point, normal, centre, radius: float) -> np.ndarray:
    """Depth (H,W) m of the plane through `point` with `normal`, kept within `radius` m of
    `centre` (a finite desk or torso); 0 elsewhere."""
    z = raster.render_plane(intr, point, normal)
    pts = intr.ray_directions() * z[..., None]
    keep = (z > 0) & (np.linalg.norm(pts - np.asarray(centre, float), axis=-1) < radius)
    return np.where(keep, z, 0.0).astype(np.float32)


def _volar(hand: OtherHand, kp: np.ndarray) -> np.ndarray:
    """(3,) unit normal out of the palm of posed keypoints kp (21,3)."""
    return palm_normal(kp, hand.side)


def _forearm_axis(kp: np.ndarray) -> np.ndarray:
    back = kp[0] - kp[_K.index("middle_mcp")]
    return back / np.linalg.norm(back)


@dataclass
class SceneTake:
    """One scene around `hand` over a take's poses `params (F,26)` (already `scene_poses`),
    with its fixed props drawn from `seed`. `frame(i)` renders frame i's clean depth."""

    scene: str
    hand: OtherHand
    params: np.ndarray
    intr: Intrinsics
    seed: int = 0
    props: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.scene not in SCENES:
            raise ValueError(f"unknown scene {self.scene!r}")
        rng = np.random.default_rng(self.seed + 7919)
        kp = self.hand.keypoints(self.params)                       # (F,21,3)
        self.keypoints = kp
        c0 = kp[0].mean(0)
        self.props = {"r_forearm": 0.022 * self.hand.hand_length / 0.18}
        if self.scene in ("desk_top", "desk_oblique", "ego"):
            n = _volar(self.hand, kp[0])
            lowest = max(float(np.max((self.hand.vertices(p) - kp[0][0]) @ n)) for p in self.params[::3])
            drop = 0.0 if self.scene != "ego" else rng.uniform(0.10, 0.16)
            self.props.update(desk_normal=n, desk_point=kp[0][0] + n * (lowest + drop), desk_centre=c0)
        if self.scene == "ego":
            self.props["things"] = self._things(rng, c0, 3, on_desk=True)
        if self.scene == "body":
            self.props["torso_z"] = float(kp[:, :, 2].max() + rng.uniform(0.05, 0.30))
            self.props["shoulder"] = np.array([c0[0] + rng.choice([-1, 1]) * rng.uniform(0.12, 0.2),
                                               c0[1] + 0.1, 0.0])
        if self.scene == "sleeve":
            self.props["cuff"] = float(rng.uniform(0.02, 0.04))
            self.props["r_sleeve"] = float(rng.uniform(0.042, 0.055))
        if self.scene == "head":
            side = rng.choice([-1, 1])
            self.props["head_centre"] = c0 + np.array([side * rng.uniform(0.08, 0.15) + side * 0.09, -0.03,
                                                       rng.uniform(0.05, 0.15) + 0.08])
        if self.scene == "second_hand":
            other = "left" if self.hand.side == "right" else "right"
            self.props["other"] = default_hand(other)
            p2 = np.zeros(dofs.N_PARAMS)
            side = -1 if other == "left" else 1
            p2[dofs.TRANSLATION] = c0 + np.array([side * rng.uniform(0.12, 0.16), 0.05, rng.uniform(-0.02, 0.05)])
            p2[_P["palm_rz"]] = side * np.deg2rad(20)
            self.props["other_params"] = p2
        if self.scene == "clutter":
            self.props["things"] = self._things(rng, c0, int(rng.integers(3, 6)), on_desk=False)

    def add_clutter(self, rng: np.random.Generator, n: int) -> None:
        """n more boxes or cylinders at the hand's depth, 9-20 cm from it (the clutter scene's
        props), in any scene: the part classifier's training puts them beside every kind of hand."""
        self.props["things"] = self.props.get("things", []) + self._things(rng, self.keypoints[0].mean(0), n, False)

    def _things(self, rng, c0, n, on_desk):
        """n boxes or cylinders around c0 (3,): 9-20 cm away across the image."""
        out = []
        for k in range(n):
            ang = rng.uniform(0, 2 * np.pi)
            d = rng.uniform(0.09, 0.20)
            centre = c0 + np.array([np.cos(ang) * d, np.sin(ang) * d * 0.6, rng.uniform(-0.03, 0.03)])
            if on_desk:
                nrm = self.props["desk_normal"]
                centre = centre + nrm * (float((self.props["desk_point"] - centre) @ nrm) - 0.03)
            if rng.random() < 0.5:
                out.append(box_mesh(centre, rng.uniform(0.015, 0.04, 3)))
            else:
                axis = rng.normal(size=3)
                axis *= rng.uniform(0.03, 0.07) / np.linalg.norm(axis)
                out.append(raster.cylinder_mesh(centre - axis, centre + axis, *(rng.uniform(0.01, 0.03, 1).repeat(2))))
        return out

    def __len__(self) -> int:
        return len(self.params)

    def hand_depth(self, i: int) -> np.ndarray:
        """(H,W) m: the hand alone at frame i (0 = none)."""
        return raster.render_depth(self.hand.vertices(self.params[i]), self.hand.triangles, self.intr)

    def frame(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(depth (H,W) m clean, hand_mask (H,W) bool where the hand is the nearest surface)."""
        layers = self.layers(i)
        hand = layers[0][0]
        depth = raster.composite(*(d for d, _ in layers))
        mask = (hand > 0) & (np.abs(depth - hand) < 1e-6)
        return depth, mask

    def layers(self, i: int, hand_labels=None) -> list[tuple[np.ndarray, object]]:
        """Frame i's surfaces, the hand first: [(depth (H,W) m, label)], label the layer's
        kind ('forearm' | 'other') or, for the hand with `hand_labels (T,) int`, its (H,W)
        int32 per-pixel triangle labels (-1 = none; else None). The frame is their composite."""
        intr, pr = self.intr, self.props
        kp = self.keypoints[i]
        if hand_labels is None:
            layers = [(self.hand_depth(i), None)]
        else:
            layers = [raster.render_depth(self.hand.vertices(self.params[i]), self.hand.triangles, intr,
                                          tri_label=hand_labels)]
        wrist, back = kp[0], _forearm_axis(kp)
        r = pr["r_forearm"]
        elbow = wrist + back * (0.40 if self.scene == "ego" else 0.27)
        if self.scene in ("desk_top", "desk_oblique"):
            # the forearm runs down from the wrist to lie on the desk at the elbow
            n = pr["desk_normal"]
            along = back - n * (back @ n)
            along /= np.linalg.norm(along)
            height = float((pr["desk_point"] - wrist) @ n)
            elbow = wrist + along * 0.27 + n * (height - 1.35 * r)
            v, t = raster.cylinder_mesh(wrist + back * 0.012, elbow, r, 1.35 * r, 20)
        else:
            v, t = raster.cylinder_mesh(wrist + back * 0.012, elbow, r, 1.35 * r, 20)
        layers.append((raster.render_depth(v, t, intr), "forearm"))
        if "desk_normal" in pr:
            layers.append((render_disc_plane(intr, pr["desk_point"], pr["desk_normal"], pr["desk_centre"], 0.6),
                           "other"))
        if self.scene == "body":
            z = pr["torso_z"]
            v, t = box_mesh([pr["shoulder"][0] * 0.3, kp[0][1] + 0.15, z + 0.1], [0.2, 0.3, 0.1])
            layers.append((raster.render_depth(v, t, intr), "other"))
            shoulder = np.array([pr["shoulder"][0], pr["shoulder"][1] - 0.1, z + 0.02])
            v, t = raster.cylinder_mesh(elbow, shoulder, 1.35 * r, 1.6 * r, 20)
            layers.append((raster.render_depth(v, t, intr), "forearm"))      # the upper arm
        if self.scene == "object":
            across = kp[_K.index("little_mcp")] - kp[_K.index("index_mcp")]
            across /= np.linalg.norm(across)
            n = _volar(self.hand, kp)
            centre = kp[[0, 5, 9, 13, 17]].mean(0) * 0.5 + kp[9] * 0.5 + n * 0.03
            v, t = raster.cylinder_mesh(centre - across * 0.09, centre + across * 0.06, 0.028, 0.028, 24)
            layers.append((raster.render_depth(v, t, intr), "other"))
        if self.scene == "sleeve":
            v, t = raster.cylinder_mesh(wrist + back * pr["cuff"], wrist + back * 0.3,
                                        pr["r_sleeve"], pr["r_sleeve"] * 1.1, 24)
            layers.append((raster.render_depth(v, t, intr), "forearm"))
        if self.scene == "head":
            v, t = ellipsoid_mesh(pr["head_centre"], [0.075, 0.10, 0.085])
            layers.append((raster.render_depth(v, t, intr), "other"))
        if self.scene == "second_hand":
            m, p2 = pr["other"], pr["other_params"]
            layers.append((raster.render_depth(kinematics.skin(m, p2), m.triangles, intr, cull_backfaces=True),
                           "other"))
            k2 = kinematics.keypoints(m, p2)
            v, t = raster.cylinder_mesh(k2[0] + _forearm_axis(k2) * 0.012, k2[0] + _forearm_axis(k2) * 0.28,
                                        0.025, 0.034, 20)
            layers.append((raster.render_depth(v, t, intr), "other"))
        for v, t in pr.get("things", []):
            layers.append((raster.render_depth(v, t, intr), "other"))
        # a far wall behind everything (the room)
        layers.append((raster.render_plane(intr, np.array([0.0, 0.0, 1.1]), np.array([0.05, -0.1, -1.0])), "other"))
        return layers
