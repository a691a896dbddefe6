"""Pieces every ``python -m engine`` command shares: the parser class, option types, rig options,
output folders and the one place that turns bad input into one line on stderr and exit code 2.

Sizes are pixels (``WIDTHxHEIGHT``), points and lengths millimetres, as in the engine.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import HandHullError


class Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one line and exit code 2."""

    def error(self, message):
        raise HandHullError(f"{self.prog}: {message} (see --help)")


def size(text: str):
    """``"640x480"`` -> (640, 480) (an argparse type)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size {text!r} is not WIDTHxHEIGHT, e.g. 640x480") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"size {text!r} must be positive")
    return w, h


def vec3(text: str):
    """``"0,95,0"`` -> (0.0, 95.0, 0.0) mm (an argparse type)."""
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        v = ()
    if len(v) != 3:
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y,Z in mm")
    return v


def camera_offset(text: str):
    """``"cam02=12"`` -> ("cam02", 12): a camera's frame offset (an argparse type)."""
    name, _, n = text.rpartition("=")
    try:
        return name, int(n)
    except ValueError:
        raise argparse.ArgumentTypeError(f"offset {text!r} is not CAMERA=FRAMES, e.g. cam02=12") from None


def add_rig_args(p, auto: bool = False) -> None:
    """``--rig``, ``--side``, ``--hand-length``, ``--forearm`` (read back with :func:`load_rig`).

    ``auto=True`` (commands that read masks) offers ``--forearm auto``, the default there: on when
    the masks touch the image border (:mod:`engine.capture.border`); elsewhere the default is off.
    """
    p.add_argument("--rig", default="hand31", help="rig name in rigs/ or a .toml path (default hand31)")
    p.add_argument("--side", choices=("R", "L"), default="R", help="right or left hand (default R)")
    p.add_argument(
        "--hand-length",
        type=float,
        default=None,
        metavar="MM",
        help="hand length, wrist crease to middle fingertip (default: the rig file's)",
    )
    if auto:
        p.add_argument(
            "--forearm",
            choices=("on", "off", "auto"),
            default="auto",
            help="model the forearm (wrist.flex, wrist.dev) too; auto (default): on when the masks "
            "touch the image border in at least two views (a bare arm running out of the pictures)",
        )
    else:
        p.add_argument(
            "--forearm",
            choices=("on", "off"),
            default="off",
            help="the rig with its forearm (the DOFs wrist.flex, wrist.dev after the hand's; default off)",
        )


def load_rig(args, masks=None, mode=None):
    """The rig the options of :func:`add_rig_args` name; ``--forearm auto`` decides on ``masks``
    (:func:`engine.capture.border.forearm_rig`, as the tracker does). ``mode`` overrides
    ``--forearm``."""
    from ..capture.border import forearm_rig
    from ..model.rig import load_rig as _load

    rig = _load(args.rig, side=args.side, hand_length_mm=args.hand_length)
    return forearm_rig(rig, getattr(args, "forearm", "off") if mode is None else mode, masks)


def load_rig_cameras(path) -> list:
    """``cameras.json`` as the carver and the solvers take it: every fisheye camera replaced by
    its virtual pinhole (:func:`engine.cameras.fisheye.pinhole_views`; masks read for it with
    :func:`engine.capture.masks.load_masks` are remapped)."""
    from ..cameras.camera import load_cameras
    from ..cameras.fisheye import pinhole_views

    return pinhole_views(load_cameras(path))


def mkparent(path) -> None:
    """Create the folder an output file goes in."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)


def output(path, kind: str = "file"):
    """Check an output path before any work (:func:`engine.io.atomic.check_output`) -> ``path``.

    Every command calls it for each of its outputs before it reads or computes anything heavy;
    the writers then write atomically (temporary file or folder beside it, then a rename).
    """
    from ..io.atomic import check_output

    check_output(path, kind)
    return path


def quiet_opencv() -> None:
    """Silence OpenCV's and its FFmpeg's own log lines (a broken video prints "moov atom not found"
    before our one line)."""
    import os

    os.environ.setdefault("OPENCV_LOG_LEVEL", "SILENT")  # read when cv2 loads
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # FFmpeg's own (AV_LOG_QUIET), read on first use
    cv2 = sys.modules.get("cv2")
    if cv2 is not None:
        try:
            cv2.setLogLevel(0)
        except AttributeError:  # pragma: no cover (an OpenCV without it)
            pass


def guarded(run) -> int:
    """Call ``run()``; bad input -> one line on stderr and 2, Ctrl-C -> 130, else 0.

    Bad input is a :class:`HandHullError` (the usage errors of :class:`Parser` included), an OS
    error on a path (a missing, unreadable or misplaced file, no space, no permission, a read-only
    file system) or running out of memory; each prints one line ``error: ...``, never a traceback.
    OpenCV's own logging is silenced first (:func:`quiet_opencv`). A Ctrl-C prints the message a
    command gave its ``KeyboardInterrupt`` (what it kept), else ``interrupted``.
    """
    quiet_opencv()
    try:
        run()
    except HandHullError as e:
        print(f"error: {_one_line(e)}", file=sys.stderr)
        return 2
    except OSError as e:  # ENOSPC, EEXIST, ENOTDIR, EACCES, EROFS, ... on a path
        where = f": {e.filename}" if e.filename else ""
        print(f"error: {e.strerror or e}{where}", file=sys.stderr)
        return 2
    except MemoryError:
        print("error: out of memory (the images or the octree level are too large)", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:  # (a command may say what it kept)
        print(str(e) or "interrupted", file=sys.stderr)
        return 130
    return 0


def _one_line(e) -> str:
    return " ".join(str(e).split())
