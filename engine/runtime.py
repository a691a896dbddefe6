"""How the engine's parallel kernels share the cores: numba's threading layer and its wait policy.

:func:`configure` runs when this module is imported, which ``engine/__init__.py`` does first:
no numba or numpy import, only environment defaults that a value already set overrides, in
effect because numba starts its threads later, at the first parallel kernel (and, for OpenBLAS,
when numpy is first imported after the engine, as on the command line).
:func:`configure_numba` sets the chunk size, which numba keeps per launching thread: the command
line, the tracker (:class:`~engine.tracking.sequence.SequenceJob`) and the add-on's jobs call it;
a host that runs kernels from threads of its own (a threaded Dask worker) calls it in each.

- **Wait policy: passive.** numba's OpenMP layer (the one it picks outside Blender: TBB is not in
  the pinned numba 0.68.1 wheel's environment, ``python -m numba -s`` says omp and workqueue
  are available) lets GNU OpenMP spin-wait at every barrier by default. Beside busy processes a
  spinning thread burns the time slice its partner needs: in the three runs of ``python -m
  engine bench load`` that interleave their rounds (a shared machine, load average 13-26) the
  loaded 2-thread carve took 2.7-3.4x its loaded single-thread time with the default policy and
  0.7-1.0x with ``OMP_WAIT_POLICY=PASSIVE`` (fit 1.2-1.4x against 0.8-1.05x). "Quiet" (on
  this shared machine) the passive 2-thread kernels were faster too.
- **Layer: numba's default order** (tbb, omp, workqueue). Inside Blender it is TBB (Blender's
  bundled library; TBB workers sleep when idle). workqueue also waits passively but is not
  thread-safe (two threads launching kernels abort the process), which a threaded host (the
  add-on's loading thread, a threaded Dask worker) cannot rule out, so it is never forced.
- **Chunk size: 16 iterations** (``numba.set_parallel_chunksize``; 0 would be numba's static
  split, one block per thread). A thread that loses its core then holds up the others by at most
  one small chunk. In each of those three runs, 16 beat 0 on every kernel under load: loaded
  2-thread time over loaded 1-thread time, carve 0.69-0.81 against 1.01-1.03, fit 0.78-0.89
  against 0.79-1.05, raster 0.56-0.75 against 0.71-0.79. The results do not change (each
  iteration writes its own output; tests/engine/test_runtime.py, and the thread-count tests run
  under it).
- **BLAS: one thread, always** (:func:`limit_blas`). numpy's linear algebra here is small
  (4x4 inverses, 31x31 solves, 3x3 eigenvectors, the slack stage's normal equations); OpenBLAS's
  own pool of spinning threads only competes with numba's. Measured at load average 18: a 31x31
  ``np.linalg.solve`` took 11.9 ms with OpenBLAS's 2 threads and 27 us with one; a 4x4 inverse
  22 us and 9 us. It is also a matter of **determinism**: a threaded product sums in another
  order, and the poses of six tracked frames differed in their last bits between
  ``OPENBLAS_NUM_THREADS=1`` and ``2`` (tests/engine/test_blas_threads.py). So unlike the
  defaults above this one is not the user's to change: ``OPENBLAS_NUM_THREADS`` is set to 1
  (read when numpy loads), and when numpy is already loaded (inside Blender, or a script that
  imports numpy first) its BLAS is set to one thread at run time through threadpoolctl, for the
  whole process: the host's own numpy products run on one thread after the engine is imported.
- **Threads: twice the cores** (``NUMBA_NUM_THREADS``, :data:`THREADS_PER_CORE`; the user's
  value, or the add-on's preference, wins). Beside busy processes a thread that loses its core
  holds up only its own chunks while the other threads take the rest, so more threads than cores
  win under load (issue 15, ``bench load`` with 1, 2 and 4 threads, one run at load average
  15-18, chunk 16: loaded 4-thread carve / fit / raster 0.98 / 0.99 / 0.75 the loaded 1-thread
  time, 2 threads 1.28 / 0.91 / 0.94; quiet about the same; session 7, one run at load average
  36-45: 4 threads 1.03 / 0.84 / 0.48, 2 threads 1.36 / 0.83 / 0.92). Results do not depend on the count
  (tests/engine/tracking/test_track_threads.py; tests/engine/test_runtime.py checks the pool).
  numba reads the variable when it is imported and again at every compile, and refuses a value
  that changed after its pool started ("Cannot set NUMBA_NUM_THREADS to a different value once
  the threads have been launched": a default set here unconditionally broke 40 tests in one
  pytest process, issue 15). So :func:`configure` sets it only while numba is not imported yet:
  on the command line (``python -m engine`` imports the engine first), in the tests
  (``tests/conftest.py`` calls it before any test module imports numba) and wherever the engine
  is imported before numba. A host that imported numba first keeps numba's own default (all
  cores), as before.
"""

from __future__ import annotations

import os
import sys

#: OpenMP's wait policy (read by GNU and LLVM OpenMP when numba loads its OpenMP layer).
WAIT_POLICY = "PASSIVE"
#: numpy's BLAS thread count (OpenBLAS in the pinned wheel), forced (see :func:`limit_blas`).
BLAS_THREADS = "1"
#: Iterations per chunk of a parallel loop (``numba.set_parallel_chunksize``).
CHUNKSIZE = 16
#: numba's pool, per core (``NUMBA_NUM_THREADS`` default; see the module doc).
THREADS_PER_CORE = 2


def configure() -> dict:
    """Set the environment defaults above (a value already set wins); returns what is in effect.

    Effective only before numba launches its threads (its first parallel kernel): the engine
    calls it on import, so only code that ran a kernel before importing the engine escapes it.
    ``NUMBA_NUM_THREADS`` is set only while numba is not imported (see the module doc); the
    returned dict has it only when it is set.
    """
    os.environ.setdefault("OMP_WAIT_POLICY", WAIT_POLICY)
    if "numba" not in sys.modules:
        os.environ.setdefault("NUMBA_NUM_THREADS", str(THREADS_PER_CORE * (os.cpu_count() or 1)))
    limit_blas()
    keys = ("OMP_WAIT_POLICY", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")
    return {k: os.environ[k] for k in keys if k in os.environ}


def limit_blas() -> list:
    """Run numpy's BLAS on :data:`BLAS_THREADS` threads from now on, whatever the environment said
    (see the module doc: the results depend on it). Sets the variables a BLAS reads when it loads;
    if numpy is loaded already, sets its library's count at run time (threadpoolctl). Returns the
    thread counts in effect of the BLAS libraries loaded now (empty before numpy loads)."""
    for var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = BLAS_THREADS
    if "numpy" not in sys.modules:
        return []
    import threadpoolctl

    blas = threadpoolctl.ThreadpoolController().select(user_api="blas")  # the loaded libraries, found once
    blas.limit(limits=int(BLAS_THREADS))
    return [lib.num_threads for lib in blas.lib_controllers]  # read back from each library


configure()


def configure_numba(chunksize: int = CHUNKSIZE) -> int:
    """Set numba's parallel chunk size for kernels launched from the calling thread (imports
    numba); returns the size in effect."""
    import numba

    numba.set_parallel_chunksize(int(chunksize))
    return numba.get_parallel_chunksize()
