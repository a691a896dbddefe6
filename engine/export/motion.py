"""A motion to export: the frames and pose vectors of ``poses.jsonl`` or of one pose file, checked
against the rig they are exported with (its name, side, DOF names and limits, and the hand length
the poses were estimated with). Poses in degrees / millimetres, as everywhere in the engine.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import PoseError
from ..jsonio import loads
from ..model.rig import Rig

#: Suffixes read as ``poses.jsonl`` (one pose per line) and as one pose file.
SEQUENCE_SUFFIXES = (".jsonl",)
POSE_SUFFIXES = (".json",)
#: Hand lengths that differ by more than this (mm) are a different rig.
HAND_LENGTH_TOL_MM = 1e-6


@dataclass(frozen=True)
class Motion:
    """Poses of one rig over frames.

    Attributes
    ----------
    rig : Rig
        The rig the poses are vectors of (with its forearm when the file has the wrist's DOFs).
    frames : (n,) int64
        Frame numbers, in file order (a single pose file is frame 0).
    poses : (n, d) float64
        Pose vectors, deg / mm.
    """

    rig: Rig
    frames: np.ndarray
    poses: np.ndarray


def file_hand_length(path):
    """The ``hand_length_mm`` the poses of ``path`` were estimated with (the first line that
    names one), or None (none named, or a file :func:`load_motion` will refuse)."""
    path = Path(path)
    try:
        found = _hand_lengths(path, path.suffix.lower()) if path.is_file() else []
    except (OSError, UnicodeDecodeError, PoseError):
        return None
    return found[0][1] if found else None


def file_rig(path):
    """The rig the poses of ``path`` name: the first pose's ``rig`` (a rig file of ``rigs/``;
    hand31 when left out), ``side`` (R when left out) and ``hand_length_mm``, with its forearm
    when a line carries the forearm's DOFs. The lines themselves are checked by
    :func:`load_motion`."""
    import re

    from ..model.rig import RIGS_DIR, load_rig
    from ..tracking.records import poses_rig

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SEQUENCE_SUFFIXES + POSE_SUFFIXES:
        raise PoseError(f"{path}: not poses.jsonl (.jsonl) or a pose file (.json)")
    if not path.is_file():
        raise PoseError(f"poses file {path} not found")
    text = path.read_text(encoding="utf-8")
    docs = [text] if suffix in POSE_SUFFIXES else text.splitlines()
    first = None
    for n, doc in enumerate(docs, 1):
        if not doc.strip():
            continue
        d = loads(doc, PoseError, f"{path}:{n}")
        if not (isinstance(d, dict) and "stopped" in d and "frame" not in d):
            first = d
            break
    if not isinstance(first, dict):
        raise PoseError(f"{path} holds no frames: nothing to read")
    name, side = first.get("rig", "hand31"), first.get("side", "R")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", name) or name.startswith("."):
        raise PoseError(f"{path}: rig {name!r} is not the name of a rig file in {RIGS_DIR}")
    if side not in ("R", "L"):
        raise PoseError(f"{path}: side {side!r} is not R or L")
    rig = load_rig(RIGS_DIR / f"{name}.toml", side=side, hand_length_mm=file_hand_length(path))
    return poses_rig(path, rig)


def _hand_lengths(path, suffix) -> list:
    text = Path(path).read_text(encoding="utf-8")
    docs = [text] if suffix in POSE_SUFFIXES else text.splitlines()
    out = []
    for n, doc in enumerate(docs, 1):
        if not doc.strip():
            continue
        d = loads(doc, PoseError, f"{path}:{n}")
        v = d.get("hand_length_mm") if isinstance(d, dict) else None
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            out.append((n, float(v)))
    return out


def load_motion(path, rig: Rig) -> Motion:
    """Read ``path`` (``poses.jsonl``, or a ``.json`` pose file as one frame 0) for ``rig``.

    The poses must be of ``rig`` (its name and side; every DOF known and within its limits) and
    estimated at its hand length (the lines' ``hand_length_mm``, when they carry one). A file
    whose lines carry the forearm's DOFs is read with the rig's forearm on
    (:func:`engine.tracking.records.poses_rig`).

    Raises
    ------
    PoseError
        An unknown or missing file, a suffix that is neither, no frame at all, a line of another
        rig, side or hand length, an unknown DOF or a value beyond its limit.
    """
    from ..model.pose import load_pose
    from ..tracking.records import load_poses, poses_rig

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SEQUENCE_SUFFIXES + POSE_SUFFIXES:
        raise PoseError(
            f"{path}: cannot tell what this is from its name; give poses.jsonl (.jsonl, from track) "
            "or a pose file (.json)"
        )
    if not path.is_file():
        raise PoseError(f"poses file {path} not found")
    if suffix in POSE_SUFFIXES:
        full = rig
        frames, poses = np.zeros(1, np.int64), load_pose(path, rig)[None]
    else:
        full = poses_rig(path, rig)
        frames, poses, _ = load_poses(path, full)
    if len(frames) == 0:
        raise PoseError(f"{path} holds no frames: nothing to export")
    for n, length in _hand_lengths(path, suffix):
        if abs(length - rig.hand_length_mm) > HAND_LENGTH_TOL_MM:
            where = f"{path}:{n}" if suffix in SEQUENCE_SUFFIXES else str(path)
            raise PoseError(
                f"{where}: the poses were estimated with a {length:g} mm hand but the rig is "
                f"{rig.hand_length_mm:g} mm; export with the same rig (--hand-length {length:g})"
            )
    return Motion(full, frames, np.asarray(poses, np.float64))
