"""``python -m engine bench accuracy --subjects ...``: the fit scored on hands that are not the rig.

Owns the subject rows of the accuracy benchmark: generated subjects (:mod:`engine.synth.subjects`)
-> their own silhouettes with outline noise -> octree carving -> a fit with the *default* rig given
only the right hand length (``hand_length_mm = matching_hand_length(subject)``, what a user would
type) -> errors against the subject's own ground truth. Units: degrees, mm, ms; world frame = the
cameras' (OpenCV), as everywhere.

Subject kinds (:data:`SUBJECT_KINDS`; pose j of every kind but ``rig`` uses the same generated
hand, so rows of one seed differ only by what the kind adds):

* ``rig``: the rig's own capsule hand (189 mm, no forearm), the reference row;
* ``proportions``: ``random_subject(SUBJECT_SEED_STRIDE * seed + j)``: the rig scaled to a hand
  length of 160-210 mm, then segments x U(0.90, 1.10) (measured 157-212 mm), thickness
  x U(0.85, 1.15), palm width x U(0.92, 1.08); capsules, no forearm;
* ``forearm``: the same hand with its forearm running out of the picture;
* ``organic``: the same hand as a blended organic surface (webbing, fleshy joints, palm pad,
  thenar bulge), with its forearm;
* ``organic_cut``: the organic hand without a forearm (an arm cut at the wrist: sleeve or crop).

Poses: :data:`POSE_MIX` by default (two ``natural`` poses to one of the older classes, cycling
through all of them: 21 poses = 14 natural + one of each), each class's pose ``i`` of
:func:`engine.synth.poses.make_pose` on the subject's rig with the benchmark seed, so the random
wrist orientation comes with it. The forearm's own wrist flexion and deviation are drawn per pose
from :data:`WRIST_FLEX_DEG` and :data:`WRIST_DEV_DEG` (moderate, within the anatomical limits).

Conditions: one sphere layout (default 8 cameras, 640x480, 500 mm), one octree level (default 8),
outline noise of ``noise_px`` pixels (:func:`engine.synth.subjects.boundary_noise`, default 1).
Starts: ``rest`` (no init: the solver's own search), ``track`` (the truth moved as between two
frames, :func:`engine.bench.accuracy.tracking_init`) and, on request, ``truth`` (the true pose
vector: with a subject that is the rig it must stay there, elsewhere it shows the objective's
own bias apart from the search). Every random draw is seeded by
``[seed, purpose, j]``; :data:`HELD_OUT_SEED` is kept for reported tables and is never used while
tuning.

Models (:data:`MODELS`): ``default`` is the rig file at the subject's hand length; ``fitted`` the
rig of the shape fit (:func:`engine.shape.fit_shape`, issue 12 part 2) on the subject's own
calibration motion (:func:`engine.synth.motion.calibration_motion`), started at the same length: the
same poses, fitted with the person's shape. Forearm modes
(:data:`FOREARM_MODES`, as ``--forearm`` of ``fit`` and ``track``): ``off`` fits the hand alone
(the code before issue 12's forearm), ``on`` the rig with its forearm (``wrist.flex``,
``wrist.dev`` after the hand's DOFs), ``auto`` decides per pose on the masks
(:func:`engine.capture.border.resolve_forearm`). With the forearm the tracking and truth starts
carry the subject's wrist (in the rig's convention: flexion negated) and only the hand's DOFs
are scored; the tracking start's hand is the same in every mode.

Metrics per row (kind, model, forearm, solver, start; :mod:`engine.bench.subject_table`): finger
DOF angle errors (the 25 non-global DOFs of the hand, pooled: median, 90th percentile, mean),
MPJPE over the 21 keypoints against ``subject_keypoints`` (mean, median), failures (MPJPE over
``FAIL_MM``, 20 mm), wrong poses (mean finger error over ``WRONG_DEG``, 10 deg), ``lost``
(results that say so, when the solver's result carries a ``lost`` flag) and ``silent`` (failed
or wrong but not flagged lost), silhouette IoU of the fit against the masks it was given (a fit
without a forearm leaves a forearm subject's arm unexplained: its IoU is low by construction),
median fit time (carving and rendering excluded).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..errors import HandHullError
from ..synth.poses import ALL_CLASSES, CLASSES
from .subject_table import (
    COLUMNS,
    FAIL_MM,
    WRONG_DEG,
    fit_line,
    format_by_class,
    format_link_table,
    format_shape_table,
    format_table,
    make_rows,
    score,
    shape_errors,
    summarise,
    write_outputs,
)

__all__ = ["COLUMNS", "FAIL_MM", "WRONG_DEG", "format_table", "run_subjects", "score", "summarise"]

SUBJECT_KINDS = ("rig", "proportions", "forearm", "organic", "organic_cut")
#: kind -> (generated proportions, forearm, organic surface)
_KIND = {
    "rig": (False, False, False),
    "proportions": (True, False, False),
    "forearm": (True, True, False),
    "organic": (True, True, True),
    "organic_cut": (True, False, True),
}
#: Subject of pose j under benchmark seed s: ``random_subject(SUBJECT_SEED_STRIDE * s + j)``.
SUBJECT_SEED_STRIDE = 10_000
#: The seed of reported tables; tuning never uses it (``--held-out``).
HELD_OUT_SEED = 2012
#: The default pose mix: two natural poses, then the next of the older classes, cycling.
POSE_MIX = tuple(c for old in CLASSES for c in ("natural", "natural", old))
#: The forearm's wrist flexion and deviation per pose, uniform within these, deg.
WRIST_FLEX_DEG = (-30.0, 30.0)
WRIST_DEV_DEG = (-15.0, 10.0)
#: Forearm modes of the fit (module doc).
FOREARM_MODES = ("off", "on", "auto")
#: Starts: the solver's own search, the truth moved as between frames, and the truth itself (a
#: check: what the model's difference from the subject costs when no search is involved).
INITS = ("rest", "track", "truth")
DEFAULT_OUT = Path("out/bench_subjects")
#: Purposes of the seeded random streams ``[seed, purpose, j]``.
_WRIST, _NOISE, _TRACK, _TRACK_WRIST, _CALIB = 3000, 4000, 5000, 5001, 6000


def _default_model(subject, forearm: bool):
    """The rig file at the subject's hand length (only the right hand length given)."""
    from ..model.rig import load_rig
    from ..synth.subjects import matching_hand_length

    return load_rig(side=subject.rig.side, hand_length_mm=matching_hand_length(subject), forearm=forearm)


