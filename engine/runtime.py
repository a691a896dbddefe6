"""How the engine's parallel kernels share the cores: numba's threading layer and its wait policy.

Chosen once per process, before numba starts its threads; :func:`configure` runs when the
engine package is imported (``engine/__init__.py``: no numba import, only environment defaults
that a value already set overrides).

- **Wait policy: passive.** numba's OpenMP layer (the one it picks outside Blender: TBB is not in
  the pinned numba 0.68.1 wheel's environment, ``python -m numba -s`` says omp and workqueue
  are available) lets GNU OpenMP spin-wait at every barrier by default. Beside busy processes a
  spinning thread burns the time slice its partner needs: in four runs of ``python -m engine
  bench load`` (a shared machine, load average 12-19) the loaded 2-thread carve took 2.8-5.2x
  its loaded single-thread time (fit 1.3-1.8x) with the default policy, 0.3-1.4x (fit
  0.85-1.05x) with ``OMP_WAIT_POLICY=PASSIVE``. Quiet, passive cost nothing measurable.
- **Layer: numba's default order** (tbb, omp, workqueue). Inside Blender it is TBB (Blender's
  bundled library; TBB workers sleep when idle). workqueue also waits passively but is not
  thread-safe (two threads launching kernels abort the process), which a threaded host (the
  add-on's loading thread, a threaded Dask worker) cannot rule out, so it is never forced.
- **Chunk size: numba's static split** (``numba.set_parallel_chunksize(0)``). Chunks of 16
  iterations handed out dynamically showed no consistent gain in the same benchmark.
- **Threads: all cores** (numba's default; ``NUMBA_NUM_THREADS`` or the add-on's preference
  lower it). Results do not depend on the count (tests/engine/tracking/test_track_threads.py).
"""

from __future__ import annotations

import os

#: OpenMP's wait policy (read by GNU and LLVM OpenMP when numba loads its OpenMP layer).
WAIT_POLICY = "PASSIVE"


def configure() -> dict:
    """Set the environment defaults above (a value already set wins); returns what is in effect.

    Effective only before numba launches its threads (its first parallel kernel): the engine
    calls it on import, so only code that ran a kernel before importing the engine escapes it.
    """
    os.environ.setdefault("OMP_WAIT_POLICY", WAIT_POLICY)
    return {"OMP_WAIT_POLICY": os.environ["OMP_WAIT_POLICY"]}
