"""The bad inputs of ``tests/test_fuzz.py``, generated from tables (issue 17).

Four tables, each crossed with the commands it applies to, so that a new command or option is
one row: :data:`OPTIONS` (bad values of one option), :data:`CAMERA_FILES` / :data:`POSE_FILES` /
:data:`MASK_FOLDERS` / :data:`SEQUENCES` (broken input files, written by a setup function into the
case's folder), :data:`OUTPUTS` (outputs that cannot be written) and :data:`COMMANDS` (a valid
command line per command, with where its inputs and its output go). Every case is bad input:
the command must refuse it with one line on stderr and exit code 2, leaving nothing behind.
"""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np

from tests.helpers.fuzz import Case, cameras_dict, pose_dict

HUGE = "9" * 400  # an integer no float holds
A = "{d}/out"  # the case's output (a file or folder name)

#: A valid command line per command (``OUT`` is replaced by the output path) and its output kind.
COMMANDS = {
    "rig": (("rig",), None),
    "cameras": (("cameras", "--count", "3", "--size", "96x72", "--out", "OUT"), "file"),
    "cameras convert": (("cameras", "convert", "{b}/cameras.json", "OUT"), "file"),
    "surface": (("surface", "--pose", "{b}/pose.json", "--out", "OUT"), "file"),
    "simulate": (
        ("simulate", "--pose", "{b}/pose.json", "--cameras", "{b}/cameras.json", "--out", "OUT"),
        "dir",
    ),
    "carve": (
        ("carve", "--cameras", "{b}/cameras.json", "--masks", "{b}/masks", "--level", "5", "--out", "OUT"),
        "file",
    ),
    "fit": (
        (
            "fit",
            "--cameras",
            "{b}/cameras.json",
            "--masks",
            "{b}/masks",
            "--level",
            "5",
            "--max-iter",
            "2",
            "--out",
            "OUT",
        ),
        "file",
    ),
    "track": (
        (
            "track",
            "--cameras",
            "{b}/cameras.json",
            "--masks",
            "{b}/seq",
            "--frames",
            "1-3",
            "--level",
            "5",
            "--option",
            "max_iter=2",
            "--recover",
            "none",
            "--no-progress",
            "--out",
            "OUT",
        ),
        "file",
    ),
    "calib board": (("calib", "board", "--squares", "5x4", "--dpi", "50", "--out", "OUT.png"), "file"),
    "calib run": (
        ("calib", "run", "--images", "{b}/calib", "--board", "{b}/board.json", "--out", "OUT"),
        "file",
    ),
    "silhouettes": (
        ("silhouettes", "--images", "{b}/images", "--plates", "{b}/plates", "--out", "OUT"),
        "dir",
    ),
    "run": (
        (
            "run",
            "--videos",
            "{b}/imgseq",
            "--plates",
            "{b}/plates",
            "--cameras",
            "{b}/cameras.json",
            "--level",
            "5",
            "--no-progress",
            "--out",
            "OUT",
        ),
        "dir",
    ),
    "table1": (("table1", "--out", "OUT"), "dir"),
    "bench": (("bench", "simulate", "--repeats", "1"), None),
    "export keypoints": (("export", "keypoints", "{b}/pose.json", "--out", "OUT.csv"), "file"),
    "export bvh": (("export", "bvh", "{b}/pose.json", "--out", "OUT.bvh"), "file"),
}

