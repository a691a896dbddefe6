"""``CutJob``: the cut of a folder as steps a UI runs (Blender's Cut Silhouettes). Stepped to the
end it writes what ``cut_folder`` writes; cancelled or failing at any step it leaves nothing
under the output's name and no temporary beside it."""

import cv2
import numpy as np
import pytest

from engine.capture import silhouettes as sil
from engine.capture.masks import read_mask
from engine.errors import MaskError
from tests.engine.capture.test_silhouettes import backdrop, frame

NAMES = ("camA", "camB")


@pytest.fixture
def seq(tmp_path):
    """A 5-frame sequence of two cameras and their plates."""
    rng = np.random.default_rng(3)
    (tmp_path / "plates").mkdir()
    for n in NAMES:
        bg = backdrop(rng)
        cv2.imwrite(str(tmp_path / "plates" / f"{n}.png"), np.round(bg).astype(np.uint8))
        (tmp_path / "seq" / n).mkdir(parents=True)
        for k in range(5):
            img, _ = frame(rng, dx=2 * k, bg=bg)
            cv2.imwrite(str(tmp_path / "seq" / n / f"{k:06d}.png"), img)
    return tmp_path


def _listing(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def test_steps_write_what_cut_folder_writes(seq):
    rep = sil.cut_folder(seq / "seq", seq / "ref", seq / "plates", preview=seq / "ref.png")
    job = sil.CutJob(seq / "seq", seq / "out", seq / "plates", preview=seq / "out.png")
    progress = [job.progress]
    steps = 0
    while job.step():
        steps += 1
        progress.append(job.progress)
        assert not (seq / "out").exists()  # nothing under the name until the last frame
    progress.append(job.progress)
    assert steps == 4 and job.total_steps == 5 and progress[0] == 0.0 and progress[-1] == 1.0
    assert np.all(np.diff(progress) > 0)
    assert job.result() == rep
    for n in NAMES:
        for f in range(5):
            a = read_mask(seq / "out" / n / f"{f:06d}.png")
            np.testing.assert_array_equal(a, read_mask(seq / "ref" / n / f"{f:06d}.png"))
    np.testing.assert_array_equal(cv2.imread(str(seq / "out.png")), cv2.imread(str(seq / "ref.png")))


@pytest.mark.parametrize("after", [0, 1, 3])
def test_cancel_leaves_nothing(seq, after):
    before = _listing(seq)
    job = sil.CutJob(seq / "seq", seq / "out", seq / "plates", preview=seq / "out.png")
    for _ in range(after):
        assert job.step()
    job.cancel()
    assert job.cancelled and not job.step()
    assert _listing(seq) == before


def test_an_existing_folder_keeps_its_files_on_cancel(seq):
    (seq / "out").mkdir()
    (seq / "out" / "keep.txt").write_text("mine")
    job = sil.CutJob(seq / "seq", seq / "out", seq / "plates")
    job.step()
    job.cancel()
    assert _listing(seq / "out") == ["keep.txt"]


def test_a_failure_in_mid_run_leaves_nothing(seq):
    (seq / "seq" / "camB" / "000003.png").write_text("not an image")
    before = _listing(seq)
    job = sil.CutJob(seq / "seq", seq / "out", seq / "plates")
    with pytest.raises(MaskError, match="000003.png"):
        while job.step():
            pass
    assert _listing(seq) == before and not job.step()


def test_learned_background_learns_one_camera_per_step(seq):
    job = sil.CutJob(seq / "seq", seq / "out", params=sil.SilhouetteParams(method="learn"))
    assert job.total_steps == 2 + 5
    job.step()
    assert len(job.learned) == 1 and job.progress == pytest.approx(1 / 7)
    while job.step():
        pass
    assert len(list((seq / "out" / "camA").iterdir())) == 5
