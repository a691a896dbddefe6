"""A run's pictures and table: fit quality per frame (``quality.png``, ``quality.csv``) and the
contact sheet of the estimate against the images (``sheet.png``).

Drawn with OpenCV (no plotting library needed). The plot has two panels over the frames: the
share of the hand's surface outside the voxel model (%) and the solver's own residual (the LM's
objective; the RMS distance to the hull, mm, for a solver without one); lost frames are marked by
red bars. The sheet shows, for a few frames, every camera's image with the estimate's silhouette
(the rig posed at the estimate, :func:`engine.synth.raster.simulate`) tinted and outlined.
"""

from __future__ import annotations

import csv
import io

import cv2
import numpy as np

from ..errors import OutputError
from ..io.atomic import atomic_file, write_text

COLUMNS = (
    "frame",
    "outside_fraction",
    "residual_mm",
    "fit_residual",
    "lost",
    "recovered",
    "iterations",
    "time_ms",
)
#: Plot size (px) of one panel, and its margins.
PANEL_W, PANEL_H, MARGIN_L, MARGIN_B = 900, 180, 70, 28


def write_quality_csv(path, records) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in records:
        q = r.quality()
        w.writerow([r.frame, q["outside_fraction"], q["residual_mm"], q.get("fit_residual", ""),
                    int(q["lost"]), int(q["recovered"]), q["iterations"], q["time_ms"]])  # fmt: skip
    write_text(path, buf.getvalue())


def _panel(frames, values, lost, title, unit):
    img = np.full((PANEL_H, PANEL_W, 3), 255, np.uint8)
    x0, x1, y0, y1 = MARGIN_L, PANEL_W - 12, 22, PANEL_H - MARGIN_B
    lo, hi = 0.0, float(np.max(values)) if len(values) else 1.0
    hi = hi if hi > 0 else 1.0
    f0, f1 = int(frames[0]), int(frames[-1])
    span = max(f1 - f0, 1)

    def px(f, v):
        return int(round(x0 + (f - f0) / span * (x1 - x0))), int(round(y1 - (v - lo) / (hi - lo) * (y1 - y0)))

    for f, is_lost in zip(frames, lost):
        if is_lost:
            x = px(f, 0)[0]
            cv2.rectangle(img, (x - 2, y0), (x + 2, y1), (200, 200, 255), -1)
    cv2.rectangle(img, (x0, y0), (x1, y1), (0, 0, 0), 1)
    pts = np.array([px(f, v) for f, v in zip(frames, values)], np.int32)
    if len(pts) > 1:
        cv2.polylines(img, [pts], False, (160, 60, 0), 2, cv2.LINE_AA)
    for p in pts:
        cv2.circle(img, tuple(int(c) for c in p), 2, (160, 60, 0), -1, cv2.LINE_AA)
    font, k = cv2.FONT_HERSHEY_SIMPLEX, 0.42
    cv2.putText(img, f"{title} ({unit})", (x0, 15), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f"{hi:.3g}", (4, y0 + 5), font, k, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "0", (MARGIN_L - 16, y1 + 4), font, k, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f"frame {f0}", (x0, y1 + 18), font, k, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f"{f1}", (x1 - 30, y1 + 18), font, k, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def quality_plot(records) -> np.ndarray:
    """The fit-quality plot of ``records`` (module doc), (h, w, 3) uint8 BGR."""
    frames = np.array([r.frame for r in records])
    lost = [r.lost for r in records]
    outside = np.array([100 * r.outside_fraction for r in records])
    own = [r.fit_residual for r in records]
    if records and all(v is not None for v in own):
        second, title, unit = np.array(own, float), "solver residual", "objective"
    else:
        second, title, unit = np.array([r.residual_mm for r in records]), "RMS outside the hull", "mm"
    if not len(frames):
        frames, outside, second, lost = np.array([0]), np.zeros(1), np.zeros(1), [False]
    top = _panel(frames, outside, lost, "surface outside the voxel model", "%")
    return np.vstack([top, _panel(frames, second, lost, title, unit)])


def write_image(path, img) -> None:
    with atomic_file(path) as tmp:
        if not cv2.imwrite(str(tmp), img):
            raise OutputError(f"cannot write {path}")


def contact_sheet_of(rig, cameras, records, kept, surface=None) -> np.ndarray | None:
    """The sheet (module doc) of the frames in ``kept`` ({frame: [image per camera]}) that have a
    record; None when none has."""
    from ..capture.silhouettes import contact_sheet, overlay
    from ..synth.raster import simulate

    by_frame = {r.frame: r for r in records}
    images, names = [], []
    for f in sorted(kept):
        if f not in by_frame:
            continue
        est = simulate(rig, by_frame[f].pose, cameras, surface)
        for cam, img, m in zip(cameras, kept[f], est):
            if m.shape != img.shape[:2]:
                m = cv2.resize(m.astype(np.uint8), (img.shape[1], img.shape[0]), interpolation=cv2.INTER_AREA)
            images.append(overlay(img, m, color=(0, 200, 0), opacity=0.3))
            names.append(f"frame {f} {cam.name}{' LOST' if by_frame[f].lost else ''}")
    if not images:
        return None
    return contact_sheet(images, names, columns=len(cameras))
