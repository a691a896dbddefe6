"""The peer benchmark's engine side: the detections file is read and checked, exact 2-D keypoints
triangulate to the subject's own 3-D keypoints, and the product never imports the peer."""

import ast
import json

import numpy as np
import pytest

from engine.bench.peer import peer_keypoints
from engine.bench.peer_io import (
    DETECTIONS_FORMAT,
    read_detections,
    read_manifest,
    views_of_pose,
    write_manifest,
)
from engine.cameras.camera import make_layout
from engine.errors import HandHullError
from engine.synth.poses import make_pose
from engine.synth.subjects import random_subject, subject_keypoints
from tests.helpers import ROOT

NAMES = [f"cam{k + 1:02d}" for k in range(4)]


@pytest.fixture(scope="module")
def scene():
    cams = make_layout("sphere", 4, 500.0, 640, 480)
    sub = random_subject(3, forearm=False)
    q = make_pose(sub.rig, "natural", 0, 0)
    return cams, sub, q, subject_keypoints(sub, q)


def _manifest(tmp_path, poses=(0, 1)):
    m = {
        "kind": "proportions",
        "seed": 0,
        "side": "R",
        "width": 640,
        "height": 480,
        "cameras": "cameras.json",
        "keypoints": [str(i) for i in range(21)],
        "poses": [
            {
                "pose": j,
                "class": "natural",
                "index": j,
                "subject": "s",
                "wrist_deg": [0, 0],
                "images": {n: f"pose{j:03d}/{n}.png" for n in NAMES},
            }
            for j in poses
        ],
    }
    write_manifest(tmp_path, m)
    return read_manifest(tmp_path)


def _write(tmp_path, views):
    p = tmp_path / "det.json"
    p.write_text(json.dumps({"format": DETECTIONS_FORMAT, "detector": "test", "views": views}))
    return p


def _views(uv_by_cam, pose=0, found=NAMES):
    out = []
    for k, n in enumerate(NAMES):
        v = {"pose": pose, "camera": n, "found": n in found}
        if n in found:
            v.update(score=0.9, handedness="Right" if k != 1 else "Left", keypoints_px=uv_by_cam[k].tolist())
        out.append(v)
    return out


def test_exact_detections_triangulate_to_the_subjects_keypoints(tmp_path, scene):
    cams, _, _, truth = scene
    manifest = _manifest(tmp_path, poses=(0,))
    uv = np.array([c.project(truth) for c in cams])  # (4, 21, 2) pixels
    det = read_detections(_write(tmp_path, _views(uv)), manifest)
    assert set(det) == {(0, n) for n in NAMES}
    assert np.array_equal(det[(0, "cam03")][0], uv[2]) and det[(0, "cam03")][1:] == (0.9, "Right")
    X, found, used = peer_keypoints(det, 0, cams)
    assert found == 4 and (used == 4).all()
    assert np.allclose(X, truth, atol=1e-6)
    # only the views whose handedness is right: camera 2 says Left
    X, found, used = peer_keypoints(det, 0, cams, handedness="Right")
    assert found == 3 and (used == 3).all() and np.allclose(X, truth, atol=1e-6)


def test_views_not_found_are_missing_and_one_view_gives_nothing(tmp_path, scene):
    cams, _, _, truth = scene
    manifest = _manifest(tmp_path, poses=(0,))
    uv = np.array([c.project(truth) for c in cams])
    det = read_detections(_write(tmp_path, _views(uv, found=("cam02",))), manifest)
    assert det[(0, "cam01")] is None
    p, w = views_of_pose(det, 0, NAMES)
    assert np.isnan(p[[0, 2, 3]]).all() and np.array_equal(p[1], uv[1]) and list(w) == [0, 0.9, 0, 0]
    X, found, used = peer_keypoints(det, 0, cams)
    assert found == 1 and np.isnan(X).all() and not used.any()


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda v: v.pop(), "missing, first pose 0 camera 'cam04'"),
        (lambda v: v.append(dict(v[0])), "appears twice"),
        (lambda v: v[0].update(camera="cam99"), "not in the render manifest"),
        (lambda v: v[0].update(keypoints_px=v[0]["keypoints_px"][:20]), "21 pairs"),
        (lambda v: v[0]["keypoints_px"][3].__setitem__(0, float("nan")), "21 pairs"),
        (lambda v: v[0].update(score=1.5), "'score' must be a number in 0..1"),
        (lambda v: v[0].update(found="yes"), "'found' must be true or false"),
        (lambda v: v[0].update(handedness="left"), "'handedness'"),
        (lambda v: v[0].pop("pose"), "integer 'pose'"),
    ],
)
def test_a_malformed_detections_file_is_refused_naming_the_view(tmp_path, scene, change, message):
    cams, _, _, truth = scene
    manifest = _manifest(tmp_path, poses=(0,))
    views = _views(np.array([c.project(truth) for c in cams]))
    change(views)
    with pytest.raises(HandHullError, match=message.replace("(", r"\(").replace(")", r"\)")):
        read_detections(_write(tmp_path, views), manifest)


