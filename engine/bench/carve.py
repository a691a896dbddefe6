"""Benchmark of octree carving on a simulated hand (not a test: it prints tables).

Owns the benchmark scene: the hand31 rig in a mildly bent pose (every flexion DOF 20 deg except
the carpometacarpals), seen by ``make_layout("sphere", n, 500 mm, w, h)`` cameras, masks from
:func:`engine.raster.simulate`. Times are wall-clock medians in ms on this machine; memory is
the peak of the memory allocated during the call (tracemalloc, which sees numpy's and numba's
allocations; the inputs, masks and cameras, are not counted) and, for the finest level, the
peak resident set of a fresh process that carves it and builds its distance field.

The floor. ``cv2 ms`` is ``cv2.integral`` over the same masks (uint8, each into its slice of a
preallocated (c, H + 1, W + 1) int32 array: the fastest way OpenCV sums them, 0.4 ms for 8
masks at 640 x 480 on a quiet core), timed in the same process, alternating with the carve
calls so that both see the same load; ``x cv2`` is the ratio of the medians. The machine is
shared, so only ratios within one run mean anything.

``python -m engine bench carve`` prints :func:`run_bench_carve`, the phase profile
(:func:`run_profile`) and the peak memory (:func:`peak_rss_mb`); ``... bench policy``
:func:`run_policy_table`; ``python -m engine.bench.carve`` prints all of them.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np

from ..voxels.carve import carve, warmup


def hand_scene(count: int = 8, size=(640, 480)):
    """(cameras, masks, posed surface vertices (v, 3) mm) of the benchmark hand."""
    from ..cameras.camera import make_layout
    from ..model.kinematics import forward_nb
    from ..model.rig import load_rig
    from ..model.surface import build_surface, posed_vertices
    from ..synth.raster import simulate

    rig = load_rig()
    q = rig.zero_pose()
    for name in rig.dof_names:
        if name.endswith(".flex") and ".cm." not in name:
            q[rig.dof_index(name)] = 20.0
    cams = make_layout("sphere", count, 500.0, size[0], size[1])
    surface = build_surface(rig)
    masks = simulate(rig, q, cams, surface=surface)
    return cams, masks, posed_vertices(surface, forward_nb(rig, q))


def _peak_mb(fn):
    """(result, peak traced allocation in MB while running fn: numpy and numba's NRT both
    allocate through Python's raw allocator, which tracemalloc sees)."""
    import tracemalloc

    tracemalloc.start()
    try:
        out = fn()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return out, peak / 2**20


def cv2_floor(masks):
    """A function that sums ``masks`` with ``cv2.integral`` (the floor of the module doc)."""
    import cv2

    u8 = [np.ascontiguousarray(np.where(np.asarray(m) > 0, 1, 0).astype(np.uint8)) for m in masks]
    out = np.empty((len(u8), u8[0].shape[0] + 1, u8[0].shape[1] + 1), np.int32)

    def run():
        for k, m in enumerate(u8):
            cv2.integral(m, out[k], cv2.CV_32S)

    return run


def paired_ms(fns, repeats) -> list:
    """Median wall ms of each of ``fns``, called in turn ``repeats`` times (one warm-up round)."""
    for fn in fns:
        fn()
    ts = [[] for _ in fns]
    for _ in range(repeats):
        for k, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            ts[k].append(time.perf_counter() - t0)
    return [1e3 * float(np.median(t)) for t in ts]


def run_bench_carve(levels=(6, 7, 8, 9, 10), counts=(4, 8), size=(640, 480), repeats=15) -> list:
    """Carve the benchmark hand at each level and camera count.

    Returns
    -------
    list of dict, one row per (cameras, level): ``cameras, level, voxel_mm, tests`` (nodes tested,
    all levels), ``view_tests`` (node-view tests), ``full, partial`` (nodes, all levels),
    ``voxels``, ``ms`` (median carve, validation included), ``floor_ms`` (median
    ``cv2.integral`` over the same masks, alternating with the carve calls: the module doc),
    ``ratio`` (ms / floor_ms), ``peak_mb`` (carve), ``edt_ms``, ``edt_mb`` (building the
    distance field on first use).
    """
    warmup()
    rows = []
    for count in counts:
        cams, masks, _ = hand_scene(count, size)
        floor_fn = cv2_floor(masks)
        for level in levels:

            def run(lv=level, m=masks, c=cams):
                return carve(m, c, level=lv)

            ms, floor = paired_ms([run, floor_fn], repeats if level < 10 else max(3, repeats // 3))
            hull, peak = _peak_mb(run)
            t = time.perf_counter()
            _, edt_mb = _peak_mb(lambda h=hull: h.distance(h.centers()[:1]))
            edt_ms = 1e3 * (time.perf_counter() - t)
            s = hull.stats
            rows.append(
                {
                    "cameras": count,
                    "level": level,
                    "voxel_mm": hull.voxel_size_mm,
                    "tests": sum(s["tests"]),
                    "view_tests": sum(s["camera_tests"]),
                    "full": sum(s["full"]),
                    "partial": sum(s["partial"]),
                    "voxels": hull.n_voxels,
                    "ms": ms,
                    "floor_ms": floor,
                    "ratio": ms / floor,
                    "peak_mb": peak,
                    "edt_ms": edt_ms,
                    "edt_mb": edt_mb,
                }
            )
    return rows


def print_table(rows) -> None:
    """Print :func:`run_bench_carve` rows as a fixed-width table."""
    head = (
        f"{'cams':>4} {'lvl':>3} {'vox mm':>6} {'node tests':>10} {'view tests':>10} {'full':>7} "
        f"{'partial':>7} {'voxels':>9} {'ms':>7} {'cv2 ms':>7} {'x cv2':>6} {'peak MB':>7} "
        f"{'EDT ms':>7} {'EDT MB':>6}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['cameras']:>4} {r['level']:>3} {r['voxel_mm']:>6g} {r['tests']:>10} {r['view_tests']:>10} "
            f"{r['full']:>7} {r['partial']:>7} {r['voxels']:>9} {r['ms']:>7.2f} {r['floor_ms']:>7.2f} "
            f"{r['ratio']:>6.1f} {r['peak_mb']:>7.1f} {r['edt_ms']:>7.0f} {r['edt_mb']:>6.0f}"
        )


def run_profile(levels=(8, 9), count: int = 8, size=(640, 480), repeats=21) -> list:
    """Where a carve's time goes, from ``hull.stats["phase_ms"]``: medians per phase.

    The octree (every level and the voxel assembly) is one kernel call, so the split by level is
    by difference: carves to levels L - 2, L - 1 and L alternate, and ``level_L-1`` is the
    octree time to L - 1 less that to L - 2 (``level_L`` likewise), ``coarse`` the octree time to
    L - 2.

    Returns
    -------
    list of dict: ``level, total`` (ms, the carve), ``check`` (validation), ``sat``
    (binarise + ``cv2.integral`` + camera packing), ``coarse`` (levels 0 .. L - 2),
    ``fine1``, ``fine0`` (levels L - 1 and L, by difference), ``output`` (the node-level
    array and the hull), ``cv2`` (the floor, alternating).
    """
    warmup()
    cams, masks, _ = hand_scene(count, size)
    floor_fn = cv2_floor(masks)
    rows = []
    for level in levels:
        rec = {k: [] for k in ("total", "check", "sat", "oct2", "oct1", "oct0", "output", "cv2")}
        for lv in (level - 2, level - 1, level):
            carve(masks, cams, level=lv)
        for _ in range(repeats):
            t0 = time.perf_counter()
            floor_fn()
            rec["cv2"].append(time.perf_counter() - t0)
            for key, lv in (("oct2", level - 2), ("oct1", level - 1)):
                rec[key].append(carve(masks, cams, level=lv).stats["phase_ms"]["octree"] / 1e3)
            t0 = time.perf_counter()
            hull = carve(masks, cams, level=level)
            rec["total"].append(time.perf_counter() - t0)
            ph = hull.stats["phase_ms"]
            rec["check"].append(ph["check"] / 1e3)
            rec["sat"].append(ph["sat"] / 1e3)
            rec["oct0"].append(ph["octree"] / 1e3)
            rec["output"].append(ph["output"] / 1e3)
        med = {k: 1e3 * float(np.median(v)) for k, v in rec.items()}
        row = {k: med[k] for k in ("total", "check", "sat", "output", "cv2")}
        row.update(
            coarse=med["oct2"], fine1=med["oct1"] - med["oct2"], fine0=med["oct0"] - med["oct1"], level=level
        )
        rows.append(row)
    return rows


def print_profile(rows) -> None:
    """Print :func:`run_profile` rows (ms, and each phase as a multiple of the cv2 floor)."""
    cols = ("total", "check", "sat", "coarse", "fine1", "fine0", "output")
    names = ("carve", "check", "SAT", "levels<L-1", "level L-1", "level L", "output")  # levels: octree
    head = f"{'lvl':>3} " + " ".join(f"{n:>10}" for n in names) + f" {'cv2':>6}"
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['level']:>3} " + " ".join(f"{r[c]:>10.3f}" for c in cols) + f" {r['cv2']:>6.3f}  ms")
        print(f"{'':>3} " + " ".join(f"{r[c] / r['cv2']:>9.2f}x" for c in cols) + f" {1:>5.2f}x  of cv2")


def _status_mb(key: str) -> float:
    """A ``/proc/self/status`` memory line (VmRSS, VmHWM) in MB."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024
    raise OSError(f"no {key} in /proc/self/status")


def _reset_peak() -> None:
    """Reset the process's peak resident set (VmHWM) to its current one (Linux clear_refs 5)."""
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")


def _rss_child(level: int, count: int) -> None:
    """In a fresh process: carve the benchmark hand at ``level``, then query its distance field;
    print resident-set figures (MB) as JSON (see :func:`peak_rss_mb`)."""
    cams, masks, verts = hand_scene(count)
    warmup()
    base = _status_mb("VmRSS")
    _reset_peak()
    hull = carve(masks, cams, level=level)
    carve_peak = _status_mb("VmHWM")
    hull.distance(verts)
    field_peak = _status_mb("VmHWM")
    print(json.dumps({"before": base, "carve": carve_peak, "field": field_peak, "voxels": hull.n_voxels}))


def peak_rss_mb(level: int = 10, count: int = 8) -> dict:
    """Resident set (MB) of a fresh process that carves the benchmark hand at ``level`` and
    queries its distance field: ``before`` (imports, scene, compiled kernels), ``carve`` (the
    peak while carving, counted from ``before``) and ``field`` (the peak up to the end of the
    distance query), plus ``voxels``. Linux only (``/proc/self``)."""
    code = f"from engine.bench.carve import _rss_child; _rss_child({int(level)}, {int(count)})"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def print_bench(repeats=15) -> None:
    """Everything ``python -m engine bench carve`` prints."""
    print("Octree carving, simulated hand, sphere cameras at 500 mm, 640 x 480")
    print_table(run_bench_carve(repeats=repeats))
    print()
    print("Profile, 8 cameras (medians of the phases in hull.stats['phase_ms'])")
    print_profile(run_profile())
    print()
    m = peak_rss_mb(10, 8)
    print(
        f"Resident set, level 10, 8 cameras, fresh process: {m['before']:.0f} MB before carving, "
        f"peak {m['carve']:.0f} MB while carving ({m['voxels']} voxels), peak {m['field']:.0f} MB "
        "with the distance field (limit 1024 MB)"
    )


def run_policy_table(levels=(6, 7, 8, 9), count: int = 8, size=(640, 480)) -> list:
    """Partial-leaf policy on the benchmark hand: per level and policy, the occupied voxels, the
    hull volume and the share of posed surface vertices inside the hull.

    Returns
    -------
    list of dict: ``level, voxel_mm, policy, voxels, volume_cm3, contained`` (fraction),
    ``max_out_mm`` (largest distance from a surface vertex to the hull).
    """
    cams, masks, verts = hand_scene(count, size)
    rows = []
    for level in levels:
        for policy in ("keep", "drop"):
            hull = carve(masks, cams, level=level, partial=policy)
            rows.append(
                {
                    "level": level,
                    "voxel_mm": hull.voxel_size_mm,
                    "policy": policy,
                    "voxels": hull.n_voxels,
                    "volume_cm3": hull.volume_mm3 / 1e3,
                    "contained": float(hull.contains(verts).mean()),
                    "max_out_mm": float(hull.distance(verts).max()) if not hull.is_empty else float("nan"),
                }
            )
    return rows


def print_policy_table(rows) -> None:
    """Print :func:`run_policy_table` rows."""
    head = (
        f"{'lvl':>3} {'vox mm':>6} {'policy':>6} {'voxels':>9} {'cm^3':>7} {'surface in':>10} "
        f"{'max out mm':>10}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['level']:>3} {r['voxel_mm']:>6g} {r['policy']:>6} {r['voxels']:>9} "
            f"{r['volume_cm3']:>7.1f} {100 * r['contained']:>9.2f}% {r['max_out_mm']:>10.2f}"
        )


def main() -> None:
    print_bench()
    print()
    print("Partial-leaf policy, 8 cameras")
    print_policy_table(run_policy_table())


if __name__ == "__main__":
    main()
