"""``python -m engine bench calib``: calibration accuracy against ground truth on rendered,
distorted rigs (:mod:`.calib_rig`), and the joint solve's time at video scale.

Errors per camera, the worst camera of the rig reported (and the mean): focal length (the larger
of fx, fy, %), principal point (the larger of cx, cy, % of the width), camera centre (mm) and
rotation (deg) after the best **rigid** alignment of the whole estimated rig onto the truth (the
Kabsch rotation and translation of the camera centres). Rigid, not similarity: the board's
printed size fixes the scale, so a scale error is an error to see, not to align away.

Rows: the old default (the dense refinement of extrinsics and board poses, intrinsics fixed per
camera, every view), the old ``--refine-intrinsics``, the per-camera calibration alone (the
joint solve's start), the joint default; the same for cameras without distortion
(``--no-distortion``) and for a rig of 4 cameras, and the joint solve with p1, p2 free in every
camera (no significance test, :data:`engine.cameras.calib.joint.TANGENTIAL_ALPHA`) and held at 0
in every camera (``--no-tangential``: the truth's lenses have none). The scale rows time the
default on synthetic corners (projected, 0.1 px noise, no renders) of 10,000 camera-views, the
joint solve of all of them, and the old dense solver against the sparse one on a smaller set.
"""

from __future__ import annotations

import time

import numpy as np

from ..cameras.calib import calibrate
from .calib_rig import board_poses, default_board, render_views, rig_cameras, synthetic_views
from .common import print_table

#: The issue's targets: focal %, principal point % of width, centres mm, rotations deg.
TARGETS = {"focal %": 0.2, "principal % w": 0.3, "centre mm": 0.7, "rotation deg": 0.08}


