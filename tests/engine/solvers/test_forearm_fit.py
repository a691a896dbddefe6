"""Fitting with the forearm: a generated subject (not the rig) whose bare forearm runs out of
8 small pictures (320 x 240, 1 px mask noise, level 7). The arm beyond the hull's cut gets no
rows, quality is the hand's, and from rest the forearm keeps the hand from sliding along the arm."""

import numpy as np
import pytest

from engine.cameras.camera import make_layout
from engine.model.kinematics import forward_nb
from engine.model.rig import load_rig
from engine.model.surface import build_surface, hand_vertices, posed_keypoints, posed_vertices
from engine.solvers import make_fit, run_to_end
from engine.solvers.base import ArmCut
from engine.synth.poses import make_pose
from engine.synth.subjects import matching_hand_length, random_subject, subject_keypoints, subject_masks
from engine.tracking.quality import fit_quality
from engine.voxels.carve import carve

SEED = 5
#: The subjects' wrist angles (their first is positive towards the back of the hand; the rig's
#: wrist.flex is its negative, tests/engine/model/test_forearm.py).
WRIST = (26.0, 13.0)


@pytest.fixture(scope="module")
def scene():
    cams = make_layout("sphere", 8, 500.0, 320, 240)
    sub = random_subject(SEED, forearm=True)
    q = make_pose(sub.rig, "fist", 0, seed=SEED)
    masks = subject_masks(sub, q, cams, WRIST, noise_px=1, rng=np.random.default_rng([SEED, 50, 0]))
    hull = carve(masks, cams, level=7)
    hl = matching_hand_length(sub)
    rigs = {fa: load_rig(hand_length_mm=hl, forearm=fa) for fa in (False, True)}
    truth = np.concatenate([q, [-WRIST[0], WRIST[1]]])
    return dict(cams=cams, sub=sub, q=q, truth=truth, masks=masks, hull=hull, rigs=rigs)


def _errors(scene, rig, pose):
    s = build_surface(rig)
    err = np.abs(pose[:31] - scene["q"])[rig.dof_link[:31] != 0]
    kp = posed_keypoints(s, forward_nb(rig, pose))
    return float(np.median(err)), float(
        np.linalg.norm(kp - subject_keypoints(scene["sub"], scene["q"]), axis=1).mean()
    )


def test_arm_beyond_the_hull_cut(scene):
    rig = scene["rigs"][True]
    s = build_surface(rig)
    frames = forward_nb(rig, scene["truth"])
    verts = posed_vertices(s, frames)
    beyond = ArmCut(rig, s, scene["hull"]).beyond(frames, verts)
    arm = ~hand_vertices(rig, s)
    assert not beyond[~arm].any()
    along = (verts - frames[-1, :3, 3]) @ frames[-1, :3, 1]
    # the hull reaches 56 mm along the arm here (the arm leaves a picture there): the far part of the
    # 416 mm arm is beyond the cut, the part at the wrist is not
    assert beyond[arm & (along > 100)].all() and not beyond[arm & (along < 40)].any()
    # a sleeve: the same hand without its forearm; the arm is beyond the cut from the wrist on
    bare = random_subject(SEED, forearm=False)
    hull = carve(subject_masks(bare, scene["q"], scene["cams"]), scene["cams"], level=7)
    beyond = ArmCut(rig, s, hull).beyond(frames, verts)
    assert beyond[arm & (along > 60)].all()
    assert (
        ArmCut(scene["rigs"][False], build_surface(scene["rigs"][False]), hull).beyond(frames, verts) is None
    )


def test_fit_from_rest_forearm_on_beats_off(scene):
    """Measured on this scene: off (today) median 14.2 deg, MPJPE 28.7 mm (the fist slid along the
    arm), on 3.8 deg, 4.0 mm, 0.5 % of the hand outside (two other noise draws: off 30.1 / 97.7 and
    17.1 / 31.9; on 15.7 / 28.8 and 3.2 / 3.8). Bounds: on within 6 deg / 8 mm (1.5-2 x), and better."""
    out = {}
    for fa, rig in scene["rigs"].items():
        res = run_to_end(make_fit(scene["hull"], rig, masks=scene["masks"], cameras=scene["cams"]))
        out[fa] = (*_errors(scene, rig, res.pose), res)
    med, mpjpe, res = out[True]
    assert med < 6.0 and mpjpe < 8.0
    assert mpjpe < out[False][1] and med < out[False][0]
    assert res.outside_fraction < 0.03  # the hand's vertices only: the arm leaves the pictures
    assert abs(res.pose[31] - scene["truth"][31]) < 10 and abs(res.pose[32] - scene["truth"][32]) < 10