# -- bad option values: (command, option, values); a value may be a tuple of extra arguments --
OPTIONS = [
    ("rig", "--hand-length", ("0", "-5", "nan", "inf", "1e308", "abc")),
    ("rig", "--side", ("X",)),
    ("rig", "--rig", ("no_such_rig", "{b}/rig.toml", "{b}/afile")),
    ("cameras", "--count", ("0", "-1", "65", "abc", HUGE)),
    ("cameras", "--radius", ("0", "-5", "nan", "inf", "100", "1e308", "1e12")),
    ("cameras", "--size", ("0x10", "10x0", "-5x5", "axb", "10000000x10000000", "99999x2", "12")),
    ("cameras", "--focal", ("0", "-1", "nan", "inf", "1e300", "1e-300")),
    ("cameras", "--target", ("1,2", "nan,0,0", "1e308,0,0", "1e9,0,0")),
    ("cameras", "--layout", ("cube",)),
    ("surface", "--hand-length", ("0", "nan", "1e308")),
    ("carve", "--level", ("0", "11", "-1", "abc")),
    ("carve", "--root-edge", ("0", "-1", "nan", "inf", "1e308", "1e-300")),
    ("carve", "--origin", ("1,2", "nan,0,0", "1e308,0,0")),
    ("carve", "--frame", ("-1", "99")),
    ("carve", "--partial", ("maybe",)),
    ("fit", "--level", ("0", "11")),
    ("fit", "--max-iter", ("0", "-1")),
    ("fit", "--solver", ("newton",)),
    (
        "fit",
        "--step",
        (
            ("0", "--solver", "torque"),
            ("nan", "--solver", "torque"),
            ("-1", "--solver", "torque"),
            ("inf", "--solver", "torque"),
            ("1",),
        ),
    ),
    ("fit", "--hand-length", ("-1",)),
    ("track", "--frames", ("3-1", "abc", "-1", "1:2", "1-99", "0-2", "")),
    ("track", "--option", ("foo=1", "max_iter=-1", f"max_iter={HUGE}", "noequals", "max_iter=nan")),
    ("track", "--level", ("0", "11")),
    ("track", "--lost-outside", ("nan", "-1", "2")),
    ("track", "--lost-residual", ("nan", "-1")),
    ("track", "--solver", ("newton",)),
    (
        "track",
        "--window",
        (("0", "--filter", "savgol"), ("-1", "--filter", "savgol"), ("4", "--filter", "savgol"), ("7",)),
    ),
    ("track", "--rate", (("0", "--filter", "one-euro"), ("nan", "--filter", "one-euro"))),
    ("calib board", "--squares", ("0x0", "2x2", "-3x5", "axb", "1000x1000")),
    ("calib board", "--square-mm", ("0", "-1", "nan", "inf", "1e308")),
    ("calib board", "--marker-mm", ("0", "40", "nan")),
    ("calib board", "--dictionary", ("DICT_FOO",)),
    ("calib board", "--dpi", ("0", "nan", "1e6")),
    ("calib board", "--margin-mm", ("-1", "nan")),
    ("calib run", "--min-views", ("-1",)),
    ("calib run", "--min-corners", ("-5",)),
    ("calib run", "--every", ("0", "-1")),
    ("calib run", "--offset", ("cam01=abc", "nosuch=3")),
    ("calib run", "--world", ("camera:nosuch", "floor")),
    ("calib run", "--board", ("{d}/missing.json", "{b}/afile", "{b}/cameras.json")),
    ("calib run", "--images", ("{d}/missing", "{b}/afile")),
    ("silhouettes", "--threshold", ("nan", "-1")),
    ("silhouettes", "--blur", ("-1", "nan", "1e308")),
    ("silhouettes", "--key-threshold", ("-1", "nan")),
    ("silhouettes", "--open", ("-1",)),
    ("silhouettes", "--close", ("-1", "1000")),
    ("silhouettes", "--components", ("-1",)),
    ("silhouettes", "--min-area", ("-1", "2", "nan")),
    ("silhouettes", "--var-threshold", ("-1", "nan")),
    ("silhouettes", "--frames", ("3:0", "0-2", "abc")),
    ("silhouettes", "--offset", ("cam01=abc", "nosuch=3")),
    ("silhouettes", "--preview", ("{d}/x.txt", "{b}/afile/p.png")),
    ("silhouettes", "--images", ("{d}/missing", "{b}/afile")),
    ("silhouettes", "--plates", ("{d}/missing", "{b}/seq")),
    ("silhouettes", "--method", ("magic",)),
    ("run", "--frames", ("1:2", "0-5", "")),
    ("run", "--level", ("0",)),
    ("run", "--method", ("magic",)),
    ("run", "--threshold", ("nan",)),
    ("run", "--offsets", ("nosuch=3",)),
    ("run", "--sheet-frames", ("-1",)),
    ("run", "--videos", ("{d}/missing", "{b}/images")),
    ("run", "--plates", ("{b}/seq",)),
    ("run", "--rig", ("no_such_rig",)),
    ("run", "--hand-length", ("0",)),
    ("run", "--board-videos", ("{b}/calib",)),
    ("run", "--fps", ("0", "nan")),
    ("run", "--keypoints", ("xml",)),
    ("table1", "--cameras", ("5",)),
    ("bench", "--repeats", ("0", "-1")),
]


