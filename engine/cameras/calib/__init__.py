"""Multi-camera calibration from a ChArUco board (OpenCV ``cv2.aruco``): board, detection, solve.

Owns the board files (``board.png`` + its ``board.json`` side file), ChArUco detection, per-camera
intrinsics (``cv2.calibrateCamera``), the extrinsics of every camera in one world frame and their
joint refinement, and the calibration report (the ``calib`` command is :mod:`engine.cli.calib`).

Units and frames. Millimetres throughout; cameras follow the engine's OpenCV convention
(:mod:`engine.cameras.camera`). The **board frame** has its origin at the centre of the chessboard,
x along the ``squares_x`` side (to the right on the printed image), y towards the top of the
printed image and z out of the printed face (up when the board lies face up on a table); the
inner chessboard corners lie at z = 0.

World frame (``world=``):

- ``"board"`` (default): the board frame at one view, ``world_view``. By default that is the
  earliest view (in sorted view-id order) seen by the most cameras: the view tying the most
  cameras directly to the world is the most robust anchor. Lay the board where the hand will be
  in that view to get a world frame on the hand's table.
- ``"camera:<name>"``: that camera's frame.

Solve. (1) Per camera: ChArUco corners in every image (``cv2.aruco.CharucoDetector``, then
``cv2.cornerSubPix``); views with fewer than ``min_corners`` corners, or with all of them on one
line of the board, are unusable. (2) View selection (:mod:`.select`): up to ``max_views`` views
per camera chosen for coverage of its image and of the board's angles. (3) Per camera,
``cv2.calibrateCamera`` on up to ``init_views`` of them, with rounds of outlier-corner rejection
(:mod:`.percam`), and the board pose of every other chosen view by ``cv2.solvePnP``. (4) A
breadth-first walk over the camera-view graph from the world anchor chains these poses into a
first estimate of every camera's pose and every board pose. (5) One joint bundle adjustment
(:mod:`.sparse`, :mod:`.joint`) of every camera's intrinsics and distortion, every camera pose and
every board pose under a Cauchy loss, the gauge held by the world anchor; views that disagree
with the rest are left out of a final pass. (6) The report (:mod:`.quality`): error percentiles,
where corners were found, the board angles, warnings.

Views: ``DIR/<camera>/`` holds images (the file stem is the view id: same stem = same moment
for every camera) or one video file (the view id is the frame index, ``%06d``, after the
camera's frame offset; ``every`` keeps one frame in that many).

Modules: :mod:`.board` (the board and its files), :mod:`.detect` (corners in images, reading
views), :mod:`.select` (view selection), :mod:`.percam` (per-camera calibration), :mod:`.solve`
(:func:`calibrate`), :mod:`.sparse` and :mod:`.joint` (the joint bundle adjustment),
:mod:`.bundle` (the dense refinement of before, the benchmark's baseline), :mod:`.quality` and
:mod:`.report` (diagnostics, results and the printed table), :mod:`.progress` (the solve's stages,
one fraction of it, and its cancel). The names below are the package's public interface.
"""

from ...errors import CalibrationError, Cancelled
from .board import (
    DEFAULT_DICTIONARY,
    DEFAULT_MARKER_FRACTION,
    Board,
    board_image,
    load_board,
    make_board,
    write_board,
)
from .detect import (
    IMAGE_SUFFIXES,
    VIDEO_SUFFIXES,
    Detection,
    FolderDetection,
    camera_views,
    detect,
    detect_folder,
)
from .progress import SolveProgress
from .report import CalibrationResult, CameraReport, format_report
from .select import select_views
from .solve import DEFAULT_MAX_VIEWS, DEFAULT_MIN_CORNERS, DEFAULT_MIN_VIEWS, calibrate, change_world

__all__ = [
    "DEFAULT_DICTIONARY",
    "DEFAULT_MARKER_FRACTION",
    "DEFAULT_MAX_VIEWS",
    "DEFAULT_MIN_CORNERS",
    "DEFAULT_MIN_VIEWS",
    "IMAGE_SUFFIXES",
    "VIDEO_SUFFIXES",
    "Board",
    "CalibrationError",
    "CalibrationResult",
    "CameraReport",
    "Cancelled",
    "Detection",
    "FolderDetection",
    "SolveProgress",
    "board_image",
    "calibrate",
    "camera_views",
    "change_world",
    "detect",
    "detect_folder",
    "format_report",
    "load_board",
    "make_board",
    "select_views",
    "write_board",
]
