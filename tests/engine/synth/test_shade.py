"""The shaded renderer: its coverage against the silhouette simulator's masks, its depth order,
its perspective-correct interpolation, and its colours."""

import numpy as np
import pytest

from engine.cameras.camera import make_camera, make_layout
from engine.errors import HandHullError
from engine.model.kinematics import forward
from engine.model.rig import load_rig
from engine.model.surface import build_surface, posed_vertices
from engine.synth.raster import rasterize
from engine.synth.shade import (
    BACKGROUND_BOTTOM,
    BACKGROUND_TOP,
    raster_ids,
    render_shaded,
    skin_tone,
    vertex_normals,
)


@pytest.fixture(scope="module")
def hand():
    rig = load_rig()
    s = build_surface(rig)
    q = rig.zero_pose()
    q[rig.dof_index("index.pip.flex")] = 60.0
    q[rig.dof_index("global.rx")] = 30.0
    return posed_vertices(s, forward(rig, q)), s.faces


def _cam(w=80, h=60, f=100.0):
    """A camera at the origin looking down +Z of the world (world frame = camera frame)."""
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    return make_camera("c", w, h, K, np.eye(3), np.zeros(3))


def _scaled(cam, s):
    """The camera at s times the resolution: its pixel centres are the s x s samples' positions."""
    K = cam.K.copy()
    K[:2] *= s
    K[0, 2] = (cam.K[0, 2] + 0.5) * s - 0.5
    K[1, 2] = (cam.K[1, 2] + 0.5) * s - 0.5
    return make_camera("x", cam.width * s, cam.height * s, K, cam.R, cam.t)


def test_coverage_is_the_mask_of_the_samples_and_the_mask_but_on_edge_pixels(hand):
    verts, faces = hand
    cams = make_layout("sphere", 3, 500.0, 160, 120)
    images, alphas = render_shaded(verts, faces, cams, noise=0.0)
    for cam, img, a, m in zip(cams, images, alphas, rasterize(verts, faces, cams)):
        assert img.shape == (120, 160, 3) and img.dtype == np.uint8 and a.shape == (120, 160)
        # alpha is the share of samples the simulator's rule covers (a mask at 3x the resolution)
        fine = rasterize(verts, faces, [_scaled(cam, 3)])[0] > 0
        share = fine.reshape(120, 3, 160, 3).mean(axis=(1, 3))
        assert np.abs(a - share).sum() * 9 <= 3  # a sample exactly on an edge may round either way
        mask = m > 0
        # edge pixels: those whose 3x3 neighbourhood in the mask is mixed
        pad = np.pad(mask, 1, mode="edge")
        win = np.stack([pad[i : i + 120, j : j + 160] for i in range(3) for j in range(3)])
        edge = win.any(0) & ~win.all(0)
        assert mask.sum() > 500 and edge.sum() < mask.sum() / 2
        assert np.all(a[~mask & ~edge] == 0.0)
        # inside, only sub-pixel slivers between the fingers' capsules let the background through
        assert (a[mask & ~edge] < 1.0).sum() <= 0.002 * mask.sum()
        assert ((a >= 0.5) != mask)[~edge].sum() <= 0.002 * mask.sum()
        assert ((a > 0) & (a < 1) & edge).sum() > 0.9 * ((a > 0) & (a < 1)).sum()
        # one sample per pixel is the simulator's own rule (sample at the pixel centre)
        _, fid, _ = raster_ids(verts, faces, cam, supersample=1)
        assert np.array_equal(fid >= 0, mask)


def test_the_nearer_triangle_wins_whatever_the_drawing_order():
    cam = _cam()
    near = [[-30, -30, 100], [30, -30, 100], [0, 30, 100]]  # z = 100, facing the camera
    far = [[-20, -25, 150], [40, -25, 150], [10, 35, 150]]  # z = 150, overlapping it
    verts = np.array(near + far, float)
    for faces, near_id in ((np.array([[0, 2, 1], [3, 5, 4]]), 0), (np.array([[3, 5, 4], [0, 2, 1]]), 1)):
        depth, fid, _ = raster_ids(verts, faces, cam, supersample=2)
        both = np.isfinite(depth)
        assert (fid == near_id).sum() > 100 and (fid == 1 - near_id).sum() > 50
        assert np.allclose(depth[fid == near_id], 100.0) and np.allclose(depth[fid == 1 - near_id], 150.0)
        # the centre is covered by both: the near one is kept
        assert fid[60, 80] == near_id and both[60, 80]


