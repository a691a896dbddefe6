"""The tree's own rules: modules stay small, packages say what they hold, public names stay
functions. (Imports: tests/engine/test_imports.py and tests/addon/core/test_layers.py.)
"""

import ast
import subprocess
import sys

from tests.helpers import ROOT

PACKAGES = ("engine", "addon")
#: Modules allowed past MAX_LINES, each with the reason it is one file.
LONG_OK = {
    # The LM's rows, cost and rotation-score kernels share their projection, outline, Jacobian and
    # robust-kernel helpers: one connected set of numba functions. numba's cache checks only the
    # caller's own file, so a helper moved to another file leaves its callers' caches stale after
    # an edit (checked); kept together on purpose.
    "engine.solvers.lm.kernels_objective": "one connected set of numba kernels",
    # The carve runs every octree level and the voxel assembly in one kernel call (carve_octree)
    # with its projection, box and count helpers inlined: the same connected set and cache reason.
    "engine.voxels.carve_kernels": "one connected set of numba kernels",
}
MAX_LINES = 500


def _modules(top: str) -> dict:
    """Dotted module name -> path, for every .py file under ``top``."""
    out = {}
    for path in sorted((ROOT / top).rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def test_modules_stay_small():
    long = {}
    for top in PACKAGES:
        for mod, path in _modules(top).items():
            n = len(path.read_text().splitlines())
            if n > MAX_LINES and mod not in LONG_OK:
                long[mod] = n
    assert long == {}


def test_every_package_says_what_it_holds():
    for top in PACKAGES:
        for init in sorted((ROOT / top).rglob("__init__.py")):
            doc = ast.get_docstring(ast.parse(init.read_text()))
            assert doc and len(doc.split()) >= 8, f"{init.relative_to(ROOT)} has no opening paragraph"


def test_public_names_stay_functions():
    """``engine.carve`` once turned into the submodule after its first call: fetch every name twice."""
    code = (
        "import types, engine\n"
        "bad = []\n"
        "for n in engine.__all__:\n"
        "    for _ in range(2):\n"
        "        if isinstance(getattr(engine, n), types.ModuleType): bad.append(n)\n"
        "    ns = {}\n"
        "    exec(f'from engine import {n} as v', ns)\n"
        "    if isinstance(ns['v'], types.ModuleType): bad.append(n)\n"
        "print(sorted(set(bad)), len(engine.__all__))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    bad, count = out.stdout.rsplit(" ", 1)
    assert bad == "[]" and int(count) >= 25
