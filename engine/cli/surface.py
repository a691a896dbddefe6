"""``python -m engine surface``: the posed surface mesh as an OBJ file (world mm)."""

from __future__ import annotations

from .common import add_rig_args, load_rig, output


def add_command(sub) -> None:
    s = sub.add_parser("surface", help="write the posed surface mesh as OBJ (world mm)")
    add_rig_args(s)
    s.add_argument("--pose", default=None, help="pose file (default: rest pose)")
    s.add_argument("--out", required=True, help="OBJ file to write")
    s.set_defaults(func=run)


def run(args) -> None:
    from ..model.kinematics import forward
    from ..model.pose import load_pose
    from ..model.surface import build_surface, posed_vertices, write_obj

    output(args.out)
    rig = load_rig(args)
    q = rig.zero_pose() if args.pose is None else load_pose(args.pose, rig)
    surf = build_surface(rig)
    v = posed_vertices(surf, forward(rig, q))
    write_obj(args.out, v, surf.faces)
    print(f"wrote {len(v)} vertices, {len(surf.faces)} triangles to {args.out}")
