"""Photoreal proof of the real-camera path: Cycles renders of a hand, a ChArUco board and plates.

Test scaffolding, not part of the add-on (the extension zip never ships ``tests/``): used by
``tests/addon/test_photoreal.py`` and runnable from the repository root as
``python -m tests.helpers.photoreal``.

There is no real footage on this machine, so this module films a virtual capture session the way
a user would film a real one, and runs the real-camera pipeline on it:

- a virtual camera rig (``engine.cameras.camera.make_layout``, converted by ``addon/convert/cameras.py``);
- the hand rig with a skin material (Principled BSDF, skin colour, a little subsurface) posed in
  front of a textured backdrop (a large sphere around the scene with procedural noise and a
  coarse checker, self-lit like a lightbox so that the hand casts no strong shadow on it), lit by
  two sun lamps and a grey world;
- the ChArUco board (``engine.cameras.calib``) as a self-lit plane (a board on a tablet or monitor)
  textured with the board PNG, in several poses,
  each rendered by the cameras that see its printed face; clean plates = the scene without hand;
- Cycles on the CPU with few samples and no denoiser, then Gaussian sensor noise added to the
  saved 8-bit images (numpy). Everything goes through files (``Render Result`` is empty in
  background mode).

Then :func:`run_end_to_end` calibrates from the board renders (``engine.cameras.calib``),
cuts the silhouettes from the hand renders against the plates (``engine.capture.silhouettes``),
carves and fits from the rest pose (``engine.solvers.fit`` with the default solver: its
global search) and compares with the ground truth and the start, next to the purely synthetic
pipeline (``engine.synth.raster.simulate`` masks from the true cameras) on the same pose.
Units: engine mm / Blender metres (``addon/core/units.py``).

Board poses (world = the hand's world, mm): view ``000000`` lies face up with its centre at the
layout's target (where the hand is), the calibration's world anchor, so calibrated cameras map to
the hand's world by a translation; per camera, close views tilted 40 deg in evenly spread
directions (intrinsics); per pair of neighbouring cameras, views facing between them (extrinsics).

Benchmark (full size, prints the report; run from the repository root)::

    python -m tests.helpers.photoreal --out out/photoreal --size 640x480
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import bpy
import cv2
import numpy as np
from mathutils import Matrix

from addon.convert.cameras import camera_to_blender
from addon.convert.posing import apply_pose
from addon.convert.rig import build_rig
from addon.core.runtime import engine_module
from addon.core.units import to_blender
from tests.helpers.addon_scene import true_pose  # the operator tests' pose: fingers 5-35 deg

#: Test-size defaults: small images, few cameras and samples keep a full run near a minute.
SIZE = (320, 240)
CAMERAS = 5
#: Camera distance, mm: the hand fills the frame at the default focal (~56 deg wide).
RADIUS_MM = 330.0
HAND_SAMPLES = 16
BOARD_SAMPLES = 8
#: Gaussian sensor noise, 8-bit units (a webcam in good light).
NOISE_DN = 2.0
#: Board texture resolution, px per mm (30 mm squares = 120 px: no aliasing at these sizes).
BOARD_PX_PER_MM = 4.0
BOARD_MARGIN_MM = 10.0
#: Board views per camera for intrinsics, and their tilt.
INTRINSIC_VIEWS = 6
INTRINSIC_TILT_DEG = 40.0
#: A camera renders a board pose when it sees the printed face at most this oblique.
MAX_VIEW_DEG = 62.0
#: Octree level of the end-to-end fit (4 mm voxels at the default root cube).
FIT_LEVEL = 7


def _m(mm):
    return to_blender(np.asarray(mm, dtype=np.float64))


# ---------------------------------------------------------------------------------------------
# scene pieces


def skin_material():
    """Principled BSDF with a skin colour and a little subsurface scattering."""
    mat = bpy.data.materials.new("HandHull skin")
    mat.use_nodes = True
    b = mat.node_tree.nodes["Principled BSDF"]
    b.inputs["Base Color"].default_value = (0.80, 0.52, 0.40, 1.0)
    b.inputs["Roughness"].default_value = 0.45
    b.inputs["Subsurface Weight"].default_value = 0.1
    b.inputs["Subsurface Radius"].default_value = (1.0, 0.35, 0.2)
    b.inputs["Subsurface Scale"].default_value = 0.004
    return mat


def backdrop_material(chroma: str | None = None):
    """Self-lit textured backdrop: noise and a coarse checker (or a flat key colour)."""
    mat = bpy.data.materials.new("HandHull backdrop")
    mat.use_nodes = True
    nt = mat.node_tree
    nodes, links = nt.nodes, nt.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    emit = nodes.new("ShaderNodeEmission")
    diff = nodes.new("ShaderNodeBsdfDiffuse")
    mix = nodes.new("ShaderNodeMixShader")
    mix.inputs["Fac"].default_value = 0.15  # a little diffuse: faint shading, no hard shadows
    if chroma is None:
        noise = nodes.new("ShaderNodeTexNoise")
        noise.inputs["Scale"].default_value = 7.0
        noise.inputs["Detail"].default_value = 6.0
        ramp = nodes.new("ShaderNodeValToRGB")
        ramp.color_ramp.elements[0].color = (0.05, 0.09, 0.16, 1.0)
        ramp.color_ramp.elements[1].color = (0.30, 0.38, 0.33, 1.0)
        checker = nodes.new("ShaderNodeTexChecker")
        checker.inputs["Scale"].default_value = 6.0
        checker.inputs["Color1"].default_value = (1.0, 1.0, 1.0, 1.0)
        checker.inputs["Color2"].default_value = (0.6, 0.6, 0.75, 1.0)
        mult = nodes.new("ShaderNodeMix")
        mult.data_type = "RGBA"
        mult.blend_type = "MULTIPLY"
        mult.inputs["Factor"].default_value = 1.0
        links.new(noise.outputs["Fac"], ramp.inputs["Fac"])
        links.new(ramp.outputs["Color"], mult.inputs["A"])
        links.new(checker.outputs["Color"], mult.inputs["B"])
        color = mult.outputs["Result"]
        links.new(color, emit.inputs["Color"])
        links.new(color, diff.inputs["Color"])
    else:
        key = (0.05, 0.55, 0.08, 1.0) if chroma == "green" else (0.05, 0.12, 0.6, 1.0)
        emit.inputs["Color"].default_value = key
        diff.inputs["Color"].default_value = key
    links.new(emit.outputs["Emission"], mix.inputs[1])
    links.new(diff.outputs["BSDF"], mix.inputs[2])
    links.new(mix.outputs["Shader"], out.inputs["Surface"])
    return mat


def add_backdrop(scene, center_mm, radius_m: float = 1.5, chroma=None):
    """A large sphere round the scene, seen by cameras but transparent to light and shadow rays."""
    mesh = bpy.data.meshes.new("HandHull backdrop")
    obj = bpy.data.objects.new("HandHull backdrop", mesh)
    scene.collection.objects.link(obj)
    import bmesh

    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=48, v_segments=24, radius=radius_m)
    for f in bm.faces:
        f.smooth = True
    bm.to_mesh(mesh)
    bm.free()
    obj.location = tuple(_m(center_mm))
    obj.data.materials.append(backdrop_material(chroma))
    obj.visible_shadow = False
    obj.visible_diffuse = False
    obj.visible_glossy = False
    obj.visible_transmission = False
    return obj


def add_lights(scene):
    """A key sun from above, a weaker fill sun from below and a grey world."""
    suns = (("HandHull key", 3.0, (0.5, 0.3, 0.4)), ("HandHull fill", 1.2, (2.6, -0.4, 2.0)))
    for name, energy, rot in suns:
        ld = bpy.data.lights.new(name, "SUN")
        ld.energy = energy
        ld.angle = math.radians(8.0)
        lo = bpy.data.objects.new(name, ld)
        lo.rotation_euler = rot
        scene.collection.objects.link(lo)
    world = bpy.data.worlds.new("HandHull world")
    world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (0.6, 0.6, 0.62, 1.0)
    bg.inputs["Strength"].default_value = 0.5
    scene.world = world


def add_board(scene, board, folder):
    """The board as a textured plane: object frame = the board frame (engine/cameras/calib.py), metres.

    The pattern is self-lit, as when it is shown on a tablet or monitor (a common way to calibrate):
    direct path tracing converges in few samples, so corners are good to ~0.08 px at 8 samples.
    """
    calib = engine_module("cameras.calib")
    png, _ = calib.write_board(
        Path(folder) / "board.png", board, dpi=BOARD_PX_PER_MM * 25.4, margin_mm=BOARD_MARGIN_MM
    )
    img = bpy.data.images.load(str(png))
    img.colorspace_settings.name = "sRGB"
    w, h = board.size_mm
    hw, hh = (w / 2 + BOARD_MARGIN_MM) / 1000.0, (h / 2 + BOARD_MARGIN_MM) / 1000.0
    mesh = bpy.data.meshes.new("HandHull board")
    mesh.from_pydata([(-hw, -hh, 0), (hw, -hh, 0), (hw, hh, 0), (-hw, hh, 0)], [], [(0, 1, 2, 3)])
    uv = mesh.uv_layers.new(name="UVMap")
    for loop, (u, v) in zip(mesh.loops, ((0, 0), (1, 0), (1, 1), (0, 1))):
        uv.data[loop.index].uv = (u, v)
    obj = bpy.data.objects.new("HandHull board", mesh)
    scene.collection.objects.link(obj)
    mat = bpy.data.materials.new("HandHull board")
    mat.use_nodes = True
    nt = mat.node_tree
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = img
    tex.interpolation = "Cubic"
    emit = nt.nodes.new("ShaderNodeEmission")
    emit.inputs["Strength"].default_value = 0.9
    nt.links.new(tex.outputs["Color"], emit.inputs["Color"])
    nt.links.new(emit.outputs["Emission"], nt.nodes["Material Output"].inputs["Surface"])
    mesh.materials.append(mat)
    return obj, png


def setup_cycles(scene, samples: int):
    r = scene.render
    r.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = int(samples)
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.max_bounces = 2
    scene.cycles.diffuse_bounces = 1
    scene.cycles.glossy_bounces = 1
    scene.cycles.transmission_bounces = 1
    scene.cycles.transparent_max_bounces = 1
    scene.cycles.pixel_filter_type = "BOX"
    scene.cycles.filter_width = 1.0  # a pixel integrates its own square, as a sensor does
    r.resolution_percentage = 100
    r.film_transparent = False
    scene.view_settings.view_transform = "Standard"
    r.image_settings.file_format = "PNG"
    r.image_settings.color_mode = "RGB"
    r.image_settings.color_depth = "8"


def render_cameras(scene, cam_objs, paths, samples, noise_dn, rng, seed0=0):
    """Render each camera to its path (Cycles), then add Gaussian sensor noise in place."""
    scene.cycles.samples = int(samples)
    r = scene.render
    for k, (obj, path) in enumerate(zip(cam_objs, paths)):
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        scene.camera = obj
        r.resolution_x, r.resolution_y = int(obj["handhull_width"]), int(obj["handhull_height"])
        scene.cycles.seed = seed0 + k
        r.filepath = str(path)
        bpy.ops.render.render(write_still=True)
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise RuntimeError(f"Cycles wrote no image to {path}")
        noisy = img.astype(np.float64) + rng.normal(0.0, noise_dn, img.shape)
        cv2.imwrite(str(path), np.clip(np.round(noisy), 0, 255).astype(np.uint8))


# ---------------------------------------------------------------------------------------------
# ground truth


def _sees(cam, board, Rb, tb):
    """Does ``cam`` see the printed face of the board at pose (Rb, tb) well enough to render it?"""
    to_cam = cam.center - tb
    cosang = (Rb[:, 2] @ to_cam) / np.linalg.norm(to_cam)
    if cosang < math.cos(math.radians(MAX_VIEW_DEG)):
        return False
    uv = cam.project(board.object_points() @ Rb.T + tb)
    inside = (uv[:, 0] > 2) & (uv[:, 0] < cam.width - 3) & (uv[:, 1] > 2) & (uv[:, 1] < cam.height - 3)
    return inside.mean() >= 0.6


def board_poses(cams, board, target, seed=0) -> list:
    """[(view id, R (3, 3), t (3,) mm, [camera names])]: board frame -> world (module doc)."""
    frame_facing = engine_module("synth.footage").frame_facing
    rng = np.random.default_rng(seed)
    target = np.asarray(target, dtype=np.float64)
    cands = [(np.eye(3), target.copy())]
    for c in cams:  # intrinsics: close to each camera, tilted in spread directions
        back = -c.R[2]
        for k in range(INTRINSIC_VIEWS):
            a = 2 * math.pi * k / INTRINSIC_VIEWS + rng.uniform(-0.2, 0.2)
            ax = math.cos(a) * c.R[0] + math.sin(a) * c.R[1]
            tilt = math.radians(INTRINSIC_TILT_DEG)
            n = math.cos(tilt) * back + math.sin(tilt) * ax
            d = rng.uniform(0.65, 0.8) * np.linalg.norm(c.center - target)
            t = c.center - back * d + (c.R[0] * rng.uniform(-1, 1) + c.R[1] * rng.uniform(-1, 1)) * 10
            cands.append((frame_facing(n, rng.uniform(0, 2 * math.pi)), t))
    for i in range(len(cams)):  # extrinsics: between pairs of cameras
        for j in range(i + 1, len(cams)):
            bi, bj = -cams[i].R[2], -cams[j].R[2]
            if bi @ bj < math.cos(math.radians(2 * MAX_VIEW_DEG - 10)):
                continue
            for _ in range(2):
                n = bi + bj + rng.normal(0, 0.15, 3)
                cands.append((frame_facing(n, rng.uniform(0, 2 * math.pi)), target + rng.normal(0, 15, 3)))
    out = []
    for R, t in cands:
        seen = [c.name for c in cams if _sees(c, board, R, t)]
        if seen:
            out.append((f"{len(out):06d}", R, t, seen))
    return out


# ---------------------------------------------------------------------------------------------
# generation


def generate(
    out,
    size=SIZE,
    count=CAMERAS,
    radius_mm=RADIUS_MM,
    hand_samples=HAND_SAMPLES,
    board_samples=BOARD_SAMPLES,
    noise_dn=NOISE_DN,
    seed=0,
    log=None,
) -> dict:
    """Build the scene and render everything into ``out`` (starts from an empty Blender).

    Writes ``out/board/<camera>/<view>.png``, ``out/hand/<camera>.png``, ``out/plates/<camera>.png``,
    ``out/truth/<camera>.png`` (exact masks, engine simulator), ``out/cameras_true.json``,
    ``out/board.png`` + ``board.json`` and ``out/truth.json`` (pose, board poses).

    Returns
    -------
    dict with ``cameras`` (true engine cameras), ``rig``, ``q`` (true pose), ``board``,
    ``board_poses`` and ``times`` (s).
    """
    cams_mod, calib = engine_module("cameras.camera"), engine_module("cameras.calib")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log = log or (lambda msg: None)
    rng = np.random.default_rng(seed)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    setup_cycles(scene, hand_samples)
    w, h = size
    target = np.asarray(cams_mod.DEFAULT_TARGET_MM)
    cams = cams_mod.make_layout("sphere", count, radius_mm, w, h, target=target)
    cam_objs = [camera_to_blender(c, scene) for c in cams]
    cams_mod.save_cameras(out / "cameras_true.json", cams)
    add_lights(scene)
    add_backdrop(scene, target)
    rig = engine_module("model.rig").load_rig()
    arm, mesh = build_rig(rig, location=(0.0, 0.0, 0.0))
    mesh.data.materials.append(skin_material())
    q = true_pose(rig)
    apply_pose(arm, rig, q)
    bpy.context.view_layer.update()
    board = calib.make_board((7, 5), 30.0)
    board_obj, _ = add_board(scene, board, out)
    times = {}

    t0 = time.perf_counter()
    board_obj.hide_render = True
    render_cameras(
        scene,
        cam_objs,
        [out / "hand" / f"{c.name}.png" for c in cams],
        hand_samples,
        noise_dn,
        rng,
        seed0=100,
    )
    mesh.hide_render = True
    render_cameras(
        scene,
        cam_objs,
        [out / "plates" / f"{c.name}.png" for c in cams],
        hand_samples,
        noise_dn,
        rng,
        seed0=200,
    )
    times["hand_and_plates_s"] = time.perf_counter() - t0
    log(f"hand and plates: {2 * len(cams)} renders in {times['hand_and_plates_s']:.1f} s")

    t0 = time.perf_counter()
    board_obj.hide_render = False
    scene.cycles.max_bounces = 0  # the board and backdrop are self-lit: direct light only
    poses = board_poses(cams, board, target, seed=seed)
    by_name = dict(zip([c.name for c in cams], cam_objs))
    n = 0
    for view, R, t, seen in poses:
        mw = np.eye(4)
        mw[:3, :3], mw[:3, 3] = R, _m(t)
        board_obj.matrix_world = Matrix(mw.tolist())
        bpy.context.view_layer.update()
        render_cameras(
            scene,
            [by_name[s] for s in seen],
            [out / "board" / s / f"{view}.png" for s in seen],
            board_samples,
            noise_dn,
            rng,
            seed0=1000 + 10 * n,
        )
        n += len(seen)
    times["board_s"] = time.perf_counter() - t0
    times["board_renders"] = n
    log(f"board: {len(poses)} poses, {n} renders in {times['board_s']:.1f} s")

    surf = engine_module("model.surface").build_surface(rig)
    truth = engine_module("synth.raster").simulate(rig, q, cams, surf)
    engine_module("capture.masks").save_masks(out / "truth", cams, truth)
    (out / "truth.json").write_text(
        json.dumps(
            {
                "pose": {name: float(v) for name, v in zip(rig.dof_names, q)},
                "board_poses": {v: {"R": R.tolist(), "t": t.tolist(), "cameras": s} for v, R, t, s in poses},
            },
            indent=1,
        )
        + "\n",
        encoding="utf-8",
    )
    return {
        "cameras": cams,
        "rig": rig,
        "q": q,
        "board": board,
        "board_poses": poses,
        "times": times,
        "surface": surf,
    }


# ---------------------------------------------------------------------------------------------
# the end to end


def angle_errors(rig, q_est, q_true) -> dict:
    """Mean / max absolute error (deg) of the finger rotation DOFs, and of the global rotation."""
    kin = engine_module("model.rig")
    rot = np.asarray(rig.dof_kind) != kin.KIND_LOCATION
    finger = rot & (np.arange(rig.n_dofs) >= 6)
    e = np.abs(np.asarray(q_est) - np.asarray(q_true))
    return {
        "finger_mean_deg": float(e[finger].mean()),
        "finger_max_deg": float(e[finger].max()),
        "global_rot_max_deg": float(e[3:6].max()),
        "translation_max_mm": float(e[:3].max()),
    }


def estimate(masks, cams, rig, init=None, level=FIT_LEVEL):
    """Carve and fit with the default solver (given the silhouettes too) -> (pose, hull voxels).

    From the rest pose (``init`` None or all zero) the LM runs its global search, as Blender's
    *Estimate* does for a rig at rest; from another start it runs its short tracking schedule."""
    hull = engine_module("voxels.carve").carve(masks, cams, level=level)
    res = engine_module("solvers").fit(hull, rig, init=init, masks=masks, cameras=cams)
    return res.pose, int(hull.n_voxels)


def extrinsic_errors(true_cams, est_cams) -> dict:
    """{camera: (centre error mm, rotation error deg, max relative K error)} in one world."""
    out = {}
    for c, e in zip(true_cams, est_cams):
        dR = c.R @ e.R.T
        ang = math.degrees(math.acos(float(np.clip((np.trace(dR) - 1) / 2, -1, 1))))
        kk = [(0, 0), (1, 1), (0, 2), (1, 2)]
        krel = max(abs(e.K[i] / c.K[i] - 1) for i in kk)
        out[c.name] = (float(np.linalg.norm(c.center - e.center)), ang, float(krel))
    return out


def align_rig(true_cams, est_cams) -> list:
    """``est_cams`` moved by the rigid transform that best aligns them to ``true_cams``.

    The rotation averages ``R_est_i^T R_true_i`` (SVD projection), the translation matches the
    mean camera centre: what remains is the rig's own error, free of the world anchor's.
    """
    M = sum(e.R.T @ t.R for t, e in zip(true_cams, est_cams))
    U, _, Vt = np.linalg.svd(M)
    Ra = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    ta = np.mean([e.center - Ra @ t.center for t, e in zip(true_cams, est_cams)], axis=0)
    return engine_module("cameras.calib").change_world(est_cams, Ra, ta)


def run_end_to_end(out, gen: dict, level=FIT_LEVEL, log=None) -> dict:
    """Calibrate, cut, estimate; compare with the truth and with the synthetic pipeline."""
    calib, sil, masks_mod = (
        engine_module("cameras.calib"),
        engine_module("capture.silhouettes"),
        engine_module("capture.masks"),
    )
    out = Path(out)
    log = log or (lambda msg: None)
    cams, rig, q = gen["cameras"], gen["rig"], gen["q"]
    t0 = time.perf_counter()
    dets, sizes = calib.detect_folder(out / "board", gen["board"])
    res = calib.calibrate(dets, sizes, gen["board"], world="board", world_view="000000")
    # the anchor view lies at the target with the world's axes: the hand world is a translation away
    R0, t0_mm = gen["board_poses"][0][1], gen["board_poses"][0][2]
    est = calib.change_world(res.cameras, R0.T, -R0.T @ t0_mm)
    engine_module("cameras.camera").save_cameras(out / "cameras.json", est)
    t_cal = time.perf_counter() - t0
    log(calib.format_report(res))
    t0 = time.perf_counter()
    rep = sil.cut_folder(out / "hand", out / "masks", out / "plates", preview=out / "preview.png")
    t_sil = time.perf_counter() - t0
    cut = masks_mod.load_masks(out / "masks", cams)
    truth = masks_mod.load_masks(out / "truth", cams)
    ious = {c.name: sil.iou(m, t) for c, m, t in zip(cams, cut, truth)}
    t0 = time.perf_counter()
    # both pipelines start from the rest pose, 15 deg and the flexions (5-35 deg) away from the
    # truth: from the old start (the truth +-6 deg) the tracking schedule's 8 iterations ended
    # worse than they began (finger mean 2.54 -> 2.80 deg, a DIP 30 deg off, on exact masks too)
    init = rig.zero_pose()
    q_real, vox_real = estimate(cut, est, rig, init, level)
    q_syn, vox_syn = estimate(truth, cams, rig, init, level)
    t_fit = time.perf_counter() - t0
    report = {
        "calibration": res.to_dict(),
        "camera_errors": extrinsic_errors(cams, est),
        "rig_errors": extrinsic_errors(cams, align_rig(cams, est)),
        "iou": ious,
        "photoreal": angle_errors(rig, q_real, q),
        "synthetic": angle_errors(rig, q_syn, q),
        "start": angle_errors(rig, init, q),
        "voxels": {"photoreal": vox_real, "synthetic": vox_syn},
        "times_s": {**gen["times"], "calibrate": t_cal, "silhouettes": t_sil, "fits": t_fit},
        "hand_fraction": rep["hand_fraction"],
    }
    (out / "report.json").write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    return report


def format_report(report) -> str:
    lines = ["camera          centre err mm   rot err deg   K err %   aligned: mm    deg     IoU"]
    for name, (dc, da, dk) in report["camera_errors"].items():
        ac, aa, _ = report["rig_errors"][name]
        lines.append(
            f"{name:<14} {dc:>14.3f} {da:>13.3f} {100 * dk:>9.3f} {ac:>14.3f} {aa:>7.3f}   "
            f"{report['iou'][name]:.4f}"
        )
    for kind in ("start", "photoreal", "synthetic"):
        e = report[kind]
        lines.append(
            f"{kind:<10} finger DOFs mean {e['finger_mean_deg']:.2f} deg, "
            f"max {e['finger_max_deg']:.2f} "
            f"deg; global rotation max {e['global_rot_max_deg']:.2f} deg; translation max "
            f"{e['translation_max_mm']:.2f} mm"
        )
    lines.append("times: " + ", ".join(f"{k} {v:.1f}" for k, v in report["times_s"].items()))
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.helpers.photoreal", description=__doc__.split("\n")[0])
    p.add_argument("--out", default=None, help="output folder (default: a temporary folder)")
    p.add_argument("--size", default="640x480", help="image size WxH (default 640x480)")
    p.add_argument("--count", type=int, default=CAMERAS, help=f"cameras (default {CAMERAS})")
    p.add_argument("--samples", type=int, default=HAND_SAMPLES, help="Cycles samples of the hand renders")
    p.add_argument("--level", type=int, default=FIT_LEVEL, help="octree level of the fits")
    args = p.parse_args(argv)
    w, h = (int(v) for v in args.size.lower().split("x"))
    out = Path(args.out or tempfile.mkdtemp(prefix="handhull_photoreal_"))

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    gen = generate(out, size=(w, h), count=args.count, hand_samples=args.samples, log=log)
    report = run_end_to_end(out, gen, level=args.level, log=log)
    print(format_report(report))
    print(f"wrote {out}/report.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
