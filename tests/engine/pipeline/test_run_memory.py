"""``engine run`` streams: its peak of Python-visible memory (tracemalloc) does not grow with the
number of frames. A memory measure, not a timing: the benchmark table is ``python -m engine
bench pipeline`` (60 against 240 frames, max RSS too)."""

import tracemalloc

import numpy as np
import pytest

from engine.cameras.camera import make_layout
from engine.model.pose import save_pose
from engine.model.rig import load_rig
from engine.pipeline import resolve, run_pipeline
from engine.synth.footage import write_footage
from engine.synth.motion import motion

SIZE, COUNT, LEVEL = (160, 120), 3, 6


@pytest.fixture(scope="module")
def held(tmp_path_factory):
    """40 frames of a held hand (rendered once) with the true cameras, and its pose as the start."""
    root = tmp_path_factory.mktemp("held")
    rig = load_rig()
    q = motion(rig, 120)[20]
    write_footage(root, rig, np.repeat(q[None], 40, axis=0), make_layout("sphere", COUNT, 330.0, *SIZE))
    save_pose(root / "init.json", rig, q)
    return root


def _peak(root, n, out):
    values = resolve(
        {},
        {
            "videos": str(root / "videos"),
            "plates": str(root / "plates"),
            "cameras": str(root / "cameras_true.json"),
            "init": str(root / "init.json"),
            "out": str(out),
            "frames": f"0-{n - 1}",
            "level": LEVEL,
            "progress": False,
        },
    )
    tracemalloc.start()
    try:
        data = run_pipeline(values)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert data["status"] == "done" and data["stages"]["tracking"]["frames_done"] == n
    return peak


def test_peak_memory_is_flat_in_the_number_of_frames(held, tmp_path):
    # 30 more frames of 3 cameras hold 30 x 3 x 57.6 kB = 5.2 MB of images and as much again of
    # masks; a run that kept them would grow by that. Measured: 5.47 MB (10 frames), 5.62 MB (40).
    _peak(held, 2, tmp_path / "warm")  # first-time set-up (caches, compiled kernels) out of the way
    small = _peak(held, 10, tmp_path / "a")
    large = _peak(held, 40, tmp_path / "b")
    print(f"tracemalloc peak: 10 frames {small / 1e6:.2f} MB, 40 frames {large / 1e6:.2f} MB")
    assert large < 1.25 * small + 1e6, (small, large)
