"""The LM fit's own lost rule and the widened search (engine/solvers/lm/lost.py, widen.py): a lost
fit is flagged, never silent; good fits, of the rig's hand and of a generated one, are not; the
relaxed half-fist of issue 12 is found from rest; the widening keeps to its budget."""

import numpy as np
import pytest

from engine.bench.accuracy import tracking_init
from engine.cameras.camera import DEFAULT_TARGET_MM, make_layout
from engine.model.kinematics import forward_nb
from engine.model.rig import load_rig
from engine.model.surface import build_surface, posed_vertices
from engine.solvers import fit, make_fit, run_to_end
from engine.solvers.lm import config, slack
from engine.solvers.lm.lost import verdict
from engine.synth import subjects
from engine.synth.poses import make_pose
from engine.synth.raster import simulate
from engine.voxels.carve import carve

RIG = load_rig()
SURF = build_surface(RIG)
CAMS = make_layout("sphere", 8, 500.0, 640, 480)
FINGER = RIG.dof_link != 0

#: Issue 12's relaxed half-fist (deg), centred on the cameras' target.
HALF_FIST = {
    "index.mp.flex": 40,
    "index.pip.flex": 35,
    "middle.mp.flex": 60,
    "middle.pip.flex": 70,
    "middle.dip.flex": 40,
    "ring.mp.flex": 75,
    "ring.pip.flex": 80,
    "ring.dip.flex": 50,
    "little.mp.flex": 70,
    "little.pip.flex": 85,
    "little.dip.flex": 55,
    "thumb.cm.abd": 30,
    "thumb.mp.flex": 25,
    "global.rz": 20,
    "global.rx": -15,
}


def half_fist(rig=RIG, surf=SURF):
    q = rig.pose_vector(HALF_FIST)
    centre = posed_vertices(surf, forward_nb(rig, q)).mean(axis=0)
    for i, axis in enumerate("xyz"):
        q[rig.dof_index(f"global.t{axis}")] = DEFAULT_TARGET_MM[i] - centre[i]
    return q


@pytest.fixture(scope="module")
def fist_scene():
    q = half_fist()
    masks = simulate(RIG, q, CAMS, SURF)
    return q, masks, carve(masks, CAMS, level=8)


def test_the_half_fist_from_rest_is_found_by_the_widened_search(fist_scene):
    q, masks, hull = fist_scene
    res = fit(hull, RIG, surface=SURF, masks=masks, cameras=CAMS)
    # the normal search ends tangled (finger median 8.4 deg: lost); the fingers' joint hypotheses
    # of the widened search find all but the ring, hidden in the fist (its DIP at 90 for 50, its MP
    # abduction 20 and PIP 13 deg off: objective 708, below the final gate), and the polish, the
    # finger search once more with the other digits right, finds the ring too (objective 170, the
    # truth's own; measured: finger median 0.16, max 1.3 deg)
    assert res.widened and not res.lost and res.lost_reason == ""
    err = np.abs(res.pose - q)
    assert np.median(err[FINGER]) < 1.0, err
    assert err[FINGER].max() < 3.0, err


def test_a_fit_started_wrong_without_the_search_is_flagged(fist_scene):
    q, masks, hull = fist_scene
    start = RIG.zero_pose()
    start[~FINGER] = q[~FINGER]  # the right place and orientation, the fingers flat
    res = fit(hull, RIG, init=start, surface=SURF, masks=masks, cameras=CAMS, search="never", max_iter=30)
    assert res.lost and not res.widened
    assert "% of the hand more than" in res.lost_reason or "% of the outline" in res.lost_reason
    line = res.warning()
    assert line.startswith("warning: the fit looks lost (") and "\n" not in line
    assert res.warning(frame=7).startswith("warning: frame 7: the fit looks lost (")


def test_masks_of_another_pose_are_flagged():
    q = make_pose(RIG, "open", 0, surface=SURF)
    other = make_pose(RIG, "point", 0, surface=SURF)
    other[~FINGER] = q[~FINGER]
    masks = simulate(RIG, other, CAMS, SURF)
    hull = carve(masks, CAMS, level=7)
    res = fit(hull, RIG, init=q, surface=SURF, masks=masks, cameras=CAMS, max_iter=40)
    assert res.lost, res.lost_reason
    good = fit(hull, RIG, init=other, surface=SURF, masks=masks, cameras=CAMS, max_iter=40)
    assert not good.lost and good.warning() == ""


