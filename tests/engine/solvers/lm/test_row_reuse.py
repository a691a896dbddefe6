"""The LM's two sets of row buffers (engine.solvers.lm.objective.Objective._rows_at): rows asked
for again are taken from the buffers instead of evaluated again (the slack stage's start, result()
and the lost rule). A fit that reuses them ends bit for bit where one that evaluates every time
ends: pose, slack, cost, lost measures and verdict."""

import numpy as np
import pytest

from engine.cameras.camera import make_layout
from engine.model.rig import load_rig
from engine.model.surface import build_surface
from engine.solvers.lm import objective as O
from engine.solvers.lm.config import LOST_VERTEX_STRIDE
from engine.solvers.lm.fit import LMFit
from engine.solvers.lm.lost import lost_measures, rule_rows
from engine.synth.raster import simulate
from engine.voxels.carve import carve


@pytest.fixture(scope="module")
def scene():
    rig = load_rig()
    surface = build_surface(rig)
    cams = make_layout("sphere", 6, 500.0, 320, 240)
    q = rig.zero_pose()
    for name, v in (("index.mp.flex", 25.0), ("middle.pip.flex", 30.0), ("global.tx", 2.0)):
        q[rig.dof_names.index(name)] = v
    masks = simulate(rig, q, cams, surface=surface)
    return rig, surface, cams, masks, carve(masks, cams, level=6), q


def _fit(scene, **kw):
    rig, surface, cams, masks, hull, q = scene
    start = q.copy()
    start[rig.dof_names.index("index.mp.flex")] += 4.0
    start[rig.dof_names.index("ring.mp.flex")] += 3.0
    job = LMFit(hull, rig, init=start, surface=surface, masks=masks, cameras=cams, history=False, **kw)
    fills = []
    plain = O.Objective._fill_rows

    def counted(self, *a):
        fills.append(a[-1])
        return plain(self, *a)

    O.Objective._fill_rows = counted
    try:
        while job.step():
            pass
        res = job.result()
        measures = lost_measures(job, res.pose, 1.0)
    finally:
        O.Objective._fill_rows = plain
    return job, res, measures, fills


@pytest.mark.parametrize("carried", [False, True])
def test_reused_rows_end_where_fresh_rows_end(scene, monkeypatch, carried):
    kw = {"tracking_iters": {2: 2, 1: 3}}
    if carried:  # a tracker's carried slack: the rigid schedule with it, then the short joint stage
        kw["slack_start"] = np.full(len(_fit(scene)[1].slack), 0.02)
    job, res, measures, fills = _fit(scene, **kw)
    monkeypatch.setattr(O.Objective, "_holds_rows", lambda self, *a, **k: False)  # evaluate every time
    job2, res2, measures2, fills2 = _fit(scene, **kw)
    assert np.array_equal(res.pose, res2.pose) and np.array_equal(res.slack, res2.slack)
    assert res.cost == res2.cost and res.iterations == res2.iterations
    assert res.lost_reason == res2.lost_reason and measures == measures2
    assert len(fills) < len(fills2)  # and some evaluations were saved


