"""The bad-input generator's machinery: a small valid workspace, one runner, the verdicts.

A case (:class:`Case`) is a command line with ``{b}`` (the shared valid inputs) and ``{d}`` (the
case's own folder) in it, and an optional ``setup(d, b)`` that writes its bad input into ``{d}``.
:func:`run_case` snapshots ``{d}`` before and after, runs the command in-process
(``engine.cli.main`` with file descriptors 1 and 2 captured, so OpenCV's C-level log lines count)
or in a subprocess, and :func:`verdict` sorts the outcome into the categories of issue 17:
``ok`` (exit 2, one line, nothing left), ``traceback``, ``partial`` (a refusal that changed the
folder), ``accepted`` (exit 0), ``lines`` (a clean refusal with other than one stderr line),
``exit`` (another exit code) and ``hang``. The cases themselves are in :mod:`tests.helpers.fuzz_cases`.
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from tests.helpers import ROOT

#: Seconds a case may take before it counts as a hang (in-process: SIGALRM; else a kill).
TIMEOUT_S = 60
#: The size of the workspace's cameras, small so that every case is cheap.
SIZE = (96, 72)


@dataclass(frozen=True)
class Case:
    """One bad input: ``argv`` (``{b}``, ``{d}`` substituted), its setup and how it may end.

    ``fault`` injects an OS error in-process (``"erofs"``: the case folder is read-only, see
    :func:`_fault`); ``prefix`` marks the one documented
    exception (a sequence that fails in mid-run keeps the poses file's prefix, which ends with a
    record of why it stopped).
    """

    name: str
    argv: tuple
    setup: object = None
    fault: str | None = None
    prefix: bool = False
    tags: tuple = field(default=())

    @property
    def command(self) -> str:
        return " ".join(self.argv[:2]) if self.argv[0] in ("calib", "bench", "export") else self.argv[0]


def build_workspace(b: Path) -> Path:
    """Valid inputs in ``b``: 3 cameras, a pose, masks (single and a 3-frame sequence), images and
    plates (single and sequence), a ChArUco board, calibration image folders, a regular file."""
    from engine.cameras.calib import make_board, write_board
    from engine.cameras.camera import make_layout, save_cameras
    from engine.capture.masks import save_masks
    from engine.model.pose import save_pose
    from engine.model.rig import load_rig
    from engine.synth.raster import simulate

    b.mkdir(parents=True, exist_ok=True)
    cams = make_layout("sphere", 3, 500.0, *SIZE)
    save_cameras(b / "cameras.json", cams)
    rig = load_rig("hand31")
    q = rig.pose_vector({"index.mp.flex": 30.0})
    save_pose(b / "pose.json", rig, q)
    masks = simulate(rig, q, cams)
    save_masks(b / "masks", cams, masks)
    for f in (1, 2, 3):
        save_masks(b / "seq", cams, masks, frame=f)
    rng = np.random.default_rng(0)
    w, h = SIZE
    for cam, m in zip(cams, masks):
        plate = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
        img = plate.copy()
        img[m > 0] = (60, 110, 200)
        for folder in ("plates", "images"):
            (b / folder).mkdir(exist_ok=True)
        cv2.imwrite(str(b / "plates" / f"{cam.name}.png"), plate)
        cv2.imwrite(str(b / "images" / f"{cam.name}.png"), img)
        (b / "imgseq" / cam.name).mkdir(parents=True, exist_ok=True)
        for f in (0, 1, 2):
            cv2.imwrite(str(b / "imgseq" / cam.name / f"{f:06d}.png"), img)
        (b / "calib" / cam.name).mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(b / "calib" / cam.name / "000000.png"), plate)
    write_board(b / "board.png", make_board((5, 4), 30.0, None, "DICT_4X4_50"), dpi=50.0)
    (b / "afile").write_text("a regular file\n")
    (b / "rig.toml").write_text("[rig]\nname = 'x'\n[[link]\nbroken\n")
    return b


def cameras_dict(b: Path) -> dict:
    return json.loads((b / "cameras.json").read_text())


def pose_dict(b: Path) -> dict:
    return json.loads((b / "pose.json").read_text())


def snapshot(d: Path) -> dict:
    """Every path under ``d`` -> (size, mtime_ns) (folders: None): what a refusal must not change."""
    out = {}
    for root, dirs, files in os.walk(d):
        for n in dirs:
            out[os.path.relpath(os.path.join(root, n), d) + "/"] = None
        for n in files:
            p = os.path.join(root, n)
            st = os.lstat(p)
            out[os.path.relpath(p, d)] = (st.st_size, st.st_mtime_ns)
    return out


@contextlib.contextmanager
def _captured_fds():
    """Capture file descriptors 1 and 2 (and sys.stdout/err) -> yields a dict filled on exit."""
    got = {}
    saved = [os.dup(1), os.dup(2)]
    files = [tempfile.TemporaryFile(), tempfile.TemporaryFile()]
    out, err = io.StringIO(), io.StringIO()
    sys.stdout.flush()
    sys.stderr.flush()
    os.dup2(files[0].fileno(), 1)
    os.dup2(files[1].fileno(), 2)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            yield got
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for s in saved:
            os.close(s)
        raw = []
        for f in files:
            f.seek(0)
            raw.append(f.read().decode("utf-8", "replace"))
            f.close()
        got["stdout"] = raw[0] + out.getvalue()
        got["stderr"] = raw[1] + err.getvalue()


class _Timeout(BaseException):
    pass


def _alarm(signum, frame):
    raise _Timeout()


@contextlib.contextmanager
def _fault(kind, d):
    """In-process OS faults under the case folder ``d``: ``erofs`` makes it a read-only file system
    for ``os.open`` (creating), ``os.mkdir`` and ``os.replace`` (what engine.io.atomic uses)."""
    if kind is None:
        yield
        return
    real = {"open": os.open, "mkdir": os.mkdir, "replace": os.replace}
    inside = str(d)

    def guard(name, path, creates=True):
        if creates and str(path).startswith(inside):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))

    def fake_open(path, flags, *a, **k):
        guard("open", path, bool(flags & (os.O_CREAT | os.O_WRONLY | os.O_RDWR)))
        return real["open"](path, flags, *a, **k)

    def fake_mkdir(path, *a, **k):
        guard("mkdir", path)
        return real["mkdir"](path, *a, **k)

    def fake_replace(src, dst, *a, **k):
        guard("replace", dst)
        return real["replace"](src, dst, *a, **k)

    os.open, os.mkdir, os.replace = fake_open, fake_mkdir, fake_replace
    try:
        yield
    finally:
        os.open, os.mkdir, os.replace = real["open"], real["mkdir"], real["replace"]


def run_inprocess(argv, fault=None, timeout=TIMEOUT_S, d=None) -> dict:
    """``engine.cli.main(argv)`` with fds 1, 2 captured: {"code", "stdout", "stderr", "escaped"}."""
    from engine.cli import main

    res = {"code": None, "escaped": None}
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(timeout)
    try:
        with _captured_fds() as got, _fault(fault, d):
            try:
                res["code"] = main(list(argv))
            except SystemExit as e:
                res["code"] = e.code if isinstance(e.code, int) else 1
            except _Timeout:
                res["code"] = "hang"
            except Exception as e:  # noqa: BLE001 (an escaped exception is the finding)
                res["escaped"] = f"{type(e).__name__}: {e}"
                res["code"] = 1
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    res.update(got)
    if res["escaped"]:
        res["stderr"] += f"\nTraceback (escaped): {res['escaped']}\n"
    return res


def run_subprocess(argv, timeout=TIMEOUT_S) -> dict:
    """``python -m engine argv`` in a subprocess, killed after ``timeout`` s."""
    try:
        p = subprocess.run(
            [sys.executable, "-m", "engine", *argv],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired as e:
        return {"code": "hang", "stdout": "", "stderr": str(e.stderr or ""), "escaped": None}
    return {"code": p.returncode, "stdout": p.stdout, "stderr": p.stderr, "escaped": None}


def expand(case: Case, b: Path, d: Path) -> list:
    return [a.replace("{b}", str(b)).replace("{d}", str(d)) for a in case.argv]


def run_case(case: Case, b: Path, d: Path, subprocess_mode=False, timeout=TIMEOUT_S) -> dict:
    """Set the case up in ``d``, run it, and return the run with ``before``/``after`` snapshots."""
    if d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True)
    if case.setup is not None:
        case.setup(d, b)
    before = snapshot(d)
    argv = expand(case, b, d)
    if subprocess_mode and case.fault is None:
        res = run_subprocess(argv, timeout)
    else:
        res = run_inprocess(argv, case.fault, timeout, d)
    res.update(argv=argv, before=before, after=snapshot(d), case=case, dir=d)
    return res


def stderr_lines(text: str) -> list:
    return [ln for ln in text.replace("\r", "\n").splitlines() if ln.strip()]


def stop_record_ok(res) -> bool:
    """A documented prefix: every new file is a poses.jsonl whose last line is a stop record."""
    new = [k for k in res["after"] if k not in res["before"] and not k.endswith("/")]
    for k in new:
        lines = (res["dir"] / k).read_text().splitlines()
        if not lines or "stopped" not in json.loads(lines[-1]):
            return False
    return True


def verdict(res) -> str:
    """The category of one run (module doc)."""
    code, err = res["code"], res["stderr"]
    if code == "hang":
        return "hang"
    if "Traceback" in err or res["escaped"]:
        return "traceback"
    if code == 0:
        return "accepted"
    changed = res["before"] != res["after"]
    if changed and not (res["case"].prefix and stop_record_ok(res)):
        return "partial"
    if code != 2:
        return "exit"
    lines = stderr_lines(err)
    if res["case"].prefix:  # the lost-frame warnings of the frames done come before the refusal
        lines = [ln for ln in lines if not ln.startswith("warning:")]
    if len(lines) != 1:
        return "lines"
    return "ok"


CATEGORIES = ("ok", "traceback", "partial", "accepted", "lines", "exit", "hang")
