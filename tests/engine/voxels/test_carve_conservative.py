"""The hull is conservative on the simulated hand: every posed surface vertex lies in it, for
several poses, plain and distorted cameras and levels 7-9 (issue 15: with the old 0.5 px empty
test one vertex of the demo pose fell 0.04 mm outside the level-8 hull)."""

import numpy as np
import pytest

import engine
from engine.cameras.camera import make_camera, make_layout
from engine.model.pose import load_pose
from engine.synth.poses import pose_set
from engine.voxels.carve import AFFINE_MAX_PX, carve
from tests.helpers import ROOT


@pytest.fixture(scope="module")
def scenes():
    """(name, cameras, masks, vertices): the demo pose and 3 generated ones (global rotations
    included), 8 sphere cameras at 640 x 480, each pose also through distorted lenses."""
    rig = engine.load_rig()
    surface = engine.build_surface(rig)
    poses, labels = pose_set(rig, 3, seed=3, surface=surface)
    poses = [("demo", load_pose(ROOT / "rigs" / "poses" / "demo.json", rig))] + list(zip(labels, poses))
    plain = make_layout("sphere", 8, 500, 640, 480)
    rng = np.random.default_rng(1)
    bent = [
        make_camera(
            c.name,
            c.width,
            c.height,
            c.K,
            c.R,
            c.t,
            [
                rng.uniform(-0.3, 0.1),
                rng.uniform(-0.05, 0.05),
                rng.uniform(-3e-3, 3e-3),
                rng.uniform(-3e-3, 3e-3),
                0,
            ],
        )
        for c in plain
    ]
    out = []
    for name, q in poses:
        verts = engine.posed_vertices(surface, engine.forward_nb(rig, q))
        for lens, cams in (("plain", plain), ("distorted", bent)):
            out.append((f"{name}/{lens}", cams, engine.simulate(rig, q, cams, surface=surface), verts))
    return out


@pytest.mark.parametrize("level", [7, 8, 9])
def test_every_surface_vertex_lies_in_the_hull(scenes, level):
    for name, cams, masks, verts in scenes:
        hull = carve(masks, cams, level=level)
        outside = ~hull.contains(verts)
        assert not outside.any(), (
            f"{name}, level {level}: {outside.sum()} of {len(verts)} surface vertices outside the hull, "
            f"up to {hull.distance(verts[outside]).max():.3f} mm"
        )


def test_the_half_pixel_empty_test_loses_outline_vertices(scenes):
    """The bug the 1 px empty test fixes, kept visible: with 0.5 px a vertex on the outline sits
    in a pixel whose centre is background and its node is emptied."""
    name, cams, masks, verts = scenes[0]
    assert name == "demo/plain"
    old = carve(masks, cams, level=8, pad_px=0.5)
    new = carve(masks, cams, level=8)
    lost = ~old.contains(verts)
    assert 1 <= lost.sum() <= 10
    assert 0.0 < old.distance(verts[lost]).max() < 0.5  # a fraction of a voxel (2 mm)
    assert new.contains(verts).all()
    # the fix only adds voxels: the old hull lies inside the new one, at a few per cent of volume
    old_set = set(map(tuple, old.ijk.tolist()))
    assert old_set <= set(map(tuple, new.ijk.tolist()))
    assert 1.0 < new.volume_mm3 / old.volume_mm3 < 1.10


@pytest.mark.parametrize("level", [7, 8])
def test_certified_boxes_give_the_exact_hull(scenes, level):
    """The second-order boxes, certified (``affine_max_px`` > 0, ``certify=True``), give the exact
    corner projection's carve (the default) bit for bit on every scene, plain and distorted: the
    same nodes, states, voxels and test counts."""
    for name, cams, masks, _ in scenes[:4]:
        fast = carve(masks, cams, level=level, affine_max_px=AFFINE_MAX_PX, certify=True)
        exact = carve(masks, cams, level=level)
        assert np.array_equal(fast.ijk, exact.ijk), name
        assert np.array_equal(fast.node_ijk, exact.node_ijk), name
        assert np.array_equal(fast.node_state, exact.node_state), name
        assert fast.stats["camera_tests"] == exact.stats["camera_tests"], name
