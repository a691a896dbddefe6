"""Build the HandHull extension zips, one per platform, with numba, llvmlite, OpenCV and threadpoolctl
bundled.

    python tools/build_extension.py [--platform linux-x64 ...] [--wheels build/wheels] [--out dist]

Steps: download the wheels (``pip download --only-binary=:all: --no-deps``) for Python 3.11
(Blender 4.2-5.0) and 3.13 (Blender 5.1+) into the cache folder (kept between runs: pip skips
files it already has); stage the package (``__init__.py``, ``addon/``, ``engine/``, ``rigs/``,
the manifest with a ``wheels`` list added) under ``build/stage``; build with the extension
command line shipped inside the bpy wheel (``blender_ext.py build --split-platforms``), then
validate each zip with it. numpy is never bundled (Blender ships its own).

What ships: the manifest's ``[build] paths_exclude_pattern`` decides, and staging applies it with
the extension command line's own matcher, so the stage holds exactly what the zip holds: no
tests, benchmarks (``engine/bench/``), demo (``addon/demo/``), caches or development files.

Wheels: numba 0.68.1 + llvmlite 0.50.0 (the versions pinned in requirements.txt) everywhere
except macos-x64, which numba stopped building for after 0.62: there numba 0.62.1 + llvmlite
0.45.1. OpenCV (``opencv-python-headless``, for mask I/O, which ``engine/capture/masks.py``
does with cv2) is an abi3 wheel: one file per platform serves both Python versions.
threadpoolctl (``engine/runtime.py`` holds Blender's numpy BLAS at one thread with it) is pure
Python: one wheel serves every platform and ships once.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import importlib.util
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PYTHONS = ("3.11", "3.13")
OPENCV = "opencv-python-headless==4.11.0.86"
NUMBA = ("numba==0.68.1", "llvmlite==0.50.0")
THREADPOOLCTL = "threadpoolctl==3.6.0"
#: Blender platform -> (pip platform tags, packages)
PLATFORMS = {
    "linux-x64": (
        ("manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"),
        (*NUMBA, OPENCV, THREADPOOLCTL),
    ),
    "windows-x64": (("win_amd64",), (*NUMBA, OPENCV, THREADPOOLCTL)),
    "macos-arm64": (
        ("macosx_11_0_arm64", "macosx_12_0_arm64", "macosx_13_0_arm64", "macosx_14_0_arm64"),
        (*NUMBA, OPENCV, THREADPOOLCTL),
    ),
    "macos-x64": (
        ("macosx_10_15_x86_64", "macosx_11_0_x86_64", "macosx_12_0_x86_64", "macosx_13_0_x86_64"),
        ("numba==0.62.1", "llvmlite==0.45.1", OPENCV, THREADPOOLCTL),
    ),
}
STAGED = ("__init__.py", "addon", "engine", "rigs")


def blender_cli() -> tuple:
    """(blender_ext.py, tags.py) inside the installed bpy wheel."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        raise SystemExit("error: the bpy module is not installed (pip install bpy==5.0.1)")
    base = Path(spec.origin).parent
    version = next(p.name for p in base.iterdir() if re.fullmatch(r"\d+\.\d+", p.name))
    cli = base / version / "scripts/addons_core/bl_pkg/cli/blender_ext.py"
    tags = base / version / "scripts/modules/_bpy_internal/extensions/tags.py"
    return cli, tags


def excluded_matcher(manifest_text: str):
    """``test(relpath) -> bool``: True for what the manifest's ``paths_exclude_pattern`` keeps out
    of the zip (``relpath`` uses ``/``, relative to the package root, a folder ends with ``/``).
    The matcher is the extension command line's own (``PathPatternMatch`` in blender_ext.py)."""
    patterns = tomllib.loads(manifest_text).get("build", {}).get("paths_exclude_pattern", [])
    cli, _ = blender_cli()
    spec = importlib.util.spec_from_file_location("handhull_blender_ext_cli", cli)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.PathPatternMatch(list(patterns)).test_path


