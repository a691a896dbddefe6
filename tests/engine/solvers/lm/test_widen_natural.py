"""The widened search on a natural pose of a generated hand with its forearm (issue 12, section 3:
a fit from rest finds the pose or says that it did not), as ``bench accuracy --subjects organic
--classes natural --inits rest --forearm auto --seed 7`` fits it: 8 cameras 640x480, level 8,
1 px of outline noise, the default rig at the subject's hand length with its forearm.

Pose 20 of that run (training seed 7; never the held-out one): the normal path ends with the hand
turned over and the fingers wrong (finger mean error 27 deg, looks lost); the widening's first
attempt turns it back (18 deg, no longer looking lost) and its fingers' joint hypotheses, placed
on that turned fit rather than on the normal path's, find the fingers (3.5 deg). Placed on the
normal path's fit they ended at 26-30 deg, and the fit was returned wrong and unflagged.
"""

import numpy as np
import pytest

from engine.bench import subjects as B
from engine.cameras.camera import make_layout
from engine.model.surface import build_surface
from engine.solvers import make_fit, run_to_end

CAMS = make_layout("sphere", 8, 500.0, 640, 480)


def bench_scene(kind, seed, j):
    """The subject, true pose, masks and hull of natural pose ``j`` of the subject rows."""
    cls, index = B.pose_plan(j + 1, ("natural",))[j]
    subject, q, wrist, masks, hull = B.pose_scene(kind, seed, j, cls, index, CAMS)
    return subject, q, masks, hull


@pytest.fixture(scope="module")
def organic_20():
    subject, q, masks, hull = bench_scene("organic", 7, 20)
    rig = B._default_model(subject, True)  # --forearm auto turns it on for these masks
    surf = build_surface(rig)
    f = make_fit(hull, rig, surface=surf, masks=masks, cameras=CAMS)
    res = run_to_end(f)
    finger = [k for k in range(31) if rig.dof_link[k] != 0]
    return rig, q, f, res, finger, masks, hull


def test_a_hand_turned_over_with_its_fingers_wrong_is_found_by_the_widened_search(organic_20):
    rig, q, f, res, finger, _, _ = organic_20
    assert rig.n_dofs > 31  # the forearm's rig, as the bench's auto mode chose
    used, cost0, q0 = f._widen_from
    start_err = np.abs(q0[finger] - q[finger]).mean()
    err = np.abs(res.pose[finger] - q[finger]).mean()
    assert res.widened and start_err > 15.0, start_err  # the normal path's fit was wrong
    assert err < 6.0, err  # measured 3.5; 17.9 with the hypotheses on the normal path's fit
    assert res.cost < cost0
    assert not res.lost, res.lost_reason


def test_the_joint_hypotheses_start_from_the_best_fit_so_far(organic_20, monkeypatch):
    """The attempts after the turn place their hypotheses on the best fit the widening has, not on
    the normal path's end."""
    rig, q, f, res, finger, masks, hull = organic_20
    seen = []
    fit = make_fit(hull, rig, surface=f.surface, masks=masks, cameras=CAMS)
    hand_starts = type(fit)._hand_starts

    def spy(self, q_at, stage, s):
        seen.append((q_at.copy(), self._widen_best[1].copy(), self._widen_from[2].copy()))
        return hand_starts(self, q_at, stage, s)

    monkeypatch.setattr(type(fit), "_hand_starts", spy)
    run_to_end(fit)
    assert len(seen) == 1
    q_at, best, normal = seen[0]
    np.testing.assert_array_equal(q_at, best)
    assert np.abs(q_at - normal).max() > 1.0  # here the turn had found a better fit
