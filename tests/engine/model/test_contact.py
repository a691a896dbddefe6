"""The fingers' interpenetration (engine/model/contact.py): geometry, Jacobian, the fit's use."""

import numpy as np
import pytest

from engine.model.contact import FingerCapsules, _closest_points, penetration
from engine.model.kinematics import dof_axes_nb, forward_nb
from engine.model.rig import load_rig


@pytest.fixture(scope="module")
def rig():
    return load_rig()


def _pose(rig, **dofs):
    return rig.pose_vector({k.replace("__", "."): v for k, v in dofs.items()})


def test_closest_points_of_known_segments():
    p0 = np.array([[0.0, 0, 0], [0, 0, 0], [0, 0, 0]])
    p1 = np.array([[10.0, 0, 0], [10, 0, 0], [10, 0, 0]])
    # crossing above at x=4 (distance 3); parallel offset by 2 (overlapping range); beyond the end
    q0 = np.array([[4.0, -5, 3], [2, 2, 0], [13, 4, 0]])
    q1 = np.array([[4.0, 5, 3], [20, 2, 0], [13, 9, 0]])
    a, b = _closest_points(p0, p1, q0, q1)
    d = np.linalg.norm(a - b, axis=1)
    np.testing.assert_allclose(d, [3.0, 2.0, 5.0], atol=1e-12)
    np.testing.assert_allclose(a[0], [4, 0, 0], atol=1e-12)
    np.testing.assert_allclose(a[2], [10, 0, 0], atol=1e-12)
    np.testing.assert_allclose(b[2], [13, 4, 0], atol=1e-12)


def test_pairs_are_of_different_fingers_and_the_thumb_is_out(rig):
    fc = FingerCapsules(rig)
    names = [rig.link_names[i] for i in fc.links]
    assert len(names) == 12 and not any(n.startswith("thumb") or n.endswith(".meta") for n in names)
    assert (fc.digit[fc.pair_a] != fc.digit[fc.pair_b]).all()
    assert len(fc.pair_a) == 12 * 11 // 2 - 4 * 3  # all pairs but the 3 within each finger


def test_rest_hand_does_not_overlap_and_a_crossed_finger_does(rig):
    rest, _, _ = penetration(rig, rig.zero_pose())
    assert rest < 0.0
    # the ring finger swung to its radial limit while curled: it runs through the middle finger
    q = _pose(
        rig,
        middle__mp__flex=40,
        middle__pip__flex=70,
        middle__mp__abd=-10,
        ring__mp__flex=40,
        ring__mp__abd=20,
    )
    depth, a, b = penetration(rig, q)
    assert depth > 6.0 and {a.split(".")[0], b.split(".")[0]} == {"middle", "ring"}


def test_overlap_ignores_where_the_hand_is(rig):
    q = _pose(
        rig,
        middle__mp__flex=40,
        middle__pip__flex=70,
        middle__mp__abd=-10,
        ring__mp__flex=40,
        ring__mp__abd=20,
    )
    moved = q.copy()
    for name, v in (("global.tx", 40), ("global.ty", -25), ("global.rx", 70), ("global.rz", -130)):
        moved[rig.dof_index(name)] = v
    assert penetration(rig, moved)[0] == pytest.approx(penetration(rig, q)[0], abs=1e-9)


def test_rows_jacobian_matches_finite_differences(rig):
    fc = FingerCapsules(rig)
    q = _pose(
        rig, middle__mp__flex=55, middle__pip__flex=65, ring__mp__flex=25, ring__mp__abd=17, global__rx=30
    )

    def rows(q):
        F = forward_nb(rig, q)
        axes, pivots = dof_axes_nb(rig, q, F)
        return fc.rows(F, axes, pivots, 1.0, 3.0, rig.n_dofs + 1)

    r, J = rows(q)
    assert len(r) >= 1 and J.shape == (len(r), rig.n_dofs + 1)
    h = 1e-4
    for k in range(rig.n_dofs):
        up, down = q.copy(), q.copy()
        up[k] += h
        down[k] -= h
        np.testing.assert_allclose(J[:, k], (rows(up)[0] - rows(down)[0]) / (2 * h), atol=1e-6)
    assert not J[:, rig.n_dofs].any()  # a scale column gets nothing


def test_rows_vanish_within_the_free_margin(rig):
    fc = FingerCapsules(rig)
    q = rig.zero_pose()
    F = forward_nb(rig, q)
    axes, pivots = dof_axes_nb(rig, q, F)
    r, J = fc.rows(F, axes, pivots, 0.0, 5.0, rig.n_dofs)
    assert r.shape == (0,) and J.shape == (0, rig.n_dofs)