def test_a_wrong_file_or_manifest_is_refused(tmp_path):
    with pytest.raises(HandHullError, match="render.json not found"):
        read_manifest(tmp_path / "nothing")
    (tmp_path / "render.json").write_text(json.dumps({"format": "x"}))
    with pytest.raises(HandHullError, match="bench peer --render"):
        read_manifest(tmp_path)
    manifest = _manifest(tmp_path)
    p = tmp_path / "x.json"
    p.write_text(json.dumps({"format": "other", "views": []}))
    with pytest.raises(HandHullError, match=DETECTIONS_FORMAT):
        read_detections(p, manifest)
    with pytest.raises(HandHullError, match="not found"):
        read_detections(tmp_path / "none.json", manifest)


def test_the_product_never_imports_the_peer():
    """mediapipe lives in .venv-peer: no module of the engine, the add-on or the tests imports it."""
    hits = []
    for top in ("engine", "addon", "tests"):
        for path in sorted((ROOT / top).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    names = [node.module]
                hits += [
                    f"{path.relative_to(ROOT)}: {n}"
                    for n in names
                    if n.split(".")[0] in ("mediapipe", "bench")
                ]
    assert hits == []
    reqs = (ROOT / "requirements.txt").read_text()
    assert "mediapipe" not in reqs and "mediapipe==" in (ROOT / "bench/peer/requirements.txt").read_text()


def test_the_command_needs_one_step_and_names_a_missing_folder(tmp_path, capsys):
    from engine.cli import main

    assert main(["bench", "peer"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--render DIR or --score DIR" in err
    assert main(["bench", "peer", "--render", str(tmp_path), "--score", str(tmp_path)]) == 2
    assert "--render DIR or --score DIR" in capsys.readouterr().err
    assert main(["bench", "peer", "--score", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "render.json not found" in err


def test_render_writes_the_views_and_a_manifest_the_scoring_reads(tmp_path):
    import cv2

    from engine.bench.peer import render_peer_views
    from engine.bench.subjects import make_subject_for
    from engine.cameras.camera import load_cameras

    m = render_peer_views(
        tmp_path, kind="proportions", n_poses=2, seed=5, n_cameras=2, width=160, height=120, verbose=False
    )
    assert read_manifest(tmp_path) == {"format": "handhull-peer-render/1", **m}
    assert [p["class"] for p in m["poses"]] == ["natural", "natural"] and m["keypoints"][0] == "wrist"
    assert [c.name for c in load_cameras(tmp_path / "cameras.json")] == ["cam01", "cam02"]
    for p in m["poses"]:
        assert p["subject"] == make_subject_for("proportions", 5, p["pose"]).name
        for rel in p["images"].values():
            img = cv2.imread(str(tmp_path / rel))[:, :, ::-1].astype(int)  # RGB
            assert img.shape == (120, 160, 3)
            skin = (img[..., 0] > img[..., 1] + 10) & (img[..., 1] > img[..., 2])
            assert 100 < skin.sum() < 0.6 * skin.size  # a hand on the background
    with pytest.raises(HandHullError, match="unknown subject kind"):
        render_peer_views(tmp_path, kind="robot", n_poses=1)
