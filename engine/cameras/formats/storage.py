"""OpenCV FileStorage (YAML or XML) read and written through ``cv2.FileStorage`` in memory, so that
every error names the file and every write goes through :mod:`engine.io.atomic`.

Reading accepts what OpenCV's own writers and hand-written files hold: ``!!opencv-matrix`` maps,
plain sequences of numbers, single numbers and strings; a YAML file without OpenCV's
``%YAML:1.0`` first line is read too. Writing uses OpenCV's own writer: doubles with 17 significant
digits (they read back exactly), numbers-like strings quoted.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ...errors import CameraFormatError
from .common import read_text

#: File suffixes read as OpenCV FileStorage.
SUFFIXES = (".yml", ".yaml", ".xml")


class Storage:
    """One FileStorage file opened for reading; ``where`` names it in errors."""

    def __init__(self, path):
        import cv2

        self.path = Path(path)
        self.where = str(path)
        text = read_text(path, "OpenCV FileStorage file")
        added = self.path.suffix.lower() != ".xml" and not text.lstrip().startswith(("%YAML", "<?xml"))
        if added:
            text = "%YAML:1.0\n" + text  # a plain YAML file: OpenCV insists on its header
        why = ""
        try:
            fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
            ok = fs.isOpened() and fs.root().isMap()
        except (cv2.error, SystemError) as e:  # cv2 raises SystemError with the parse error as cause
            ok = False
            m = re.search(r"'\((\d+)\): ([^']*)'", str(e.__cause__ or e))
            if m:
                why = f" (line {int(m.group(1)) - added}: {m.group(2)})"
        if not ok:
            raise CameraFormatError(
                f"{self.where} is not an OpenCV FileStorage file (YAML starting '%YAML:1.0' or XML "
                f"'<opencv_storage>') with named entries{why}"
            )
        self.fs = fs

    def keys(self) -> tuple:
        return tuple(self.fs.root().keys())

    def has(self, key: str) -> bool:
        return key in self.keys()

    def first(self, keys):
        """The first of ``keys`` present, or None."""
        return next((k for k in keys if self.has(k)), None)

    def array(self, key: str) -> np.ndarray:
        """Numbers under ``key``: a matrix keeps its shape, a sequence or a number is 1-D."""
        import cv2

        node = self.fs.getNode(key)
        if node.isMap():
            try:
                m = node.mat()
            except cv2.error:
                m = None
            if m is None:
                raise CameraFormatError(f"{self.where}: {key} is a map but not an opencv-matrix")
            return np.asarray(m, dtype=np.float64)
        out = []
        self._flat(node, key, out)
        return np.array(out, dtype=np.float64)

    def _flat(self, node, key, out) -> None:
        if node.isInt() or node.isReal():
            out.append(node.real())
        elif node.isSeq():
            for i in range(node.size()):
                self._flat(node.at(i), key, out)
        else:
            raise CameraFormatError(f"{self.where}: {key} must hold numbers")

    def number(self, key: str) -> float:
        a = self.array(key)
        if a.size != 1:
            raise CameraFormatError(f"{self.where}: {key} must be one number, got {a.size}")
        return float(a.ravel()[0])

    def strings(self, key: str) -> list:
        """A sequence of names (numbers written unquoted are read as their text: ``- 01`` -> "1")."""
        node = self.fs.getNode(key)
        items = [node.at(i) for i in range(node.size())] if node.isSeq() else [node]
        out = []
        for n in items:
            if n.isString():
                out.append(n.string())
            elif n.isInt():
                out.append(str(int(n.real())))
            else:
                raise CameraFormatError(f"{self.where}: {key} must be a list of names")
        return out


def dumps(entries, suffix: str) -> str:
    """FileStorage text (YAML unless ``suffix`` is ``.xml``) of ``entries``: (key, value) with value
    an int, a str, a list of str (a sequence) or a float64 array (an opencv-matrix)."""
    import cv2

    fs = cv2.FileStorage(
        ".xml" if suffix.lower() == ".xml" else ".yml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY
    )
    for key, value in entries:
        if isinstance(value, list):
            fs.startWriteStruct(key, cv2.FILE_NODE_SEQ)
            for v in value:
                fs.write("", v)
            fs.endWriteStruct()
        elif isinstance(value, np.ndarray):
            fs.write(key, np.ascontiguousarray(value, dtype=np.float64))
        else:
            fs.write(key, value)
    return fs.releaseAndGetString()
