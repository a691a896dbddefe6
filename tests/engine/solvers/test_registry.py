"""Choosing a solver by name (engine/solvers/__init__.py): options checked against the solver,
bad values refused with a FitError, and the command line turning them into one line and exit 2."""

import numpy as np
import pytest

from engine.cameras.camera import make_layout, save_cameras
from engine.capture.masks import save_masks
from engine.cli import main
from engine.errors import FitError, HandHullError
from engine.model.pose import load_pose
from engine.model.rig import load_rig
from engine.model.surface import build_surface
from engine.solvers import SOLVERS, make_fit, run_to_end
from engine.solvers.lm.fit import LMFit
from engine.solvers.torque import TorqueFit
from engine.synth.raster import simulate
from engine.voxels.carve import carve

RIG = load_rig()
SURF = build_surface(RIG)
CAMS = make_layout("sphere", 4, 500.0, 160, 120)
Q = RIG.pose_vector({"index.mp.flex": 30.0})
MASKS = simulate(RIG, Q, CAMS, SURF)
HULL = carve(MASKS, CAMS, level=5)


def test_the_registry_names_both_solvers():
    assert SOLVERS == {"lm": LMFit, "torque": TorqueFit}
    assert isinstance(make_fit(HULL, RIG, solver="torque", surface=SURF, max_iter=2), TorqueFit)
    job = make_fit(HULL, RIG, init=Q, surface=SURF, masks=MASKS, cameras=CAMS, max_iter=2)
    assert isinstance(job, LMFit) and job.mode == "silhouette"
    res = run_to_end(job)
    assert res.solver == "lm" and res.iterations <= 2 and res.pose.shape == (RIG.n_dofs,)


@pytest.mark.parametrize("option", [{"step_deg": 1.0}, {"adaptive": True}])
def test_lm_refuses_the_torque_options(option):
    with pytest.raises(
        FitError, match=rf"lm solver has no option '{next(iter(option))}' \(an option of the torque"
    ):
        make_fit(HULL, RIG, surface=SURF, masks=MASKS, cameras=CAMS, **option)


def test_unknown_options_and_solvers_are_refused():
    with pytest.raises(
        FitError, match=r"torque solver has no option 'search' \(an option of the lm solver\)"
    ):
        make_fit(HULL, RIG, solver="torque", surface=SURF, search="never")
    with pytest.raises(FitError, match=r"no option 'max_iters'; its options: .*max_iter"):
        make_fit(HULL, RIG, surface=SURF, max_iters=3)
    with pytest.raises(FitError, match="unknown solver 'newton'; available: lm, torque"):
        make_fit(HULL, RIG, solver="newton")
    assert issubclass(FitError, HandHullError) and issubclass(FitError, ValueError)


@pytest.mark.parametrize(
    "option,message",
    [
        ({"step_deg": 0.0}, "step_deg must be a positive number"),
        ({"step_deg": float("nan")}, "step_deg must be a positive number"),
        ({"step_mm": -1.0}, "step_mm must be a positive number"),
        ({"max_iter": 0}, "max_iter must be a positive integer"),
        ({"schedule": "random"}, "schedule must be"),
        ({"joint_order": "any"}, "joint_order must be"),
    ],
)
def test_torque_refuses_bad_values_with_a_fit_error(option, message):
    with pytest.raises(FitError, match=message):
        make_fit(HULL, RIG, solver="torque", surface=SURF, **option)


@pytest.fixture(scope="module")
def fit_inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("fit")
    save_cameras(d / "cameras.json", CAMS)
    save_masks(d / "masks", CAMS, MASKS)
    return d


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--solver", "torque", "--step", "0"], "--step must be a number of degrees in (0, 90], got 0"),
        (["--solver", "torque", "--step", "nan"], "--step must be a number of degrees in (0, 90], got nan"),
        (["--solver", "lm", "--step", "2"], "--step is an option of --solver torque, not of lm"),
        (["--solver", "lm", "--adaptive"], "--adaptive is an option of --solver torque, not of lm"),
    ],
)
def test_fit_command_refuses_bad_solver_options_in_one_line(fit_inputs, capsys, extra, message):
    out = fit_inputs / "estimate.json"
    args = ["fit", "--cameras", str(fit_inputs / "cameras.json"), "--masks", str(fit_inputs / "masks")]
    code = main([*args, "--level", "5", *extra, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and message in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


def test_fit_command_runs_each_solver_with_its_own_options(fit_inputs, capsys):
    args = ["fit", "--cameras", str(fit_inputs / "cameras.json"), "--masks", str(fit_inputs / "masks")]
    for extra in (["--solver", "torque", "--step", "2", "--adaptive"], ["--solver", "lm"]):
        out = fit_inputs / f"{extra[1]}.json"
        assert main([*args, "--level", "5", *extra, "--max-iter", "3", "--out", str(out)]) == 0
        assert out.exists()
        assert np.isfinite(load_pose(out, RIG)).all()
