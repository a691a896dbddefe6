"""engine.runtime: importing the engine makes OpenMP wait passively unless the user chose a
policy, before numba starts its threads; the policy changes no result (the thread-count tests
run under it: tests/engine/tracking/test_track_threads.py). numpy's BLAS runs on one thread
whatever the environment or the import order (results depend on it: test_blas_threads.py)."""

import os
import subprocess
import sys

from tests.helpers import ROOT

CODE = "import os, engine; print(os.environ.get('OMP_WAIT_POLICY'), os.environ.get('OPENBLAS_NUM_THREADS'))"
DEFAULTS = ("OMP_WAIT_POLICY", "OPENBLAS_NUM_THREADS")
#: Thread-count variables the subprocesses must not inherit: importing dask's distributed (the
#: ``takes`` tests, earlier in the same run) sets OMP_NUM_THREADS, MKL_NUM_THREADS and
#: OPENBLAS_NUM_THREADS to 1 in this process (its nanny's pre-spawn environment).
INHERITED = DEFAULTS + ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "GOTO_NUM_THREADS", "NUMBA_NUM_THREADS")


def _policy(env):
    env = {**{k: v for k, v in os.environ.items() if k not in INHERITED}, **env}
    out = subprocess.run([sys.executable, "-c", CODE], cwd=ROOT, env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_importing_the_engine_sets_a_passive_wait_policy_and_one_blas_thread():
    assert _policy({}) == "PASSIVE 1"
    # the user's wait policy wins; the BLAS thread count is not the user's (results depend on it)
    assert _policy({"OMP_WAIT_POLICY": "ACTIVE", "OPENBLAS_NUM_THREADS": "2"}) == "ACTIVE 1"


BLAS_THREADS = """
import ctypes, glob, os
{first}
import numpy
libs = glob.glob(os.path.join(os.path.dirname(numpy.__file__), "..", "numpy.libs", "*openblas*"))
blas = ctypes.CDLL(libs[0])
for name in ("openblas_get_num_threads64_", "openblas_get_num_threads"):
    if hasattr(blas, name):
        print(getattr(blas, name)())
        break
"""


def _blas_threads(first, env=None):
    env = {**{k: v for k, v in os.environ.items() if k not in INHERITED}, **(env or {})}
    code = BLAS_THREADS.format(first=first)
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return int(out.stdout)


def test_numpy_loaded_after_the_engine_runs_one_blas_thread():
    assert _blas_threads("import engine") == 1
    assert _blas_threads("") == min(2, os.cpu_count())  # numpy alone: OpenBLAS's own pool
    assert _blas_threads("import engine", {"OPENBLAS_NUM_THREADS": "2"}) == 1


def test_numpy_loaded_before_the_engine_is_set_to_one_blas_thread_at_run_time():
    # as inside Blender, whose numpy is loaded before the add-on imports the engine
    assert _blas_threads("import numpy\nimport engine") == 1
    assert _blas_threads("import numpy\nimport engine", {"OPENBLAS_NUM_THREADS": "2"}) == 1
    assert _blas_threads("import numpy", {"OPENBLAS_NUM_THREADS": "2"}) == min(2, os.cpu_count())


def test_the_policy_is_in_effect_before_numba_launches_threads():
    code = (
        "import engine, numba, numpy as np\n"
        "from engine.voxels.contain import contains_parallel\n"
        "occ = np.ones((4, 4, 4), np.uint8); out = np.zeros(64, bool)\n"
        "contains_parallel(np.random.default_rng(0).random((64, 3)) * 8, np.zeros(3), 2.0, occ, out)\n"
        "import os; print(numba.threading_layer(), os.environ['OMP_WAIT_POLICY'])"
    )
    env = {k: v for k, v in os.environ.items() if k not in INHERITED}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    layer, policy = out.stdout.split()
    assert layer in ("omp", "tbb", "workqueue") and policy == "PASSIVE"


def test_the_chunk_size_changes_no_result():
    import numba
    import numpy as np

    from engine.bench.carve import hand_scene
    from engine.model.rig import load_rig
    from engine.runtime import CHUNKSIZE, configure_numba
    from engine.solvers import fit
    from engine.voxels.carve import carve

    rig = load_rig()
    cams, masks, _ = hand_scene(4, (160, 120))
    out = {}
    before = numba.get_parallel_chunksize()
    try:
        for chunk in (0, 1, CHUNKSIZE):
            assert configure_numba(chunk) == chunk
            hull = carve(masks, cams, level=7)
            res = fit(hull, rig, masks=masks, cameras=cams, max_iter=15)
            out[chunk] = (hull.ijk, hull.node_state, res.pose)
    finally:
        numba.set_parallel_chunksize(before)
    for chunk in (1, CHUNKSIZE):
        for a, b in zip(out[0], out[chunk]):
            assert np.array_equal(a, b)


POOL = """
{first}
import numba, numpy as np
from engine.voxels.contain import contains_parallel
occ = np.ones((4, 4, 4), np.uint8); out = np.zeros(64, bool)
contains_parallel(np.random.default_rng(0).random((64, 3)) * 8, np.zeros(3), 2.0, occ, out)
numba.njit(lambda x: x + 1)(1)  # a compile after the pool started re-reads NUMBA_NUM_THREADS
print(numba.config.NUMBA_NUM_THREADS, numba.get_num_threads(), int(out.sum()))
"""


def _pool(first, env=None):
    env = {**{k: v for k, v in os.environ.items() if k not in INHERITED}, **(env or {})}
    code = POOL.format(first=first)
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return tuple(map(int, out.stdout.split()))


def test_the_engine_sizes_numba_pool_only_before_numba_is_imported():
    from engine.runtime import THREADS_PER_CORE

    cores = os.cpu_count()
    inside = 64  # every point of the 8 mm cube lies in the all-full grid
    assert _pool("import engine") == (THREADS_PER_CORE * cores, THREADS_PER_CORE * cores, inside)
    # numba first: its own default stays, and compiling later does not fail over a changed value
    assert _pool("import numba\nimport engine") == (cores, cores, inside)
    assert _pool("import engine", {"NUMBA_NUM_THREADS": "1"}) == (1, 1, inside)  # the user's wins
