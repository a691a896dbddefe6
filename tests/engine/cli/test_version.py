"""One version everywhere, ``--version``, and the ``handhull`` console script of a real install."""

import json
import os
import shutil
import subprocess
import sys
import tomllib
import zipfile

import pytest

import engine
from tests.helpers import ROOT


def _run(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, **kw)


def test_version_is_written_once_and_agrees():
    assert engine.__version__.count(".") == 2 and all(p.isdigit() for p in engine.__version__.split("."))
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert "version" not in project["project"] and project["project"]["dynamic"] == ["version"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "engine.__version__"}
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text(encoding="utf-8"))
    assert manifest["version"] == engine.__version__


def test_python_m_engine_version():
    r = _run([sys.executable, "-m", "engine", "--version"], cwd=ROOT)
    assert r.returncode == 0 and r.stdout == f"HandHull {engine.__version__}\n" and r.stderr == ""


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The project built as a wheel from a copy of what it packages, installed into a folder."""
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"
    src.mkdir()
    shutil.copy2(ROOT / "pyproject.toml", src)
    ignore = shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc")
    for name in ("engine", "rigs"):
        shutil.copytree(ROOT / name, src / name, ignore=ignore)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    r = _run([*pip, "wheel", "--no-deps", "-w", str(tmp / "wheel"), str(src)])
    assert r.returncode == 0, r.stderr[-3000:]
    (whl,) = (tmp / "wheel").glob("handhull-*.whl")
    r = _run([*pip, "install", "--no-deps", "--no-compile", "--target", str(tmp / "site"), str(whl)])
    assert r.returncode == 0, r.stderr[-3000:]
    return whl, tmp / "site"


def test_wheel_holds_the_engine_its_rigs_and_the_script(installed):
    whl, _ = installed
    with zipfile.ZipFile(whl) as z:
        names = set(z.namelist())
        info = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
        entry = z.read(info).decode()
        meta = z.read(info.replace("entry_points.txt", "METADATA")).decode()
    assert f"Version: {engine.__version__}\n" in meta
    assert "[console_scripts]\nhandhull = engine.cli:script" in entry
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"engine", "rigs"}  # never the add-on, the tests or the tools
    assert {"engine/cli/__init__.py", "engine/bench/__init__.py", "rigs/hand31.toml"} <= names
    assert "rigs/bonemaps/mixamo.json" in names and "rigs/poses/demo.json" in names


def test_console_script_runs_from_the_install(installed, tmp_path):
    _, site = installed
    script = site / "bin" / "handhull"
    assert script.is_file()
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env["PYTHONPATH"] = str(site)  # the installed copy only: the repository is not on the path
    r = _run([str(script), "--version"], cwd=tmp_path, env=env)
    assert r.returncode == 0 and r.stdout == f"HandHull {engine.__version__}\n", r.stderr
    r = _run([str(script), "rig", "--list-dofs", "--json"], cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr
    dofs = json.loads(r.stdout)
    assert len(dofs) == 31 and dofs[0]["name"] == "global.tx"
    r = _run([str(script), "rig", "--rig", "nosuchrig", "--list-dofs"], cwd=tmp_path, env=env)
    assert r.returncode == 2 and r.stderr.startswith("error: ") and r.stderr.count("\n") == 1
    assert "usage: handhull" in _run([str(script), "--help"], cwd=tmp_path, env=env).stdout
    where = _run(
        [sys.executable, "-c", "import engine.model.rig as r; print(r.RIGS_DIR)"], cwd=tmp_path, env=env
    )
    assert where.returncode == 0 and where.stdout.strip() == str(site / "rigs")
