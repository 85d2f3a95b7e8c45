"""Bone mapping from a user's rig onto the 16 model bones (`dofs.MODEL_BONES`). No bpy here.

A rig is described by a list of `RigBone` (name, parent, head, tail in rig space); the
Blender side (`rig_read.rig_bones`) fills it from an armature.

Name rules (`parse_name`)
- Names are split into words: a namespace before ':' is dropped (`mixamorig:`), then the
  name splits at '.', '_', '-', spaces, digits and camelCase (`RightHandThumb1` ->
  right hand thumb 1, `f_index.01.L` -> f index 01 L, `lThumb1` -> l thumb 1). A Blender
  duplicate suffix `.001` is ignored (such bones are only taken when nothing else fits).
- Side: a word `l`/`left` or `r`/`right` anywhere (`.L`, `_r`, `Left...`, `CC_Base_L_...`).
- Digit: thumb|pollex, index|pointer|forefinger, middle, ring, pinky|pinkie|little|small.
- Role: metacarpal|meta|carpal|mc, proximal|prox, intermediate|medial, distal|dist,
  tip|end|nub|top, or a number.
- Palm: a word hand|wrist|palm with no digit and no number (`palm.01` is a Rigify
  metacarpal, not the palm).
- Helper bones (words mch, org, ik, fk, tweak, master, pole, target, ctrl, ctl, control,
  helper, twist, roll, jiggle, socket) are never mapped; their weights still fold (below).

Chains: each digit's bones are ordered by role (metacarpal < proximal < intermediate <
distal < tip) or number; numbering that starts at 0 marks the 0 as a metacarpal; of four
numbered bones starting at 1 (Mixamo's `Index1..4`, `Thumb1..4`) the 4th is the tip. The
three model bones of a digit are the last three non-tip, non-metacarpal bones; a thumb with
only two phalanges besides its metacarpal (WebXR: metacarpal, proximal, distal) takes the
metacarpal as thumb1, since the model's thumb1 starts at the CMC joint. Several bones for one
slot (Rigify's control `f_index.01.L` and deform `DEF-f_index.01.L`): deform bones first,
then `DEF`-prefixed names, then the shortest name.

Flat rigs: when the digit bones have no parents (glTF imports of the WebXR hand), parents are
inferred: each digit chain in its order, its first bone under the palm, and any other root
bone under the bone whose head or tail lies nearest its head.

Folding: every rig bone moves with its nearest mapped ancestor; bones with none (forearm,
the rest of a body) fold into the palm.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from ..smd_handcap.model import dofs
from ..smd_handcap.model.dofs import DIGITS, MODEL_BONES


class MappingError(ValueError):
    """The rig does not map onto the model: `missing` model bones, `tried` rig bones."""

    def __init__(self, message: str, missing=(), tried=()):
        super().__init__(message)
        self.missing = tuple(missing)
        self.tried = tuple(tried)


@dataclass
class RigBone:
    name: str
    parent: str | None
    head: np.ndarray            # (3,) rig space, m
    tail: np.ndarray            # (3,)
    deform: bool = True


@dataclass
class NameInfo:
    words: tuple
    side: str | None = None     # 'left' | 'right' | None
    digit: str | None = None    # one of dofs.DIGITS
    role: str | None = None     # 'meta' | 'prox' | 'mid' | 'dist' | 'tip'
    number: int | None = None
    palm: bool = False
    helper: bool = False
    duplicate: bool = False
    deform_prefix: bool = False


_SIDE_WORDS = {"l": "left", "left": "left", "lft": "left", "r": "right", "right": "right",
               "rt": "right", "rgt": "right"}
_DIGIT_WORDS = {"thumb": "thumb", "pollex": "thumb", "index": "index", "pointer": "index",
                "forefinger": "index", "middle": "middle", "ring": "ring", "pinky": "little",
                "pinkie": "little", "little": "little", "small": "little"}
_ROLE_WORDS = {"metacarpal": "meta", "meta": "meta", "carpal": "meta", "mc": "meta",
               "proximal": "prox", "prox": "prox", "intermediate": "mid", "medial": "mid",
               "distal": "dist", "dist": "dist", "tip": "tip", "end": "tip", "nub": "tip",
               "top": "tip"}
_PALM_WORDS = ("hand", "wrist", "palm")
_HELPER_WORDS = {"mch", "org", "ik", "fk", "tweak", "master", "pole", "target", "ctrl", "ctl",
                 "control", "helper", "twist", "roll", "jiggle", "socket"}
_ROLE_RANK = {"meta": 0, "prox": 1, "mid": 2, "dist": 3, "tip": 9}

_WORD_RE = re.compile(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+")


def split_words(name: str) -> tuple:
    """Lower-case words of a bone name (see module doc)."""
    name = name.rsplit(":", 1)[-1]
    return tuple(w.lower() for w in _WORD_RE.findall(name))


def parse_name(name: str) -> NameInfo:
    dup = bool(re.search(r"\.\d{3}$", name))
    base = re.sub(r"\.\d{3}$", "", name)
    words = split_words(base)
    info = NameInfo(words=words, duplicate=dup)
    info.deform_prefix = bool(words) and words[0] in ("def", "deform")
    for w in words:
        if w in _SIDE_WORDS and info.side is None:
            info.side = _SIDE_WORDS[w]
        elif w in _DIGIT_WORDS and info.digit is None:
            info.digit = _DIGIT_WORDS[w]
        elif w in _ROLE_WORDS and info.role is None:
            info.role = _ROLE_WORDS[w]
        elif w.isdigit() and info.number is None:
            info.number = int(w)
        if w in _HELPER_WORDS:
            info.helper = True
    if info.digit is None and info.number is None and any(w in _PALM_WORDS for w in words):
        info.palm = True
    if info.digit is None and "palm" in words and info.number is not None:
        info.role = "meta"            # Rigify palm.01..04: metacarpals
    return info


def side_from_name(name: str) -> str | None:
    return parse_name(name).side


# ---- hierarchy helpers ---------------------------------------------------------------------

def _ancestors(name: str, parents: dict) -> list:
    out, p, seen = [], parents.get(name), {name}
    while p is not None and p not in seen:
        out.append(p)
        seen.add(p)
        p = parents.get(p)
    return out


def _depth(name: str, parents: dict) -> int:
    return len(_ancestors(name, parents))


def _prefer_key(b: RigBone, info: NameInfo):
    return (not b.deform, not info.deform_prefix, info.duplicate, len(b.name), b.name)


@dataclass
class Mapping:
    """Result of `auto_map_bones`: the mapping and what was found on the way."""
    bones: dict                          # model bone -> rig bone name
    side: str | None                     # from names (None: decide from geometry)
    parents: dict                        # rig bone -> effective parent (inferred when flat)
    inferred_parents: bool = False
    notes: list = field(default_factory=list)


def _chain_slots(digit: str, chain: list, infos: dict, leaves: set):
    """Split an ordered digit chain into (metacarpals, three phalanges or fewer, tips)."""
    metas = [b for b in chain if infos[b].role == "meta"
             or (infos[b].role is None and infos[b].number == 0)]
    tips = [b for b in chain if infos[b].role == "tip"]
    rest = [b for b in chain if b not in metas and b not in tips]
    if len(rest) > 3:
        numbered = [infos[b].number for b in rest if infos[b].number is not None]
        if numbered and min(numbered) >= 1 and rest[-1] in leaves:
            tips = rest[3:] + tips          # Mixamo: Index1..3 + Index4 end bone
            rest = rest[:3]
        else:
            metas = metas + rest[:-3]
            rest = rest[-3:]
    if digit == "thumb" and len(rest) == 2 and metas:
        rest = [metas[-1]] + rest
        metas = metas[:-1]
    return metas, rest, tips


def _digit_chain(cands: list, infos: dict, parents: dict, bones: dict) -> list:
    """Candidates of one digit, one per rank, ordered root to tip."""
    ranked = {}
    unranked = []
    for b in cands:
        i = infos[b]
        rank = _ROLE_RANK[i.role] if i.role else (i.number if i.number is not None else None)
        if rank is None:
            unranked.append(b)
        else:
            ranked.setdefault(rank, []).append(b)
    chain = [sorted(v, key=lambda n: _prefer_key(bones[n], infos[n]))[0]
             for _, v in sorted(ranked.items())]
    if not chain and unranked:   # no order in the names: hierarchy depth
        chain = sorted(unranked, key=lambda n: (_depth(n, parents), _prefer_key(bones[n], infos[n])))
    return chain


def auto_map_bones(bones: list, side: str | None = None) -> Mapping:
    """Map rig bones onto MODEL_BONES by the name rules; raise MappingError naming the model
    bones that could not be found and the rig bones that were considered."""
    by_name = {b.name: b for b in bones}
    infos = {b.name: parse_name(b.name) for b in bones}
    parents = {b.name: (b.parent if b.parent in by_name else None) for b in bones}
    notes = []

    sided = {i.side for i in infos.values() if i.side and (i.digit or i.palm)}
    if side is None and len(sided) == 1:
        side = sided.pop()
    elif side is None and len(sided) == 2:
        side = "right"
        notes.append("both hands found; using the right one (set the side to change)")

    def usable(n):
        i = infos[n]
        if i.helper:
            return False
        if side is not None and i.side is not None and i.side != side:
            return False
        return True

    leaves = set(by_name) - {p for p in parents.values() if p}
    result, tried, missing = {}, [], []
    chains = {}
    for digit in DIGITS:
        cands = [n for n in by_name if usable(n) and infos[n].digit == digit]
        tried += cands
        chain = _digit_chain(cands, infos, parents, by_name)
        metas, rest, tips = _chain_slots(digit, chain, infos, leaves)
        chains[digit] = metas + rest + tips
        for k in range(3):
            if k < len(rest):
                result[f"{digit}{k + 1}"] = rest[k]
            else:
                missing.append(f"{digit}{k + 1}")

    # palm: named hand/wrist/palm; prefer the common ancestor of most mapped digit bones
    palm_cands = [n for n in by_name if usable(n) and infos[n].palm]
    tried += palm_cands
    mapped = list(result.values())

    def palm_key(n):
        below = sum(1 for m in mapped if n in _ancestors(m, parents))
        return (-below, -_depth(n, parents), _prefer_key(by_name[n], infos[n]))

    if palm_cands:
        result["palm"] = sorted(palm_cands, key=palm_key)[0]
    else:
        common = None
        firsts = [result[f"{d}1"] for d in DIGITS if f"{d}1" in result]
        if firsts:
            sets = [set(_ancestors(f, parents)) for f in firsts]
            common_set = set.intersection(*sets) if sets else set()
            if common_set:
                common = max(common_set, key=lambda n: _depth(n, parents))
        if common:
            result["palm"] = common
            notes.append(f"palm: no hand/wrist bone by name; using the common parent {common!r}")
        else:
            missing.insert(0, "palm")

    if missing:
        raise MappingError(
            f"could not map model bone(s) {', '.join(missing)}"
            f" (side {side or 'any'}); rig bones tried: {', '.join(sorted(set(tried))) or 'none'}",
            missing=missing, tried=sorted(set(tried)))

    # flat rigs: digit bones without parents -> infer the hierarchy
    inferred = False
    hand_bones = [result[m] for m in MODEL_BONES[1:]]
    if all(parents[n] is None for n in hand_bones):
        parents = infer_parents(bones, result["palm"], chains, parents)
        inferred = True
        notes.append("bones have no parents: chains inferred from names and geometry")
    return Mapping(bones=dict(sorted(result.items(), key=lambda kv: dofs.BONE_INDEX[kv[0]])),
                   side=side, parents=parents, inferred_parents=inferred, notes=notes)


def infer_parents(bones: list, palm: str, chains: dict, parents: dict) -> dict:
    """Parents for a flat rig: digit chains in order under the palm; any other root bone
    under the bone whose head or tail is nearest its head (the palm when none is near)."""
    parents = dict(parents)
    for chain in chains.values():
        prev = palm
        for n in chain:
            if parents.get(n) is None and n != palm:
                parents[n] = prev
            prev = n
    by_name = {b.name: b for b in bones}
    for b in bones:
        if parents.get(b.name) is not None or b.name == palm:
            continue
        best, best_d = palm, np.inf
        for o in bones:
            if o.name == b.name or b.name in _ancestors(o.name, parents):
                continue
            d = min(np.linalg.norm(o.head - b.head), np.linalg.norm(o.tail - b.head))
            if d < best_d and np.linalg.norm(o.head - b.head) > 1e-9:
                best, best_d = o.name, d
        if best in by_name and b.name not in _ancestors(best, parents):
            parents[b.name] = best
    return parents


def validate_mapping(bones: list, mapping: dict, parents: dict | None = None) -> dict:
    """Check a (user-edited) mapping: every model bone mapped to an existing, distinct rig
    bone, and the rig's hierarchy agrees with the model's tree (each digit bone's nearest
    mapped ancestor is the previous bone of its digit, the first one's is the palm).
    Returns the model-bone parent names; raises MappingError."""
    names = {b.name for b in bones}
    parents = parents if parents is not None else {b.name: b.parent for b in bones}
    missing = [m for m in MODEL_BONES if not mapping.get(m)]
    unknown = [m for m in MODEL_BONES if mapping.get(m) and mapping[m] not in names]
    if missing or unknown:
        parts = []
        if missing:
            parts.append(f"model bone(s) {', '.join(missing)} not mapped")
        if unknown:
            parts.append("mapped to bones the rig does not have: "
                         + ", ".join(f"{m} -> {mapping[m]!r}" for m in unknown))
        raise MappingError("; ".join(parts), missing=missing + unknown,
                           tried=[mapping[m] for m in unknown])
    rig_to_model = {}
    for m in MODEL_BONES:
        r = mapping[m]
        if r in rig_to_model:
            raise MappingError(f"rig bone {r!r} is mapped twice ({rig_to_model[r]} and {m})",
                               missing=[m], tried=[r])
        rig_to_model[r] = m
    wrong = []
    model_parent = {}
    for m in MODEL_BONES[1:]:
        anc = [a for a in _ancestors(mapping[m], parents) if a in rig_to_model]
        got = rig_to_model[anc[0]] if anc else None
        k = int(m[-1])
        want = "palm" if k == 1 else f"{m[:-1]}{k - 1}"
        model_parent[m] = got
        if got != want:
            wrong.append(f"{m} ({mapping[m]!r}) lies under {got or 'no mapped bone'}, not {want}")
    if wrong:
        raise MappingError("the rig's hierarchy does not match the hand: " + "; ".join(wrong),
                           missing=[w.split()[0] for w in wrong],
                           tried=[mapping[w.split()[0]] for w in wrong])
    return model_parent


def fold_table(bones: list, mapping: dict, parents: dict) -> dict:
    """rig bone -> (model bone index, inside): the mapped bone each rig bone moves with (its
    nearest mapped ancestor); bones with no mapped ancestor fold into the palm with
    inside=False (forearm, twist bones, the rest of a body)."""
    rig_to_model = {r: dofs.BONE_INDEX[m] for m, r in mapping.items()}
    out = {}
    for b in bones:
        if b.name in rig_to_model:
            out[b.name] = (rig_to_model[b.name], True)
            continue
        anc = [a for a in _ancestors(b.name, parents) if a in rig_to_model]
        out[b.name] = (rig_to_model[anc[0]], True) if anc else (0, False)
    return out


def side_from_geometry(keypoints: np.ndarray) -> tuple[str, float]:
    """Handedness of 21 rest keypoints (dofs.KEYPOINT_NAMES): the thumb (CMC to tip) and the
    fingertips lie on the volar side of the palm plane (wrist, index MCP, little MCP), and
    the volar normal is (index−wrist)×(little−wrist) for a right hand, its opposite for a
    left one. Returns (side, score): score is the mean volar offset in metres (>0: right)."""
    k = dofs.KEYPOINT_NAMES
    w, i, l = (keypoints[k.index(n)] for n in ("wrist", "index_mcp", "little_mcp"))
    n = np.cross(i - w, l - w)
    n /= np.linalg.norm(n)
    probes = [k.index(n_) for n_ in ("thumb_mcp", "thumb_ip", "thumb_tip", "index_tip",
                                     "middle_tip", "ring_tip", "little_tip")]
    score = float(np.mean((keypoints[probes] - w) @ n))
    return ("right" if score >= 0 else "left"), score
