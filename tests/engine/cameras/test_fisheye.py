"""Fisheye cameras (engine/cameras/fisheye.py): the model against OpenCV, cameras.json, the virtual
pinhole and its conservative masks, the simulator, carving and fitting from fisheye masks.

The rig: 8 sphere cameras at 260 mm, 640 x 480, f = 330 px (69 deg off the axis at the image
corners) aimed 100 mm beside the hand, so the hand reaches 40 deg off the axis in some views;
its pinhole twin has the same K and no distortion.
"""

import math

import cv2
import numpy as np
import pytest

import engine
from engine.bench.accuracy import tracking_init
from engine.cameras.camera import cameras_from_dict, load_cameras, make_camera, make_layout, save_cameras
from engine.cameras.fisheye import (
    fisheye_rays,
    fit_masks,
    pinhole_views,
    project_fisheye,
    remap_mask,
    remap_masks,
    source_of,
    virtual_pinhole,
)
from engine.capture.masks import check_masks, load_masks, save_masks
from engine.errors import CameraError, MaskError
from engine.solvers import fit
from engine.synth.poses import make_pose
from engine.synth.raster import rasterize
from engine.voxels.carve import carve

KB = (0.03, -0.01, 0.004, -0.001)
RIG = engine.load_rig()
SURF = engine.build_surface(RIG)
FINGER = RIG.dof_link != 0


def fisheye(cam, k=KB):
    return make_camera(cam.name, cam.width, cam.height, cam.K, cam.R, cam.t, lens="fisheye", fisheye_dist=k)


@pytest.fixture(scope="module")
def rigs():
    pin = make_layout("sphere", 8, 260, 640, 480, focal_px=330, target=(100.0, 95.0, 0.0))
    fish = [fisheye(c) for c in pin]
    return pin, fish, pinhole_views(fish)


def test_projection_matches_opencv():
    rng = np.random.default_rng(1)
    cam = fisheye(make_layout("ring", 3, 300, 640, 480, focal_px=250)[1], (-0.05, 0.02, -0.01, 0.003))
    X = rng.normal(0, 60, (500, 3)) + [0, 95, 0]
    rv, _ = cv2.Rodrigues(cam.R)
    ref, _ = cv2.fisheye.projectPoints(X.reshape(-1, 1, 3), rv, cam.t.reshape(3, 1), cam.K, cam.fisheye_dist)
    uv = cam.project(X)
    assert uv.shape == (500, 2) and np.isfinite(uv).all()
    assert np.abs(uv - ref.reshape(-1, 2)).max() < 1e-8
    # behind the near plane: NaN, as for every engine camera
    assert np.isnan(project_fisheye(cam.center[None] + 0.5 * cam.R[2], cam.R, cam.t, cam.K, KB)).all()
    # rays invert the projection
    rays = fisheye_rays(uv[:, 0], uv[:, 1], cam.K, cam.fisheye_dist)
    c = cam.to_camera(X)
    assert np.abs(rays - c / np.linalg.norm(c, axis=1, keepdims=True)).max() < 1e-12


def test_cameras_json_round_trip_and_old_files_unchanged(tmp_path):
    pin = make_layout("ring", 2, 300, 320, 240)
    cams = [pin[0], fisheye(pin[1])]
    save_cameras(tmp_path / "c.json", cams)
    back = load_cameras(tmp_path / "c.json")
    assert [c.lens for c in back] == ["pinhole", "fisheye"]
    assert back[0].fisheye_dist is None and np.array_equal(back[1].fisheye_dist, KB)
    assert np.array_equal(back[1].K, cams[1].K) and np.array_equal(back[1].R, cams[1].R)
    d = [c.to_dict() for c in cams]
    assert set(d[0]) == {"name", "width", "height", "K", "R", "t", "dist"}  # pinhole as before
    assert "dist" not in d[1] and d[1]["lens"] == "fisheye"
    assert back[1].has_distortion and back[1].is_fisheye and not back[0].is_fisheye


@pytest.mark.parametrize(
    "change, match",
    [
        ({"lens": "fish"}, "lens must be"),
        ({"fisheye_dist": [0.1, 0.2]}, "4 finite numbers"),
        ({"fisheye_dist": [0.1, float("nan"), 0, 0]}, "4 finite numbers"),
        ({"dist": [0.1, 0, 0, 0, 0]}, "not the pinhole's dist"),
        ({"lens": "pinhole", "dist": None}, "lens is 'pinhole'"),
    ],
)
def test_bad_fisheye_entries_refused(change, match):
    d = fisheye(make_layout("ring", 1, 300, 320, 240)[0]).to_dict()
    d.update(change)
    d = {k: v for k, v in d.items() if v is not None}
    with pytest.raises(CameraError, match=match):
        cameras_from_dict({"cameras": [d]})


