"""Hands the tracker was not built from, posed by the tracker's 26 parameters.

Two kinds:
- `webxr_hand(path)`: a rigged glTF hand (the WebXR generic hands, MIT) read by `gltf.py`.
  Its 25 joints are mapped onto the tracker's 16 parts (the finger metacarpals move with
  the palm, a tip joint with its distal phalanx); the joint axes come from the hand's own
  geometry (hand_model.derive_joint_axes), so a parameter vector bends this hand's joints
  as it would bend the built-in hand's. The mesh is skinned with the file's own weights and
  inverse bind matrices: joint j's skinning matrix is G_j · IBM_j, G_j its posed world
  matrix (camera space), which follows its part rigidly.
- `varied_hand(shape)`: `varied.py`'s procedural hands far from the default one.

Both are scored against their own joints (`OtherHand.keypoints`, MediaPipe order): the
WebXR joint positions, or the varied hand's bone heads and tips. The tracker's model puts
its keypoints elsewhere on a hand (its wrist, its thumb's CMC); that offset is part of the
error, as it would be on a real hand.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..model import dofs, kinematics
from ..model.hand_model import HandModel, assemble, palm_normal
from .gltf import SkinnedMesh, load_skinned_mesh

_WEBXR_DIGIT = {"thumb": "thumb", "index": "index-finger", "middle": "middle-finger",
                "ring": "ring-finger", "little": "pinky-finger"}
# the model part each WebXR joint moves with
WEBXR_PART = {"wrist": "palm", "thumb-metacarpal": "thumb1", "thumb-phalanx-proximal": "thumb2",
              "thumb-phalanx-distal": "thumb3", "thumb-tip": "thumb3"}
for _d in dofs.FINGERS:
    _w = _WEBXR_DIGIT[_d]
    WEBXR_PART.update({f"{_w}-metacarpal": "palm", f"{_w}-phalanx-proximal": f"{_d}1",
                       f"{_w}-phalanx-intermediate": f"{_d}2", f"{_w}-phalanx-distal": f"{_d}3",
                       f"{_w}-tip": f"{_d}3"})
# MediaPipe order (dofs.KEYPOINT_NAMES): the WebXR joint at each keypoint
WEBXR_KEYPOINTS = ("wrist", "thumb-metacarpal", "thumb-phalanx-proximal", "thumb-phalanx-distal",
                   "thumb-tip") + tuple(
    f"{_WEBXR_DIGIT[d]}-{j}" for d in dofs.FINGERS
    for j in ("phalanx-proximal", "phalanx-intermediate", "phalanx-distal", "tip"))


@dataclass(frozen=True, eq=False)
class OtherHand:
    """A hand to render: `model` poses it (its parts, joint axes and keypoints), and, for a
    glTF hand, `mesh` is skinned with the file's own weights (else the model's mesh)."""

    name: str
    model: HandModel
    mesh: SkinnedMesh | None = None

    @property
    def side(self) -> str:
        return self.model.side

    @property
    def triangles(self) -> np.ndarray:
        return self.model.triangles if self.mesh is None else self.mesh.triangles

    def joint_matrices(self, params: np.ndarray) -> np.ndarray:
        """(J,4,4) every glTF joint's posed world matrix in camera space at params (26,)."""
        if self.mesh is None:
            raise ValueError(f"{self.name}: not a glTF hand")
        posed = kinematics.pose_bones(self.model, params)             # (B,4,4) camera
        follow = posed @ np.linalg.inv(self.model.bone_rest)          # (B,4,4) rig -> camera
        part = _joint_parts(self.mesh)
        return follow[part] @ self.mesh.bind_world

    def vertices(self, params: np.ndarray) -> np.ndarray:
        """(V,3) m camera space: the mesh posed at params (26,) by linear blend skinning."""
        if self.mesh is None:
            return kinematics.skin(self.model, params)
        skinning = self.joint_matrices(params) @ self.mesh.inverse_bind     # (J,4,4)
        m = self.mesh
        v = np.concatenate([m.positions, np.ones((len(m.positions), 1))], 1)  # (V,4)
        per = np.einsum("vkij,vj->vki", skinning[m.joints][..., :3, :], v)    # (V,4,3)
        return np.einsum("vk,vki->vi", m.weights, per)

    def keypoints(self, params: np.ndarray) -> np.ndarray:
        """(...,21,3) m: this hand's own joints in MediaPipe order at params (...,26)."""
        return kinematics.keypoints(self.model, params)

    @property
    def hand_length(self) -> float:
        """m, wrist to middle fingertip at rest."""
        k = self.model.keypoint_rest
        return float(np.linalg.norm(k[dofs.KEYPOINT_NAMES.index("middle_tip")] - k[0]))


