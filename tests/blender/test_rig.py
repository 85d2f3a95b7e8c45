"""Rig <-> model on the real bpy: built-in hand round trip, Rigify / Mixamo / glTF rigs,
mapping errors, and reading leaving the file untouched."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

FINGERS = ("index", "middle", "ring", "little")
DIGITS = ("thumb",) + FINGERS


# ---- helpers ------------------------------------------------------------------------------

def _core(ext, name):
    """A core module (smd_handcap.<name>, e.g. "model.dofs") as loaded inside the extension package."""
    import importlib
    return importlib.import_module(f"{ext.__name__}.smd_handcap.{name}")


def _default_hand(ext, side):
    return _core(ext, "model.default_hand").default_hand(side)


def _datablock_counts():
    out = {}
    for attr in dir(bpy.data):
        coll = getattr(bpy.data, attr, None)
        if isinstance(coll, bpy.types.bpy_prop_collection) and attr not in ("window_managers", "screens", "workspaces"):
            try:
                out[attr] = len(coll)
            except TypeError:
                pass
    return out


def _box_skin(arm, bone_names, name="Skin", radius=0.006):
    """A mesh of one box per bone (rigidly weighted to it), deformed by `arm`."""
    verts, faces, groups = [], [], []
    mw = arm.matrix_world
    for bname in bone_names:
        b = arm.data.bones[bname]
        head, tail = np.array(mw @ b.head_local), np.array(mw @ b.tail_local)
        y = tail - head
        x = np.cross(y, [0.0, 0.0, 1.0]) if abs(y[2]) < 0.9 * np.linalg.norm(y) else np.cross(y, [1.0, 0, 0])
        x = radius * x / np.linalg.norm(x)
        z = np.cross(y, x)
        z = radius * z / np.linalg.norm(z)
        base = len(verts)
        for t in (0.1, 0.9):
            c = head + t * y
            for sx, sz in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                verts.append(c + sx * x + sz * z)
        q = [(0, 1, 2, 3), (4, 7, 6, 5), (0, 4, 5, 1), (1, 5, 6, 2), (2, 6, 7, 3), (3, 7, 4, 0)]
        faces += [tuple(base + i for i in f) for f in q]
        groups.append((bname, list(range(base, base + 8))))
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(v) for v in verts], [], faces)
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    for bname, idx in groups:
        ob.vertex_groups.new(name=bname).add(idx, 1.0, "REPLACE")
    ob.modifiers.new("Armature", "ARMATURE").object = arm
    ob.parent = arm
    # the boxes were made in world space: undo the parent transform
    ob.matrix_parent_inverse = arm.matrix_world.inverted()
    return ob


def _keypoint_truth(arm, sources):
    """21 rest joints in rig space from (bone, 'head'|'tail') pairs."""
    s = np.array(arm.matrix_world.to_scale())
    out = []
    for bname, at in sources:
        b = arm.data.bones[bname]
        out.append(np.array(b.head_local if at == "head" else b.tail_local) * s)
    return np.array(out)


def _activate(obj):
    bpy.context.view_layer.update()
    for o in bpy.context.view_layer.objects:
        if o is not None:
            o.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj


# ---- built-in hand ------------------------------------------------------------------------

@pytest.mark.parametrize("side", ["right", "left"])
def test_builtin_hand_round_trip(ext, scene, side):
    rig = ext.operators.rig
    default_hand = _core(ext, "model.default_hand").default_hand
    assert bpy.ops.smd_handcap.add_builtin_hand(side=side.upper()) == {"FINISHED"}
    arm = bpy.context.object
    assert arm.type == "ARMATURE"
    mesh = next(o for o in scene.objects if o.type == "MESH")
    assert mesh.parent == arm and mesh.modifiers[0].type == "ARMATURE" and mesh.modifiers[0].object == arm
    ref = default_hand(side)
    assert [b.name for b in arm.data.bones] == list(ref.bone_names)
    assert sorted(g.name for g in mesh.vertex_groups) == sorted(ref.bone_names)

    model = rig.read_rig(arm)
    assert model.side == side
    assert np.abs(model.bone_rest - ref.bone_rest).max() < 1e-5
    assert np.abs(model.bone_length - ref.bone_length).max() < 1e-5
    assert np.array_equal(model.bone_parent, ref.bone_parent)
    assert model.vertices.shape == ref.vertices.shape
    assert np.abs(model.vertices - ref.vertices).max() < 1e-5
    assert np.array_equal(np.sort(model.triangles, axis=1), np.sort(ref.triangles, axis=1))
    assert np.abs(model.dense_weights() - ref.dense_weights()).max() < 1e-6
    assert np.abs(model.keypoint_rest - ref.keypoint_rest).max() < 1e-5
    assert np.abs(model.joint_axis - ref.joint_axis).max() < 1e-4
    assert np.abs(model.canonical - ref.canonical).max() < 1e-4
    assert model.source_bones == {m: m for m in ref.bone_names}
    # the mapping is stored and maps automatically too
    assert rig.get_mapping(arm) == {m: m for m in ref.bone_names}
    assert rig.auto_map(arm) == {m: m for m in ref.bone_names}


def test_builtin_side_from_geometry_when_unnamed(ext, scene):
    """No side in the names nor stored: the rule from geometry gets it right both ways."""
    rig = ext.operators.rig
    for side in ("right", "left"):
        bpy.ops.smd_handcap.add_builtin_hand(side=side.upper())
        arm = bpy.context.object
        arm.name = arm.data.name = "Rig"
        arm.smd_handcap_rig.side = "AUTO"
        assert rig.read_rig(arm).side == side
        bpy.data.objects.remove(arm)


# ---- Rigify -------------------------------------------------------------------------------

def _rigify_metarig():
    import addon_utils
    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    return bpy.context.object


def _rigify_hand_bones(arm, s):
    names = [f"forearm.{s}", f"hand.{s}"] + [f"palm.0{i}.{s}" for i in range(1, 5)]
    names += [f"thumb.0{k}.{s}" for k in (1, 2, 3)]
    names += [f"f_{f}.0{k}.{s}" for f in ("index", "middle", "ring", "pinky") for k in (1, 2, 3)]
    return names


def _rigify_truth(arm, s):
    src = [(f"hand.{s}", "head")]
    for d in DIGITS:
        n = {"thumb": "thumb", "little": "f_pinky"}.get(d, f"f_{d}")
        src += [(f"{n}.01.{s}", "head"), (f"{n}.02.{s}", "head"), (f"{n}.03.{s}", "head"),
                (f"{n}.03.{s}", "tail")]
    return _keypoint_truth(arm, src)


@pytest.mark.parametrize("side", ["right", "left"])
def test_rigify_metarig_maps_and_reads(ext, scene, side):
    rig = ext.operators.rig
    arm = _rigify_metarig()
    s = "R" if side == "right" else "L"
    # both hands skinned, plus an upper arm box far from the hand: it must be dropped
    _box_skin(arm, _rigify_hand_bones(arm, "R") + _rigify_hand_bones(arm, "L") + [f"upper_arm.{s}"])
    mapping = rig.auto_map(arm, side=side)
    assert mapping["palm"] == f"hand.{s}"
    assert mapping["thumb1"] == f"thumb.01.{s}" and mapping["little3"] == f"f_pinky.03.{s}"
    assert mapping["index2"] == f"f_index.02.{s}"
    model = rig.read_rig(arm, mapping=mapping)
    assert model.side == side                         # from the .L/.R names
    assert np.abs(model.keypoint_rest - _rigify_truth(arm, s)).max() < 1e-5
    # only this hand's boxes were read, and the wrist half of the forearm box (within half
    # a hand length of the wrist, folded into the palm); the other hand and the upper arm not
    n_boxes = len(_rigify_hand_bones(arm, s))
    assert len(model.vertices) == 8 * (n_boxes - 1) + 4
    dense = model.dense_weights()
    assert np.allclose(dense.sum(1), 1.0)
    assert set(np.argmax(dense, 1)) == set(range(16))
    # the palm got the hand and metacarpal boxes and half the forearm box
    assert (np.argmax(dense, 1) == 0).sum() == 8 * 5 + 4


def test_rigify_auto_side_is_right_and_operator_maps(ext, scene):
    rig = ext.operators.rig
    arm = _rigify_metarig()
    _box_skin(arm, _rigify_hand_bones(arm, "R"))
    _activate(arm)
    assert bpy.ops.smd_handcap.auto_map() == {"FINISHED"}
    assert rig.get_mapping(arm)["palm"] == "hand.R"
    assert bpy.ops.smd_handcap.use_rig() == {"FINISHED"}
    assert scene.smd_handcap_rig == arm
    assert rig.rig_model(bpy.context).side == "right"


def test_missing_ring_finger_names_the_missing_bones(ext, scene):
    rig = ext.operators.rig
    arm = _rigify_metarig()
    _activate(arm)
    bpy.ops.object.mode_set(mode="EDIT")
    for eb in list(arm.data.edit_bones):
        if eb.name.startswith("f_ring."):
            arm.data.edit_bones.remove(eb)
    bpy.ops.object.mode_set(mode="OBJECT")
    with pytest.raises(rig.MappingError) as err:
        rig.auto_map(arm)
    msg = str(err.value)
    assert set(err.value.missing) == {"ring1", "ring2", "ring3"}
    for m in ("ring1", "ring2", "ring3"):
        assert m in msg
    assert "f_index.01.R" in err.value.tried and "f_index.01.R" in msg
    # the operator reports it (bpy.ops turns an ERROR report into RuntimeError)
    with pytest.raises(RuntimeError, match="ring1, ring2, ring3"):
        bpy.ops.smd_handcap.use_rig()


def test_bad_hierarchy_in_user_mapping_is_named(ext, scene):
    rig = ext.operators.rig
    arm = _rigify_metarig()
    _box_skin(arm, _rigify_hand_bones(arm, "R"))
    mapping = rig.auto_map(arm, side="right")
    mapping["index2"], mapping["index3"] = mapping["index3"], mapping["index2"]
    with pytest.raises(rig.MappingError, match="index2"):
        rig.read_rig(arm, mapping=mapping)
    mapping = rig.auto_map(arm, side="right")
    mapping["middle1"] = "no_such_bone"
    with pytest.raises(rig.MappingError, match="no_such_bone"):
        rig.read_rig(arm, mapping=mapping)


# ---- Mixamo -------------------------------------------------------------------------------

def _mixamo_rig(ext, side="right", cm=True):
    """A Mixamo-named armature (no metacarpals, *4 end bones, forearm) built on the default
    hand's joints; in centimetres with object scale 0.01 like an FBX import."""
    ref = _default_hand(ext, side)
    kp = ref.keypoint_rest
    names = _core(ext, "model.dofs").KEYPOINT_NAMES
    u = 100.0 if cm else 1.0
    S = "Right" if side == "right" else "Left"
    arm_data = bpy.data.armatures.new("Armature")
    arm = bpy.data.objects.new("Armature", arm_data)
    bpy.context.scene.collection.objects.link(arm)
    if cm:
        arm.scale = (0.01, 0.01, 0.01)
    _activate(arm)
    bpy.ops.object.mode_set(mode="EDIT")
    eb = arm_data.edit_bones
    p = lambda n: tuple(kp[names.index(n)] * u)          # noqa: E731
    fore = eb.new(f"mixamorig:{S}ForeArm")
    fore.head, fore.tail = tuple(np.array(p("wrist")) - np.array([0, 25.0 * u / 100, 0])), p("wrist")
    hand = eb.new(f"mixamorig:{S}Hand")
    hand.head, hand.tail, hand.parent = p("wrist"), p("middle_mcp"), fore
    for d in DIGITS:
        joints = ("cmc", "mcp", "ip", "tip") if d == "thumb" else ("mcp", "pip", "dip", "tip")
        mname = {"little": "Pinky"}.get(d, d.capitalize())
        parent = hand
        pts = [p(f"{d}_{j}") for j in joints]
        end = tuple(np.array(pts[3]) + 0.3 * (np.array(pts[3]) - np.array(pts[2])))
        for k in range(4):
            b = eb.new(f"mixamorig:{S}Hand{mname}{k + 1}")
            b.head = pts[k]
            b.tail = pts[k + 1] if k < 3 else end
            b.parent = parent
            b.use_connect = k > 0
            parent = b
    bpy.ops.object.mode_set(mode="OBJECT")
    return arm


