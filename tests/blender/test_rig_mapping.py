"""Name rules and chain inference of operators/rig_mapping.py on synthetic bone lists
(the module has no bpy in it, but the operators package imports bpy, so real bpy it is)."""
import importlib

import numpy as np
import pytest

pytest.importorskip("bpy")

DIGITS = ("thumb", "index", "middle", "ring", "little")


@pytest.fixture()
def rm(ext):
    return ext.operators.rig_mapping


@pytest.fixture()
def kp(ext):
    dh = importlib.import_module(f"{ext.__name__}.smd_handcap.model.default_hand")
    return dh.default_hand("right").keypoint_rest


def _rig(rm, kp, name_of, meta=False, tips=False, flat=False, extra=()):
    """Bones on the default hand's joints; name_of(digit, k) for k in 0 (metacarpal) 1..3
    and 4 (tip), name_of('palm', 0) for the hand."""
    joints = {d: kp[1 + 4 * i: 5 + 4 * i] for i, d in enumerate(DIGITS)}
    wrist = kp[0]
    bones = [rm.RigBone(name_of("palm", 0), None, wrist, kp[9])]
    for d in DIGITS:
        parent = bones[0].name
        pts = joints[d]
        if meta and d != "thumb":
            n = name_of(d, 0)
            bones.append(rm.RigBone(n, None if flat else parent, wrist + 0.2 * (pts[0] - wrist), pts[0]))
            parent = n
        for k in range(3):
            n = name_of(d, k + 1)
            bones.append(rm.RigBone(n, None if flat else parent, pts[k], pts[k + 1]))
            parent = n
        if tips:
            n = name_of(d, 4)
            bones.append(rm.RigBone(n, None if flat else parent, pts[3], pts[3] + (pts[3] - pts[2]) * 0.3,
                                    deform=False))
    for n, p in extra:
        bones.append(rm.RigBone(n, p, wrist, wrist + 0.01))
    return bones


def _expect(mapping, name_of):
    want = {"palm": name_of("palm", 0)}
    want.update({f"{d}{k}": name_of(d, k) for d in DIGITS for k in (1, 2, 3)})
    assert mapping == want


def test_parse_name_words_and_sides(rm):
    p = rm.parse_name
    assert rm.split_words("mixamorig:RightHandThumb1") == ("right", "hand", "thumb", "1")
    assert p("f_index.01.L").side == "left" and p("f_index.01.L").digit == "index"
    assert p("thumb_02_r").side == "right" and p("thumb_02_r").number == 2
    assert p("lIndex3").side == "left" and p("lIndex3").number == 3
    assert p("CC_Base_R_Pinky1").digit == "little" and p("CC_Base_R_Pinky1").side == "right"
    assert p("hand.R").palm and not p("palm.01.R").palm and p("palm.01.R").role == "meta"
    assert p("mixamorig:RightHand").palm and not p("mixamorig:RightHandIndex1").palm
    assert not p("mixamorig:RightForeArm").palm and p("mixamorig:RightForeArm").digit is None
    assert p("index-finger-phalanx-intermediate").role == "mid"
    assert p("MCH-f_index.01.R").helper and p("thumb.01_master.R").helper
    assert p("f_index.01.R.001").duplicate


