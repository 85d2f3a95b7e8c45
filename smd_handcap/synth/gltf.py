"""A small bpy-free reader for one skinned mesh in a binary glTF 2.0 file (.glb), NumPy only.

What it reads: the GLB header, its JSON chunk and BIN chunk; accessors (through buffer
views, any component type, normalised integers, byte strides); the node hierarchy (TRS or
matrix per node, world matrices composed parent first); the first mesh primitive of the
first node that has a mesh and a skin: POSITION, JOINTS_0, WEIGHTS_0 and triangle indices;
the skin's joints and inverse bind matrices. Not read: materials, textures, animations,
morph targets, sparse accessors, external buffers (a .glb has one BIN chunk).

Units are the file's (glTF: metres, y up, right-handed). Everything is in the file's world
space: the skinned vertices at bind pose are `positions` as stored (glTF skins ignore the
mesh node's own transform), and joint j's bind-pose world matrix is inv(inverse_bind[j]).
"""
from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

_MAGIC = 0x46546C67            # b"glTF" little-endian
_JSON, _BIN = 0x4E4F534A, 0x004E4942
_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16,
              5125: np.uint32, 5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


class GltfError(ValueError):
    """A file that is not a readable skinned glTF; the message names the file."""


@dataclass(frozen=True)
class SkinnedMesh:
    """One skinned mesh of a glTF file, in the file's world space (metres).

    positions (V,3) bind-pose vertices; triangles (T,3) int; joints (V,4) int indices into
    `joint_names`; weights (V,4) float, rows normalised to sum 1; joint_names (J,);
    inverse_bind (J,4,4); joint_world (J,4,4) each joint node's world matrix at rest (the
    node hierarchy's, which a file may or may not keep equal to inv(inverse_bind));
    joint_parent (J,) index of the joint's nearest ancestor joint, -1 if none.
    """

    positions: np.ndarray
    triangles: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    joint_names: tuple
    inverse_bind: np.ndarray
    joint_world: np.ndarray
    joint_parent: np.ndarray

    @property
    def bind_world(self) -> np.ndarray:
        """(J,4,4) each joint's world matrix at bind pose: inv(inverse_bind)."""
        return np.linalg.inv(self.inverse_bind)

    def joint_index(self, name: str) -> int:
        return self.joint_names.index(name)


def read_glb(path) -> tuple[dict, bytes]:
    """(JSON document, BIN chunk bytes) of a .glb file."""
    path = Path(path)
    data = path.read_bytes()
    if len(data) < 20:
        raise GltfError(f"{path}: too short for a GLB file")
    magic, version, length = struct.unpack_from("<III", data, 0)
    if magic != _MAGIC or version != 2:
        raise GltfError(f"{path}: not a glTF 2.0 binary (magic {magic:#x}, version {version})")
    doc, binary, offset = None, b"", 12
    while offset + 8 <= min(length, len(data)):
        size, kind = struct.unpack_from("<II", data, offset)
        chunk = data[offset + 8: offset + 8 + size]
        if kind == _JSON:
            doc = json.loads(chunk.decode("utf-8"))
        elif kind == _BIN:
            binary = chunk
        offset += 8 + size + (-size % 4)
    if doc is None:
        raise GltfError(f"{path}: no JSON chunk")
    return doc, binary


