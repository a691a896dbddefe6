"""The extension zip: it ships the product only, installs into a fresh Blender user folder and
does the whole job.

Builds the linux-x64 zip once with tools/build_extension.py (wheels are downloaded once into
build/wheels/), lists it, then runs tests/helpers/extension_e2e.py in a Python that sees bpy and
numpy but not the venv's numba, llvmlite or cv2, so the extension must work from its bundled
wheels alone. The stage alone (no wheels, no build) is checked by a fast test.
"""

import ast
import importlib.util
import json
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import ROOT
from tests.helpers.addon_scene import FAR_DEG, FAR_SHIFT_MM, FAR_WRIST_DEG, check_estimate

pytestmark = pytest.mark.blender
#: The estimate's start (tests/helpers/extension_e2e.py): addon_scene's far start, seed 2. Doing
#: nothing scores 5 mm, 8 deg, finger mean 6.2, max 14 deg. The estimate (8 cameras 240x180,
#: level 7), run on the source tree for far-start seeds 1-7: 0.19 mm, 1.03 deg, finger mean 0.65,
#: max 1.37 deg on every seed (the recovery's search from rest decides), inside addon_scene.LIMITS
#: (measured on 6 cameras) by a factor of 2.9-7.
START = json.dumps({"seed": 2, "deg": FAR_DEG, "wrist_deg": FAR_WRIST_DEG, "shift_mm": FAR_SHIFT_MM})
HIDDEN = ("numba", "llvmlite", "cv2", "opencv", "threadpoolctl")
#: Never in the zip: tests, benchmarks, the demo, caches, development files.
NOT_SHIPPED = (
    "tests/",
    "engine/bench/",
    "bench/",
    ".venv-peer/",
    "addon/demo/",
    "tools/",
    "docs/",
    "build/",
    "dist/",
    "out/",
)
#: Must be in the zip: the package root, each layer of the add-on, the engine, the rig.
SHIPPED = (
    "__init__.py",
    "blender_manifest.toml",
    "addon/__init__.py",
    "addon/core/runtime.py",
    "addon/convert/inputs.py",
    "addon/jobs/modal.py",
    "addon/ui/ops/base.py",
    "engine/__init__.py",
    "engine/voxels/carve_kernels.py",
    "rigs/hand31.toml",
)


