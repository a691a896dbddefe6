"""Blender camera <-> engine camera: projections against Blender's own, round trips, refusals."""

import json
import math

import bpy
import numpy as np
import pytest
from bpy_extras.object_utils import world_to_camera_view
from mathutils import Vector

from addon.convert import cameras as bcam
from addon.core.units import MM_PER_UNIT, to_blender, to_mm
from engine.cameras.camera import Camera, load_cameras, make_camera, make_layout, save_cameras
from engine.errors import CameraError

pytestmark = pytest.mark.blender


def _new_camera(name="cam", location=(0.3, -0.5, 0.2), rotation=(1.2, 0.1, 0.4), scale=(1, 1, 1)):
    data = bpy.data.cameras.new(name)
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    obj.location, obj.rotation_euler, obj.scale = location, rotation, scale
    bpy.context.view_layer.update()
    return obj


def _points_in_view(obj, n, rng):
    """World points (n, 3) metres in front of a Blender camera."""
    mw = np.array(obj.matrix_world)
    rot = mw[:3, :3] / np.linalg.norm(mw[:3, :3], axis=0)
    local = np.column_stack([rng.uniform(-0.2, 0.2, n), rng.uniform(-0.2, 0.2, n), -rng.uniform(0.5, 2, n)])
    return local @ rot.T + mw[:3, 3]


def _blender_pixels(scene, obj, points, w, h):
    """Blender's own projection: world_to_camera_view -> OpenCV pixels."""
    out = []
    for p in points:
        v = world_to_camera_view(scene, obj, Vector(p))
        out.append((v.x * w - 0.5, (1 - v.y) * h - 0.5))
    return np.array(out)


# -- units ------------------------------------------------------------------------------------


