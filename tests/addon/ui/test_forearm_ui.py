"""The Forearm setting in the panel: Auto by default, drawn in Estimate as On / Off / Auto; the Rig
panel's Add Hand Rig builds the forearm bone when it is On."""

from types import SimpleNamespace

import bpy
import pytest

import addon
from addon.convert.inputs import rig_object
from addon.convert.rig import has_forearm, rig_from_object
from addon.ui import panels
from tests.helpers.recorder import Recorder

pytestmark = pytest.mark.blender


@pytest.fixture(scope="module", autouse=True)
def registered():
    addon.register()
    yield
    addon.unregister()


def _draw(cls):
    log = []
    cls.draw(SimpleNamespace(layout=Recorder(log)), bpy.context)
    return log


def test_the_setting_and_the_panels():
    s = bpy.context.scene.handhull
    assert s.forearm == "AUTO"
    items = [i.identifier for i in s.bl_rna.properties["forearm"].enum_items]
    assert items == ["AUTO", "ON", "OFF"]
    assert ("prop", "forearm") in _draw(panels.HANDHULL_PT_estimate)
    for value, want in (("AUTO", False), ("ON", True), ("OFF", False)):
        s.forearm = value
        (button,) = [x[2] for x in _draw(panels.HANDHULL_PT_rig) if x[:2] == ("operator", "handhull.add_rig")]
        assert button.forearm is want
    with pytest.raises(TypeError):
        s.forearm = "MAYBE"


def test_add_hand_rig_with_and_without_the_forearm():
    assert bpy.ops.handhull.add_rig(side="L", hand_length_mm=175.0, forearm=True) == {"FINISHED"}
    arm = rig_object(bpy.context)
    rig = rig_from_object(arm)
    assert has_forearm(arm) and rig.n_dofs == 33 and "forearm.L" in arm.data.bones
    assert rig.side == "L" and rig.hand_length_mm == 175.0
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.ops.handhull.add_rig(side="R") == {"FINISHED"}
    arm = rig_object(bpy.context)
    assert not has_forearm(arm) and len(arm.data.bones) == 20
