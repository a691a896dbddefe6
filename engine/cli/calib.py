"""``python -m engine calib board|run|offsets``: print a ChArUco board; calibrate cameras from its
views (mm, px; ``--fisheye`` lenses too); estimate cameras' frame offsets from the board moving."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..cameras.calib import (
    DEFAULT_DICTIONARY,
    DEFAULT_MIN_CORNERS,
    DEFAULT_MIN_VIEWS,
    calibrate,
    detect_folder,
    format_report,
    load_board,
    make_board,
    write_board,
)
from ..cameras.calib.fisheye import calibrate_fisheye
from ..cameras.calib.joint import TANGENTIAL_ALPHA
from ..cameras.calib.solve import DEFAULT_MAX_VIEWS, check_counts
from ..cameras.calib.sparse import CAUCHY_PX
from ..cameras.camera import save_cameras
from ..cameras.offsets import (
    DEFAULT_MAX_SHIFT,
    apply_offsets,
    board_poses,
    estimate_offsets,
    load_offsets,
    normalised,
    save_offsets,
)
from ..errors import CalibrationError
from ..io.atomic import atomic_files
from .calib_report import Bars, report_paths, write_report_files
from .common import camera_offset, output


def squares(text):
    """``"7x5"`` -> (7, 5): the board's squares, columns x rows (an argparse type)."""
    try:
        sx, sy = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"squares {text!r} is not COLUMNSxROWS, e.g. 7x5") from None
    return sx, sy


def add_command(subparsers) -> None:
    """Register ``calib board`` and ``calib run`` on the engine CLI."""
    p = subparsers.add_parser("calib", help="ChArUco board and multi-camera calibration")
    sub = p.add_subparsers(dest="calib_command", metavar="STEP", parser_class=type(p))
    sub.required = True
    s = sub.add_parser("board", help="write a printable ChArUco board (PNG) and its board.json")
    s.add_argument("--squares", type=squares, default=(7, 5), metavar="CxR", help="squares (default 7x5)")
    s.add_argument("--square-mm", type=float, default=30.0, help="square side, mm (default 30)")
    s.add_argument("--marker-mm", type=float, default=None, help="marker side, mm (default 0.75 x square)")
    s.add_argument("--dictionary", default=DEFAULT_DICTIONARY, help=f"({DEFAULT_DICTIONARY})")
    s.add_argument("--dpi", type=float, default=300.0, help="print resolution (default 300)")
    s.add_argument("--margin-mm", type=float, default=10.0, help="white margin, mm (default 10)")
    s.add_argument("--out", required=True, help="board PNG; board.json is written beside it")
    s.set_defaults(func=run_board)
    s = sub.add_parser("run", help="calibrate cameras from board images/videos in DIR/<camera>/")
    s.add_argument("--images", required=True, help="folder of camera folders (images or one video each)")
    s.add_argument("--board", required=True, help="board.json (from 'calib board')")
    s.add_argument("--out", required=True, help="cameras.json to write")
    s.add_argument(
        "--world",
        default="board",
        help="'board' (the board at --world-view) or 'camera:NAME' (default board)",
    )
    s.add_argument(
        "--world-view",
        default=None,
        help="view id of the world board (default: the earliest seen by the most cameras)",
    )
    s.add_argument("--min-corners", type=int, default=DEFAULT_MIN_CORNERS, help="corners a view needs")
    s.add_argument("--min-views", type=int, default=DEFAULT_MIN_VIEWS, help="views a camera needs")
    s.add_argument("--every", type=int, default=1, help="use every Nth image or video frame")
    s.add_argument(
        "--offset",
        type=camera_offset,
        action="append",
        default=[],
        metavar="CAMERA=N",
        help="video frame offset of a camera started later (its frame N is frame 0)",
    )
    s.add_argument(
        "--max-views",
        type=int,
        default=DEFAULT_MAX_VIEWS,
        help=f"views per camera chosen for coverage of the image and board angles (default "
        f"{DEFAULT_MAX_VIEWS}; 0 = every view)",
    )
    s.add_argument(
        "--offsets",
        default=None,
        metavar="FILE",
        help="offsets.json of the cameras' frame offsets (from 'calib offsets'); --offset overrides",
    )
    s.add_argument(
        "--estimate-offsets",
        action="store_true",
        help="estimate the cameras' frame offsets from the board seen moving (videos), save them as "
        "offsets.json beside --out and calibrate with them",
    )
    s.add_argument("--fisheye", action="store_true", help="fisheye lenses (OpenCV's fisheye model, k1..k4)")
    s.add_argument("--k3", action="store_true", help="estimate k3 too (default: k3 = 0)")
    s.add_argument("--no-distortion", action="store_true", help="assume distortion-free cameras")
    s.add_argument(
        "--no-tangential",
        action="store_true",
        help="keep p1 = p2 = 0 in every camera (well-centred lenses; they trade against the principal "
        "point). By default each camera keeps them only if they are significantly non-zero",
    )
    s.add_argument(
        "--keep-tangential",
        action="store_true",
        help="keep p1, p2 free in every camera, significant or not",
    )
    s.add_argument(
        "--fix-intrinsics",
        action="store_true",
        help="keep each camera's own intrinsics in the joint solve (default: refined jointly)",
    )
    s.add_argument("--refine-intrinsics", action="store_true", help="(the default now; kept for old scripts)")
    s.add_argument(
        "--loss-px", type=float, default=CAUCHY_PX, help=f"Cauchy loss scale, px (default {CAUCHY_PX})"
    )
    s.add_argument(
        "--report",
        default=None,
        metavar="DIR",
        help="also write the report: DIR/report.json and DIR/<camera>.png (a .json path: the JSON "
        "there, the PNGs beside it)",
    )
    s.set_defaults(func=run_calibration)
    s = sub.add_parser("offsets", help="estimate the cameras' frame offsets from the board seen moving")
    s.add_argument(
        "--images", required=True, help="folder of camera folders (one video or numbered frames each)"
    )
    s.add_argument("--board", required=True, help="board.json (from 'calib board')")
    s.add_argument("--out", required=True, help="offsets.json to write")
    s.add_argument(
        "--reference", default=None, help="camera of offset 0 (default: the one seeing the board most)"
    )
    s.add_argument("--max-shift", type=int, default=DEFAULT_MAX_SHIFT, help="largest shift tried, frames")
    s.add_argument("--min-corners", type=int, default=DEFAULT_MIN_CORNERS, help="corners a frame needs")
    s.add_argument("--fisheye", action="store_true", help="fisheye lenses")
    s.set_defaults(func=run_offsets)


