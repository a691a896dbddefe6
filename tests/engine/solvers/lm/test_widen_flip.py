"""The widened search's flip search (engine/solvers/lm/widen.py, step 0d; issue 12, section 3: a
fit from rest finds the pose or says that it did not), on a pose of the subject rows as ``bench
accuracy --subjects rig --forearm auto --inits rest --seed 11`` fits it: 8 cameras 640x480, level
8, 1 px of outline noise, the rig's own hand.

Pose 15 of that run (training seed 11, a natural pose; never the held-out seed): the normal path
ends with the hand turned over about an oblique axis (87 deg off, finger mean error 17 deg, no
candidate of the normal search within 46 deg of the truth), and before the flip search the fit was
returned so (22.7 deg, flagged lost); with it, 2.3 deg and not lost."""

import numpy as np
import pytest

from engine.bench import subjects as B
from engine.cameras.camera import make_layout
from engine.model.kinematics import forward_nb
from engine.model.rotations import angle_between_deg
from engine.model.surface import build_surface
from engine.solvers import make_fit, run_to_end

CAMS = make_layout("sphere", 8, 500.0, 640, 480)


@pytest.fixture(scope="module")
def rig_11_15():
    cls, index = B.pose_plan(16)[15]
    subject, q, wrist, masks, hull = B.pose_scene("rig", 11, 15, cls, index, CAMS)
    rig = B._default_model(subject, False)  # the rig's hand has no forearm: auto leaves it off
    f = make_fit(hull, rig, surface=build_surface(rig), masks=masks, cameras=CAMS)
    res = run_to_end(f)
    return rig, q, f, res


def test_a_fist_turned_over_about_an_oblique_axis_is_found(rig_11_15):
    rig, q, f, res = rig_11_15
    finger = [k for k in range(rig.n_dofs) if rig.dof_link[k] != 0]
    used, cost0, q0 = f._widen_from
    R_true = forward_nb(rig, q, f.base)[0, :3, :3]
    assert angle_between_deg(R_true, forward_nb(rig, q0, f.base)[0, :3, :3]) > 60.0  # turned over
    assert np.abs(q0[finger] - q[finger]).mean() > 10.0  # the normal path's fit was wrong
    err = np.abs(res.pose[finger] - q[finger]).mean()
    assert err < 5.0, err  # 22.7 deg before the flip search
    assert angle_between_deg(R_true, forward_nb(rig, res.pose, f.base)[0, :3, :3]) < 15.0
    assert res.cost < cost0
    assert not res.lost


def test_the_second_try_is_refined_when_the_first_leaves_the_fit_lost():
    """Training seed 5, the organic hand without its arm (``organic_cut``), pose 15: turned over
    169 deg by the normal path; the flip search's best try by the coarse objective is 119 deg off
    and its second 18 deg. With only the first refined (FLIP_REFINE = 1) the fit came out 20.0 deg
    off and lost; with the second refined too, 5.2 deg and not lost."""
    cls, index = B.pose_plan(16)[15]
    subject, q, wrist, masks, hull = B.pose_scene("organic_cut", 5, 15, cls, index, CAMS)
    rig = B._default_model(subject, False)
    res = run_to_end(make_fit(hull, rig, surface=build_surface(rig), masks=masks, cameras=CAMS))
    finger = [k for k in range(rig.n_dofs) if rig.dof_link[k] != 0]
    err = np.abs(res.pose[finger] - q[finger]).mean()
    assert res.widened and err < 8.0 and not res.lost, (err, res.lost_reason)
