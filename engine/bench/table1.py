"""The paper's experiment (its section 5, Table 1, Figures 8 and 9), reproduced.

Target pose: index MP flexion 50 deg, everything else 0 (the flat right hand at the origin).
Silhouettes come from the simulator (exact masks), the voxel model from the octree carving at
levels 6-9, and the fit starts from the flat hand. Times include carving.

Camera layout (``paper_layout``), 640x480, 500 mm from the rest hand's centre, focal framing a
125 mm radius: cam1 above the hand and ahead of it, looking down and back along the plane the
index finger bends in; cam2 on the thumb side; cam3 in front of the fingertips; cam4 below and
ahead, looking up at the palm. cam1-cam3 all see the space where the straight index finger
would be against the hand (the bent finger, the middle finger, the knuckles), so part of a
straight "phantom" index finger stays in their hull - the paper's camera experiment: with three
cameras the estimate is wrong at coarse levels; cam4 sees that space against the background
and carves it away.
"""

from __future__ import annotations

import time

import numpy as np

from ..cameras.camera import DEFAULT_TARGET_MM, default_focal, look_at, make_camera

#: The paper's Table 1 (degrees, ms on a dual Pentium III 1 GHz).
PAPER = {
    6: {"MP-1": -3, "MP-2": 22, "PIP": 0, "ms": 268},
    7: {"MP-1": 0, "MP-2": 38, "PIP": 32, "ms": 709},
    8: {"MP-1": -1, "MP-2": 42, "PIP": 18, "ms": 1183},
    9: {"MP-1": 0, "MP-2": 50, "PIP": 0, "ms": 3199},
}
TARGET = {"index.mp.flex": 50.0}
COLUMNS = {"MP-1": "index.mp.abd", "MP-2": "index.mp.flex", "PIP": "index.pip.flex"}

#: Viewing directions (from the target towards the camera) of the documented 4-camera layout.
PAPER_DIRECTIONS = np.array(
    [
        [0.0, 0.42, 0.91],  # cam1: above, ahead: looks down-back along the index finger's bend
        [-1.0, 0.0, 0.05],  # cam2: thumb side
        [0.05, 1.0, 0.1],  # cam3: in front of the fingertips
        [0.0, 0.6, -0.8],  # cam4: below and ahead, up at the palm
    ]
)


def paper_layout(count=4, width=640, height=480, radius_mm=500.0):
    """The first ``count`` cameras of the documented layout (see module doc)."""
    f = default_focal(width, height, radius_mm)
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    target = np.array(DEFAULT_TARGET_MM)
    cams = []
    for k, d in enumerate(PAPER_DIRECTIONS[:count]):
        d = d / np.linalg.norm(d)
        R, t = look_at(target + radius_mm * d, target)
        cams.append(make_camera(f"cam{k + 1}", width, height, K, R, t))
    return cams


def run_table1(levels=(6, 7, 8, 9), cameras=4, **fit_options):
    """Carve + fit at each level; returns {level: {"MP-1", "MP-2", "PIP", "ms", "result", "hull"}}."""
    from ..model.rig import load_rig
    from ..model.surface import build_surface
    from ..solvers import run_to_end
    from ..solvers.torque import TorqueFit
    from ..synth.raster import simulate
    from ..voxels.carve import carve, warmup

    rig = load_rig()
    surf = build_surface(rig)
    cams = paper_layout(cameras)
    q_true = rig.pose_vector(TARGET)
    masks = simulate(rig, q_true, cams, surf)
    # compile and warm up every kernel once so that times are steady-state
    warmup()
    warm = carve(masks, cams, level=5)
    run_to_end(TorqueFit(warm, rig, surface=surf, max_iter=3, **fit_options))
    rows = {}
    for level in levels:
        t0 = time.perf_counter()
        hull = carve(masks, cams, level=level)
        res = run_to_end(TorqueFit(hull, rig, surface=surf, **fit_options))
        ms = 1000 * (time.perf_counter() - t0)
        row = {c: float(res.pose[rig.dof_index(d)]) for c, d in COLUMNS.items()}
        row.update(ms=ms, result=res, hull=hull)
        rows[level] = row
    return rig, rows


def format_table(rows, cameras):
    lines = [
        f"Table 1 reproduced ({cameras} cameras; target MP-1 0, MP-2 50, PIP 0 deg; ours | paper)",
        f"{'level':>5} {'voxel':>6} | {'MP-1':>6} {'MP-2':>6} {'PIP':>6} {'ms':>8} | "
        f"{'MP-1':>4} {'MP-2':>4} {'PIP':>4} {'ms':>5} | {'speed-up':>8} {'iters':>5}",
    ]
    for level, r in rows.items():
        p = PAPER.get(level, {})
        res = r["result"]
        lines.append(
            f"{level:>5} {512 / 2**level:>4g}mm | {r['MP-1']:>6.1f} {r['MP-2']:>6.1f} {r['PIP']:>6.1f} "
            f"{r['ms']:>8.1f} | {p.get('MP-1', ''):>4} {p.get('MP-2', ''):>4} {p.get('PIP', ''):>4} "
            f"{p.get('ms', ''):>5} | {p.get('ms', np.nan) / r['ms']:>7.0f}x {res.iterations:>5}"
        )
    return "\n".join(lines)


def table_json(rows, cameras):
    return {
        "cameras": cameras,
        "levels": {
            str(lv): {k: round(r[k], 3) for k in ("MP-1", "MP-2", "PIP", "ms")} for lv, r in rows.items()
        },
    }


def write_figures(rig, rows, out_dir, suffix=""):
    """Figure 8 (MP-2 error per iteration per level) and Figure 9 (index MP convergence ratio)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = rig.dof_index("index.mp.flex")

    def mp2_error(res):
        return np.abs(res.history["angles"][:, k] - TARGET["index.mp.flex"])

    def mp_ratio(res):
        return 100 * res.history["ratio"][:, res.joint_names.index("index.mp")]

    figures = (
        (
            "fig8_error_per_iteration",
            mp2_error,
            "|estimated - true| index MP flexion (deg)",
            "Estimation error of MP-2 (cf. the paper's Figure 8)",
        ),
        (
            "fig9_convergence_ratio",
            mp_ratio,
            "convergence ratio of index MP (%)",
            "Convergence ratio (cf. the paper's Figure 9)",
        ),
    )
    paths = []
    for stem, series, ylabel, title in figures:
        fig, ax = plt.subplots(figsize=(6, 4))
        for level, r in rows.items():
            ax.plot(series(r["result"]), label=f"level {level}")
        ax.set_xlabel("iteration")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend()
        p = out_dir / f"{stem}{suffix}.png"
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths
