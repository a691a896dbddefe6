"""Benchmark of sequence tracking (``python -m engine bench track``; not a test: it prints a table).

Owns the benchmark scene: the simulated motion of :mod:`engine.motion` (120 frames, open hand ->
fist -> pointing with mild global motion), 8 (or ``cameras``) "sphere" cameras at 500 mm, 640x480,
masks simulated and PNG-encoded in memory before timing (as :func:`engine.capture.masks.save_masks`
writes them, :func:`~engine.capture.masks.encode_mask`): rendering is not counted, PNG decoding
is (each frame's masks are decoded as :func:`engine.capture.masks.load_masks` reads a frame's
files, in the tracker's mask callable, read and carved ahead on a thread while the frame before
is fitted, as the tracker reads a masks folder). Each row tracks the whole motion with
:class:`engine.tracking.sequence.SequenceJob` at one octree level, decoding, carving and fitting
included, after a warm-up run of three frames (numba compiled and cached). Reported: frames per
second over the run, median decode, carve (its own time, on the read-ahead thread), wait (the
tracker waiting for the frame read and carved ahead) and fit ms per frame, the mean and worst
per-frame finger angle error against the truth (mean absolute error over the finger DOFs,
degrees), the mean keypoint error (mm), the worst share of the surface outside the hull, and
the frames flagged lost / recovered.
"""

from __future__ import annotations

import hashlib
import time

import numpy as np

LEVELS = (7, 8, 9)
N_FRAMES = 120
LAYOUT = ("sphere", 8, 500.0, 640, 480)


def _decoder(encoded):
    """``frame -> masks`` decoding the PNG bytes of ``encoded[frame - 1]`` (one per camera) as
    :func:`engine.capture.masks.load_masks` reads a frame's files (:func:`~engine.capture.masks.
    decode_masks`: the rule of :func:`~engine.capture.masks.read_mask`, the cameras' masks on
    its threads); the decode times (s) go to ``.times``."""
    from ..capture.masks import decode_masks

    times = []

    def read(frame):
        t0 = time.perf_counter()
        out = decode_masks(encoded[frame - 1])
        times.append(time.perf_counter() - t0)
        return out

    read.times = times
    return read


def run_bench_track(levels=LEVELS, n_frames=N_FRAMES, solver=None, solver_options=None, cameras=None) -> list:
    """Track the simulated motion at each level; returns one dict per level (see the module doc).
    ``cameras``: the layout's camera count (default 8)."""
    from ..cameras.camera import make_layout
    from ..capture.masks import encode_mask
    from ..model.kinematics import forward_nb
    from ..model.rig import load_rig
    from ..model.surface import build_surface, posed_keypoints
    from ..synth.motion import motion, simulated_masks
    from ..tracking.sequence import SequenceJob

    rig = load_rig()
    surface = build_surface(rig)
    kind, count, radius, w, h = LAYOUT
    count = count if cameras is None else int(cameras)
    cams = make_layout(kind, count, radius, w, h)
    truth = motion(rig, n_frames)
    masks = simulated_masks(rig, truth, cams, surface=surface)
    encoded = [[encode_mask(m) for m in fr] for fr in masks]  # as save_masks writes the files
    del masks
    frames = list(range(1, n_frames + 1))
    finger = rig.dof_link != 0
    kp_true = np.array([posed_keypoints(surface, forward_nb(rig, q)) for q in truth])
    rows = []
    for level in levels:

        def job(fr, read, lv=level):
            return SequenceJob(
                rig,
                cams,
                read,
                fr,
                level=lv,
                solver=solver,
                solver_options=solver_options,
                surface=surface,
                read_ahead=True,  # as a masks folder is read (the decoder is thread-safe)
            )

        warm = job(frames[:3], _decoder(encoded))
        while warm.step():
            pass
        read = _decoder(encoded)
        j = job(frames, read)
        t0 = time.perf_counter()
        while j.step():
            pass
        wall = time.perf_counter() - t0
        res = j.result()
        err = np.abs(res.poses - truth)[:, finger].mean(axis=1)
        kp = np.array([posed_keypoints(surface, forward_nb(rig, q)) for q in res.poses])
        kp_err = np.linalg.norm(kp - kp_true, axis=2).mean()
        recs = res.records
        rows.append(
            {
                "level": level,
                "cameras": count,
                "voxel_mm": 512.0 / 2**level,
                "frames": len(recs),
                "fps": len(recs) / wall,
                "decode_ms": 1000 * float(np.median(read.times)),
                # the carve's own time (read ahead: on the thread, beside the fit before)
                "carve_ms": float(np.median([r.hull_ms for r in recs])),
                "wait_ms": float(np.median([r.carve_ms for r in recs])),
                "fit_ms": float(np.median([r.fit_ms for r in recs])),
                "err_deg": float(err.mean()),
                "worst_deg": float(err.max()),
                "kp_mm": float(kp_err),
                "outside_max": float(res.outside.max()),
                "residual_max": float(res.residual.max()),
                "lost": int(res.lost.sum()),
                "recovered": int(res.recovered.sum()),
                # the poses' fingerprint: a speed change that claims bit-identical results shows it
                "poses_sha": hashlib.sha256(np.ascontiguousarray(res.poses, np.float64)).hexdigest()[:12],
            }
        )
    return rows


def print_table(rows) -> None:
    cams = rows[0]["cameras"] if rows else LAYOUT[1]
    print(
        f"bench track: {N_FRAMES}-frame simulated motion (open -> fist -> pointing), "
        f"{cams} cameras {LAYOUT[3]}x{LAYOUT[4]}, PNG decode + carve + fit per frame"
    )
    head = (
        f"{'lvl':>3} {'vox mm':>6} {'fps':>6} {'read ms':>7} {'carve ms':>8} {'wait ms':>7} {'fit ms':>7} "
        f"{'err deg':>7} {'worst':>6} "
        f"{'kp mm':>6} {'out max':>7} {'res max':>7} {'lost':>4} {'recov':>5} {'poses sha256':>12}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['level']:>3} {r['voxel_mm']:>6g} {r['fps']:>6.1f} {r['decode_ms']:>7.1f} "
            f"{r['carve_ms']:>8.1f} {r['wait_ms']:>7.1f} "
            f"{r['fit_ms']:>7.1f} {r['err_deg']:>7.2f} {r['worst_deg']:>6.2f} {r['kp_mm']:>6.2f} "
            f"{100 * r['outside_max']:>6.2f}% {r['residual_max']:>7.3f} {r['lost']:>4} {r['recovered']:>5} "
            f"{r['poses_sha']:>12}"
        )
