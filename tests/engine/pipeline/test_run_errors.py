"""``python -m engine run`` refuses bad input with one line on stderr and exit 2, before it writes
anything; the options are the same in the TOML file and as flags; one frame-range syntax on every
command that takes frames."""

import cv2
import numpy as np
import pytest

from engine.cameras.camera import make_layout, save_cameras
from engine.cli import build_parser, main
from engine.pipeline import options as opt

W, H, N = 64, 48, 4


@pytest.fixture
def capture(tmp_path):
    """Two cameras' tiny videos and plates, their cameras.json and a config naming them."""
    cams = make_layout("ring", 2, 330.0, W, H)
    (tmp_path / "videos").mkdir()
    (tmp_path / "plates").mkdir()
    rng = np.random.default_rng(0)
    for c in cams:
        vw = cv2.VideoWriter(
            str(tmp_path / "videos" / f"{c.name}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H)
        )
        for _ in range(N):
            vw.write(rng.integers(0, 255, (H, W, 3), dtype=np.uint8))
        vw.release()
        cv2.imwrite(str(tmp_path / "plates" / f"{c.name}.png"), np.zeros((H, W, 3), np.uint8))
    save_cameras(tmp_path / "cameras.json", cams)
    cfg = tmp_path / "config.toml"
    cfg.write_text(
        '[input]\nvideos = "videos"\nplates = "plates"\ncameras = "cameras.json"\n[output]\nout = "out"\n',
        encoding="utf-8",
    )
    return tmp_path, cams, cfg


def _refused(capsys, argv, *parts):
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    for p in parts:
        assert p in lines[0], (p, lines[0])
    return lines[0]


def _extend(cfg, text):
    cfg.write_text(cfg.read_text() + text, encoding="utf-8")


def test_a_missing_video(capture, capsys):
    root, cams, cfg = capture
    (root / "videos" / f"{cams[1].name}.avi").unlink()
    _refused(capsys, ["run", str(cfg)], "has 2 cameras but the videos folder holds 1 videos", "has no video")
    assert not (root / "out").exists()


def test_a_missing_videos_folder(capture, capsys):
    root, _, cfg = capture
    _refused(capsys, ["run", str(cfg), "--videos", str(root / "nowhere")], "videos folder", "not found")
    assert not (root / "out").exists()


def test_a_camera_count_that_does_not_match_the_videos(capture, capsys):
    root, cams, cfg = capture
    more = make_layout("ring", 3, 330.0, W, H)
    save_cameras(root / "three.json", more)
    _refused(capsys, ["run", str(cfg), "--cameras", str(root / "three.json")], "has 3 cameras", "'cam03'")
    save_cameras(root / "one.json", cams[:1])
    _refused(capsys, ["run", str(cfg), "--cameras", str(root / "one.json")], "has 1 cameras", "has no camera")
    assert not (root / "out").exists()


def test_board_videos_that_do_not_match_the_videos(capture, capsys):
    root, cams, cfg = capture
    (root / "board" / cams[0].name).mkdir(parents=True)
    argv = [
        "run",
        "--videos",
        str(root / "videos"),
        "--plates",
        str(root / "plates"),
        "--out",
        str(root / "o"),
    ]
    argv += ["--board-videos", str(root / "board"), "--board", str(root / "board.json")]
    _refused(capsys, argv, "board videos folder", "has 1 cameras", f"{cams[1].name!r} has no camera")
    assert not (root / "o").exists()


@pytest.mark.parametrize(
    "text,parts",
    [
        ("[tracking]\nlevle = 7\n", ["unknown key 'levle' in [tracking]", "did you mean 'level'"]),
        ("[calibration]\nlevel = 7\n", ["unknown key 'level' in [calibration]", "belongs in [tracking]"]),
        ("[track]\nlevel = 7\n", ["unknown section [track]", "did you mean 'tracking'"]),
        ('[tracking]\nlevel = "7"\n', ["level must be an integer"]),
        ('[tracking]\nframes = "1:3"\n', ["A:B is not accepted, use 1-240"]),
        ('[tracking]\nframes = "0-9"\n', ["has frames 0-3 only"]),
        ('[silhouettes]\nmethod = "magic"\n', ["method must be one of plate, chroma, learn"]),
        ("[tracking\n", ["not valid TOML"]),
    ],
)
def test_config_errors(capture, capsys, text, parts):
    root, _, cfg = capture
    _extend(cfg, text)
    _refused(capsys, ["run", str(cfg)], *parts)
    assert not (root / "out").exists()


def test_flag_errors(capture, capsys):
    root, _, cfg = capture
    _refused(capsys, ["run", str(cfg), "--frames", "0:2"], "A:B is not accepted, use 1-240")
    _refused(capsys, ["run", str(root / "missing.toml")], "config file", "not found")
    _refused(capsys, ["run", "--videos", str(root / "videos")], "a run needs out")
    _refused(
        capsys, ["run", "--videos", str(root / "videos"), "--out", str(root / "o")], "a run needs cameras"
    )
    (root / "out").mkdir()
    (root / "out" / "run.json").write_text("{}")
    _refused(capsys, ["run", str(cfg)], "is not empty", "--force")


def test_every_option_is_a_flag_and_a_key():
    parser = build_parser()
    run = next(a for a in parser._subparsers._group_actions[0].choices.items() if a[0] == "run")[1]
    flags = {s for a in run._actions for s in a.option_strings}
    for o in opt.OPTIONS:
        assert o.flag in flags, o.flag
    assert len({o.key for o in opt.OPTIONS}) == len(opt.OPTIONS)  # one name across the sections


def test_flags_override_the_file_and_paths_are_relative_to_it(capture):
    root, _, cfg = capture
    _extend(cfg, "[tracking]\nlevel = 6\n")
    values = opt.resolve(opt.read_config(cfg), {"level": 9})
    assert values["level"] == 9 and values["videos"] == root.resolve() / "videos"
    assert opt.resolve(opt.read_config(cfg), {})["level"] == 6


#: Every command with a --frames range, and arguments that reach its parsing.
def _frames_commands(root, cams_json):
    masks, out = str(root / "masks"), str(root / "o")
    return {
        "track": ["track", "--cameras", cams_json, "--masks", masks, "--out", out + ".jsonl"],
        "shape": ["shape", "--cameras", cams_json, "--masks", masks, "--out", out + ".toml"],
        "silhouettes": ["silhouettes", "--images", str(root / "videos"), "--out", out, "--method", "learn"],
        "run": [
            "run",
            "--videos",
            str(root / "videos"),
            "--cameras",
            cams_json,
            "--out",
            out,
            "--method",
            "learn",
        ],
    }


def test_one_frame_range_syntax_on_every_command(capture, capsys):
    root, _, _ = capture
    (root / "masks").mkdir()
    commands = _frames_commands(root, str(root / "cameras.json"))
    parser = build_parser()
    sub = parser._subparsers._group_actions[0].choices
    with_frames = {n for n, p in sub.items() if any("--frames" in a.option_strings for a in p._actions)}
    assert with_frames == set(commands)  # a new command with --frames joins this test
    for name, argv in commands.items():
        line = _refused(capsys, argv + ["--frames", "1:3"], "A:B is not accepted, use 1-240")
        assert "1:3" in line, name


def test_the_readme_example_config_reads(tmp_path):
    from tests.helpers import ROOT

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text.split("## From videos to animation in one command")[1].split("```toml\n")[1].split("```")[0]
    (tmp_path / "config.toml").write_text(block, encoding="utf-8")
    values = opt.read_config(tmp_path / "config.toml")
    assert values["frames"] == tuple(range(240)) and values["offsets"] == {"cam02": 12}
    assert values["videos"] == tmp_path.resolve() / "capture" and values["keypoints"] == "csv"