@pytest.mark.parametrize("cls,index", [("open", 1), ("pinch", 0), ("fist", 2)])
def test_good_fits_from_rest_are_not_flagged(cls, index):
    q = make_pose(RIG, cls, index, surface=SURF)
    masks = simulate(RIG, q, CAMS, SURF)
    res = fit(carve(masks, CAMS, level=7), RIG, surface=SURF, masks=masks, cameras=CAMS)
    assert np.median(np.abs(res.pose - q)[FINGER]) < 2.0
    assert not res.lost and not res.widened


@pytest.mark.parametrize(
    "organic,forearm,arm_rig", [(False, False, False), (True, True, False), (True, True, True)]
)
def test_a_generated_hand_with_mask_noise_is_not_flagged(organic, forearm, arm_rig):
    # another person's proportions (and an organic surface and a forearm, fitted with the rig's
    # forearm or without it): the default rig with the right hand length fits it a millimetre or
    # two off everywhere, which is not lost
    sub = subjects.random_subject(4, organic=organic, forearm=forearm)
    q = make_pose(sub.rig, "open", 3, seed=4)
    masks = subjects.subject_masks(sub, q, CAMS, wrist_deg=(15.0, -5.0), noise_px=1)
    rig = load_rig(hand_length_mm=subjects.matching_hand_length(sub), forearm=arm_rig)
    surf = build_surface(rig)
    if arm_rig:
        q = np.concatenate([q, [-15.0, -5.0]])  # the rig's wrist.flex is the subject's flexion negated
    start = tracking_init(rig, q, np.random.default_rng(3), surf)
    res = fit(carve(masks, CAMS, level=8), rig, init=start, surface=surf, masks=masks, cameras=CAMS)
    fingers = (rig.dof_link != 0) & rig.hand_dofs
    assert np.mean(np.abs(res.pose - q)[fingers]) < 8.0
    assert not res.lost, res.lost_reason


def test_the_widening_keeps_to_its_budget_and_never_returns_worse(fist_scene, monkeypatch):
    # the search cut to its first candidate (every coarse objective passes the gate): the fit
    # ends lost after a short normal path, and the widening gets WIDEN_FACTOR times that at most,
    # plus the flip search's screening when it ran (its step 0d: 2 x 64 x 2 + 3 x 8 iterations)
    q, masks, hull = fist_scene
    monkeypatch.setattr(config, "SEARCH_GATE", 1e9)
    job = make_fit(hull, RIG, surface=SURF, masks=masks, cameras=CAMS)
    res = run_to_end(job)
    used, cost, _ = job._widen_from
    assert res.widened
    flip = 2 * config.FLIP_SCORED * config.FLIP_GLOBAL_ITERS + config.FLIP_TRY * config.SEARCH_ALL_ITERS
    assert job._widen_extra in (0, flip)
    budget = max(config.WIDEN_MIN_ITERS, config.WIDEN_FACTOR * used) + job._widen_extra
    assert used < res.iterations <= used + budget + slack.SLACK_ITERS_REST  # then the slack's stage
    assert res.cost <= cost
    cut = run_to_end(make_fit(hull, RIG, surface=SURF, masks=masks, cameras=CAMS, max_iter=used + 20))
    # cut short: the best finished fit, its slack stage on top of the cap
    assert cut.iterations <= used + 20 + slack.SLACK_ITERS_REST and cut.cost <= cost


def test_a_widening_cut_by_max_iter_still_ends_with_the_whole_slack_stage(fist_scene, monkeypatch):
    # the widening runs until max_iter - 1; the slack stage's iterations come on top of it, so a
    # fit whose widening used its whole budget still gets its slack (before: 1 of its 6
    # iterations, the stage never finished, and the result was the rigid fit with no slack)
    q, masks, hull = fist_scene
    monkeypatch.setattr(config, "SEARCH_GATE", 1e9)
    job = make_fit(hull, RIG, surface=SURF, masks=masks, cameras=CAMS, max_iter=1500)
    while not job.widened:  # to the widening's start: how long the normal path took
        assert job.step()
    used = job._widen_from[0]
    cap = used + 40
    job = make_fit(hull, RIG, surface=SURF, masks=masks, cameras=CAMS, max_iter=cap)
    start = None  # the iteration the slack stage started at
    while job.step():
        if start is None and job._theta is not None:
            start = job.iteration
    res = job.result()
    assert res.widened and cap - 1 <= res.iterations <= cap + slack.SLACK_ITERS_REST
    assert res.slack is not None  # the slack stage finished (its factors are the result's)
    assert start is not None and start <= cap, (start, cap)
    assert res.cost <= job._widen_from[1]


