"""``python -m engine``: the command line. Every subcommand has ``--help``.

One module per command (``engine/cli/<command>.py``: ``add_command(subparsers)`` registers its
parser, the handler is ``args.func``); :mod:`.common` holds what they share. Nothing outside
``engine/cli`` imports it: the domain modules know nothing of argparse.

Errors in the input (HandHullError and its kinds, missing files, bad arguments) print one line
on stderr and exit with code 2, never a traceback.
"""

from __future__ import annotations

import argparse

from .common import Parser, guarded


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m engine`` parser with every subcommand (imports each command's module)."""
    from . import bench, calib, cameras, carve, fit, rig, shape, silhouettes, simulate, surface, table1, track

    p = Parser(prog="python -m engine", description="HandHull engine: multi-view silhouettes to hand pose.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    # the order of --help
    for command in (
        rig,
        cameras,
        simulate,
        surface,
        carve,
        track,
        shape,
        calib,
        silhouettes,
        fit,
        table1,
        bench,
    ):
        command.add_command(sub)
    return p


def main(argv=None) -> int:
    """Run ``python -m engine`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    parser = build_parser()

    def run():
        args = parser.parse_args(argv)
        args.func(args)

    return guarded(run)
