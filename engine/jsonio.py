"""Reading the engine's JSON files (cameras.json, pose files) with errors that name the file."""

from __future__ import annotations

import json
from pathlib import Path


def read_json(path, error, what: str):
    """Parse ``path``; any failure raises ``error`` (a HandHullError class) naming ``what`` and the file."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"{what} {path} not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise error(f"cannot read {what} {path}: {e}") from None
    except json.JSONDecodeError as e:
        raise error(f"{path}: not valid JSON ({e})") from None
