"""The subject rows of the accuracy benchmark (engine/bench/subjects.py): hands that are not the rig,
scored against their own keypoints; a reduced run whose table is well formed."""

from collections import Counter

import numpy as np
import pytest

from engine.bench import subjects as B
from engine.cameras.camera import make_layout
from engine.cli import build_parser, main
from engine.errors import HandHullError
from engine.model.rig import load_rig
from engine.model.surface import build_surface
from engine.synth import subjects as S
from engine.synth.poses import CLASSES, make_pose
from engine.synth.raster import simulate
from engine.synth.subjects import WRIST_LIMITS_DEG, matching_hand_length

CAMS = make_layout("sphere", 8, 500.0, 160, 120)


def test_kinds_share_one_generated_hand_per_pose():
    rig = load_rig()
    plain = B.make_subject_for("rig", 0, 3)
    assert not plain.forearm and not plain.organic
    assert np.array_equal(plain.rig.lengths, rig.lengths) and np.array_equal(plain.rig.radius, rig.radius)
    hands = {k: B.make_subject_for(k, 0, 3) for k in ("proportions", "forearm", "organic", "organic_cut")}
    flags = {k: (s.forearm, s.organic) for k, s in hands.items()}
    assert flags == {
        "proportions": (False, False),
        "forearm": (True, False),
        "organic": (True, True),
        "organic_cut": (False, True),
    }
    for s in hands.values():  # the same proportions: rows of one seed differ by what the kind adds
        assert np.array_equal(s.rig.lengths, hands["proportions"].rig.lengths)
    other_pose = B.make_subject_for("proportions", 0, 4)
    held_out = B.make_subject_for("proportions", B.HELD_OUT_SEED, 3)
    for s in (other_pose, held_out):
        assert not np.allclose(s.rig.lengths, hands["proportions"].rig.lengths)
    assert B.HELD_OUT_SEED != 0
    with pytest.raises(HandHullError, match="unknown subject kind"):
        B.make_subject_for("glove", 0, 0)


def test_the_default_pose_mix_is_two_natural_to_one_of_each_older_class():
    plan = B.pose_plan(21)
    counts = Counter(c for c, _ in plan)
    assert counts == {"natural": 14, **{c: 1 for c in CLASSES}}
    assert [i for c, i in plan if c == "natural"] == list(range(14))  # no natural pose repeats
    assert [c for c, _ in B.pose_plan(3, ("fist",))] == ["fist"] * 3
    with pytest.raises(HandHullError, match="unknown pose class"):
        B.pose_plan(2, ("natural", "claw"))


def test_an_organic_forearm_across_the_box_is_built():
    """The organic rows need every orientation: a 210 mm hand with its forearm along the world's
    diagonal spans 88 M voxels of 1 mm, which the dense grid refused (over 60 M points); the blocked
    field builds it, closed and outward."""
    sub = S.make_subject(hand_length_mm=210.0, forearm=True, organic=True)
    q = sub.rig.zero_pose()
    q[3:6] = (35.0, 0.0, 45.0)
    verts, faces = S.subject_mesh(sub, q)
    assert np.prod(np.ptp(verts, axis=0)) > 60e6
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    keys = edges[:, 0].astype(np.int64) * len(verts) + edges[:, 1]
    assert (np.unique(keys, return_counts=True)[1] == 2).all()  # closed: the seams are welded
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    assert np.einsum("ij,ij->i", a, np.cross(b, c)).sum() > 0


def test_the_peer_benchmarks_held_out_pose_33_is_built(monkeypatch):
    """bench peer --held-out --poses 42 stopped at pose 33 (a natural pose, forearm across the
    box): its blocks take 60.2 M grid points, over the old 60 M limit; the limit bounds the time
    only (memory is one block's), and the pose meshes in a few seconds."""
    from engine.bench.peer import _pose_truth

    cls, index = B.pose_plan(42, B.POSE_MIX)[33]
    subject, q, wrist = _pose_truth("organic", 2012, 33, cls, index)
    with monkeypatch.context() as m:
        m.setattr(S, "ORGANIC_MAX_POINTS", 60_000_000)
        with pytest.raises(HandHullError, match="too large"):
            S.subject_mesh(subject, q, wrist)
    verts, faces = S.subject_mesh(subject, q, wrist)
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    keys = edges[:, 0].astype(np.int64) * len(verts) + edges[:, 1]
    assert (np.unique(keys, return_counts=True)[1] == 2).all()  # closed