def test_units_points_and_matrices():
    pts = np.array([[1.0, -2.0, 0.5]])
    assert np.allclose(to_mm(pts), pts * 1000)
    assert np.allclose(to_blender(to_mm(pts)), pts)
    m = np.eye(4)
    m[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    m[:3, 3] = (0.1, 0.2, 0.3)
    mm = to_mm(m)
    assert np.allclose(mm[:3, :3], m[:3, :3])  # rotation untouched
    assert np.allclose(mm[:3, 3], (100, 200, 300))
    assert np.allclose(to_blender(mm), m)
    assert MM_PER_UNIT == 1000.0
    with pytest.raises(ValueError, match="expected points"):
        to_mm(np.zeros((2, 2)))


# -- Blender -> engine against Blender's projection -------------------------------------------


@pytest.mark.parametrize("fit", ["AUTO", "HORIZONTAL", "VERTICAL"])
@pytest.mark.parametrize("size", [(640, 480), (480, 640)])
@pytest.mark.parametrize("aspect", [(1.0, 1.0), (1.0, 1.5), (2.0, 1.0)])
@pytest.mark.parametrize("percent", [100, 50])
def test_projection_matches_world_to_camera_view(fit, size, aspect, percent):
    rng = np.random.default_rng(7)
    scene = bpy.context.scene
    obj = _new_camera(scale=(2, 2, 2))  # scale must be ignored
    cd = obj.data
    cd.sensor_fit, cd.lens, cd.sensor_width, cd.sensor_height = fit, 40.0, 36.0, 20.0
    cd.shift_x, cd.shift_y = 0.1, -0.07
    r = scene.render
    r.resolution_x, r.resolution_y = size
    r.pixel_aspect_x, r.pixel_aspect_y = aspect
    r.resolution_percentage = percent
    cam = bcam.camera_from_blender(obj, scene)
    assert (cam.width, cam.height) == (size[0] * percent // 100, size[1] * percent // 100)
    pts = _points_in_view(obj, 25, rng)
    ref = _blender_pixels(scene, obj, pts, cam.width, cam.height)
    assert np.abs(cam.project(pts * 1000) - ref).max() < 0.1


def test_json_cameras_project_like_blender(tmp_path):
    """cameras.json -> Blender (incl. fx != fy, portrait, off-centre) -> Blender's own projection."""
    rng = np.random.default_rng(3)
    scene = bpy.context.scene
    base = make_layout("sphere", 2, 500, 640, 480)
    for fx, fy, w, h, cx, cy in [
        (900.0, 600.0, 300, 420, 170.0, 190.0),
        (800.0, 1000.0, 640, 480, 300.0, 260.0),
    ]:
        cam = make_camera("odd", w, h, [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], base[1].R, base[1].t)
        save_cameras(tmp_path / "c.json", [cam])
        (obj,) = bcam.import_cameras(tmp_path / "c.json", scene)  # sets the scene size and aspect
        bpy.context.view_layer.update()
        pts = _points_in_view(obj, 25, rng)
        ref = _blender_pixels(scene, obj, pts, w, h)
        assert np.abs(cam.project(pts * 1000) - ref).max() < 0.1
        assert (scene.render.resolution_x, scene.render.resolution_y) == (w, h)


# -- round trips ------------------------------------------------------------------------------


def _assert_same_camera(a, b):
    assert (a.name, a.width, a.height) == (b.name, b.width, b.height)
    assert np.allclose(a.K, b.K, atol=1e-6)
    assert np.allclose(a.R, b.R, atol=1e-6)
    assert np.allclose(a.t, b.t, atol=1e-3)  # mm; Blender stores float32 metres
    assert np.allclose(a.dist, b.dist)


def test_engine_blender_engine_round_trip():
    scene = bpy.context.scene
    cams = make_layout("sphere", 8, 500, 640, 480)
    cams.append(make_camera("odd", 300, 420, [[900, 0, 170], [0, 600, 190], [0, 0, 1]], cams[0].R, cams[0].t))
    objs = [bcam.camera_to_blender(c, scene) for c in cams]
    scene.render.resolution_x = 100  # per-camera properties win over the scene's settings
    for c, o in zip(cams, objs):
        assert o[bcam.PROP_WIDTH] == c.width and o[bcam.PROP_HEIGHT] == c.height
        _assert_same_camera(c, bcam.camera_from_blender(o, scene))
    # update in place: same object, new values
    moved = make_camera("cam01", 320, 240, cams[3].K, cams[3].R, cams[3].t)
    again = bcam.camera_to_blender(moved, scene)
    assert again == objs[0]
    assert len([o for o in scene.objects if o.type == "CAMERA"]) == 9
    _assert_same_camera(moved, bcam.camera_from_blender(again, scene))


def test_blender_json_blender_round_trip(tmp_path):
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 800, 600
    scene.render.pixel_aspect_y = 1.25
    a = _new_camera("A")
    a.data.sensor_fit, a.data.lens, a.data.shift_x = "VERTICAL", 35.0, 0.05
    b = _new_camera("B", location=(-1, 2, 0.5), rotation=(0.3, -0.4, 2.0))
    b.data.sensor_fit, b.data.lens = "AUTO", 70.0
    path = tmp_path / "cameras.json"
    first = bcam.export_cameras(path, scene)
    assert [c.name for c in first] == ["A", "B"]
    assert json.loads(path.read_text())["units"] == "mm"
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    objs = bcam.import_cameras(path, scene)
    assert [o.name for o in objs] == ["A", "B"]
    for c, o in zip(first, objs):
        _assert_same_camera(c, bcam.camera_from_blender(o, scene))
    second = bcam.export_cameras(tmp_path / "again.json", scene)
    for c, d in zip(load_cameras(path), second):
        _assert_same_camera(c, d)


def test_distortion_kept_only_when_allowed():
    scene = bpy.context.scene
    cam = make_layout("ring", 1, 500, 64, 48)[0]
    distorted = make_camera("d", 64, 48, cam.K, cam.R, cam.t, [0.1, -0.02, 0.001, 0.0, 0.0])
    with pytest.raises(CameraError, match="distortion"):
        bcam.camera_to_blender(distorted, scene)
    assert bpy.data.objects.get("d") is None
    obj = bcam.camera_to_blender(distorted, scene, allow_distortion=True)
    _assert_same_camera(distorted, bcam.camera_from_blender(obj, scene))
    bcam.camera_to_blender(make_camera("d", 64, 48, cam.K, cam.R, cam.t), scene)
    assert bcam.PROP_DIST not in obj


def test_fisheye_cameras_refused_even_with_distortion_allowed():
    scene = bpy.context.scene
    cam = make_layout("ring", 1, 500, 64, 48)[0]
    fish = make_camera("f", 64, 48, cam.K, cam.R, cam.t, lens="fisheye", fisheye_dist=[0.02, 0, 0, 0])
    for allow in (False, True):
        with pytest.raises(CameraError, match="fisheye lens"):
            bcam.camera_to_blender(fish, scene, allow_distortion=allow)
    assert bpy.data.objects.get("f") is None


# -- refusals ---------------------------------------------------------------------------------


def _raw_camera(K=None, R=None, t=None, name="raw"):
    good = make_layout("ring", 1, 500, 64, 48)[0]
    return Camera(
        name,
        64,
        48,
        np.array(good.K if K is None else K, float),
        np.array(good.R if R is None else R, float),
        np.array(good.t if t is None else t, float),
        np.zeros(5),
    )


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"K": [[100, 3, 32], [0, 100, 24], [0, 0, 1]]}, "skew"),
        ({"K": [[math.nan, 0, 32], [0, 100, 24], [0, 0, 1]]}, "NaN"),
        ({"t": [0, math.inf, 500]}, "NaN or infinity"),
        ({"R": np.diag([1.0, 1.0, -1.0])}, "not a rotation"),
        ({"K": [[1000, 0, 32], [0, 1, 24], [0, 0, 1]]}, "pixel aspect"),
        ({"K": [[1.5, 0, 32], [0, 1.5, 24], [0, 0, 1]]}, "lens"),  # within the engine bounds (1 px)
        ({"K": [[100, 0, 5000], [0, 100, 24], [0, 0, 1]]}, "principal point"),
    ],
)
def test_camera_to_blender_refuses(kwargs, message):
    with pytest.raises(CameraError, match=message):
        bcam.camera_to_blender(_raw_camera(**kwargs), bpy.context.scene)
    assert bpy.data.objects.get("raw") is None and not bpy.data.cameras