def run_board(args) -> None:
    output(args.out)
    board = make_board(args.squares, args.square_mm, args.marker_mm, args.dictionary)
    png, side = write_board(args.out, board, dpi=args.dpi, margin_mm=args.margin_mm)
    w, h = board.size_mm
    print(
        f"wrote {png} ({board.squares_x}x{board.squares_y} squares of {board.square_mm:g} mm, markers "
        f"{board.marker_mm:g} mm, {board.dictionary}; {w + 2 * args.margin_mm:g} x "
        f"{h + 2 * args.margin_mm:g} mm at {args.dpi:g} dpi) and {side}"
    )


def run_calibration(args) -> None:
    output(args.out)
    if args.report:
        output(args.report, "file" if args.report.lower().endswith(".json") else "dir")
    check_counts(args.min_corners, args.min_views, args.every)
    if args.max_views < 0:
        raise CalibrationError(f"--max-views must be 0 (every view) or more, got {args.max_views}")
    if args.fix_intrinsics and args.refine_intrinsics:
        raise CalibrationError("--fix-intrinsics and --refine-intrinsics contradict each other")
    if args.keep_tangential and args.no_tangential:
        raise CalibrationError("--keep-tangential and --no-tangential contradict each other")
    if args.world != "board" and not (args.world.startswith("camera:") and len(args.world) > 7):
        raise CalibrationError(f"--world must be 'board' or 'camera:NAME', got {args.world!r}")
    if args.fisheye and (args.k3 or args.no_distortion or args.refine_intrinsics or args.keep_tangential):
        raise CalibrationError(
            "--fisheye fits k1..k4 per camera: drop --k3, --no-distortion, --refine-intrinsics, "
            "--keep-tangential"
        )
    offsets = given_offsets(args)
    if args.estimate_offsets and offsets:
        raise CalibrationError("--estimate-offsets estimates the offsets: drop --offset / --offsets")
    offsets_out = Path(args.out).with_name("offsets.json") if args.estimate_offsets else None
    if offsets_out is not None:
        output(offsets_out)
    board = load_board(args.board)
    bars = Bars()
    try:
        if args.estimate_offsets:
            dets, sizes = detect_folder(args.images, board, progress=bars.detect)
            offsets, ref = _estimate(dets, sizes, board, args, None, DEFAULT_MAX_SHIFT)
            dets = apply_offsets(dets, normalised(offsets), args.every)
        else:
            dets, sizes = detect_folder(
                args.images, board, every=args.every, offsets=offsets, progress=bars.detect
            )
        if args.fisheye:
            res = calibrate_fisheye(
                dets, sizes, board, args.world, args.world_view, args.min_corners, args.min_views
            )
        else:
            res = _solve(args, board, dets, sizes, bars)
    finally:
        bars.close()
    paths = [args.out]
    if args.report:
        # the PNGs need the joint solve's diagnostics (the fisheye calibration has none: JSON only)
        with_plots = [r.name for r in res.reports if getattr(r, "quality", None)]
        json_path, pngs = report_paths(args.report, with_plots)
        paths += [json_path, *pngs.values()]
    with atomic_files(*paths) as temps:  # all or none
        save_cameras(temps[0], res.cameras)
        if args.report:
            write_report_files(temps[1], dict(zip(pngs, temps[2:])), res)
    if offsets_out is not None:
        save_offsets(offsets_out, offsets, ref)
        print(f"wrote {offsets_out}")
    print(format_report(res))
    print(
        f"wrote {len(res.cameras)} cameras to {args.out}"
        + (f" and the report to {args.report}" if args.report else "")
    )