def test_mixamo_names_map(ext, scene):
    rig = ext.operators.rig
    arm = _mixamo_rig(ext)
    mapping = rig.auto_map(arm)
    assert mapping["palm"] == "mixamorig:RightHand"
    assert mapping["thumb1"] == "mixamorig:RightHandThumb1"
    assert mapping["thumb3"] == "mixamorig:RightHandThumb3"
    assert mapping["little1"] == "mixamorig:RightHandPinky1"
    assert mapping["index3"] == "mixamorig:RightHandIndex3"
    bones = [b.name for b in arm.data.bones]
    _box_skin(arm, bones)
    model = rig.read_rig(arm)
    assert model.side == "right"
    ref = _default_hand(ext, "right")
    # centimetre bones x 0.01 object scale: keypoints come back in metres
    assert np.abs(model.keypoint_rest - ref.keypoint_rest).max() < 1e-5
    # the *4 end boxes fold into the distal bones, the forearm box into the palm
    dense = model.dense_weights()
    assert (np.argmax(dense, 1) == 0).sum() == 12       # hand box + wrist half of the forearm box
    assert (np.argmax(dense, 1) == 3).sum() == 16       # thumb3 + thumb4 boxes


def test_mixamo_left(ext, scene):
    rig = ext.operators.rig
    arm = _mixamo_rig(ext, "left", cm=False)
    _box_skin(arm, [b.name for b in arm.data.bones])
    mapping = rig.auto_map(arm)
    assert mapping["palm"] == "mixamorig:LeftHand"
    assert rig.read_rig(arm).side == "left"