def test_camera_to_blender_refuses_other_types_and_names():
    scene = bpy.context.scene
    with pytest.raises(CameraError, match="engine Camera"):
        bcam.camera_to_blender({"name": "x"}, scene)
    mesh = bpy.data.objects.new("taken", bpy.data.meshes.new("taken"))
    scene.collection.objects.link(mesh)
    with pytest.raises(CameraError, match="not a camera"):
        bcam.camera_to_blender(_raw_camera(name="taken"), scene)
    with pytest.raises(CameraError, match="63 bytes"):
        bcam.camera_to_blender(_raw_camera(name="c" * 64), scene)


def test_camera_from_blender_refuses_bad_objects():
    scene = bpy.context.scene
    empty = bpy.data.objects.new("empty", None)
    scene.collection.objects.link(empty)
    with pytest.raises(CameraError, match="not a camera"):
        bcam.camera_from_blender(empty, scene)
    obj = _new_camera()
    obj.data.type = "ORTHO"
    with pytest.raises(CameraError, match="perspective"):
        bcam.camera_from_blender(obj, scene)
    obj.data.type = "PERSP"
    obj.data.lens = math.nan
    with pytest.raises(CameraError, match="not finite"):
        bcam.camera_from_blender(obj, scene)
    obj.data.lens = 50.0
    bcam.camera_from_blender(obj, scene)  # fine again


@pytest.mark.parametrize(
    "transform, message",
    [
        ({"location": (math.nan, 0, 0)}, "NaN"),
        ({"scale": (1, 0, 1)}, "zero scale"),
        ({"scale": (1, -1, 1)}, "mirrors"),
        ({"parent_scale": (1, 3, 1)}, "sheared"),
    ],
)
def test_camera_from_blender_refuses_bad_transforms(transform, message):
    scene = bpy.context.scene
    obj = _new_camera()
    if "parent_scale" in transform:
        parent = bpy.data.objects.new("parent", None)
        scene.collection.objects.link(parent)
        parent.scale = transform["parent_scale"]
        obj.parent = parent
    for key in ("location", "scale"):
        if key in transform:
            setattr(obj, key, transform[key])
    bpy.context.view_layer.update()
    with pytest.raises(CameraError, match=message):
        bcam.camera_from_blender(obj, scene)


@pytest.mark.parametrize("width, height", [(-3, 48), ("64", 48), (64, None), (True, 48)])
def test_bad_size_properties_refused(width, height):
    obj = _new_camera()
    obj[bcam.PROP_WIDTH] = width
    if height is not None:
        obj[bcam.PROP_HEIGHT] = height
    with pytest.raises(CameraError, match="positive integer"):
        bcam.camera_from_blender(obj, bpy.context.scene)


def test_bad_aspect_property_and_empty_scene_size_refused():
    scene = bpy.context.scene
    obj = _new_camera()
    obj[bcam.PROP_WIDTH], obj[bcam.PROP_HEIGHT], obj[bcam.PROP_ASPECT_Y] = 64, 48, -1.0
    with pytest.raises(CameraError, match="positive number"):
        bcam.camera_from_blender(obj, scene)
    plain = _new_camera("plain")
    scene.render.resolution_x, scene.render.resolution_percentage = 4, 1
    with pytest.raises(CameraError, match="empty"):
        bcam.camera_from_blender(plain, scene)


def test_import_with_a_bad_camera_changes_nothing(tmp_path):
    good = make_layout("ring", 2, 500, 64, 48)
    bad = make_camera("bad", 64, 48, good[0].K, good[0].R, good[0].t, [0.1, 0, 0, 0, 0])
    save_cameras(tmp_path / "c.json", [good[0], bad, good[1]])
    with pytest.raises(CameraError, match="distortion"):
        bcam.import_cameras(tmp_path / "c.json", bpy.context.scene)
    assert not bpy.data.objects and not bpy.data.cameras


def test_export_without_cameras_refused(tmp_path):
    with pytest.raises(CameraError, match="no cameras"):
        bcam.export_cameras(tmp_path / "c.json", bpy.context.scene)
    assert not (tmp_path / "c.json").exists()
