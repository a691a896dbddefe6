"""The scores and tables of the subject rows (:mod:`engine.bench.subjects`): one fit scored
against the subject's own truth, the rows aggregated, printed and written as CSV.

Units: degrees, mm, ms. A row is one (kind, model, forearm mode, solver, start): :data:`KEY`.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

#: A fit has failed when its MPJPE is above this (mm), and is wrong when its mean finger DOF error
#: is above WRONG_DEG (the issue's "came out wrong").
FAIL_MM = 20.0
WRONG_DEG = 10.0
#: What one row stands for.
KEY = ("kind", "model", "forearm", "solver", "init")
#: The columns of ``subjects.csv``.
COLUMNS = [
    *KEY,
    "n",
    "angle_median",
    "angle_p90",
    "angle_mean",
    "rot_median",
    "mpjpe_mean",
    "mpjpe_median",
    "failed_gt20mm",
    "wrong_gt10deg",
    "lost",
    "silent",
    "iou",
    "ms_median",
    "cpu_ms_median",
]
#: DOFs of the hand (a forearm's wrist DOFs come after them and are not scored).
HAND_DOFS = 31


def score(fit_rig, fit_surface, q_est, subject, q_true, masks, cameras, hand_scale=1.0) -> dict:
    """Errors of one fit against the subject's own truth.

    Parameters
    ----------
    q_est : (d,) float64
        The fit's pose of ``fit_rig`` (31 DOFs, or 33 with the forearm's).
    q_true : (31,) float64
        The subject's pose.

    Returns
    -------
    dict with ``angle_err`` (25,) deg (the hand's finger DOFs), ``kp_err`` (21,) mm (against
    ``subject_keypoints``), ``rot_err`` deg (global rotation, geodesic), ``iou`` (the fit, forearm
    and all, rendered in ``cameras`` against ``masks``).
    """
    from ..model.kinematics import forward_nb
    from ..model.rotations import angle_between_deg
    from ..model.surface import posed_keypoints, posed_vertices
    from ..synth.raster import rasterize
    from ..synth.subjects import subject_keypoints

    fe = forward_nb(fit_rig, q_est)
    kp_e = posed_keypoints(fit_surface, fe)
    if hand_scale != 1.0:
        kp_e = fe[0, :3, 3] + hand_scale * (kp_e - fe[0, :3, 3])
    kp_t = subject_keypoints(subject, q_true)
    ft = forward_nb(subject.rig, q_true)
    fit_masks = rasterize(posed_vertices(fit_surface, fe), fit_surface.faces, cameras)
    inter = sum(int(((a > 0) & (b > 0)).sum()) for a, b in zip(fit_masks, masks))
    union = sum(int(((a > 0) | (b > 0)).sum()) for a, b in zip(fit_masks, masks))
    finger = fit_rig.dof_link[:HAND_DOFS] != 0
    err = np.abs(np.asarray(q_est)[:HAND_DOFS] - np.asarray(q_true)[:HAND_DOFS])
    return {
        "angle_err": err[finger],
        "kp_err": np.linalg.norm(kp_e - kp_t, axis=1),
        "rot_err": angle_between_deg(ft[0, :3, :3], fe[0, :3, :3]),
        "iou": inter / max(union, 1),
    }


def summarise(fits) -> dict:
    """Aggregate the fits of one row (module doc of :mod:`engine.bench.subjects`)."""
    ang = np.concatenate([f["angle_err"] for f in fits])
    per_pose = np.array([f["angle_err"].mean() for f in fits])
    mpjpe = np.array([f["kp_err"].mean() for f in fits])
    bad = (mpjpe > FAIL_MM) | (per_pose > WRONG_DEG)
    flags = [f["lost"] for f in fits]
    known = all(v is not None for v in flags)
    lost = np.array([bool(v) for v in flags])
    times = [f["ms"] for f in fits if np.isfinite(f["ms"])]
    cpu = [f["cpu_ms"] for f in fits if np.isfinite(f.get("cpu_ms", np.nan))]
    return {
        "n": len(fits),
        "angle_median": float(np.median(ang)),
        "angle_p90": float(np.percentile(ang, 90)),
        "angle_mean": float(ang.mean()),
        "rot_median": float(np.median([f["rot_err"] for f in fits])),
        "mpjpe_mean": float(mpjpe.mean()),
        "mpjpe_median": float(np.median(mpjpe)),
        "failed_gt20mm": int((mpjpe > FAIL_MM).sum()),
        "wrong_gt10deg": int((per_pose > WRONG_DEG).sum()),
        "lost": int(lost.sum()) if known else None,
        "silent": int((bad & ~lost).sum()) if known else None,
        "iou": float(np.mean([f["iou"] for f in fits])),
        "ms_median": float(np.median(times)) if times else float("nan"),
        "cpu_ms_median": float(np.median(cpu)) if cpu else float("nan"),
    }


def fit_line(key, j, cls, subject, fit_rig, wrist, m) -> dict:
    """One line of ``subject_fits.csv`` (hand lengths measured the same way: wrist crease to the
    middle fingertip at rest, mm; ``arm_on``: whether the fit modelled the forearm)."""
    from ..synth.subjects import measured_hand_length

    return {
        **dict(zip(KEY, key)),
        "arm_on": bool(fit_rig.n_dofs > HAND_DOFS),
        "pose": j,
        "class": cls,
        "subject": subject.name,
        "hand_mm": round(subject.hand_length_mm, 2),
        "fit_hand_mm": round(measured_hand_length(fit_rig), 2),
        "wrist_flex": round(wrist[0], 2) if subject.forearm else "",
        "wrist_dev": round(wrist[1], 2) if subject.forearm else "",
        "angle_mean": round(float(m["angle_err"].mean()), 3),
        "angle_median": round(float(np.median(m["angle_err"])), 3),
        "angle_max": round(float(m["angle_err"].max()), 3),
        "mpjpe": round(float(m["kp_err"].mean()), 3),
        "rot_err": round(float(m["rot_err"]), 3),
        "iou": round(float(m["iou"]), 4),
        "lost": "" if m["lost"] is None else bool(m["lost"]),
        "ms": round(m["ms"], 2),
        "cpu_ms": round(m.get("cpu_ms", float("nan")), 2),
    }


#: The columns of ``shapes.csv``: one line per shape fit of the ``fitted`` model.
SHAPE_COLUMNS = [
    "kind",
    "subject",
    "forearm",
    "length_median_pct",
    "length_max_pct",
    "length_within_3pct",
    "thickness_median_pct",
    "thickness_max_pct",
    "palm_width_pct",
    "hand_length_pct",
    "default_length_median_pct",
    "default_thickness_median_pct",
    "fit_s",
]


def shape_errors(subject, rig, default_rig) -> dict:
    """Errors of a fitted rig's shape against the subject's own skeleton and capsules: per link of
    the digits (19), |length / true - 1| and |half-width / true - 1| in %, the same for the
    default rig, the root's half-width (palm width x palm thickness, signed) and the measured hand
    length (signed). An organic subject's truth is the capsules its surface is blended from, so
    its thickness error includes the blend's flesh (the fit's *effective* thickness)."""
    from ..synth.subjects import measured_hand_length

    t = subject.rig
    names = [n for i, n in enumerate(t.link_names) if t.parents[i] >= 0 and not t.arm[i]]

    def rel(model, what):
        a = np.array([getattr(model, what)[model.link_index(n)] for n in names])
        b = np.array([getattr(t, what)[t.link_index(n)] for n in names])
        return 100.0 * np.abs(a.reshape(len(names), -1)[:, 0] / b.reshape(len(names), -1)[:, 0] - 1.0)

    le, th = rel(rig, "lengths"), rel(rig, "radius")
    signed_le = np.array([rig.lengths[rig.link_index(n)] / t.lengths[t.link_index(n)] - 1.0 for n in names])
    signed_th = np.array(
        [rig.radius[rig.link_index(n), 0] / t.radius[t.link_index(n), 0] - 1.0 for n in names]
    )
    return {
        "links": {n: (100.0 * a, 100.0 * b) for n, a, b in zip(names, signed_le, signed_th)},
        "length_median_pct": float(np.median(le)),
        "length_max_pct": float(le.max()),
        "length_within_3pct": int((le <= 3.0).sum()),
        "n_links": len(names),
        "thickness_median_pct": float(np.median(th)),
        "thickness_max_pct": float(th.max()),
        "palm_width_pct": float(100.0 * (rig.radius[0, 0] / t.radius[0, 0] - 1.0)),
        "hand_length_pct": float(100.0 * (measured_hand_length(rig) / subject.hand_length_mm - 1.0)),
        "default_length_median_pct": float(np.median(rel(default_rig, "lengths"))),
        "default_thickness_median_pct": float(np.median(rel(default_rig, "radius"))),
    }


def format_shape_table(shapes) -> str:
    """The shape fits' errors (:func:`shape_errors`), one line per fit and a median line per kind."""
    head = (
        "shape fit    subject                    arm | length % med / max / <=3 % | "
        "thickness % med / max | palm % | hand % | default len / thick % med |  s"
    )
    lines = [head]

    def line(kind, name, arm, r):
        return (
            f"{kind:<12} {name:<26} {arm:<3} | {r['length_median_pct']:6.2f} {r['length_max_pct']:6.1f} "
            f"{r['length_within_3pct']:>5.0f}/{r['n_links']:<3.0f}     | {r['thickness_median_pct']:6.2f} "
            f"{r['thickness_max_pct']:6.1f}         | {r['palm_width_pct']:+6.1f} | "
            f"{r['hand_length_pct']:+6.1f} | {r['default_length_median_pct']:6.2f} "
            f"{r['default_thickness_median_pct']:6.2f}             | {r['fit_s']:4.0f}"
        )

    for r in shapes:
        lines.append(line(r["kind"], r["subject"], "on" if r["forearm"] else "off", r))
    for kind in dict.fromkeys(r["kind"] for r in shapes):
        rr = [r for r in shapes if r["kind"] == kind]
        if len(rr) > 1:
            keys = [k for k in rr[0] if k not in ("kind", "subject", "forearm", "links")]
            med = {k: float(np.median([r[k] for r in rr])) for k in keys}
            lines.append(line(kind, f"median of {len(rr)}", "", med))
    return "\n".join(lines)


