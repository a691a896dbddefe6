"""The shape slack's kernels (engine/solvers/lm/kernels_slack.py) against the numpy statements
they replaced, on a rig's real chains and random rows: the root gradient, the dense pose block
and the frames' shift are the same operations (bit for bit); the slack columns sum three-term
products as numpy's einsum does on this machine, so they are compared to a few ulps. The last
local() is kept per slack and is the fresh computation."""

import numpy as np
import pytest

from engine.model.kinematics import forward_nb
from engine.model.rig import load_rig
from engine.model.surface import build_surface
from engine.solvers.lm import kernels_slack as K
from engine.solvers.lm.slack import ShapeSlack


@pytest.fixture(scope="module")
def model():
    rig = load_rig()
    surf = build_surface(rig)
    return rig, surf, ShapeSlack(rig, surf)


def _rows(rng, m, P, w=12):
    cols = np.full((m, w), -1, np.int64)
    for i in range(m):
        k = rng.integers(3, w + 1)
        cols[i, :k] = rng.choice(P, k, replace=False)  # unique within a row, -1 padded
    J = rng.standard_normal((m, w))
    J[cols < 0] = rng.standard_normal(int((cols < 0).sum()))  # padding values must not count
    return cols, J


def test_root_gradient_and_dense_block_are_numpys():
    rng = np.random.default_rng(4)
    P, m = 31, 500
    cols, J = _rows(rng, m, P)
    root_loc = np.array([0, 1, 2], np.int64)
    axes = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    want = np.zeros((m, 3))
    for a, col in enumerate(root_loc):
        want += np.where(cols == col, J, 0.0).sum(axis=1)[:, None] * axes[a]
    got = np.empty((m, 3))
    K.root_gradient(cols, J, root_loc, np.ascontiguousarray(axes), got)
    assert np.array_equal(got, want)
    assert (want != 0).any(axis=1).mean() > 0.05  # some rows have a root column
    Jq = np.zeros((m, P + 1))
    cc = np.where(cols < 0, P, cols)
    for j in range(cols.shape[1]):
        Jq[np.arange(m), cc[:, j]] += J[:, j]
    out = np.full((m, P + 1), np.nan)
    K.dense_pose_columns(cols, J, P, out)
    assert np.array_equal(out, Jq)


def test_shift_and_columns_are_numpys(model):
    rig, surf, m = model
    rng = np.random.default_rng(7)
    q = np.clip(rng.normal(0, 20, rig.n_dofs), rig.dof_min, rig.dof_max)
    frames = forward_nb(rig, q)
    theta = rng.uniform(-0.1, 0.1, m.n)
    theta[3] = 0.0  # a parameter at 0 moves nothing
    # the frames' shift, as the numpy loop wrote it
    want = frames.copy()
    move = np.zeros((len(frames), 3))
    for i in range(len(frames)):
        p = m.parents[i]
        if p < 0:
            continue
        move[i] = move[p]
        k = m.len_param[p]
        if k >= 0 and theta[k] != 0.0:
            move[i] += theta[k] * (frames[p, :3, :3] @ m.offset[i])
    want[:, :3, 3] += move
    shifted = m.shift(frames, theta)
    assert np.array_equal(shifted, want)
    assert not np.array_equal(shifted, frames)
    # the slack columns, as the numpy statement wrote them
    nv = len(surf.link)
    vidx = rng.integers(0, nv, 3000)
    vlink = np.asarray(surf.link, np.int64)[vidx]
    grad = rng.standard_normal((len(vidx), 3))
    T = np.zeros((len(frames), m.n, 3))
    for link, chain in enumerate(m.chain):
        for k, c, p in chain:
            T[link, k] = shifted[p, :3, :3] @ m.offset[c]
    ref = np.einsum("mi,mki->mk", grad, T[vlink])
    gl = np.einsum("mi,mij->mj", grad, shifted[vlink, :3, :3])
    rows = np.arange(len(vidx))
    lp, tp = m.v_lp[vidx], m.v_tp[vidx]
    ok = lp >= 0
    ref[rows[ok], lp[ok]] += np.einsum("mi,mi->m", gl[ok], m.v_len[vidx[ok]])
    ok = tp >= 0
    ref[rows[ok], tp[ok]] += np.einsum("mi,mi->m", gl[ok], m.v_th[vidx[ok]])
    got = m.columns(shifted, vidx, vlink, grad)
    assert got.shape == (len(vidx), m.n)
    np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-12)
    assert (ref != 0).any(axis=1).mean() > 0.5  # most vertices are on digits


def test_local_is_kept_for_the_same_slack_only(model):
    rig, surf, m = model
    rng = np.random.default_rng(2)
    t1, t2 = rng.uniform(-0.1, 0.1, (2, m.n))

    def fresh(t):
        tt = np.append(t, 0.0)
        return surf.local + tt[m.v_lp, None] * m.v_len + tt[m.v_tp, None] * m.v_th

    a = m.local(surf.local, t1)
    assert np.array_equal(a, fresh(t1))
    assert m.local(surf.local, t1.copy()) is a  # the same values: the kept array
    b = m.local(surf.local, t2)
    assert np.array_equal(b, fresh(t2)) and not np.array_equal(a, b)
    other = surf.local.copy()
    other[0] += 1.0
    c = m.local(other, t2)  # another model's vertices: computed again
    assert np.array_equal(c, fresh(t2) + np.where(np.arange(len(other)) == 0, 1.0, 0.0)[:, None])


def test_the_slack_model_is_built_once_per_rig_and_surface(model):
    from engine.solvers.lm.slack import shape_slack

    rig, surf, fresh = model
    a = shape_slack(rig, surf)
    assert shape_slack(rig, surf) is a
    for name in ("lo", "hi", "prior", "v_len", "v_th", "v_lp", "v_tp", "offset", "parents"):
        assert np.array_equal(getattr(a, name), getattr(fresh, name))
    other = load_rig()  # another rig object (even of the same file): its own model
    assert shape_slack(other, surf) is not a
    assert shape_slack(rig, build_surface(rig)) is not a
