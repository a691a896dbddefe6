"""Benchmark of the forearm (issue 12, part 1; not a test: it prints tables).

Scene: 8 "sphere" cameras at 500 mm, 640 x 480, octree level 8, 1 px mask noise
(:func:`engine.synth.subjects.boundary_noise`). Subjects are generated hands that are not the rig
(:func:`engine.synth.subjects.random_subject`: other proportions, a bare forearm that runs out of
the pictures); the fit uses the default rig with ``hand_length_mm = matching_hand_length(subject)``
(what a user would give), with the forearm off (today), on, or ``auto``
(:mod:`engine.capture.border`). Per subject seed one pose of every class of
:data:`engine.synth.poses.CLASSES`, the wrist drawn uniformly within wrist.flex -70..70 (the
subjects' own first angle is its negative) and wrist.dev -30..20 deg.

Rows (:func:`run_fits`): ``arm`` subjects with their forearm, ``bare`` the same subjects without
it (a sleeve), ``rig`` the rig's own hand without an arm; each fitted from rest (the LM's search)
and from a tracking start (the truth with fingers and global rotation 3 deg off, 2 mm, the wrist
3 deg off). Scored: the 25 finger DOFs (median, 90th percentile, deg), MPJPE of the 21 keypoints
against the subject's own (mm), failures (MPJPE > 20 mm), fit time (wall ms, and process CPU ms,
which the other programs on the machine do not inflate). :func:`run_tracking` tracks a moving
subject with its forearm with the forearm on and off and reports the time per frame.
"""

from __future__ import annotations

import time

import numpy as np

LAYOUT = ("sphere", 8, 500.0, 640, 480)
LEVEL = 8
NOISE_PX = 1
WRIST_FLEX = (-70.0, 70.0)
WRIST_DEV = (-30.0, 20.0)


def scene(seed: int, index: int, cls: str, forearm: bool = True, cameras=None):
    """(subject, hand pose (31,), wrist (flex, dev) in the rig's convention, masks) of one case."""
    from ..synth.poses import make_pose
    from ..synth.subjects import random_subject, subject_masks

    sub = random_subject(seed, forearm=forearm)
    rng = np.random.default_rng([seed, 4242, index])
    q = make_pose(sub.rig, cls, index, seed=seed)
    wrist = (float(rng.uniform(*WRIST_FLEX)), float(rng.uniform(*WRIST_DEV)))
    masks = subject_masks(sub, q, cameras, (-wrist[0], wrist[1]), noise_px=NOISE_PX, rng=rng)
    return sub, q, wrist, masks


def _score(rig, surface, q_true, kp_true, pose):
    from ..model.kinematics import forward_nb
    from ..model.surface import posed_keypoints

    finger = rig.dof_link[:31] != 0
    err = np.abs(pose[:31] - q_true)[finger]
    kp = posed_keypoints(surface, forward_nb(rig, pose))
    return err, float(np.linalg.norm(kp - kp_true, axis=1).mean())


