"""Outputs written whole or not at all: a temporary file or folder beside the target, then a rename.

Every writer of the engine goes through :func:`atomic_file` (one file), :func:`atomic_files`
(files that belong together, e.g. ``board.png`` and ``board.json``) or :func:`atomic_dir` (a
folder of masks). The temporary is created in the target's own folder (a rename never crosses
file systems) with a name starting with ``.`` and ending in the target's suffix (OpenCV picks the
image format from it); a refusal, a crash in Python or Ctrl-C removes it, and the folders created
for it, so nothing half-written is ever left under the target's name. A target that exists and is
not a regular file (``/dev/null``, ``/dev/stdout``, a pipe) is written in place.

OS errors (ENOSPC, EEXIST, ENOTDIR, EACCES, EROFS, ...) become :class:`~engine.errors.OutputError`,
one line naming the target. :func:`check_output` refuses an output that cannot be written before
a command computes anything.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

from ..errors import OutputError


def _reason(e: OSError) -> str:
    return e.strerror or str(e)


def _blocked(path: Path):
    """The first ancestor of ``path`` that exists but is not a folder, or None."""
    for parent in reversed(path.parents):
        if parent.exists() and not parent.is_dir():
            return parent
    return None


def check_output(path, kind: str = "file") -> Path:
    """Refuse, before any work, an output ``path`` (``kind`` "file" or "dir") that cannot be written:
    an ancestor that is a file, a file output that is a folder, a folder output that is a file, or a
    first existing ancestor the process may not write to. Returns ``Path(path)``."""
    what = "output file" if kind == "file" else "output folder"
    if str(path) == "":
        raise OutputError(f"the {what} name is empty")
    path = Path(path)
    blocked = _blocked(path)
    if blocked is not None:
        raise OutputError(f"cannot write {what} {path}: {blocked} is a file, not a folder")
    if kind == "file" and path.is_dir():
        raise OutputError(f"cannot write {what} {path}: it is a folder")
    if kind == "dir" and path.exists() and not path.is_dir():
        raise OutputError(f"cannot write {what} {path}: a file of that name is in the way")
    if kind == "file" and path.exists() and not path.is_file():
        return path  # a device or pipe, written in place
    anchor = next((p for p in (path, *path.parents) if p.exists()), Path("."))
    if anchor == path:
        anchor = path.parent if kind == "file" else path
    if not os.access(anchor, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write {what} {path}: no permission to write in {anchor}")
    try:  # the real test (root passes os.access; a read-only file system does not show there)
        fd, probe = tempfile.mkstemp(prefix=".handhull-probe.", dir=anchor)
    except OSError as e:
        raise OutputError(f"cannot write {what} {path}: {_reason(e)} in {anchor}") from None
    os.close(fd)
    os.unlink(probe)
    return path


def _make_parents(folder: Path) -> list:
    """Create ``folder`` and its missing parents -> the folders created, outermost first."""
    missing = []
    for p in (folder, *folder.parents):
        if p.exists():
            break
        missing.append(p)
    missing.reverse()
    for p in missing:
        p.mkdir()
    return missing


def _remove_created(created) -> None:
    for p in reversed(created):
        with contextlib.suppress(OSError):
            p.rmdir()


@contextlib.contextmanager
def atomic_files(*paths):
    """Yield temporary paths for ``paths``; on a clean exit rename each into place, else remove them.

    Any OSError on the way (creating, writing, renaming) becomes :class:`OutputError` naming the
    target.
    """
    paths = [Path(p) for p in paths]
    temps, created, current = [], [], paths[0] if paths else None
    try:
        for p in paths:
            current = p
            if p.exists() and not p.is_file() and not p.is_dir():
                temps.append(None)  # a device or pipe: written in place
                continue
            if p.is_dir():
                raise OutputError(f"cannot write {p}: it is a folder")
            if _blocked(p) is not None:
                raise OutputError(f"cannot write {p}: {_blocked(p)} is a file, not a folder")
            created += _make_parents(p.parent)
            fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp" + p.suffix, dir=p.parent)
            os.close(fd)
            temps.append(Path(tmp))
        yield [p if t is None else t for p, t in zip(paths, temps)]
        for p, t in zip(paths, temps):
            current = p
            if t is not None:
                os.replace(t, p)
    except OSError as e:
        _cleanup(temps, created)
        raise OutputError(f"cannot write {current}: {_reason(e)}") from None
    except BaseException:
        _cleanup(temps, created)
        raise


def _cleanup(temps, created) -> None:
    for t in temps:
        if t is not None:
            with contextlib.suppress(OSError):
                t.unlink()
    _remove_created(created)


@contextlib.contextmanager
def atomic_file(path):
    """Yield a temporary path for ``path`` (see :func:`atomic_files`)."""
    with atomic_files(path) as (tmp,):
        yield tmp


@contextlib.contextmanager
def atomic_dir(path):
    """Yield a temporary folder for the folder ``path``; on a clean exit it becomes ``path`` (a
    rename when ``path`` does not exist yet, else each file is renamed into the existing folder,
    so files already there and not rewritten stay); on any failure it is removed."""
    path = Path(path)
    tmp, created = None, []
    try:
        if path.exists() and not path.is_dir():
            raise OutputError(f"cannot write folder {path}: a file of that name is in the way")
        if _blocked(path) is not None:
            raise OutputError(f"cannot write folder {path}: {_blocked(path)} is a file, not a folder")
        created = _make_parents(path.parent)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
        yield tmp
        if not path.exists():
            os.replace(tmp, path)
            return
        for root, _, files in os.walk(tmp):
            dest = path / Path(root).relative_to(tmp)
            dest.mkdir(exist_ok=True)
            for name in files:
                os.replace(Path(root) / name, dest / name)
        shutil.rmtree(tmp)
    except OSError as e:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        _remove_created(created)
        raise OutputError(f"cannot write folder {path}: {_reason(e)}") from None
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        _remove_created(created)
        raise


def write_text(path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_file(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
