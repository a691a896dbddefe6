"""Small batches for the ``takes`` tests: simulated mask sequences, a batch file, a hook that holds
one chunk so that a test can kill its worker, and the outputs read back without their timings."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

#: The small set-up: 6 cameras at 160 x 120 (the tracker tests' own), frames of the test motion.
CAMERAS, SIZE = 6, (160, 120)


def make_batch(root, takes, blank=None, forearm="off") -> Path:
    """Render each take ``name -> (first, n)`` (``n`` frames of the 120-frame test motion from
    index ``first``) into ``root/<name>/`` and write ``root/batch.json``; ``blank=(take, frame)``
    blanks that frame's first camera (its hull is then empty: that chunk fails). -> the batch file."""
    import cv2

    from engine.cameras.camera import make_layout, save_cameras
    from engine.model.rig import load_rig
    from engine.synth.motion import motion, render_sequence

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    rig = load_rig()
    cams = make_layout("sphere", CAMERAS, 500.0, *SIZE)
    save_cameras(root / "cameras.json", cams)
    q = motion(rig, 120)
    entries = []
    for name, (first, n) in takes.items():
        render_sequence(rig, q[first : first + n], cams, root / name)
        entries.append({"name": name, "masks": name, "frames": f"1-{n}"})
    if blank is not None:
        take, frame = blank
        path = root / take / cams[0].name / f"{frame:06d}.png"
        cv2.imwrite(str(path), np.zeros((SIZE[1], SIZE[0]), np.uint8))
    batch = {"defaults": {"cameras": "cameras.json", "forearm": forearm}, "takes": entries}
    (root / "batch.json").write_text(json.dumps(batch), encoding="utf-8")
    return root / "batch.json"


def hold_first_attempt(flags, take, index, spec) -> None:
    """A chunk hook: the first attempt of chunk ``index`` of ``take`` writes its pid to
    ``flags/started`` and waits (60 s at most) for ``flags/release``; any later attempt (the re-run
    after its worker was killed) goes straight on."""
    if spec.take != take or spec.index != index or spec.kind != "chunk":
        return
    try:
        fd = os.open(Path(flags) / "started", os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    deadline = time.monotonic() + 60
    while not (Path(flags) / "release").exists() and time.monotonic() < deadline:
        time.sleep(0.05)


def outputs(out, names) -> dict:
    """``name -> (poses.jsonl lines without time_ms, quality.json)`` of a batch's output folder."""
    got = {}
    for name in names:
        lines = []
        for line in (Path(out) / name / "poses.jsonl").read_text(encoding="utf-8").splitlines():
            d = json.loads(line)
            d["quality"].pop("time_ms")
            lines.append(d)
        got[name] = (lines, json.loads((Path(out) / name / "quality.json").read_text(encoding="utf-8")))
    return got
