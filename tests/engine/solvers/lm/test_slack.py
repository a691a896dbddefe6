"""The LM fit's shape slack (engine/solvers/lm/slack.py): its model is the reshaped rig's, its
columns are the vertices' derivatives, and on a hand that is not the rig it takes out the joint
bias that the proportions cause, without costing the rig's own hand.

Measured (8 cameras 320x240, level 7, exact masks, fitted from the true pose): subject 30002's
finger median 2.15 deg with the rigid model, 0.50 with the slack; the rig's own hand from a
tracking start 0.354 and 0.365 (over 21 poses of training seed 3 at 640x480 with 1 px outline
noise, from the true pose: subjects 1.92 -> 1.10, the rig 0.72 -> 0.68).
"""

import numpy as np
import pytest

from engine.cameras.camera import make_layout
from engine.model.kinematics import forward_nb, pose_points_nb
from engine.model.rig import load_rig
from engine.model.surface import build_surface
from engine.shape import model as M
from engine.solvers import fit
from engine.solvers.lm.fit import LMFit
from engine.synth import subjects as S
from engine.synth.poses import make_pose
from engine.synth.raster import simulate
from engine.voxels.carve import carve

CAMS = make_layout("sphere", 8, 500.0, 320, 240)


@pytest.fixture(scope="module")
def rig_fit():
    rig = load_rig()
    surf = build_surface(rig)
    q = make_pose(rig, "natural", 1, 3, surf)
    masks = simulate(rig, q, CAMS, surf)
    f = LMFit(
        carve(masks, CAMS, level=6), rig, init=q, surface=surf, masks=masks, cameras=CAMS, search="never"
    )
    return rig, surf, q, f


def test_slack_model_is_the_reshaped_rig(rig_fit):
    rig, surf, q, f = rig_fit
    m = f._slack_model()
    assert m.n == 19 + 5 and len(m.names) == m.n
    theta = np.random.default_rng(1).uniform(-0.1, 0.1, m.n)
    theta[m.n_len :] = 0.0  # lengths: exactly the shape model's reshaped rig
    lengths = {n[7:]: 1.0 + t for n, t in zip(m.names, theta) if n.startswith("length.")}
    other = M.HandShape(rig.hand_length_mm, lengths).rig("R")
    want = pose_points_nb(forward_nb(other, q), M.reshaped_surface(rig, surf, other).local, surf.link)
    f._theta = theta
    try:
        got = f._vertices(q, 1.0)
    finally:
        f._theta = None
    assert np.abs(got - want).max() < 1e-9
    # thickness of one digit: its vertices move off their axes, no other vertex moves
    theta = np.zeros(m.n)
    theta[m.names.index("thickness.middle")] = 0.1
    f._theta = theta
    try:
        got = f._vertices(q, 1.0)
    finally:
        f._theta = None
    d = np.linalg.norm(got - pose_points_nb(forward_nb(rig, q), surf.local, surf.link), axis=1)
    middle = np.array([rig.link_names[L].startswith("middle.") for L in surf.link])
    assert d[~middle].max() < 1e-9 and d[middle].max() > 0.5


def test_slack_columns_are_the_vertex_derivatives(rig_fit):
    rig, surf, q, f = rig_fit
    m = f._slack_model()
    rng = np.random.default_rng(2)
    theta = rng.uniform(-0.05, 0.05, m.n)
    vid = rng.choice(surf.n_vertices, 300, replace=False)
    f._theta = theta
    try:
        frames = f._posed(q, 1.0)[0]
        v0 = f._vertices(q, 1.0)[vid]
        for axis in range(3):
            grad = np.zeros((len(vid), 3))
            grad[:, axis] = 1.0
            Js = m.columns(frames, vid, f._vlink[vid], grad)
            for p in range(m.n):
                t = theta.copy()
                t[p] += 1e-6
                f._theta = t
                fd = (f._vertices(q, 1.0)[vid, axis] - v0[:, axis]) / 1e-6
                f._theta = theta
                assert np.abs(fd - Js[:, p]).max() < 1e-4, (m.names[p], axis)
    finally:
        f._theta = None


def _finger_median(rig, p, q):
    return float(np.median(np.abs(p - q)[rig.dof_link != 0]))


def test_slack_takes_out_the_proportions_bias():
    subject = S.random_subject(30_002, forearm=False)
    rig = load_rig(hand_length_mm=S.matching_hand_length(subject))
    surf = build_surface(rig)
    q = make_pose(subject.rig, "natural", 1, 3, build_surface(subject.rig))
    masks = S.subject_masks(subject, q, CAMS)
    hull = carve(masks, CAMS, level=7)
    kw = dict(surface=surf, masks=masks, cameras=CAMS, init=q)
    rigid = fit(hull, rig, slack=False, **kw)
    slack = fit(hull, rig, **kw)
    e0, e1 = _finger_median(rig, rigid.pose, q), _finger_median(rig, slack.pose, q)
    assert e1 < 0.7 * e0, (e0, e1)


def test_slack_keeps_the_rigs_own_hand(rig_fit):
    rig, surf, q, _ = rig_fit
    masks = simulate(rig, q, CAMS, surf)
    hull = carve(masks, CAMS, level=7)
    rng = np.random.default_rng(5)
    start = rig.clamp(q + np.where(rig.dof_link != 0, rng.normal(0.0, 3.0, rig.n_dofs), 0.0))
    kw = dict(surface=surf, masks=masks, cameras=CAMS, init=start)
    e0 = _finger_median(rig, fit(hull, rig, slack=False, **kw).pose, q)
    e1 = _finger_median(rig, fit(hull, rig, **kw).pose, q)
    assert e1 < e0 + 0.2, (e0, e1)


def test_an_organic_hand_from_rest_ends_with_its_slack_converged():
    """Training seed 5, organic pose 4 (natural, with its forearm; the bench's subject rows, 8
    cameras 640x480, level 8, 1 px outline noise), the default rig at its hand length from rest:
    the widening uses the whole budget, and the slack stage used to get what was left of it (the
    stage's 6 iterations from a rigid fit far from the slack's optimum). Measured: mean finger
    error 4.74 deg before, 3.41 with the stage's iterations kept and 12 of them after a search
    (a tracking start, 3 deg off the truth: 4.64)."""
    from engine.bench import subjects as B
    from engine.capture.border import resolve_forearm

    seed, j = 5, 4
    cams = make_layout("sphere", 8, 500.0, 640, 480)
    cls, index = B.pose_plan(21)[j]
    subject, q, _, masks, hull = B.pose_scene("organic", seed, j, cls, index, cams)
    rig = B.MODELS["default"](subject, resolve_forearm("auto", masks))
    assert rig.n_dofs > 31  # the forearm is in view
    surf = build_surface(rig)
    res = fit(hull, rig, surface=surf, masks=masks, cameras=cams)
    assert res.widened and res.slack is not None
    fingers = (rig.dof_link != 0) & rig.hand_dofs
    err = np.abs(res.pose[: len(q)] - q)[fingers[: len(q)]]
    assert err.mean() < 4.0 and np.median(err) < 1.7, (err.mean(), np.median(err))
