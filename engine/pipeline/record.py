"""The run record ``run.json`` beside a run's outputs: what ran, on what, with which options, and
how far it got.

Written atomically (:mod:`engine.io.atomic`) when the run starts and again after every stage and
at the end, so that whatever stops the run (Ctrl-C, a failure) leaves a record saying where::

    {"handhull": "0.9.0", "command": ["run", "config.toml"], "started": "2026-...Z",
     "finished": "2026-...Z" | null, "status": "running" | "done" | "interrupted" | "error",
     "inputs": {"videos": {"cam01": {"path": ..., "bytes": n, "sha256": ...}}, "plates": {...},
                "board_videos": {...}, "board": {...}, "cameras": {...}, "config": {...}},
     "options": {every option, resolved},
     "stages": {"calibration": {"status": "done", "seconds": 1.2, ...}, "learning": ...,
                "tracking": {"status": "interrupted", "frames_done": 23, ...}, ...},
     "stopped": null | {"stage": "tracking", "reason": "Ctrl-C", "frames_done": 23,
                        "last_frame": 22, "next_frame": 23},
     "outputs": {"poses": "poses.jsonl", ...}}

Checksums are SHA-256 of the file's bytes (read in 1 MiB blocks).
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

from ..io.atomic import write_text

#: Block size of the checksum reads.
BLOCK = 1 << 20


def sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(BLOCK):
            h.update(block)
    return h.hexdigest()


def file_entry(path) -> dict:
    path = Path(path)
    return {"path": str(path), "bytes": path.stat().st_size, "sha256": sha256(path)}


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


class RunRecord:
    """The record of one run, rewritten to ``path`` on every :meth:`save`."""

    def __init__(self, path, command, inputs: dict, options: dict):
        from .. import __version__

        self.path = Path(path)
        self.data = {
            "handhull": __version__,
            "command": list(command),
            "started": _now(),
            "finished": None,
            "status": "running",
            "inputs": inputs,
            "options": options,
            "stages": {},
            "stopped": None,
            "outputs": {},
        }

    def stage(self, name: str, status: str, **info) -> None:
        """Set a stage's status and facts, and save."""
        entry = self.data["stages"].setdefault(name, {})
        entry.update(status=status, **info)
        self.save()

    def output(self, name: str, path) -> None:
        self.data["outputs"][name] = str(Path(path).name if Path(path).parent == self.path.parent else path)

    def finish(self, status: str = "done", stopped: dict | None = None) -> None:
        self.data.update(status=status, stopped=stopped, finished=_now())
        self.save()

    def save(self) -> None:
        write_text(self.path, json.dumps(self.data, indent=1) + "\n")


def load_record(path) -> dict:
    """Read a run record (no checks beyond JSON)."""
    return json.loads(Path(path).read_text(encoding="utf-8"))
