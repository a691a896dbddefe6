"""``python -m engine silhouettes``: cut masks from camera images, sequences or videos (0/255 PNG).

Layouts and methods: :mod:`engine.capture.silhouettes`; ``--frames`` takes the range syntax of
:mod:`engine.capture.frames` (``0-99`` or one frame).
"""

from __future__ import annotations

from ..capture.silhouettes import METHODS, SilhouetteParams, cut_folder
from .calib import given_offsets
from .common import camera_offset


def add_command(subparsers) -> None:
    d = SilhouetteParams()
    s = subparsers.add_parser("silhouettes", help="cut masks from camera images or video")
    s.add_argument(
        "--images",
        required=True,
        help="<camera>.png, <camera>/<frame:06d>.png or one video <camera>.mp4 per camera",
    )
    s.add_argument("--plates", default=None, help="clean plates <camera>.png (plate method)")
    s.add_argument("--out", required=True, help="masks folder (same layout as the images)")
    s.add_argument("--method", choices=METHODS, default=d.method, help="default plate")
    s.add_argument("--threshold", type=float, default=d.threshold, help=f"Lab Delta E ({d.threshold:g})")
    s.add_argument("--blur", type=float, default=d.blur_px, help=f"blur sigma px ({d.blur_px:g})")
    s.add_argument("--key", choices=("green", "blue"), default=d.key, help="chroma backdrop colour")
    s.add_argument(
        "--key-threshold",
        type=float,
        default=d.key_threshold,
        help=f"key channel lead over the others, 0-255 ({d.key_threshold:g})",
    )
    s.add_argument("--open", type=int, default=d.open_px, help=f"opening radius px ({d.open_px})")
    s.add_argument("--close", type=int, default=d.close_px, help=f"closing radius px ({d.close_px})")
    s.add_argument("--components", type=int, default=d.components, help="largest components kept (0 = all)")
    s.add_argument("--min-area", type=float, default=d.min_area, help="smallest component, image fraction")
    s.add_argument("--no-fill", action="store_true", help="keep holes")
    s.add_argument("--no-refine", action="store_true", help="skip the sub-pixel edge refinement")
    s.add_argument("--learner", choices=("mog2", "knn"), default=d.learner, help="learn method subtractor")
    s.add_argument("--var-threshold", type=float, default=d.var_threshold, help="learner threshold")
    s.add_argument(
        "--frames", default=None, metavar="A-B", help="output frames, e.g. 0-99 or 7 (default all)"
    )
    s.add_argument(
        "--offset",
        type=camera_offset,
        action="append",
        default=[],
        metavar="CAMERA=N",
        help="a camera's frame N is output frame 0 (cameras started at different times)",
    )
    s.add_argument(
        "--offsets",
        default=None,
        metavar="FILE",
        help="offsets.json of every camera's frame offset (from 'calib offsets'); --offset overrides",
    )
    s.add_argument("--cameras", default=None, help="cameras.json: only these cameras, sizes checked")
    s.add_argument("--preview", default=None, help="PNG contact sheet of mask overlays (first frame)")
    s.set_defaults(func=run)


def run(args) -> None:
    from ..cameras.camera import load_cameras
    from ..capture.frames import parse_frame_range

    frames = None if args.frames is None else parse_frame_range(args.frames)
    params = SilhouetteParams(
        method=args.method,
        threshold=args.threshold,
        blur_px=args.blur,
        key=args.key,
        key_threshold=args.key_threshold,
        open_px=args.open,
        close_px=args.close,
        components=args.components,
        min_area=args.min_area,
        fill_holes=not args.no_fill,
        refine_edges=not args.no_refine,
        learner=args.learner,
        var_threshold=args.var_threshold,
    )
    cams = None if args.cameras is None else load_cameras(args.cameras)
    rep = cut_folder(
        args.images,
        args.out,
        args.plates,
        params,
        frames=frames,
        offsets=given_offsets(args),
        cameras=cams,
        preview=args.preview,
    )
    n = len(rep["frames"])
    print(
        f"wrote {len(rep['cameras'])} cameras x {n} frame{'s' if n != 1 else ''} of masks to {args.out}/ "
        f"({params.method})"
    )
    for name, frac in rep["hand_fraction"].items():
        warn = "  <- empty: check the plate, threshold or key" if frac == 0 else ""
        print(f"  {name:<14} hand {100 * frac:6.2f} % of the image{warn}")
    if args.preview:
        print(f"preview: {args.preview}")
