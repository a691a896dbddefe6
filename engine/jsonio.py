"""Reading the engine's JSON files (cameras.json, pose files, board.json) with errors that name the file.

Bounds on what a file may hold: integers of at most :data:`MAX_INT_DIGITS` digits (a longer one
cannot be a pixel count or a coordinate, and turning it into a float overflows) and nesting at
most :data:`MAX_DEPTH` deep (no engine file nests more than 4; deeper exhausts Python's stack).
"""

from __future__ import annotations

import json
from pathlib import Path

#: Longest integer accepted in a JSON file (digits): 10^18 already exceeds any size or count.
MAX_INT_DIGITS = 18
#: Deepest nesting of lists and objects accepted in a JSON file.
MAX_DEPTH = 64


class _TooLong(Exception):
    pass


def _parse_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise _TooLong(text)
    return int(text)


def _depth(text: str) -> int:
    """Deepest bracket nesting of JSON text (brackets inside strings skipped)."""
    depth = best = 0
    in_str = esc = False
    for ch in text:
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            best = max(best, depth)
        elif ch in "]}":
            depth -= 1
    return best


def loads(text: str, error, where: str):
    """Parse JSON ``text`` from ``where`` within the bounds of the module doc, else raise ``error``."""
    if text.count("[") + text.count("{") > MAX_DEPTH and _depth(text) > MAX_DEPTH:
        raise error(f"{where}: nested more than {MAX_DEPTH} levels deep; not an engine file")
    try:
        return json.loads(text, parse_int=_parse_int)
    except _TooLong as e:
        n = len(str(e).lstrip("-"))
        raise error(f"{where}: an integer of {n} digits is out of range (at most {MAX_INT_DIGITS})") from None
    except json.JSONDecodeError as e:
        raise error(f"{where}: not valid JSON ({e})") from None
    except RecursionError:
        raise error(f"{where}: nested too deeply; not an engine file") from None


def read_json(path, error, what: str):
    """Parse ``path``; any failure raises ``error`` (a HandHullError class) naming ``what`` and the file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{what} {path} not found") from None
    except IsADirectoryError:
        raise error(f"{what} {path} is a folder, not a file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise error(f"cannot read {what} {path}: {e}") from None
    return loads(text, error, str(path))
