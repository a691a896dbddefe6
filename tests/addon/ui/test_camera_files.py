"""File > Import / Export of cameras in every format of ``engine.cameras.formats``: Blender's
cameras (distortion included) written by the export operator are the engine's reading of the file,
and imported back through the import operator they are the same cameras; bad files change
nothing."""

import bpy
import numpy as np
import pytest

import addon
from addon.convert.cameras import camera_from_blender, cameras_to_blender, scene_cameras
from engine.cameras.camera import make_camera, make_layout
from engine.cameras.formats import FORMATS, read_cameras

pytestmark = pytest.mark.blender

#: Where each format goes (a folder format names its folder; the import picks one of its files).
TARGETS = {
    "handhull": ("cams.json", "cams.json"),
    "anipose": ("calibration.toml", "calibration.toml"),
    "easymocap": ("emc", "emc/intri.yml"),
    "opencv": ("ocv", "ocv"),
    "colmap": ("col", "col/cameras.txt"),
}
SIZE = (640, 480)


@pytest.fixture
def scene():
    addon.register()
    base = make_layout("sphere", 3, 500.0, *SIZE)
    dists = ([-0.1, 0.02, 0.001, -0.002, 0.0], [0.0] * 5, [0.05, -0.01, 0.0, 0.0, 0.0])
    cams = [make_camera(c.name, c.width, c.height, c.K, c.R, c.t, d) for c, d in zip(base, dists)]
    coll = bpy.data.collections.new("HandHull cameras")
    bpy.context.scene.collection.children.link(coll)
    cameras_to_blender(cams, bpy.context.scene, collection=coll, allow_distortion=True)
    bpy.context.scene.handhull.camera_collection = coll
    yield [camera_from_blender(o, bpy.context.scene) for o in scene_cameras(bpy.context.scene)]
    addon.unregister()


def _same(a, b, tol_px=1e-6, tol_mm=1e-6):
    assert [c.name for c in a] == [c.name for c in b]
    for x, y in zip(a, b):
        assert (x.width, x.height) == (y.width, y.height)
        np.testing.assert_allclose(x.K, y.K, atol=tol_px)
        np.testing.assert_allclose(x.R, y.R, atol=1e-6)  # float32 in Blender, decimals in files
        np.testing.assert_allclose(x.t, y.t, atol=tol_mm)
        np.testing.assert_allclose(x.dist, y.dist, atol=1e-9)


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_format_round_trips_through_blender(scene, tmp_path, fmt):
    assert set(TARGETS) == set(FORMATS)
    out, pick = TARGETS[fmt]
    assert bpy.ops.handhull.export_camera_file(filepath=str(tmp_path / out), file_format=fmt) == {"FINISHED"}
    size = {"width": SIZE[0], "height": SIZE[1]} if fmt == "easymocap" else {}
    written = read_cameras(tmp_path / pick, fmt, size=tuple(SIZE) if size else None)
    _same(written, scene, tol_px=1e-5, tol_mm=1e-4)  # text files hold finite decimals
    for o in list(bpy.context.scene.objects):
        bpy.data.objects.remove(o)
    result = bpy.ops.handhull.import_camera_file(filepath=str(tmp_path / pick), **size)  # format guessed
    assert result == {"FINISHED"}
    back = [camera_from_blender(o, bpy.context.scene) for o in scene_cameras(bpy.context.scene)]
    _same(back, scene, tol_px=1e-4, tol_mm=1e-3)
    assert {o.users_collection[0].name for o in scene_cameras(bpy.context.scene)} == {"HandHull cameras"}


def test_bad_camera_files_change_nothing(scene, tmp_path):
    before = sorted(o.name for o in bpy.context.scene.objects)
    (tmp_path / "cams.bin").write_text("x")
    with pytest.raises(RuntimeError, match="cannot tell the camera format"):
        bpy.ops.handhull.import_camera_file(filepath=str(tmp_path / "cams.bin"))
    (tmp_path / "calibration.toml").write_text("[cam_0]\nname = 'a'\n")
    with pytest.raises(RuntimeError, match="calibration.toml"):
        bpy.ops.handhull.import_camera_file(filepath=str(tmp_path / "calibration.toml"))
    with pytest.raises(RuntimeError, match="unknown camera format|cannot tell"):
        bpy.ops.handhull.export_camera_file(filepath=str(tmp_path / "x.bin"))
    assert sorted(o.name for o in bpy.context.scene.objects) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["calibration.toml", "cams.bin"]


def test_a_fisheye_camera_file_is_refused_with_nothing_added(scene, tmp_path):
    from engine.cameras.formats import write_cameras

    c = make_layout("sphere", 2, 500.0, *SIZE)
    fish = make_camera(c[1].name, *SIZE, c[1].K, c[1].R, c[1].t, lens="fisheye", fisheye_dist=[0.1, 0, 0, 0])
    write_cameras(tmp_path / "calibration.toml", [c[0], fish])
    bpy.data.collections.remove(bpy.data.collections["HandHull cameras"])
    before = sorted(o.name for o in bpy.context.scene.objects)
    with pytest.raises(RuntimeError, match="fisheye lens.*command line"):
        bpy.ops.handhull.import_camera_file(filepath=str(tmp_path / "calibration.toml"))
    assert sorted(o.name for o in bpy.context.scene.objects) == before
    assert "HandHull cameras" not in bpy.data.collections
