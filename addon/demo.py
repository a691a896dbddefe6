"""The first demo: build, pose and film the hand in Blender, write silhouettes and a contact sheet.

Run from the repository root (``make demo``)::

    python -m addon.demo --out out/demo

It starts from an empty Blender scene (background ``bpy``), builds the hand31 right hand at the
origin, applies the example pose ``rigs/poses/demo.json`` (a pointing index finger, thumb bent,
the other fingers curled, the hand turned by a global rotation), adds an 8-camera "sphere" rig
(``engine.cameras.make_layout("sphere", 8, 500, 640, 480)``: 500 mm from the hand, 640x480),
renders the silhouettes in Blender and writes into ``--out``:

- ``hand.blend``: the scene (armature, skinned mesh, cameras);
- ``masks/<camera>.png``: the Blender silhouettes (255 = hand);
- ``cameras.json``: the cameras as read back from Blender (engine convention, mm);
- ``pose.json``: the pose as read back from the pose bones;
- ``contact_sheet.png``: all views in a grid, labelled with the pose and camera names and each
  view's IoU against the engine's own simulator (pixels where they differ are red).

Units: the engine's mm, the Blender scene's metres (see ``addon/units.py``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import cv2
import numpy as np

from .engine_link import engine_module

DEMO_POSE = Path(__file__).resolve().parent.parent / "rigs" / "poses" / "demo.json"
#: The demo camera rig: layout kind, count, distance (mm), image size (px).
LAYOUT = ("sphere", 8, 500.0, 640, 480)
TILE_SCALE = 0.5
GRID_COLUMNS = 4


def iou(a, b) -> float:
    """Intersection over union of two masks (1.0 when both are empty)."""
    a, b = np.asarray(a) > 0, np.asarray(b) > 0
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)


def contact_sheet(masks, names, title, references=None, scale=TILE_SCALE, columns=GRID_COLUMNS):
    """All masks in one labelled BGR image.

    Parameters
    ----------
    masks : list of (h, w) uint8
    names : list of str
        One label per mask (camera names).
    title : str
        Drawn in a banner across the top.
    references : list of (h, w) uint8, optional
        Masks to compare with: pixels that differ are drawn red and the IoU is added to the label.

    Returns
    -------
    (H, W, 3) uint8 image.
    """
    th = max(int(round(m.shape[0] * scale)) for m in masks)
    tw = max(int(round(m.shape[1] * scale)) for m in masks)
    rows = math.ceil(len(masks) / columns)
    banner = 44
    sheet = np.full((banner + rows * th, columns * tw, 3), 40, np.uint8)
    cv2.putText(sheet, title, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2, cv2.LINE_AA)
    for k, (m, name) in enumerate(zip(masks, names)):
        tile = np.full(m.shape + (3,), 70, np.uint8)
        tile[m > 0] = (235, 235, 235)
        label = name
        if references is not None:
            diff = (m > 0) != (references[k] > 0)
            tile[diff] = (0, 0, 255)
            label = f"{name}  IoU {iou(m, references[k]):.4f}"
        h, w = int(round(m.shape[0] * scale)), int(round(m.shape[1] * scale))
        tile = cv2.resize(tile, (w, h), interpolation=cv2.INTER_AREA)
        cv2.putText(tile, label, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (80, 200, 255), 1, cv2.LINE_AA)
        cv2.rectangle(tile, (0, 0), (w - 1, h - 1), (110, 110, 110), 1)
        r, c = divmod(k, columns)
        y, x = banner + r * th, c * tw
        sheet[y : y + h, x : x + w] = tile
    return sheet


def run(out_dir, pose_path=DEMO_POSE, method="gpu") -> dict:
    """Run the demo; returns ``{"written": [paths], "iou": {camera: value}}``."""
    import bpy

    from .cameras import camera_to_blender, export_cameras
    from .posing import apply_pose_file, armature_base_mm, read_pose
    from .render import render_to_folder
    from .rigbuild import build_rig

    rig_mod, surface_mod = engine_module("rig"), engine_module("surface")
    cameras_mod, pose_mod = engine_module("cameras"), engine_module("pose")
    kin, raster = engine_module("kinematics"), engine_module("raster")

    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    pose_path = Path(pose_path)
    rig = rig_mod.load_rig("hand31", side="R")
    pose_mod.load_pose(pose_path, rig)  # PoseError for a missing or bad file, before any work
    pose_name = json.loads(pose_path.read_text(encoding="utf-8")).get("name", pose_path.stem)

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    surface = surface_mod.build_surface(rig)
    arm, mesh = build_rig(rig, surface, location=(0.0, 0.0, 0.0))
    apply_pose_file(arm, rig, pose_path)

    kind, count, radius, width, height = LAYOUT
    cam_objs = [
        camera_to_blender(c, scene) for c in cameras_mod.make_layout(kind, count, radius, width, height)
    ]
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.camera = cam_objs[0]
    bpy.context.view_layer.update()

    cams, masks, mask_paths = render_to_folder(out / "masks", scene, cam_objs, mesh, method)
    export_cameras(out / "cameras.json", scene, cam_objs)
    # read back from the pose bones (float32): rounding to 1e-4 deg / mm drops only float noise
    q = np.round(read_pose(arm, rig), 4)
    pose_mod.save_pose(out / "pose.json", rig, q, name=pose_name)

    # the engine's own silhouettes of the same pose, for the sheet's comparison
    verts = surface_mod.posed_vertices(surface, kin.forward(rig, q, armature_base_mm(arm)))
    sim = raster.rasterize(verts, surface.faces, cams)
    ious = {c.name: iou(m, s) for c, m, s in zip(cams, masks, sim)}
    sheet = contact_sheet(masks, [c.name for c in cams], f"HandHull demo: {pose_name}", sim)
    sheet_path = out / "contact_sheet.png"
    if not cv2.imwrite(str(sheet_path), sheet):
        raise engine_module("errors").MaskError(f"could not write {sheet_path}")

    blend_path = out / "hand.blend"
    blend_path.unlink(missing_ok=True)  # no hand.blend1 backups from earlier runs
    bpy.ops.wm.save_as_mainfile(filepath=str(blend_path), check_existing=False)
    written = [blend_path, *mask_paths, out / "cameras.json", out / "pose.json", sheet_path]
    return {"written": written, "iou": ious}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m addon.demo", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    ap.add_argument("--pose", default=str(DEMO_POSE), help="pose file (default rigs/poses/demo.json)")
    ap.add_argument(
        "--method", choices=("gpu", "workbench"), default="gpu", help="silhouette renderer (default gpu)"
    )
    args = ap.parse_args(argv)
    errors = engine_module("errors")
    try:
        result = run(args.out, args.pose, args.method)
    except errors.HandHullError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    cwd = Path.cwd()
    print("wrote:")
    for p in result["written"]:
        try:
            p = p.relative_to(cwd)
        except ValueError:
            pass
        print(f"  {p}")
    print(
        "Blender vs engine silhouettes, IoU per view: "
        + ", ".join(f"{k} {v:.4f}" for k, v in result["iou"].items())
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