def rotation_deg(dR):
    """The angle of a rotation matrix (3, 3), deg: ``atan2(sin, cos)`` of its skew and symmetric
    parts, accurate near 0 too (``arccos`` of the trace turns a rounding error of 1e-16 into
    1e-6 deg)."""
    s = np.linalg.norm([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / 2
    return float(np.degrees(np.arctan2(s, (np.trace(dR) - 1) / 2)))


def rig_errors(true, est):
    """(n_cameras, 4) errors: focal %, principal point % of width, centre mm, rotation deg,
    after the best rigid alignment of ``est``'s centres onto ``true``'s (module doc)."""
    P = np.array([c.center for c in true])
    Q = np.array([c.center for c in est])
    pm, qm = P.mean(0), Q.mean(0)
    U, _, Vt = np.linalg.svd((P - pm).T @ (Q - qm))
    A = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt  # est -> true
    out = []
    for c, e in zip(true, est):
        ang = rotation_deg(c.R @ (e.R @ A.T).T)
        f = 100 * max(abs(e.K[0, 0] / c.K[0, 0] - 1), abs(e.K[1, 1] / c.K[1, 1] - 1))
        pp = 100 * max(abs(e.K[0, 2] - c.K[0, 2]), abs(e.K[1, 2] - c.K[1, 2])) / c.width
        out.append((f, pp, float(np.linalg.norm(A @ (e.center - qm) + pm - c.center)), ang))
    return np.array(out)


def _row(name, true, res, seconds):
    e = rig_errors(true, res.cameras)
    row = {"rig, calib run": name}
    for k, (col, target) in enumerate(TARGETS.items()):
        row[col] = f"{e[:, k].max():.3f} ({e[:, k].mean():.3f})" + (" *" if e[:, k].max() > target else "")
    row["RMS px"] = f"{res.rms_px:.3f}"
    row["s"] = f"{seconds:.1f}"
    row["cpu s"] = f"{CPU[0]:.1f}"
    return row


def _timed(fn, *args, **kwargs):
    """(result, wall seconds); the CPU seconds of the call go to :data:`CPU` (the shared
    machine's load stretches wall time, not CPU time)."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn(*args, **kwargs)
    CPU[0] = time.process_time() - c0
    return out, time.perf_counter() - t0


#: CPU seconds of the last :func:`_timed` call.
CPU = [0.0]


def accuracy_rows(seed=0, progress=print):
    """The accuracy table's rows (dicts) on the three rendered rigs."""
    board = default_board()
    rows = []
    rigs = (("6 cams", 6, True), ("no distortion", 6, False), ("4 cams", 4, True))
    for label, n, distorted in rigs:
        cams = rig_cameras(n, distortion=distorted, seed=seed)
        poses = board_poses(cams, board, seed=seed)
        dets, sizes = render_views(board, cams, poses, seed=seed)
        seen = [sum(len(d.ids) >= 6 for d in dets[c.name].values()) for c in cams]
        progress(f"{label}: rendered {len(poses)} board poses, seen by each camera {seen}")
        zd = not distorted
        runs = [("old default", dict(method="dense", refine_intrinsics=False, max_views=None))]
        if distorted and n == 6:
            runs.append(("old --refine-intrinsics", dict(method="dense", max_views=None)))
        runs += [("per-camera init", dict(method="init")), ("joint (default)", dict())]
        if distorted:
            runs.append(("joint, p1 p2 free in every camera", dict(tangential_alpha=None)))
            runs.append(("joint --no-tangential", dict(fix_tangential=True)))
        for name, kw in runs:
            res, s = _timed(calibrate, dets, sizes, board, zero_distortion=zd, **kw)
            flag = " --no-distortion" if zd else ""
            rows.append(_row(f"{label}: {name}{flag}", cams, res, s))
    return rows


def _scale_problem(n_views, seed=0, cams=6):
    board = default_board()
    true = rig_cameras(cams, seed=seed)
    count = int(n_views / 2.6)
    while True:
        dets, sizes = synthetic_views(
            board, true, board_poses(true, board, count=count, seed=seed), seed=seed
        )
        total = sum(len(v) for v in dets.values())
        if total >= n_views:
            break
        count = int(count * n_views / max(total, 1)) + 10
    return board, true, dets, sizes, total


def _refine_seconds(dets, sizes, board, **kw):
    """(result, CPU seconds of the refinement alone): the run's less that of its start."""
    _timed(calibrate, dets, sizes, board, method="init", max_views=kw.get("max_views"))
    c0 = CPU[0]
    res, _ = _timed(calibrate, dets, sizes, board, **kw)
    return res, max(CPU[0] - c0, 1e-3)


def scale_rows(n_views=10_000, small=300, seed=0, progress=print):
    """Times at video scale (synthetic corners): the default pipeline, the joint solve of every
    camera-view, and the old dense solver against the sparse one on ``small`` camera-views."""
    board, true, dets, sizes, total = _scale_problem(n_views, seed)
    progress(f"scale: {total} camera-views of synthetic corners")
    rows = []
    res, s = _timed(calibrate, dets, sizes, board)
    used = sum(r.views for r in res.reports)
    run = f"default: selects {used} of {total} camera-views, solves ({res.iterations} iterations)"
    rows.append({"run": run, "s": f"{s:.1f}", "cpu s": f"{CPU[0]:.1f}"})
    res, s = _timed(calibrate, dets, sizes, board, max_views=None)
    used = sum(r.views for r in res.reports)
    run = f"every view: {used} camera-views ({res.iterations} iterations)"
    rows.append({"run": run, "s": f"{s:.1f}", "cpu s": f"{CPU[0]:.1f}"})
    _, c = _refine_seconds(dets, sizes, board, max_views=None)
    rows.append({"run": f"  of which the joint solve of {used} camera-views", "s": "", "cpu s": f"{c:.1f}"})
    for r in rows:
        progress(f"{r['run']}: {r['s']} s, {r['cpu s']} cpu s")
    board, true, dets, sizes, total = _scale_problem(small, seed)
    res, s1 = _refine_seconds(dets, sizes, board, max_views=None)
    used = sum(r.views for r in res.reports)
    run = f"sparse joint solve, {used} camera-views ({res.iterations} iterations)"
    rows.append({"run": run, "s": "", "cpu s": f"{s1:.2f}"})
    _, s2 = _refine_seconds(dets, sizes, board, max_views=None, method="dense", refine_intrinsics=True)
    rows.append(
        {"run": f"old dense refinement, the same {used}, intrinsics free", "s": "", "cpu s": f"{s2:.2f}"}
    )
    rows.append({"run": "ratio dense / sparse", "s": "", "cpu s": f"{s2 / s1:.0f}x"})
    return rows


def run_calib_bench(seed=0, scale=True, accuracy=True) -> None:
    """Print both tables (module doc)."""
    if accuracy:
        rows = accuracy_rows(seed)
        cols = ["rig, calib run", *TARGETS, "RMS px", "s", "cpu s"]
        print("worst camera (mean); * above the target " + ", ".join(f"{k} {v}" for k, v in TARGETS.items()))
        print_table(rows, cols)
    if scale:
        rows = scale_rows(seed=seed)
        print_table(rows, ["run", "s", "cpu s"])