@pytest.mark.parametrize("convention,name_of,kw", [
    ("unreal", lambda d, k: "hand_r" if d == "palm" else
     (f"{'pinky' if d == 'little' else d}_metacarpal_r" if k == 0 else
      f"{'pinky' if d == 'little' else d}_0{k}_r"), {"meta": True}),
    ("daz", lambda d, k: "rHand" if d == "palm" else
     (f"rCarpal{DIGITS.index(d)}" if k == 0 else f"r{'Pinky' if d == 'little' else d.capitalize()}{k}"),
     {"meta": True}),
    ("cc", lambda d, k: "CC_Base_R_Hand" if d == "palm" else
     f"CC_Base_R_{'Pinky' if d == 'little' else d.capitalize()}{k}", {}),
    ("mixamo", lambda d, k: "mixamorig:RightHand" if d == "palm" else
     f"mixamorig:RightHand{'Pinky' if d == 'little' else d.capitalize()}{k}", {"tips": True}),
    ("webxr flat", lambda d, k: "wrist" if d == "palm" else
     (f"thumb-{('', 'metacarpal', 'phalanx-proximal', 'phalanx-distal', 'tip')[k]}" if d == "thumb"
      else f"{'pinky' if d == 'little' else d}-finger-"
      + {0: "metacarpal", 1: "phalanx-proximal", 2: "phalanx-intermediate", 3: "phalanx-distal",
         4: "tip"}[k]), {"meta": True, "tips": True, "flat": True}),
])
def test_conventions_map(rm, kp, convention, name_of, kw):
    bones = _rig(rm, kp, name_of, **kw)
    m = rm.auto_map_bones(bones)
    if convention == "webxr flat":
        # the webxr thumb has no intermediate: metacarpal, proximal, distal -> thumb1..3
        names = {"thumb1": "thumb-metacarpal", "thumb2": "thumb-phalanx-proximal",
                 "thumb3": "thumb-phalanx-distal"}
        for k, v in names.items():
            assert m.bones[k] == v
        assert m.inferred_parents
        assert m.parents["index-finger-phalanx-proximal"] == "index-finger-metacarpal"
        assert m.parents["index-finger-tip"] == "index-finger-phalanx-distal"
        assert m.parents["index-finger-metacarpal"] == "wrist"
    else:
        _expect(m.bones, name_of)
    assert m.side in ("right", None)
    rm.validate_mapping(bones, m.bones, m.parents)


def test_deform_bones_preferred_over_controls(rm, kp):
    def name_of(d, k):
        finger = 'thumb' if d == 'thumb' else 'f_' + ('pinky' if d == 'little' else d)
        return "DEF-hand.R" if d == "palm" else f"DEF-{finger}.0{k}.R"
    bones = _rig(rm, kp, name_of)
    controls = [rm.RigBone(b.name[4:], None, b.head, b.tail, deform=False) for b in bones]
    mch = [rm.RigBone("MCH-" + b.name[4:], None, b.head, b.tail, deform=False) for b in bones]
    m = rm.auto_map_bones(controls + bones + mch)
    _expect(m.bones, name_of)


def test_both_hands_default_to_right_with_a_note(rm, kp):
    r = _rig(rm, kp, lambda d, k: "hand.R" if d == "palm" else f"{d}.0{k}.R")
    l_ = _rig(rm, kp * np.array([-1, 1, 1]), lambda d, k: "hand.L" if d == "palm" else f"{d}.0{k}.L")
    m = rm.auto_map_bones(r + l_)
    assert m.side == "right" and m.bones["palm"] == "hand.R" and m.notes
    assert rm.auto_map_bones(r + l_, "left").bones["index2"] == "index.02.L"


def test_missing_digit_error_names_bones(rm, kp):
    bones = [b for b in _rig(rm, kp, lambda d, k: "hand" if d == "palm" else f"{d}{k}")
             if not b.name.startswith("little")]
    with pytest.raises(rm.MappingError) as e:
        rm.auto_map_bones(bones)
    assert e.value.missing == ("little1", "little2", "little3")
    assert "little1, little2, little3" in str(e.value) and "index1" in str(e.value)


def test_palm_from_common_parent_when_unnamed(rm, kp):
    bones = _rig(rm, kp, lambda d, k: "Bone" if d == "palm" else f"{d}{k}")
    m = rm.auto_map_bones(bones)
    assert m.bones["palm"] == "Bone" and m.notes


def test_side_from_geometry_mirror(rm, kp):
    assert rm.side_from_geometry(kp)[0] == "right"
    assert rm.side_from_geometry(kp * np.array([-1.0, 1.0, 1.0]))[0] == "left"


def test_fold_table(rm, kp):
    bones = _rig(rm, kp, lambda d, k: "hand" if d == "palm" else f"{d}{k}",
                 extra=[("forearm", None), ("twist", "forearm")])
    bones[0].parent = "forearm"
    m = rm.auto_map_bones(bones)
    fold = rm.fold_table(bones, m.bones, m.parents)
    assert fold["forearm"] == (0, False) and fold["twist"] == (0, False)
    assert fold["index2"][0] == 5 and fold["hand"] == (0, True)
