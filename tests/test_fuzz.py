"""Bad input, every command (issue 17): exit code 2, exactly one line on stderr, no traceback,
nothing left behind, no hang.

The cases come from the tables of :mod:`tests.helpers.fuzz_cases` (run them all with a summary
table: ``python -m tests.helpers.fuzz_report``). They run in-process (``engine.cli.main`` with
file descriptors 1 and 2 captured, a SIGALRM timeout); a sample, one case of each command and
kind, runs again as real subprocesses (``python -m engine``, killed after a timeout).
"""

from __future__ import annotations

import json

import pytest

from engine.model.rig import load_rig
from engine.tracking.records import load_poses
from tests.helpers.fuzz import build_workspace, run_case, snapshot, stderr_lines, verdict
from tests.helpers.fuzz_cases import COMMANDS, generate

CASES = generate()


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return build_workspace(tmp_path_factory.mktemp("fuzz_base"))


def _explain(res) -> str:
    new = sorted(set(res["after"]) ^ set(res["before"]))
    return f"{' '.join(res['argv'])}\nexit {res['code']}; changed {new[:5]}\nstderr:\n{res['stderr']}"


def _check(res, base_before, base):
    assert verdict(res) == "ok", _explain(res)
    assert res["code"] == 2
    assert "Traceback" not in res["stderr"]
    assert snapshot(base) == base_before, "a case changed the shared inputs"


def test_the_generator_covers_every_command():
    assert len(CASES) >= 150
    assert len({c.name for c in CASES}) == len(CASES)
    commands = {c.command.split()[0] for c in CASES}
    assert commands == {name.split()[0] for name in COMMANDS}


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input_is_refused_cleanly(case, base, tmp_path):
    before = snapshot(base)
    res = run_case(case, base, tmp_path / "case")
    _check(res, before, base)


#: Cases the subprocess sample always holds: C-level output (a broken image, FFmpeg on a broken
#: video), a real full disk, a sequence failing in mid-run.
ALWAYS = (
    "carve:masks:truncated",
    "fit:masks:text_as_png",
    "cameras:output:dev_full",
    "track:sequence:truncated_frame",
)


def _sample():
    """One case per command and table (option, cameras, pose, masks, sequence, media, output)."""
    seen, out = set(), []
    for c in CASES:
        key = (c.command, c.name.split(":")[1])
        if (key not in seen or c.name in ALWAYS) and c.fault is None:
            seen.add(key)
            out.append(c)
    return out


SAMPLE = _sample()


@pytest.mark.parametrize("case", SAMPLE, ids=[c.name for c in SAMPLE])
def test_bad_input_is_refused_cleanly_in_a_subprocess(case, base, tmp_path):
    before = snapshot(base)
    res = run_case(case, base, tmp_path / "case", subprocess_mode=True, timeout=120)
    _check(res, before, base)


def test_a_sequence_failing_in_mid_run_keeps_its_prefix_and_says_why(base, tmp_path):
    case = next(c for c in CASES if c.name == "track:sequence:truncated_frame")
    res = run_case(case, base, tmp_path / "case")
    assert res["code"] == 2 and verdict(res) == "ok", _explain(res)
    out = tmp_path / "case" / "out"
    lines = out.read_text().splitlines()
    stop = json.loads(lines[-1])
    assert stop["stopped"] == "error" and stop["frames"] == 2 and "000003.png" in stop["reason"]
    frames, poses, _ = load_poses(out, load_rig("hand31"))
    assert frames.tolist() == [1, 2] and poses.shape == (2, 31)
    assert [ln for ln in stderr_lines(res["stderr"]) if not ln.startswith("warning:")][0].startswith(
        "error: "
    )


def test_ctrl_c_in_mid_run_keeps_the_prefix_with_a_stop_record(base, tmp_path, monkeypatch, capsys):
    from engine.cli import main
    from engine.tracking.sequence import SequenceJob

    step = SequenceJob.step

    def interrupted(self):
        if len(self.records) == 1:
            raise KeyboardInterrupt
        return step(self)

    monkeypatch.setattr(SequenceJob, "step", interrupted)
    argv, _ = COMMANDS["track"]
    out = tmp_path / "poses.jsonl"
    code = main([a.replace("{b}", str(base)).replace("OUT", str(out)) for a in argv])
    assert code == 130
    lines = out.read_text().splitlines()
    assert len(lines) == 2 and json.loads(lines[0])["frame"] == 1
    assert json.loads(lines[1]) == {"stopped": "interrupted", "frames": 1, "reason": "Ctrl-C"}
    err = [ln for ln in capsys.readouterr().err.splitlines() if not ln.startswith("warning:")]
    assert err[-1] == f"interrupted: 1 frames written to {out}" and sorted(
        p.name for p in tmp_path.iterdir()
    ) == ["poses.jsonl"]