def test_wrist_angles_are_seeded_and_anatomical():
    a = [B.wrist_angles(0, j) for j in range(50)]
    assert a == [B.wrist_angles(0, j) for j in range(50)]
    (f0, f1), (d0, d1) = WRIST_LIMITS_DEG
    for flex, dev in a:
        assert B.WRIST_FLEX_DEG[0] <= flex <= B.WRIST_FLEX_DEG[1] and f0 <= flex <= f1
        assert B.WRIST_DEV_DEG[0] <= dev <= B.WRIST_DEV_DEG[1] and d0 <= dev <= d1
    assert np.ptp([f for f, _ in a]) > 30.0


def test_scores_are_against_the_subjects_own_keypoints():
    plain = B.make_subject_for("rig", 0, 0)
    fit_rig = B.MODELS["default"](plain, False)
    surf = build_surface(fit_rig)
    q = make_pose(plain.rig, "natural", 0, surface=surf)
    masks = simulate(fit_rig, q, CAMS, surf)
    m = B.score(fit_rig, surf, q, plain, q, masks, CAMS)
    assert m["angle_err"].shape == (25,) and m["kp_err"].shape == (21,)
    assert m["kp_err"].max() < 1e-9 and m["angle_err"].max() == 0.0 and m["rot_err"] < 1e-6
    assert m["iou"] == 1.0

    other = B.make_subject_for("proportions", 0, 0)
    fit_rig = B.MODELS["default"](other, False)
    assert fit_rig.hand_length_mm == pytest.approx(matching_hand_length(other))
    surf = build_surface(fit_rig)
    q = make_pose(other.rig, "natural", 0, surface=build_surface(other.rig))
    m = B.score(fit_rig, surf, q, other, q, masks, CAMS)
    # the right pose vector on the wrong hand: no angle error, but the keypoints are the subject's,
    # so the fingertips are off by the proportions (segments +-10 %: several mm) and the wrist is not
    assert m["angle_err"].max() == 0.0
    assert m["kp_err"][0] < 1e-9 and 1.0 < m["kp_err"].mean() < 15.0 and m["kp_err"].max() > 3.0


def test_shape_errors_are_against_the_subjects_own_capsules():
    from engine.bench.subject_table import format_shape_table, shape_errors
    from engine.shape import HandShape

    subject = B.make_subject_for("organic", 0, 1)
    default = B.MODELS["default"](subject, True)
    # the subject's own factors as a shape (a digit's factor, each link's own on top): no error
    th = {
        d: float(np.mean([v for k, v in subject.thickness_scale.items() if k.startswith(d + ".")]))
        for d in S.DIGITS
    }
    th.update(
        {k: v / th[k.split(".")[0]] for k, v in subject.thickness_scale.items() if k.split(".")[0] in th}
    )
    seg = {k: v for k, v in subject.segment_scale.items() if k.split(".")[0] in S.DIGITS}
    own = HandShape(subject.rig.hand_length_mm, seg, th, subject.palm_width).rig(forearm=True)
    e = shape_errors(subject, own, default)
    assert e["n_links"] == 19 and e["length_within_3pct"] == 19
    assert e["length_max_pct"] < 1e-9 and e["thickness_max_pct"] < 1e-9
    assert abs(e["palm_width_pct"]) < 1e-9 and abs(e["hand_length_pct"]) < 1e-9
    # the default rig at the right length: its proportions are the subject's factors' spread
    d = shape_errors(subject, default, default)
    assert d["length_median_pct"] == d["default_length_median_pct"] > 1.0
    assert d["thickness_median_pct"] == d["default_thickness_median_pct"] > 1.0
    assert abs(d["hand_length_pct"]) < 0.5
    text = format_shape_table(
        [{"kind": "organic", "subject": subject.name, "forearm": True, "fit_s": 1.0, **e}] * 2
    )
    assert len(text.splitlines()) == 4 and "median of 2" in text


