"""``python -m engine shape`` and ``track --adapt-shape`` end to end on the rig's own hand (its
shape must come back near 1.0), and their bad input refused: one line on stderr, exit 2, nothing
written."""

import numpy as np
import pytest

from engine.cameras.camera import make_layout, save_cameras
from engine.cli import main
from engine.model.rig import load_rig
from engine.synth.motion import calibration_motion, render_sequence


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    d = tmp_path_factory.mktemp("shape_cli")
    cams = make_layout("sphere", 8, 500.0, 640, 480)
    save_cameras(d / "cameras.json", cams)
    rig = load_rig()
    render_sequence(rig, calibration_motion(rig, 4), cams, d / "masks")
    return d


def _args(d, *extra):
    return [
        "shape",
        "--cameras",
        d / "cameras.json",
        "--masks",
        d / "masks",
        "--frames",
        "1-4",
        "--level",
        "6",
        "--forearm",
        "off",
        "--hand-length-mm",
        "189",
        "--max-frames",
        "3",
        "--iterations",
        "2",
        *extra,
    ]


def test_shape_writes_a_rig_that_loads(capture, tmp_path, capsys):
    out = tmp_path / "me.toml"
    assert main([str(a) for a in _args(capture, "--out", out)]) == 0
    text = capsys.readouterr().out
    assert "hand length" in text and "wrote" in text and "index  length" in text
    mine, ref = load_rig(out), load_rig()
    np.testing.assert_allclose(mine.lengths, ref.lengths, rtol=0.03)
    np.testing.assert_allclose(mine.radius, ref.radius, rtol=0.10)
    assert load_rig(out, forearm=True).has_forearm


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--frames", "1-2"], "at least 3"),
        (["--hand-length-mm", "20"], "100-300"),
        (["--max-frames", "2"], "max-frames"),
        (["--level", "0"], "level"),
        (["--rig", "nosuchrig"], "not found"),
        (["--frames", "1-9"], "missing"),
        (["--bogus"], "unrecognized"),
    ],
)
def test_shape_refuses_bad_input(capture, tmp_path, capsys, extra, message):
    out = tmp_path / "x.toml"
    assert main([str(a) for a in _args(capture, "--out", out, *extra)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_shape_refuses_bad_outputs(capture, tmp_path, capsys):
    existing = tmp_path / "old.toml"
    existing.write_text("keep")
    for out, message in (
        (existing, "exists"),
        (tmp_path / "x.txt", ".toml"),
        (tmp_path / "no" / "x.toml", "does not exist"),
    ):
        assert main([str(a) for a in _args(capture, "--out", out)]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1
    assert existing.read_text() == "keep"
    assert (
        main(
            [
                str(a)
                for a in [
                    "shape",
                    "--cameras",
                    tmp_path / "none.json",
                    "--masks",
                    capture / "masks",
                    "--out",
                    tmp_path / "y.toml",
                ]
            ]
        )
        == 2
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.toml"]


def test_track_adapt_shape(capture, tmp_path, capsys):
    poses, rigfile = tmp_path / "poses.jsonl", tmp_path / "adapted.toml"
    args = [
        "track",
        "--cameras",
        capture / "cameras.json",
        "--masks",
        capture / "masks",
        "--frames",
        "1-4",
        "--level",
        "6",
        "--forearm",
        "off",
        "--no-progress",
        "--adapt-shape",
        "3",
        "--shape-out",
        rigfile,
        "--out",
        poses,
    ]
    assert main([str(a) for a in args]) == 0
    out = capsys.readouterr().out
    assert "shape over frames 1-3" in out and "tracked 4 frames" in out
    assert len(poses.read_text().splitlines()) == 4
    np.testing.assert_allclose(load_rig(rigfile).lengths, load_rig().lengths, rtol=0.03)
    bad = [
        "track",
        "--cameras",
        capture / "cameras.json",
        "--masks",
        capture / "masks",
        "--frames",
        "1-4",
        "--forearm",
        "off",
        "--adapt-shape",
        "9",
        "--out",
        tmp_path / "p2.jsonl",
    ]
    assert main([str(a) for a in bad]) == 2
    assert "--adapt-shape 9" in capsys.readouterr().err
    # a refusal after the shape's fit (here: the poses' output under a file) leaves no rig file
    (tmp_path / "file").write_text("x")
    late = [*args[:-4], "--shape-out", tmp_path / "late.toml", "--out", tmp_path / "file" / "p.jsonl"]
    assert main([str(a) for a in late]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not (tmp_path / "late.toml").exists()


def test_shape_estimates_the_hand_length_when_not_given(capture, tmp_path, capsys):
    args = [a for a in _args(capture, "--out", tmp_path / "me.toml")]
    k = args.index("--hand-length-mm")
    del args[k : k + 2]
    assert main([str(a) for a in args]) == 0
    assert load_rig(tmp_path / "me.toml").hand_length_mm == pytest.approx(189.0, rel=0.02)
