"""The shape fit (engine.shape): the rig file round trip, the reshaped surface, a generated
subject's shape recovered from its calibration motion, the fitted rig tracking better than the
default one, and bad input refused."""

import tomllib

import numpy as np
import pytest

from engine.cameras.camera import make_layout
from engine.errors import HandHullError
from engine.model.rig import load_rig
from engine.model.surface import build_surface
from engine.shape import HandShape, fit_shape, reshaped_surface, write_rig
from engine.shape.model import rig_toml
from engine.synth.motion import calibration_motion
from engine.synth.subjects import matching_hand_length, random_subject, subject_masks


def _random_shape(seed=1, length=176.0):
    lo, hi = HandShape.bounds()
    return HandShape.from_vector(np.random.default_rng(seed).uniform(lo, hi), length)


def test_rig_file_round_trip(tmp_path):
    shape = _random_shape()
    path = write_rig(shape, tmp_path / "me.toml")
    for forearm in (False, True):
        a, b = shape.rig(forearm=forearm), load_rig(path, forearm=forearm)
        assert a.link_names == b.link_names and a.dof_names == b.dof_names
        for name in ("lengths", "radius", "span", "rest"):
            np.testing.assert_allclose(getattr(b, name), getattr(a, name), atol=1e-9, rtol=0)
    # the forearm stays optional: the hand alone by default, 33 DOFs on request
    assert load_rig(path).n_dofs == 31 and load_rig(path, forearm=True).n_dofs == 33
    assert load_rig(path).name == "me"
    # the factors are applied to the base file (not to its mm): the base's lengths times them
    base = load_rig(hand_length_mm=176.0)
    i = base.link_index("index.mid")
    assert b.lengths[i] == pytest.approx(base.lengths[i] * shape.length["index.mid"], abs=1e-9)
    # and the vector of a shape survives from_vector
    np.testing.assert_array_equal(HandShape.from_vector(shape.vector(), 176.0).vector(), shape.vector())


def test_a_links_own_thickness_multiplies_its_digits():
    shape = HandShape(176.0, thickness={"index": 1.1, "index.mid": 1.05, "palm": 0.9}, palm_width=1.05)
    shape.check()
    base, rig = load_rig(hand_length_mm=176.0), shape.rig()
    for link, g in (("index.mid", 1.1 * 1.05), ("index.prox", 1.1), ("middle.mid", 1.0)):
        i = base.link_index(link)
        np.testing.assert_allclose(rig.radius[i], base.radius[i] * g, rtol=1e-12)
    np.testing.assert_allclose(rig.radius[0], base.radius[0] * [1.05 * 0.9, 0.9], rtol=1e-12)
    # the vector carries every factor, the palm width where its name says
    names = HandShape.names()
    v = shape.vector()
    assert v[names.index("thickness.index.mid")] == 1.05 and v[names.index("palm_width")] == 1.05
    np.testing.assert_array_equal(HandShape.from_vector(v, 176.0).rig().radius, rig.radius)
    lo, hi = HandShape.bounds()
    assert lo[names.index("thickness.index.mid")] == 0.88 and hi[names.index("thickness.index")] == 1.2
    with pytest.raises(HandHullError, match="outside"):
        HandShape(176.0, thickness={"index.mid": 1.15}).check()


def test_writing_is_atomic_and_refuses_what_it_must(tmp_path):
    shape = _random_shape()
    p = write_rig(shape, tmp_path / "a.toml")
    before = p.read_text()
    with pytest.raises(HandHullError, match="exists"):
        write_rig(_random_shape(2), p)
    assert p.read_text() == before
    write_rig(_random_shape(2), p, overwrite=True)
    assert p.read_text() != before
    with pytest.raises(HandHullError, match=".toml"):
        write_rig(shape, tmp_path / "a.txt")
    with pytest.raises(HandHullError, match="not found"):
        write_rig(shape, tmp_path / "nowhere" / "a.toml")
    bad = HandShape(176.0, length={"index.mid": 1.5})
    with pytest.raises(HandHullError, match="outside"):
        write_rig(bad, tmp_path / "b.toml")
    with pytest.raises(HandHullError, match="unknown"):
        HandShape(176.0, thickness={"wrist": 1.0}).check()
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.toml"]  # no temporary left behind