def accessor(doc: dict, binary: bytes, index: int) -> np.ndarray:
    """Accessor `index` as an array (count,) or (count, width); MAT4 as (count,4,4) with
    glTF's column-major storage turned into ordinary row-major matrices."""
    acc = doc["accessors"][index]
    dtype = np.dtype(_COMPONENT[acc["componentType"]]).newbyteorder("<")
    width = _WIDTH[acc["type"]]
    count = acc["count"]
    view = doc["bufferViews"][acc["bufferView"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    item = dtype.itemsize * width
    stride = view.get("byteStride") or item
    raw = np.frombuffer(binary, np.uint8, count=(count - 1) * stride + item, offset=start)
    rows = np.lib.stride_tricks.as_strided(raw, (count, item), (stride, 1))
    out = np.ascontiguousarray(rows).view(dtype).reshape(count, width)
    if acc.get("normalized") and dtype.kind in "iu":
        out = out.astype(np.float64) / np.iinfo(dtype).max
    if acc["type"] == "MAT4":
        return out.reshape(count, 4, 4).transpose(0, 2, 1).astype(np.float64)
    return out[:, 0] if width == 1 else out


def node_matrix(node: dict) -> np.ndarray:
    """(4,4) local matrix of a node: its `matrix`, else T · R · S."""
    if "matrix" in node:
        return np.array(node["matrix"], float).reshape(4, 4).T
    x, y, z, w = node.get("rotation", (0.0, 0.0, 0.0, 1.0))
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    m = np.eye(4)
    m[:3, :3] = rot * np.asarray(node.get("scale", (1.0, 1.0, 1.0)), float)
    m[:3, 3] = node.get("translation", (0.0, 0.0, 0.0))
    return m


def world_matrices(doc: dict) -> tuple[np.ndarray, np.ndarray]:
    """(world (N,4,4) of every node, parent (N,) node index or -1)."""
    nodes = doc.get("nodes", [])
    parent = np.full(len(nodes), -1)
    for i, node in enumerate(nodes):
        for c in node.get("children", []):
            parent[c] = i
    world = np.zeros((len(nodes), 4, 4))
    done = np.zeros(len(nodes), bool)

    def visit(i):
        if not done[i]:
            local = node_matrix(nodes[i])
            world[i] = local if parent[i] < 0 else (visit(parent[i]) @ local)
            done[i] = True
        return world[i]

    for i in range(len(nodes)):
        visit(i)
    return world, parent


def load_skinned_mesh(path) -> SkinnedMesh:
    """The first skinned mesh node's first primitive (triangles) of a .glb file."""
    path = Path(path)
    doc, binary = read_glb(path)
    nodes = doc.get("nodes", [])
    owner = next((n for n in nodes if "mesh" in n and "skin" in n), None)
    if owner is None:
        raise GltfError(f"{path}: no node with a skinned mesh")
    prim = doc["meshes"][owner["mesh"]]["primitives"][0]
    if prim.get("mode", 4) != 4:
        raise GltfError(f"{path}: primitive mode {prim['mode']} is not triangles")
    attrs = prim["attributes"]
    if not {"POSITION", "JOINTS_0", "WEIGHTS_0"} <= set(attrs):
        raise GltfError(f"{path}: the mesh has no POSITION / JOINTS_0 / WEIGHTS_0")
    positions = accessor(doc, binary, attrs["POSITION"]).astype(np.float64)
    if "indices" in prim:
        tris = accessor(doc, binary, prim["indices"]).astype(np.int64).reshape(-1, 3)
    else:
        tris = np.arange(len(positions)).reshape(-1, 3)
    joints = accessor(doc, binary, attrs["JOINTS_0"]).astype(np.int64)
    weights = accessor(doc, binary, attrs["WEIGHTS_0"]).astype(np.float64)
    total = weights.sum(1, keepdims=True)
    weights = np.where(total > 0, weights / np.where(total > 0, total, 1.0), 0.0)
    skin = doc["skins"][owner["skin"]]
    joint_nodes = list(skin["joints"])
    n_joints = len(joint_nodes)
    if "inverseBindMatrices" in skin:
        ibm = accessor(doc, binary, skin["inverseBindMatrices"])
    else:
        ibm = np.broadcast_to(np.eye(4), (n_joints, 4, 4)).copy()
    world, node_parent = world_matrices(doc)
    slot = {node: j for j, node in enumerate(joint_nodes)}
    joint_parent = np.full(n_joints, -1)
    for j, node in enumerate(joint_nodes):
        p = node_parent[node]
        while p >= 0 and p not in slot:
            p = node_parent[p]
        joint_parent[j] = slot.get(p, -1)
    return SkinnedMesh(positions=positions, triangles=tris, joints=joints, weights=weights,
                       joint_names=tuple(nodes[n].get("name", f"joint{j}") for j, n in enumerate(joint_nodes)),
                       inverse_bind=ibm, joint_world=world[joint_nodes], joint_parent=joint_parent)
