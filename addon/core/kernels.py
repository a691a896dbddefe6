"""The engine's numba kernels compiled in a background process after enable, so that the first
*Estimate* does not freeze the UI while numba compiles (about 25 s on a fresh install).

:func:`start` (called by ``addon.register``) sets numba's cache folder (``runtime.configure_runtime``)
and runs ``engine.warmup.warm_all`` in a child process: the same Python (``sys.executable``), the
same ``sys.path`` and the engine imported under the same package name from the same files, so
numba's cache entries it writes (keyed by source file, signature and CPU) are the ones this
process loads on first use. The child only fills the cache; this process never waits on numba's
compiler lock for it. It is skipped when a stamp (``handhull_kernels.json`` in the cache folder)
says the cache was filled for these engine files, this numba and this Python; the stamp is
written when a child succeeds.

When the child is done (or, the stamp matching, at :func:`preload`: the main panel's first draw
or the first estimate, so that a session that never uses HandHull loads nothing), a daemon thread
of this process loads the kernels from the cache (``warm_all`` again: about 1 s of loading that
would otherwise fall on the first estimate's steps, on the main thread). A failed child is not
fatal: the thread then compiles them here (slower; the UI stays responsive), as it does when the
child cannot start (``"pending"``).

At exit (``atexit``, before Python tears its modules down) :func:`shutdown` stops the child and
waits for the thread: a thread still inside numba or LLVM when the process ends crashes it
(SIGSEGV, with or without bpy; ``tests/addon/core/test_exit.py``).

:func:`state` -> ``"compiling"``, ``"loading"``, ``"cached"`` (the stamp matched; nothing loaded
yet), ``"pending"``, ``"ready"``, ``"failed"`` (the thread failed too: the first estimate
compiles in its own steps, as before) or ``"idle"`` (never started); :func:`status_text` is the
panel's line; :func:`wait` lets a job wait a little (a modal tick stays short). Disabling the
add-on stops a running child (numba writes each cache file whole, so a stopped child leaves no
broken entry).
"""

from __future__ import annotations

import atexit
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from .ids import ROOT

#: The extension's folder (holds ``addon/`` and ``engine/``).
FOLDER = Path(__file__).resolve().parents[2]
STAMP = "handhull_kernels.json"
#: What the child runs: argv[1] is JSON {"root", "folder", "path"}.
CHILD = """
import importlib, json, sys, types
cfg = json.loads(sys.argv[1])
sys.path[:] = cfg["path"]
root = cfg["root"]
if root:
    parts = root.split(".")
    for i in range(1, len(parts) + 1):
        name = ".".join(parts[:i])
        if name not in sys.modules:
            m = types.ModuleType(name)
            m.__path__ = [cfg["folder"]] if i == len(parts) else []
            sys.modules[name] = m
else:
    sys.path.insert(0, cfg["folder"])
warm = importlib.import_module((root + "." if root else "") + "engine.warmup")
print(json.dumps({"seconds": warm.warm_all()}), flush=True)
"""

#: Process state (never saved): the child, when it started and ended, its log file, the verdict.
CHILD_STATE: dict = {
    "proc": None,
    "thread": None,
    "started": None,
    "ended": None,
    "log": None,
    "state": "idle",
    "error": "",
}
#: The states in which a job waits (the child compiles, or this process loads in a thread).
BUSY = ("compiling", "loading")
#: How long the process waits at exit for a loading thread (from the cache: about 1 s; a compile
#: in this process, after a failed child: about 25 s on a quiet machine).
EXIT_WAIT_S = 300.0


def cache_folder() -> Path:
    """Where numba's cache lives: ``NUMBA_CACHE_DIR``, else ``__pycache__`` beside the engine."""
    chosen = os.environ.get("NUMBA_CACHE_DIR")
    return Path(chosen) if chosen else FOLDER / "engine" / "__pycache__"