def run_fits(seeds, kinds=("arm", "bare", "rig"), inits=("rest", "track"), level=LEVEL, verbose=True):
    """Per (kind, forearm mode, init) the summary row (module doc); also returns the per-fit rows."""
    from ..bench.accuracy import tracking_init
    from ..cameras.camera import make_layout
    from ..capture.border import resolve_forearm
    from ..model.kinematics import forward_nb
    from ..model.rig import load_rig
    from ..model.surface import build_surface, posed_keypoints
    from ..solvers import make_fit, run_to_end
    from ..synth.poses import CLASSES, make_pose
    from ..synth.raster import simulate
    from ..synth.subjects import boundary_noise, matching_hand_length, subject_keypoints
    from ..voxels.carve import carve

    kind_, count, radius, w, h = LAYOUT
    cams = make_layout(kind_, count, radius, w, h)
    modes = {"arm": ("off", "on"), "bare": ("off", "on"), "rig": ("off", "auto")}
    per_fit = []
    rigs = {}

    def rig_for(hl, on):
        key = (round(hl, 6), on)
        if key not in rigs:
            r = load_rig(hand_length_mm=hl, forearm=on)
            rigs[key] = (r, build_surface(r))
        return rigs[key]

    for kind in kinds:
        for seed in seeds:
            for i, cls in enumerate(CLASSES):
                if kind == "rig":
                    hl, rig0 = 189.0, load_rig()
                    q = make_pose(rig0, cls, i, seed=seed)
                    rng = np.random.default_rng([seed, 4242, i])
                    masks = boundary_noise(simulate(rig0, q, cams), NOISE_PX, rng)
                    wrist = (0.0, 0.0)
                    kp_true = None
                else:
                    sub, q, wrist, masks = scene(seed, i, cls, forearm=(kind == "arm"), cameras=cams)
                    hl = matching_hand_length(sub)
                    kp_true = subject_keypoints(sub, q)
                hull = carve(masks, cams, level=level)
                for mode in modes[kind]:
                    on = resolve_forearm(mode, masks)
                    rig, surf = rig_for(hl, on)
                    if kp_true is None:
                        kt = posed_keypoints(
                            surf, forward_nb(rig, np.concatenate([q, [0.0] * (rig.n_dofs - 31)]))
                        )
                    else:
                        kt = kp_true
                    for init in inits:
                        q0 = None
                        if init == "track":
                            irng = np.random.default_rng([seed, 99, i])
                            q0 = tracking_init(rig_for(hl, False)[0], q, irng)
                            if on:
                                wr = np.clip(
                                    np.array(wrist) + irng.uniform(-3, 3, 2),
                                    rig.dof_min[31:],
                                    rig.dof_max[31:],
                                )
                                q0 = np.concatenate([q0, wr])
                        c0 = time.process_time()
                        res = run_to_end(
                            make_fit(hull, rig, init=q0, masks=masks, cameras=cams, surface=surf)
                        )
                        cpu = time.process_time() - c0
                        err, mpjpe = _score(rig, surf, q, kt, res.pose)
                        row = dict(
                            kind=kind,
                            mode=mode,
                            on=on,
                            init=init,
                            seed=seed,
                            cls=cls,
                            err=err,
                            mpjpe=mpjpe,
                            ms=1000 * res.time_s,
                            cpu_ms=1000 * cpu,
                        )
                        per_fit.append(row)
                        if verbose:
                            print(
                                f"  {kind} {mode}({'on' if on else 'off'}) {init} seed {seed} {cls}: median "
                                f"{np.median(err):.1f} deg, MPJPE {mpjpe:.1f} mm, {row['ms']:.0f} ms",
                                flush=True,
                            )
    return summarise(per_fit), per_fit


def summarise(per_fit) -> list:
    groups = {}
    for r in per_fit:
        groups.setdefault((r["kind"], r["mode"], r["init"]), []).append(r)
    rows = []
    for (kind, mode, init), fits in groups.items():
        err = np.concatenate([f["err"] for f in fits])
        mp = np.array([f["mpjpe"] for f in fits])
        rows.append(
            dict(
                subject=kind,
                forearm=mode + ("" if mode != "auto" else f"({sum(f['on'] for f in fits)} on)"),
                init=init,
                n=len(fits),
                median=f"{np.median(err):.1f}",
                p90=f"{np.percentile(err, 90):.1f}",
                mpjpe=f"{mp.mean():.1f}",
                mpjpe_med=f"{np.median(mp):.1f}",
                failed=int((mp > 20).sum()),
                ms=f"{np.median([f['ms'] for f in fits]):.0f}",
                cpu_ms=f"{np.median([f['cpu_ms'] for f in fits]):.0f}",
            )
        )
    return rows


