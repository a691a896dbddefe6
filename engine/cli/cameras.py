"""``python -m engine cameras``: write a generated camera layout aimed at the hand (mm, px), or
``cameras convert IN OUT``: turn one camera file format into another (:mod:`engine.cameras.formats`)."""

from __future__ import annotations

from .common import output, size, vec3

#: The layout options' defaults (the options themselves default to None, so that ``convert`` can
#: tell that none was given).
LAYOUT_DEFAULTS = {
    "layout": "sphere",
    "count": 8,
    "radius": 500.0,
    "size": (640, 480),
    "focal": None,
    "target": (0.0, 95.0, 0.0),
}


def add_command(sub) -> None:
    from ..cameras.formats import FORMATS

    s = sub.add_parser(
        "cameras",
        help="generate a camera layout aimed at the hand, or convert camera files (cameras convert)",
        description="Generate a camera layout (cameras --out F), or convert camera files "
        "(cameras convert IN OUT).",
    )
    s.add_argument(
        "--layout",
        choices=("ring", "sphere"),
        default=None,
        help="sphere (default): view lines spread over a sphere; ring: around the hand's long axis",
    )
    s.add_argument("--count", type=int, default=None, help="number of cameras (default 8)")
    s.add_argument(
        "--radius", type=float, default=None, metavar="MM", help="distance to target (mm, default 500)"
    )
    s.add_argument("--size", type=size, default=None, metavar="WxH", help="image size (640x480)")
    s.add_argument(
        "--focal",
        type=float,
        default=None,
        metavar="PX",
        help="focal length in px (default: frames a 125 mm radius around the target)",
    )
    s.add_argument(
        "--target",
        type=vec3,
        default=None,
        metavar="X,Y,Z",
        help="point the cameras look at, mm (default 0,95,0: the rest hand's centre)",
    )
    s.add_argument("--out", default=None, help="cameras.json to write (required for a layout)")
    s.set_defaults(func=run, cameras_parser=s)
    steps = s.add_subparsers(dest="cameras_step", metavar="STEP", parser_class=type(s))
    c = steps.add_parser(
        "convert",
        help="convert camera files: cameras.json, anipose/FreeMoCap, EasyMocap, OpenCV, COLMAP",
        description="Convert camera files; the formats are guessed from the names "
        "(*.json: handhull, *.toml: anipose, intri.yml/extri.yml or their folder: easymocap, "
        "cameras.txt/images.txt or their folder: colmap, other *.yml/*.xml or a folder of them: opencv).",
    )
    c.add_argument("input", metavar="IN", help="camera file or folder to read")
    c.add_argument("output", metavar="OUT", help="camera file or folder to write")
    c.add_argument(
        "--from", dest="from_fmt", choices=FORMATS, default=None, help="format of IN (default: guessed)"
    )
    c.add_argument(
        "--to", dest="to_fmt", choices=FORMATS, default=None, help="format of OUT (default: guessed)"
    )
    c.add_argument(
        "--from-units",
        choices=("mm", "cm", "m"),
        default=None,
        help="unit of IN's translations (default: the format's; mm, EasyMocap m)",
    )
    c.add_argument(
        "--to-units",
        choices=("mm", "cm", "m"),
        default=None,
        help="unit of OUT's translations (default: the format's; mm, EasyMocap m)",
    )
    c.add_argument(
        "--image-size",
        type=size,
        default=None,
        metavar="WxH",
        help="image size for cameras whose file gives none (EasyMocap's intri.yml often has none)",
    )


def run(args) -> None:
    given = [f"--{k}" for k in LAYOUT_DEFAULTS if getattr(args, k) is not None]
    if args.cameras_step == "convert":
        if given or args.out is not None:
            args.cameras_parser.error(
                f"{(given or ['--out'])[0]} belongs to the layout, not to convert (convert IN OUT)"
            )
        return convert(args)
    if args.out is None:
        args.cameras_parser.error("the following arguments are required: --out")
    from ..cameras.camera import make_layout, save_cameras

    opts = {k: (v if getattr(args, k) is None else getattr(args, k)) for k, v in LAYOUT_DEFAULTS.items()}
    output(args.out)
    w, h = opts["size"]
    cams = make_layout(
        opts["layout"], opts["count"], opts["radius"], w, h, focal_px=opts["focal"], target=opts["target"]
    )
    save_cameras(args.out, cams)
    print(
        f"wrote {len(cams)} cameras ({opts['layout']}, radius {opts['radius']:g} mm, {w}x{h}, "
        f"focal {cams[0].K[0, 0]:.1f} px) to {args.out}"
    )


def convert(args) -> None:
    from ..cameras.formats import guess_format, read_cameras, write_cameras

    src = args.from_fmt or guess_format(args.input)
    dst = args.to_fmt or guess_format(args.output)
    cams = read_cameras(args.input, src, units=args.from_units, size=args.image_size)
    write_cameras(args.output, cams, dst, units=args.to_units)
    print(f"wrote {len(cams)} cameras ({src} -> {dst}) to {args.output}")
