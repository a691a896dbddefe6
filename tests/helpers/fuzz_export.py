"""The bad inputs of ``python -m engine export keypoints|bvh`` for ``tests/test_fuzz.py``: bad
option values, every broken pose file of the fuzz tables as the positional POSES, and broken
``poses.jsonl`` files (none of whose frames may be exported)."""

from __future__ import annotations

import json

from tests.helpers.fuzz import Case, pose_dict

A = "{d}/out"
EXPORTS = {
    "export keypoints": ("export", "keypoints", "{b}/pose.json", "--out", A + ".csv"),
    "export bvh": ("export", "bvh", "{b}/pose.json", "--out", A + ".bvh"),
}
OPTIONS = {
    "export keypoints": (
        ("--hand-length", "0"),
        ("--hand-length", "nan"),
        ("--side", "X"),
        ("--rig", "nosuch"),
    ),
    "export bvh": (
        ("--unit", "ft"),
        ("--order", "XXY"),
        ("--fps", "0"),
        ("--fps", "-1"),
        ("--fps", "nan"),
        ("--fps", "inf"),
        ("--fps", "abc"),
    ),
}


def _line(b, frame, **extra):
    return json.dumps({"frame": frame, **pose_dict(b), **extra})


#: broken poses.jsonl: name -> (commands, text from the valid pose of the workspace)
SEQUENCES = {
    "empty": (tuple(EXPORTS), lambda b: "\n"),
    "only_a_stop_record": (tuple(EXPORTS), lambda b: '{"stopped": "error", "frames": 0, "reason": "x"}\n'),
    "no_frame": (tuple(EXPORTS), lambda b: json.dumps(pose_dict(b)) + "\n"),
    "other_hand_length": (
        tuple(EXPORTS),
        lambda b: _line(b, 1) + "\n" + _line(b, 2, hand_length_mm=150) + "\n",
    ),
    "bad_second_line": (tuple(EXPORTS), lambda b: _line(b, 1) + "\n{oops\n"),
    "gap": (("export bvh",), lambda b: _line(b, 1) + "\n" + _line(b, 3) + "\n"),
}


def _write(name, text_of):
    def setup(d, b):
        (d / name).write_text(text_of(b))

    return setup


def export_cases(pose_files, write_input) -> list:
    cases = []
    for command, argv in EXPORTS.items():
        for k, extra in enumerate(OPTIONS[command]):
            cases.append(Case(f"{command}:option:{extra[0]}={extra[1]}#{k}", (*argv, *extra)))
        with_pose = tuple("{d}/pose.json" if a == "{b}/pose.json" else a for a in argv)
        for name, mutation in pose_files.items():
            cases.append(
                Case(f"{command}:pose:{name}", with_pose, write_input("pose", mutation, "pose.json"))
            )
        with_seq = tuple("{d}/poses.jsonl" if a == "{b}/pose.json" else a for a in argv)
        for name, (commands, text_of) in SEQUENCES.items():
            if command in commands:
                cases.append(Case(f"{command}:sequence:{name}", with_seq, _write("poses.jsonl", text_of)))
        suffix = tuple("{d}/pose.txt" if a == "{b}/pose.json" else a for a in argv)
        cases.append(Case(f"{command}:pose:unknown_suffix", suffix, _write("pose.txt", lambda b: "{}")))
    return cases
