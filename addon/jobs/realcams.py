"""Blender's *Calibrate* and *Cut Silhouettes* as jobs the UI steps (:mod:`.base`, :mod:`.modal`).

:class:`CalibrateJob` reads the board images one view per step (the engine's
:class:`engine.cameras.calib.FolderDetection`), then solves with the engine's public
:func:`engine.cameras.calib.calibrate` in a worker thread (the solve is one call; the timer keeps
ticking, so the UI stays live and Esc is heard), then writes ``cameras.json`` (atomically) and
imports the cameras. The bar follows the solve through the engine's
:class:`engine.cameras.calib.SolveProgress`; Esc sets the solve's ``cancel`` event, which stops it
at the engine's next checkpoint (after a camera or a solver iteration), and the job waits for its
thread. :class:`CutSilhouettesJob` steps the engine's :class:`engine.capture.silhouettes.CutJob`
(one frame of every camera per step).

Nothing is half-written: ``cameras.json`` and the cameras appear only after a solve that
finished, the masks folder only after its last frame (the engine's temporary folder is removed on
a cancel or a failure). Each job is one unit of :class:`.base.Job` (``frames == [0]``): it counts
as done, and so as a change of the scene, only when it finished.
"""

from __future__ import annotations

import threading

from ..core.runtime import engine_module
from .base import Job

#: Seconds a step waits for the solve's thread before giving the UI back.
SOLVE_WAIT_S = 0.05
#: Seconds a cancelled job waits for its solve to reach the engine's next checkpoint: one
#: camera's calibrateCamera on 20 views or one joint iteration, well under a second.
STOP_WAIT_S = 5.0
#: Share of the progress bar given to reading the views (the solve and import take the rest).
DETECT_SHARE = 0.8


class _OneUnitJob(Job):
    """A job done in one go from the scene's point of view: ``frames == [0]``."""

    def __init__(self):
        super().__init__([0])
        self.phase = "starting"

    def status(self) -> str:
        if self.error:
            return f"failed while {self.phase}: {self.error} (nothing written)"
        if self.cancelled and not self.done_frames:
            return f"cancelled while {self.phase} (nothing written)"
        return self.summary()

    def summary(self) -> str:
        raise NotImplementedError


class CalibrateJob(_OneUnitJob):
    """Calibrate from ``<images_dir>/<camera>/`` board views, write ``out`` and import the cameras.

    Parameters
    ----------
    images_dir, board_file, out : Path
        The views, ``board.json`` and the ``cameras.json`` to write.
    import_into : callable or None
        ``import_into(cameras) -> list of objects``: puts the engine cameras into the scene; it is
        called only after they have all been checked for Blender
        (:func:`addon.convert.cameras.check_importable`) and ``out`` has been written.

    The board, the folder and the output are checked when the job is made.
    """

    def __init__(self, images_dir, board_file, out, import_into=None):
        super().__init__()
        calib = engine_module("cameras.calib")
        self.calib = calib
        self.board = calib.load_board(board_file)
        self.out = engine_module("io.atomic").check_output(out, "file")
        self.detection = calib.FolderDetection(images_dir, self.board)
        self.import_into = import_into
        self.phase = "reading the board views"
        self._thread = None
        self._solved = None
        self._stop = threading.Event()
        self._solve_progress = calib.SolveProgress()
        self.res = self.objects = None

    @property
    def progress(self) -> float:
        if self.finished:
            return 1.0
        if not self.detection.finished:
            return DETECT_SHARE * self.detection.progress
        return DETECT_SHARE + (1 - DETECT_SHARE) * self._solve_progress.fraction

    def cancel(self) -> None:
        super().cancel()
        self._stop.set()  # the solve stops at its next checkpoint, before the next step

    def _solve(self, detections, sizes):
        try:
            res = self.calib.calibrate(
                detections, sizes, self.board, progress=self._solve_progress, cancel=self._stop.is_set
            )
            self._solved = ("ok", res)
        except self.calib.Cancelled as e:
            self._solved = ("cancelled", e)
        except BaseException as e:  # handed to the main thread's step
            self._solved = ("error", e)

    def _step(self):
        if not self.detection.finished:
            self.detection.step()
            return True
        if self._thread is None:
            self.phase = "solving"
            self._thread = threading.Thread(
                target=self._solve, args=self.detection.result(), name="handhull-calibrate", daemon=True
            )
            self._thread.start()
            return True
        self._thread.join(SOLVE_WAIT_S)
        if self._thread.is_alive():
            return True
        kind, value = self._solved
        if kind != "ok":  # an error (a cancel ends the job before this step)
            raise value
        from ..convert.cameras import check_importable

        self.phase, self.res = "writing the cameras", value
        print(self.calib.format_report(value))
        check_importable(value.cameras, allow_distortion=True)  # before the file, before the scene
        engine_module("cameras.camera").save_cameras(self.out, value.cameras)
        self.objects = self.import_into(value.cameras) if self.import_into is not None else []
        self.done_frames.append(0)
        return False

    def _cleanup(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(STOP_WAIT_S)  # no solve left running behind a cancel or a failure
        self.detection.close()

    def summary(self) -> str:
        worst = max(r.joint_rms_px for r in self.res.reports)
        return (
            f"calibrated {len(self.res.cameras)} cameras from {self.detection.done} views "
            f"(world {self.res.world}, worst RMS {worst:.2f} px); wrote {self.out}"
        )

    def result(self):
        return self.res


class CutSilhouettesJob(_OneUnitJob):
    """Cut ``images_dir`` against ``plates_dir`` into ``masks_dir`` (the engine's ``CutJob``,
    default parameters, as ``python -m engine silhouettes``)."""

    def __init__(self, images_dir, masks_dir, plates_dir):
        super().__init__()
        self.cut = engine_module("capture.silhouettes").CutJob(images_dir, masks_dir, plates_dir)
        self.masks_dir = masks_dir
        self.phase = "cutting"

    @property
    def progress(self) -> float:
        return self.cut.progress

    def _step(self):
        if self.cut.step():
            return True
        self.done_frames.append(0)
        return False

    def _cleanup(self):
        if not self.done_frames:
            self.cut.cancel()

    def summary(self) -> str:
        rep = self.cut.result()
        return f"cut {len(rep['cameras'])} cameras x {len(rep['frames'])} frames into {self.masks_dir}"

    def result(self) -> dict:
        return self.cut.result()
