"""``python -m engine``: the command line. Every subcommand has ``--help``.

One module per command (``engine/cli/<command>.py``: ``add_command(subparsers)`` registers its
parser, the handler is ``args.func``); :mod:`.common` holds what they share. Nothing outside
``engine/cli`` imports it: the domain modules know nothing of argparse.

Errors in the input (HandHullError and its kinds, missing files, bad arguments) print one line
on stderr and exit with code 2, never a traceback. ``--version`` prints the version
(``engine.__version__``). The console script ``handhull`` (``pyproject.toml``) is the same command.

A command that makes numba compile (the first run after an install, or after a kernel changed)
prints ``compiling kernels (first run only)`` on stderr once, as the compile starts, when stderr
is a terminal, like ``track``'s progress bar (:func:`engine.warmup.announce_compiles`); kernels
loaded from the cache print nothing, and logs and pipes get no extra line.
"""

from __future__ import annotations

import argparse
import sys

from .. import __version__
from .common import Parser, guarded

#: The program names: ``python -m engine`` and the console script of ``pyproject.toml``.
PROG, SCRIPT = "python -m engine", "handhull"


def build_parser(prog: str = PROG) -> argparse.ArgumentParser:
    """The ``python -m engine`` parser with every subcommand (imports each command's module)."""
    from . import (
        bench,
        calib,
        cameras,
        carve,
        export,
        fit,
        rig,
        run,
        shape,
        silhouettes,
        simulate,
        surface,
        table1,
        takes,
        track,
        warmup,
    )

    p = Parser(prog=prog, description="HandHull engine: multi-view silhouettes to hand pose.")
    p.add_argument("--version", action="version", version=f"HandHull {__version__}")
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
        takes,
        shape,
        calib,
        silhouettes,
        run,
        fit,
        export,
        table1,
        bench,
        warmup,
    ):
        command.add_command(sub)
    return p


def main(argv=None, prog: str = PROG) -> int:
    """Run ``python -m engine`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code.

    ``--help`` and ``--version`` print and raise ``SystemExit(0)``, as argparse does.
    """
    parser = build_parser(prog)

    def run():
        args = parser.parse_args(argv)
        args.argv = list(sys.argv[1:] if argv is None else argv)  # (the run record's command)
        from ..runtime import configure_numba
        from ..warmup import announce_compiles

        configure_numba()
        listener = announce_compiles() if sys.stderr.isatty() else None  # as track's progress bar
        try:
            args.func(args)
        finally:
            if listener is not None:
                listener.close()

    return guarded(run)


def script() -> int:
    """The ``handhull`` console script (``[project.scripts]`` in ``pyproject.toml``)."""
    return main(prog=SCRIPT)
