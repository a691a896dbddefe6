"""``python -m engine shape``: the person's own hand from a calibration motion -> a rig file.

The estimation is :func:`engine.shape.fit_shape`; the file :func:`engine.shape.write_rig`
(atomic: nothing is written unless the whole fit succeeded). Bad input: one line on stderr, exit 2.
"""

from __future__ import annotations

from ..errors import HandHullError

MOTION = (
    "The calibration motion (about 2 s, at the cameras' frame rate): hold the hand open with the "
    "fingers spread and the thumb out for a moment, then close it slowly into a fist (the thumb "
    "folds last, over the fingers). Keep the whole hand in every view. Open and spread shows each "
    "digit's length and thickness and the palm's width; the slow fist bends every joint, which "
    "shows where each segment ends."
)


def add_command(sub) -> None:
    s = sub.add_parser(
        "shape",
        help="estimate the person's hand shape from a calibration motion -> a rig file",
        description="Estimate hand length, each digit's segment lengths, palm width and "
        "thicknesses (bounded scale factors of the base rig) from a few frames of the calibration "
        "motion, jointly with their poses, and write a rig file for --rig. " + MOTION,
    )
    s.add_argument("--cameras", required=True, help="cameras.json")
    s.add_argument("--masks", required=True, help="folder of <camera name>/<frame:06d>.png masks")
    s.add_argument("--frames", default="1-30", help="frames of the calibration motion (default 1-30)")
    s.add_argument("--rig", default="hand31", help="base rig name in rigs/ or a .toml path (default hand31)")
    s.add_argument("--side", choices=("R", "L"), default="R", help="right or left hand (default R)")
    s.add_argument(
        "--hand-length-mm",
        type=float,
        default=None,
        metavar="MM",
        help="the base rig's hand length to start from (default: estimated on the first frame)",
    )
    s.add_argument(
        "--forearm",
        choices=("on", "off", "auto"),
        default="auto",
        help="fit with the rig's forearm; auto (default): on when the masks touch the image border",
    )
    s.add_argument("--level", type=int, default=8, help="octree level, 1-10 (default 8: 2 mm voxels)")
    s.add_argument("--max-frames", type=int, default=8, help="frames the shape step uses (default 8)")
    s.add_argument(
        "--iterations",
        type=int,
        default=None,
        help="at most this many shape iterations per pyramid level (default: 4, 4, 8 at 1/4, 1/2, 1)",
    )
    s.add_argument("--name", default=None, help="the rig's name (default: the file's stem)")
    s.add_argument("--force", action="store_true", help="replace an existing rig file")
    s.add_argument("--out", required=True, help="rig file to write (.toml), e.g. rigs/me.toml")
    s.set_defaults(func=run)


def run(args) -> None:
    from pathlib import Path

    from ..capture.border import resolve_forearm
    from ..capture.frames import parse_frame_range
    from ..capture.masks import load_masks
    from ..model.rig import load_rig
    from ..shape import fit_shape, write_rig
    from ..shape.fit import MIN_FRAMES, SCHEDULE
    from .common import load_rig_cameras

    out = Path(args.out)
    if out.suffix != ".toml":
        raise HandHullError(f"--out must be a .toml rig file, got {out}")
    if out.exists() and not args.force:
        raise HandHullError(f"{out} exists (give --force to replace it)")
    if out.is_dir():
        raise HandHullError(f"--out {out} is a folder")
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise HandHullError(f"the folder of --out, {folder}, does not exist")
    if args.hand_length_mm is not None and not 100.0 <= args.hand_length_mm <= 300.0:
        raise HandHullError(f"--hand-length-mm {args.hand_length_mm:g} is outside 100-300 mm")
    if not 1 <= args.level <= 10:
        raise HandHullError(f"--level must be 1-10, got {args.level}")
    if args.max_frames < MIN_FRAMES or (args.iterations is not None and args.iterations < 0):
        raise HandHullError(f"--max-frames must be >= {MIN_FRAMES} and --iterations >= 0")
    load_rig(args.rig)  # a bad base rig is refused before any work
    cams = load_rig_cameras(args.cameras)  # fisheye cameras as their virtual pinholes
    frames = parse_frame_range(args.frames)
    if len(frames) < MIN_FRAMES:
        raise HandHullError(f"--frames {args.frames}: the shape fit needs at least {MIN_FRAMES} frames")
    masks = [load_masks(args.masks, cams, frame=f) for f in frames]
    forearm = resolve_forearm(args.forearm, masks[0])
    res = fit_shape(
        masks,
        cams,
        base=args.rig,
        side=args.side,
        hand_length_mm=args.hand_length_mm,
        forearm=forearm,
        level=args.level,
        max_frames=args.max_frames,
        schedule=SCHEDULE if args.iterations is None else [(f, min(n, args.iterations)) for f, n in SCHEDULE],
    )
    used = ", ".join(str(frames[k]) for k in res.frames)
    comment = (
        f"HandHull rig fitted by `python -m engine shape` from {args.masks} (frames {used}),\n"
        f"base rig {args.rig}; objective {res.cost_start:.3f} -> {res.cost:.3f} mm^2 per contour point.\n"
        "Factors of the base rig are applied to `length`, `span`, `radius` and the palm's `head` x;\n"
        "the keys are those of rigs/hand31.toml (its header comment documents each)."
    )
    write_rig(res.shape, out, name=args.name, comment=comment, overwrite=args.force)
    print(res.summary())
    print(f"forearm {'on' if forearm else 'off'}; frames used: {used}; wrote {out}")
