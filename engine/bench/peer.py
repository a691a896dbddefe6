"""``python -m engine bench peer``: HandHull against an RGB peer (MediaPipe Hands + triangulation).

Issue 12, part 4's peer column. Three steps, each its own command (``make bench-peer`` runs all):

1. ``--render DIR`` (:func:`render_peer_views`, main venv): the subject poses of the accuracy
   benchmark (:mod:`engine.bench.subjects`: the same subjects, pose plan, wrist angles and sphere
   layout, for one kind, default ``organic``: the blended hand with its forearm) rendered as
   shaded RGB images (:mod:`engine.synth.shade`, a skin tone per pose drawn with
   ``[seed, 6000, j]``) into ``DIR/poseNNN/<camera>.png``, with ``DIR/cameras.json`` and the
   manifest ``DIR/render.json`` (:mod:`engine.bench.peer_io`).
2. the peer (``bench/peer/mediapipe_views.py``, run in ``.venv-peer`` only, never imported here)
   writes ``DIR/detections.json``: per view the 21 keypoints in pixels and a score.
3. ``--score DIR`` (:func:`score_peer`, main venv): every keypoint triangulated from the views
   that found the hand (:func:`engine.cameras.triangulate.triangulate`: weighted DLT, weights the
   detector's scores, outliers rejected by reprojection error), scored against the subject's own
   21 keypoints; beside it HandHull's fit of the same pose from the bench's silhouettes (the same
   masks, 1 px outline noise, carving and fit as ``bench accuracy --subjects``; default from rest,
   ``--forearm auto``), so both columns are single-frame estimates of one pose.

A pose where fewer than two views found the hand has no peer estimate; a keypoint that no two
views agree on is missing. The peer's MPJPE is over the keypoints it triangulated; the summary
compares the two on the poses the peer triangulated whole. Units: mm, px.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

import numpy as np

from ..errors import HandHullError
from .peer_io import DETECTIONS, N_KEYPOINTS, read_detections, read_manifest, views_of_pose, write_manifest

#: The seeded stream of the skin tones (``[seed, _SKIN, j]``) and of the texture seed.
_SKIN = 6000
#: Keypoint groups of the per-joint breakdown (indices in the 21-keypoint order).
GROUPS = {
    "wrist": [0],
    "thumb": [1, 2, 3],
    "MCP": [5, 9, 13, 17],
    "PIP": [6, 10, 14, 18],
    "DIP": [7, 11, 15, 19],
    "tips": [4, 8, 12, 16, 20],
}


def _pose_truth(kind, seed, j, cls, index):
    from ..model.surface import build_surface
    from ..synth.poses import make_pose
    from .subjects import make_subject_for, wrist_angles

    subject = make_subject_for(kind, seed, j)
    q = make_pose(subject.rig, cls, index, seed, build_surface(subject.rig))
    return subject, q, wrist_angles(seed, j)


def render_peer_views(
    folder, kind="organic", n_poses=24, seed=0, classes=None, n_cameras=8, width=640, height=480, verbose=True
):
    """Render the subject poses as shaded images for a peer detector (module doc, step 1).

    Returns the manifest (dict) it wrote to ``folder/render.json``.
    """
    import cv2

    from ..cameras.camera import make_layout, save_cameras
    from ..model.surface import build_surface
    from ..synth.shade import render_shaded, skin_tone
    from ..synth.subjects import subject_mesh
    from .subjects import POSE_MIX, _check, pose_plan

    _check((kind,), ("default",), ("off",), ("rest",), ("lm",), n_poses, n_cameras, 8, 0, seed)
    plan = pose_plan(int(n_poses), POSE_MIX if classes is None else classes)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    cameras = make_layout("sphere", int(n_cameras), 500.0, int(width), int(height))
    save_cameras(folder / "cameras.json", cameras)
    poses, t0 = [], time.perf_counter()
    names = None
    for j, (cls, index) in enumerate(plan):
        subject, q, wrist = _pose_truth(kind, seed, j, cls, index)
        names = names or list(build_surface(subject.rig).keypoint_names)
        verts, faces = subject_mesh(subject, q, wrist)
        skin = skin_tone(np.random.default_rng([seed, _SKIN, j]))
        images, _ = render_shaded(verts, faces, cameras, skin=skin, seed=seed * 1000 + j)
        sub = folder / f"pose{j:03d}"
        sub.mkdir(exist_ok=True)
        files = {}
        for cam, img in zip(cameras, images):
            rel = f"pose{j:03d}/{cam.name}.png"
            if not cv2.imwrite(str(folder / rel), img[:, :, ::-1]):
                raise HandHullError(f"cannot write {folder / rel}")
            files[cam.name] = rel
        poses.append(
            {
                "pose": j,
                "class": cls,
                "index": index,
                "subject": subject.name,
                "wrist_deg": list(wrist),
                "skin_srgb": list(skin),
                "images": files,
            }
        )
        if verbose:
            print(f"[{time.perf_counter() - t0:6.0f} s] pose {j} ({cls}) rendered in {len(cameras)} views")
    manifest = {
        "kind": kind,
        "seed": int(seed),
        "side": "R",
        "width": int(width),
        "height": int(height),
        "cameras": "cameras.json",
        "keypoints": names,
        "poses": poses,
    }
    write_manifest(folder, manifest)
    return manifest


def peer_keypoints(detections, pose, cameras, handedness=None):
    """The peer's 3-D keypoints of one pose: (21, 3) mm (NaN rows where no two views agree),
    views found (int), inlier views per keypoint (21,) int."""
    from ..cameras.triangulate import triangulate

    names = [c.name for c in cameras]
    uv, w = views_of_pose(detections, pose, names, handedness)
    found = int((w > 0).sum())
    X = np.full((N_KEYPOINTS, 3), np.nan)
    used = np.zeros(N_KEYPOINTS, int)
    if found >= 2:
        for i in range(N_KEYPOINTS):
            X[i], inl, _ = triangulate(uv[:, i], cameras, w)
            used[i] = int(inl.sum())
    return X, found, used


def _handhull_errors(kind, seed, j, subject, q, wrist, cameras, init, forearm, level, noise_px):
    """HandHull's per-keypoint errors (21,) mm of pose ``j``, fitted as ``bench accuracy
    --subjects`` fits it (the same masks, noise, carving and fit)."""
    from ..synth.subjects import subject_masks
    from ..voxels.carve import carve
    from .subjects import _NOISE, _fits

    masks = subject_masks(
        subject, q, cameras, wrist, noise_px=int(noise_px), rng=np.random.default_rng([seed, _NOISE, j])
    )
    hull = carve(masks, cameras, level=int(level))
    fits = list(
        _fits(
            (kind, "default", forearm),
            subject,
            q,
            wrist,
            masks,
            hull,
            cameras,
            (init,),
            ("lm",),
            seed,
            j,
            False,
        )
    )
    return fits[0][2]["kp_err"]


def score_peer(folder, detections=None, init="rest", forearm="auto", level=8, noise_px=1, verbose=True):
    """Score the peer's detections and HandHull on the rendered poses (module doc, step 3).

    Returns the per-pose rows (dicts) and writes them to ``folder/peer.csv``.
    """
    from ..cameras.camera import load_cameras
    from .subjects import FOREARM_MODES, INITS

    if init not in INITS or forearm not in FOREARM_MODES:
        raise HandHullError(f"bench peer: start one of {INITS}, forearm one of {FOREARM_MODES}")
    folder = Path(folder)
    manifest = read_manifest(folder)
    cameras = load_cameras(folder / manifest["cameras"])
    dets = read_detections(folder / DETECTIONS if detections is None else detections, manifest)
    kind, seed = manifest["kind"], int(manifest["seed"])
    rows, t0 = [], time.perf_counter()
    for p in manifest["poses"]:
        j = int(p["pose"])
        subject, q, wrist = _pose_truth(kind, seed, j, p["class"], int(p["index"]))
        if subject.name != p["subject"] or not np.allclose(wrist, p["wrist_deg"]):
            raise HandHullError(
                f"{folder}: pose {j} was rendered from {p['subject']} but this code makes "
                f"{subject.name}: render again"
            )
        truth = _subject_kp(subject, q)
        X, found, used = peer_keypoints(dets, j, cameras)
        Xm, found_m, _ = peer_keypoints(
            dets, j, cameras, handedness={"R": "Right", "L": "Left"}[subject.rig.side]
        )
        hh = _handhull_errors(kind, seed, j, subject, q, wrist, cameras, init, forearm, level, noise_px)
        peer_err = np.linalg.norm(X - truth, axis=1)
        match_err = np.linalg.norm(Xm - truth, axis=1)
        rows.append(
            {
                "pose": j,
                "class": p["class"],
                "subject": subject.name,
                "views_found": found,
                "views_handedness_ok": found_m,
                "keypoints": int(np.isfinite(peer_err).sum()),
                "inlier_views_mean": round(float(used[used > 0].mean()), 2) if (used > 0).any() else 0.0,
                "peer_err": peer_err,
                "peer_match_err": match_err,
                "handhull_err": hh,
            }
        )
        if verbose:
            print(f"[{time.perf_counter() - t0:6.0f} s] {_row_line(rows[-1])}")
    _write_csv(folder / "peer.csv", rows)
    first = manifest["poses"][0]
    subject, q, _ = _pose_truth(kind, seed, int(first["pose"]), first["class"], int(first["index"]))
    X, _, _ = peer_keypoints(dets, int(first["pose"]), cameras)
    sheet = views_sheet(folder, first, cameras, dets, X, _subject_kp(subject, q))
    if verbose:
        print(f"wrote {folder / 'peer.csv'} and {sheet}")
        print(format_peer_table(rows, len(cameras)))
    return rows


#: The sheet's colours (BGR): the detector's 2-D keypoints, the triangulated points and the truth.
_DETECTED, _TRIANGULATED, _TRUTH = (0, 220, 255), (255, 200, 0), (40, 40, 230)


def views_sheet(folder, pose, cameras, detections, X, truth, scale=0.5) -> Path:
    """``DIR/peer_poseNNN.png``: the pose's views in a grid, with the truth projected (red), the
    detector's keypoints (yellow, where it found the hand) and the triangulated keypoints
    reprojected (blue), each digit's chain joined by lines."""
    import cv2

    chains = [[0, 1, 2, 3, 4], [0, 5, 6, 7, 8], [0, 9, 10, 11, 12], [0, 13, 14, 15, 16], [0, 17, 18, 19, 20]]
    tiles = []
    for cam in cameras:
        img = cv2.imread(str(Path(folder) / pose["images"][cam.name]), cv2.IMREAD_COLOR)
        if img is None:
            raise HandHullError(f"cannot read {Path(folder) / pose['images'][cam.name]}")
        det = detections.get((int(pose["pose"]), cam.name))
        layers = [(cam.project(truth), _TRUTH)]
        if det is not None:
            layers.append((det[0], _DETECTED))
        layers.append((cam.project(np.where(np.isfinite(X), X, 0.0)), _TRIANGULATED))
        for uv, colour in layers:
            for chain in chains:
                pts = [tuple(int(round(c)) for c in uv[i]) for i in chain if np.all(np.isfinite(uv[i]))]
                for a, b in zip(pts, pts[1:]):
                    cv2.line(img, a, b, colour, 1, cv2.LINE_AA)
                for p in pts:
                    cv2.circle(img, p, 2, colour, -1, cv2.LINE_AA)
        cv2.putText(
            img,
            cam.name + ("" if det else " (no hand)"),
            (8, 22),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.6,
            (255, 255, 255),
            1,
        )
        tiles.append(cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA))
    while len(tiles) % 4:
        tiles.append(np.zeros_like(tiles[0]))
    sheet = np.vstack([np.hstack(tiles[i : i + 4]) for i in range(0, len(tiles), 4)])
    out = Path(folder) / f"peer_pose{int(pose['pose']):03d}.png"
    if not cv2.imwrite(str(out), sheet):
        raise HandHullError(f"cannot write {out}")
    return out