def test_rows_taken_from_either_set_are_the_rows_evaluated_now(scene):
    """After a trial step elsewhere, the current point's rows (protected) come back from the other
    set: equal to a fresh evaluation at that point, columns included."""
    from engine.solvers.lm.config import Stage

    rig, surface, cams, masks, hull, q = scene
    job = LMFit(hull, rig, init=q, surface=surface, masks=masks, cameras=cams, slack=False, history=False)
    stage = Stage(1, 0, 3.0, 1, 1, 0.0)
    q2 = q.copy()
    q2[rig.dof_names.index("index.mp.flex")] += 5.0
    job._rows_at(q, 1.0, stage)
    job._rows_protect = job._rows_key_of(q, 1.0, stage)
    job._rows_at(q2, 1.0, stage, jacobian=False)  # the trial: into the other set
    job._rows_at(q2 + 1.0, 1.0, stage)  # another trial: the protected set is kept again
    assert job._holds_rows(q, 1.0, stage, jacobian=True)
    held = {k: v.copy() for k, v in job._rows.items()}
    job._rows_key = job._rows_spare = None  # forget both: evaluate afresh
    job._rows_at(q, 1.0, stage)
    fresh = job._rows
    for c in range(len(fresh["n"])):
        n = int(fresh["n"][c])
        assert n == int(held["n"][c])
        for k in ("r", "k", "cols", "J", "id"):
            assert np.array_equal(held[k][c, :n], fresh[k][c, :n]), k
    # the lost rule's rows without their Jacobian are the same values as with it
    push, pull, counted, matched, tested = rule_rows(job, q2, 1.0)
    job._rows_key = job._rows_spare = None
    job._rows_at(q2, 1.0, Stage(1, 0, 3.0, LOST_VERTEX_STRIDE, 1, 0.0))  # the rule's stride, with columns
    again = rule_rows(job, q2, 1.0)
    for a, b in zip((push, pull, counted, matched, tested), again):
        assert np.array_equal(a, b)


def test_row_buffers_of_ended_fits_are_reused_and_their_contents_never_read(scene):
    """A fit takes the row buffer sets of fits that have ended (setup.row_buffers): filled with
    NaN before they are lent again, they give the same fit as fresh ones."""
    import gc

    from engine.solvers.lm import setup as SU

    gc.collect()  # earlier tests' fits give their sets back now, not during this test
    SU._ROW_SETS.clear()
    kw = {"tracking_iters": {2: 2, 1: 3}}
    job, res, measures, _ = _fit(scene, **kw)
    sets = [job._rows, job._rows_spare[0]]
    ids = {id(R["r"]) for R in sets}
    job_shape = sets[0]["r"].shape
    del job
    gc.collect()
    free = SU._ROW_SETS[job_shape]
    assert {id(R["r"]) for R in free} == ids  # both sets given back
    for R in free:
        for v in R.values():
            v[...] = -1 if v.dtype.kind in "iu" else np.nan  # what a fit must never read
    job2, res2, measures2, _ = _fit(scene, **kw)
    assert {id(job2._rows["r"]), id(job2._rows_spare[0]["r"])} == ids  # taken again
    assert np.array_equal(res.pose, res2.pose) and res.cost == res2.cost and measures == measures2


def test_a_reshaped_model_keeps_the_fits_two_row_sets(scene):
    """``use_model`` (the shape fit changes its frames' model hundreds of times) forgets the rows
    but keeps both buffer sets: before, every change lent a new set until the fit was collected
    (10-14 GB over one shape fit). The refits after each change are those of a fit that never held
    other rows: a fresh fit of the same model from the same pose."""
    from engine.shape import HandShape, reshaped_surface

    rig, surface, cams, masks, hull, q = scene
    kw = {"search": "never", "history": False, "pyramid": (4, 2, 1), "tracking_iters": {4: 1, 2: 1, 1: 1}}
    job = LMFit(hull, rig, init=q, surface=surface, masks=masks, cameras=cams, **kw)
    job.refine_from(q, (1,), 2)
    sets = {id(job._rows["r"]), id(job._rows_spare[0]["r"])}
    for f in (1.03, 0.97, 1.05):
        new = HandShape(rig.hand_length_mm, {"index.prox": f}).rig()
        job.use_model(new, reshaped_surface(rig, surface, new))
        p1, c1 = job.refine_from(q, (1,), 2)
        assert {id(job._rows["r"]), id(job._rows_spare[0]["r"])} == sets  # no set taken anew
        fresh = LMFit(hull, rig, init=q, surface=surface, masks=masks, cameras=cams, **kw)
        fresh.use_model(new, reshaped_surface(rig, surface, new))
        p2, c2 = fresh.refine_from(q, (1,), 2)
        assert np.array_equal(p1, p2) and c1 == c2