def fingerprint() -> str:
    """A hash of what numba's cache depends on: every engine source file (path, size, mtime),
    the numba version, this Python and the cache folder."""
    from importlib import metadata

    h = hashlib.sha256()
    try:
        h.update(metadata.version("numba").encode())
    except metadata.PackageNotFoundError:
        h.update(b"numba ?")
    h.update(f"{sys.version}|{sys.executable}|{cache_folder()}".encode())
    for p in sorted((FOLDER / "engine").rglob("*.py")):
        st = p.stat()
        h.update(f"{p.relative_to(FOLDER).as_posix()}|{st.st_size}|{st.st_mtime_ns}".encode())
    return h.hexdigest()


def _stamp_matches(fp=None) -> bool:
    try:
        data = json.loads((cache_folder() / STAMP).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return data.get("fingerprint") == (fp or fingerprint())


def _write_stamp(fp: str, seconds) -> None:
    path = cache_folder() / STAMP
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"fingerprint": fp, "seconds": seconds}), encoding="utf-8")
        os.replace(tmp, path)
    except OSError:  # a read-only cache folder: the child's work is still in numba's cache
        pass


def start(force: bool = False) -> str:
    """Start the background compile unless it runs or the stamp says the cache is filled; returns
    :func:`state`. ``force`` ignores the stamp (the tests' way to see a real compile)."""
    from .runtime import configure_runtime

    if CHILD_STATE["state"] in BUSY or (CHILD_STATE["state"] in ("cached", "pending", "ready") and not force):
        return state()
    configure_runtime()
    fp = fingerprint()
    if not force and _stamp_matches(fp):
        CHILD_STATE.update(proc=None, state="cached", error="")
        return "cached"
    log = Path(tempfile.mkstemp(prefix="handhull_kernels_", suffix=".log")[1])
    cfg = json.dumps({"root": ROOT, "folder": str(FOLDER), "path": list(sys.path)})
    flags = getattr(subprocess, "CREATE_NO_WINDOW", 0)  # Windows: no console window pops up
    try:
        with open(log, "wb") as out:
            proc = subprocess.Popen(
                [sys.executable, "-c", CHILD, cfg],
                stdout=out,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                creationflags=flags,
            )
    except OSError as e:  # no usable Python binary: the thread compiles them here, at preload()
        CHILD_STATE.update(proc=None, state="pending", error=f"cannot start {sys.executable}: {e}")
        print(
            f"handhull: the background kernel compile did not start: {CHILD_STATE['error']}", file=sys.stderr
        )
        return "pending"
    CHILD_STATE.update(
        proc=proc, started=time.monotonic(), ended=None, log=log, state="compiling", error="", fingerprint=fp
    )
    _shutdown_at_exit()
    return "compiling"


def _shutdown_at_exit() -> None:
    """Register :func:`shutdown` with ``atexit`` once (when the first child or thread starts)."""
    if not CHILD_STATE.get("atexit"):
        atexit.register(shutdown)
        CHILD_STATE["atexit"] = True


def _log_tail(lines: int = 1) -> str:
    try:
        text = CHILD_STATE["log"].read_text(encoding="utf-8", errors="replace").strip().splitlines()
    except (OSError, AttributeError):
        return ""
    return " | ".join(text[-lines:])


def preload() -> str:
    """Start loading the cached kernels into this process in the background (state ``"cached"``,
    or ``"pending"`` when the child could not start, -> ``"loading"``); returns :func:`state`.
    Not done at enable: registering imports no engine."""
    if state() in ("cached", "pending"):
        CHILD_STATE.update(started=time.monotonic(), ended=None)
        _load_in_thread()
    return state()