def test_toml_writer_round_trips_every_value():
    data = {"rig": {"name": 'q"x', "hand_length_mm": 0.1 + 0.2}, "link": [{"a": [1, 2.5], "t": True}]}
    assert tomllib.loads(rig_toml(data, "a comment")) == data


def test_reshaped_surface_lies_on_the_new_capsules():
    ref = HandShape(176.0).rig(forearm=True)
    new = _random_shape(3).rig(forearm=True)
    s = reshaped_surface(ref, build_surface(ref), new)
    v, L = s.local, s.link
    rx, rz = new.radius[L].T
    a, b = new.span[L].T
    hand = ~new.arm[L]  # the forearm tapers and is not reshaped
    e = np.sqrt(
        (v[:, 0] / rx) ** 2
        + ((v[:, 1] - np.clip(v[:, 1], a, b)) / np.minimum(rx, rz)) ** 2
        + (v[:, 2] / rz) ** 2
    )
    np.testing.assert_allclose(e[hand], 1.0, atol=1e-12)
    assert s.n_vertices == build_surface(ref).n_vertices
    np.testing.assert_array_equal(s.keypoint_local, build_surface(new).keypoint_local)


def _calibration(subject, n, cams, seed=5):
    Q = calibration_motion(subject.rig, n)
    rng = np.random.default_rng(seed)
    return Q, [subject_masks(subject, q, cams, noise_px=1, rng=rng) for q in Q]


def _errors(subject, rig):
    """Per-link relative errors (%) of the lengths and radii of ``rig`` against the subject's."""
    t = subject.rig
    idx = [i for i, n in enumerate(t.link_names) if n != "hand"]
    return (
        100 * np.abs(rig.lengths[idx] / t.lengths[idx] - 1),
        100 * np.abs(rig.radius[idx] / t.radius[idx] - 1),
    )


@pytest.fixture(scope="module")
def recovered():
    """A generated capsule subject (a tuning seed, not the held-out ones), 8 cameras, 1 px noise,
    8 frames of the calibration motion, started from tracked poses (the truth moved by 3 deg per
    finger DOF)."""
    subject = random_subject(3, forearm=False, organic=False)
    cams = make_layout("sphere", 8, 500.0, 640, 480)
    Q, masks = _calibration(subject, 8, cams)
    rng = np.random.default_rng(9)
    starts = []
    for q in Q:
        s = q.copy()
        finger = subject.rig.dof_link != 0
        s[finger] += rng.normal(0.0, 3.0, finger.sum())
        starts.append(subject.rig.clamp(s))
    L = matching_hand_length(subject)
    return subject, fit_shape(masks, cams, hand_length_mm=L, poses=starts), load_rig(hand_length_mm=L)


def test_a_generated_subjects_shape_is_recovered(recovered):
    subject, res, default = recovered
    le0, th0 = _errors(subject, default)
    le, th = _errors(subject, res.rig)
    # What the shape fit reaches (README, "Your own hand"): thickness within the 10 % on
    # every link; segment lengths better than the default rig's but not all within the issue's
    # 3 %: the median within 3.5 % (2.8-3.5 % on the held-out subjects), the worst link 13-18 %.
    assert th.max() <= 10.0
    # thickness median 3.3 % against the default rig's 6.5 % (3.1 % or less on the tighter hull
    # before issue 15: the conservative hull is about half a pixel fatter in every view)
    assert np.median(th) < 0.55 * np.median(th0)
    assert np.sqrt(np.mean(le**2)) < np.sqrt(np.mean(le0**2))
    assert np.median(le) <= 3.5
    assert res.cost < res.cost_start and not any(res.lost)
    for v in res.shape.vector():
        assert 0.8 <= v <= 1.2