# -- broken cameras.json files: name -> mutation of the valid dict (or raw text) ------------------
def _cam(field, value, k=0):
    def mutate(data):
        data["cameras"][k][field] = value
        return data

    return mutate


def _k(i, j, value):
    def mutate(data):
        data["cameras"][0]["K"][i][j] = value
        return data

    return mutate


def _deep(n=100_000):
    return '{"units": "mm", "cameras": ' + "[" * n + "]" * n + "}"


CAMERA_FILES = {
    "not_json": "{units: mm",
    "empty": "",
    "top_list": "[]",
    "no_cameras": '{"units": "mm", "cameras": []}',
    "units_m": lambda d: {**d, "units": "m"},
    "lacks_K": lambda d: (d["cameras"][0].pop("K"), d)[1],
    "extra_field": _cam("fov", 60),
    "name_dotdot": _cam("name", ".."),
    "name_dot": _cam("name", "."),
    "name_slash": _cam("name", "a/b"),
    "name_empty": _cam("name", ""),
    "name_number": _cam("name", 5),
    "name_dup": _cam("name", "cam02"),
    "width_zero": _cam("width", 0),
    "width_float": _cam("width", 95.5),
    "width_string": _cam("width", "96"),
    "size_huge": lambda d: _cam("height", 10**7)(_cam("width", 10**7)(d)),
    "width_huge_int": f'{{"units": "mm", "cameras": [{{"name": "c", "width": {HUGE}}}]}}',
    "K_shape": _cam("K", [[1, 0], [0, 1]]),
    "K_skew": _k(0, 1, 5.0),
    "fx_zero": _k(0, 0, 0.0),
    "fx_huge": _k(0, 0, 1e300),
    "fx_tiny": _k(0, 0, 1e-300),
    "fx_huge_int": lambda d: json.dumps(d).replace('"K": [[', f'"K": [[{HUGE}, 0, 0], [', 1),
    "fx_nan": lambda d: json.dumps(_k(0, 0, 1.0)(d)).replace('"K": [[1.0', '"K": [[NaN', 1),
    "cx_far": _k(0, 2, 1e9),
    "R_not_rotation": _cam("R", [[1, 0, 0], [0, 1, 0], [0, 0, 2]]),
    "R_reflection": _cam("R", [[1, 0, 0], [0, 1, 0], [0, 0, -1]]),
    "t_short": _cam("t", [0, 0]),
    "t_huge": _cam("t", [0, 0, 1e300]),
    "t_far": _cam("t", [0, 0, 1e9]),
    "k1_huge": _cam("dist", [1e300, 0, 0, 0, 0]),
    "k1_big": _cam("dist", [1e6, 0, 0, 0, 0]),
    "p1_huge": _cam("dist", [0, 0, 1e3, 0, 0]),
    "dist_3": _cam("dist", [0, 0, 0]),
    "deep": _deep(),
    "binary": b"\x89PNG\r\n\x1a\n\x00\xff\xfe",
    "utf16": "\ufeff{}".encode("utf-16"),
    "directory": None,
    "mask_size_mismatch": lambda d: _cam("height", 70)(_cam("width", 90)(d)),
}
CAMERA_COMMANDS = {
    "simulate": tuple(n for n in CAMERA_FILES if n != "mask_size_mismatch"),
    "carve": CAMERA_FILES,
    "fit": ("name_dotdot", "fx_huge", "t_huge", "k1_huge", "deep", "fx_huge_int", "size_huge", "not_json"),
    "track": ("name_dotdot", "fx_huge", "k1_huge", "deep", "fx_huge_int", "size_huge", "directory"),
    "silhouettes": ("name_dotdot", "name_slash", "fx_huge", "deep", "fx_huge_int", "mask_size_mismatch"),
    "run": ("not_json", "directory", "mask_size_mismatch"),
    "cameras convert": ("not_json", "name_dotdot", "t_huge", "k1_huge", "deep", "binary", "directory"),
}