def _load_in_thread() -> None:
    """Load the kernels into this process in a daemon thread (``warm_all``: from the cache the
    child filled, or compiled here if the child failed), so no estimate step has to."""
    from .runtime import engine_module

    def run():
        try:
            engine_module("warmup").warm_all()
        except Exception as e:  # reported on the panel; the estimate then compiles in-process
            error = f"{type(e).__name__}: {e}"
            print(f"handhull: loading the kernels failed: {error}", file=sys.stderr, flush=True)
            CHILD_STATE.update(state="failed", error=error, ended=time.monotonic())  # after the message
            return
        CHILD_STATE.update(state="ready", ended=time.monotonic())

    CHILD_STATE["state"] = "loading"
    CHILD_STATE["thread"] = thread = threading.Thread(target=run, name="handhull-kernels", daemon=True)
    _shutdown_at_exit()
    thread.start()


def state() -> str:
    """``"idle"``, ``"compiling"`` (the child runs), ``"cached"``, ``"loading"`` (this process
    loads them in a thread), ``"ready"`` or ``"failed"``; polls the child."""
    proc = CHILD_STATE["proc"]
    if CHILD_STATE["state"] == "compiling" and proc is not None and proc.poll() is not None:
        if proc.returncode == 0:
            last = _log_tail()
            try:
                seconds = json.loads(last)["seconds"]
            except (ValueError, KeyError, TypeError):
                seconds = None
            _write_stamp(CHILD_STATE["fingerprint"], seconds)
            CHILD_STATE["error"] = ""
        else:  # not fatal: the thread compiles them in this process instead
            CHILD_STATE["error"] = _log_tail() or f"exit code {proc.returncode}"
            print(f"handhull: the background kernel compile failed: {CHILD_STATE['error']}", file=sys.stderr)
        _load_in_thread()
    return CHILD_STATE["state"]


def elapsed_s() -> float:
    """Seconds the child has run (until it ended), 0 if none ran."""
    if CHILD_STATE["started"] is None:
        return 0.0
    return (CHILD_STATE["ended"] or time.monotonic()) - CHILD_STATE["started"]


def wait(timeout_s: float) -> str:
    """Wait up to ``timeout_s`` for the child and the loading thread; returns :func:`state`."""
    end = time.monotonic() + timeout_s
    while state() in BUSY and time.monotonic() < end:
        left = max(0.0, end - time.monotonic())
        if CHILD_STATE["state"] == "compiling":
            try:
                CHILD_STATE["proc"].wait(timeout=left)
            except subprocess.TimeoutExpired:
                pass
        else:
            CHILD_STATE["thread"].join(timeout=left)
    return state()


def status_text() -> str:
    """The panel's line: what the kernels are doing."""
    now = state()
    if now == "compiling":
        return f"Kernels: compiling (first run only), {elapsed_s():.0f} s"
    if now == "loading":
        if CHILD_STATE["error"]:
            return f"Kernels: compiling in Blender (the background process failed), {elapsed_s():.0f} s"
        return "Kernels: loading"
    if now in ("ready", "cached"):
        return "Kernels: ready"
    if now == "pending":
        return "Kernels: compiled in Blender on first use (the background process did not start)"
    if now == "failed":
        return "Kernels: could not be prepared; the first estimate compiles them"
    return "Kernels: compiled on first use"


def stop() -> None:
    """Stop a running child (disable); its finished cache entries stay. A loading thread is left
    to finish (it cannot be stopped; it only loads)."""
    proc = CHILD_STATE["proc"]
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    CHILD_STATE["proc"] = None
    if CHILD_STATE["state"] == "compiling":
        CHILD_STATE.update(state="idle", started=None, ended=None)


def shutdown(timeout_s: float = EXIT_WAIT_S) -> None:
    """At exit (``atexit``; Python runs it before it tears down its modules): stop a running child
    and wait for the loading thread (the module doc says why it must not outlive the process)."""
    stop()
    thread = CHILD_STATE["thread"]
    if thread is not None and thread.is_alive():
        print("handhull: waiting for the kernels to finish loading before exit", file=sys.stderr, flush=True)
        thread.join(timeout_s)
