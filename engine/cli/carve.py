"""``python -m engine carve``: the octree voxel hull of a masks folder, written as ``.npz`` (mm)."""

from __future__ import annotations

import math
from pathlib import Path

from ..errors import HandHullError
from ..voxels.carve import (
    DEFAULT_LEVEL,
    DEFAULT_ROOT_EDGE_MM,
    MAX_LEVEL,
    MIN_LEVEL,
    PARTIAL_POLICIES,
    carve,
)
from .common import load_rig_cameras, output


def parse_origin(text):
    """``"X,Y,Z"`` (mm) -> [x, y, z], ``None`` -> None; anything else raises :class:`HandHullError`."""
    if text is None:
        return None
    parts = text.split(",")
    try:
        xyz = [float(p) for p in parts]
    except ValueError:
        xyz = []
    if len(xyz) != 3 or not all(math.isfinite(v) for v in xyz):
        raise HandHullError(
            f"--origin must be three numbers in mm, --origin=X,Y,Z (e.g. --origin=-256,-161,-256), "
            f"got {text!r}"
        )
    return xyz


def add_command(subparsers):
    """Register ``carve`` on an argparse subparsers object; the handler is ``args.func``."""
    p = subparsers.add_parser(
        "carve",
        help="octree-carve the visual hull of a masks folder",
        description="Carve the voxel hull of silhouettes (octree, Szeliski 1993) and write it as npz.",
    )
    p.add_argument("--cameras", required=True, type=Path, help="cameras.json")
    p.add_argument("--masks", required=True, type=Path, help="folder of <camera name>.png masks")
    p.add_argument(
        "--level",
        type=int,
        default=DEFAULT_LEVEL,
        help=f"finest level {MIN_LEVEL}..{MAX_LEVEL}, voxel = root edge / 2^level (default 8)",
    )
    p.add_argument(
        "--partial",
        choices=PARTIAL_POLICIES,
        default="keep",
        help="partial leaves at the finest level: keep (dilated, default) or drop (eroded)",
    )
    p.add_argument(
        "--root-edge",
        type=float,
        default=DEFAULT_ROOT_EDGE_MM,
        dest="root_edge",
        metavar="MM",
        help="root cube edge in mm (default 512)",
    )
    p.add_argument(
        "--origin",
        default=None,
        metavar="X,Y,Z",
        help="root cube min corner in mm (default: centred on the cameras' common view); "
        "write --origin=X,Y,Z when X is negative",
    )
    p.add_argument(
        "--frame", type=int, default=None, help="sequence frame: read <masks>/<camera>/<frame:06d>.png"
    )
    p.add_argument("--out", required=True, type=Path, help="output hull .npz")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Carve, save, print one summary line (returns 0); raises HandHullError on bad input."""
    output(args.out)
    if args.frame is not None and args.frame < 0:
        raise HandHullError(f"--frame must be a frame number >= 0, got {args.frame}")
    from ..capture.masks import load_masks

    cams = load_rig_cameras(args.cameras)  # fisheye cameras as their virtual pinholes
    hull = carve(
        load_masks(args.masks, cams, frame=args.frame),
        cams,
        level=args.level,
        partial=args.partial,
        root_edge_mm=args.root_edge,
        origin_mm=parse_origin(args.origin),
    )
    hull.save(args.out)
    print(f"{args.out}: {hull.summary()}")
    return 0