def _joint_parts(mesh: SkinnedMesh) -> np.ndarray:
    """(J,) model part index each glTF joint moves with."""
    return np.array([dofs.BONE_INDEX[WEBXR_PART[n]] for n in mesh.joint_names])


def bone_frame(y: np.ndarray, head: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(4,4) bone matrix: +y along `y`, +z as close to `up` as possible, at `head`."""
    y = y / np.linalg.norm(y)
    x = np.cross(y, up)
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, np.cross(x, y), head
    return m


def rig_from_joints(side: str, heads: dict, tails: dict, vertices, triangles, skin_bones,
                    skin_weights) -> HandModel:
    """A HandModel from each model part's head and tail (3,) m (dofs.MODEL_BONES names),
    bone frames with +z dorsal (out of the back of the hand)."""
    names = dofs.MODEL_BONES
    kp = np.zeros((21, 3))
    for i, (bone, at) in enumerate(dofs.KEYPOINT_SOURCE):
        kp[i] = heads[bone] if at == "head" else tails[bone]
    dorsal = -palm_normal(kp, side)
    rest = np.stack([bone_frame(tails[n] - heads[n], heads[n], dorsal) for n in names])
    length = np.array([np.linalg.norm(tails[n] - heads[n]) for n in names])
    parent = np.array([-1] + [0 if n.endswith("1") else names.index(n[:-1] + str(int(n[-1]) - 1))
                              for n in names[1:]])
    return assemble(side, parent, rest, length, vertices, triangles, skin_bones, skin_weights,
                    source_bones={n: n for n in names})


def webxr_hand(path, side: str | None = None) -> OtherHand:
    """The rigged glTF hand at `path` (WebXR joint names), posable by the 26 parameters.
    `side` defaults to 'left' when the file name starts with 'left'."""
    path = Path(path)
    side = side or ("left" if path.name.lower().startswith("left") else "right")
    mesh = load_skinned_mesh(path)
    pos = {n: mesh.bind_world[j, :3, 3] for j, n in enumerate(mesh.joint_names)}
    heads, tails = {"palm": pos["wrist"], }, {"palm": pos["middle-finger-phalanx-proximal"]}
    chains = {"thumb": ("thumb-metacarpal", "thumb-phalanx-proximal", "thumb-phalanx-distal", "thumb-tip")}
    for d in dofs.FINGERS:
        w = _WEBXR_DIGIT[d]
        chains[d] = (f"{w}-phalanx-proximal", f"{w}-phalanx-intermediate", f"{w}-phalanx-distal", f"{w}-tip")
    for d, chain in chains.items():
        for k in range(3):
            heads[f"{d}{k + 1}"], tails[f"{d}{k + 1}"] = pos[chain[k]], pos[chain[k + 1]]
    # the model's own skin (for its plan and validation): the file's weights folded per part
    part = _joint_parts(mesh)
    model = rig_from_joints(side, heads, tails, mesh.positions, mesh.triangles, part[mesh.joints],
                            mesh.weights)
    return OtherHand(name=f"webxr-{side}", model=model, mesh=mesh)
