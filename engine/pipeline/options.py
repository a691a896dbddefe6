"""The options of a run (``python -m engine run``): one table, read from a TOML file (standard
library ``tomllib``) and from command-line flags, checked once.

Every option has one name, unique across the file's sections, and the same flag
(``--<name with hyphens>``); a flag given overrides the file. Paths in the file are relative to
the file's folder, paths given as flags to the current folder. Unknown sections and keys, wrong
types and values outside their choices are refused with one line naming the key (and the nearest
known name). Units are the engine's: mm, degrees, pixels.
"""

from __future__ import annotations

import difflib
import tomllib
from dataclasses import dataclass
from pathlib import Path

from ..errors import HandHullError


@dataclass(frozen=True)
class Option:
    """One option: its TOML section and key (= the flag's name), kind, default and help.

    ``kind``: "path", "str", "int", "float", "bool", "frames" (a range string, ``1-240``) or
    "offsets" (a table ``{camera = frames}``)."""

    section: str
    key: str
    kind: str
    default: object
    help: str
    choices: tuple = ()

    @property
    def flag(self) -> str:
        return "--" + self.key.replace("_", "-")


def _o(section, key, kind, default, help, choices=()):
    return Option(section, key, kind, default, help, tuple(choices))


OPTIONS = (
    _o("input", "videos", "path", None, "folder of one video per camera, <camera>.avi/.mp4 (required)"),
    _o("input", "plates", "path", None, "folder of clean plates <camera>.png (plate method)"),
    _o("input", "board_videos", "path", None, "folder of board videos, <camera>/<one video> (calibrate)"),
    _o("input", "board", "path", None, "board.json of the board filmed (from 'calib board')"),
    _o("input", "cameras", "path", None, "cameras.json: given cameras instead of a calibration"),
    _o("input", "offsets", "offsets", {}, "frame offsets of the videos: camera = N (its frame N is 0)"),
    _o("input", "board_offsets", "offsets", {}, "frame offsets of the board videos, camera = N"),
    _o("output", "out", "path", None, "output folder (required)"),
    _o("output", "write_masks", "bool", False, "also write the masks, out/masks/<camera>/<frame>.png"),
    _o("output", "force", "bool", False, "write into an output folder that holds a run already"),
    _o("output", "sheet_frames", "int", 4, "frames in the contact sheet (spread over the run)"),
    _o("output", "bvh", "bool", True, "write poses.bvh (engine.export.bvh, no Blender needed)"),
    _o("output", "bvh_unit", "str", "mm", "BVH length unit", ("mm", "cm", "m", "in")),
    _o("output", "fps", "float", 30.0, "frame rate of the BVH's frame time"),
    _o("output", "keypoints", "str", "csv", "the 21 keypoints per frame as", ("csv", "npy", "npz", "none")),
    _o("calibration", "world", "str", "board", "'board' or 'camera:NAME' (calib run --world)"),
    _o("calibration", "world_view", "str", None, "view id of the world board (default: calib run's)"),
    _o("calibration", "every", "int", 1, "use every Nth board video frame"),
    _o("calibration", "min_corners", "int", None, "corners a board view needs (default calib run's)"),
    _o("calibration", "min_views", "int", None, "views a camera needs (default calib run's)"),
    _o("calibration", "k3", "bool", False, "estimate k3 too"),
    _o("calibration", "distortion", "bool", True, "estimate lens distortion (false: distortion-free)"),
    _o("calibration", "refine_intrinsics", "bool", False, "refine the intrinsics jointly too"),
    _o("silhouettes", "method", "str", "plate", "plate, chroma or learn", ("plate", "chroma", "learn")),
    _o("silhouettes", "threshold", "float", None, "plate: Lab Delta E (default silhouettes')"),
    _o("silhouettes", "blur", "float", None, "blur sigma, px"),
    _o("silhouettes", "key", "str", None, "chroma: green or blue", ("green", "blue")),
    _o("silhouettes", "key_threshold", "float", None, "chroma: key channel lead, 0-255"),
    _o("silhouettes", "open", "int", None, "opening radius, px"),
    _o("silhouettes", "close", "int", None, "closing radius, px"),
    _o("silhouettes", "components", "int", None, "largest components kept (0 = all)"),
    _o("silhouettes", "min_area", "float", None, "smallest component, image fraction"),
    _o("silhouettes", "fill", "bool", True, "fill holes"),
    _o("silhouettes", "refine", "bool", True, "plate: sub-pixel edge refinement"),
    _o("silhouettes", "learner", "str", None, "learn: mog2 or knn", ("mog2", "knn")),
    _o("silhouettes", "var_threshold", "float", None, "learn: the subtractor's threshold"),
    _o("tracking", "frames", "frames", None, "frames to track, e.g. 0-239 (default: every frame)"),
    _o("tracking", "level", "int", 8, "octree level, 1-10 (8: 2 mm voxels)"),
    _o("tracking", "rig", "str", "hand31", "rig name in rigs/ or a .toml path"),
    _o("tracking", "side", "str", "R", "R or L", ("R", "L")),
    _o("tracking", "hand_length", "float", None, "hand length, mm (default: the rig file's)"),
    _o("tracking", "forearm", "str", "auto", "on, off or auto", ("on", "off", "auto")),
    _o("tracking", "init", "path", None, "start pose of the first frame (default: the rest pose)"),
    _o("tracking", "solver", "str", None, "fitting method (default: the engine's)"),
    _o("tracking", "recover", "str", "last_good", "re-fits of a lost frame", ("last_good", "rest", "none")),
    _o("tracking", "filter", "str", "none", "temporal filter", ("none", "one-euro", "savgol")),
    _o("tracking", "progress", "bool", True, "progress bars on stderr (on a terminal)"),
)
BY_KEY = {o.key: o for o in OPTIONS}
SECTIONS = tuple(dict.fromkeys(o.section for o in OPTIONS))