# ---- glTF (WebXR generic hand) ------------------------------------------------------------

def _gltf_truth(arm):
    src = [("wrist", "head"), ("thumb-metacarpal", "head"), ("thumb-phalanx-proximal", "head"),
           ("thumb-phalanx-distal", "head"), ("thumb-tip", "head")]
    for f in FINGERS:
        n = "pinky" if f == "little" else f
        src += [(f"{n}-finger-phalanx-{j}", "head") for j in ("proximal", "intermediate", "distal")]
        src += [(f"{n}-finger-tip", "head")]
    return _keypoint_truth(arm, src)


@pytest.mark.parametrize("side", ["left", "right"])
def test_gltf_webxr_hand(ext, scene, webxr_hand, side):
    rig = ext.operators.rig
    arm = webxr_hand(side)
    assert all(b.parent is None for b in arm.data.bones)    # flat: chains must be inferred
    mapping = rig.auto_map(arm)
    assert mapping["palm"] == "wrist"
    assert mapping["thumb1"] == "thumb-metacarpal" and mapping["thumb3"] == "thumb-phalanx-distal"
    assert mapping["index1"] == "index-finger-phalanx-proximal"
    assert mapping["little3"] == "pinky-finger-phalanx-distal"
    model = rig.read_rig(arm)
    assert model.side == side                                 # from geometry
    assert np.abs(model.keypoint_rest - _gltf_truth(arm)).max() < 1e-5
    assert len(model.vertices) == 1360 and len(model.triangles) == 2314
    dense = model.dense_weights()
    assert np.allclose(dense.sum(1), 1.0)
    assert set(np.argmax(dense, 1)) == set(range(16))
    # the bone frames point along the fingers (the imported tails do not)
    for i in range(1, 16):
        child_or_tip = model.bone_rest[i, :3, 3] + model.bone_rest[i, :3, 1] * model.bone_length[i]
        assert np.isfinite(child_or_tip).all()
    # a fingertip vertex is weighted to the distal bone
    tip = model.keypoint_rest[_core(ext, "model.dofs").KEYPOINT_NAMES.index("index_tip")]
    nearest = np.argmin(np.linalg.norm(model.vertices - tip, axis=1))
    assert np.argmax(dense[nearest]) == _core(ext, "model.dofs").BONE_INDEX["index3"]