def run_tracking(seed: int, n_frames: int = 30, level: int = LEVEL, verbose=True) -> list:
    """Track a moving subject (the test motion of :mod:`engine.synth.motion`, the wrist swinging
    -40..40 flexion and -15..10 deviation) with its forearm, forearm off and on, and the same
    subject without its forearm (a sleeve; forearm off: the time "without it").

    The tracker runs as a user runs it (its default recovery of lost frames): without recovery
    one lost frame leaves the rest of the take lost, and the time of a lost track says nothing
    about tracking. Times per frame are therefore taken over the frames that needed one fit
    (neither lost nor recovered: a recovery's re-fits and global searches are the lost rule's
    cost, not the forearm's; the first, searched frame excluded), and the re-fitted frames are
    counted. Per row: median fit ms (wall), median carve ms (wall), median process CPU ms per
    frame (every thread's: reading, carving on the read-ahead thread and fitting; the figure to
    compare on a shared machine), process CPU s of the run, finger median / 90th pct error,
    frames whose median finger error is over 10 deg, frames re-fitted, frames the lost rule
    still flags."""
    from ..cameras.camera import make_layout
    from ..model.rig import load_rig
    from ..solvers import run_to_end
    from ..synth.motion import motion
    from ..synth.subjects import boundary_noise, matching_hand_length, random_subject, subject_masks
    from ..tracking.sequence import SequenceJob

    kind_, count, radius, w, h = LAYOUT
    cams = make_layout(kind_, count, radius, w, h)
    t = np.linspace(0.0, 1.0, n_frames)
    wrist = np.column_stack([40.0 * np.sin(2 * np.pi * t), -2.5 + 12.5 * np.sin(4 * np.pi * t)])
    rows = []
    for subject, on in (("arm", False), ("arm", True), ("bare", False)):
        sub = random_subject(seed, forearm=subject == "arm")
        truth = motion(sub.rig, n_frames)
        rng = np.random.default_rng([seed, 7])
        masks = [
            boundary_noise(subject_masks(sub, q, cams, (-wr[0], wr[1])), NOISE_PX, rng)
            for q, wr in zip(truth, wrist)
        ]
        rig = load_rig(hand_length_mm=matching_hand_length(sub), forearm=on)
        stamps: list = []  # the process's CPU time (every thread's: the read-ahead carve too) per record
        job = SequenceJob(
            rig,
            cams,
            lambda f, m=masks: m[f - 1],
            list(range(1, n_frames + 1)),
            level=level,
            on_record=lambda rec, out=stamps: out.append(time.process_time()),
        )
        c0 = time.process_time()
        res = run_to_end(job)
        cpu = time.process_time() - c0
        frame_cpu = np.diff(np.concatenate([[c0], stamps]))
        finger = rig.dof_link[:31] != 0
        errs = [np.abs(r.pose[:31] - q)[finger] for r, q in zip(res.records, truth)]
        err = np.concatenate(errs)
        one = [i for i, r in enumerate(res.records) if i > 0 and not (r.lost or r.recovered)]
        single = [res.records[i].fit_ms for i in one]
        rows.append(
            dict(
                subject=subject,
                forearm="on" if on else "off",
                frames=n_frames,
                fit_ms=f"{np.median(single):.0f}" if single else "-",
                carve_ms=f"{np.median([r.carve_ms for r in res.records]):.0f}",
                cpu_ms=f"{1000 * np.median(frame_cpu[one]):.0f}" if one else "-",
                cpu_s=f"{cpu:.1f}",
                median=f"{np.median(err):.1f}",
                p90=f"{np.percentile(err, 90):.1f}",
                bad_frames=int(sum(np.median(e) > 10 for e in errs)),
                refitted=int(sum(r.lost or r.recovered for r in res.records[1:])),
                flagged_lost=int(res.lost.sum()),
            )
        )
        if verbose:
            print(f"  tracking {rows[-1]}", flush=True)
    return rows


if __name__ == "__main__":
    import sys

    from .common import print_table

    what = sys.argv[1] if len(sys.argv) > 1 else "fits"
    seeds = [int(s) for s in (sys.argv[2] if len(sys.argv) > 2 else "900").split(",")]
    if what == "fits":
        kinds = tuple((sys.argv[3] if len(sys.argv) > 3 else "arm,bare,rig").split(","))
        inits = tuple((sys.argv[4] if len(sys.argv) > 4 else "rest,track").split(","))
        rows, _ = run_fits(seeds, kinds, inits)
        print_table(rows, list(rows[0]))
    else:
        rows = run_tracking(seeds[0], int(sys.argv[3]) if len(sys.argv) > 3 else 30)
        print_table(rows, list(rows[0]))