def format_link_table(shapes) -> str:
    """Per kind and link of the digits: the signed length error over the shape fits (mean and
    median |error|, %) and the signed thickness error (mean, %): a bias shows as a mean of the
    same sign on every subject."""
    kinds = list(dict.fromkeys(r["kind"] for r in shapes if "links" in r))
    lines = []
    for kind in kinds:
        rr = [r for r in shapes if r["kind"] == kind and "links" in r]
        lines.append(
            f"shape links  {kind} ({len(rr)} fits): length % signed per fit | mean | med |err| "
            "| thickness % mean"
        )
        for n in rr[0]["links"]:
            le = np.array([r["links"][n][0] for r in rr])
            th = np.array([r["links"][n][1] for r in rr])
            cells = " ".join(f"{v:+5.1f}" for v in le)
            lines.append(
                f"  {n:<12} {cells} | {le.mean():+5.1f} | {np.median(np.abs(le)):4.1f} | {th.mean():+5.1f}"
            )
    return "\n".join(lines)


def make_rows(groups) -> list:
    """Rows (dicts of :data:`COLUMNS`) from ``{key: [fit metrics]}``, in the keys' order."""
    rows = []
    for key, fits in groups.items():
        row = dict(zip(KEY, key))
        row.update(summarise(fits))
        rows.append(row)
    return rows