def test_the_shape_table_gives_each_links_signed_error(tmp_path):
    """The per-link table of the shape fits (a bias shows as the same sign on every subject): a
    shape whose middle phalanx of the middle finger is 5 % longer and whose little finger is 4 %
    thicker than the subject's reads +5 and +4 there, 0 elsewhere, and lands in shape_links.csv."""
    from engine.bench.subject_table import format_link_table, shape_errors, write_outputs
    from engine.shape import HandShape

    subject = B.make_subject_for("proportions", 0, 2)
    seg = {k: v for k, v in subject.segment_scale.items() if k.split(".")[0] in S.DIGITS}
    seg["middle.mid"] *= 1.05
    th = {k: v for k, v in subject.thickness_scale.items() if k.split(".")[0] in S.DIGITS}
    th["little"] = 1.04
    e = shape_errors(
        subject, HandShape(subject.rig.hand_length_mm, seg, th, subject.palm_width).rig(), subject.rig
    )
    links = e["links"]
    assert len(links) == 19
    for n, (le, te) in links.items():
        assert le == pytest.approx(5.0 if n == "middle.mid" else 0.0, abs=1e-9), n
        assert te == pytest.approx(4.0 if n.startswith("little.") else 0.0, abs=1e-9), n
    rows = [{"kind": "proportions", "subject": subject.name, "forearm": False, "fit_s": 1.0, **e}] * 2
    text = format_link_table(rows)
    line = next(x for x in text.splitlines() if x.split()[0] == "middle.mid")
    assert line.split("|")[1].strip() == "+5.0"
    write_outputs([], [], tmp_path, rows)
    csv_rows = (tmp_path / "shape_links.csv").read_text().splitlines()
    assert len(csv_rows) == 1 + 2 * 19 and any(",middle.mid,5.0," in r for r in csv_rows)


def test_a_forearm_fit_is_scored_on_the_hand_alone():
    sub = B.make_subject_for("forearm", 0, 0)
    q = make_pose(sub.rig, "open", 0, surface=build_surface(sub.rig))
    arm = B.MODELS["default"](sub, True)
    assert arm.n_dofs == len(q) + 2
    surf = build_surface(arm)
    masks = simulate(arm, np.concatenate([q, [0.0, 0.0]]), CAMS, surf)
    plain = B.score(
        B.MODELS["default"](sub, False),
        build_surface(B.MODELS["default"](sub, False)),
        q,
        sub,
        q,
        masks,
        CAMS,
    )
    for wrist in ((0.0, 0.0), (40.0, -15.0)):  # the wrist DOFs are not scored, and move no keypoint
        m = B.score(arm, surf, np.concatenate([q, wrist]), sub, q, masks, CAMS)
        assert m["angle_err"].shape == (25,) and m["angle_err"].max() == 0.0
        assert np.allclose(m["kp_err"], plain["kp_err"], atol=1e-9)


def test_summary_counts_failures_wrong_lost_and_silent():
    def fit(deg, mm, lost):
        return {
            "angle_err": np.full(25, deg),
            "kp_err": np.full(21, mm),
            "rot_err": 1.0,
            "iou": 0.9,
            "ms": 10.0,
            "cpu_ms": 4.0 * deg,
            "lost": lost,
        }

    s = B.summarise([fit(1.0, 2.0, False), fit(15.0, 30.0, True), fit(12.0, 5.0, False)])
    assert s["ms_median"] == 10.0 and s["cpu_ms_median"] == 48.0  # medians of the fits' times
    assert s["n"] == 3 and s["angle_median"] == 12.0 and s["angle_p90"] == 15.0
    assert s["failed_gt20mm"] == 1 and s["wrong_gt10deg"] == 2
    assert s["lost"] == 1 and s["silent"] == 1  # the wrong one not flagged lost is silent
    s = B.summarise([fit(1.0, 2.0, None), fit(15.0, 30.0, None)])
    assert s["lost"] is None and s["silent"] is None  # the result carries no flag: not reported


@pytest.fixture(scope="module")
def reduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("subjects")
    rows, fits = B.run_subjects(
        kinds=("rig", "forearm"),
        n_poses=2,
        inits=("truth", "track"),
        forearms=("off", "on", "auto"),
        n_cameras=8,
        level=6,
        noise_px=0,
        width=160,
        height=120,
        out=out,
        verbose=False,
    )
    return rows, fits, out


