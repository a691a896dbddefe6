"""Run the add-on tests (``tests/addon``: the installed-zip test included) on several Blenders, one
venv each, and print a table: bpy version, pytest's outcome counts, wall time.

    python tools/test_blender.py VENV [VENV ...] [-- PYTEST ARGS]

Behind ``make test-blender`` (the venvs ``.venv-bpy<version>`` and ``.venv``). Each venv runs
``python -m pytest tests/addon`` in the repository, one after the other (never at
once: the timings would mix). Exit code 1 when any version fails, 2 when a venv is missing.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
COUNTS = re.compile(r"(\d+) (passed|failed|errors?|skipped|xfailed|xpassed|deselected)")


def bpy_version(python: Path) -> str:
    """The bpy version installed for ``python`` (without importing it: that takes seconds)."""
    code = "import importlib.metadata as m; print(m.version('bpy'))"
    r = subprocess.run([str(python), "-c", code], capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(f"error: {python} has no bpy ({r.stderr.strip().splitlines()[-1:]})")
    return r.stdout.strip()


def outcome(last_line: str) -> dict:
    """pytest's summary line (``== 3 failed, 80 passed in 12.3s ==``) -> {"passed": 80, ...}."""
    return {k.rstrip("s") if k.startswith("error") else k: int(n) for n, k in COUNTS.findall(last_line)}


def run(venv: Path, extra: list) -> dict:
    python = venv / "bin" / "python"
    if not python.is_file():
        raise SystemExit(f"error: {python} not found (make test-blender creates the venvs)")
    version = bpy_version(python)
    print(f"== bpy {version} ({venv})", flush=True)
    t0 = time.perf_counter()
    cmd = [str(python), "-m", "pytest", "-p", "no:cacheprovider", "tests/addon", *extra]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    last = ""
    for line in p.stdout:
        print(line, end="", flush=True)
        if line.strip():
            last = line
    rc = p.wait()
    return {"bpy": version, "rc": rc, "counts": outcome(last), "seconds": time.perf_counter() - t0}


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = argv[argv.index("--") + 1 :] if "--" in argv else []
    venvs = [Path(a) for a in (argv[: argv.index("--")] if "--" in argv else argv)]
    if not venvs:
        raise SystemExit("usage: python tools/test_blender.py VENV [VENV ...] [-- PYTEST ARGS]")
    rows = [run(v, extra) for v in venvs]
    print("\n| bpy | result | passed | failed | errors | skipped | minutes |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for r in rows:
        c = r["counts"]
        ok = "pass" if r["rc"] == 0 else f"FAIL (exit {r['rc']})"
        print(
            f"| {r['bpy']} | {ok} | {c.get('passed', 0)} | {c.get('failed', 0)} | {c.get('error', 0)} "
            f"| {c.get('skipped', 0)} | {r['seconds'] / 60:.1f} |"
        )
    return 0 if all(r["rc"] == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