def _solve(args, board, dets, sizes, bars):
    return calibrate(
        dets,
        sizes,
        board,
        world=args.world,
        world_view=args.world_view,
        min_corners=args.min_corners,
        min_views=args.min_views,
        fix_k3=not args.k3,
        fix_tangential=args.no_tangential,
        tangential_alpha=None if args.keep_tangential else TANGENTIAL_ALPHA,
        zero_distortion=args.no_distortion,
        refine_intrinsics=not args.fix_intrinsics,
        max_views=args.max_views or None,
        loss_px=args.loss_px,
        progress=bars.solve,
    )


def given_offsets(args) -> dict:
    """The frame offsets of ``--offsets FILE`` updated by each ``--offset CAMERA=N``."""
    offsets = {} if getattr(args, "offsets", None) is None else load_offsets(args.offsets)
    offsets.update(dict(args.offset))
    return offsets


def _estimate(dets, sizes, board, args, reference, max_shift):
    """Estimate and print the offsets -> (offsets relative to the reference, the reference)."""
    poses = board_poses(dets, sizes, board, args.min_corners, "fisheye" if args.fisheye else "pinhole")
    offsets, costs = estimate_offsets(poses, board, reference=reference, max_shift=max_shift)
    ref = next(c for c, v in offsets.items() if v == 0 and c not in costs)
    print(
        f"{'camera':<14} {'offset':>7} {'frames':>7} {'cost mm':>8} {'next mm':>8}  against"
        f"   (reference {ref})"
    )
    for c, v in offsets.items():
        best, runner, n, partner = costs.get(c, (0.0, float("nan"), len(poses[c]), "-"))
        print(f"{c:<14} {v:>+7d} {n:>7d} {best:>8.2f} {runner:>8.2f}  {partner}")
    return offsets, ref


def run_offsets(args) -> None:
    output(args.out)
    check_counts(args.min_corners, 1)
    board = load_board(args.board)
    dets, sizes = detect_folder(args.images, board)
    offsets, ref = _estimate(dets, sizes, board, args, args.reference, args.max_shift)
    save_offsets(args.out, offsets, ref)
    print(f"wrote {args.out} (offsets shifted so the smallest is 0: {normalised(offsets)})")
