"""Tracking records: one :class:`FrameRecord` per frame, a run's :class:`SequenceResult`, ``poses.jsonl``.

Owns the per-frame outcome of :class:`engine.tracking.sequence.SequenceJob` (poses in degrees /
mm, quality measures as defined there) and the ``poses.jsonl`` format: one JSON object per line,
one line per frame. :class:`PosesWriter` writes the lines to a temporary file beside the target,
flushed line by line, and renames it into place when the run ends: whole after a full run; after
Ctrl-C or a failure in mid-run, the frames done followed by one stop record
``{"stopped": "interrupted" | "error", "frames": n, "reason": "..."}`` (:func:`load_poses` skips
it); nothing at all when no frame was done. (A killed process leaves only the hidden
``.poses.jsonl.*.tmp.jsonl`` with the frames done.) A line::

    {"frame": 12, "rig": "hand31", "side": "R", "hand_length_mm": 189.0,
     "dofs": {"global.tx": 1.5, ...}, "quality": {"outside_fraction": 0.0021, "residual_mm": 0.05,
     "lost": false, "recovered": false, "iterations": 57, "time_ms": 31.2, "init": "previous"}}
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import PoseError
from ..jsonio import loads


@dataclass
class FrameRecord:
    """The outcome of one frame.

    Attributes
    ----------
    frame : int
    pose : (d,) float64
        The output pose (filtered when a filter is on), deg / mm.
    raw_pose : (d,) float64
        The fit's own estimate.
    outside_fraction, residual_mm : float
        Quality of the kept fit (:mod:`engine.tracking.quality`).
    lost, recovered : bool
        The frame looks lost (the one lost rule, :mod:`engine.tracking.sequence`'s: for a fit of
        the silhouettes the fit's own verdict, :attr:`engine.solvers.base.FitResult.lost`), and
        a re-fit recovered it; written as ``quality.lost`` and ``quality.recovered``.
    iterations : int
        Fit iterations of the kept fit.
    carve_ms, fit_ms : float
        The tracker's time reading and carving the frame (waiting for it when it was read and
        carved ahead: ``read_ms``) and in all fits of the frame (re-fits included).
    init : str
        Where the kept fit started: ``"init"`` (first frame), ``"previous"``, ``"predicted"`` (the
        constant-velocity prediction of :class:`~engine.tracking.sequence.SequenceJob`),
        ``"last_good"``, ``"rest"``, ``"search"`` (the LM's global search).
    fit_residual : float or None
        The solver's own residual, if it reports one.
    fit : FitResult or None
        The kept fit itself (the solver's result), not written to ``poses.jsonl``.
    lost_reason : str
        Why the frame looks lost (the lost rule of :mod:`engine.tracking.sequence`, with the
        measured values; ``""`` when it does not), not written to ``poses.jsonl``.
    read_ms : float
        Of ``carve_ms``, the time spent reading the masks, or waiting for the frame when it was
        read and carved ahead (on a thread while the frame before was fitted: ``carve_ms`` is then
        the wait alone); not written to ``poses.jsonl``.
    hull_ms : float
        The carve's own time, on whichever thread it ran; not written to ``poses.jsonl``.
    """

    frame: int
    pose: np.ndarray
    raw_pose: np.ndarray
    outside_fraction: float
    residual_mm: float
    lost: bool
    recovered: bool
    iterations: int
    carve_ms: float
    fit_ms: float
    init: str
    fit_residual: float | None = None
    fit: object = field(default=None, repr=False, compare=False)
    lost_reason: str = ""
    read_ms: float = 0.0
    hull_ms: float = 0.0

    def warning(self) -> str:
        """The one-line warning of a lost frame (``""`` when it is not lost)."""
        from ..solvers.base import lost_warning

        return lost_warning(self.lost_reason, self.frame) if self.lost else ""

    def quality(self) -> dict:
        q = {
            "outside_fraction": round(self.outside_fraction, 6),
            "residual_mm": round(self.residual_mm, 4),
            "lost": bool(self.lost),
            "recovered": bool(self.recovered),
            "iterations": int(self.iterations),
            "time_ms": round(self.carve_ms + self.fit_ms, 2),
            "init": self.init,
        }
        if self.fit_residual is not None:
            q["fit_residual"] = float(self.fit_residual)
        return q


@dataclass
class SequenceResult:
    """Every finished frame of a run, in frame order (arrays stacked from the records)."""

    records: list
    cancelled: bool
    elapsed_s: float

    @property
    def frames(self) -> np.ndarray:
        return np.array([r.frame for r in self.records], np.int64)

    @property
    def poses(self) -> np.ndarray:
        return np.array([r.pose for r in self.records]).reshape(len(self.records), -1)

    @property
    def raw_poses(self) -> np.ndarray:
        return np.array([r.raw_pose for r in self.records]).reshape(len(self.records), -1)

    @property
    def outside(self) -> np.ndarray:
        return np.array([r.outside_fraction for r in self.records])

    @property
    def residual(self) -> np.ndarray:
        return np.array([r.residual_mm for r in self.records])

    @property
    def lost(self) -> np.ndarray:
        return np.array([r.lost for r in self.records], bool)

    @property
    def recovered(self) -> np.ndarray:
        return np.array([r.recovered for r in self.records], bool)

    @property
    def fps(self) -> float:
        return len(self.records) / self.elapsed_s if self.elapsed_s > 0 else 0.0


def record_line(rig, rec: FrameRecord) -> str:
    """One ``poses.jsonl`` line (no newline) for a frame record."""
    from ..model.pose import pose_to_dict

    d = pose_to_dict(rig, rec.pose)
    return json.dumps({"frame": int(rec.frame), **d, "quality": rec.quality()}, separators=(",", ":"))


class PosesWriter:
    """Frame records to ``poses.jsonl``, one line each, flushed at once; the file is created with
    the first record and put in place by :meth:`close` (see the module doc)."""

    def __init__(self, path, rig):
        from ..io.atomic import check_output

        self.path = check_output(path, "file")
        self.rig = rig
        self._ctx = self._fh = None
        self.count = 0

    def write(self, rec: FrameRecord) -> None:
        from ..io.atomic import atomic_file

        if self._ctx is None:
            ctx = atomic_file(self.path)
            tmp = ctx.__enter__()
            try:
                self._fh = open(tmp, "w", encoding="utf-8")
            except BaseException as e:
                ctx.__exit__(type(e), e, e.__traceback__)
                raise
            self._ctx = ctx
        self._fh.write(record_line(self.rig, rec) + "\n")
        self._fh.flush()
        self.count += 1

    def close(self, stopped: str | None = None, reason: str = "") -> None:
        """Put the file in place; ``stopped`` ("interrupted", "error") ends it with a stop record."""
        if self._ctx is None:
            return
        ctx, self._ctx = self._ctx, None
        try:
            if stopped is not None:
                stop = {"stopped": stopped, "frames": self.count, "reason": reason}
                self._fh.write(json.dumps(stop, separators=(",", ":")) + "\n")
            self._fh.close()
        except BaseException as e:
            ctx.__exit__(type(e), e, e.__traceback__)
            raise
        ctx.__exit__(None, None, None)

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if kind is None:
            self.close()
        else:
            self.close("interrupted" if issubclass(kind, KeyboardInterrupt) else "error", str(exc))


def load_poses(path, rig) -> tuple:
    """Read ``poses.jsonl`` -> (frames (n,) int64, poses (n, d) float64, qualities: list of dict).

    Every line is checked like a pose file (:mod:`engine.model.pose`); blank lines are skipped.
    """
    from ..model.pose import pose_from_dict

    path = Path(path)
    if not path.is_file():
        raise PoseError(f"poses file {path} not found")
    frames, poses, quality = [], [], []
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        where = f"{path}:{n}"
        d = loads(line, PoseError, where)
        if isinstance(d, dict) and "stopped" in d and "frame" not in d:
            continue  # the stop record of a run cut short
        if not isinstance(d, dict) or not isinstance(d.get("frame"), int):
            raise PoseError(f'{where}: every line needs an integer "frame"')
        frames.append(d.pop("frame"))
        quality.append(d.pop("quality", {}))
        poses.append(pose_from_dict(d, rig, where))
    return np.array(frames, np.int64), np.array(poses).reshape(len(poses), rig.n_dofs), quality


def poses_rig(path, rig):
    """The rig that reads every DOF of ``poses.jsonl``: ``rig`` with its forearm
    (:func:`engine.model.forearm.with_forearm`) when a line names a DOF of the file's forearm that
    ``rig`` lacks (a ``track --forearm on`` run), else ``rig`` itself. Bad lines are left for
    :func:`load_poses` to refuse."""
    from ..model.forearm import with_forearm

    wanted = set(rig.optional_dofs) - set(rig.dof_names)
    if not wanted or not Path(path).is_file():
        return rig
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        try:
            d = json.loads(line) if line.strip() else {}
        except json.JSONDecodeError:
            return rig
        dofs = d.get("dofs") if isinstance(d, dict) else None
        if isinstance(dofs, dict) and wanted & set(dofs):
            return with_forearm(rig, True)
    return rig
