"""The tracker carries the LM's shape slack from frame to frame (engine/tracking/sequence.py,
:class:`engine.tracking.frame.SlackCarry`; the slack: engine/solvers/lm/slack.py).

A subject that is not the rig (subject 30002: its digit links up to 14 % shorter than the default
rig's at the matching hand length) tracked over the open hand of the simulated motion: the carried
slack moves toward the subject's own length factors and stays there, each later fit refines it in
a short stage from the carry, and the fit from the carry ends where a full stage from 0 on the
same frame ends. A new job starts without a carry (every chunk of a take is one job): its first
frame is the fit without one. The same inputs give the same carry and poses, bit for bit.

Measured (8 cameras 320x240, level 7, exact masks, frames 1-8 of the 120-frame motion from the
true pose of frame 1): the carried lengths' median error 0.037-0.045 (of the factor) on every
frame against 0.079 for the rig's (no slack), the carry and the last frame's full stage 0.007
apart (median over the 24 parameters), the finger mean error 2.0 deg on frame 1 and 0.6-0.9 on
frames 5-8.
"""

import numpy as np
import pytest

from engine.cameras.camera import make_layout
from engine.cameras.fisheye import fit_masks
from engine.errors import FitError
from engine.model.rig import load_rig
from engine.model.surface import build_surface
from engine.solvers.lm import slack as SL
from engine.solvers.lm.fit import LMFit
from engine.synth import subjects as S
from engine.synth.motion import motion
from engine.tracking.frame import SlackCarry
from engine.tracking.sequence import SequenceJob
from engine.voxels.carve import carve

CAMS = make_layout("sphere", 8, 500.0, 320, 240)
N_FRAMES = 8


@pytest.fixture(scope="module")
def scene():
    subject = S.random_subject(30_002, forearm=False)
    rig = load_rig(hand_length_mm=S.matching_hand_length(subject))
    surf = build_surface(rig)
    truth = motion(rig, 120)[:N_FRAMES]
    masks = [S.subject_masks(subject, q, CAMS) for q in truth]
    m = SL.ShapeSlack(rig, surf)
    true = np.array(
        [
            subject.rig.lengths[subject.rig.link_index(n[7:])] / rig.lengths[rig.link_index(n[7:])] - 1.0
            for n in m.names[: m.n_len]
        ]
    )
    return rig, surf, truth, masks, m, true


def _track(scene, frames=None, init=None):
    rig, surf, truth, masks, _, _ = scene
    frames = list(range(1, N_FRAMES + 1)) if frames is None else frames
    init = truth[0] if init is None else init
    job = SequenceJob(rig, CAMS, lambda f: masks[f - 1], frames, level=7, init=init, surface=surf)
    carried = []
    update = job.slack.update
    job.slack.update = lambda res: (update(res), carried.append(job.slack.start()))
    while job.step():
        pass
    return job, carried


@pytest.fixture(scope="module")
def tracked(scene):
    return _track(scene)


def _fit(scene, frame, init, **kw):
    rig, surf, _, masks, _, _ = scene
    m = fit_masks(masks[frame - 1])
    hull = carve(m, CAMS, level=7)
    f = LMFit(hull, rig, init=init, surface=surf, masks=m, cameras=CAMS, history=False, **kw)
    while f.step():
        pass
    return f, f.result()


def test_the_carry_moves_toward_the_subjects_lengths_and_stays(scene, tracked):
    rig, _, truth, _, m, true = scene
    job, carried = tracked
    assert len(carried) == N_FRAMES and job.slack.frames == N_FRAMES
    assert all(c is not None and c.shape == (m.n,) for c in carried)
    zero = float(np.median(np.abs(true)))  # the rig's own lengths
    assert zero > 0.06
    for c in carried:  # measured 0.037-0.045 against 0.079
        assert float(np.median(np.abs(c[: m.n_len] - true))) < 0.65 * zero
    # the carry changes from frame to frame (each fit refines it), in small steps once settled
    steps = [float(np.abs(b - a).max()) for a, b in zip(carried, carried[1:])]
    assert max(steps) > 0.0 and max(steps[1:]) < 0.03, steps
    # and the tracking: after the first frames, better than the first frame (measured 2.0 -> 0.6-0.9)
    finger = rig.dof_link != 0
    err = np.abs(job.result().poses - truth)[:, finger].mean(axis=1)
    assert err[4:].max() < 0.7 * err[0], err


def test_a_fit_from_the_carry_ends_where_the_full_stage_does(scene, tracked):
    rig, _, truth, _, m, _ = scene
    job, carried = tracked
    last = job.result().records[-1]
    start = job.result().records[-2].raw_pose
    # the tracker's own last fit started from the carry of the frame before
    assert np.array_equal(last.fit.slack, carried[-1])
    full = _fit(scene, N_FRAMES, start)[1]  # the same frame, its slack from 0 (6 iterations)
    assert full.slack is not None
    gap = float(np.median(np.abs(carried[-1] - full.slack)))
    assert gap < 0.25 * float(np.median(np.abs(full.slack))), gap  # measured 0.007 of 0.04


def test_a_fit_from_a_carried_slack(scene, tracked):
    rig, surf, truth, masks, m, _ = scene
    _, carried = tracked
    _, res = _fit(scene, 3, truth[2], slack_start=carried[1])
    # the model is posed with the carried slack from the first iteration; the short stage then
    # moves it a little
    assert res.slack is not None and 0.0 < float(np.abs(res.slack - carried[1]).max()) < 0.05
    mk = fit_masks(masks[2])
    kw = dict(init=truth[2], surface=surf, masks=mk, cameras=CAMS)
    hull = carve(mk, CAMS, level=7)
    # out-of-bounds values are clipped to the slack's bounds; a wrong size is refused
    assert np.array_equal(LMFit(hull, rig, slack_start=np.full(m.n, 0.5), **kw)._theta, m.hi)
    with pytest.raises(FitError, match="slack_start"):
        LMFit(hull, rig, slack_start=[0.0], **kw)
    # without the slack stage the carry is not used
    f = LMFit(hull, rig, slack=False, slack_start=carried[1], history=False, **kw)
    assert f._theta is None
    while f.step():
        pass
    assert f.result().slack is None


def test_a_new_job_starts_without_a_carry(scene, tracked):
    rig, _, truth, _, m, _ = scene
    job, carried = tracked
    recs = job.result().records
    # a chunk from frame 5, started at frame 4's estimate (as a bridge is): no carry at its start
    job2, carried2 = _track(scene, frames=[5, 6], init=recs[3].raw_pose)
    first = job2.result().records[0]
    alone = _fit(scene, 5, recs[3].raw_pose)[1]  # the fit of that frame with its slack from 0
    assert np.array_equal(first.raw_pose, alone.pose) and np.array_equal(carried2[0], alone.slack)
    # ... while the same frame within the long run started from the carry, and differs
    assert not np.array_equal(recs[4].raw_pose, first.raw_pose)
    assert SlackCarry().start() is None


def test_the_carry_is_deterministic(scene, tracked):
    job, carried = tracked
    again, carried2 = _track(scene)
    assert np.array_equal(job.result().raw_poses, again.result().raw_poses)
    assert all(np.array_equal(a, b) for a, b in zip(carried, carried2))


def test_no_carry_with_the_slack_off(scene):
    rig, surf, truth, masks, _, _ = scene
    job = SequenceJob(
        rig,
        CAMS,
        lambda f: masks[f - 1],
        [1, 2],
        level=7,
        init=truth[0],
        surface=surf,
        solver_options={"slack": False},
    )
    while job.step():
        pass
    assert job.slack.start() is None and job.slack.frames == 0
