"""``bench load``'s parts (timings are the benchmark's, never asserted here): the busy processes
really run and are really stopped, and one round of the measurement covers every kernel, state
and thread count."""

import numpy as np

from engine.bench.load import KERNELS, THREADS, measure, start_busy, stop_busy


def test_busy_processes_run_until_stopped():
    procs = start_busy(2)
    try:
        assert all(p.poll() is None for p in procs)
    finally:
        stop_busy(procs)
    assert all(p.returncode is not None for p in procs)


def test_one_round_times_every_cell():
    res = measure(rounds=1, chunks=(0, 16), busy=1)
    assert res["layer"] in ("omp", "tbb", "workqueue") and res["busy"] == 1
    assert set(res["times"]) == {0, 16}
    for per_chunk in res["times"].values():
        assert set(per_chunk) == set(KERNELS)
        for states in per_chunk.values():
            assert set(states) == {"quiet", "loaded"}
            for per_thread in states.values():
                assert set(per_thread) == set(THREADS)
                assert all(np.isfinite(v) and v > 0 for v in per_thread.values())