def _build_tool():
    spec = importlib.util.spec_from_file_location("build_extension", ROOT / "tools" / "build_extension.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _files(folder: Path) -> set:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}


def _engine_modules_used(source: str) -> set:
    return set(re.findall(r'engine_module\("([a-z_.]+)"\)', source))


def _check_product_only(names: set, read) -> None:
    """``names``: the shipped files ("/"-separated); ``read(name)``: a shipped file's text."""
    unwanted = {n for n in names if n.startswith(NOT_SHIPPED)}
    unwanted |= {n for n in names if "__pycache__/" in n or n.endswith((".pyc", ".nbi", ".nbc"))}
    assert not unwanted, sorted(unwanted)
    assert set(SHIPPED) <= names, set(SHIPPED) - names
    modules = {
        n[: -len(".py")].replace("/", ".").removesuffix(".__init__") for n in names if n.endswith(".py")
    }
    for name in sorted(n for n in names if n.startswith("addon/") and n.endswith(".py")):
        source = read(name)
        for used in _engine_modules_used(source):  # what the add-on loads from the engine is there
            assert f"engine.{used}" in modules, (name, used)
        package = name[: -len(".py")].replace("/", ".").removesuffix(".__init__")
        if not name.endswith("__init__.py"):
            package = package.rpartition(".")[0]
        for node in ast.walk(ast.parse(source)):  # every relative import resolves inside the zip
            if isinstance(node, ast.ImportFrom) and node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
                subs = {f"{target}.{a.name}" for a in node.names}
                assert target in modules or subs <= modules, (name, target)


def test_the_stage_holds_only_the_product(tmp_path):
    stage = _build_tool().stage(["linux-x64"], [], tmp_path / "stage")
    names = _files(stage)
    _check_product_only(names, lambda n: (stage / n).read_text(encoding="utf-8"))
    tracked = subprocess.run(
        ["git", "ls-files", "addon", "engine", "rigs"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    expected = {n for n in tracked if not n.startswith(NOT_SHIPPED)} | {
        "__init__.py",
        "blender_manifest.toml",
    }
    assert names == expected  # everything else of the package is staged


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """(zip path, stage folder) of the linux-x64 build."""
    tmp = tmp_path_factory.mktemp("build")
    dist = tmp / "dist"
    subprocess.run(
        [
            sys.executable,
            str(ROOT / "tools" / "build_extension.py"),
            "--platform",
            "linux-x64",
            "--out",
            str(dist),
            "--stage",
            str(tmp / "stage"),
        ],
        check=True,
        cwd=ROOT,
    )
    (zip_path,) = dist.glob("handhull-*-linux_x64.zip")
    return zip_path, tmp / "stage"


def test_zip_ships_the_product_only(built):
    zip_path, stage = built
    with zipfile.ZipFile(zip_path) as z:
        names = {n for n in z.namelist() if not n.endswith("/")}
        _check_product_only(
            {n for n in names if not n.startswith("wheels/")}, lambda n: z.read(n).decode("utf-8")
        )
    assert names == _files(stage)  # the stage is what ships
    wheels = sorted(n.removeprefix("wheels/").split("-")[0] for n in names if n.startswith("wheels/"))
    assert wheels == ["llvmlite", "llvmlite", "numba", "numba", "opencv_python_headless", "threadpoolctl"]


def _bare_site(tmp_path) -> Path:
    """A folder of links to the venv's site-packages minus numba, llvmlite, OpenCV and threadpoolctl."""
    import numpy

    site = Path(numpy.__file__).resolve().parent.parent
    bare = tmp_path / "site"
    bare.mkdir()
    for entry in site.iterdir():
        if entry.name.lower().startswith(HIDDEN) or entry.suffix == ".pth":
            continue
        (bare / entry.name).symlink_to(entry)
    return bare


def test_installed_zip_estimates_a_frame(built, tmp_path):
    zip_path, _ = built
    home = tmp_path / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "NUMBA"))}
    env.update(HOME=str(home), PYTHONPATH=str(_bare_site(tmp_path)), PYTHONNOUSERSITE="1")
    r = subprocess.run(
        [sys.executable, "-S", str(ROOT / "tests" / "helpers" / "extension_e2e.py"), str(zip_path), START],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    assert r.returncode == 0 and lines, (r.stdout[-3000:], r.stderr[-5000:])
    res = json.loads(lines[-1][len("RESULT ") :])
    assert res["preinstalled"] == []  # numba, llvmlite, cv2 and threadpoolctl come from the zip only
    assert res["install"] == ["FINISHED"] and res["enabled"] and res["operator"] and res["prefs"]
    assert res["engine_at_register"] == []
    assert res["numba_file"].startswith(str(home)) and res["cv2_file"].startswith(str(home))
    assert res["numba_cache"] == res["user_dir"] and res["numba_cache"].startswith(str(home))
    assert res["cache_files"] > 0
    # numpy was loaded before the add-on, as in Blender: the engine set its BLAS to one thread
    assert res["threadpoolctl_file"].startswith(str(home))
    assert res["blas_threads"] and set(res["blas_threads"]) == {1}  # numpy's, and any other loaded
    # enabling compiled the kernels in a background process of the installed extension, which
    # the estimate waited for, and left its stamp in the user folder
    assert res["kernels_at_enable"] == "compiling" and res["kernels_after"] == "ready"
    assert res["kernels_error"] == "" and res["stamp"]
    print(f"\ninstalled zip {zip_path.name} ({zip_path.stat().st_size / 2**20:.1f} MiB), ", end="")
    print(f"{100 * res['outside']:.2f} % outside", end="")
    check_estimate(res["est"], np.array(res["truth"]), np.array(res["init"]), what="installed zip")
    # measured 0.06 % on the source tree (the far start leaves 50-65 % outside on the operators' scene)
    assert res["outside"] < 0.005
