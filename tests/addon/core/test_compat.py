"""addon/core/compat.py on the running Blender (make test-blender runs it on 4.2, 4.5 and 5.0):
the feature it detects is the API Blender has, and keys written through it are the ones Blender
itself reads, evaluates and writes."""

import bpy
import pytest

from addon.convert import keyframes
from addon.core import compat

pytestmark = pytest.mark.blender


def _empty(name="o"):
    obj = bpy.data.objects.new(name, None)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def test_detected_feature_is_the_api_blender_has():
    action = bpy.data.actions.new("probe")
    slotted = compat.slotted_actions()
    assert slotted == hasattr(action, "slots") == hasattr(action, "layers")
    assert slotted == ("action_slot" in bpy.types.AnimData.bl_rna.properties)
    # the legacy F-curve list is gone exactly in 5.0 (4.4/4.5 keep it as a view of the first slot)
    assert hasattr(action, "fcurves") == (bpy.app.version < (5, 0, 0))
    assert slotted == (bpy.app.version >= (4, 4, 0))  # what the release notes say, checked here


def test_channelbag_is_created_once_and_found_again():
    obj = _empty()
    assert compat.object_channelbag(obj) is None and compat.object_fcurves(obj) == []
    action = bpy.data.actions.new("a")
    slot = compat.ensure_slot(obj, action)
    assert obj.animation_data.action == action
    if compat.slotted_actions():
        assert slot is not None and obj.animation_data.action_slot == slot
        assert slot.target_id_type == "OBJECT"
        assert compat.channelbag(action, slot) is None  # nothing made without ensure
        bag = compat.channelbag(action, slot, ensure=True)
        assert len(action.layers) == 1 and len(action.layers[0].strips) == 1
        assert compat.channelbag(action, slot, ensure=True) == bag  # not a second layer or strip
        assert len(action.layers) == 1 and len(action.layers[0].strips) == 1
        assert compat.ensure_slot(obj, action) == slot and len(action.slots) == 1
    else:
        assert slot is None and compat.channelbag(action, None, ensure=True) == action
    assert compat.object_channelbag(obj) == compat.channelbag(action, slot)


@pytest.mark.parametrize("group", ["Bones", ""])
def test_new_fcurve_keys_what_blender_evaluates(group):
    obj = _empty()
    _, _, bag = keyframes.ensure_channelbag(obj)
    fc = compat.new_fcurve(bag, "location", index=2, group=group)
    fc2 = compat.new_fcurve(bag, "location", index=0, group=group)
    assert (fc.group.name if fc.group else "") == group
    if group:
        assert fc2.group == fc.group and len(bag.groups) == 1  # the group is reused
    fc.keyframe_points.insert(1, 0.5)
    fc.keyframe_points.insert(11, 2.5)
    assert {(f.data_path, f.array_index) for f in compat.object_fcurves(obj)} == {
        ("location", 2),
        ("location", 0),
    }
    bpy.context.scene.frame_set(11)
    assert obj.location[2] == pytest.approx(2.5)
    bpy.context.scene.frame_set(1)
    assert obj.location[2] == pytest.approx(0.5)


def test_keys_join_those_blender_inserted_itself():
    """A target that is animated already (retarget keys onto its current action)."""
    obj = _empty()
    obj.location = (0.0, 0.0, 0.0)
    assert obj.keyframe_insert("location", index=0, frame=1)
    obj.location = (4.0, 0.0, 0.0)
    assert obj.keyframe_insert("location", index=0, frame=9)
    action, _, bag = keyframes.ensure_channelbag(obj)
    assert bpy.data.actions[:] == [action]
    keyframes.write_keys(bag, "location", 0, [5], [1.0])  # same F-curve as Blender's own keys
    assert keyframes.fcurve_keys(obj, "location", 0).tolist() == [[1, 0], [5, 1], [9, 4]]
    assert len(compat.object_fcurves(obj)) == 1
    obj.location = (0.0, 7.0, 0.0)
    assert obj.keyframe_insert("location", index=1, frame=5)  # and Blender finds ours
    assert {f.array_index for f in compat.object_fcurves(obj)} == {0, 1}
    bpy.context.scene.frame_set(5)
    assert tuple(obj.location)[:2] == pytest.approx((1.0, 7.0))