def _hint(word, names) -> str:
    near = difflib.get_close_matches(word, list(names), n=1)
    return f" (did you mean {near[0]!r}?)" if near else f" (known: {', '.join(names)})"


def _value(opt: Option, v, where: str, base: Path | None):
    """``v`` checked against ``opt`` -> its value (paths resolved against ``base``)."""
    from ..capture.frames import parse_frame_range

    kind = opt.kind
    bad = None
    if kind in ("path", "str", "frames"):
        if not isinstance(v, str) or (kind == "path" and not v):
            bad = "a string" if kind != "frames" else 'a range string such as "1-240"'
    elif kind == "int" and (isinstance(v, bool) or not isinstance(v, int)):
        bad = "an integer"
    elif kind == "float" and (isinstance(v, bool) or not isinstance(v, (int, float))):
        bad = "a number"
    elif kind == "bool" and not isinstance(v, bool):
        bad = "true or false"
    elif kind == "offsets" and (
        not isinstance(v, dict) or any(isinstance(n, bool) or not isinstance(n, int) for n in v.values())
    ):
        bad = "a table of camera = frames, e.g. { cam02 = 12 }"
    if bad:
        raise HandHullError(f"{where}: {opt.key} must be {bad}, got {v!r}")
    if opt.choices and v not in opt.choices:
        raise HandHullError(f"{where}: {opt.key} must be one of {', '.join(opt.choices)}, got {v!r}")
    if kind == "frames":
        try:
            return tuple(parse_frame_range(v))
        except HandHullError as e:
            raise HandHullError(f"{where}: {opt.key}: {e}") from None
    if kind == "path":
        p = Path(v).expanduser()
        return p if base is None or p.is_absolute() else base / p
    if kind == "float":
        return float(v)
    if kind == "offsets":
        return dict(v)
    return v


def read_config(path) -> dict:
    """``{key: value}`` of the options a TOML file sets (checked; paths relative to its folder)."""
    path = Path(path)
    if not path.is_file():
        raise HandHullError(f"config file {path} not found")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise HandHullError(f"{path}: not valid TOML: {e}") from None
    except UnicodeDecodeError:
        raise HandHullError(f"{path}: not a UTF-8 text file") from None
    out = {}
    for section, table in data.items():
        if section not in SECTIONS:
            raise HandHullError(f"{path}: unknown section [{section}]{_hint(section, SECTIONS)}")
        if not isinstance(table, dict):
            raise HandHullError(f"{path}: {section} must be a section [{section}], not a value")
        keys = [o.key for o in OPTIONS if o.section == section]
        for key, v in table.items():
            if key not in keys:
                where = BY_KEY[key].section if key in BY_KEY else None
                hint = f" (it belongs in [{where}])" if where else _hint(key, keys)
                raise HandHullError(f"{path}: unknown key {key!r} in [{section}]{hint}")
            out[key] = _value(BY_KEY[key], v, f"{path} [{section}]", path.parent.resolve())
    return out


def resolve(config: dict, flags: dict) -> dict:
    """Every option's value: a flag given (not None) over the file's value over the default.

    ``flags`` maps keys to values as given on the command line (strings for paths and ranges),
    None for a flag not given."""
    values = {o.key: o.default for o in OPTIONS}
    config = dict(config)
    if flags.get("cameras") is not None:  # cameras given on the command line replace the file's board
        config.pop("board_videos", None)
    if flags.get("board_videos") is not None:  # ... and a board given there the file's cameras
        config.pop("cameras", None)
    values.update(config)
    for key, v in flags.items():
        if v is None:
            continue
        if key not in BY_KEY:
            raise HandHullError(f"unknown option {key!r}{_hint(key, list(BY_KEY))}")
        values[key] = _value(BY_KEY[key], v, f"option {BY_KEY[key].flag}", None)
    for key in ("videos", "out"):
        if values[key] is None:
            raise HandHullError(
                f"a run needs {key}: give {BY_KEY[key].flag} or [{BY_KEY[key].section}] {key}"
            )
    if values["cameras"] is None and (values["board_videos"] is None or values["board"] is None):
        raise HandHullError(
            "a run needs cameras: give board_videos and board (to calibrate) or cameras (cameras.json)"
        )
    if values["cameras"] is not None and values["board_videos"] is not None:
        raise HandHullError("give either cameras (cameras.json) or board_videos (to calibrate), not both")
    if values["method"] == "plate" and values["plates"] is None:
        raise HandHullError("the plate method needs plates (a folder of <camera>.png of the empty scene)")
    if values["sheet_frames"] < 0 or values["every"] < 1:
        raise HandHullError("sheet_frames must be >= 0 and every >= 1")
    if not (0 < values["fps"] <= 1000):  # (NaN fails too)
        raise HandHullError(f"fps must be a frame rate in 0..1000, got {values['fps']!r}")
    return values


def jsonable(values: dict) -> dict:
    """The options as JSON values (paths as strings, ranges as ``first-last``) for the run record."""
    out = {}
    for k, v in values.items():
        if isinstance(v, Path):
            v = str(v)
        elif BY_KEY[k].kind == "frames" and v is not None:
            v = f"{v[0]}-{v[-1]}"
        out[k] = v
    return out