# -- broken pose files ---------------------------------------------------------------------------
POSE_FILES = {
    "not_json": "{dofs",
    "top_list": "[]",
    "no_dofs": lambda d: (d.pop("dofs"), d)[1],
    "unknown_dof": lambda d: {**d, "dofs": {"index.xyz": 1}},
    "out_of_range": lambda d: {**d, "dofs": {"index.pip.flex": 500}},
    "nan_value": '{"rig": "hand31", "dofs": {"index.pip.flex": NaN}}',
    "string_value": lambda d: {**d, "dofs": {"index.pip.flex": "ten"}},
    "huge_int": f'{{"rig": "hand31", "dofs": {{"index.pip.flex": {HUGE}}}}}',
    "other_rig": lambda d: {**d, "rig": "hand99"},
    "other_side": lambda d: {**d, "side": "L"},
    "extra_key": lambda d: {**d, "colour": "red"},
    "lost_string": lambda d: {**d, "lost": "yes"},
    "deep": '{"dofs": ' + "[" * 100_000 + "]" * 100_000 + "}",
    "missing": None,
}
POSE_COMMANDS = {
    "surface": ("--pose", POSE_FILES),
    "simulate": ("--pose", POSE_FILES),
    "fit": ("--init", ("unknown_dof", "huge_int", "deep", "nan_value", "missing")),
    "track": ("--init", ("unknown_dof", "huge_int", "deep", "out_of_range", "missing")),
    "run": ("--init", ("unknown_dof", "missing")),
}


# -- broken masks folders (single frame): name -> mutation of a copy of the valid masks ----------
def _png(path, img):
    cv2.imwrite(str(path), img)


MASK_FOLDERS = {
    "missing_camera": lambda m: (m / "cam02.png").unlink(),
    "wrong_size": lambda m: _png(m / "cam02.png", np.zeros((10, 12), np.uint8)),
    "all_hand": lambda m: _png(m / "cam02.png", np.full((72, 96), 255, np.uint8)),
    "rgba_opaque": lambda m: _png(m / "cam01.png", np.full((72, 96, 4), 255, np.uint8)),
    "rgba_clear": lambda m: _png(
        m / "cam01.png", np.dstack([np.full((72, 96, 3), 255, np.uint8), np.zeros((72, 96), np.uint8)])
    ),
    "truncated": lambda m: (m / "cam03.png").write_bytes((m / "cam03.png").read_bytes()[:60]),
    "text_as_png": lambda m: (m / "cam03.png").write_text("not an image"),
    "dir_as_png": lambda m: ((m / "cam03.png").unlink(), (m / "cam03.png").mkdir()),
    "empty_folder": lambda m: [p.unlink() for p in m.iterdir()],
}
MASK_COMMANDS = {"carve": MASK_FOLDERS, "fit": MASK_FOLDERS}

# -- broken sequences (frame 2 of a 3-frame sequence): name -> (mutation, prefix allowed) ---------
SEQUENCES = {
    "gap_in_middle": (lambda s: (s / "cam02" / "000002.png").unlink(), False),
    "camera_missing": (lambda s: shutil.rmtree(s / "cam03"), False),
    "all_hand_frame": (lambda s: _png(s / "cam01" / "000002.png", np.full((72, 96), 255, np.uint8)), True),
    "truncated_frame": (lambda s: (s / "cam01" / "000003.png").write_text("not an image"), True),
}


