"""Bad input to the handhull.* operators (issue 17): refused with an error report, scene unchanged.

Table-driven like ``tests/test_fuzz.py``, with broken files from the same tables
(:mod:`tests.helpers.fuzz_cases`); what needs a window (a modal job aborted, saving during a job)
is not tested here.
"""

import json

import bpy
import cv2
import numpy as np
import pytest

import addon
from engine.cameras.camera import make_layout, save_cameras
from engine.model.pose import pose_to_dict
from engine.model.rig import load_rig
from tests.helpers.addon_scene import make_scene, state
from tests.helpers.fuzz_cases import CAMERA_FILES, HUGE

pytestmark = pytest.mark.blender


@pytest.fixture(scope="module", autouse=True)
def registered():
    addon.register()
    yield
    addon.unregister()


def _refused(op, match, **kwargs):
    before = state()
    with pytest.raises(RuntimeError, match=match):
        op(**kwargs)
    assert state() == before  # a refusal changes nothing


CAMERA_CASES = {
    "name_dotdot": "not '.' or '..'",
    "name_slash": "it names files",
    "fx_huge": "focal lengths",
    "t_huge": "translation t is beyond",
    "k1_huge": "distortion .* out of range",
    "size_huge": "width must be an integer",
    "deep": "nested more than 64 levels",
    "fx_huge_int": "integer of 400 digits",
    "not_json": "not valid JSON",
}


@pytest.mark.parametrize("name", sorted(CAMERA_CASES))
def test_import_cameras_refuses_a_bad_file(tmp_path, name):
    save_cameras(tmp_path / "good.json", make_layout("sphere", 3, 500, 96, 72))
    mutation = CAMERA_FILES[name]
    data = json.loads((tmp_path / "good.json").read_text())
    value = mutation(data) if callable(mutation) else mutation
    (tmp_path / "bad.json").write_text(value if isinstance(value, str) else json.dumps(value))
    _refused(bpy.ops.handhull.import_cameras, CAMERA_CASES[name], filepath=str(tmp_path / "bad.json"))


def _pose_line(frame, **dofs):
    rig = load_rig("hand31")
    return json.dumps({"frame": frame, **pose_to_dict(rig, rig.pose_vector(dofs))})


POSE_FILES = {
    "huge_int": (
        lambda: _pose_line(1)
        + "\n"
        + _pose_line(2).replace('"index.mp.flex": 0.0', f'"index.mp.flex": {HUGE}'),
        "integer of 400 digits|out of range",
    ),
    "unknown_dof": (lambda: _pose_line(1).replace("index.mp.flex", "index.xyz"), "unknown DOF 'index.xyz'"),
    "out_of_range": (
        lambda: _pose_line(1).replace('"index.pip.flex": 0.0', '"index.pip.flex": 500'),
        "outside its range",
    ),
    "not_json": (lambda: _pose_line(1) + "\n{frame", "not valid JSON"),
    "no_frame": (lambda: _pose_line(1).replace('"frame": 1, ', ""), 'integer "frame"'),
}


@pytest.mark.parametrize("name", sorted(POSE_FILES))
def test_import_poses_refuses_a_bad_file_and_keys_nothing(tmp_path, name):
    assert bpy.ops.handhull.add_rig(side="R") == {"FINISHED"}
    text, match = POSE_FILES[name]
    (tmp_path / "poses.jsonl").write_text(text() + "\n")
    _refused(bpy.ops.handhull.import_poses, match, filepath=str(tmp_path / "poses.jsonl"))


def test_export_cameras_to_an_unwritable_path_writes_nothing(tmp_path):
    save_cameras(tmp_path / "in.json", make_layout("sphere", 3, 500, 96, 72))
    assert bpy.ops.handhull.import_cameras(filepath=str(tmp_path / "in.json")) == {"FINISHED"}
    (tmp_path / "afile").write_text("x")
    listing = sorted(p.name for p in tmp_path.rglob("*"))
    _refused(
        bpy.ops.handhull.export_cameras,
        "is a file, not a folder",
        filepath=str(tmp_path / "afile" / "out.json"),
    )
    (tmp_path / "adir.json").mkdir()
    _refused(bpy.ops.handhull.export_cameras, "it is a folder", filepath=str(tmp_path / "adir.json"))
    assert sorted(p.name for p in tmp_path.rglob("*")) == sorted([*listing, "adir.json"])


BAD_MASKS = {
    "all_hand": (lambda h, w: np.full((h, w), 255, np.uint8), "no background in view"),
    "rgba_opaque": (lambda h, w: np.full((h, w, 4), 255, np.uint8), "same alpha"),
    "text": (None, "not a readable image"),
}


def test_estimate_frame_refuses_bad_masks_and_keys_nothing(tmp_path):
    make_scene(tmp_path, count=3)
    masks = tmp_path / "masks"
    good = (masks / "cam02.png").read_bytes()
    h, w = cv2.imread(str(masks / "cam02.png"), cv2.IMREAD_UNCHANGED).shape[:2]
    for image, match in BAD_MASKS.values():
        if image is None:
            (masks / "cam02.png").write_text("not an image")
        else:
            cv2.imwrite(str(masks / "cam02.png"), image(h, w))
        _refused(bpy.ops.handhull.estimate_frame, match)
        (masks / "cam02.png").write_bytes(good)


def test_render_and_save_bonemap_to_unwritable_paths_write_nothing(tmp_path):
    make_scene(tmp_path, count=3, render=False)
    (tmp_path / "afile").write_text("x")
    listing = sorted(p.name for p in tmp_path.rglob("*"))
    s = bpy.context.scene.handhull
    s.masks_dir = str(tmp_path / "afile" / "masks")
    _refused(bpy.ops.handhull.render_silhouettes, "afile is a file, not a folder")
    _refused(
        bpy.ops.handhull.save_bonemap,
        "afile is a file, not a folder",
        filepath=str(tmp_path / "afile" / "m.json"),
    )
    assert sorted(p.name for p in tmp_path.rglob("*")) == listing
    s.masks_dir = str(tmp_path / "masks")  # the same scene renders where it can
    assert bpy.ops.handhull.render_silhouettes() == {"FINISHED"}
    assert sorted(p.name for p in (tmp_path / "masks").iterdir()) == ["cam01.png", "cam02.png", "cam03.png"]
