"""Estimate a frame range in the background: open a scene, key the rig, save.

From the repository root with the PyPI ``bpy``::

    python -m addon.batch --blend scene.blend --masks DIR --frames 1-100 [--level 8] --out result.blend \\
        [--forearm on|off|auto] [--bvh out.bvh] [--fbx out.fbx] [--retarget ARMATURE [--bonemap mixamo]]

With a Blender binary and the extension installed (id ``handhull``), the same job::

    blender -b scene.blend --python-expr "import bpy; s = bpy.context.scene.handhull; \\
        s.masks_dir = '/path/to/masks'; s.frame_start, s.frame_end = 1, 100; s.level = 8; \\
        bpy.ops.handhull.estimate_range(); bpy.ops.wm.save_as_mainfile(filepath='result.blend')"

The scene's cameras (all of them, or the panel's camera collection) and its HandHull rig (the
panel's rig, else the only one; ``--rig NAME`` to choose) are used; masks are
``DIR/<camera>/<frame:06d>.png``. ``--retarget`` bakes the estimate onto another armature of
the scene (``addon/retarget.py``); ``--forearm`` is the panel's Forearm setting (default: the
scene's; ``auto`` models the forearm when the first frame's masks run out of the pictures as a
bare arm does, as ``python -m engine track --forearm``); ``--bvh`` / ``--fbx`` export the frame
range of the rig, or of that armature when retargeting (``addon/export.py``). Progress goes to
stderr (frame n of N, fps). Exit code 0 when every frame was estimated, 2 on bad input or when a
frame failed (the frames done are saved).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def parse_frames(text: str) -> tuple:
    """``"1-100"`` or ``"7"`` -> (start, end), in the engine's frame-range syntax
    (``engine/capture/frames.py``); raises the engine's HandHullError on anything else."""
    from .core.runtime import engine_module

    frames = engine_module("capture.frames").parse_frame_range(text)
    return frames[0], frames[-1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m addon.batch", description=__doc__.splitlines()[0])
    ap.add_argument("--blend", required=True, help="scene with cameras and a HandHull rig")
    ap.add_argument("--masks", required=True, help="masks folder: <camera>/<frame:06d>.png")
    ap.add_argument("--frames", required=True, help="frame range, e.g. 1-100")
    ap.add_argument("--out", required=True, help="where to save the keyed scene (.blend)")
    ap.add_argument("--level", type=int, default=None, help="octree level (default: the scene's setting)")
    ap.add_argument("--max-iter", type=int, default=None, help="iteration cap per frame")
    ap.add_argument("--step", type=float, default=None, help="angle step, degrees")
    ap.add_argument("--rig", default=None, help="armature object name (default: the scene's rig)")
    ap.add_argument(
        "--forearm",
        choices=("on", "off", "auto"),
        default=None,
        help="model the forearm too: on, off, or auto (on when the masks run out of the pictures "
        "as a bare arm does); default: the scene's Forearm setting",
    )
    ap.add_argument(
        "--retarget",
        default=None,
        metavar="ARMATURE",
        help="also retarget the estimate onto this armature of the scene (baked on its action)",
    )
    ap.add_argument(
        "--bonemap",
        default="rigify_metarig",
        help="bone map for --retarget: rigify_metarig (default), rigify, mixamo or a .json file",
    )
    ap.add_argument("--bvh", default=None, help="export the range as BVH (the --retarget target if given)")
    ap.add_argument("--fbx", default=None, help="export the range as FBX (the --retarget target if given)")
    args = ap.parse_args(argv)
    from .core.runtime import engine_module

    try:
        args.frames = parse_frames(args.frames)
    except engine_module("errors").HandHullError as e:
        ap.error(str(e))

    blend = Path(args.blend)
    if not blend.is_file():
        print(f"error: scene {blend} not found", file=sys.stderr)
        return 2
    import bpy

    from . import register
    from .core import kernels

    register()  # headless: no redraw timer (addon.ui.panels.has_ui)
    # The kernels are compiled or loaded (the background compile register() started, then its
    # loading thread) before the first frame, as the first Estimate would wait for them anyway.
    kernels.preload()
    kernels.wait(3600.0)
    bpy.ops.wm.open_mainfile(filepath=str(blend.resolve()))
    scene = bpy.context.scene
    s = scene.handhull
    s.masks_dir = str(Path(args.masks).resolve())
    s.frame_start, s.frame_end = args.frames
    for attr, value in (("level", args.level), ("max_iter", args.max_iter), ("step_deg", args.step)):
        if value is not None:
            setattr(s, attr, value)
    if args.forearm is not None:
        s.forearm = args.forearm.upper()
    if args.rig is not None:
        obj = scene.objects.get(args.rig)
        if obj is None or "handhull_rig" not in obj:
            print(f"error: scene has no HandHull rig named {args.rig!r}", file=sys.stderr)
            return 2
        s.rig = obj
    if not bpy.ops.handhull.estimate_range.poll():
        from .convert.inputs import why_no_cameras, why_no_rig

        print(f"error: {why_no_rig(bpy.context) or why_no_cameras(bpy.context)}", file=sys.stderr)
        return 2
    code = 0
    try:
        result = bpy.ops.handhull.estimate_range()
    except RuntimeError as e:  # the operator's error report
        print(f"error: {str(e).strip()}", file=sys.stderr)
        result, code = {"CANCELLED"}, 2
    if "FINISHED" in result and code == 0 and (args.retarget or args.bvh or args.fbx):
        code = _animation(args, bpy.context)
    if "FINISHED" in result:
        out = Path(args.out).resolve()
        out.parent.mkdir(parents=True, exist_ok=True)
        bpy.ops.wm.save_as_mainfile(filepath=str(out), check_existing=False)
        print(f"wrote {out}", file=sys.stderr)
    return code


def _animation(args, context) -> int:
    """Retarget and export after the estimate (``--retarget``, ``--bvh``, ``--fbx``); returns an exit code."""
    from .convert.export import export_bvh, export_fbx
    from .convert.inputs import rig_object
    from .convert.retarget import retarget
    from .core.runtime import engine_module

    start, end = args.frames
    obj = rig_object(context)
    try:
        if args.retarget:
            target = context.scene.objects.get(args.retarget)
            if target is None or target.type != "ARMATURE":
                print(f"error: scene has no armature named {args.retarget!r}", file=sys.stderr)
                return 2
            out = retarget(obj, target, range(start, end + 1), args.bonemap, context)
            print(f"retargeted {len(out['pairs'])} bones onto {target.name}", file=sys.stderr)
            obj = target
        for path, fn in ((args.bvh, export_bvh), (args.fbx, export_fbx)):
            if path:
                written = fn(obj, Path(path).resolve(), start, end, context)
                print(f"wrote {written}", file=sys.stderr)
    except engine_module("errors").HandHullError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    from . import unregister

    try:
        code = main()
    finally:
        unregister()  # bpy 4.2 crashes on exit (SIGSEGV) if the add-on is still registered
    sys.exit(code)