def test_virtual_pinhole_covers_the_fisheye_picture(rigs):
    pin, fish, virt = rigs
    v = virt[0]
    assert source_of(v) is fish[0] and source_of(pin[0]) is None and virtual_pinhole(pin[0]) is pin[0]
    assert not v.has_distortion and v.name == fish[0].name
    assert np.array_equal(v.R, fish[0].R) and np.array_equal(v.t, fish[0].t) and v.K[0, 0] == 330.0
    # every fisheye pixel centre within the angle limit lands inside the virtual image
    u, w = np.meshgrid(np.arange(640.0), np.arange(480.0))
    rays = fisheye_rays(u, w, v.source.K, KB, math.radians(75)).reshape(-1, 3)
    uv = v.project(v.center + rays[np.isfinite(rays[:, 0])] @ v.R * 100.0)
    assert uv.min() >= -0.5 and (uv[:, 0] <= v.width - 0.5).all() and (uv[:, 1] <= v.height - 0.5).all()


def test_remapped_masks_are_conservative(rigs):
    """Every point of every fisheye foreground pixel projects into a virtual foreground pixel."""
    _, fish, virt = rigs
    rng = np.random.default_rng(3)
    for k in (0, 3):
        cam, v = fish[k], virt[k]
        m = np.zeros((480, 640), np.uint8)
        for _ in range(40):  # blobs, thin lines and single pixels, also near the corners
            r, c = rng.integers(0, 480), rng.integers(0, 640)
            m[r : r + rng.integers(1, 30), c : c + rng.integers(1, 4)] = 255
        out = remap_mask(m, v)
        assert out.shape == (v.height, v.width) and set(np.unique(out)) <= {0, 255}
        rows, cols = np.nonzero(m)
        pts = np.repeat(np.column_stack([cols, rows]).astype(float), 16, axis=0)
        pts += rng.uniform(-0.5, 0.5, pts.shape)
        rays = fisheye_rays(pts[:, 0], pts[:, 1], cam.K, KB, math.radians(75))
        rays = rays[np.isfinite(rays[:, 0])]
        uv = np.floor(v.project(v.center + rays @ v.R * 100.0) + 0.5).astype(int)
        assert len(uv) > 0.9 * len(pts)
        assert (out[uv[:, 1], uv[:, 0]] == 255).all()
        # and not much fatter than the footprints: the area grows by the 1-px rim at most
        assert out.sum() < 4 * remap_mask(m, virtual_pinhole(cam, scale=0.5)).sum() * 4


def test_fisheye_raster_matches_ray_sampling_of_a_fine_pinhole(rigs):
    """The fisheye mask against a reference: the virtual pinhole rendered 3x finer (exact for a
    pinhole) sampled along every fisheye pixel's ray."""
    _, fish, _ = rigs
    q = make_pose(RIG, "random", 4, seed=0, surface=SURF)
    verts = engine.posed_vertices(SURF, engine.forward_nb(RIG, q))
    for cam in fish[:3]:
        fm = rasterize(verts, SURF.faces, [cam])[0] > 0
        fine = virtual_pinhole(cam, scale=3.0)
        ref_img = rasterize(verts, SURF.faces, [fine])[0] > 0
        u, w = np.meshgrid(np.arange(640.0), np.arange(480.0))
        rays = fisheye_rays(u, w, cam.K, KB, math.radians(75)).reshape(-1, 3)
        ij = np.floor(fine.project(fine.center + rays @ fine.R * 100.0) + 0.5).astype(int)
        ref = ref_img[ij[:, 1], ij[:, 0]].reshape(480, 640)
        diff = fm != ref
        assert fm.sum() > 2000
        assert diff.sum() < 0.01 * fm.sum()
        edge = cv2.dilate(fm.astype(np.uint8), np.ones((3, 3))) != cv2.erode(
            fm.astype(np.uint8), np.ones((3, 3))
        )
        assert not (diff & ~edge).any()  # only boundary pixels disagree


@pytest.fixture(scope="module")
def scene(rigs):
    pin, fish, virt = rigs
    q = make_pose(RIG, "random", 11, seed=0, surface=SURF)
    verts = engine.posed_vertices(SURF, engine.forward_nb(RIG, q))
    pm = engine.simulate(RIG, q, pin, surface=SURF)
    fm = engine.simulate(RIG, q, fish, surface=SURF)
    return q, verts, pm, fm


def test_hull_from_fisheye_masks_holds_the_hand(rigs, scene, tmp_path):
    pin, fish, virt = rigs
    q, verts, pm, fm = scene
    # the hand really reaches the wide part of the lens
    ang = max(
        math.degrees(np.arccos(np.min(c.to_camera(verts)[:, 2] / np.linalg.norm(c.to_camera(verts), axis=1))))
        for c in fish
    )
    assert ang > 35
    save_masks(tmp_path, fish, fm)
    vm = load_masks(tmp_path, virt)  # read at the fisheye size, remapped
    assert all(np.array_equal(a, b) for a, b in zip(vm, remap_masks(fm, virt)))
    hull = carve(vm, virt, level=8)
    twin = carve(pm, pin, level=8)
    inside, twin_inside = hull.contains(verts).mean(), twin.contains(verts).mean()
    assert inside >= 0.999 and inside >= twin_inside - 1e-3
    assert len(hull.ijk) < 1.25 * len(twin.ijk)  # conservative, not bloated


