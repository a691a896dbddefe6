"""Panels cannot be drawn in background mode: draw them into a recording layout instead."""

import sys
from pathlib import Path
from types import SimpleNamespace

import bpy
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from addon_scene import make_scene  # noqa: E402

import addon  # noqa: E402
from addon import panels  # noqa: E402

pytestmark = pytest.mark.blender


@pytest.fixture(scope="module", autouse=True)
def registered():
    addon.register()
    yield
    addon.unregister()


class Recorder:
    """Accepts every layout call; records operators, properties and labels."""

    def __init__(self, log):
        self.log = log

    def __getattr__(self, name):
        def call(*args, **kwargs):
            if name == "operator":
                self.log.append(("operator", args[0]))
                return SimpleNamespace()
            if name == "prop":
                owner, prop = args[0], args[1]
                assert prop in owner.bl_rna.properties, prop  # a typo would fail to draw
                self.log.append(("prop", prop))
            if name == "label":
                self.log.append(("label", kwargs.get("text", "")))
            return Recorder(self.log)

        return call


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
    make_scene(tmp_path, count=3)
    assert bpy.ops.handhull.estimate_frame() == {"FINISHED"}
    assert bpy.ops.handhull.show_hull() == {"FINISHED"}
    assert bpy.ops.handhull.preview_mask() == {"FINISHED"}
    labels = [x[1] for x in _draw_all() if x[0] == "label"]
    assert any("1 frames keyed, worst 1" in t for t in labels)
    assert any("3 cameras from collection HandHull cameras" in t for t in labels)
    assert any("voxels of 8 mm" in t for t in labels)