def test_tangled_fingers_that_explain_the_silhouettes_are_flagged(fist_scene):
    """A tangle the outline rules cannot see (fingers through each other, or the ring finger
    straight beside a curled middle finger) is lost by the fingers' own anatomy."""
    from engine.solvers.lm.lost import lost_measures, verdict

    q, masks, hull = fist_scene
    f = make_fit(hull, RIG, init=q, surface=SURF, masks=masks, cameras=CAMS)
    truth = lost_measures(f, q)
    assert truth["overlap_mm"] < config.CONTACT_FREE_MM and truth["coupling_deg"] < 0
    assert verdict(truth) == ""
    through = q.copy()
    for name, v in (
        ("middle.mp.flex", 40),
        ("middle.mp.abd", -10),
        ("ring.mp.flex", 40),
        ("ring.mp.abd", 20),
    ):
        through[RIG.dof_index(name)] = v
    m = lost_measures(f, through)
    assert m["overlap_mm"] > config.LOST_CONTACT_MM and set(m["overlap"]) <= {
        f"{d}.{p}" for d in ("middle", "ring") for p in ("prox", "mid", "dist")
    }
    assert "overlap" in verdict(m)
    apart = q.copy()
    apart[RIG.dof_index("middle.mp.flex")] = 90
    apart[RIG.dof_index("ring.mp.flex")] = 20  # 70 deg apart: the juncturae tendinum forbid it
    m = lost_measures(f, apart)
    assert m["coupling_deg"] == pytest.approx(70 - config.COUPLING_FREE_DEG)
    assert "MP flexions 70 deg apart" in verdict(m)
    assert truth["abd_deg"] <= 0
    sideways = q.copy()
    sideways[RIG.dof_index("little.mp.abd")] = -40  # its limit, at 70 deg of MP flexion
    m = lost_measures(f, sideways)
    lim = -RIG.dof_min[RIG.dof_index("little.mp.abd")]
    allowed = lim - (lim - config.ABD_FLEXED_DEG) * 70 / config.ABD_LOCK_FLEX_DEG
    assert m["abd_digit"] == "little" and m["abd_deg"] == pytest.approx(40 - allowed)
    assert m["abd_deg"] > config.LOST_ABD_DEG and "little finger abducted" in verdict(m)


def test_the_priors_are_zero_on_natural_poses_and_push_a_tangle_apart(fist_scene):
    q, masks, hull = fist_scene
    f = make_fit(hull, RIG, init=q, surface=SURF, masks=masks, cameras=CAMS, coupling_weight=1.0, dip_prior=0)
    for i in range(20):  # natural poses (seed 0) of the rig's hand: no prior row is active
        r, _ = f._prior_terms(make_pose(RIG, "natural", i, 0, SURF))
        assert r.shape == (0,)
    bad = q.copy()
    bad[RIG.dof_index("ring.mp.abd")] = 20.0  # abducted to its limit at 75 deg of flexion
    r, J = f._prior_terms(bad)
    assert len(r) == 1 and r[0] > 0
    k_abd, k_flex = RIG.dof_index("ring.mp.abd"), RIG.dof_index("ring.mp.flex")
    # the step that lowers the prior moves the abduction back towards 0 and unflexes the MP
    assert J[0, k_abd] > 0 and J[0, k_flex] > 0
    off = make_fit(hull, RIG, init=q, surface=SURF, masks=masks, cameras=CAMS, dip_prior=0)
    assert off._prior_terms(bad)[0].shape == (0,)  # the coupling's default: off


def test_the_dip_prior_is_on_by_default_and_weighs_the_departure_from_two_thirds_of_the_pip(fist_scene):
    q, masks, hull = fist_scene
    f = make_fit(hull, RIG, init=q, surface=SURF, masks=masks, cameras=CAMS)
    assert f.dip_prior == config.W_DIP > 0
    r, J = f._prior_terms(q)
    w = np.sqrt(config.W_DIP)
    expect = [
        w * (q[RIG.dof_index(f"{d}.dip.flex")] - 2 / 3 * q[RIG.dof_index(f"{d}.pip.flex")])
        for d in ("index", "middle", "ring", "little")
    ]
    assert sorted(np.round(r, 9)) == sorted(np.round(expect, 9))
    assert np.allclose(np.abs(J).sum(axis=1), w * (1 + 2 / 3))


