"""A take's outputs, written whole or not at all, and the batch's run report.

``OUT/<take>/`` holds ``poses.jsonl`` (the ``track`` format, :mod:`engine.tracking.records`: one
line per frame, in frame order), ``quality.json`` (counts and means of the frames' quality, the
chunks and every seam, :func:`quality_summary`) and ``quality.png`` (the share of the surface
outside the hull and the RMS distance per frame, lost frames and seams marked). The three are
written into a hidden temporary folder beside ``OUT/<take>`` and renamed into place together
(:func:`engine.io.atomic.atomic_dir`), so a take's folder is complete or absent; a take that fails
writes nothing. ``OUT/batch.json`` (:func:`write_report`) lists every take's status (``done`` or
``failed`` with the reason) and the run's timings, workers and transfer sizes; it is the only
output that depends on the run (times, hosts): the takes' own files depend only on the inputs.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np


def quality_summary(take, rig, records, seams, bounds) -> dict:
    """``quality.json``'s content: counts, means and the seams (no times: the same on any run)."""
    out = np.array([r.outside_fraction for r in records])
    res = np.array([r.residual_mm for r in records])
    lost = [int(r.frame) for r in records if r.lost]
    return {
        "take": take.name,
        "frames": len(records),
        "first": int(records[0].frame),
        "last": int(records[-1].frame),
        "forearm": "on" if rig.has_forearm else "off",
        "lost": len(lost),
        "lost_frames": lost,
        "recovered": int(sum(r.recovered for r in records)),
        "outside_fraction_mean": round(float(out.mean()), 6),
        "outside_fraction_max": round(float(out.max()), 6),
        "residual_mm_mean": round(float(res.mean()), 4),
        "chunks": [
            {"index": i, "first": int(take.frames[a]), "last": int(take.frames[b - 1])}
            for i, (a, b) in enumerate(bounds)
        ],
        "seams": [s.as_dict() for s in seams],
    }


def _plot(path, records, seams, title) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    frames = np.array([r.frame for r in records])
    fig = Figure(figsize=(8, 4), dpi=80)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(frames, [100 * r.outside_fraction for r in records], lw=1)
    ax1.set_ylabel("outside, %")
    ax2.plot(frames, [r.residual_mm for r in records], lw=1)
    ax2.set_ylabel("RMS outside, mm")
    ax2.set_xlabel("frame")
    for ax in (ax1, ax2):
        for s in seams:
            if s.frame is not None:
                ax.axvline(s.frame, color="0.6", lw=0.8, ls="--")
        for r in records:
            if r.lost:
                ax.axvspan(r.frame - 0.5, r.frame + 0.5, color="tab:red", alpha=0.3, lw=0)
    ax1.set_title(f"{title}: seams dashed, lost frames red")
    fig.tight_layout()
    fig.savefig(path)


def write_take(folder, take, rig, records, seams, bounds) -> dict:
    """Write ``folder`` (``OUT/<take>``: the module doc) atomically; returns the quality summary."""
    from ..io.atomic import atomic_dir
    from ..tracking.records import record_line

    summary = quality_summary(take, rig, records, seams, bounds)
    with atomic_dir(folder) as tmp:
        tmp = Path(tmp)
        lines = "".join(record_line(rig, r) + "\n" for r in records)
        (tmp / "poses.jsonl").write_text(lines, encoding="utf-8")
        (tmp / "quality.json").write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
        _plot(tmp / "quality.png", records, seams, take.name)
    return summary


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    return v


def write_report(path, report: dict) -> None:
    """``OUT/batch.json``, atomically."""
    from ..io.atomic import write_text

    write_text(path, json.dumps(_clean(report), indent=1) + "\n")
