"""Blender camera objects <-> engine cameras (OpenCV convention, ``cameras.json``).

Frames and units: Blender world in metres, a Blender camera looks down its local -Z with +Y up;
the engine camera frame is x right, y down, z forward, world in millimetres, pixel centres on
integer coordinates (see ``engine/cameras.py``). With ``W, H`` the effective image size and
``ycor = pixel_aspect_y / pixel_aspect_x``:

- sensor fit: AUTO is horizontal when ``pixel_aspect_x * W >= pixel_aspect_y * H`` and always
  uses ``sensor_width``; HORIZONTAL uses ``sensor_width``, VERTICAL ``sensor_height``;
- ``viewfac = W`` (horizontal) or ``ycor * H`` (vertical); ``fx = lens * viewfac / sensor``,
  ``fy = fx / ycor``; ``cx = W/2 - shift_x * viewfac - 0.5``, ``cy = H/2 + shift_y * viewfac / ycor - 0.5``;
- ``R_bl`` = transpose of the (column-normalised, i.e. scale ignored) rotation of
  ``matrix_world``, ``t_bl = -R_bl @ location``; ``R = diag(1, -1, -1) @ R_bl``,
  ``t = diag(1, -1, -1) @ t_bl``.

Image size. A Blender scene has one render resolution and pixel aspect, ``cameras.json`` one
size per camera. A camera object may carry its own size as custom properties (written by
:func:`camera_to_blender`, so every camera imported from JSON has them):

- ``handhull_width``, ``handhull_height`` (int, pixels, the final size: no percentage applied),
- ``handhull_pixel_aspect_x``, ``handhull_pixel_aspect_y`` (float, default 1),
- ``handhull_dist`` (5 floats, OpenCV distortion; only with ``allow_distortion=True``, and
  Blender renders ignore it).

A camera without ``handhull_width``/``handhull_height`` uses the scene's render settings:
``resolution_x/y * resolution_percentage // 100`` and ``pixel_aspect_x/y``. Render borders are
ignored. Only perspective cameras are supported.
"""

from __future__ import annotations

import math

import bpy
import numpy as np
from mathutils import Matrix

from ..core.runtime import engine_module
from ..core.units import to_blender, to_mm

PROP_WIDTH = "handhull_width"
PROP_HEIGHT = "handhull_height"
PROP_ASPECT_X = "handhull_pixel_aspect_x"
PROP_ASPECT_Y = "handhull_pixel_aspect_y"
PROP_DIST = "handhull_dist"

#: Sensor width (mm) given to cameras created from JSON (Blender's default).
DEFAULT_SENSOR_MM = 36.0
#: Clip range (m) of cameras created from JSON: a hand is 0.05-5 m from a capture camera.
DEFAULT_CLIP_M = (0.01, 100.0)
#: Largest deviation from orthonormal accepted in a camera's normalised rotation (shear test).
ORTHO_TOL = 1e-5
_FLIP = np.diag([1.0, -1.0, -1.0])
_MAX_NAME_BYTES = 63  # Blender ID names


def _errors():
    return engine_module("errors")


def _fail(msg):
    raise _errors().CameraError(msg)


def _positive_int_prop(obj, key):
    v = obj.get(key)
    if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
        _fail(f"camera {obj.name!r}: custom property {key!r} = {v!r} must be a positive integer (pixels)")
    return v


def _aspect_prop(obj, key):
    v = obj.get(key, 1.0)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        _fail(f"camera {obj.name!r}: custom property {key!r} = {v!r} must be a positive number")
    return float(v)


