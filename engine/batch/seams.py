"""Joining a take's chunks so that the seams do not jump: :func:`stitch`.

Two consecutive chunks A and B share ``overlap`` frames (:func:`engine.batch.plan.chunk_bounds`).
B started with the global search at the first of them, so its first frames may still be settling
(or, rarely, found the hand wrong); A has been tracking for a while. On the shared frames the
disagreement of a frame is the largest difference of any DOF between the two estimates
(:func:`disagreement`, degrees or mm), infinite where either looks lost. The seam is the shared
frame of least disagreement (the later one on a tie): A's records before it, B's from it on. Both
chunks fitted the same masks, so once B has settled the two estimates meet: measured on the test
motion (every second frame, 6 cameras at 160 x 120, level 6), chunks started at frames 20, 30 and
40 met one long run to 1e-4 after 1 to 7 frames (the one at 40 was 19-61 deg off before it
met it); one started at 10 stayed 0.1-1.2 apart over its 10 frames (it had a best frame at 0.09).
Switching where they agree within :data:`SEAM_TOL` moves the output by at most that much more
than the motion itself.

When no shared frame agrees within :data:`SEAM_TOL`, one of the chunks is somewhere else. Then a
*bridge* (a chunk of its own, run like the others, ``kind="bridge"``) tracks B's remaining frames
from A's estimate of the last shared frame, as one long ``track`` run would have, and stops at the
first frame where it agrees with B; from there B is kept. A bridge that never agrees replaces the
rest of B, and the next seam is taken against it. The output is then what a sequential run that
kept tracking from A gives, up to where it meets B.

Everything here is a function of the chunks' results in chunk order, never of the order in which
they finished, so the output is the same whatever the workers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Largest DOF difference (degrees or mm) at which two estimates of one frame are the same pose for
#: a seam: above what settled chunks differ by (module doc: 1e-4, or 0.1 where the objective is
#: flat at low resolution) and far below a wrong fit's (degrees to tens of degrees).
SEAM_TOL = 0.5


@dataclass
class Seam:
    """Where two chunks were joined: ``frame`` is the first frame taken from the later one
    (``None`` when a bridge never met it), ``disagreement`` the two estimates' largest DOF
    difference there (degrees or mm), ``bridge`` the frames tracked by a bridge (0: none)."""

    after: int
    frame: int | None
    disagreement: float
    bridge: int = 0

    def as_dict(self) -> dict:
        d = self.disagreement
        return {
            "after_chunk": self.after,
            "frame": self.frame,
            "disagreement": None if not math.isfinite(d) else round(d, 6),
            "bridge_frames": self.bridge,
        }


def disagreement(a, b) -> float:
    """Largest absolute difference of any DOF between poses ``a`` and ``b`` ((d,) float64)."""
    return float(np.max(np.abs(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))))


def agrees(a, b, tol: float = SEAM_TOL) -> bool:
    """The two poses are the same pose for a seam (:data:`SEAM_TOL`)."""
    return disagreement(a, b) <= tol


def choose_seam(a_records, b_records) -> tuple:
    """(frame, disagreement) of the best shared frame of two chunks' records (module doc);
    frame is None when none agrees within :data:`SEAM_TOL` (the disagreement is then the least)."""
    a = {r.frame: r for r in a_records}
    best, frame = math.inf, None
    for rec in b_records:
        other = a.get(rec.frame)
        if other is None:
            continue
        d = math.inf if (rec.lost or other.lost) else disagreement(other.raw_pose, rec.raw_pose)
        if d <= best:
            best, frame = d, rec.frame
    if frame is None:
        raise ValueError("chunks to stitch share no frame")
    return (frame if best <= SEAM_TOL else None), best


def stitch(chunks, bridge) -> tuple:
    """Join a take's chunks -> (records in frame order, list of :class:`Seam`).

    Parameters
    ----------
    chunks : list of ChunkResult
        Every chunk of the take (:mod:`engine.batch.chunk`), in any order; joined by ``index``.
    bridge : callable
        ``bridge(after, init, frames, until) -> ChunkResult``: runs a bridge (module doc) after chunk
        ``after`` from pose ``init`` ((d,) float64) over ``frames``, stopping where it agrees with
        ``until`` (``((frame, pose), ...)``). Called only for seams that need one, in order.
    """
    chunks = sorted(chunks, key=lambda c: c.index)
    out = list(chunks[0].records)
    cur = chunks[0].records
    seams = []
    for b in chunks[1:]:
        frame, d = choose_seam(cur, b.records)
        if frame is not None:
            out = [r for r in out if r.frame < frame] + [r for r in b.records if r.frame >= frame]
            seams.append(Seam(b.index - 1, frame, d))
            cur = b.records
            continue
        shared = {r.frame for r in cur}
        last = max(r.frame for r in b.records if r.frame in shared)
        start = next(r.raw_pose for r in cur if r.frame == last)
        rest = [r for r in b.records if r.frame > last]
        if not rest:  # B lies inside the overlap: A covers it
            seams.append(Seam(b.index - 1, None, d))
            continue
        until = tuple((r.frame, r.raw_pose) for r in rest)
        br = bridge(b.index - 1, start, tuple(r.frame for r in rest), until)
        out = [r for r in out if r.frame <= last]
        if br.stopped_at is None:
            out += br.records
            seams.append(Seam(b.index - 1, None, d, len(br.records)))
            cur = br.records
            continue
        stop = br.stopped_at
        out += [r for r in br.records if r.frame < stop] + [r for r in b.records if r.frame >= stop]
        meet = next(r.raw_pose for r in br.records if r.frame == stop)
        b_at = next(r.raw_pose for r in b.records if r.frame == stop)
        seams.append(Seam(b.index - 1, stop, disagreement(meet, b_at), len(br.records) - 1))
        cur = b.records
    return out, seams
