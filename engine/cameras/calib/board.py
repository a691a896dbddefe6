"""The ChArUco board: its geometry (board frame, mm), the printable image and ``board.json``.

The board frame (see :mod:`engine.cameras.calib`): origin at the centre of the chessboard, x
along the ``squares_x`` side, y towards the top of the printed image, z out of the printed face;
the inner corners lie at z = 0.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ...errors import CalibrationError, OutputError
from ...io.atomic import atomic_files
from ...jsonio import read_json

#: Default ArUco dictionary: 4x4 bits are the largest cells, so the most robust on small images.
DEFAULT_DICTIONARY = "DICT_4X4_50"
#: Marker side as a fraction of the square side when not given (OpenCV's examples use 0.7-0.8).
DEFAULT_MARKER_FRACTION = 0.75
#: Largest board image written (pixels): an A0 sheet at 300 dpi is 140 Mpx, so 200 Mpx.
MAX_BOARD_PIXELS = 200_000_000
_DICTS = {n: getattr(cv2.aruco, n) for n in dir(cv2.aruco) if n.startswith("DICT_")}


@dataclass(frozen=True)
class Board:
    """A ChArUco board.

    Attributes
    ----------
    squares_x, squares_y : int
        Chessboard squares along x (columns) and y (rows).
    square_mm, marker_mm : float
        Square and marker sides, mm (marker < square).
    dictionary : str
        OpenCV ArUco dictionary name, e.g. ``"DICT_4X4_50"``.
    """

    squares_x: int
    squares_y: int
    square_mm: float
    marker_mm: float
    dictionary: str = DEFAULT_DICTIONARY

    @property
    def n_corners(self) -> int:
        return (self.squares_x - 1) * (self.squares_y - 1)

    @property
    def size_mm(self) -> tuple:
        """(width, height) of the chessboard, mm."""
        return self.squares_x * self.square_mm, self.squares_y * self.square_mm

    def cv_board(self):
        """The ``cv2.aruco.CharucoBoard`` (OpenCV's board frame: origin top-left, y down)."""
        d = cv2.aruco.getPredefinedDictionary(_DICTS[self.dictionary])
        return cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y), float(self.square_mm), float(self.marker_mm), d
        )

    def object_points(self) -> np.ndarray:
        """Inner corners in the board frame (see the module doc), (n_corners, 3) float64 mm, by corner id."""
        p = np.asarray(self.cv_board().getChessboardCorners(), dtype=np.float64).reshape(-1, 3)
        w, h = self.size_mm
        return np.column_stack([p[:, 0] - w / 2, h / 2 - p[:, 1], np.zeros(len(p))])

    def to_dict(self) -> dict:
        return {
            "type": "charuco",
            "squares": [self.squares_x, self.squares_y],
            "square_mm": self.square_mm,
            "marker_mm": self.marker_mm,
            "dictionary": self.dictionary,
        }


def make_board(
    squares=(7, 5),
    square_mm: float = 30.0,
    marker_mm: float | None = None,
    dictionary: str = DEFAULT_DICTIONARY,
) -> Board:
    """Validated :class:`Board` (raises :class:`CalibrationError` naming the field)."""
    try:
        sx, sy = (int(v) for v in squares)
    except (TypeError, ValueError):
        raise CalibrationError(f"squares must be two integers (columns, rows), got {squares!r}") from None
    if sx < 3 or sy < 3 or sx > 40 or sy > 40:
        raise CalibrationError(f"board squares {sx}x{sy}: each side needs 3 to 40 squares")
    if not (isinstance(square_mm, (int, float)) and math.isfinite(square_mm) and square_mm > 0):
        raise CalibrationError(f"square size must be a positive number of mm, got {square_mm!r}")
    if marker_mm is None:
        marker_mm = round(DEFAULT_MARKER_FRACTION * square_mm, 3)
    if not (isinstance(marker_mm, (int, float)) and math.isfinite(marker_mm) and 0 < marker_mm < square_mm):
        raise CalibrationError(
            f"marker size must be between 0 and the square size ({square_mm:g} mm), got {marker_mm!r}"
        )
    if dictionary not in _DICTS:
        raise CalibrationError(
            f"unknown ArUco dictionary {dictionary!r}; use e.g. DICT_4X4_50 or DICT_5X5_100"
        )
    n_markers = (sx * sy) // 2
    size = cv2.aruco.getPredefinedDictionary(_DICTS[dictionary]).bytesList.shape[0]
    if n_markers > size:
        raise CalibrationError(
            f"a {sx}x{sy} board needs {n_markers} markers but {dictionary} has {size}; "
            "pick a larger dictionary (e.g. DICT_4X4_100) or fewer squares"
        )
    return Board(sx, sy, float(square_mm), float(marker_mm), dictionary)