# -- broken media: a video that is no video (FFmpeg logs on its own), for the commands reading video
def _garbage_video(where):
    def setup(d, b):
        (d / where).parent.mkdir(parents=True, exist_ok=True)
        (d / where).write_bytes(b"\x00\x00\x00\x18ftypmp42 not a video")

    return setup


def _garbage_video_beside_sequences(d, b):
    """cam01 a video that is no video, the other cameras the valid image sequences."""
    _garbage_video("vid/cam01.mp4")(d, b)
    for cam in ("cam02", "cam03"):
        shutil.copytree(b / "imgseq" / cam, d / "vid" / cam)


MEDIA = {
    "silhouettes:media:garbage_video": (
        ("silhouettes", "--images", "{d}/vid", "--method", "learn", "--out", A),
        _garbage_video("vid/cam01.mp4"),
    ),
    "run:media:garbage_video": (
        ("run", "--videos", "{d}/vid", "--method", "learn", "--cameras", "{b}/cameras.json", "--out", A),
        _garbage_video_beside_sequences,
    ),
    "calib run:media:garbage_video": (
        ("calib", "run", "--images", "{d}/calib", "--board", "{b}/board.json", "--out", A),
        _garbage_video("calib/cam01/take.mp4"),
    ),
}

# -- outputs that cannot be written: name -> (file output path, folder output path, setup, fault)
OUTPUTS = {
    "under_a_file": ("{d}/afile/out.x", "{d}/afile/out", "afile", None),
    "deep_under_a_file": ("{d}/afile/a/b/out.x", "{d}/afile/a/b", "afile", None),
    "is_a_directory": ("{d}/adir", "{d}/afile", "both", None),
    "dev_full": ("/dev/full", "/dev/full/out", None, None),
    "permission": ("/sys/handhull_fuzz/out.x", "/sys/handhull_fuzz/out", None, None),
    "read_only": ("{d}/new/out.x", "{d}/new/out", None, "erofs"),
}
OUTPUT_COMMANDS = (
    "cameras",
    "cameras convert",
    "surface",
    "simulate",
    "carve",
    "fit",
    "track",
    "calib board",
    "silhouettes",
    "run",
    "table1",
    "export keypoints",
    "export bvh",
)
# (table1's figures come after a minute of fitting: only the paths it can check up front)
SLOW_OUTPUTS = {"table1": ("under_a_file", "is_a_directory", "permission")}


def _suffix(command, path):
    ext = {"calib board": ".png", "carve": ".npz", "surface": ".obj", "track": ".jsonl"}
    ext = {**ext, "export keypoints": ".csv", "export bvh": ".bvh"}.get(command, ".json")
    return path.replace("out.x", "out" + ext) if path.endswith("out.x") else path


def _with_out(argv, out):
    return tuple(out + a[3:] if a.startswith("OUT") else a for a in argv)


def _replace_opt(argv, opt, value):
    """``argv`` with ``opt``'s value replaced (or the option added): value may carry more args."""
    extra = value if isinstance(value, tuple) else (value,)
    argv = list(argv)
    if opt in argv:
        i = argv.index(opt)
        argv[i + 1 : i + 2] = [extra[0]]
        argv[i + 2 : i + 2] = list(extra[1:])
        return tuple(argv)
    return (*argv, opt, *extra)


def _write_input(kind, mutation, base_name):
    """A setup that writes ``{d}/<base_name>``: the valid file of ``kind`` mutated."""

    def setup(d, b):
        target = d / base_name
        if mutation is None:
            if base_name.startswith("cameras"):
                target.mkdir()
            return
        if callable(mutation):
            data = cameras_dict(b) if kind == "cameras" else pose_dict(b)
            value = mutation(data)
            text = value if isinstance(value, str) else json.dumps(value)
        else:
            text = mutation
        (target.write_bytes if isinstance(text, bytes) else target.write_text)(text)

    return setup


