"""Smoke runs of the heavier commands: ``fit`` with the default solver, ``table1`` and every ``bench``.

Each run goes through :func:`engine.cli.main` (parsing, the command, its printed table and files)
and checks that the output is well formed and sane against a reference: the truth, the start,
or an invariant of what is measured. Benchmarks whose command has no option to shrink them
(``bench carve``'s levels, ``bench track``'s motion) run with their function's scene made
smaller through ``monkeypatch``; the command's code path is the real one. No time is asserted.
"""

import csv
import functools
import json
import math

import numpy as np
import pytest

from engine.bench import accuracy as bench_accuracy
from engine.bench import carve as bench_carve
from engine.bench import track as bench_track
from engine.cameras.camera import load_cameras, make_layout
from engine.capture.masks import save_masks
from engine.cli import main
from engine.model.kinematics import forward_nb
from engine.model.pose import load_pose
from engine.model.rig import load_rig
from engine.model.surface import build_surface, posed_keypoints
from engine.synth import motion as synth_motion
from engine.synth import subjects
from engine.synth.poses import make_pose, pose_set
from engine.synth.raster import simulate


def cli(*args):
    return main([str(a) for a in args])


def table_rows(text, first_column):
    """The data rows (lists of cells) of a printed table whose header starts with ``first_column``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.split()[:1] == [first_column])
    rows = []
    for line in lines[start + 1 :]:
        if set(line.strip()) <= {"-"}:
            if rows:
                break
            continue
        rows.append(line.split())
    return rows


def rotation_deg(Ra, Rb):
    return math.degrees(math.acos(float(np.clip((np.trace(Ra @ Rb.T) - 1) / 2, -1, 1))))


# -- fit --------------------------------------------------------------------------------------


def test_fit_with_the_default_solver_from_rest(tmp_path, capsys):
    """A generated subject (not the rig: other proportions), 6 cameras at 200x150, level 7."""
    cams = tmp_path / "cameras.json"
    assert (
        cli(
            "cameras", "--layout", "sphere", "--count", 6, "--radius", 500, "--size", "200x150", "--out", cams
        )
        == 0
    )
    cameras = load_cameras(cams)
    subject = subjects.random_subject(6, forearm=False)
    q = make_pose(subject.rig, "point", 6, seed=11)
    save_masks(tmp_path / "masks", cameras, subjects.subject_masks(subject, q, cameras))
    length = subjects.matching_hand_length(subject)  # what a user who measured the hand would give
    capsys.readouterr()
    rc = cli(
        "fit", "--cameras", cams, "--masks", tmp_path / "masks", "--level", 7,
        "--hand-length", f"{length:.2f}", "--out", tmp_path / "est.json",
    )  # fmt: skip
    out = capsys.readouterr().out
    assert rc == 0 and out.startswith("level 7: ") and " lm fit " in out and "wrote" in out
    data = json.loads((tmp_path / "est.json").read_text())
    stats = data["stats"]
    assert data["rig"] == "hand31" and data["side"] == "R" and stats["solver"] == "lm"
    assert stats["level"] == 7 and stats["voxels"] > 0 and stats["iterations"] > 0 and stats["carve_ms"] > 0
    rig = load_rig(hand_length_mm=length)
    est = load_pose(tmp_path / "est.json", rig)
    surface = build_surface(rig)
    truth_kp = subjects.subject_keypoints(subject, q)
    finger = rig.dof_link != 0

    def errors(qe):
        kp = posed_keypoints(surface, forward_nb(rig, qe))
        return (
            float(np.abs(qe - q)[finger].mean()),
            rotation_deg(forward_nb(rig, qe)[0][:3, :3], forward_nb(subject.rig, q)[0][:3, :3]),
            float(np.linalg.norm(kp - truth_kp, axis=1).mean()),
        )

    fingers, rot, mpjpe = errors(est)
    fingers0, rot0, mpjpe0 = errors(rig.zero_pose())  # the start: the flat hand at the origin
    assert fingers0 > 30 and rot0 > 100 and mpjpe0 > 60  # (34.5 deg, 137 deg, 80 mm)
    # Measured over 16 fits from rest of this setup (subjects 0-15, every pose class): finger mean
    # error 0.7-11.0 deg, at most 0.52 of the start's (0.32 for pointing and fist, whose starts are
    # 34-45 deg off); rotation 0.6-6.5 deg from starts 45-174 deg off; keypoints 2.1-12.2 mm, at
    # most 0.19 of the start's. Bounds: half the start and 15 deg; 10 deg; a quarter and 16 mm.
    assert fingers <= 0.5 * fingers0 and fingers <= 15.0, (fingers, fingers0)
    assert rot <= 10.0, (rot, rot0)
    assert mpjpe <= 0.25 * mpjpe0 and mpjpe <= 16.0, (mpjpe, mpjpe0)


# -- table1 -----------------------------------------------------------------------------------


def test_table1_json_and_figures(tmp_path, capsys):
    assert cli("table1", "--json", "--out", tmp_path) == 0
    table = json.loads(capsys.readouterr().out)
    assert table["cameras"] == 4 and list(table["levels"]) == ["6", "7", "8", "9"]
    assert json.loads((tmp_path / "table1.json").read_text()) == table
    for name in ("fig8_error_per_iteration.png", "fig9_convergence_ratio.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for level, row in table["levels"].items():
        # The start is the flat hand: MP-2 50 deg off, MP-1 and PIP right. The README's table
        # (three runs) has MP-2 48-50, MP-1 0, PIP 0-2 at every level; the paper's own 22-50.
        # Bounds: MP-2 within a tenth of the start's error, MP-1 within 3, PIP within 5.
        assert abs(row["MP-2"] - 50) <= 5, (level, row)
        assert abs(row["MP-1"]) <= 3 and abs(row["PIP"]) <= 5, (level, row)
        assert row["ms"] > 0


# -- bench ------------------------------------------------------------------------------------


def test_bench_simulate(capsys):
    assert cli("bench", "simulate", "--repeats", 1) == 0
    rows = table_rows(capsys.readouterr().out, "views")
    assert [(r[0], r[1]) for r in rows] == [
        (v, s) for v in ("1", "4", "8") for s in ("320x240", "640x480", "1280x960")
    ]
    n = build_surface(load_rig()).n_vertices
    for r in rows:
        assert int(r[2]) == n and int(r[3]) > n  # a closed surface: about twice as many faces
        assert math.isfinite(float(r[4])) and float(r[4]) > 0


def test_bench_carve_prints_voxels_growing_with_level(monkeypatch, capsys):
    asked = {}
    full = bench_carve.run_bench_carve

    def smaller(**options):  # the command's levels 6-10 at 640x480 cost about 20 s
        asked.update(options)
        return full(levels=(6, 7, 8), counts=(4,), size=(320, 240), **options)

    monkeypatch.setattr(bench_carve, "run_bench_carve", smaller)
    assert cli("bench", "carve", "--repeats", 1) == 0
    assert asked == {"repeats": 1}  # the option reaches the benchmark
    rows = [[float(x) for x in r] for r in table_rows(capsys.readouterr().out, "cams")]
    assert [(r[0], r[1], r[2]) for r in rows] == [(4, 6, 8), (4, 7, 4), (4, 8, 2)]
    tests, full_nodes, partial, voxels = (np.array([r[k] for r in rows]) for k in (3, 5, 6, 7))
    assert np.all(np.diff(voxels) > 0) and np.all(np.diff(tests) > 0)
    # each level halves the voxel: the kept (dilated) hull shrinks towards the hand, never grows
    volume = voxels * np.array([r[2] for r in rows]) ** 3
    assert np.all(np.diff(volume) < 0)
    assert np.all(full_nodes + partial <= tests)
    for r in rows:
        ms, floor, ratio = r[8], r[9], r[10]
        # ms and floor are printed to 0.01, the ratio to 0.1: allow what those roundings can move it
        tol = (ms / floor) * (0.005 / ms + 0.005 / floor) + 0.051
        assert ms > 0 and floor > 0 and ratio == pytest.approx(ms / floor, abs=tol)


def test_bench_policy(capsys):
    assert cli("bench", "policy") == 0
    rows = table_rows(capsys.readouterr().out, "lvl")
    assert [(r[0], r[2]) for r in rows] == [(str(lv), p) for lv in (6, 7, 8, 9) for p in ("keep", "drop")]
    keep = {int(r[0]): r for r in rows if r[2] == "keep"}
    drop = {int(r[0]): r for r in rows if r[2] == "drop"}
    for lv in (6, 7, 8, 9):
        # keep is conservative (the README: 99.94 % or more inside, at most 0.01 mm out), drop eroded
        assert float(keep[lv][5].rstrip("%")) >= 99.9 and float(keep[lv][6]) <= 0.05
        assert int(drop[lv][3]) < int(keep[lv][3]) and float(drop[lv][5].rstrip("%")) < 99.0
    for a, b in zip((6, 7, 8), (7, 8, 9)):  # finer: keep shrinks onto the hand, drop grows into it
        assert float(keep[b][4]) < float(keep[a][4]) and float(drop[b][4]) > float(drop[a][4])
        assert int(keep[b][3]) > int(keep[a][3])


def test_bench_track(monkeypatch, capsys):
    """The first 6 frames of the 120-frame motion (the open hand), 6 cameras at 320x240, level 7."""
    n = 6
    whole = synth_motion.motion
    monkeypatch.setattr(
        synth_motion, "motion", lambda rig, n_frames=120, **kw: whole(rig, 120, **kw)[:n_frames]
    )
    monkeypatch.setattr(bench_track, "LAYOUT", ("sphere", 6, 500.0, 320, 240))
    monkeypatch.setattr(bench_track, "N_FRAMES", n)
    monkeypatch.setattr(
        bench_track,
        "run_bench_track",
        functools.partial(bench_track.run_bench_track, levels=(7,), n_frames=n),
    )
    assert cli("bench", "track") == 0
    out = capsys.readouterr().out
    assert out.startswith(f"bench track: {n}-frame simulated motion") and "6 cameras 320x240" in out
    (row,) = table_rows(out, "lvl")
    level, vox, fps, read_ms, carve_ms, wait_ms, fit_ms, err, worst, kp = (float(x) for x in row[:10])
    lost, recovered = int(row[12]), int(row[13])
    assert (level, vox) == (7, 4) and fps > 0 and read_ms > 0 and carve_ms > 0 and fit_ms > 0
    assert wait_ms >= 0  # the tracker waiting for the frame read and carved ahead
    # a track that never moves from rest scores these (the fingers' slight flexion, the drift)
    rig = load_rig()
    surface = build_surface(rig)
    truth = whole(rig, 120)[:n]
    finger = rig.dof_link != 0
    err0 = float(np.abs(truth)[:, finger].mean())
    kp_rest = posed_keypoints(surface, forward_nb(rig, rig.zero_pose()))
    kp0 = float(
        np.mean(
            [
                np.linalg.norm(posed_keypoints(surface, forward_nb(rig, q)) - kp_rest, axis=1).mean()
                for q in truth
            ]
        )
    )
    assert err0 > 2 and kp0 > 8  # (2.16 deg, 8.2 mm)
    # Measured with 4, 6 and 8 cameras at 200x150 and 6 at 320x240: mean finger error 0.53-1.38 deg
    # (at most 0.64 of the rest's), worst frame 0.69-1.86, keypoints 0.26-0.56 mm (at most 0.07 of
    # the rest's), no frame lost. Bounds: 0.8 of the rest's error and 1.5 deg; a quarter of the
    # rest's keypoint error and 2 mm; worst frame 3 deg.
    assert err <= 0.8 * err0 and err <= 1.5 and worst <= 3.0, row
    assert kp <= 0.25 * kp0 and kp <= 2.0, row
    assert lost == 0 and recovered == 0
    # the poses' fingerprint: the sha256 of the tracked poses, the same on a second run (determinism)
    sha = row[14]
    assert len(sha) == 12 and int(sha, 16) >= 0
    assert bench_track.run_bench_track()[0]["poses_sha"] == sha


def test_bench_accuracy_smallest_run(tmp_path, capsys):
    seed = 0
    args = ["--poses", 1, "--cameras", 4, "--levels", 6, "--noises", "clean", "--solvers", "lm", "torque"]
    assert cli("bench", "accuracy", *args, "--inits", "track", "--seed", seed, "--out", tmp_path) == 0
    out = capsys.readouterr().out
    assert "   4   6 clean  lm     track |" in out and "   4   6 clean  torque track |" in out
    results = list(csv.DictReader((tmp_path / "results.csv").open()))
    fits = list(csv.DictReader((tmp_path / "fits.csv").open()))
    assert [(r["solver"], r["init"], r["n"]) for r in results] == [
        ("lm", "track", "1"),
        ("torque", "track", "1"),
    ]
    assert [f["solver"] for f in fits] == ["lm", "torque"]
    assert set(r["cameras"] for r in results) == {"4"} and set(r["level"] for r in results) == {"6"}
    assert (tmp_path / "pck_4cams_level6_clean.png").read_bytes()[:4] == b"\x89PNG"
    # The start, as accuracy.run draws it for condition 0, pose 0: the truth moved as between
    # two frames (engine.bench.accuracy.tracking_init).
    rig = load_rig()
    surface = build_surface(rig)
    q = pose_set(rig, 1, seed=seed, surface=surface)[0][0]
    cams = make_layout("sphere", 4, 500.0, 640, 480)
    masks = simulate(rig, q, cams, surface)
    q0 = bench_accuracy.tracking_init(rig, q, np.random.default_rng([seed, 1000, 0]), surface)
    start = bench_accuracy.fit_metrics(rig, surface, q, q0, masks, cams)
    mpjpe0, iou0 = float(start["kp_err"].mean()), float(start["iou"])
    fit = {f["solver"]: f for f in fits}
    # Measured over seeds 0-5: the start's MPJPE 4.2-11.7 mm and IoU 0.70-0.85; lm's MPJPE at most
    # 0.36 of the start's and IoU 0.92-0.99 (a gain of 0.15 or more); torque's MPJPE 0.31-0.68 of
    # the start's, IoU above the start's in every case. Bounds: lm half the start's MPJPE and IoU
    # 0.05 above it and at least 0.9; torque 0.85 of the start's MPJPE and an IoU above it.
    assert float(fit["lm"]["mpjpe"]) <= 0.5 * mpjpe0, (fit["lm"], mpjpe0)
    assert float(fit["lm"]["iou"]) >= max(0.9, iou0 + 0.05), (fit["lm"], iou0)
    assert float(fit["torque"]["mpjpe"]) <= 0.85 * mpjpe0, (fit["torque"], mpjpe0)
    assert float(fit["torque"]["iou"]) > iou0, (fit["torque"], iou0)


def test_bench_repeats_must_be_positive(capsys):
    assert cli("bench", "simulate", "--repeats", 0) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --repeats must be at least 1") and err.count("\n") == 1
