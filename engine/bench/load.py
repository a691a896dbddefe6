"""Benchmark of the kernels under load (``python -m engine bench load``; not a test: it prints a table).

Each kernel of the pipeline is timed quiet and beside one busy-loop process per core (``python
-c "while True: pass"``: what a render or a batch of jobs does to the cores), at 1 and at 2
numba threads:

- ``carve``: the benchmark hand of :mod:`engine.bench.carve` (8 views, 640x480), octree level 8;
- ``fit``: the LM fit of that hull and its silhouettes from the truth moved by a few degrees (a
  tracking frame), 20 iterations;
- ``raster``: the simulator's rasteriser, the same 8 masks.

Every threading set-up (:data:`SETUPS`: the layer and its wait policy; the engine's own,
:mod:`engine.runtime`'s, is the passive OpenMP row at chunk size 16) runs in its own process
(numba picks its layer once, OpenMP reads its wait policy once), which starts and stops the busy
processes itself. Within it, rounds interleave quiet and loaded, 1 and 2 threads and the parallel
chunk sizes (0: numba's static split, and :data:`CHUNK`), so that whatever else loads the machine
falls on every cell alike. Times are medians over the rounds in ms; ``ratio`` is the loaded
time over the same set-up's quiet single-thread time (the issue's target: 1.3 or less),
``vs 1t`` the loaded time over the loaded single-thread time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np

from .common import print_table

KERNELS = ("carve", "fit", "raster")
#: (name, environment, parallel chunk size; 0 = numba's static split, one chunk per thread)
#: (name, environment of the set-up's process; None removes a variable)
SETUPS = (
    ("omp spin", {"NUMBA_THREADING_LAYER": "omp", "OMP_WAIT_POLICY": "SPIN"}),
    ("engine: omp passive", {"NUMBA_THREADING_LAYER": "omp", "OMP_WAIT_POLICY": None}),
    ("workqueue", {"NUMBA_THREADING_LAYER": "workqueue", "OMP_WAIT_POLICY": None}),
)
#: The chunked rows' parallel chunk size (iterations per chunk; 0 rows: numba's static split).
CHUNK = 16
THREADS = (1, 2, 4)  # 4: twice the cores here (engine.runtime oversubscribes when the cores are shared)
BUSY = "while True: pass"


def workloads() -> dict:
    """``{kernel: fn()}`` on the benchmark scene (each call runs the kernel once)."""
    from ..model.rig import load_rig
    from ..solvers import fit
    from ..synth.raster import rasterize
    from ..voxels.carve import carve
    from .carve import hand_scene

    rig = load_rig()
    cams, masks, verts = hand_scene(8, (640, 480))
    q = rig.zero_pose()
    for name in rig.dof_names:
        if name.endswith(".flex") and ".cm." not in name:
            q[rig.dof_index(name)] = 20.0
    start = q + np.where(np.arange(rig.n_dofs) >= 6, 3.0, 0.0)
    start = np.clip(start, rig.dof_min, rig.dof_max)
    hull = carve(masks, cams, level=8)
    from ..model.surface import build_surface

    faces = build_surface(rig).faces
    return {
        "carve": lambda: carve(masks, cams, level=8),
        "fit": lambda: fit(hull, rig, init=start, masks=masks, cameras=cams, max_iter=20),
        "raster": lambda: rasterize(verts, faces, cams),
    }


def start_busy(n: int) -> list:
    """``n`` busy-loop processes (stop them with :func:`stop_busy`)."""
    return [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(n)]


def stop_busy(procs) -> None:
    for p in procs:
        p.kill()
    for p in procs:
        p.wait()


def measure(rounds: int = 7, chunks=(0, CHUNK), busy: int | None = None) -> dict:
    """In this process: ``{"layer", "busy", "times": {chunk: {kernel: {"quiet"|"loaded": {threads: ms}}}}}``.

    ``rounds`` rounds, each timing every kernel once per chunk size and thread count quiet, then
    again beside the busy processes (started and stopped in each round), so that whatever else
    loads the machine meanwhile falls on every cell alike; the medians over the rounds are
    reported. ``chunks``: parallel chunk sizes (``numba.set_parallel_chunksize``; 0 = static).
    """
    import numba

    work = workloads()
    for fn in work.values():
        fn()  # compile / load and warm
    busy = os.cpu_count() if busy is None else busy
    states = ("quiet", "loaded")
    samples = {c: {k: {s: {t: [] for t in THREADS} for s in states} for k in work} for c in chunks}
    before = numba.get_parallel_chunksize()
    try:
        for _ in range(rounds):
            for state in states:
                procs = start_busy(busy) if state == "loaded" else []
                try:
                    time.sleep(0.2 if procs else 0.0)
                    for chunk in chunks:
                        numba.set_parallel_chunksize(chunk)
                        for threads in THREADS:
                            numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
                            for name, fn in work.items():
                                t0 = time.perf_counter()
                                fn()
                                samples[chunk][name][state][threads].append(
                                    1000.0 * (time.perf_counter() - t0)
                                )
                finally:
                    stop_busy(procs)
    finally:
        numba.set_parallel_chunksize(before)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    med = {
        c: {
            k: {s: {t: float(np.median(v)) for t, v in per.items()} for s, per in st.items()}
            for k, st in ks.items()
        }
        for c, ks in samples.items()
    }
    return {"layer": numba.threading_layer(), "busy": busy, "times": med}


CHILD = """
import json, os, sys
spin = os.environ.get("HANDHULL_OMP_DEFAULT")  # OpenMP's own default, not engine.runtime's
if spin:
    os.environ["OMP_WAIT_POLICY"] = "set"  # so that importing the engine leaves it alone
