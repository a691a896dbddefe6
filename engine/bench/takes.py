"""Benchmark of ``python -m engine takes`` (``python -m engine bench takes``; not a test: a table).

The scene: 2 takes of 60 frames (the two halves of the 120-frame test motion), 8 "sphere" cameras
at 640 x 480, level 8, the LM; chunks of 18 frames sharing 6 (4 chunks a take: more tasks than
workers). The masks are written to PNG files first (a worker reads its chunk's masks, as on a
cluster). Rows: the chunks one after the other in this process without Dask (numba with every
core), then an in-process ``LocalCluster`` of 1 and of 2 worker processes (each with its share of
the cores, :func:`engine.batch.cluster.threads_plan`). Every row's outputs are compared with the
first row's: the takes must be identical (``identical``). Reported: wall time, frames per second
(output frames), the speed-up over 1 worker, each chunk's median tracking time, and per chunk the
bytes a worker reads (mask files) and sends back (the pickled result), the inputs of the README's
model of N machines (:func:`model_rows`).
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

WORKERS = (1, 2)
N_FRAMES, CHUNK, OVERLAP, LEVEL = 60, 18, 6, 8
LAYOUT = ("sphere", 8, 500.0, 640, 480)
#: The studio session of the issue: 50 takes of 2 minutes at 30 fps.
SESSION_TAKES, SESSION_FRAMES = 50, 3600


def _scene(root: Path) -> list:
    from ..batch.plan import load_batch
    from ..cameras.camera import make_layout, save_cameras
    from ..model.rig import load_rig
    from ..synth.motion import motion, render_sequence

    rig = load_rig()
    cams = make_layout(*LAYOUT)
    save_cameras(root / "cameras.json", cams)
    q = motion(rig, 2 * N_FRAMES)
    takes = []
    for i, name in enumerate(("first", "second")):
        render_sequence(rig, q[i * N_FRAMES : (i + 1) * N_FRAMES], cams, root / name)
        takes.append({"name": name, "masks": name, "frames": f"1-{N_FRAMES}"})
    batch = {"defaults": {"cameras": "cameras.json", "forearm": "off"}, "takes": takes}
    (root / "batch.json").write_text(json.dumps(batch), encoding="utf-8")
    return load_batch(root / "batch.json")


def _outputs(out: Path, takes) -> list:
    got = []
    for t in takes:
        lines = []
        for line in (out / t.name / "poses.jsonl").read_text(encoding="utf-8").splitlines():
            d = json.loads(line)
            d["quality"].pop("time_ms")
            lines.append(d)
        got.append((lines, (out / t.name / "quality.json").read_text(encoding="utf-8")))
    return got


def _row(mode, workers, report, reference, got, base_fps) -> dict:
    chunks = [c for t in report["takes"] for c in t["chunks"] if c["kind"] == "chunk"]
    fps = report["frames_per_s"] or 0.0
    threads = sorted({c["threads"] for c in chunks})
    return {
        "mode": mode,
        "workers": workers,
        "threads": "/".join(map(str, threads)),
        "wall s": f"{report['elapsed_s']:.1f}",
        "fps": f"{fps:.1f}",
        "speed-up": "" if base_fps is None else f"{fps / base_fps:.2f}",
        "chunk s": f"{np.median([c['seconds'] for c in chunks]):.2f}",
        "masks KB": f"{np.median([c['mask_bytes'] for c in chunks]) / 1e3:.0f}",
        "result KB": f"{np.median([c['result_bytes'] for c in chunks]) / 1e3:.1f}",
        "bridges": sum(t.get("bridged", 0) for t in report["takes"]),
        "identical": "" if reference is None else ("yes" if got == reference else "NO"),
        "_chunk_s": float(np.median([c["seconds"] for c in chunks])),
        "_first_s": float(np.median([c["first_frame_s"] for c in chunks])),
        "_frame_s": float(np.median([c["frame_s"] for c in chunks])),
        # per frame tracked, for the model
        "_masks": sum(c["mask_bytes"] for c in chunks) / sum(c["frames"] for c in chunks),
        "_result": sum(c["result_bytes"] for c in chunks) / sum(c["frames"] for c in chunks),
    }


def run_bench_takes(workers=WORKERS) -> list:
    """Run the scene in this process and on LocalClusters of ``workers`` processes; one dict each."""
    from ..batch.cluster import DaskRunner, InProcess, close_client, open_client
    from ..batch.run import Settings, run_batch

    settings = Settings(level=LEVEL, chunk=CHUNK, overlap=OVERLAP)
    root = Path(tempfile.mkdtemp(prefix="handhull-bench-takes."))
    rows = []
    try:
        takes = _scene(root)
        report = run_batch(takes, root / "seq", InProcess(), settings)
        reference = _outputs(root / "seq", takes)
        rows.append(_row("in-process", 0, report, None, reference, None))
        base = None
        for n in workers:
            client, cluster = open_client(workers=n)
            try:
                t0 = time.perf_counter()
                report = run_batch(takes, root / f"w{n}", DaskRunner(client), settings)
                report["elapsed_s"] = time.perf_counter() - t0
            finally:
                close_client(client, cluster)
            row = _row("LocalCluster", n, report, reference, _outputs(root / f"w{n}", takes), base)
            base = base or report["frames_per_s"]
            if row["speed-up"] == "":
                row["speed-up"] = "1.00"
            rows.append(row)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return rows


def model_rows(first_s, frame_s, mask_bytes, result_bytes, machines=(1, 4, 16, 64), cores=2, mb_s=100.0):
    """The README's model: the studio session (:data:`SESSION_TAKES` takes of :data:`SESSION_FRAMES`
    frames) in the command's default chunks (:data:`engine.batch.plan.CHUNK` sharing
    :data:`~engine.batch.plan.OVERLAP`) on N machines of ``cores`` cores, one worker process per
    core. A chunk costs ``first_s`` (its first frame: the global search) plus ``frame_s`` per other
    frame, both measured at one numba thread; it reads ``mask_bytes_per_frame`` and sends back
    ``result_bytes_per_frame`` per frame; the storage serves ``mb_s`` MB/s to all machines."""
    from ..batch.plan import CHUNK as C
    from ..batch.plan import OVERLAP as O
    from ..batch.plan import chunk_bounds

    bounds = chunk_bounds(SESSION_FRAMES, C, O)
    n_chunks = SESSION_TAKES * len(bounds)
    length = float(np.mean([b - a for a, b in bounds]))
    chunk_s = first_s + (length - 1) * frame_s
    rows = []
    for n in machines:
        workers = n * cores
        compute = -(-n_chunks // workers) * chunk_s  # rounds of chunks
        io = n_chunks * length * (mask_bytes + result_bytes) / (mb_s * 1e6)
        rows.append(
            {
                "machines": n,
                "workers": workers,
                "chunks": n_chunks,
                "chunk s": f"{chunk_s:.1f}",
                "compute h": f"{compute / 3600:.2f}",
                "storage h": f"{io / 3600:.3f}",
                "session h": f"{max(compute, io) / 3600:.2f}",
                "bound": "compute" if compute >= io else "storage",
            }
        )
    return rows


def print_table(rows) -> None:
    from .common import print_table as table

    cols = ["mode", "workers", "threads", "wall s", "fps", "speed-up", "chunk s", "masks KB", "result KB"]
    table(rows, cols + ["bridges", "identical"])
    one = max(rows, key=lambda r: r["workers"])  # one numba thread per worker
    masks, result = one["_masks"], one["_result"]
    print(
        f"\nmodel: {SESSION_TAKES} takes x {SESSION_FRAMES} frames in the default chunks; measured at "
        f"one thread: {one['_first_s']:.2f} s for a chunk's first frame (the search), "
        f"{1000 * one['_frame_s']:.0f} ms per other frame, {masks / 1e3:.1f} KB of masks read and "
        f"{result / 1e3:.2f} KB of result per frame; storage 100 MB/s"
    )
    model = model_rows(one["_first_s"], one["_frame_s"], masks, result)
    table(model, list(model[0]))