def test_a_back_face_is_not_drawn():
    cam = _cam()
    verts = np.array([[-30, -30, 100], [30, -30, 100], [0, 30, 100]], float)
    _, fid, _ = raster_ids(verts, np.array([[0, 1, 2]]), cam)  # wound away from the camera
    assert (fid < 0).all()
    _, fid, _ = raster_ids(verts, np.array([[0, 2, 1]]), cam)
    assert (fid == 0).sum() > 100


def test_interpolation_is_perspective_correct():
    """The barycentric mix of a tilted triangle's vertices at a sample projects onto that sample."""
    cam = _cam(w=60, h=40, f=80.0)
    verts = np.array([[-40, -30, 80], [50, -20, 200], [0, 40, 120]], float)
    s = 3
    depth, fid, bary = raster_ids(verts, np.array([[0, 2, 1]]), cam, supersample=s)
    rows, cols = np.nonzero(fid == 0)
    assert len(rows) > 1000
    assert np.allclose(bary[rows, cols].sum(1), 1.0) and (bary[rows, cols] >= -1e-9).all()
    X = bary[rows, cols] @ verts[[0, 2, 1]]  # the face's vertex order
    uv = cam.project(X)
    assert np.allclose(uv[:, 0], (cols + 0.5) / s - 0.5, atol=1e-6)
    assert np.allclose(uv[:, 1], (rows + 0.5) / s - 0.5, atol=1e-6)
    assert np.allclose(depth[rows, cols], X[:, 2])


def test_colours_skin_on_the_background_and_determinism(hand):
    verts, faces = hand
    cams = make_layout("sphere", 2, 500.0, 160, 120)
    skin = skin_tone(np.random.default_rng(3))
    assert skin[0] > skin[1] > skin[2]
    images, alphas = render_shaded(verts, faces, cams, skin=skin, seed=5, noise=0.0)
    again, _ = render_shaded(verts, faces, cams, skin=skin, seed=5, noise=0.0)
    assert all(np.array_equal(a, b) for a, b in zip(images, again))
    for img, a in zip(images, alphas):
        fg = img[a == 1.0].astype(float)
        assert (fg[:, 0] > fg[:, 1]).mean() > 0.99 and (fg[:, 1] > fg[:, 2]).mean() > 0.99  # skin hue
        assert fg.std(0).max() > 5  # shaded, not flat
        bg = img[a == 0.0].astype(float)
        lo = 255 * np.minimum(BACKGROUND_TOP, BACKGROUND_BOTTOM) * 0.9
        hi = 255 * np.maximum(BACKGROUND_TOP, BACKGROUND_BOTTOM) * 1.1
        assert np.all((bg >= lo) & (bg <= hi))
        assert (bg[:, 2] > bg[:, 0]).all()  # the blue-grey wall


def test_vertex_normals_of_a_closed_mesh_point_outwards(hand):
    verts, faces = hand
    n = vertex_normals(verts, faces)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    # a normal of an outward mesh agrees with its faces' outward normals
    fn = np.cross(verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]])
    assert (np.einsum("ij,ij->i", n[faces[:, 0]], fn) > 0).mean() > 0.99


def test_bad_input_is_refused(hand):
    verts, faces = hand
    cams = make_layout("sphere", 1, 500.0, 40, 30)
    bad = verts.copy()
    bad[0, 0] = np.nan
    with pytest.raises(HandHullError, match="finite"):
        render_shaded(bad, faces, cams)
    with pytest.raises(HandHullError, match="faces"):
        render_shaded(verts, faces + len(verts), cams)
    with pytest.raises(HandHullError, match="skin"):
        render_shaded(verts, faces, cams, skin=(1.2, 0.5, 0.4))
    with pytest.raises(HandHullError, match="supersample"):
        raster_ids(verts, faces, cams[0], supersample=0)