def test_fisheye_cameras_are_refused_where_pinholes_are_needed(rigs, scene, tmp_path):
    _, fish, virt = rigs
    fm = scene[3]
    with pytest.raises(MaskError, match="fisheye lens"):
        check_masks(fm, fish)
    with pytest.raises(MaskError, match="fisheye lens"):
        carve(fm, fish, level=5)
    save_masks(tmp_path, fish[:1], [fm[0][:, :320]])
    with pytest.raises(MaskError, match="is 320x480 but camera 'cam01' is 640x480"):
        load_masks(tmp_path, virt[:1])
    with pytest.raises(CameraError, match="has shape"):
        remap_mask(fm[0][:100], virt[0])
    with pytest.raises(CameraError, match="not a virtual pinhole"):
        remap_mask(fm[0], fish[0])


def test_fit_from_fisheye_masks_is_as_good_as_from_pinhole_masks(rigs):
    pin, fish, virt = rigs
    errs = {"pinhole": [], "fisheye": []}
    for i in range(2):
        q = make_pose(RIG, "random", 10 + i, seed=0, surface=SURF)
        q0 = tracking_init(RIG, q, np.random.default_rng([10 + i, 0]), deg=8.0, rot_deg=6.0, mm=5.0)
        for key, cams, sim in (("pinhole", pin, pin), ("fisheye", virt, fish)):
            masks = remap_masks(engine.simulate(RIG, q, sim, surface=SURF), cams)
            hull = carve(masks, cams, level=7)  # the conservative remap; the fit the centre samples
            res = fit(hull, RIG, init=q0, surface=SURF, masks=fit_masks(masks), cameras=cams)
            errs[key].append(np.abs(res.pose - q)[FINGER])
    med = {k: float(np.median(np.concatenate(v))) for k, v in errs.items()}
    # measured: pinhole 0.40 deg, fisheye 0.48 (the conservative masks in the fit: 0.92)
    assert med["pinhole"] < 1.0
    assert med["fisheye"] < med["pinhole"] + 0.3


def test_forearm_rule_reads_the_fisheye_border(rigs):
    """An arm leaving the fisheye picture touches its border, not the virtual image's."""
    from engine.capture.border import arm_in_view

    _, fish, virt = rigs
    masks = []
    for _ in fish:
        m = np.zeros((480, 640), np.uint8)
        m[200:280, 250:640] = 255  # a band running out of the right edge
        masks.append(m)
    remapped = remap_masks(masks, virt)
    assert arm_in_view(masks) and arm_in_view(remapped)
    assert not arm_in_view([np.asarray(r) for r in remapped])  # the virtual border is not touched


def test_carve_and_fit_commands_take_fisheye_cameras(rigs, scene, tmp_path, capsys):
    """cameras.json with fisheye cameras and the fisheye masks on disk: carve and fit as usual."""
    from engine.cli import main
    from engine.model.pose import load_pose, save_pose
    from engine.voxels.hull import load_hull

    _, fish, virt = rigs
    q, verts, _, fm = scene
    save_cameras(tmp_path / "cameras.json", fish)
    save_masks(tmp_path / "masks", fish, fm)
    common = ["--cameras", str(tmp_path / "cameras.json"), "--masks", str(tmp_path / "masks")]
    assert main(["carve", *common, "--level", "7", "--out", str(tmp_path / "hull.npz")]) == 0
    hull = load_hull(tmp_path / "hull.npz")
    assert hull.contains(verts).mean() >= 0.999
    direct = carve(remap_masks(fm, virt), virt, level=7)
    assert np.array_equal(np.sort(hull.ijk, axis=0), np.sort(direct.ijk, axis=0))
    q0 = tracking_init(RIG, q, np.random.default_rng([11, 0]), deg=8.0, rot_deg=6.0, mm=5.0)
    save_pose(tmp_path / "init.json", RIG, q0)
    args = ["fit", *common, "--level", "7", "--forearm", "off", "--init", str(tmp_path / "init.json")]
    assert main([*args, "--out", str(tmp_path / "pose.json")]) == 0
    capsys.readouterr()
    est = load_pose(tmp_path / "pose.json", RIG)
    assert np.median(np.abs(est - q)[FINGER]) < 1.0 < np.median(np.abs(q0 - q)[FINGER])


def test_triangulation_through_fisheye_lenses(rigs):
    from engine.cameras.triangulate import triangulate

    _, fish, _ = rigs
    rng = np.random.default_rng(4)
    for X in np.array([100.0, 95.0, 0.0]) + rng.uniform(-60, 60, (10, 3)):
        uv = np.array([c.project(X[None])[0] for c in fish])
        got, inl, err = triangulate(uv, fish)
        assert np.allclose(got, X, atol=1e-6) and inl.all() and err.max() < 1e-6