def _copy_tree(src_name, dst_name, mutation):
    def setup(d, b):
        shutil.copytree(b / src_name, d / dst_name)
        mutation(d / dst_name)

    return setup


def _output_setup(which):
    def setup(d, b):
        if which in ("afile", "both"):
            (d / "afile").write_text("x\n")
        if which == "both":
            (d / "adir").mkdir()

    return setup


def generate() -> list:
    """Every case of the tables, named ``command:table:variant``."""
    cases = []
    for command, opt, values in OPTIONS:
        argv, kind = COMMANDS[command]
        for k, v in enumerate(values):
            shown = v[0] if isinstance(v, tuple) else v
            shown = shown if len(shown) < 20 else f"{shown[:6]}..{len(shown)}"
            new = _with_out(_replace_opt(argv, opt, v), A)
            cases.append(Case(f"{command}:option:{opt}={shown}#{k}", new))
    for command, names in CAMERA_COMMANDS.items():
        argv, _ = COMMANDS[command]
        for name in names:
            if command == "cameras convert":  # its input is a positional argument
                new = ("cameras", "convert", "{d}/cameras.json", A + ".toml")
            else:
                new = _with_out(_replace_opt(argv, "--cameras", "{d}/cameras.json"), A)
            cases.append(
                Case(
                    f"{command}:cameras:{name}",
                    new,
                    _write_input("cameras", CAMERA_FILES[name], "cameras.json"),
                )
            )
    for command, (opt, names) in POSE_COMMANDS.items():
        argv, _ = COMMANDS[command]
        for name in names:
            new = _with_out(_replace_opt(argv, opt, "{d}/pose.json"), A)
            cases.append(
                Case(f"{command}:pose:{name}", new, _write_input("pose", POSE_FILES[name], "pose.json"))
            )
    for command, names in MASK_COMMANDS.items():
        argv, _ = COMMANDS[command]
        for name in names:
            new = _with_out(_replace_opt(argv, "--masks", "{d}/masks"), A)
            cases.append(
                Case(f"{command}:masks:{name}", new, _copy_tree("masks", "masks", MASK_FOLDERS[name]))
            )
    for name, (mutation, prefix) in SEQUENCES.items():
        argv, _ = COMMANDS["track"]
        new = _with_out(_replace_opt(argv, "--masks", "{d}/seq"), A)
        cases.append(Case(f"track:sequence:{name}", new, _copy_tree("seq", "seq", mutation), prefix=prefix))
    gaps = {
        "gap": lambda s: (s / "cam02" / "000001.png").unlink(),
        "frame_unreadable": lambda s: (s / "cam02" / "000002.png").write_text("no"),
    }
    for name, mutation in gaps.items():
        argv = ("silhouettes", "--images", "{d}/imgseq", "--plates", "{b}/plates", "--out", A)
        cases.append(Case(f"silhouettes:sequence:{name}", argv, _copy_tree("imgseq", "imgseq", mutation)))
    for name, (argv, setup) in MEDIA.items():
        cases.append(Case(name, argv, setup))
    for command in OUTPUT_COMMANDS:
        argv, kind = COMMANDS[command]
        for name, (file_out, dir_out, which, fault) in OUTPUTS.items():
            if command in SLOW_OUTPUTS and name not in SLOW_OUTPUTS[command]:
                continue
            out = _suffix(command, file_out if kind == "file" else dir_out)
            new = tuple(out if a.startswith("OUT") else a for a in argv)
            cases.append(Case(f"{command}:output:{name}", new, _output_setup(which), fault=fault))
    argv, _ = COMMANDS["calib run"]
    for name, path in (("report_under_a_file", "{d}/afile/r.json"), ("report_is_dir", "{d}/adir")):
        new = (*_with_out(argv, A), "--report", path)
        cases.append(Case(f"calib run:output:{name}", new, _output_setup("both")))
    from tests.helpers.fuzz_export import export_cases

    return cases + export_cases(POSE_FILES, _write_input)
