"""``python -m engine fit``: carve the voxel model from masks and fit the hand to it -> pose file.

A fit that looks lost (:attr:`engine.solvers.base.FitResult.lost`) is still written, with
``"lost": true``, and one line on stderr says so; the exit code stays 0.
"""

from __future__ import annotations

import math
import sys
import time

from ..errors import FitError
from .common import add_rig_args, load_rig, load_rig_cameras, output


def add_command(sub) -> None:
    s = sub.add_parser("fit", help="carve the voxel model from masks and fit the hand to it")
    add_rig_args(s, auto=True)
    s.add_argument("--cameras", required=True, help="cameras.json")
    s.add_argument("--masks", required=True, help="folder of <camera name>.png masks")
    s.add_argument("--level", type=int, default=8, help="octree level, 1-10 (default 8: 2 mm voxels)")
    s.add_argument(
        "--partial",
        choices=("keep", "drop"),
        default="keep",
        help="partial leaves at the finest level (default keep: conservative)",
    )
    s.add_argument("--init", default=None, help="start pose file (default: the flat hand at the origin)")
    s.add_argument(
        "--solver",
        choices=("lm", "torque"),
        default="lm",
        help="fitting method: lm (two-sided Levenberg-Marquardt, default) or torque (the paper's)",
    )
    s.add_argument(
        "--max-iter",
        type=int,
        default=None,
        help="iteration cap (default: the solver's, torque 400, lm 1500)",
    )
    s.add_argument(
        "--step", type=float, default=None, metavar="DEG", help="torque step delta alpha (deg, default 1)"
    )
    s.add_argument("--adaptive", action="store_true", help="halve a joint's step when it oscillates")
    s.add_argument("--out", required=True, help="estimated pose file (JSON, with fit statistics)")
    s.set_defaults(func=run)


def check_solver_args(args) -> None:
    """The solver options that can be checked before carving (the solvers check them again)."""
    if args.solver != "torque" and (args.step is not None or args.adaptive):
        opt = "--step" if args.step is not None else "--adaptive"
        raise FitError(f"{opt} is an option of --solver torque, not of {args.solver}")
    if args.step is not None and not (math.isfinite(args.step) and 0 < args.step <= 90):
        raise FitError(f"--step must be a number of degrees in (0, 90], got {args.step:g}")
    if args.max_iter is not None and args.max_iter < 1:
        raise FitError(f"--max-iter must be a positive integer, got {args.max_iter}")
    if not 1 <= args.level <= 10:
        raise FitError(f"--level must be 1..10, got {args.level}")


def run(args) -> None:
    from ..cameras.fisheye import fit_masks
    from ..capture.masks import load_masks
    from ..model.pose import load_pose, save_pose
    from ..solvers import fit
    from ..voxels.carve import carve

    output(args.out)
    check_solver_args(args)
    cams = load_rig_cameras(args.cameras)
    masks = load_masks(args.masks, cams)
    rig = load_rig(args, masks)
    init = None if args.init is None else load_pose(args.init, rig)
    t0 = time.perf_counter()
    hull = carve(masks, cams, level=args.level, partial=args.partial)
    t_carve = time.perf_counter() - t0
    options = {}  # each solver gets only the options given (the lm solver refuses the torque's)
    if args.step is not None:
        options["step_deg"] = args.step
    if args.max_iter is not None:
        options["max_iter"] = args.max_iter
    if args.adaptive:
        options["adaptive"] = True
    res = fit(hull, rig, init=init, solver=args.solver, masks=fit_masks(masks), cameras=cams, **options)
    stats = res.stats()
    stats.update(level=args.level, voxels=int(len(hull.ijk)), carve_ms=round(1000 * t_carve, 3))
    stats["forearm"] = rig.has_forearm
    save_pose(args.out, rig, res.pose, stats=stats, lost=res.lost)
    if res.lost:
        print(res.warning(), file=sys.stderr)
    print(
        f"level {args.level}: {len(hull.ijk)} voxels in {1000 * t_carve:.1f} ms; {args.solver} fit "
        f"{res.iterations} iterations in {1000 * res.time_s:.1f} ms, "
        f"{100 * res.outside_fraction:.2f}% of the hand's surface outside; "
        f"forearm {'on' if rig.has_forearm else 'off'}{'; looks lost' if res.lost else ''}; wrote {args.out}"
    )
