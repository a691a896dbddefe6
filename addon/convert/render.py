"""Render binary silhouettes of the posed hand mesh from Blender cameras.

Output masks follow the engine convention (``engine/masks.py``): (height, width) uint8, 255 =
hand, 0 = background, row 0 at the top, one per camera at that camera's own size (see
``addon/cameras.py`` for per-camera sizes). Two paths give the same pixels:

- ``"gpu"`` (default, ~3 ms a 640x480 view): the evaluated mesh (world metres) drawn with the
  built-in UNIFORM_COLOR shader into a ``gpu.types.GPUOffScreen`` with the camera's own
  projection (``calc_matrix_camera``) and view matrix (``matrix_world`` inverse, scale ignored).
  In background mode the ``gpu`` module draws only after the GPU has been initialised, which one
  tiny Workbench render does (observed behaviour, done once per process).
- ``"workbench"``: one Workbench render per camera to a PNG (flat single colour, AA off,
  transparent film) whose alpha channel is the mask. Scene settings are restored afterwards and
  every object except the hand mesh is hidden from the render meanwhile.
"""

from __future__ import annotations

import contextlib
import tempfile
from pathlib import Path

import bpy
import cv2
import numpy as np
from mathutils import Matrix

from ..core.runtime import engine_module
from .cameras import camera_from_blender, render_size

METHODS = ("gpu", "workbench")
_gpu_ready = False


def _mask_error(msg):
    raise engine_module("errors").MaskError(msg)


def _check_inputs(camera_objects, mesh_obj, method):
    if method not in METHODS:
        _mask_error(f"render method {method!r} is not one of {', '.join(METHODS)}")
    if mesh_obj is None or getattr(mesh_obj, "type", None) != "MESH":
        _mask_error(f"{getattr(mesh_obj, 'name', mesh_obj)!r} is not a mesh object to render")
    camera_objects = list(camera_objects)
    if not camera_objects:
        _mask_error("no cameras to render from")
    return camera_objects


def render_masks(scene, camera_objects, mesh_obj, method: str = "gpu", context=None) -> list:
    """Silhouettes of ``mesh_obj`` (as evaluated: modifiers and pose applied) per camera.

    Parameters
    ----------
    scene : bpy.types.Scene
    camera_objects : sequence of bpy.types.Object
        Perspective cameras; each renders at :func:`addon.cameras.render_size`.
    mesh_obj : bpy.types.Object
        The hand mesh (e.g. from ``rigbuild.build_rig``).
    method : {"gpu", "workbench"}

    Returns
    -------
    list of (height, width) uint8 arrays, 255 = hand, in camera order.
    """
    camera_objects = _check_inputs(camera_objects, mesh_obj, method)
    ctx = context or bpy.context
    for obj in camera_objects:
        camera_from_blender(obj, scene)  # refuses bad cameras before any rendering
    ctx.view_layer.update()
    if method == "gpu":
        return _render_gpu(scene, camera_objects, mesh_obj, ctx)
    return _render_workbench(scene, camera_objects, mesh_obj)


def render_to_folder(folder, scene, camera_objects, mesh_obj, method: str = "gpu", context=None) -> tuple:
    """Render and write ``<folder>/<camera name>.png`` (``engine.masks.save_masks``).

    Returns
    -------
    (cameras, masks, paths) : engine cameras, (h, w) uint8 masks and the written paths.
    """
    atomic = engine_module("io.atomic")
    atomic.check_output(folder, "dir")  # before rendering anything
    camera_objects = list(camera_objects)
    masks = render_masks(scene, camera_objects, mesh_obj, method, context)
    cams = [camera_from_blender(o, scene) for o in camera_objects]
    with atomic.atomic_dir(folder) as tmp:  # every mask or none
        written = engine_module("capture.masks").save_masks(tmp, cams, masks)
    paths = [Path(folder) / p.relative_to(tmp) for p in written]
    return cams, masks, paths


# ---------------------------------------------------------------------------------------------
# GPU offscreen


def ensure_gpu() -> None:
    """Make the ``gpu`` module usable in background mode (one 4x4 Workbench render, once)."""
    global _gpu_ready
    if _gpu_ready or not bpy.app.background:
        _gpu_ready = True
        return
    tmp_scene = bpy.data.scenes.new("HandHull GPU init")
    cam_data = bpy.data.cameras.new("HandHull GPU init")
    cam = bpy.data.objects.new("HandHull GPU init", cam_data)
    try:
        tmp_scene.collection.objects.link(cam)
        tmp_scene.camera = cam
        tmp_scene.render.engine = "BLENDER_WORKBENCH"
        tmp_scene.render.resolution_x = tmp_scene.render.resolution_y = 4
        tmp_scene.render.resolution_percentage = 100
        bpy.ops.render.render(scene=tmp_scene.name, write_still=False)
    finally:
        bpy.data.objects.remove(cam)
        bpy.data.cameras.remove(cam_data)
        bpy.data.scenes.remove(tmp_scene)
    _gpu_ready = True


def evaluated_triangles(mesh_obj, depsgraph) -> tuple:
    """World vertices (v, 3) float32 metres and triangles (t, 3) int32 of the evaluated mesh."""
    ev = mesh_obj.evaluated_get(depsgraph)
    me = ev.data
    co = np.empty(len(me.vertices) * 3, np.float32)
    me.attributes["position"].data.foreach_get("vector", co)
    mw = np.array(ev.matrix_world, dtype=np.float64)
    world = (co.reshape(-1, 3) @ mw[:3, :3].T + mw[:3, 3]).astype(np.float32)
    tris = np.empty(len(me.loop_triangles) * 3, np.int32)
    me.loop_triangles.foreach_get("vertices", tris)
    return world, tris.reshape(-1, 3)


