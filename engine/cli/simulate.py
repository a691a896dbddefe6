"""``python -m engine simulate``: exact silhouettes of a pose in every camera, as mask files."""

from __future__ import annotations

import sys

from .common import add_rig_args, load_rig, output


def add_command(sub) -> None:
    s = sub.add_parser("simulate", help="render exact silhouettes of a pose (the hand-pose simulator)")
    add_rig_args(s)
    s.add_argument("--pose", required=True, help="pose file (JSON)")
    s.add_argument("--cameras", required=True, help="cameras.json")
    s.add_argument("--out", required=True, help="folder for <camera name>.png masks")
    s.set_defaults(func=run)


def run(args) -> None:
    from ..cameras.camera import load_cameras
    from ..capture.masks import save_masks
    from ..io.atomic import atomic_dir
    from ..model.pose import load_pose
    from ..synth.raster import simulate

    output(args.out, "dir")
    rig = load_rig(args)
    q = load_pose(args.pose, rig)
    cams = load_cameras(args.cameras)
    masks = simulate(rig, q, cams)
    with atomic_dir(args.out) as tmp:
        save_masks(tmp, cams, masks)
    empty = [c.name for c, m in zip(cams, masks) if not m.any()]
    print(f"wrote {len(masks)} masks to {args.out}/")
    if empty:
        print(f"warning: the hand is not visible in {', '.join(empty)}", file=sys.stderr)
