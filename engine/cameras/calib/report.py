"""What a calibration returns: per-camera summaries, the result, and the table ``calib run`` prints."""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class CameraReport:
    """Per-camera calibration summary (``views`` = views used of ``images`` read)."""

    name: str
    images: int
    views: int
    corners: int
    rms_px: float
    joint_rms_px: float = float("nan")
    dropped: list = field(default_factory=list)
    #: views with enough corners (``views`` of them were chosen, :mod:`.select`)
    usable: int = 0
    #: the joint solve's diagnostics (:func:`.quality.camera_quality`); arrays for the plots
    quality: dict = field(default_factory=dict)
    #: the joint solve's choice of lens model (:func:`.joint.joint_refine`): the Wald statistic
    #: of p1, p2 after the first solve (NaN where they were held from the start) and whether
    #: they stayed free; empty for the other methods
    tangential: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "images": self.images,
            "views": self.views,
            "corners": self.corners,
            "rms_px": round(self.rms_px, 4),
            "joint_rms_px": round(self.joint_rms_px, 4),
            "dropped_views": list(self.dropped),
            "usable_views": self.usable,
            **_quality_json(self.quality),
            **_tangential_json(self.tangential),
        }


def _tangential_json(t: dict) -> dict:
    if not t:
        return {}
    z = t["statistic"]
    return {"tangential": {"statistic": round(z, 3) if math.isfinite(z) else None, "kept": t["kept"]}}


def _quality_json(q: dict) -> dict:
    """The JSON part of a camera's diagnostics (no per-corner arrays)."""
    if not q:
        return {}
    return {
        "percentiles_px": {k: round(v, 4) for k, v in q["percentiles_px"].items()},
        "heat_map": q["heat"].tolist(),
        "coverage": round(q["coverage"], 4),
        "reach": round(q["reach"], 4),
        "board_tilt_deg": {
            "min": round(q["tilt_deg"][0], 2),
            "median": round(q["tilt_deg"][1], 2),
            "max": round(q["tilt_deg"][2], 2),
        },
        "board_tilts_deg": [[round(t, 2), round(a, 1)] for t, a in q["tilts"]],
        "shared_views": q["shared_views"],
        "view_rms_px": {v: round(r, 4) for v, r in q["view_rms_px"].items()},
        "view_weight": {v: round(r, 4) for v, r in q["view_weight"].items()},
        "outlier_views": list(q["outlier_views"]),
    }


@dataclass
class CalibrationResult:
    """Output of :func:`calibrate`.

    Attributes
    ----------
    cameras : list of Camera
        In the world frame ``world``, sorted by name.
    reports : list of CameraReport
    world : str
        ``"board:<view id>"`` or ``"camera:<name>"``.
    board_poses : {view_id: ((3, 3), (3,) mm)}
        Board frame -> world for every view used in the joint refinement.
    rms_px : float
        Joint RMS reprojection error over all corners, px.
    """

    cameras: list
    reports: list
    world: str
    board_poses: dict
    rms_px: float
    #: warnings of :mod:`.quality`: ``{"camera", "kind", "message"}``
    warnings: list = field(default_factory=list)
    #: the refinement (``"joint"``, ``"dense"`` or ``"init"``) and its iterations
    method: str = "joint"
    iterations: int = 0

    def to_dict(self) -> dict:
        return {
            "world": self.world,
            "method": self.method,
            "iterations": self.iterations,
            "rms_px": round(self.rms_px, 4),
            "cameras": [
                {**r.to_dict(), "K": c.K.tolist(), "dist": c.dist.tolist()}
                for r, c in zip(self.reports, self.cameras)
            ],
            "warnings": list(self.warnings),
        }


def format_report(result: CalibrationResult) -> str:
    """The per-camera table of a calibration, as printed by ``calib run``."""
    lines = [
        f"{'camera':<14} {'images':>6} {'views':>6} {'corners':>8} {'rms px':>8} {'joint px':>9}  "
        "fx, fy, cx, cy"
    ]
    for r, c in zip(result.reports, result.cameras):
        K = c.K
        extra = f"  (dropped outlier views {', '.join(r.dropped)})" if r.dropped else ""
        lines.append(
            f"{r.name:<14} {r.images:>6} {r.views:>6} {r.corners:>8} {r.rms_px:>8.3f} "
            f"{r.joint_rms_px:>9.3f}  {K[0, 0]:.1f}, {K[1, 1]:.1f}, {K[0, 2]:.1f}, "
            f"{K[1, 2]:.1f}{extra}"
        )
    lines.append(
        f"world: {result.world}; {len(result.board_poses)} board poses; joint RMS {result.rms_px:.3f} px"
    )
    held = [
        r.name
        for r in result.reports
        if r.tangential and math.isfinite(r.tangential["statistic"]) and not r.tangential["kept"]
    ]
    if held:
        lines.append(f"p1, p2 not significant, held at 0: {', '.join(held)}")
    lines += [f"warning: {w['message']}" for w in result.warnings]
    return "\n".join(lines)