def test_a_reduced_run_gives_a_well_formed_table(reduced):
    rows, fits, out = reduced
    assert [(r["kind"], r["forearm"], r["init"]) for r in rows] == [
        (k, arm, i) for k in ("rig", "forearm") for arm in ("off", "on", "auto") for i in ("truth", "track")
    ]
    for r in rows:
        assert list(r) == B.COLUMNS and r["n"] == 2 and r["model"] == "default" and r["solver"] == "lm"
        assert r["lost"] is None or 0 <= r["lost"] <= 2
        assert 0.0 <= r["iou"] <= 1.0 and np.isfinite(r["ms_median"])
        assert r["cpu_ms_median"] > 0.0
    assert (out / "subjects.csv").read_text().splitlines()[0].split(",") == B.COLUMNS
    assert len((out / "subjects.csv").read_text().splitlines()) == 1 + 12
    assert len((out / "subject_fits.csv").read_text().splitlines()) == 1 + 24
    table = B.format_table(rows).splitlines()
    assert len(table) == 13 and all(line.startswith(r["kind"]) for line, r in zip(table[1:], rows))
    assert {f["class"] for f in fits} == {"natural"}
    # only the right hand length: the fit's rig is as long as the subject's hand
    assert all(f["fit_hand_mm"] == pytest.approx(f["hand_mm"], abs=0.01) for f in fits)
    assert {f["hand_mm"] for f in fits if f["kind"] == "forearm"} != {
        f["hand_mm"] for f in fits if f["kind"] == "rig"
    }


def test_the_rig_itself_scores_zero_from_the_truth(reduced):
    rows, fits, _ = reduced
    by = {(r["kind"], r["init"]): r for r in rows if r["forearm"] == "off"}
    # exact masks of the rig's own hand, started at the truth: the fit stays within the pixel
    # steps of 160x120 images (measured 0.31 mm, finger median 0.4-0.6 deg on seeds 0 and 5)
    assert by["rig", "truth"]["mpjpe_mean"] < 1.0 and by["rig", "truth"]["angle_median"] < 1.5
    assert by["rig", "truth"]["iou"] > 0.95
    assert by["rig", "track"]["failed_gt20mm"] == 0 and by["rig", "track"]["mpjpe_mean"] < 5.0  # 0.4-1.3
    # the forearm subject is another hand (other proportions, an arm the rig does not have): even
    # from its own truth the default rig cannot reach the rig's zero, and its silhouettes hold an
    # arm the fit leaves unexplained (measured 3.4-3.7 mm, IoU 0.58-0.66)
    assert by["forearm", "truth"]["mpjpe_mean"] > by["rig", "truth"]["mpjpe_mean"] + 1.0
    assert by["forearm", "truth"]["iou"] < by["rig", "truth"]["iou"] - 0.1


def test_forearm_modes_fit_the_arm_when_it_is_there(reduced):
    rows, fits, _ = reduced
    arm_on = {(f["kind"], f["forearm"]) for f in fits if f["arm_on"]}
    # auto: on for the subject whose arm leaves the pictures, off for the rig's own hand
    assert arm_on == {("rig", "on"), ("forearm", "on"), ("forearm", "auto")}
    by = {(r["kind"], r["forearm"], r["init"]): r for r in rows}
    for init in ("truth", "track"):
        # the rig's forearm explains the subject's arm (IoU measured 0.58 off, 0.92 on)
        assert by["forearm", "on", init]["iou"] > by["forearm", "off", init]["iou"] + 0.2
        for k in B.COLUMNS[5:]:  # auto decided as on and off did: the same fits
            timing = k in ("ms_median", "cpu_ms_median")
            assert by["forearm", "auto", init][k] == by["forearm", "on", init][k] or timing
            assert by["rig", "auto", init][k] == by["rig", "off", init][k] or timing


def test_cli_options_of_the_subject_rows(capsys):
    a = build_parser().parse_args(
        [
            "bench",
            "accuracy",
            "--subjects",
            "rig,forearm",
            "--held-out",
            "--mask-noise-px",
            "1",
            "--forearm",
            "off",
            "auto",
        ]
    )
    assert a.subjects == ("rig", "forearm") and a.held_out and a.mask_noise_px == 1
    assert a.forearm == ["off", "auto"]
    assert build_parser().parse_args(["bench", "accuracy", "--subjects", "all"]).subjects == B.SUBJECT_KINDS
    for argv, msg in (
        (["--subjects", "rig", "--seed", "1", "--held-out"], "not both"),
        (["--subjects", "rig", "--cameras", "4", "8"], "one camera"),
        (["--subjects", "rig", "--noises", "clean"], "--mask-noise-px"),
        (["--mask-noise-px", "1"], "add --subjects"),
        (["--forearm", "on"], "add --subjects"),
        (["--inits", "truth"], "add --subjects"),
        (["--subjects", "rig,glove"], "unknown kind 'glove'"),
    ):
        assert main(["bench", "accuracy", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert msg in err and len(err.splitlines()) == 1
    with pytest.raises(HandHullError, match="poses must be an integer"):
        B.run_subjects(kinds=("rig",), n_poses=0, out=None, verbose=False)
