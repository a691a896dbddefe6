"""The widened search's slides along the forearm (engine/solvers/lm/widen.py, step 0) on a fist
with its arm, as ``bench accuracy --subjects forearm --classes natural --inits rest --forearm auto
--seed 7`` fits it: 8 cameras 640x480, level 8, 1 px of outline noise, the default rig at the
subject's hand length with its forearm.

Pose 4 of that run (training seed 7; never the held-out one), a fist (MP about 80 deg, PIP about
97): the normal path ends with the orientation right (11 deg) but the hand 38 mm up the arm along
its own long axis, its fingers stretched into the fist's place (finger mean error 24.6 deg, flagged
lost; started from the truth the fit's objective is about half of that one's, so the search failed,
not the objective). Without the slides the widened search never got out of it in its budget; slid
45 mm towards the fingers along the fitted forearm's axis with the fingers curled, it is found.
"""

import math

import numpy as np
import pytest

from engine.bench import subjects as B
from engine.cameras.camera import make_layout
from engine.model.kinematics import forward_nb
from engine.model.surface import build_surface
from engine.solvers import make_fit, run_to_end

CAMS = make_layout("sphere", 8, 500.0, 640, 480)


def bench_scene(kind, seed, j):
    """The subject, true pose, wrist angles, masks and hull of natural pose ``j`` of the rows."""
    cls, index = B.pose_plan(j + 1, ("natural",))[j]
    subject, q, wrist, masks, hull = B.pose_scene(kind, seed, j, cls, index, CAMS)
    return subject, q, wrist, masks, hull


@pytest.fixture(scope="module")
def fist_4():
    subject, q, wrist, masks, hull = bench_scene("forearm", 7, 4)
    rig = B._default_model(subject, True)  # --forearm auto turns it on for these masks
    truth = B._starts(rig, q, subject, wrist, 7, 4)["truth"]
    f = make_fit(hull, rig, surface=build_surface(rig), masks=masks, cameras=CAMS)
    res = run_to_end(f)
    return rig, q, truth, f, res


def finger_error(rig, a, q):
    finger = [k for k in range(31) if rig.dof_link[k] != 0]
    return float(np.abs(a[finger] - q[finger]).mean())


def test_a_fist_found_up_its_arm_is_slid_down_to_the_hand(fist_4):
    rig, q, truth, f, res = fist_4
    assert rig.has_forearm
    used, cost0, q0 = f._widen_from
    ft, f0 = forward_nb(rig, truth, f.base), forward_nb(rig, q0, f.base)
    back = ft[0, :3, :3].T @ (f0[0, :3, 3] - ft[0, :3, 3])  # in the true hand's frame
    assert res.widened and finger_error(rig, q0, q) > 15.0  # the normal path's fit was wrong
    assert back[1] < -25.0, back  # ... with the hand up the arm (measured 38.5 mm)
    err = finger_error(rig, res.pose, q)
    assert err < 6.0, err  # measured 2.6; 24.6 before the slides
    fr = forward_nb(rig, res.pose, f.base)
    assert np.linalg.norm(fr[0, :3, 3] - ft[0, :3, 3]) < 8.0
    assert res.cost < cost0
    assert not res.lost, res.lost_reason


def test_the_slides_follow_the_fitted_forearm(fist_4):
    """The slide's axis is the fitted forearm's: along the hand's -Y with the wrist straight,
    turned by the wrist's flexion; none for a rig without a forearm."""
    rig, _, truth, f, _ = fist_4
    q = truth.copy()
    k = rig.dof_names.index("wrist.flex")
    q[k] = 0.0
    q[rig.dof_names.index("wrist.dev")] = 0.0
    a0 = f._arm_axis(q)
    R = forward_nb(rig, q, f.base)[0, :3, :3]
    assert math.degrees(math.acos(min(1.0, float(a0 @ -R[:, 1])))) < 3.0
    q[k] = 30.0
    a1 = f._arm_axis(q)
    assert abs(math.degrees(math.acos(min(1.0, float(a0 @ a1)))) - 30.0) < 1.0
    hand = B._default_model(B.make_subject_for("forearm", 7, 4), False)
    fit = type(f).__new__(type(f))
    fit.rig = hand
    assert fit._arm_axis(hand.zero_pose()) is None


def test_a_fist_turned_over_is_curled_at_the_orientation_the_finger_search_had():
    """Training seed 5, forearm natural pose 10, a fist (MP about 86 deg, PIP about 95): the normal
    path ends turned 66 deg off, and its right orientation, searched finger by finger, 33 deg
    wrong (one finger at a time cannot close a fist); the widening's curls at the other searched
    orientations close it there (measured 5.2 deg; before, the widening ended 127 deg off, 33.5
    deg wrong, flagged lost)."""
    from engine.model.rotations import angle_between_deg

    subject, q, wrist, masks, hull = bench_scene("forearm", 5, 10)
    rig = B._default_model(subject, True)
    truth = B._starts(rig, q, subject, wrist, 5, 10)["truth"]
    f = make_fit(hull, rig, surface=build_surface(rig), masks=masks, cameras=CAMS)
    res = run_to_end(f)
    ft = forward_nb(rig, truth, f.base)
    turned = angle_between_deg(forward_nb(rig, f._widen_from[2], f.base)[0, :3, :3], ft[0, :3, :3])
    assert res.widened and turned > 45.0, turned  # the normal path's fit was turned (66 deg)
    assert angle_between_deg(forward_nb(rig, res.pose, f.base)[0, :3, :3], ft[0, :3, :3]) < 10.0
    err = finger_error(rig, res.pose, q)
    assert err < 8.0, err
    assert not res.lost, res.lost_reason