#: Calibration frames of the ``fitted`` model (the subject's calibration motion seen by the default
#: layout: 8 cameras, 640x480, 1 px outline noise) and its cache of fitted rigs per subject.
CALIBRATION_FRAMES = 8
_FITTED = {}
#: The shape errors of every shape fit made (:func:`engine.bench.subject_table.shape_errors`), per
#: (subject, hand length, forearm): the run's shape table.
_SHAPES = {}


def _fitted_model(subject, forearm: bool, cameras=None, noise_px=1):
    """A rig estimated by the shape fit (:func:`engine.shape.fit_shape`) from the subject's own
    calibration motion (:func:`engine.synth.motion.calibration_motion`, its silhouettes with the
    run's outline noise), started at the right hand length; cached per subject and forearm."""
    from ..cameras.camera import make_layout
    from ..shape import fit_shape
    from ..synth.motion import calibration_motion
    from ..synth.subjects import matching_hand_length, subject_masks

    key = (subject.name, subject.rig.hand_length_mm, forearm)
    if key not in _FITTED:
        cams = cameras if cameras is not None else make_layout("sphere", 8, 500.0, 640, 480)
        rng = np.random.default_rng([int(subject.rig.hand_length_mm * 1000), _CALIB])
        masks = [
            subject_masks(subject, q, cams, noise_px=noise_px, rng=rng)
            for q in calibration_motion(subject.rig, CALIBRATION_FRAMES)
        ]
        L = matching_hand_length(subject)
        res = fit_shape(masks, cams, hand_length_mm=L, forearm=forearm)
        _FITTED[key] = res.shape.rig(subject.rig.side, forearm, name="hand31")
        default = _default_model(subject, forearm)
        _SHAPES[key] = {
            "subject": subject.name,
            "forearm": bool(forearm),
            **shape_errors(subject, _FITTED[key], default),
            "fit_s": float(res.time_s),
        }
    return _FITTED[key]