def _flag(v) -> str:
    return "-" if v is None else str(v)


def format_table(rows) -> str:
    """The subject rows as text: one line per row."""
    head = (
        "kind         model    arm  solver init  |  finger deg med / p90 / mean | rot | "
        "MPJPE mean / med mm | fail>20mm wrong>10deg lost silent | IoU   | ms fit | cpu ms"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['kind']:<12} {r['model']:<8} {r['forearm']:<4} {r['solver']:<6} {r['init']:<5} | "
            f"{r['angle_median']:6.2f} {r['angle_p90']:6.1f} {r['angle_mean']:6.2f} | "
            f"{r['rot_median']:4.1f} | {r['mpjpe_mean']:7.2f} {r['mpjpe_median']:7.2f} | "
            f"{r['failed_gt20mm']:>4}/{r['n']:<4} {r['wrong_gt10deg']:>4}/{r['n']:<4} "
            f"{_flag(r['lost']):>4} {_flag(r['silent']):>6} | {r['iou']:.3f} | {r['ms_median']:7.1f}"
            f" | {r.get('cpu_ms_median', float('nan')):7.1f}"
        )
    return "\n".join(lines)


def format_by_class(per_fit) -> str:
    """Mean finger error (deg) per pose class, one line per row."""
    classes = list(dict.fromkeys(f["class"] for f in per_fit))
    keys = list(dict.fromkeys(tuple(f[k] for k in KEY) for f in per_fit))
    lines = ["mean finger error per class (deg): " + "  ".join(f"{c:>12}" for c in classes)]
    for key in keys:
        cells = []
        for c in classes:
            v = [f["angle_mean"] for f in per_fit if tuple(f[k] for k in KEY) == key and f["class"] == c]
            cells.append(f"{np.mean(v):12.1f}" if v else f"{'':>12}")
        lines.append(f"{' '.join(key):<38} " + "  ".join(cells))
    return "\n".join(lines)


def write_outputs(rows, per_fit, out: Path, shapes=()) -> None:
    """``subjects.csv`` (the rows, :data:`COLUMNS`), ``subject_fits.csv`` (one line per fit) and,
    with shape fits, ``shapes.csv`` (:data:`SHAPE_COLUMNS`)."""
    out.mkdir(parents=True, exist_ok=True)
    if any("links" in r for r in shapes):
        with open(out / "shape_links.csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["kind", "subject", "forearm", "link", "length_pct", "thickness_pct"])
            for r in shapes:
                for n, (a, b) in r.get("links", {}).items():
                    w.writerow([r["kind"], r["subject"], r["forearm"], n, round(a, 3), round(b, 3)])
    if shapes:
        with open(out / "shapes.csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=SHAPE_COLUMNS, extrasaction="ignore")
            w.writeheader()
            for r in shapes:
                w.writerow({k: round(v, 4) if isinstance(v, float) else v for k, v in r.items()})
    with open(out / "subjects.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow(
                {
                    k: "" if r[k] is None else round(r[k], 4) if isinstance(r[k], float) else r[k]
                    for k in COLUMNS
                }
            )
    if per_fit:
        with open(out / "subject_fits.csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=list(per_fit[0]))
            w.writeheader()
            w.writerows(per_fit)