def test_a_dip_hidden_in_a_fist_follows_its_pip():
    """A natural grasp (seed 7, pose 17) whose ring DIP the silhouettes do not show: from rest
    the fit once left it about 30 deg straighter than the truth (mean finger error 3.4 deg), the
    DIP prior puts it back. The price, on a pose whose DIPs ignore the rule (the random class, a
    little DIP 71 deg off it) fitted from the truth: its worst DIP 2 deg nearer the rule (measured
    3.9 deg off with the prior, 1.8 without), the mean finger error 0.2 deg more."""
    q = make_pose(RIG, "natural", 17, 7, SURF)
    masks = simulate(RIG, q, CAMS, SURF)
    hull = carve(masks, CAMS, level=8)
    res = fit(hull, RIG, surface=SURF, masks=masks, cameras=CAMS)
    err = np.abs(res.pose - q)[FINGER]
    assert err.mean() < 1.5 and err.max() < 5.0 and not res.lost
    q = make_pose(RIG, "random", 3, 0, SURF)
    masks = simulate(RIG, q, CAMS, SURF)
    hull = carve(masks, CAMS, level=8)
    dip = [RIG.dof_index(f"{d}.dip.flex") for d in ("index", "middle", "ring", "little")]
    pip = [RIG.dof_index(f"{d}.pip.flex") for d in ("index", "middle", "ring", "little")]
    assert np.abs(q[dip] - 2 / 3 * q[pip]).max() > 20  # the rule is broken by the truth
    with_prior = fit(hull, RIG, init=q, surface=SURF, masks=masks, cameras=CAMS)
    without = fit(hull, RIG, init=q, surface=SURF, masks=masks, cameras=CAMS, dip_prior=0)
    e1, e0 = (np.abs(r.pose - q)[FINGER] for r in (with_prior, without))
    assert e1.mean() < e0.mean() + 0.3 and e1.max() < e0.max() + 2.5


def test_suspect_fingers_above_the_final_gate_get_the_widened_search(fist_scene, monkeypatch):
    """A tangle the lost rule lets pass (a finger abducted a little beyond what its flexion
    allows) is not flagged, but with the final objective above the final gate it is widened."""
    from engine.solvers.lm.lost import lost_measures, suspect, verdict

    q, masks, hull = fist_scene
    f = make_fit(hull, RIG, surface=SURF, masks=masks, cameras=CAMS)  # from rest: the gates are set
    assert suspect(lost_measures(f, q)) == ""
    bad = q.copy()
    bad[RIG.dof_index("middle.mp.abd")] = 20.0  # its limit, at 60 deg of MP flexion
    m = lost_measures(f, bad)
    assert config.SUSPECT_ABD_DEG < m["abd_deg"] < config.LOST_ABD_DEG and m["abd_digit"] == "middle"
    assert verdict(m) == "" and "abduction" in suspect(m)
    above, below = 1.01 * f._final_gate, 0.99 * f._final_gate
    assert f._looks_lost(above, bad, 1.0) and not f._looks_lost(below, bad, 1.0)
    # the truth's anatomy is not suspect: above the gate it is widened only when that objective is
    # concentrated on a few contour points (the truth's own is spread: test below)
    monkeypatch.setattr(config, "CONCENTRATED_RATIO", np.inf)
    assert f._looks_lost(above, bad, 1.0) and not f._looks_lost(above, q, 1.0)
    m["overlap_mm"], m["coupling_deg"], m["abd_deg"] = config.SUSPECT_CONTACT_MM + 0.1, 1.0, 0.0
    assert suspect(m) == "overlap, coupling"


def _cost_per_point(f, q):
    """The final objective per contour point of fit ``f``'s last stage at ``q``."""
    return f._normal_equations(np.asarray(q, np.float64), 1.0, f.stages[-1])[0] / f._n_final