def render_size(obj, scene) -> tuple:
    """Effective image size and pixel aspect of a camera object.

    Returns
    -------
    (width, height, pixel_aspect_x, pixel_aspect_y) : (int, int, float, float)
        From the object's ``handhull_*`` custom properties when it has them, else from
        ``scene.render`` (resolution times percentage, integer division as Blender does).
    """
    if PROP_WIDTH in obj or PROP_HEIGHT in obj:
        w = _positive_int_prop(obj, PROP_WIDTH)
        h = _positive_int_prop(obj, PROP_HEIGHT)
        return w, h, _aspect_prop(obj, PROP_ASPECT_X), _aspect_prop(obj, PROP_ASPECT_Y)
    r = scene.render
    w = r.resolution_x * r.resolution_percentage // 100
    h = r.resolution_y * r.resolution_percentage // 100
    if w <= 0 or h <= 0:
        _fail(f"scene {scene.name!r}: render size {w}x{h} is empty; raise resolution or percentage")
    return w, h, float(r.pixel_aspect_x), float(r.pixel_aspect_y)


def world_to_camera_rt(matrix_world, where="camera") -> tuple:
    """OpenCV (R, t mm) of a Blender camera's ``matrix_world`` (metres), scale ignored.

    Raises ``CameraError`` for non-finite values, zero scale, shear or a mirroring scale.
    """
    mw = np.array(matrix_world, dtype=np.float64)
    if mw.shape != (4, 4) or not np.isfinite(mw).all():
        _fail(f"{where}: matrix_world contains NaN or infinity; fix the object's transform")
    rot = mw[:3, :3]
    norms = np.linalg.norm(rot, axis=0)
    if (norms < 1e-12).any():
        _fail(f"{where}: matrix_world has zero scale on an axis; set the camera's scale to 1")
    rot = rot / norms
    if np.abs(rot.T @ rot - np.eye(3)).max() > ORTHO_TOL:
        _fail(f"{where}: matrix_world is sheared (non-uniformly scaled parent?); clear the shear")
    if np.linalg.det(rot) < 0:
        _fail(f"{where}: matrix_world mirrors (negative scale); use a positive scale")
    R_bl = rot.T
    t_bl = -R_bl @ to_mm(mw[:3, 3])
    return _FLIP @ R_bl, _FLIP @ t_bl


def camera_from_blender(obj, scene, name: str | None = None):
    """Engine camera of a Blender camera object.

    Parameters
    ----------
    obj : bpy.types.Object
        A perspective camera object.
    scene : bpy.types.Scene
        Supplies the image size for cameras without ``handhull_width``/``handhull_height``.
    name : str, optional
        Engine camera name (default ``obj.name``); it names the mask files.

    Returns
    -------
    engine.cameras.Camera
        K (3, 3), R (3, 3), t (3,) mm, dist (5,) (zero unless ``handhull_dist`` is set).
    """
    if obj is None or getattr(obj, "type", None) != "CAMERA":
        _fail(f"{getattr(obj, 'name', obj)!r} is not a camera object")
    cd = obj.data
    where = f"camera {obj.name!r}"
    if cd.type != "PERSP":
        _fail(f"{where}: type {cd.type} is not supported; use a perspective camera")
    w, h, pax, pay = render_size(obj, scene)
    ycor = pay / pax
    if cd.sensor_fit == "AUTO":
        horizontal, sensor = pax * w >= pay * h, cd.sensor_width
    elif cd.sensor_fit == "HORIZONTAL":
        horizontal, sensor = True, cd.sensor_width
    else:
        horizontal, sensor = False, cd.sensor_height
    viewfac = w if horizontal else ycor * h
    fx = cd.lens * viewfac / sensor
    fy = fx / ycor
    cx = w / 2 - cd.shift_x * viewfac - 0.5
    cy = h / 2 + cd.shift_y * viewfac / ycor - 0.5
    values = (fx, fy, cx, cy, cd.lens, sensor, cd.shift_x, cd.shift_y)
    if not all(math.isfinite(v) for v in values):
        _fail(f"{where}: lens, sensor or shift is not finite")
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    R, t = world_to_camera_rt(obj.matrix_world, where)
    dist = obj.get(PROP_DIST)
    if dist is not None:
        dist = list(dist)
    return engine_module("cameras.camera").make_camera(name or obj.name, w, h, K, R, t, dist)


