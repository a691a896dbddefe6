"""One chunk of a take, tracked where it runs (a Dask worker or this process): :func:`run_chunk`.

A chunk is a :class:`engine.tracking.sequence.SequenceJob` over a sub-range of the take's frames,
starting from the rest pose (the LM's global search) unless its :class:`~.plan.ChunkSpec` gives an
``init`` (a bridge of :mod:`.seams`). It reads its masks from the paths of its spec and returns
the frame records (without the solvers' result objects) and what the benchmark's model needs: the
seconds it took and the bytes of mask files it read. The result depends only on the spec: the
tracker is bit-identical whatever the thread count (``tests/engine/tracking/test_track_threads.py``).

Threads: a worker process runs one chunk at a time (a process-wide lock: numba's ``workqueue``
threading layer may not be entered from two threads at once, and two chunks in one process would
share its cores anyway), with the numba thread count the spec's ``threads`` gives its host (the
host's cores shared among the host's worker processes, :func:`engine.batch.cluster.threads_plan`),
so that workers do not oversubscribe the cores. Without an entry for the host it uses 1.
"""

from __future__ import annotations

import os
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

#: One chunk at a time per process (module doc).
_LOCK = threading.Lock()


@dataclass
class ChunkResult:
    """What a chunk sends back: a few hundred bytes per frame.

    Attributes
    ----------
    take, index, kind : str, int, str
        As in the spec.
    frames : tuple of int
        The frames tracked, in order (a bridge may stop early: ``stopped_at``).
    records : list of FrameRecord
        One per frame tracked, ``fit`` dropped.
    seconds : float
        Wall time of the tracking (masks read, carved, fitted).
    mask_bytes : int
        Bytes of mask files read.
    pid, host : int, str
        The process that ran it (for the run report; never in the outputs).
    threads : int
        numba threads it ran with.
    stopped_at : int or None
        A bridge's first frame that agreed with its ``until`` pose.
    """

    take: str
    index: int
    kind: str
    frames: tuple
    records: list = field(default_factory=list)
    seconds: float = 0.0
    mask_bytes: int = 0
    pid: int = 0
    host: str = ""
    threads: int = 1
    stopped_at: int | None = None

    @property
    def poses(self) -> np.ndarray:
        """(n, d) float64: the raw estimate of every frame tracked."""
        return np.array([r.raw_pose for r in self.records])


def host_threads(threads) -> int:
    """numba threads for this process from ``threads`` (``((host, n), ...)``); 1 if the host is
    not listed, never more than numba's pool."""
    import numba

    n = dict(threads).get(socket.gethostname(), 1)
    return max(1, min(int(n), numba.config.NUMBA_NUM_THREADS))


def run_chunk(spec, hook=None) -> ChunkResult:
    """Track the chunk ``spec`` (:class:`~.plan.ChunkSpec`) -> :class:`ChunkResult`.

    ``hook(spec)``, when given, is called first, inside the lock (monitoring; the tests use it to
    hold a chunk while they kill its worker). Errors in the input (HandHullError) propagate: the
    take fails, the others go on (:mod:`.run`).
    """
    with _LOCK:
        if hook is not None:
            hook(spec)
        return _track(spec)


def _track(spec) -> ChunkResult:
    import numba

    from ..cameras.camera import load_cameras
    from ..capture.masks import load_masks
    from ..model.rig import load_rig
    from ..tracking.sequence import SequenceJob
    from .seams import agrees

    threads = host_threads(spec.threads) if spec.threads else numba.get_num_threads()
    numba.set_num_threads(threads)  # thread-local in numba: this task's thread
    cams = load_cameras(spec.cameras)
    rig = load_rig(spec.rig, side=spec.side, hand_length_mm=spec.hand_length, forearm=spec.forearm == "on")
    out = ChunkResult(spec.take, spec.index, spec.kind, tuple(spec.frames), pid=os.getpid())
    out.host, out.threads = socket.gethostname(), threads
    names = [c.name for c in cams]

    def read(frame):
        out.mask_bytes += sum(os.path.getsize(os.path.join(spec.masks, n, f"{frame:06d}.png")) for n in names)
        return load_masks(spec.masks, cams, frame=frame)

    until = {} if spec.until is None else {int(f): np.asarray(q) for f, q in spec.until}

    def on_record(rec):
        if rec.frame in until and agrees(rec.raw_pose, until[rec.frame]):
            out.stopped_at = rec.frame
            job.cancel()

    t0 = time.perf_counter()
    job = SequenceJob(
        rig,
        cams,
        read,
        spec.frames,
        level=spec.level,
        partial=spec.partial,
        solver=spec.solver,
        solver_options=dict(spec.options),
        init=None if spec.init is None else np.asarray(spec.init, dtype=np.float64),
        on_record=on_record,
        # every fit converges from where it starts, not the tracker's short schedule from the
        # constant-velocity prediction: the seams (.seams) join chunks where two estimates of one
        # frame agree within SEAM_TOL, and the short schedule leaves 1-2 deg of the path in the
        # estimate (measured on tests/engine/batch/test_takes_lm.py's take: chunks 1.0-1.7 deg
        # apart over the whole overlap, so no seam and a bridge that never met the later chunk)
        predict="none",
    )
    while job.step():
        pass
    out.seconds = time.perf_counter() - t0
    records = job.result().records
    for rec in records:
        rec.fit = None  # the solver's own result: large, and not part of the outputs
    if spec.init is not None and records:
        records[0].init = "previous"  # a bridge starts from the frame before it
    out.records = records
    out.frames = tuple(r.frame for r in records)
    return out
