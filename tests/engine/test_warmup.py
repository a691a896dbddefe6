"""The warm-up compiles every kernel the product calls, and the command line says so when it
compiles (only then).

Both run in fresh processes: numba keeps compiled kernels per process, so only a new one shows
what a first run does. The coverage check snapshots every engine dispatcher's compiled
signatures after ``warm_all`` and runs the real commands (fit with either solver, a tracked
sequence with its recovery, the hull-only fit): none may compile or load another signature.
"""

import json
import os
import subprocess
import sys

from engine.warmup import COMPILING, KERNEL_MODULES
from tests.helpers import ROOT

COVERAGE = """
import json, sys
from engine.warmup import warm_all, engine_dispatchers
from engine.cli import main
warm_all()
snapshot = lambda: {k: sorted(map(str, d.overloads)) for k, d in engine_dispatchers().items()}
before = snapshot()
out = sys.argv[1]
assert main(["cameras", "--count", "4", "--size", "160x120", "--out", out + "/cams.json"]) == 0
sim = ["simulate", "--pose", "rigs/poses/demo.json", "--cameras", out + "/cams.json"]
assert main(sim + ["--out", out + "/m"]) == 0
for solver in ("lm", "torque"):
    argv = ["fit", "--solver", solver, "--max-iter", "30", "--level", "7"]
    argv += ["--cameras", out + "/cams.json", "--masks", out + "/m", "--out", out + "/" + solver + ".json"]
    assert main(argv) == 0
from engine.cameras.camera import load_cameras
from engine.capture.masks import load_masks
from engine.model.rig import load_rig
from engine.solvers import fit
from engine.tracking.sequence import SequenceJob
from engine.voxels.carve import carve
cams = load_cameras(out + "/cams.json")
masks = load_masks(out + "/m", cams)
rig = load_rig()
hull = carve(masks, cams, level=8)
fit(hull, rig, solver="lm", max_iter=20)  # the hull alone
turned = rig.zero_pose()
turned[3] = 170.0
job = SequenceJob(rig, cams, lambda f: masks, [1, 2, 3], level=7, init=turned, forearm="auto")
while job.step():
    pass
after = snapshot()
print("RESULT " + json.dumps({"kernels": len(before), "compiled": sum(map(len, before.values())),
      "new": {k: sorted(set(after[k]) - set(before[k])) for k in after if after[k] != before[k]}}))
"""


def _run(args, env=None, cwd=ROOT):
    return subprocess.run(
        [sys.executable, *args], cwd=cwd, env={**os.environ, **(env or {})}, capture_output=True, text=True
    )


def test_warm_all_leaves_nothing_to_compile(tmp_path):
    out = _run(["-c", COVERAGE, str(tmp_path)])
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads(out.stdout.split("RESULT ")[-1])
    assert res["new"] == {}  # fit, track, recovery, hull-only: nothing beyond the warm-up
    # 23 signatures at this commit (the carving kernels were merged into fewer in issue 15)
    assert res["compiled"] >= 20 and res["kernels"] >= len(KERNEL_MODULES)


def _on_a_terminal(args, env):
    """Run ``python args`` with stderr on a pseudo-terminal; (exit code, what it printed there)."""
    import pty

    master, slave = pty.openpty()
    try:
        proc = subprocess.Popen(
            [sys.executable, *args], cwd=ROOT, env={**os.environ, **env}, stdout=subprocess.PIPE, stderr=slave
        )
        os.close(slave)
        chunks = []
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        proc.wait(timeout=600)
    finally:
        os.close(master)
    return proc.returncode, b"".join(chunks).decode(errors="replace").replace("\r\n", "\n")


def test_the_cli_says_compiling_only_when_it_compiles(tmp_path):
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "cache")}  # an empty cache: a first run
    cams = str(tmp_path / "c.json")
    assert _run(["-m", "engine", "cameras", "--count", "2", "--size", "80x60", "--out", cams]).returncode == 0
    argv = ["-m", "engine", "simulate", "--pose", "rigs/poses/demo.json", "--cameras", cams]
    code, first = _on_a_terminal([*argv, "--out", str(tmp_path / "m0")], env)
    assert code == 0 and first.splitlines().count(COMPILING) == 1  # once, however many kernels compile
    assert any(p.suffix == ".nbi" for p in (tmp_path / "cache").rglob("*"))
    code, second = _on_a_terminal([*argv, "--out", str(tmp_path / "m1")], env)
    assert code == 0 and COMPILING not in second  # loaded from the cache: silent
    piped = _run([*argv, "--out", str(tmp_path / "m2")], {"NUMBA_CACHE_DIR": str(tmp_path / "cold")})
    assert piped.returncode == 0 and COMPILING not in piped.stderr  # compiling, but not on a terminal
    for name in ("cam01.png", "cam02.png"):  # the same masks every way
        for k in (1, 2):
            assert (tmp_path / "m0" / name).read_bytes() == (tmp_path / f"m{k}" / name).read_bytes()
    code, version = _on_a_terminal(["-m", "engine", "--version"], env)
    assert code == 0 and COMPILING not in version
