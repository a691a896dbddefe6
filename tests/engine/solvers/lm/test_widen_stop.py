"""When the widened search keeps a fit and when it stops (engine/solvers/lm/widen.py; issue 12,
section 3), on poses of the subject rows as ``bench accuracy --subjects forearm,organic --forearm
auto --inits rest --poses 21`` fits them (training seeds 5 and 7, never the held-out one): 8
cameras 640x480, level 8, 1 px of outline noise, the default rig at the subject's hand length with
its forearm. Ground truth: the subject's own pose.

- organic, seed 7, pose 1 (natural): the normal path ends tangled (the little finger abducted 14
  deg beyond what its flexion allows, finger mean 12.1 deg). The widening's first attempt finds a
  fit that no longer looks lost (9.7 deg) at an objective 0.6 % above it; keeping the lowest
  objective returned the tangle (10.3 deg after the slack, flagged lost) after the whole budget.
- forearm, seed 5, pose 8 (pinch): the normal path's fit is right (3.2 deg) but widened (its
  objective concentrated on a few contour points); no attempt beats it, and the widening ran to
  the 1,500-iteration cap, three of its attempts on orientations whose refinement ended at 4-8
  times its objective.
"""

import numpy as np
import pytest

from engine.bench import subjects as B
from engine.cameras.camera import make_layout
from engine.model.surface import build_surface
from engine.solvers import make_fit, run_to_end

CAMS = make_layout("sphere", 8, 500.0, 640, 480)
MAX_ITER = 1500  # the fit's default cap


def row_fit(kind, seed, j):
    """Pose ``j`` of the subject rows (the default pose mix), fitted from rest as the bench does:
    (the fit, its result, the finger DOFs' mean error against the truth, deg)."""
    cls, index = B.pose_plan(j + 1)[j]
    subject, q, _, masks, hull = B.pose_scene(kind, seed, j, cls, index, CAMS)
    rig = B._default_model(subject, True)  # --forearm auto turns it on for these masks
    f = make_fit(hull, rig, surface=build_surface(rig), masks=masks, cameras=CAMS, max_iter=MAX_ITER)
    res = run_to_end(f)
    finger = [k for k in range(31) if rig.dof_link[k] != 0]
    return f, res, float(np.abs(res.pose[finger] - q[finger]).mean())


@pytest.fixture(scope="module")
def organic_7_1():
    return row_fit("organic", 7, 1)


@pytest.fixture(scope="module")
def forearm_5_8():
    return row_fit("forearm", 5, 8)


def test_a_fit_that_no_longer_looks_lost_is_kept_over_a_tangle_a_shade_lower(organic_7_1):
    f, res, err = organic_7_1
    assert res.widened
    assert err < 9.0, err  # measured 7.8; 10.3 and flagged lost keeping the lowest objective
    assert not res.lost, res.lost_reason
    assert res.iterations < MAX_ITER  # it stopped once found (1,510 before)


def test_a_right_fit_that_was_widened_stops_before_the_cap(forearm_5_8):
    f, res, err = forearm_5_8
    assert res.widened and err < 4.0, err  # the normal path's fit, kept
    assert not res.lost, res.lost_reason
    assert res.iterations < MAX_ITER, res.iterations  # 1,156 (1,502 before: the cap)


def test_the_kept_attempt_is_the_lowest_or_one_not_lost_within_the_margin(forearm_5_8):
    f, _, _ = forearm_5_8
    from engine.solvers.lm import config as C

    q = f.pose

    def at(cost, lost):
        return (cost, q, 1.0, True, lost)

    m = 1.0 + C.ACCEPT_MARGIN
    assert f._takes(at(1.9, True), at(2.0, True))  # lower: kept, whatever it looks like
    assert f._takes(at(1.9, True), at(2.0, False))
    assert f._takes(at(2.0 * m * 0.999, False), at(2.0, True))  # no longer lost, a shade higher
    assert not f._takes(at(2.0 * m * 1.001, False), at(2.0, True))  # beyond the margin
    assert not f._takes(at(2.01, True), at(2.0, True))  # higher and still lost
    assert not f._takes(at(2.01, False), at(2.0, False))  # the best is not lost: the lowest wins