def test_reading_leaves_the_file_untouched(ext, scene, webxr_hand):
    rig = ext.operators.rig
    arm = webxr_hand("right")
    mesh = next(o for o in scene.objects if o.type == "MESH" and o.vertex_groups)
    mesh.modifiers.new("Tri", "TRIANGULATE")        # forces the evaluated path
    mesh.modifiers.move(len(mesh.modifiers) - 1, 0)
    arm.pose.bones["index-finger-phalanx-proximal"].rotation_quaternion = (0.9, 0.4, 0.0, 0.0)
    bpy.context.view_layer.update()
    co_before = np.array([v.co[:] for v in mesh.data.vertices])
    before = _datablock_counts()
    names_before = {a: sorted(x.name for x in getattr(bpy.data, a)) for a in before}
    model = rig.read_rig(arm)
    rig.auto_map(arm)
    assert _datablock_counts() == before
    assert {a: sorted(x.name for x in getattr(bpy.data, a)) for a in before} == names_before
    assert arm.data.pose_position == "POSE"
    assert len(arm.smd_handcap_rig.bones) == 0                # reading stores nothing
    assert np.array_equal(co_before, np.array([v.co[:] for v in mesh.data.vertices]))
    # the posed finger did not leak into the rest mesh
    ref = rig.read_rig(arm, mesh)
    assert np.abs(model.vertices - ref.vertices).max() < 1e-6
    bpy.context.view_layer.update()
    assert tuple(arm.pose.bones["index-finger-phalanx-proximal"].rotation_quaternion) != (1, 0, 0, 0)