from engine.bench.load import measure
if spin:
    del os.environ["OMP_WAIT_POLICY"]  # before numba loads OpenMP (its first parallel kernel)
print("RESULT " + json.dumps(measure(int(sys.argv[1]), tuple(json.loads(sys.argv[2])))))
"""


def run_bench_load(setups=SETUPS, rounds: int = 7, chunks=(0, CHUNK)) -> list:
    """One row per (set-up, chunk size, kernel, threads); each set-up measured in its own process."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    rows = []
    for name, env in setups:
        child_env = {**os.environ, "PYTHONPATH": root, "NUMBA_NUM_THREADS": str(max(THREADS)), **env}
        # None: unset, so that the engine's own default (engine.runtime) applies; "SPIN": GNU
        # OpenMP's default, which the engine overrides (an unset policy spins before sleeping)
        child_env = {k: v for k, v in child_env.items() if v is not None}
        if child_env.get("OMP_WAIT_POLICY") == "SPIN":
            child_env.pop("OMP_WAIT_POLICY")
            child_env["HANDHULL_OMP_DEFAULT"] = "1"
        out = subprocess.run(
            [sys.executable, "-c", CHILD, str(rounds), json.dumps(list(chunks))],
            env=child_env,
            capture_output=True,
            text=True,
            cwd=root,
        )
        if out.returncode != 0:
            raise RuntimeError(f"bench load, set-up {name}: {out.stderr.strip().splitlines()[-1:]}")
        res = json.loads(out.stdout.split("RESULT ")[-1])
        for chunk, kernels in res["times"].items():
            for kernel, t in kernels.items():
                one = t["quiet"]["1"]
                for threads in map(str, THREADS):
                    loaded = t["loaded"][threads]
                    rows.append(
                        {
                            "setup": f"{name} ({res['layer']})",
                            "chunk": chunk,
                            "kernel": kernel,
                            "threads": threads,
                            "quiet ms": f"{t['quiet'][threads]:.1f}",
                            "loaded ms": f"{loaded:.1f}",
                            "ratio": f"{loaded / one:.2f}",
                            "vs 1t": f"{loaded / t['loaded']['1']:.2f}",
                        }
                    )
    return rows


COLUMNS = ["setup", "chunk", "kernel", "threads", "quiet ms", "loaded ms", "ratio", "vs 1t"]


def print_bench_load(rounds: int = 7) -> None:
    print(
        f"kernels quiet and beside {os.cpu_count()} busy processes (one per core); medians of {rounds} rounds"
    )
    print_table(run_bench_load(rounds=rounds), COLUMNS)
