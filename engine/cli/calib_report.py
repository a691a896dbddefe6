"""``calib run --report``: the report's files (``report.json`` and one PNG per camera, matplotlib,
command line only) and the progress bars of detection and solve (tqdm, on stderr, off when
stderr is not a terminal). Units px and degrees.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

#: Bins across the image of the PNG's heat map (rows follow the aspect ratio).
PLOT_BINS = 32


def report_paths(report, cameras):
    """(JSON path, {camera: PNG path}) of ``--report``: a folder (``report.json`` and
    ``<camera>.png`` in it) or, as before, a ``.json`` file (the PNGs beside it as
    ``<stem>_<camera>.png``)."""
    p = Path(report)
    if p.suffix.lower() == ".json":
        return p, {c: p.with_name(f"{p.stem}_{c}.png") for c in cameras}
    return p / "report.json", {c: p / f"{c}.png" for c in cameras}


def write_report_files(json_path, pngs, result) -> None:
    """Write the JSON and the PNGs (to the given, possibly temporary, paths)."""
    Path(json_path).write_text(json.dumps(result.to_dict(), indent=1) + "\n", encoding="utf-8")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    warn = {}
    for w in result.warnings:
        warn.setdefault(w["camera"], []).append(w["kind"])
    for rep, cam in zip(result.reports, result.cameras):
        if rep.name not in pngs:  # no diagnostics (the fisheye calibration's cameras)
            continue
        q = rep.quality
        fig = plt.figure(figsize=(13, 4.2))
        ax = fig.add_subplot(1, 3, 1)
        rows = max(2, int(round(PLOT_BINS * cam.height / cam.width)))
        c = q["corners_px"]
        h, _, _ = np.histogram2d(
            c[:, 1], c[:, 0], bins=(rows, PLOT_BINS), range=[[0, cam.height], [0, cam.width]]
        )
        im = ax.imshow(
            np.where(h > 0, h, np.nan),
            extent=(0, cam.width, cam.height, 0),
            cmap="viridis",
            interpolation="nearest",
        )
        ax.set_facecolor("0.85")  # cells without a corner
        ax.plot([cam.K[0, 2]], [cam.K[1, 2]], "r+", ms=12)
        ax.set_xlim(0, cam.width)
        ax.set_ylim(cam.height, 0)
        ax.set_aspect("equal")
        ax.set_title(f"corners detected ({len(c)}), reach {100 * q['reach']:.0f} %")
        ax.set_xlabel("x px")
        ax.set_ylabel("y px")
        fig.colorbar(im, ax=ax, fraction=0.03, label="corners per cell")
        ax = fig.add_subplot(1, 3, 2)
        e = q["errors_px"]
        ax.hist(e, bins=50, range=(0, max(float(np.percentile(e, 99.5)), 1e-3)), color="0.4")
        for name, v in q["percentiles_px"].items():
            if name != "max":
                ax.axvline(v, color="C1", lw=1)
                ax.text(v, ax.get_ylim()[1] * 0.95, name, rotation=90, va="top", ha="right", fontsize=8)
        ax.set_title(
            f"reprojection error: RMS {rep.joint_rms_px:.3f} px, max {q['percentiles_px']['max']:.2f}"
            + (f"\n(without {len(q['outlier_views'])} outlier views)" if q["outlier_views"] else ""),
            fontsize=10,
        )
        ax.set_xlabel("px")
        ax.set_ylabel("corners")
        ax = fig.add_subplot(1, 3, 3, projection="polar")
        t = np.array(q["tilts"])
        views = list(q["view_rms_px"])
        bad = np.array([v in q["outlier_views"] for v in views])
        ax.scatter(np.radians(t[~bad, 1]), t[~bad, 0], s=14, c="C0", label="views")
        if bad.any():
            ax.scatter(np.radians(t[bad, 1]), t[bad, 0], s=30, c="red", marker="x", label="outlier views")
        ax.set_rmax(max(60.0, float(t[:, 0].max()) + 5))
        lo, med, hi = q["tilt_deg"]
        ax.set_title(f"board tilt {lo:.0f}-{hi:.0f} deg (median {med:.0f}), by direction", fontsize=10)
        ax.legend(loc="lower left", fontsize=8, bbox_to_anchor=(-0.15, -0.12))
        kinds = warn.get(rep.name, [])
        fig.suptitle(
            f"{rep.name}: {rep.views} views, {q['shared_views']} shared; "
            + ("warnings: " + ", ".join(kinds) if kinds else "no warnings"),
            color="red" if kinds else "black",
        )
        fig.tight_layout()
        fig.savefig(pngs[rep.name], dpi=80, format="png")
        plt.close(fig)


class Bars:
    """tqdm bars for :func:`detect_folder` and :func:`calibrate`'s ``progress`` callbacks."""

    def __init__(self):
        from tqdm import tqdm

        self._tqdm = tqdm
        self._bars = {}

    def _bar(self, key, total, unit, desc):
        b = self._bars.get(key)
        if b is None:
            b = self._bars[key] = self._tqdm(
                total=total, unit=unit, desc=desc, file=sys.stderr, dynamic_ncols=True, disable=None
            )
        return b

    def detect(self, done, total):
        b = self._bar("detect", total, "view", "detect")
        b.total = total
        b.update(done - b.n)

    def solve(self, stage, done, total):
        if stage == "done":
            return
        desc = {"intrinsics": "per camera", "joint": "joint solve", "final": "final pass"}.get(stage, stage)
        b = self._bar(stage, total, "camera" if stage == "intrinsics" else "iter", desc)
        b.update(done - b.n)

    def close(self):
        for b in self._bars.values():
            b.close()
        self._bars.clear()
