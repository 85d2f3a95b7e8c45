"""How a rig is used: the rig is the model, or the take is retargeted onto it.

`resolve_mode(arm, requested)`: 'MODEL' or 'RETARGET'. AUTO follows the rig: a control
rig (Rigify-generated: `rig_id` on the armature data and DEF-/ORG-/MCH- bones), a hand
inside a larger armature (the palm under two or more bones, or more than a hand's worth of
bones outside the hand: a character) or a rig without a skinned mesh on its hand is
retargeted; a lone hand rig with its own skinned mesh is the model.

`retarget_mapping(arm, side)`: the bones to key. On a Rigify rig they are the FK finger
controls (`f_index.01.L` ..., `thumb.01.L` ...) and the hand control the arm follows
(`hand_fk.L` when the arm's IK_FK switch is FK, `hand_ik.L` when IK); on other rigs the
stored or auto-mapped bones. `check_driven(arm, names)` raises BakeError when a bone to be
keyed is overridden by a constraint (its keys would do nothing).
"""
from __future__ import annotations

from ..smd_handcap.model.dofs import DIGITS, MODEL_BONES
from . import rig_mapping, rig_read
from .rig_mapping import MappingError

MODES = ("AUTO", "MODEL", "RETARGET")
_RIGIFY_DIGIT = {"thumb": "thumb", "index": "f_index", "middle": "f_middle", "ring": "f_ring",
                 "little": "f_pinky"}
# constraints that take over a bone's rotation, whatever its own keys say
_OVERRIDING = {"COPY_TRANSFORMS", "COPY_ROTATION", "CHILD_OF", "DAMPED_TRACK", "TRACK_TO",
               "LOCKED_TRACK", "IK", "SPLINE_IK", "ARMATURE", "TRANSFORM", "ACTION"}


class BakeError(ValueError):
    """The bake cannot be done as asked; one line naming the bone, rig or take."""


def is_rigify(arm) -> bool:
    names = arm.data.bones.keys()
    return "rig_id" in arm.data or (
        any(n.startswith("DEF-") for n in names) and any(n.startswith("ORG-") for n in names))


def _suffix(side: str) -> str:
    return ".L" if side == "left" else ".R"


def rigify_mapping(arm, side: str) -> dict:
    """{model bone: control bone} of a Rigify rig's FK finger controls and hand control."""
    sfx = _suffix(side)
    bones = arm.data.bones
    out = {}
    ik_fk = None
    arm_parent = arm.pose.bones.get(f"upper_arm_parent{sfx}")
    if arm_parent is not None and "IK_FK" in arm_parent.keys():
        ik_fk = float(arm_parent["IK_FK"])
    out["palm"] = f"hand_ik{sfx}" if ik_fk is not None and ik_fk < 0.5 else f"hand_fk{sfx}"
    for d in DIGITS:
        for k in (1, 2, 3):
            out[f"{d}{k}"] = f"{_RIGIFY_DIGIT[d]}.0{k}{sfx}"
    missing = [f"{m} -> {b!r}" for m, b in out.items() if b not in bones]
    if missing:
        raise BakeError(f"Rigify rig {arm.name!r} has no {side} control(s) "
                        f"{', '.join(missing[:4])}: generate it with the standard finger "
                        "and arm rigs, or map the bones by hand")
    return out


def rig_side_from_names(mapping: dict) -> str | None:
    sides = {rig_mapping.side_from_name(b) for b in mapping.values()} - {None}
    return sides.pop() if len(sides) == 1 else None


def stored_side(arm) -> str | None:
    props = getattr(arm, "smd_handcap_rig", None)
    if props is not None and props.side in ("LEFT", "RIGHT"):
        return props.side.lower()
    return None