# ---- UI -----------------------------------------------------------------------------------

class _Layout:
    def __init__(self, log):
        self.log = log

    def __getattr__(self, name):
        def call(*args, **kw):
            self.log.append((name, args, kw))
            return _Layout(self.log)
        return call


def test_draw_mapping_runs(ext, scene):
    rig = ext.operators.rig
    log = []
    rig.draw_mapping(_Layout(log), bpy.context)                 # nothing selected
    assert any(c[0] == "operator" for c in log)
    bpy.ops.smd_handcap.add_builtin_hand(side="RIGHT")
    log.clear()
    rig.draw_mapping(_Layout(log), bpy.context)
    searches = [c for c in log if c[0] == "prop_search"]
    assert len(searches) == 16
    assert [c[2]["text"] for c in searches] == list(_core(ext, "model.dofs").MODEL_BONES)
    assert any(c[0] == "operator" and c[1][0] == "smd_handcap.auto_map" for c in log)


def test_world_scale_is_in_rig_space_rotation_is_not(ext, scene):
    rig = ext.operators.rig
    ref = _default_hand(ext, "right")
    bpy.ops.smd_handcap.add_builtin_hand(side="RIGHT")
    arm = bpy.context.object
    arm.scale = (2.0, 2.0, 2.0)
    arm.rotation_euler = (0.3, -0.7, 1.1)
    arm.location = (1.0, 2.0, 3.0)
    bpy.context.view_layer.update()
    model = rig.read_rig(arm)
    assert np.abs(model.keypoint_rest - 2.0 * ref.keypoint_rest).max() < 1e-5
    assert np.abs(model.vertices - 2.0 * ref.vertices).max() < 1e-5
    assert np.abs(model.bone_length - 2.0 * ref.bone_length).max() < 1e-5
    assert np.abs(model.bone_rest[:, :3, :3] - ref.bone_rest[:, :3, :3]).max() < 1e-5


def test_use_rig_on_the_mesh_and_edited_mapping(ext, scene, webxr_hand):
    rig = ext.operators.rig
    arm = webxr_hand("left")
    mesh = next(o for o in scene.objects if o.type == "MESH" and o.vertex_groups)
    _activate(mesh)                                  # the mesh selected: its armature is used
    assert bpy.ops.smd_handcap.use_rig() == {"FINISHED"}
    assert scene.smd_handcap_rig == arm and arm.smd_handcap_rig.mesh == mesh
    assert rig.get_mapping(arm)["palm"] == "wrist"
    # an edited mapping is kept and checked: clear one entry -> the error names it
    item = next(i for i in arm.smd_handcap_rig.bones if i.model_bone == "ring2")
    item.rig_bone = ""
    with pytest.raises(RuntimeError, match="ring2"):
        bpy.ops.smd_handcap.use_rig()
    assert bpy.ops.smd_handcap.auto_map() == {"FINISHED"}
    assert rig.get_mapping(arm)["ring2"] == "ring-finger-phalanx-intermediate"
    assert rig.rig_model(bpy.context).side == "left"


def test_rigify_with_automatic_weights(ext, scene):
    """Bone-heat weights (parent_set ARMATURE_AUTO) on a blob around the right hand: the
    whole body's groups are on the mesh; the hand's weights fold onto the 16 model bones."""
    rig = ext.operators.rig
    arm = _rigify_metarig()
    bones = arm.data.bones
    c = (np.array(bones["hand.R"].head_local) + np.array(bones["f_middle.03.R"].tail_local)) / 2
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.1, location=tuple(c), segments=24, ring_count=16)
    blob = bpy.context.object
    _activate(blob)
    arm.select_set(True)
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.object.parent_set(type="ARMATURE_AUTO") == {"FINISHED"}
    assert len(blob.vertex_groups) > 100                 # every deform bone of the body
    model = rig.read_rig(arm, blob, side="right")
    dense = model.dense_weights()
    assert np.allclose(dense.sum(1), 1.0) and (model.skin_weights > 0).sum(1).max() <= 4
    assert set(np.argmax(dense, 1)) == set(range(16))
    assert np.abs(model.keypoint_rest - _rigify_truth(arm, "R")).max() < 1e-5
