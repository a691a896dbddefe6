"""Panels cannot be drawn in background mode: draw them into a recording layout instead."""

from types import SimpleNamespace

import bpy
import pytest

import addon
from addon.ui import panels
from tests.helpers.addon_scene import make_scene
from tests.helpers.recorder import Recorder

pytestmark = pytest.mark.blender


@pytest.fixture(scope="module", autouse=True)
def registered():
    addon.register()
    yield
    addon.unregister()


def _draw_all():
    log = []
    for cls in panels.CLASSES:
        assert cls.bl_space_type == "VIEW_3D" and cls.bl_category == "HandHull"
        cls.draw(SimpleNamespace(layout=Recorder(log)), bpy.context)
    return log


def test_panels_draw_on_empty_and_full_scenes(tmp_path):
    log = _draw_all()
    ops = {x[1] for x in log if x[0] == "operator"}
    for op in (
        "add_rig",
        "add_camera_rig",
        "import_cameras",
        "export_cameras",
        "render_silhouettes",
        "render_silhouettes_range",
        "preview_mask",
        "estimate_frame",
        "estimate_range",
        "show_hull",
        "toggle_hull",
    ):
        assert f"handhull.{op}" in ops
        assert getattr(bpy.ops.handhull, op).idname_py() == f"handhull.{op}"
    assert ("label", "No HandHull rig in the scene: add one (Rig > Add hand rig)") in log
    # every icon is checked against this Blender's own list as it is drawn (the Recorder)
    assert {"ARMATURE_DATA", "OUTLINER_OB_CAMERA", "IMPORT"} <= {x[1] for x in log if x[0] == "icon"}
    make_scene(tmp_path, count=3)
    assert bpy.ops.handhull.estimate_frame() == {"FINISHED"}
    assert bpy.ops.handhull.show_hull() == {"FINISHED"}
    assert bpy.ops.handhull.preview_mask() == {"FINISHED"}
    labels = [x[1] for x in _draw_all() if x[0] == "label"]
    assert any("1 frames keyed, worst 1" in t for t in labels)
    assert any("3 cameras from collection HandHull cameras" in t for t in labels)
    assert any("voxels of 8 mm" in t for t in labels)