def _view_matrix(cam_obj) -> Matrix:
    """World -> Blender camera frame, scale of matrix_world ignored (metres)."""
    mw = np.array(cam_obj.matrix_world, dtype=np.float64)
    rot = mw[:3, :3] / np.linalg.norm(mw[:3, :3], axis=0)
    view = np.eye(4)
    view[:3, :3] = rot.T
    view[:3, 3] = -rot.T @ mw[:3, 3]
    return Matrix(view.tolist())


def _render_gpu(scene, camera_objects, mesh_obj, ctx) -> list:
    import gpu
    from gpu_extras.batch import batch_for_shader

    ensure_gpu()
    depsgraph = ctx.evaluated_depsgraph_get()
    world, tris = evaluated_triangles(mesh_obj, depsgraph)
    shader = gpu.shader.from_builtin("UNIFORM_COLOR")
    batch = batch_for_shader(shader, "TRIS", {"pos": world}, indices=tris)
    masks = []
    offscreens = {}
    try:
        for cam_obj in camera_objects:
            w, h, pax, pay = render_size(cam_obj, scene)
            proj = cam_obj.calc_matrix_camera(depsgraph, x=w, y=h, scale_x=pax, scale_y=pay)
            off = offscreens.get((w, h))
            if off is None:
                off = offscreens[(w, h)] = gpu.types.GPUOffScreen(w, h)
            with off.bind():
                fb = gpu.state.active_framebuffer_get()
                fb.clear(color=(0.0, 0.0, 0.0, 0.0))
                with gpu.matrix.push_pop(), gpu.matrix.push_pop_projection():
                    gpu.matrix.load_matrix(_view_matrix(cam_obj))
                    gpu.matrix.load_projection_matrix(proj)
                    gpu.state.depth_test_set("NONE")
                    gpu.state.blend_set("NONE")
                    shader.bind()
                    shader.uniform_float("color", (1.0, 1.0, 1.0, 1.0))
                    batch.draw(shader)
                buf = fb.read_color(0, 0, w, h, 4, 0, "UBYTE")
            # the buffer's numpy view has wrong strides; GL rows run bottom-up
            rgba = np.asarray(buf).ravel(order="F").reshape(h, w, 4)[::-1]
            masks.append(np.where(rgba[:, :, 3] > 0, 255, 0).astype(np.uint8))
    finally:
        for off in offscreens.values():
            off.free()
    return masks


# ---------------------------------------------------------------------------------------------
# Workbench render to file


@contextlib.contextmanager
def _temporarily(settings):
    """Set ``(owner, attribute, value)`` triples, restore the old values on exit."""
    old = []
    try:
        for owner, attr, value in settings:
            old.append((owner, attr, getattr(owner, attr)))
            setattr(owner, attr, value)
        yield
    finally:
        for owner, attr, value in reversed(old):
            setattr(owner, attr, value)


def _workbench_settings(scene, mesh_obj):
    r, img, disp = scene.render, scene.render.image_settings, scene.display
    sh = disp.shading
    settings = [
        (r, "engine", "BLENDER_WORKBENCH"),
        (r, "film_transparent", True),
        (r, "use_border", False),
        (r, "resolution_percentage", 100),
        (img, "file_format", "PNG"),
        (img, "color_mode", "RGBA"),
        (img, "color_depth", "8"),
        (disp, "render_aa", "OFF"),
        (sh, "light", "FLAT"),
        (sh, "color_type", "SINGLE"),
        (sh, "single_color", (1.0, 1.0, 1.0)),
        (sh, "show_object_outline", False),
        (sh, "show_cavity", False),
        (sh, "show_shadows", False),
        (sh, "show_xray", False),
        (sh, "show_backface_culling", False),
    ]
    settings += [(o, "hide_render", True) for o in scene.objects if o != mesh_obj and not o.hide_render]
    if mesh_obj.hide_render:
        settings.append((mesh_obj, "hide_render", False))
    return settings


def _render_workbench(scene, camera_objects, mesh_obj) -> list:
    r = scene.render
    shm = Path("/dev/shm")
    sizes = [render_size(o, scene) for o in camera_objects]  # before percentage is forced to 100
    masks = []
    with (
        tempfile.TemporaryDirectory(dir=shm if shm.is_dir() else None) as tmp,
        _temporarily(_workbench_settings(scene, mesh_obj)),
        _temporarily(
            [
                (scene, "camera", scene.camera),
                (r, "filepath", r.filepath),
                (r, "resolution_x", r.resolution_x),
                (r, "resolution_y", r.resolution_y),
                (r, "pixel_aspect_x", r.pixel_aspect_x),
                (r, "pixel_aspect_y", r.pixel_aspect_y),
            ]
        ),
    ):
        for k, (cam_obj, (w, h, pax, pay)) in enumerate(zip(camera_objects, sizes)):
            scene.camera = cam_obj
            r.resolution_x, r.resolution_y = w, h
            r.pixel_aspect_x, r.pixel_aspect_y = pax, pay
            path = Path(tmp) / f"view{k:03d}.png"
            r.filepath = str(path)
            bpy.ops.render.render(scene=scene.name, write_still=True)
            img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            if img is None or img.ndim != 3 or img.shape[2] != 4 or img.shape[:2] != (h, w):
                _mask_error(f"Workbench render of camera {cam_obj.name!r} gave no {w}x{h} RGBA image")
            masks.append(np.where(img[:, :, 3] > 0, 255, 0).astype(np.uint8))
    return masks
