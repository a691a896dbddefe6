"""The batch file and the chunk plan: which takes, and which frames each chunk tracks.

The batch file (JSON; relative paths are relative to the file's folder)::

    {"defaults": {"cameras": "cameras.json", "forearm": "auto"},
     "takes": [{"name": "take01", "masks": "take01", "frames": "1-3600"},
               {"name": "take02", "masks": "take02", "frames": "1-3600", "side": "L"}]}

A take's keys: ``name`` (file-name safe, unique: its output folder), ``masks`` (a folder of
``<camera>/<frame:06d>.png``), ``frames`` (``"1-240"``), ``cameras`` (cameras.json), and the
optional ``rig`` (default ``hand31``), ``side`` (``R``), ``hand_length`` (mm, default the rig
file's) and ``forearm`` (``on``, ``off``, ``auto``: default ``auto``, decided once per take on its
first frame, as ``track`` does). ``defaults`` gives any key but ``name`` and ``frames`` to every
take. Unknown keys are refused, naming the take.

Chunks (:func:`chunk_bounds`): a take of ``n`` frames is cut into ``k`` chunks of about
``chunk`` frames each, consecutive chunks sharing exactly ``overlap`` frames; ``k`` and the bounds
depend only on ``n``, ``chunk`` and ``overlap``, never on the workers, so the same batch gives the
same chunks on any cluster. A take of at most ``chunk`` frames is one chunk: the same run as
``python -m engine track``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import HandHullError

#: Frames per chunk by default: 4 s at 30 fps, about 5 s of work at 25 fps plus the global search
#: (0.2-1 s) at the start: long enough that the search is a small share, short enough that a take
#: of 2 minutes makes 30 tasks to spread.
CHUNK = 120
#: Frames two consecutive chunks share by default: the later chunk's first frames are its global
#: search settling (1 to 7 frames before it met a long run, measured: :mod:`.seams`); 12 leaves
#: room to find a frame where both chunks agree.
OVERLAP = 12
TAKE_KEYS = ("name", "masks", "frames", "cameras", "rig", "side", "hand_length", "forearm")
_REQUIRED = ("name", "masks", "frames", "cameras")
_NAME_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


@dataclass(frozen=True)
class Take:
    """One take of the batch (paths resolved, frames parsed)."""

    name: str
    masks: Path
    frames: tuple
    cameras: Path
    rig: str = "hand31"
    side: str = "R"
    hand_length: float | None = None
    forearm: str = "auto"


@dataclass(frozen=True)
class ChunkSpec:
    """What a worker needs to track one chunk: paths and options only, never masks or results
    (the worker reads the masks itself), so a task is a few hundred bytes.

    ``forearm`` is already ``"on"`` or ``"off"`` (decided once per take). ``init`` (None: the
    rest pose and the global search) and ``until`` (``((frame, pose), ...)``: stop at the first
    frame whose estimate agrees with that pose, :data:`engine.batch.seams.SEAM_TOL`) are for the
    bridges of :mod:`.seams`. ``threads`` maps host names to numba threads per worker."""

    take: str
    index: int
    frames: tuple
    cameras: str
    masks: str
    rig: str
    side: str
    hand_length: float | None
    forearm: str
    level: int
    partial: str = "keep"
    solver: str | None = None
    options: tuple = ()
    init: tuple | None = None
    until: tuple | None = None
    threads: tuple = ()
    kind: str = "chunk"

    @property
    def key(self) -> str:
        """The task's name on the cluster (unique within a batch)."""
        return f"{self.kind}-{self.take}-{self.index}-{self.frames[0]}"


