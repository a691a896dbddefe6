"""``python -m engine cameras``: write a generated camera layout aimed at the hand (mm, px)."""

from __future__ import annotations

from .common import output, size, vec3


def add_command(sub) -> None:
    s = sub.add_parser("cameras", help="generate a camera layout aimed at the hand")
    s.add_argument(
        "--layout",
        choices=("ring", "sphere"),
        default="sphere",
        help="sphere: view lines spread over a sphere; ring: around the hand's long axis",
    )
    s.add_argument("--count", type=int, default=8, help="number of cameras (default 8)")
    s.add_argument("--radius", type=float, default=500.0, metavar="MM", help="distance to target (mm)")
    s.add_argument("--size", type=size, default=(640, 480), metavar="WxH", help="image size (640x480)")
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
        default=(0.0, 95.0, 0.0),
        metavar="X,Y,Z",
        help="point the cameras look at, mm (default 0,95,0: the rest hand's centre)",
    )
    s.add_argument("--out", required=True, help="cameras.json to write")
    s.set_defaults(func=run)


def run(args) -> None:
    from ..cameras.camera import make_layout, save_cameras

    output(args.out)
    w, h = args.size
    cams = make_layout(args.layout, args.count, args.radius, w, h, focal_px=args.focal, target=args.target)
    save_cameras(args.out, cams)
    print(
        f"wrote {len(cams)} cameras ({args.layout}, radius {args.radius:g} mm, {w}x{h}, "
        f"focal {cams[0].K[0, 0]:.1f} px) to {args.out}"
    )