#: Model name -> function(subject, forearm) -> the rig the fit uses: ``default`` the rig file at
#: the subject's hand length, ``fitted`` the rig of the shape fit on the subject's calibration
#: motion (issue 12, part 2).
MODELS = {"default": _default_model, "fitted": _fitted_model}


def make_subject_for(kind: str, seed: int, j: int):
    """The subject of pose ``j`` of ``kind`` under benchmark ``seed`` (module doc)."""
    from ..synth.subjects import make_subject, random_subject

    if kind not in _KIND:
        raise HandHullError(f"unknown subject kind {kind!r}; kinds: {', '.join(SUBJECT_KINDS)}")
    generated, forearm, organic = _KIND[kind]
    if not generated:
        return make_subject(forearm=False, name="rig")
    return random_subject(SUBJECT_SEED_STRIDE * int(seed) + int(j), forearm=forearm, organic=organic)


def pose_plan(n: int, classes=POSE_MIX) -> list:
    """(class, index within the class) of poses 0..n-1, as :func:`engine.synth.poses.pose_set`."""
    classes = tuple(classes)
    if not classes:
        raise HandHullError(f"give at least one pose class; classes: {', '.join(ALL_CLASSES)}")
    for c in classes:
        if c not in ALL_CLASSES:
            raise HandHullError(f"unknown pose class {c!r}; classes: {', '.join(ALL_CLASSES)}")
    plan, count = [], {}
    for j in range(n):
        c = classes[j % len(classes)]
        plan.append((c, count.get(c, 0)))
        count[c] = count.get(c, 0) + 1
    return plan


def pose_scene(kind: str, seed: int, j: int, cls: str, index: int, cameras, noise_px=1, level=8):
    """Pose ``j`` of the subject rows (class ``cls``, its ``index``-th): the subject, its true
    pose (31,), wrist angles (deg), masks (1 px outline noise by default) and the hull carved
    from them at ``level``, as :func:`run_subjects` scores it (tests rebuild a row's pose here)."""
    from ..model.surface import build_surface
    from ..synth.poses import make_pose
    from ..synth.subjects import subject_masks
    from ..voxels.carve import carve

    subject = make_subject_for(kind, seed, j)
    q = make_pose(subject.rig, cls, index, seed, build_surface(subject.rig))
    wrist = wrist_angles(seed, j)
    rng = np.random.default_rng([seed, _NOISE, j])
    masks = subject_masks(subject, q, cameras, wrist, noise_px=int(noise_px), rng=rng)
    return subject, q, wrist, masks, carve(masks, cameras, level=int(level))


def wrist_angles(seed: int, j: int) -> tuple:
    """The forearm's (flexion, deviation) of pose ``j``, deg (the same for every kind)."""
    rng = np.random.default_rng([int(seed), _WRIST, int(j)])
    return (float(rng.uniform(*WRIST_FLEX_DEG)), float(rng.uniform(*WRIST_DEV_DEG)))


def _warm_up(cameras, solvers, forearms=(False,)):
    """Compile every kernel once on small fits (with and without the forearm, as the run will
    need), so that fit times are steady-state."""
    from ..model.rig import load_rig
    from ..model.surface import build_surface
    from ..solvers import make_fit, run_to_end
    from ..synth.poses import make_pose
    from ..synth.raster import simulate
    from ..voxels.carve import carve

    for arm in forearms:
        rig = load_rig(forearm=arm)
        surface = build_surface(rig)
        q = make_pose(load_rig(), "open", 0)
        q = np.concatenate([q, np.zeros(rig.n_dofs - len(q))])
        masks = simulate(rig, q, cameras, surface)
        hull = carve(masks, cameras, level=6)
        for s in solvers:
            extra = {"masks": masks, "cameras": cameras} if s == "lm" else {}
            run_to_end(make_fit(hull, rig, init=q, solver=s, surface=surface, max_iter=3, **extra))


