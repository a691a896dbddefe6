"""``python -m engine table1``: the paper's Table 1 experiment (index MP flexion 50 deg), with figures."""

from __future__ import annotations

import json
from pathlib import Path


def add_command(sub) -> None:
    s = sub.add_parser("table1", help="the paper's Table 1 experiment (index MP flexion 50 deg)")
    s.add_argument("--cameras", type=int, choices=(3, 4), default=4, help="cameras of the paper layout")
    s.add_argument("--adaptive", action="store_true", help="halving steps instead of the paper's fixed step")
    s.add_argument("--json", action="store_true", help="print the table as JSON")
    s.add_argument("--out", default=None, metavar="DIR", help="write Figures 8 and 9 (PNG) here")
    s.set_defaults(func=run)


def run(args) -> None:
    from ..bench import table1
    from ..io.atomic import atomic_dir
    from .common import output

    if args.out:
        output(args.out, "dir")
    rig, rows = table1.run_table1(cameras=args.cameras, adaptive=args.adaptive)
    rows3 = None
    if args.cameras == 4 and not args.json:
        _, rows3 = table1.run_table1(cameras=3, adaptive=args.adaptive)
    if args.json:
        print(json.dumps(table1.table_json(rows, args.cameras)))
    else:
        print(table1.format_table(rows, args.cameras))
        if rows3 is not None:
            print()
            print(table1.format_table(rows3, 3))
    if args.out:
        out = Path(args.out)
        with atomic_dir(out) as tmp:
            names = [p.name for p in table1.write_figures(rig, rows, tmp)]
            if rows3 is not None:
                names += [p.name for p in table1.write_figures(rig, rows3, tmp, suffix="_3cams")]
            (tmp / "table1.json").write_text(json.dumps(table1.table_json(rows, args.cameras), indent=1))
        paths = [out / n for n in names]
        if not args.json:
            print("wrote " + ", ".join(str(p) for p in paths))