def chunk_bounds(n: int, chunk: int = CHUNK, overlap: int = OVERLAP) -> list:
    """``[(start, stop), ...]``: index ranges of the chunks of a take of ``n`` frames.

    ``k = max(1, round((n - overlap) / (chunk - overlap)))`` chunks; chunk ``i`` covers
    ``[floor(i (n - o) / k), floor((i + 1) (n - o) / k) + o)``, so consecutive chunks share exactly
    ``overlap`` frames, the first starts at 0, the last stops at ``n`` and their lengths differ by
    at most one.
    """
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 2:
        raise HandHullError(f"chunk must be at least 2 frames, got {chunk!r}")
    if isinstance(overlap, bool) or not isinstance(overlap, int) or not 1 <= overlap < chunk:
        raise HandHullError(f"overlap must be 1 to chunk - 1 = {chunk - 1} frames, got {overlap!r}")
    if n <= chunk:
        return [(0, n)]
    step = chunk - overlap
    k = max(1, round((n - overlap) / step))
    span = n - overlap
    return [(i * span // k, (i + 1) * span // k + overlap) for i in range(k)]


def _text(value, take, key):
    if not isinstance(value, str) or not value:
        raise HandHullError(f"batch take {take!r}: {key} must be a non-empty string, got {value!r}")
    return value


def _take(d, defaults, base: Path, seen: set) -> Take:
    from ..capture.frames import parse_frame_range

    if not isinstance(d, dict):
        raise HandHullError(f"batch: every take is an object with {', '.join(_REQUIRED)}, got {d!r}")
    merged = {**defaults, **d}
    name = merged.get("name")
    if not isinstance(name, str) or not _NAME_RE.match(name) or name in (".", ".."):
        raise HandHullError(
            f"batch: take name {name!r} must be 1-64 letters, digits, '_', '-', '.' (its output folder)"
        )
    if name in seen:
        raise HandHullError(f"batch: take name {name!r} is given twice (each take needs its own folder)")
    seen.add(name)
    unknown = sorted(set(merged) - set(TAKE_KEYS))
    if unknown:
        raise HandHullError(f"batch take {name!r}: unknown key {unknown[0]!r} (keys: {', '.join(TAKE_KEYS)})")
    missing = [k for k in _REQUIRED if k not in merged]
    if missing:
        raise HandHullError(f"batch take {name!r}: {missing[0]!r} is missing")
    frames = tuple(parse_frame_range(_text(merged["frames"], name, "frames")))
    side = merged.get("side", "R")
    if side not in ("R", "L"):
        raise HandHullError(f"batch take {name!r}: side must be 'R' or 'L', got {side!r}")
    forearm = merged.get("forearm", "auto")
    if forearm not in ("on", "off", "auto"):
        raise HandHullError(f"batch take {name!r}: forearm must be on, off or auto, got {forearm!r}")
    length = merged.get("hand_length")
    if length is not None and (
        isinstance(length, bool) or not isinstance(length, (int, float)) or not math.isfinite(length)
    ):
        raise HandHullError(f"batch take {name!r}: hand_length must be a number of mm, got {length!r}")
    rig = _text(merged.get("rig", "hand31"), name, "rig")
    if rig.endswith(".toml"):
        rig = str(base / rig)
    return Take(
        name=name,
        masks=base / _text(merged["masks"], name, "masks"),
        frames=frames,
        cameras=base / _text(merged["cameras"], name, "cameras"),
        rig=rig,
        side=side,
        hand_length=None if length is None else float(length),
        forearm=forearm,
    )


def load_batch(path) -> list:
    """Read a batch file (module doc) -> list of :class:`Take`, in the file's order.

    Raises :class:`~engine.errors.HandHullError` naming the take and key on anything malformed; the
    takes' inputs themselves (masks, cameras) are checked per take by :mod:`.run`, so one bad take
    does not stop the others.
    """
    from ..jsonio import read_json

    path = Path(path)
    data = read_json(path, HandHullError, "batch file")
    if not isinstance(data, dict) or not isinstance(data.get("takes"), list) or not data["takes"]:
        raise HandHullError(f'batch file {path}: needs a non-empty list "takes" (see --help)')
    unknown = sorted(set(data) - {"takes", "defaults"})
    if unknown:
        raise HandHullError(f"batch file {path}: unknown key {unknown[0]!r} (keys: takes, defaults)")
    defaults = data.get("defaults", {})
    if not isinstance(defaults, dict) or {"name", "frames"} & set(defaults):
        raise HandHullError(f"batch file {path}: defaults must be an object without name and frames")
    seen: set = set()
    base = path.absolute().parent  # absolute: a worker elsewhere may have another working folder
    return [_take(d, defaults, base, seen) for d in data["takes"]]
