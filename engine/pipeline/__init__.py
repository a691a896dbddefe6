"""From videos to animation in one command: the run of ``python -m engine run`` (:mod:`.run`).

Owns the orchestration of the engine's stages (calibration, silhouettes, tracking, the run's
report), the run's options (:mod:`.options`, read from TOML and flags), the masks streamed from
the cutter to the tracker (:mod:`.stream`), the pictures and table of fit quality (:mod:`.report`)
and the run record ``run.json`` (:mod:`.record`). Units are the engine's (mm, degrees, pixels);
the world frame is the cameras' (the calibration's: the board at its world view).
"""

from .options import OPTIONS, read_config, resolve
from .run import RECORD, check_run, run_pipeline, summary

__all__ = ["OPTIONS", "RECORD", "check_run", "read_config", "resolve", "run_pipeline", "summary"]