def board_image(board: Board, px_per_mm: float, margin_mm: float = 10.0) -> np.ndarray:
    """The printable board, (H, W) uint8: the chessboard with a white margin of ``margin_mm``."""
    w, h = board.size_mm
    size = (int(round((w + 2 * margin_mm) * px_per_mm)), int(round((h + 2 * margin_mm) * px_per_mm)))
    return board.cv_board().generateImage(size, marginSize=int(round(margin_mm * px_per_mm)), borderBits=1)


def write_board(path, board: Board, dpi: float = 300.0, margin_mm: float = 10.0) -> tuple:
    """Write ``board.png`` and its side file ``board.json`` (same stem) -> (png path, json path).

    The JSON holds the board (squares, square_mm, marker_mm, dictionary) and the image's scale:
    print the PNG at ``dpi`` (100 % scale) and measure one square to check it.
    """
    if not (isinstance(dpi, (int, float)) and 30 <= dpi <= 2400):
        raise CalibrationError(f"dpi must be 30..2400, got {dpi!r}")
    if not (isinstance(margin_mm, (int, float)) and 0 <= margin_mm <= 1000):
        raise CalibrationError(f"margin must be 0..1000 mm, got {margin_mm!r}")
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise CalibrationError(f"board image {path} must be a .png file")
    px_per_mm = dpi / 25.4
    w, h = board.size_mm
    if (w + 2 * margin_mm) * (h + 2 * margin_mm) * px_per_mm**2 > MAX_BOARD_PIXELS:
        raise CalibrationError(
            f"the board image would be over {MAX_BOARD_PIXELS / 1e6:g} Mpx at {dpi:g} dpi; "
            "lower --dpi or --square-mm"
        )
    img = board_image(board, px_per_mm, margin_mm)
    side = path.with_suffix(".json")
    data = board.to_dict()
    data["image"] = {
        "file": path.name,
        "width_px": img.shape[1],
        "height_px": img.shape[0],
        "dpi": dpi,
        "px_per_mm": px_per_mm,
        "margin_mm": margin_mm,
    }
    with atomic_files(path, side) as (tmp_png, tmp_json):
        if not cv2.imwrite(str(tmp_png), img):
            raise OutputError(f"cannot write {path}")
        tmp_json.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    return path, side


def load_board(path) -> Board:
    """Read ``board.json`` (or the ``board.png`` beside it) -> :class:`Board`."""
    path = Path(path)
    if path.suffix.lower() != ".json":
        path = path.with_suffix(".json")
    if not path.exists():
        raise CalibrationError(f"board file {path} not found (write one with 'calib board')")
    data = read_json(path, CalibrationError, "board file")
    if not isinstance(data, dict) or data.get("type", "charuco") != "charuco":
        raise CalibrationError(f"{path}: not a ChArUco board file")
    missing = [k for k in ("squares", "square_mm", "dictionary") if k not in data]
    if missing:
        raise CalibrationError(f"{path}: lacks {', '.join(missing)}")
    return make_board(data["squares"], data["square_mm"], data.get("marker_mm"), data["dictionary"])