@contextlib.contextmanager
def _locked(path: Path):
    """Hold an exclusive lock on ``path``: two builds at once (``make test`` runs two Blenders
    side by side) share one wheel cache, and pip reuses a file it finds there even while the other
    build's pip is still writing it."""
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def download_wheels(platform: str, cache: Path) -> list:
    """Download (or reuse) the platform's wheels for every Python version; returns their paths."""
    tags, packages = PLATFORMS[platform]
    dest = cache / platform
    dest.mkdir(parents=True, exist_ok=True)
    with _locked(cache / f".{platform}.lock"):
        for py in PYTHONS:
            cmd = [
                sys.executable,
                "-m",
                "pip",
                "download",
                "--disable-pip-version-check",
                "-q",
                "--only-binary=:all:",
                "--no-deps",
                "--python-version",
                py,
                "-d",
                str(dest),
            ]
            for t in tags:
                cmd += ["--platform", t]
            subprocess.run(cmd + list(packages), check=True)
    names = {p.split("==")[0].replace("-", "_") for p in packages}
    versions = {p.split("==")[0].replace("-", "_"): p.split("==")[1] for p in packages}
    wheels = []
    for w in sorted(dest.glob("*.whl")):
        dist, version = w.name.split("-")[:2]
        if dist.lower() in names and versions[dist.lower()] == version:
            wheels.append(w)
    pys = {("cp311" in w.name, "cp313" in w.name, "abi3" in w.name) for w in wheels}
    if len(wheels) != 6 or not pys:
        raise SystemExit(
            f"error: expected 6 wheels for {platform} (numba and llvmlite x 2 Pythons, "
            f"opencv abi3, threadpoolctl), found {[w.name for w in wheels]}"
        )
    if any(w.name.startswith("numpy") for w in wheels):
        raise SystemExit("error: numpy must never be bundled")
    return wheels


def staged_manifest(text: str, wheels: list, platforms: list) -> str:
    """The repo manifest with ``platforms`` and ``wheels`` set (top-level keys, before any table)."""
    text = re.sub(r"(?m)^platforms\s*=.*\n", "", text)
    head, sep, tail = text.partition("\n[")
    lines = [
        "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]",
        "wheels = [",
        *[f'  "./wheels/{w.name}",' for w in wheels],
        "]",
    ]
    return head.rstrip("\n") + "\n" + "\n".join(lines) + "\n" + sep + tail


def stage(platforms: list, wheels: list, stage_dir: Path) -> Path:
    """Copy what ships (:data:`STAGED` minus the manifest's exclusions), the wheels and the
    manifest with ``platforms`` and ``wheels`` set into ``stage_dir`` (wiped first)."""
    manifest = (ROOT / "blender_manifest.toml").read_text(encoding="utf-8")
    excluded = excluded_matcher(manifest)

    def ignore(folder, names):
        rel = Path(folder).relative_to(ROOT).as_posix()
        return {n for n in names if excluded(f"{rel}/{n}" + ("/" if Path(folder, n).is_dir() else ""))}

    if stage_dir.exists():
        shutil.rmtree(stage_dir)
    stage_dir.mkdir(parents=True)
    for name in STAGED:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, stage_dir / name, ignore=ignore)
        else:
            shutil.copy2(src, stage_dir / name)
    (stage_dir / "wheels").mkdir()
    for w in wheels:
        shutil.copy2(w, stage_dir / "wheels" / w.name)
    (stage_dir / "blender_manifest.toml").write_text(
        staged_manifest(manifest, wheels, platforms), encoding="utf-8"
    )
    return stage_dir


def build(platforms: list, cache: Path, out: Path, stage_dir: Path) -> list:
    """Build and validate one zip per platform; returns the zip paths."""
    cli, tags = blender_cli()
    wheels = []
    for p in platforms:
        wheels += download_wheels(p, cache)
    wheels = sorted({w.name: w for w in wheels}.values(), key=lambda w: w.name)  # a pure wheel once
    src = stage(platforms, wheels, stage_dir)
    out.mkdir(parents=True, exist_ok=True)
    subprocess.run([sys.executable, str(cli), "validate", str(src), f"--valid-tags={tags}"], check=True)
    subprocess.run(
        [
            sys.executable,
            str(cli),
            "build",
            "--source-dir",
            str(src),
            "--output-dir",
            str(out),
            "--split-platforms",
            f"--valid-tags={tags}",
        ],
        check=True,
    )
    version = re.search(r'(?m)^version\s*=\s*"([^"]+)"', (src / "blender_manifest.toml").read_text()).group(1)
    zips = []
    for p in platforms:
        z = out / f"handhull-{version}-{p.replace('-', '_')}.zip"
        if not z.is_file():
            raise SystemExit(
                f"error: the build did not write {z}; found {sorted(x.name for x in out.iterdir())}"
            )
        subprocess.run([sys.executable, str(cli), "validate", str(z), f"--valid-tags={tags}"], check=True)
        zips.append(z)
    return zips


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--platform",
        action="append",
        choices=sorted(PLATFORMS),
        help="build only this platform (repeatable; default all)",
    )
    ap.add_argument("--wheels", default=str(ROOT / "build" / "wheels"), help="wheel cache folder")
    ap.add_argument("--out", default=str(ROOT / "dist"), help="output folder for the zips")
    ap.add_argument("--stage", default=str(ROOT / "build" / "stage"), help="staging folder (wiped first)")
    args = ap.parse_args(argv)
    platforms = args.platform or list(PLATFORMS)
    zips = build(platforms, Path(args.wheels), Path(args.out), Path(args.stage))
    for z in zips:
        print(f"{z}  {z.stat().st_size / 2**20:.1f} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