def retarget_mapping(arm, side: str | None) -> dict:
    """{model bone: rig bone} to key when retargeting; `side` picks the hand of a two-handed
    rig (default: the stored side, else right)."""
    side = stored_side(arm) or side or "right"
    if is_rigify(arm):
        return rigify_mapping(arm, side)
    mapping = rig_read.stored_mapping(arm)
    if len(mapping) < len(MODEL_BONES):
        bones, _ = rig_read.rig_bones(arm)
        mapping = rig_mapping.auto_map_bones(bones, side).bones
    missing = [m for m in MODEL_BONES if mapping.get(m) not in arm.data.bones]
    if missing:
        raise BakeError(f"rig {arm.name!r}: model bone(s) {', '.join(missing[:4])} are mapped to "
                        "bones the rig does not have (renamed?): map them again (Auto-map)")
    return {m: mapping[m] for m in MODEL_BONES}


def _weighted_hand(arm) -> bool:
    """Some mesh the armature deforms has vertex groups named after its bones."""
    names = set(arm.data.bones.keys())
    return any(any(g.name in names for g in ob.vertex_groups)
               for ob in rig_read.find_skinned_meshes(arm))


def rig_kind(arm) -> str:
    """'CONTROL' (Rigify), 'CHARACTER' (a hand in a larger armature), 'HAND' (a hand rig)
    or 'UNSKINNED' (a hand rig with no weighted mesh)."""
    if is_rigify(arm):
        return "CONTROL"
    try:
        mapping = retarget_mapping(arm, None)
    except (BakeError, MappingError):
        return "HAND" if _weighted_hand(arm) else "UNSKINNED"
    palm = arm.data.bones[mapping["palm"]]
    bones, _ = rig_read.rig_bones(arm)
    parents, _ = rig_read.effective_parents(bones, mapping)
    fold = rig_mapping.fold_table(bones, mapping, parents)
    outside = sum(1 for _, inside in fold.values() if not inside)
    depth = len(palm.parent_recursive)
    if depth >= 2 or outside > 8:
        return "CHARACTER"
    return "HAND" if _weighted_hand(arm) else "UNSKINNED"


def resolve_mode(arm, requested: str | None = None) -> str:
    """'MODEL' or 'RETARGET' for `arm`: `requested` (or the rig's stored mode) unless AUTO."""
    props = getattr(arm, "smd_handcap_rig", None)
    mode = (requested or (props.mode if props is not None else "AUTO")).upper()
    if mode not in MODES:
        raise BakeError(f"unknown rig mode {mode!r} (use {', '.join(MODES)})")
    if mode != "AUTO":
        return mode
    return "MODEL" if rig_kind(arm) == "HAND" else "RETARGET"


def check_driven(arm, names) -> None:
    """BakeError naming the first bone of `names` whose rotation a constraint overrides."""
    for n in names:
        pb = arm.pose.bones.get(n)
        if pb is None:
            continue
        for c in pb.constraints:
            if c.type in _OVERRIDING and c.enabled and c.influence > 0.0 and not c.mute:
                target = getattr(c, "subtarget", "") or getattr(getattr(c, "target", None), "name", "")
                hint = (f" (it follows {target!r}: map the control bone instead)"
                        if target else "")
                raise BakeError(f"bone {n!r} of {arm.name!r} is driven by its {c.type} "
                                f"constraint {c.name!r}{hint}; keys on it would not move the rig")


def rig_side(arm) -> str | None:
    """The side of the hand the rig is used as: the stored side, else its mapped bones'
    names, else (a hand rig used as the model) its geometry; None when it cannot say."""
    side = stored_side(arm)
    if side:
        return side
    try:
        mode = resolve_mode(arm)
        if mode == "RETARGET":
            return rig_side_from_names(retarget_mapping(arm, None))
        mapping = rig_read.stored_mapping(arm)
        side = rig_side_from_names(mapping) if len(mapping) == len(MODEL_BONES) else None
        return side or rig_read.read_rig(arm).side
    except (BakeError, MappingError, ValueError):
        return None


def check_take_side(arm, take_path) -> None:
    """BakeError when the take says which hand it shows and the rig is the other one."""
    from ..smd_handcap.io.result_record import take_name, take_side
    want = take_side(take_path)
    have = rig_side(arm) if want else None
    if want and have and want != have:
        raise BakeError(f"the take {take_name(take_path)!r} shows a {want} hand but the rig "
                        f"{arm.name!r} is a {have} hand: use a {want}-hand rig (or the "
                        f"built-in {want} hand: --side {want})")
