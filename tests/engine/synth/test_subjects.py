"""Generated subjects (engine/synth/subjects.py): hands that are not the rig, drawn in documented ranges."""

import numpy as np
import pytest

from engine.cameras.camera import make_layout
from engine.errors import HandHullError
from engine.model.kinematics import forward_nb
from engine.model.rig import load_rig
from engine.model.surface import build_surface, posed_keypoints
from engine.synth import subjects as S
from engine.synth.raster import simulate

CAMS = make_layout("sphere", 6, 500, 160, 120)


def _pose(rig):
    q = rig.zero_pose()
    q[rig.dof_index("index.mp.flex")] = 50.0
    q[rig.dof_index("middle.pip.flex")] = 60.0
    q[3:6] = (20.0, -10.0, 30.0)
    return q


def _iou(a, b):
    a, b = np.asarray(a) > 0, np.asarray(b) > 0
    return (a & b).sum() / max(1, (a | b).sum())


def test_random_subjects_stay_in_their_documented_ranges():
    ref = load_rig()
    lengths = []
    for seed in range(12):
        s = S.random_subject(seed, forearm=False)
        assert s.rig.dof_names == ref.dof_names  # same DOF layout: the rig's poses apply
        L = s.rig.hand_length_mm
        assert S.HAND_LENGTH_RANGE_MM[0] <= L <= S.HAND_LENGTH_RANGE_MM[1]
        lengths.append(L)
        scale = L / ref.hand_length_mm
        for i, n in enumerate(s.rig.link_names):
            if n.split(".")[0] in S.DIGITS:
                f = s.rig.lengths[i] / (ref.lengths[i] * scale)
                assert S.SEGMENT_SCALE_RANGE[0] - 1e-9 <= f <= S.SEGMENT_SCALE_RANGE[1] + 1e-9
                g = s.rig.radius[i] / (ref.radius[i] * scale)
                lo, hi = S.THICKNESS_SCALE_RANGE
                assert np.all((g >= lo * 0.97 - 1e-9) & (g <= hi * 1.03 + 1e-9))
        assert S.PALM_WIDTH_RANGE[0] <= s.palm_width <= S.PALM_WIDTH_RANGE[1]
    assert np.ptp(lengths) > 20.0  # the seeds really spread over the range
    a, b = S.random_subject(4), S.random_subject(4)
    assert np.array_equal(a.rig.lengths, b.rig.lengths) and a.segment_scale == b.segment_scale


def test_a_plain_subject_is_the_rig():
    """No factors, no forearm, capsules: the subject's masks are the simulator's, pixel for pixel."""
    s = S.make_subject(forearm=False)
    rig = load_rig()
    q = _pose(rig)
    assert all(np.array_equal(a, b) for a, b in zip(S.subject_masks(s, q, CAMS), simulate(rig, q, CAMS)))
    assert S.matching_hand_length(s) == pytest.approx(rig.hand_length_mm, rel=1e-12)


def test_proportions_change_the_silhouette_and_the_keypoints():
    s = S.random_subject(1, forearm=False)
    rig = load_rig(hand_length_mm=S.matching_hand_length(s))
    q = _pose(rig)
    assert S.measured_hand_length(rig) == pytest.approx(s.hand_length_mm, abs=1e-6)
    kp_s = S.subject_keypoints(s, q)
    kp_r = posed_keypoints(build_surface(rig), forward_nb(rig, q))
    assert np.array_equal(kp_s, posed_keypoints(build_surface(s.rig), forward_nb(s.rig, q)))
    err = np.linalg.norm(kp_s - kp_r, axis=1)
    assert err[0] == pytest.approx(0.0, abs=1e-9) and 1.0 < err.max() < 25.0  # same wrist, other fingers
    ious = [_iou(a, b) for a, b in zip(S.subject_masks(s, q, CAMS), simulate(rig, q, CAMS))]
    assert 0.6 < min(ious) and max(ious) < 0.99