def _subject_kp(subject, q):
    from ..synth.subjects import subject_keypoints

    return subject_keypoints(subject, q)


def _mean(e) -> float:
    e = np.asarray(e, float)
    return float(np.nanmean(e)) if np.isfinite(e).any() else float("nan")


def _row_line(r) -> str:
    peer, hh = _mean(r["peer_err"]), _mean(r["handhull_err"])
    return (
        f"pose {r['pose']:3d} {r['class']:<12} views {r['views_found']} kp {r['keypoints']:2d} | "
        f"peer {peer:7.1f} mm | HandHull {hh:6.1f} mm | ratio {hh / peer if peer > 0 else float('nan'):5.2f}"
    )


def format_peer_table(rows, n_cameras) -> str:
    """The per-pose table, the summary and the per-joint breakdown (markdown)."""
    lines = [
        "| pose | class | subject | views found | keypoints | MediaPipe+tri MPJPE | HandHull MPJPE | ratio |",
        "|---:|---|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        peer, hh = _mean(r["peer_err"]), _mean(r["handhull_err"])
        ratio = f"{hh / peer:.2f}" if np.isfinite(peer) and peer > 0 else "-"
        peer_s = f"{peer:.1f}" if np.isfinite(peer) else "-"
        lines.append(
            f"| {r['pose']} | {r['class']} | {r['subject']} | {r['views_found']}/{n_cameras} | "
            f"{r['keypoints']}/21 | {peer_s} | {hh:.1f} | {ratio} |"
        )
    whole = [r for r in rows if r["keypoints"] == N_KEYPOINTS]
    lines.append("")
    lines.append(
        f"poses {len(rows)}; triangulated whole by the peer {len(whole)}; views found "
        f"{np.mean([r['views_found'] for r in rows]):.1f}/{n_cameras} mean "
        f"(handedness right in {np.mean([r['views_handedness_ok'] for r in rows]):.1f})"
    )
    if whole:
        pe = np.array([_mean(r["peer_err"]) for r in whole])
        pm = np.array([_mean(r["peer_match_err"]) for r in whole])
        he = np.array([_mean(r["handhull_err"]) for r in whole])
        lines.append(
            "on those poses, MPJPE mean / median mm: "
            f"MediaPipe+tri {pe.mean():.1f} / {np.median(pe):.1f}; "
            f"the same with only the views whose handedness is right {np.nanmean(pm):.1f} / "
            f"{np.nanmedian(pm):.1f}; "
            f"HandHull {he.mean():.1f} / {np.median(he):.1f}; "
            f"ratio HandHull / peer of the means {he.mean() / pe.mean():.2f}, of the medians "
            f"{np.median(he) / np.median(pe):.2f}"
        )
        lines.append("")
        lines.append("| keypoints | " + " | ".join(GROUPS) + " |")
        lines.append("|---|" + "---:|" * len(GROUPS))
        for name, key in (("MediaPipe+tri mm", "peer_err"), ("HandHull mm", "handhull_err")):
            e = np.array([r[key] for r in whole])
            lines.append(
                f"| {name} | " + " | ".join(f"{np.nanmean(e[:, g]):.1f}" for g in GROUPS.values()) + " |"
            )
    return "\n".join(lines)


def _write_csv(path, rows) -> None:
    cols = [
        "pose",
        "class",
        "subject",
        "views_found",
        "views_handedness_ok",
        "keypoints",
        "inlier_views_mean",
    ]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow([*cols, "peer_mpjpe", "peer_handedness_mpjpe", "handhull_mpjpe"])
        for r in rows:
            w.writerow(
                [r[c] for c in cols]
                + [round(_mean(r[k]), 3) for k in ("peer_err", "peer_match_err", "handhull_err")]
            )
