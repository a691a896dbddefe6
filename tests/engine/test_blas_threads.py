"""Determinism whatever numpy's BLAS thread count: the same tracked poses, bit for bit, with
``OPENBLAS_NUM_THREADS`` 1 and 2 and numpy imported before the engine (as inside Blender, where
the variable is read before the add-on runs). Before the engine set the count at run time
(engine/runtime.py ``limit_blas``) the poses of the fourth frame differed in their last bits:
OpenBLAS's threaded products sum in another order."""

import os
import subprocess
import sys

import pytest

from tests.engine.test_runtime import INHERITED
from tests.helpers import ROOT

CODE = """
import hashlib, sys
import numpy as np
from engine.cameras.camera import make_layout
from engine.model.rig import load_rig
from engine.solvers import run_to_end
from engine.synth.motion import motion, simulated_masks
from engine.tracking.sequence import SequenceJob

rig = load_rig()
cams = make_layout("sphere", 8, 500.0, 640, 480)
truth = motion(rig, 120)[:4]
masks = simulated_masks(rig, truth, cams)
job = SequenceJob(rig, cams, lambda f: masks[f - 1], [1, 2, 3, 4], level=8)
res = run_to_end(job)
sys.stdout.write(hashlib.sha256(np.ascontiguousarray(res.poses).tobytes()).hexdigest())
"""


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="OpenBLAS runs one thread on one core")
def test_tracked_poses_do_not_depend_on_the_blas_thread_count():
    out = {}
    for threads in ("1", "2"):
        env = {k: v for k, v in os.environ.items() if k not in INHERITED}
        env["OPENBLAS_NUM_THREADS"] = threads
        run = subprocess.run([sys.executable, "-c", CODE], cwd=ROOT, env=env, capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
        out[threads] = run.stdout
    assert len(out["1"]) == 64 and out["1"] == out["2"]