def blender_settings(cam, allow_distortion: bool = False) -> dict:
    """What :func:`camera_to_blender` writes for an engine camera (no Blender state touched).

    Returns a mapping with ``lens``, ``sensor_width``, ``shift_x``, ``shift_y``, ``width``,
    ``height``, ``pixel_aspect_x``, ``pixel_aspect_y`` and ``matrix_world`` ((4, 4), metres).
    Raises ``CameraError`` for skew, non-finite values, non-rotations (the engine's checks),
    distortion (unless ``allow_distortion``) and values Blender cannot hold.
    """
    cams = engine_module("cameras.camera")
    if not isinstance(cam, cams.Camera):
        _fail(f"expected an engine Camera, got {type(cam).__name__}")
    if getattr(cam, "lens", "pinhole") != "pinhole":
        _fail(
            f"camera {cam.name!r} has a {cam.lens} lens, which HandHull cannot put in Blender yet; "
            "use the camera file with the command line (python -m engine carve/fit/track), which "
            "handles fisheye lenses, or import a pinhole calibration of the same rig"
        )
    cam = cams.make_camera(cam.name, cam.width, cam.height, cam.K, cam.R, cam.t, cam.dist)  # re-validate
    where = f"camera {cam.name!r}"
    if cam.has_distortion and not allow_distortion:
        _fail(
            f"{where}: has lens distortion {cam.dist.tolist()}, which a Blender camera cannot "
            "model; undistort the images (dist = 0) or pass allow_distortion=True"
        )
    fx, fy, cx, cy = cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]
    w, h = cam.width, cam.height
    ycor = fx / fy
    if not 1 / 200 <= ycor <= 200:
        _fail(f"{where}: fx / fy = {ycor:g} needs a pixel aspect outside Blender's range [1, 200]")
    pax, pay = (1.0, ycor) if ycor >= 1 else (1.0 / ycor, 1.0)
    lens = fx * DEFAULT_SENSOR_MM / w
    if not 1.0 <= lens <= 5000.0:
        _fail(
            f"{where}: fx = {fx:g} px on a {w} px wide image gives a {lens:g} mm lens on a "
            f"{DEFAULT_SENSOR_MM:g} mm sensor, outside Blender's range [1, 5000] mm"
        )
    shift_x = (w / 2 - 0.5 - cx) / w
    shift_y = (cy + 0.5 - h / 2) * ycor / w
    if max(abs(shift_x), abs(shift_y)) > 10:
        _fail(f"{where}: principal point ({cx:g}, {cy:g}) is too far outside the image for Blender")
    mw = np.eye(4)
    R_bl = _FLIP @ cam.R
    mw[:3, :3] = R_bl.T
    mw[:3, 3] = to_blender(cam.center)
    return {
        "lens": lens,
        "sensor_width": DEFAULT_SENSOR_MM,
        "shift_x": shift_x,
        "shift_y": shift_y,
        "width": w,
        "height": h,
        "pixel_aspect_x": pax,
        "pixel_aspect_y": pay,
        "matrix_world": mw,
        "dist": cam.dist.tolist() if cam.has_distortion else None,
        "name": cam.name,
    }


def _check_target_name(name):
    if len(name.encode("utf-8")) > _MAX_NAME_BYTES:
        _fail(f"camera name {name!r} is longer than Blender's {_MAX_NAME_BYTES} bytes")
    obj = bpy.data.objects.get(name)
    if obj is not None and obj.type != "CAMERA":
        _fail(f"object {name!r} exists and is a {obj.type}, not a camera; rename it or pick another name")


