"""blender_manifest.toml: valid for the running Blender's own extension tool, its tags from
Blender's list, files the only permission, and the Blender range it claims is the one tested."""

import re
import subprocess
import sys
import tomllib

import bpy
import pytest

from tests.addon.test_extension import _build_tool
from tests.helpers import ROOT

pytestmark = pytest.mark.blender
MANIFEST = ROOT / "blender_manifest.toml"


def _manifest() -> dict:
    return tomllib.loads(MANIFEST.read_text(encoding="utf-8"))


def _version(text: str) -> tuple:
    return tuple(int(p) for p in text.split("."))


def _tested_versions() -> list:
    """Every bpy the add-on tests run on: the Makefile's ``BPY_OTHER`` and requirements.txt's bpy."""
    make = (ROOT / "Makefile").read_text(encoding="utf-8")
    others = re.search(r"(?m)^BPY_OTHER := (.+)$", make).group(1).split()
    main = re.search(r"(?m)^bpy==(\S+)$", (ROOT / "requirements.txt").read_text(encoding="utf-8"))
    ci = re.search(r"(?m)^BPY_CI := (\S+)$", make).group(1)
    assert ci in others  # CI's LTS is one of the tested versions
    return sorted([*others, main.group(1)], key=_version)


def _validate(folder, tags) -> subprocess.CompletedProcess:
    cli, _ = _build_tool().blender_cli()
    return subprocess.run(
        [sys.executable, str(cli), "validate", str(folder), f"--valid-tags={tags}"],
        capture_output=True,
        text=True,
    )


def test_running_blenders_extension_tool_accepts_it_and_checks_tags(tmp_path):
    _, tags = _build_tool().blender_cli()
    (tmp_path / "__init__.py").write_text("", encoding="utf-8")
    (tmp_path / "blender_manifest.toml").write_bytes(MANIFEST.read_bytes())
    r = _validate(tmp_path, tags)
    assert r.returncode == 0, r.stdout + r.stderr
    text = MANIFEST.read_text(encoding="utf-8").replace('"Tracking"', '"Motion Capture"')
    (tmp_path / "blender_manifest.toml").write_text(text, encoding="utf-8")
    r = _validate(tmp_path, tags)  # the same tool refuses a tag that is not Blender's
    assert r.returncode != 0 and "Motion Capture" in r.stdout + r.stderr


def test_fields_the_platform_shows():
    m = _manifest()
    assert re.fullmatch(r"https://[^\s/]+/\S+", m["website"])
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert project["project"]["urls"]["Homepage"] == m["website"]  # one address
    assert m["copyright"] and all(re.fullmatch(r"\d{4}(-\d{4})? \S.*", c) for c in m["copyright"])
    _, tags_file = _build_tool().blender_cli()
    allowed = {}
    exec(compile(tags_file.read_text(encoding="utf-8"), str(tags_file), "exec"), allowed)
    assert m["tags"] and set(m["tags"]) <= allowed["addons"] - {"All"}
    assert len(set(m["tags"])) == len(m["tags"])


def test_files_is_the_only_permission():
    perms = _manifest()["permissions"]
    assert list(perms) == ["files"]
    assert perms["files"].strip() and not perms["files"].endswith(".")


def test_blender_range_is_what_is_tested():
    m = _manifest()
    tested = _tested_versions()
    assert m["blender_version_min"] == tested[0]  # the oldest Blender the add-on tests run on
    assert "blender_version_max" not in m  # 5.1+ is not run here, but not refused either
    assert bpy.app.version >= _version(m["blender_version_min"])  # this Blender is admitted
    assert ".".join(map(str, bpy.app.version)) in tested  # and is one of the tested ones
