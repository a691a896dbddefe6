"""``python -m engine bench pipeline``: time and peak memory of ``engine run`` against the number
of frames (the issue's 60 against 240), on filmed footage (:mod:`engine.synth.footage`).

One footage of the longest length is filmed (the test motion, ``n_cameras`` cameras around the
hand, its board video and plates); each length then runs in a fresh Python process, so that its
peak resident memory (``VmHWM``) is its own: the whole run (calibration from the board video,
plate cut, tracking, report) of the first N frames, and the learned-background cut of the same
N frames alone (``silhouettes --method learn``: the cutter that used to hold every frame). Both
report the wall time and the peak of Python-visible allocations (``tracemalloc``, on for the
whole child: numpy arrays and OpenCV's returned images, not numba's or OpenCV's own buffers).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

#: The lengths of the issue, the footage's size and cameras, the octree level of the run.
LENGTHS, SIZE, CAMERAS, LEVEL = (60, 240), (320, 240), 4, 7


def film(out, n_frames, n_cameras=CAMERAS, size=SIZE) -> Path:
    """Film ``n_frames`` of the test motion into ``out`` (:func:`engine.synth.footage.write_footage`)
    and write its ``config.toml``."""
    from ..cameras.camera import make_layout
    from ..model.rig import load_rig
    from ..synth.footage import write_footage
    from ..synth.motion import motion

    rig = load_rig()
    cams = make_layout("sphere", n_cameras, 330.0, *size)
    write_footage(out, rig, motion(rig, n_frames), cams, seed=1)
    cfg = Path(out) / "config.toml"
    cfg.write_text(
        '[input]\nvideos = "videos"\nplates = "plates"\nboard_videos = "board"\nboard = "board.json"\n'
        '[calibration]\nworld_view = "000000"\n[tracking]\nprogress = false\n',
        encoding="utf-8",
    )
    return cfg


def child(kind, cfg, out, frames, level) -> dict:
    """One measurement in this process (``kind`` "run" or "learn") -> its row."""
    import resource
    import time
    import tracemalloc

    tracemalloc.start()
    t0 = time.perf_counter()
    row = {"kind": kind, "frames": frames}
    if kind == "run":
        from ..pipeline import read_config, resolve, run_pipeline

        values = resolve(read_config(cfg), {"out": out, "frames": f"0-{frames - 1}", "level": level})
        data = run_pipeline(values, command=["bench"], config=cfg, log=lambda msg: None)
        row["stages_s"] = {k: s.get("seconds") for k, s in data["stages"].items() if "seconds" in s}
        row["lost"] = data["stages"]["tracking"]["lost"]
    else:
        from ..capture.silhouettes import SilhouetteParams, cut_folder

        cut_folder(
            Path(cfg).parent / "videos", out, params=SilhouetteParams(method="learn"), frames=range(frames)
        )
    row["seconds"] = time.perf_counter() - t0
    row["traced_peak_mb"] = tracemalloc.get_traced_memory()[1] / 1e6
    row["max_rss_mb"] = _peak_rss_mb(resource)
    return row


def _peak_rss_mb(resource) -> float:
    """This process's peak resident memory, MB: Linux's VmHWM (``ru_maxrss`` survives fork and
    exec, so a child would report its parent's peak), else ``ru_maxrss``."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _spawn(kind, cfg, out, frames, level) -> dict:
    root = str(Path(__file__).resolve().parents[2])
    code = (
        "import json, sys; from engine.bench.pipeline import child; "
        f"print(json.dumps(child({kind!r}, {str(cfg)!r}, {str(out)!r}, {frames}, {level})))"
    )
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=root)
    if r.returncode != 0:
        raise RuntimeError(f"bench pipeline: the {kind} of {frames} frames failed:\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def run_bench_pipeline(lengths=LENGTHS, n_cameras=CAMERAS, level=LEVEL, folder=None) -> list:
    """Film the longest length, then measure every length (module doc) -> rows."""
    lengths = sorted({int(n) for n in lengths})
    folder = Path(folder or tempfile.mkdtemp(prefix="handhull_bench_pipeline_"))
    cfg = film(folder / "footage", max(lengths), n_cameras)
    rows = []
    for n in lengths:
        for kind in ("run", "learn"):
            rows.append(_spawn(kind, cfg, folder / f"{kind}{n}", n, level))
            print(f"  {kind} {n} frames: {rows[-1]['seconds']:.1f} s", file=sys.stderr, flush=True)
    return rows


def print_table(rows) -> None:
    print("| step | frames | wall s | s / frame | tracemalloc peak MB | max RSS MB |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in rows:
        what = "engine run (plate)" if r["kind"] == "run" else "silhouettes --method learn"
        print(
            f"| {what} | {r['frames']} | {r['seconds']:.1f} | {r['seconds'] / r['frames']:.3f} | "
            f"{r['traced_peak_mb']:.1f} | {r['max_rss_mb']:.1f} |"
        )
    runs = [r for r in rows if r["kind"] == "run"]
    for r in runs:
        stages = ", ".join(f"{k} {v:.1f} s" for k, v in r["stages_s"].items())
        print(f"run of {r['frames']} frames: {stages}; {r['lost']} lost")
    if len(runs) > 1:
        a, b = runs[0], runs[-1]
        ratio = np.array([b["traced_peak_mb"] / a["traced_peak_mb"], b["max_rss_mb"] / a["max_rss_mb"]])
        print(
            f"{b['frames']} / {a['frames']} frames: tracemalloc peak x{ratio[0]:.2f}, max RSS x{ratio[1]:.2f}"
        )