def test_the_final_gate_follows_the_masks_noise_floor(fist_scene):
    """The noise floor estimated from the masks' outline roughness predicts what the truth leaves
    (exact masks and 1 px of outline noise), the polish's gate stands POLISH_MARGIN above it, and
    the truth is never widened."""
    from engine.solvers.lm.lost import outline_roughness

    q, masks, hull = fist_scene
    noisy = subjects.boundary_noise(masks, 1, np.random.default_rng(3))
    r0, r1 = outline_roughness(masks), outline_roughness(noisy)
    assert r0.max() < 0.05 and 0.4 < r1.min() and r1.max() < 0.8  # px
    for m in (masks, noisy):
        f = make_fit(carve(m, CAMS, level=8), RIG, surface=SURF, masks=m, cameras=CAMS)
        truth = _cost_per_point(f, q)
        assert abs(f.noise_floor - truth) < 0.1, (f.noise_floor, truth)
        gate = f._final_gate / f._n_final
        noise = f.noise_floor - config.FLOOR_EXACT
        assert gate == config.FINAL_GATE and noise >= 0.0
        assert f._polish_gate / f._n_final == pytest.approx(f.noise_floor + config.POLISH_MARGIN)
        # the truth is never widened (nor flagged); on exact masks it is under the gate too (with
        # noise it may be just above it, and then the fit only gets the second finger search)
        assert not f._looks_lost(truth * f._n_final, q, 1.0)
        assert truth < gate or m is noisy, (truth, gate)
    assert f.noise_floor > 2.5 * make_fit(hull, RIG, surface=SURF, masks=masks, cameras=CAMS).noise_floor


def _drive(gen):
    """Run a fit's generator (one LM iteration per ``next()``) to its end; returns its value."""
    while True:
        try:
            next(gen)
        except StopIteration as stop:
            return stop.value


def test_the_widening_turns_a_hand_fitted_upside_down_back_over(fist_scene):
    """The widened search's first attempt: a fit turned 180 deg about one of the hand's own axes
    comes back within a few degrees of the truth's orientation; the truth's own turns score far
    worse than the truth, so a right orientation costs that attempt its short coarse fits only."""
    from engine.model.rotations import angle_between_deg

    q, masks, hull = fist_scene
    f = make_fit(hull, RIG, surface=SURF, masks=masks, cameras=CAMS)
    stage = f._search_stage
    assert _drive(f._turn_search(q.copy(), stage, 1.0)) is None
    for axis in (0, 2):  # palm for back, fingers pointing the other way
        over = f._turned(q, axis)
        R0, R1 = (forward_nb(RIG, x)[0, :3, :3] for x in (q, over))
        assert angle_between_deg(R0, R1) > 170
        back = _drive(f._turn_search(over, stage, 1.0))
        assert back is not None
        assert angle_between_deg(R0, forward_nb(RIG, back)[0, :3, :3]) < 10


def test_a_widened_fit_left_with_suspect_anatomy_is_lost():
    # the anatomy that sent a fit to the widened search, still there in what the widening kept:
    # lost; the same measures on a fit that was not widened (below the final gate) are not
    m = {"far_outside": 0.0, "digit": "", "unexplained": 0.0, "overlap_mm": -1.0, "overlap": ("", "")}
    m |= {"coupling_deg": -30.0, "abd_deg": config.SUSPECT_ABD_DEG + 1.0, "abd_digit": "ring"}
    assert verdict(m, widened=True) and not verdict(m) and not verdict(m, widened=False)
    m["abd_deg"] = config.SUSPECT_ABD_DEG - 0.5
    assert not verdict(m, widened=True)
    m["coupling_deg"] = config.SUSPECT_COUPLING_DEG + 1.0
    assert verdict(m, widened=True) and not verdict(m)


def test_a_wrong_organic_fist_from_rest_is_flagged_lost():
    """Training seed 7, organic hand without its arm, pose 5 (a fist; the bench's subject rows:
    8 cameras 640x480, level 8, 1 px outline noise), the default rig at its hand length from rest:
    the widened search keeps a fit 15.2 deg off on average (median 6.7) with a finger abducted 8
    deg beyond what its flexion allows, below LOST_ABD_DEG: silent before, lost now."""
    from engine.bench import subjects as B
    from engine.capture.border import resolve_forearm

    seed, j = 7, 5
    cls, index = B.pose_plan(21)[j]
    subject, q, _, masks, hull = B.pose_scene("organic_cut", seed, j, cls, index, CAMS)
    rig = B.MODELS["default"](subject, resolve_forearm("auto", masks))
    surf = build_surface(rig)
    res = fit(hull, rig, surface=surf, masks=masks, cameras=CAMS)
    fingers = (rig.dof_link != 0) & rig.hand_dofs
    err = np.abs(res.pose[: len(q)] - q)[fingers[: len(q)]]
    if err.mean() > 10.0:  # a wrong fit is never silent
        assert res.lost and "after the widened search" in res.lost_reason, res.lost_reason
    else:  # the search found it (a change elsewhere): then it must not be flagged
        assert not res.lost, res.lost_reason