def _check(kinds, models, forearms, inits, solvers, n_poses, n_cameras, level, noise_px, seed):
    from ..solvers import SOLVERS

    for what, given, valid in (
        ("subject kind", kinds, SUBJECT_KINDS),
        ("model", models, tuple(MODELS)),
        ("forearm mode", forearms, FOREARM_MODES),
        ("start", inits, INITS),
        ("solver", solvers, tuple(SOLVERS)),
    ):
        if not given:
            raise HandHullError(f"bench subjects: give at least one {what}; {what}s: {', '.join(valid)}")
        for v in given:
            if v not in valid:
                raise HandHullError(f"unknown {what} {v!r}; {what}s: {', '.join(valid)}")
    for name, v, lo in (("poses", n_poses, 1), ("cameras", n_cameras, 1), ("mask noise px", noise_px, 0)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise HandHullError(f"bench subjects: {name} must be an integer >= {lo}, got {v!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise HandHullError(f"bench subjects: the seed must be an integer >= 0, got {seed!r}")
    if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or not 1 <= level <= 10:
        raise HandHullError(f"bench subjects: the octree level must be an integer 1-10, got {level!r}")


def _fit(hull, rig, surface, q0, solver, masks, cameras):
    """One fit: (pose, (ms, cpu ms), lost flag or None, hand scale, error); ms is the fit's own
    wall time, cpu ms the process's CPU time over it (every thread's: on a shared machine it moves
    far less than the wall time). A refused input (HandHullError) is a failure at the start pose:
    times NaN and the error's message."""
    from ..solvers import make_fit, run_to_end

    extra = {"masks": masks, "cameras": cameras} if solver == "lm" else {}
    t0 = time.process_time()
    try:
        res = run_to_end(make_fit(hull, rig, init=q0, solver=solver, surface=surface, **extra))
    except HandHullError as e:
        return (rig.zero_pose() if q0 is None else q0), (float("nan"),) * 2, None, 1.0, str(e)
    cpu_ms = 1000.0 * (time.process_time() - t0)
    h = float(getattr(res, "hand_length_mm", float("nan")))
    scale = h / rig.hand_length_mm if np.isfinite(h) else 1.0
    return res.pose, (1000.0 * res.time_s, cpu_ms), getattr(res, "lost", None), scale, None


def _starts(fit_rig, q, subject, wrist, seed, j) -> dict:
    """The fit's starts of pose ``j``: start name -> pose of ``fit_rig`` (None: from rest).

    The hand's tracking start is drawn on the hand alone, so it is the same with and without the
    forearm; a forearm rig's starts carry the subject's wrist (flexion negated: the rig's
    convention; 0 for a subject without an arm), moved by N(0, 3 deg) when tracking.
    """
    from ..model.rig import load_rig
    from .accuracy import tracking_init

    hand_rig = load_rig(side=fit_rig.side, hand_length_mm=fit_rig.hand_length_mm)
    track = tracking_init(hand_rig, q, np.random.default_rng([seed, _TRACK, j]))
    truth = np.array(q, dtype=np.float64)
    if fit_rig.n_dofs > len(q):
        w = np.array([-wrist[0], wrist[1]]) if subject.forearm else np.zeros(2)
        moved = w + np.random.default_rng([seed, _TRACK_WRIST, j]).normal(0.0, 3.0, 2)
        lo, hi = fit_rig.dof_min[len(q) :], fit_rig.dof_max[len(q) :]
        truth = np.concatenate([truth, np.clip(w, lo, hi)])
        track = np.concatenate([track, np.clip(moved, lo, hi)])
    return {"rest": None, "track": track, "truth": truth}


def _fits(head, subject, q, wrist, masks, hull, cameras, inits, solvers, seed, j, verbose):
    """Yield (row key, fit rig, metrics) of one pose for one (kind, model, forearm mode)."""
    from ..capture.border import resolve_forearm
    from ..model.surface import build_surface

    kind, model, mode = head
    fit_rig = MODELS[model](subject, resolve_forearm(mode, masks))
    fit_surface = build_surface(fit_rig)
    starts = _starts(fit_rig, q, subject, wrist, seed, j)
    for init in inits:
        for solver in solvers:
            q_est, (ms, cpu_ms), lost, scale, error = _fit(
                hull, fit_rig, fit_surface, starts[init], solver, masks, cameras
            )
            if error and verbose:
                print(f"  {kind} {model} {mode} {solver} {init} pose {j}: {error}")
            m = score(fit_rig, fit_surface, q_est, subject, q, masks, cameras, scale)
            m["ms"], m["cpu_ms"], m["lost"] = ms, cpu_ms, lost
            yield (*head, solver, init), fit_rig, m


def run_subjects(
    kinds=SUBJECT_KINDS,
    n_poses=21,
    seed=0,
    models=("default",),
    forearms=("off",),
    inits=("rest", "track"),
    solvers=("lm",),
    classes=POSE_MIX,
    n_cameras=8,
    level=8,
    noise_px=1,
    width=640,
    height=480,
    out=DEFAULT_OUT,
    verbose=True,
):
    """Run the subject rows (module doc); returns (rows, per_fit) and writes CSVs to ``out``.

    Parameters
    ----------
    kinds : sequence of str
        Subject kinds (:data:`SUBJECT_KINDS`).
    n_poses : int
        Poses per kind.
    seed : int
        Benchmark seed (subjects, poses, wrist angles, noise, tracking starts).
    models, forearms, inits, solvers : sequences of str
        Rigs (:data:`MODELS`), forearm modes (:data:`FOREARM_MODES`), starts, solvers.
    classes : sequence of str
        The pose mix, cycled (classes may repeat; :data:`POSE_MIX` by default).
    n_cameras, level, noise_px, width, height : int
        Sphere layout (500 mm), octree level, outline noise in pixels, image size.
    out : path or None
        Folder for ``subjects.csv`` (the rows) and ``subject_fits.csv`` (one line per fit);
        None writes nothing.

    Returns
    -------
    rows : list of dict (one per kind, model, forearm, solver, start; keys of ``COLUMNS``)
    per_fit : list of dict (one per fit)
    """
    from ..cameras.camera import make_layout

    kinds, models, forearms, inits, solvers = (tuple(x) for x in (kinds, models, forearms, inits, solvers))
    _check(kinds, models, forearms, inits, solvers, n_poses, n_cameras, level, noise_px, seed)
    plan = pose_plan(int(n_poses), classes)
    cameras = make_layout("sphere", int(n_cameras), 500.0, int(width), int(height))
    _warm_up(cameras, solvers, (False, True) if set(forearms) - {"off"} else (False,))
    groups, per_fit, shapes = {}, [], []
    t_start = time.perf_counter()
    for kind in kinds:
        t_kind = time.perf_counter()
        for j, (cls, index) in enumerate(plan):
            subject, q, wrist, masks, hull = pose_scene(kind, seed, j, cls, index, cameras, noise_px, level)
            for model in models:
                for mode in forearms:
                    made = set(_SHAPES)
                    for key, fit_rig, m in _fits(
                        (kind, model, mode),
                        subject,
                        q,
                        wrist,
                        masks,
                        hull,
                        cameras,
                        inits,
                        solvers,
                        seed,
                        j,
                        verbose,
                    ):
                        groups.setdefault(key, []).append(m)
                        per_fit.append(fit_line(key, j, cls, subject, fit_rig, wrist, m))
                    shapes += [{"kind": kind, **_SHAPES[k]} for k in _SHAPES if k not in made]
        if verbose:
            dt, total = time.perf_counter() - t_kind, time.perf_counter() - t_start
            print(f"[{total:7.0f} s] {kind}: {len(plan)} poses in {dt:.0f} s")
        rows = make_rows(groups)
        if out is not None:  # after every kind, so that a long run keeps what it measured
            write_outputs(rows, per_fit, Path(out), shapes)
    if verbose:
        print(format_table(rows))
        print(format_by_class(per_fit))
        if shapes:
            print(format_shape_table(shapes))
            print(format_link_table(shapes))
        print(f"total {time.perf_counter() - t_start:.0f} s (seed {seed})")
    return rows, per_fit