def test_the_forearm_leaves_the_picture_and_follows_the_wrist():
    s = S.random_subject(2, forearm=True)
    q = _pose(s.rig)
    masks = S.subject_masks(s, q, CAMS)
    hand_only = S.subject_masks(S.random_subject(2, forearm=False), q, CAMS)
    border = [bool(m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any()) for m in masks]
    assert sum(border) >= len(CAMS) // 2  # the arm runs out of every view not looking along it
    assert not any(m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any() for m in hand_only)
    for m, h in zip(masks, hand_only):
        assert ((m > 0) | (h == 0)).all()  # the arm only adds pixels
    bent = S.subject_masks(s, q, CAMS, wrist_deg=(40.0, 15.0))
    assert min(_iou(a, b) for a, b in zip(masks, bent)) < 0.9  # the wrist turns the arm, not the hand
    with pytest.raises(HandHullError, match="wrist angles"):
        S.subject_masks(s, q, CAMS, wrist_deg=(120.0, 0.0))


def test_forearms_differ_in_their_documented_ranges_and_meet_the_hand():
    """The arm's start and radii are drawn per subject (module doc) from a stream of their own (the
    hand is the same with or without it), and its round end reaches into the carpus's: the
    wrist's outline is continuous, as a real wrist's is (no gap between hand and arm)."""
    starts, wrist, far = [], [], []
    for seed in range(40):
        a, b = S.random_subject(seed, forearm=True), S.random_subject(seed, forearm=False)
        assert np.array_equal(a.rig.lengths, b.rig.lengths) and np.array_equal(a.rig.radius, b.rig.radius)
        starts.append(a.arm_start_mm)
        wrist += list(a.arm_wrist_scale)
        far += list(a.arm_far_scale)
        q = a.rig.zero_pose()
        v, _ = S.subject_mesh(a, q)
        s = build_surface(a.rig)
        n = s.n_vertices
        scale = a.rig.hand_length_mm / 189.0
        # at rest the hand runs along +Y from the crease at its root: the arm's nearest point
        np.testing.assert_allclose(v[n:, 1].max(), -a.arm_start_mm * scale, atol=1e-9)
        assert v[n:, 1].max() > v[:n, 1].min()  # it overlaps the carpus's round end
    lo, hi = S.FOREARM_START_RANGE_MM
    assert lo <= min(starts) < lo + 2 and hi - 2 < max(starts) <= hi
    for vals, (lo, hi) in ((wrist, S.FOREARM_WRIST_SCALE_RANGE), (far, S.FOREARM_FAR_SCALE_RANGE)):
        assert lo <= min(vals) < lo + 0.03 and hi - 0.03 < max(vals) <= hi
    with pytest.raises(HandHullError, match="arm_start_mm"):
        S.make_subject(arm_start_mm=50.0)
    with pytest.raises(HandHullError, match="arm_far_scale"):
        S.make_subject(arm_far_scale=(1.0, 3.0))


def test_the_organic_surface_is_closed_and_outward_and_not_the_rig():
    s = S.random_subject(5, forearm=False)
    o = S.random_subject(5, forearm=False, organic=True)
    q = _pose(s.rig)
    verts, faces = S.subject_mesh(o, q)
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts == 2).all()  # closed and manifold
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    assert volume > 0  # outward
    ious = [_iou(x, y) for x, y in zip(S.subject_masks(o, q, CAMS), S.subject_masks(s, q, CAMS))]
    assert 0.75 < min(ious) and max(ious) < 0.97  # the same hand in flesh, not the capsules


def test_bad_factors_are_refused():
    with pytest.raises(HandHullError, match="unknown link 'pinky"):
        S.make_subject(segment_scale={"pinky.prox": 1.1})
    with pytest.raises(HandHullError, match="factor from 0.5 to 2"):
        S.make_subject(thickness_scale={"index.prox": float("nan")})
    with pytest.raises(HandHullError, match="palm_width"):
        S.make_subject(palm_width=5.0)


def test_boundary_noise_moves_only_the_outline():
    s = S.make_subject(forearm=False)
    q = _pose(s.rig)
    clean = S.subject_masks(s, q, CAMS)
    noisy = S.subject_masks(s, q, CAMS, noise_px=1, rng=np.random.default_rng(3))
    import cv2

    k = np.ones((5, 5), np.uint8)
    for c, n in zip(clean, noisy):
        c8 = (c > 0).astype(np.uint8)
        band = cv2.dilate(c8, k) - cv2.erode(c8, k)
        changed = (c > 0) != (n > 0)
        assert changed.any() and not (changed & (band == 0)).any()  # within 2 px of the outline
