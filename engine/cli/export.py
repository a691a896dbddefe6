"""``python -m engine export keypoints|bvh``: a tracked motion (``poses.jsonl`` or a pose file) as
the 21 keypoints per frame (CSV, NPY, NPZ; :mod:`engine.export.keypoints`) or as BVH
(:mod:`engine.export.bvh`), without Blender."""

from __future__ import annotations

from .common import add_rig_args, output


def add_command(sub) -> None:
    s = sub.add_parser("export", help="export poses.jsonl as keypoints (CSV/NPY) or BVH, no Blender needed")
    kinds = s.add_subparsers(dest="kind", metavar="KIND", parser_class=type(s))
    kinds.required = True
    k = kinds.add_parser("keypoints", help="the 21 keypoints per frame (MediaPipe order), world mm")
    _common(k)
    k.add_argument("--out", required=True, help="file to write: .csv, .npy or .npz (by its suffix)")
    k.set_defaults(func=run_keypoints)
    b = kinds.add_parser("bvh", help="the rig's skeleton and motion as BVH")
    _common(b)
    from ..export.bvh import DEFAULT_ORDER, ORDERS, UNITS

    b.add_argument("--unit", choices=tuple(UNITS), default="mm", help="length unit (default mm)")
    b.add_argument(
        "--order",
        type=str.upper,
        choices=ORDERS,
        default=DEFAULT_ORDER,
        help=f"rotation channels' order (default {DEFAULT_ORDER}: R = Rz @ Rx @ Ry)",
    )
    b.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    b.add_argument("--out", required=True, help="BVH file to write")
    b.set_defaults(func=run_bvh)


def _common(p) -> None:
    p.add_argument("poses", metavar="POSES", help="poses.jsonl (from track) or a pose .json file")
    add_rig_args(p)
    p.epilog = (
        "The hand length defaults to the one the poses were estimated with; the forearm is turned "
        "on when the poses carry its DOFs."
    )


def _motion(args):
    from ..export.motion import file_hand_length, load_motion
    from ..model.forearm import with_forearm
    from ..model.rig import load_rig

    length = args.hand_length if args.hand_length is not None else file_hand_length(args.poses)
    rig = load_rig(args.rig, side=args.side, hand_length_mm=length)
    return load_motion(args.poses, with_forearm(rig, True) if args.forearm == "on" else rig)


def run_keypoints(args) -> None:
    from ..export.keypoints import check_keypoints_path, motion_keypoints, write_keypoints

    output(check_keypoints_path(args.out))
    m = _motion(args)
    write_keypoints(args.out, m.frames, motion_keypoints(m.rig, m.poses))
    print(f"wrote 21 keypoints x {len(m.frames)} frames ({m.frames.min()}-{m.frames.max()}) to {args.out}")


def run_bvh(args) -> None:
    from ..export.bvh import bvh_text, check_bvh_path
    from ..io.atomic import write_text

    output(check_bvh_path(args.out))
    m = _motion(args)
    text = bvh_text(m.rig, m.frames, m.poses, unit=args.unit, order=args.order, fps=args.fps)
    write_text(args.out, text)
    print(
        f"wrote BVH of {m.rig.n_links} joints x {len(m.frames)} frames ({args.unit}, {args.order}) "
        f"to {args.out}"
    )
