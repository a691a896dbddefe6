"""Registering: nothing of the engine (nor numba, nor cv2) is imported, nothing is left behind (the
File > Import / Export entries included)."""

import subprocess
import sys

import pytest

from tests.helpers import ROOT

pytestmark = pytest.mark.blender

CODE = r"""
import sys
import bpy
import addon

def ours():
    return sorted(m for m in sys.modules if m in ("numba", "llvmlite", "cv2", "engine")
                  or m.startswith(("engine.", "numba.", "cv2.")) or m.endswith("handhull.engine"))

def menu_entries():
    # our draw functions in File > Import / Export, once per time they are there
    out = []
    for menu in (bpy.types.TOPBAR_MT_file_import, bpy.types.TOPBAR_MT_file_export):
        funcs = getattr(menu.draw, "_draw_funcs", [])
        out += [f.__module__ + "." + f.__name__ for f in funcs if f.__module__.endswith("ui.menus")]
    return out

def leftovers():
    names = [n for n in dir(bpy.types) if n.startswith(("HANDHULL_", "HandHull"))]
    ops = [n for n in dir(bpy.ops.handhull) if not n.startswith("_")]
    props = [n for n in ("handhull",) if hasattr(bpy.types.Scene, n)]
    return names + ops + props + menu_entries()

assert leftovers() == [], leftovers()
addon.register()
assert ours() == [], ours()
assert "HANDHULL_OT_estimate_range" in dir(bpy.types) and bpy.context.scene.handhull.level == 7
assert "HANDHULL_PT_main" in dir(bpy.types)
assert menu_entries() == ["addon.ui.menus.draw_import", "addon.ui.menus.draw_export"], menu_entries()
addon.unregister()
assert leftovers() == [], leftovers()
addon.register()
addon.register()  # registering again re-registers cleanly
assert bpy.ops.handhull.add_rig.poll()
assert len(menu_entries()) == 2, menu_entries()
addon.unregister()
addon.unregister()  # a second unregister is a no-op
assert leftovers() == [], leftovers()
assert ours() == [], ours()
print("OK")
"""


def test_register_twice_imports_no_engine_and_leaves_nothing():
    out = subprocess.run([sys.executable, "-c", CODE], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("OK")


def test_root_init_only_forwards():
    text = (ROOT / "__init__.py").read_text()
    assert "from .addon import register, unregister" in text
    code = [line for line in text.splitlines() if line.strip() and not line.startswith(('"""', "#", "from"))]
    assert code == [], code


#: What the add-on registers, in order: the names scripts, keymaps and saved files refer to.
REGISTERED = [
    ("HandHullSettings", None),
    ("HandHullPreferences", "handhull"),
    ("HANDHULL_OT_add_rig", "Add Hand Rig"),
    ("HANDHULL_OT_fit_hand_shape", "Fit Hand Shape"),
    ("HANDHULL_OT_add_camera_rig", "Add Camera Rig"),
    ("HANDHULL_OT_import_cameras", "Import cameras.json"),
    ("HANDHULL_OT_export_cameras", "Export cameras.json"),
    ("HANDHULL_OT_render_silhouettes", "Render Silhouettes"),
    ("HANDHULL_OT_render_silhouettes_range", "Render Silhouettes (Range)"),
    ("HANDHULL_OT_frame_range_from_scene", "Scene Range"),
    ("HANDHULL_OT_preview_mask", "Preview Mask"),
    ("HANDHULL_OT_estimate_frame", "Estimate Frame"),
    ("HANDHULL_OT_estimate_range", "Estimate Range"),
    ("HANDHULL_OT_show_hull", "Show Voxel Model"),
    ("HANDHULL_OT_toggle_hull", "Show/Hide Voxel Model"),
    ("HANDHULL_PT_main", "HandHull"),
    ("HANDHULL_PT_rig", "Rig"),
    ("HANDHULL_PT_cameras", "Cameras"),
    ("HANDHULL_PT_silhouettes", "Silhouettes"),
    ("HANDHULL_PT_estimate", "Estimate"),
    ("HANDHULL_PT_results", "Results"),
    ("HANDHULL_OT_import_poses", "Import Poses (.jsonl)"),
    ("HANDHULL_OT_retarget", "Retarget"),
    ("HANDHULL_OT_save_bonemap", "Save Bone Map"),
    ("HANDHULL_OT_export_bvh", "Export BVH"),
    ("HANDHULL_OT_export_fbx", "Export FBX"),
    ("HANDHULL_OT_export_keypoints", "Export Keypoints"),
    ("HANDHULL_PT_animation", "Animation"),
    ("HANDHULL_OT_calibrate", "Calibrate Cameras"),
    ("HANDHULL_OT_cut_silhouettes", "Cut Silhouettes"),
    ("HANDHULL_OT_preview_silhouette", "Preview Silhouette"),
    ("HANDHULL_OT_import_camera_file", "Import Cameras"),
    ("HANDHULL_OT_export_camera_file", "Export Cameras"),
]


def test_registers_every_class_in_order():
    import bpy

    import addon

    classes = addon._classes()
    got = [(c.__name__, getattr(c, "bl_label", getattr(c, "bl_idname", None))) for c in classes]
    assert got == REGISTERED
    for c in classes:  # Blender's naming: handhull.<name> for HANDHULL_OT_<name>
        if "_OT_" in c.__name__:
            assert c.bl_idname == "handhull." + c.__name__.split("_OT_")[1]
        if "_PT_" in c.__name__:
            assert c.bl_idname == c.__name__ and c.bl_category == "HandHull"
    job_ops = [c for c in classes if hasattr(c, "make_job")]  # the long jobs can be aborted
    assert [c.bl_idname for c in job_ops] == [
        "handhull.render_silhouettes_range",
        "handhull.estimate_frame",
        "handhull.estimate_range",
        "handhull.calibrate",
        "handhull.cut_silhouettes",
    ]
    assert not hasattr(bpy.types.Operator, "cancel") and all(callable(c.cancel) for c in job_ops)
