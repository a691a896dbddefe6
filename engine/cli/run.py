"""``python -m engine run [config.toml] [--OPTION ...]``: from videos to animation in one command.

The options are :data:`engine.pipeline.options.OPTIONS`, each a key of the TOML file (in its
section) and the same flag; a flag given overrides the file. The run is
:func:`engine.pipeline.run_pipeline`. Bad input: one line on stderr, exit 2, nothing written;
Ctrl-C: the frames done are kept, ``run.json`` says where it stopped, exit 130.
"""

from __future__ import annotations

import argparse

from .common import camera_offset

_TYPES = {"int": int, "float": float}


def add_command(subparsers) -> None:
    from ..pipeline.options import OPTIONS

    p = subparsers.add_parser(
        "run",
        help="videos -> calibration, silhouettes, tracking, poses.jsonl and a report, in one go",
        description="Calibrate (or take the cameras), cut the silhouettes and track the hand, "
        "frame by frame, from one video per camera; write poses.jsonl, the fit quality, a "
        "contact sheet and the run record run.json into the output folder. Every option is a key "
        "of the TOML config (in its [section]) and the same flag; flags override the file.",
    )
    p.add_argument("config", nargs="?", default=None, help="config.toml (optional: flags alone do)")
    for section in dict.fromkeys(o.section for o in OPTIONS):
        g = p.add_argument_group(f"[{section}]")
        for o in (o for o in OPTIONS if o.section == section):
            kw = {"dest": o.key, "default": None, "help": o.help}
            if o.kind == "bool":
                kw["action"] = argparse.BooleanOptionalAction
                kw["help"] = f"{o.help} (default {'on' if o.default else 'off'})"
            elif o.kind == "offsets":
                kw.update(type=camera_offset, action="append", metavar="CAMERA=N")
            else:
                kw["type"] = _TYPES.get(o.kind, str)
                if o.choices:
                    kw["choices"] = o.choices
                if o.default is not None and o.kind != "path":
                    kw["help"] = f"{o.help} (default {o.default})"
            g.add_argument(o.flag, **kw)
    p.set_defaults(func=run)


def run(args) -> None:
    from ..pipeline import read_config, resolve, run_pipeline, summary
    from ..pipeline.options import OPTIONS

    flags = {o.key: getattr(args, o.key) for o in OPTIONS}
    for key in ("offsets", "board_offsets"):
        if flags[key] is not None:
            flags[key] = dict(flags[key])
    config = read_config(args.config) if args.config is not None else {}
    values = resolve(config, flags)
    data = run_pipeline(values, command=args.argv, config=args.config)
    print(summary(data))
    print(f"run record: {values['out'] / 'run.json'}")