def camera_to_blender(cam, scene, collection=None, name: str | None = None, allow_distortion: bool = False):
    """Create or update the Blender camera object of an engine camera.

    Parameters
    ----------
    cam : engine.cameras.Camera
    scene : bpy.types.Scene
        New objects are linked to ``collection``, else to ``scene.collection``.
    collection : bpy.types.Collection, optional
    name : str, optional
        Object name (default ``cam.name``). An existing camera object of that name is updated
        in place; an existing non-camera object of that name is an error.
    allow_distortion : bool
        Keep a non-zero ``cam.dist`` as the ``handhull_dist`` property instead of refusing it.

    Returns
    -------
    bpy.types.Object : the camera, with ``handhull_*`` size properties (see module doc).
    """
    s = blender_settings(cam, allow_distortion)
    name = name or s["name"]
    _check_target_name(name)
    obj = bpy.data.objects.get(name)
    target = collection if collection is not None else scene.collection
    if obj is None:
        data = bpy.data.cameras.new(name)
        data.clip_start, data.clip_end = DEFAULT_CLIP_M
        obj = bpy.data.objects.new(name, data)
        target.objects.link(obj)
    elif collection is not None and obj.name not in collection.objects:
        collection.objects.link(obj)
    cd = obj.data
    cd.type = "PERSP"
    cd.lens_unit = "MILLIMETERS"
    cd.sensor_fit = "HORIZONTAL"
    cd.sensor_width = s["sensor_width"]
    cd.lens = s["lens"]
    cd.shift_x = s["shift_x"]
    cd.shift_y = s["shift_y"]
    obj[PROP_WIDTH] = int(s["width"])
    obj[PROP_HEIGHT] = int(s["height"])
    obj[PROP_ASPECT_X] = float(s["pixel_aspect_x"])
    obj[PROP_ASPECT_Y] = float(s["pixel_aspect_y"])
    if s["dist"] is not None:
        obj[PROP_DIST] = s["dist"]
    elif PROP_DIST in obj:
        del obj[PROP_DIST]
    obj.matrix_world = Matrix(s["matrix_world"].tolist())
    return obj


def scene_cameras(scene) -> list:
    """The scene's camera objects, sorted by name."""
    return sorted((o for o in scene.objects if o.type == "CAMERA"), key=lambda o: o.name)


def export_cameras(path, scene, objects=None) -> list:
    """Write ``cameras.json`` from camera objects (default: all the scene's, by name).

    Returns the engine cameras written.
    """
    objects = scene_cameras(scene) if objects is None else list(objects)
    if not objects:
        _fail(f"scene {scene.name!r} has no cameras to export")
    cams = [camera_from_blender(o, scene) for o in objects]
    engine_module("cameras.camera").save_cameras(path, cams)
    return cams


def import_cameras(
    path, scene, collection=None, allow_distortion: bool = False, set_scene_resolution: bool = True
) -> list:
    """Create or update one camera object per entry of ``cameras.json``
    (:func:`cameras_to_blender` of the file's cameras); a bad file changes nothing."""
    cams = engine_module("cameras.camera").load_cameras(path)
    return cameras_to_blender(cams, scene, collection, allow_distortion, set_scene_resolution)


def check_importable(cams, allow_distortion: bool = False) -> list:
    """Refuse (``CameraError``) any of ``cams`` that :func:`cameras_to_blender` could not create,
    touching nothing; returns their :func:`blender_settings`."""
    settings = [blender_settings(c, allow_distortion) for c in cams]
    for c in cams:
        _check_target_name(c.name)
    return settings


def cameras_to_blender(
    cams, scene, collection=None, allow_distortion: bool = False, set_scene_resolution: bool = True
) -> list:
    """Create or update one camera object per engine camera of ``cams``.

    Every camera is validated before any object is touched, so a bad one changes nothing.
    With ``set_scene_resolution`` and all cameras sharing one size and pixel aspect, the scene's
    render settings are set to it (100 %), so the viewport's camera frame matches the image.

    Returns
    -------
    list of bpy.types.Object, in the order of ``cams``.
    """
    settings = check_importable(cams, allow_distortion)
    objs = [camera_to_blender(c, scene, collection, allow_distortion=allow_distortion) for c in cams]
    sizes = {(s["width"], s["height"], s["pixel_aspect_x"], s["pixel_aspect_y"]) for s in settings}
    if set_scene_resolution and len(sizes) == 1:
        w, h, pax, pay = sizes.pop()
        r = scene.render
        r.resolution_x, r.resolution_y, r.resolution_percentage = w, h, 100
        r.pixel_aspect_x, r.pixel_aspect_y = pax, pay
    return objs