def test_torque_counts_the_hand_only(scene):
    hand, arm = scene["rigs"][False], scene["rigs"][True]
    rh = run_to_end(make_fit(scene["hull"], hand, init=scene["truth"][:31], solver="torque", max_iter=40))
    ra = run_to_end(make_fit(scene["hull"], arm, init=scene["truth"], solver="torque", max_iter=40))
    # before any step both count the same hand vertices outside: the arm beyond the cut is not outside
    assert ra.history["outside"][0] == rh.history["outside"][0]
    assert ra.outside_fraction < 0.05
    assert np.abs(ra.pose[31:] - scene["truth"][31:]).max() < 10.0


def test_tracking_quality_is_the_hands(scene):
    from engine.tracking.sequence import SequenceJob

    rig = scene["rigs"][True]
    job = SequenceJob(rig, scene["cams"], lambda f: scene["masks"], [1, 2], level=7, init=scene["truth"])
    res = run_to_end(job)
    assert not res.lost.any()
    assert res.outside.max() < 0.03
    # the whole surface would look lost: the arm's far end lies outside the cut hull
    full = fit_quality(scene["hull"], build_surface(rig), forward_nb(rig, scene["truth"]))
    assert full[0] > 0.05


def test_residual_ids_name_the_surfaces_vertices_with_the_arm_cut(scene):
    """``residuals`` ids (the shape fit's finite differences match rows by them) name the surface's
    vertices and the contour points even when the arm beyond the hull's cut is left out of the
    kernel (its vertices were numbered within the kept ones: contour points decoded twice)."""
    from engine.solvers.lm.fit import LMFit

    rig = scene["rigs"][True]
    s = build_surface(rig)
    fit = LMFit(
        scene["hull"], rig, init=scene["truth"], surface=s, masks=scene["masks"], cameras=scene["cams"]
    )
    frames = forward_nb(rig, scene["truth"])
    verts = posed_vertices(s, frames)
    beyond = ArmCut(rig, s, scene["hull"]).beyond(frames, verts)
    assert beyond.any()  # the case in question
    r, kind, _, ids = fit.residuals(scene["truth"], 1.0, factor=1, jacobian=False)
    nv = s.n_vertices
    vertex = ids[:, 1] % nv
    assert not beyond[vertex].any()  # no row measures the arm beyond the cut
    for c, cam in enumerate(scene["cams"]):
        push = (ids[:, 0] == c) & (kind == 0)
        pull = (ids[:, 0] == c) & (kind == 1)
        assert ids[push, 1].max() < nv
        points = ids[pull, 1] // nv
        assert len(np.unique(points)) == pull.sum()  # one row per contour point
        # a push row's vertex projects outside the silhouette (or off the picture)
        uv = np.rint(cam.project(verts[ids[push, 1]])).astype(int)
        h, w = scene["masks"][c].shape
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        on = scene["masks"][c][uv[inside, 1], uv[inside, 0]] > 0
        assert on.mean() < 0.1, (c, on.mean())


def test_residual_ids_stay_with_their_row_set(scene):
    """The LM keeps two row sets and hands back the one holding the protected point's rows when
    they are asked for again; each set's vertex numbering travels with it: rows at the truth
    (protected), then at a pose whose arm is cut elsewhere, then at the truth again (the kept
    set) give the first call's ids."""
    from engine.solvers.lm.fit import LMFit

    rig = scene["rigs"][True]
    s = build_surface(rig)
    fit = LMFit(
        scene["hull"], rig, init=scene["truth"], surface=s, masks=scene["masks"], cameras=scene["cams"]
    )
    first = fit.residuals(scene["truth"], 1.0, factor=1, jacobian=False)
    fit._rows_protect = fit._rows_key  # as the LM does before a trial step: these rows are kept
    other = scene["truth"].copy()
    other[rig.dof_index("global.ty")] += 30.0  # the hand 30 mm up its arm: fewer arm vertices cut
    moved = fit.residuals(other, 1.0, factor=1, jacobian=False)
    assert not np.array_equal(moved[3], first[3])
    again = fit.residuals(scene["truth"], 1.0, factor=1, jacobian=False)
    assert fit._rows_key == fit._rows_protect  # the kept set, not a new evaluation
    for a, b in zip(first, again):
        if a is not None:
            assert np.array_equal(a, b)