def test_bad_inputs_are_refused():
    cams = make_layout("sphere", 2, 500.0, 64, 48)
    empty = [np.zeros((48, 64), np.uint8)] * 2
    with pytest.raises(HandHullError, match="at least 3 frames"):
        fit_shape([empty, empty], cams, hand_length_mm=180.0)
    with pytest.raises(HandHullError, match="one mask per camera"):
        fit_shape([empty, empty, empty[:1]], cams, hand_length_mm=180.0)
    with pytest.raises(HandHullError, match="max_frames"):
        fit_shape([empty] * 3, cams, hand_length_mm=180.0, max_frames=2)
    with pytest.raises(HandHullError, match="no cameras"):
        fit_shape([empty] * 3, [], hand_length_mm=180.0)
    with pytest.raises(HandHullError, match="factors"):
        HandShape.from_vector(np.ones(3), 180.0)


def test_the_fitted_rig_tracks_the_subject_better_than_the_default(recovered):
    """What ``track --adapt-shape`` does after the calibration frames: the same tracking fits of
    new poses with the fitted rig and with the default rig at the right length, both rigid (the
    fit's shape slack off, engine/solvers/lm/slack.py: with it the default rig at the right length
    tracks these poses as well as the fitted one, 1.25 against 1.28 deg)."""
    from engine.bench.accuracy import tracking_init
    from engine.solvers import fit
    from engine.synth.poses import make_pose
    from engine.voxels.carve import carve

    subject, res, default = recovered
    cams = make_layout("sphere", 8, 500.0, 640, 480)
    errs = {"default": [], "fitted": []}
    for j in range(3):
        q = make_pose(subject.rig, "natural", j, 2012, build_surface(subject.rig))
        masks = subject_masks(subject, q, cams, noise_px=1, rng=np.random.default_rng(j))
        hull = carve(masks, cams, level=8)
        start = tracking_init(default, q, np.random.default_rng([2012, j]))
        for name, rig in (("default", default), ("fitted", res.rig)):
            est = fit(hull, rig, init=start, masks=masks, cameras=cams, slack=False).pose
            finger = rig.dof_link != 0
            errs[name].append(np.abs(est - q)[finger])
    med = {k: float(np.median(np.concatenate(v))) for k, v in errs.items()}
    assert med["fitted"] < med["default"], med


def test_a_subject_with_a_forearm_in_view_has_its_shape_recovered():
    """A generated capsule subject with a bare forearm in every picture (a training subject of the
    benchmark, seed 5), fitted with the rig's forearm from the calibration poses moved by 3 deg
    per finger DOF. The arm beyond the hull's cut leaves the kernel's vertices renumbered, and
    one-sided differences are biased at the rows' kinks: before both were handled the lengths came
    out 3.9-4.4 % off (median), the thickness 4.9 %, the objective 17 % above the true shape's;
    now 1.1 % and 2.2 %."""
    subject = random_subject(50000, forearm=True, organic=False)
    cams = make_layout("sphere", 8, 500.0, 640, 480)
    Q, masks = _calibration(subject, 8, cams)
    rng = np.random.default_rng(9)
    finger = subject.rig.dof_link != 0
    starts = [
        np.concatenate([subject.rig.clamp(q + finger * rng.normal(0.0, 3.0, len(q))), [0.0, 0.0]]) for q in Q
    ]
    L = matching_hand_length(subject)
    res = fit_shape(masks, cams, hand_length_mm=L, forearm=True, poses=starts)
    le, th = _errors(subject, res.rig)
    assert np.median(le) <= 2.5 and np.median(th) <= 3.5, (np.median(le), np.median(th))
    assert th.max() <= 10.0
