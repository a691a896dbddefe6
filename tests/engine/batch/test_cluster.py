"""``takes`` on Dask: a 2-worker LocalCluster gives the same takes as the chunks run one after the
other in this process, a failing take is reported while the others finish, and a worker killed
while it runs a chunk costs nothing: the chunk runs again and every frame is there once.

The batch is small and the solver the torque method (no global search: a chunk costs a fraction
of a second) so that the cluster's own behaviour is what the tests spend their time on; the LM's
chunks and seams are tested in this process (``test_seams_lm.py``). Every cluster call has a
timeout and the clusters are closed by their fixtures.
"""

import functools
import json
import os
import signal
import socket
import threading
import time

import pytest

from engine.batch.cluster import DaskRunner, InProcess, close_client, host_cores, open_client
from engine.batch.plan import load_batch
from engine.batch.run import Settings, run_batch
from engine.errors import HandHullError
from tests.helpers.takes import hold_first_attempt, make_batch, outputs

SETTINGS = Settings(level=6, solver="torque", chunk=5, overlap=2)
GOOD = ("a", "b")
TIMEOUT = 180  # s, for a whole batch on the cluster


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("takes")
    path = make_batch(root, {"a": (20, 8), "b": (60, 8), "bad": (40, 4)}, blank=("bad", 2))
    return load_batch(path)


@pytest.fixture(scope="module")
def reference(batch, tmp_path_factory):
    """The batch run without Dask, one chunk after the other in this process."""
    out = tmp_path_factory.mktemp("sequential")
    report = run_batch(batch, out, InProcess(), SETTINGS)
    return out, report


@pytest.fixture(scope="module")
def cluster():
    """2 worker processes (nannies: a killed one is restarted), one task thread each."""
    client, cluster = open_client(workers=2, timeout=60)
    try:
        yield client
    finally:
        close_client(client, cluster)


def _status(report):
    return {t["name"]: t["status"] for t in report["takes"]}


def test_two_workers_give_the_sequential_results(batch, reference, cluster, tmp_path):
    ref_out, ref_report = reference
    runner = DaskRunner(cluster, timeout=TIMEOUT)
    assert runner.workers == 2
    # the cores shared by the 2 worker processes (on the 2-core CI machine: one numba thread each)
    assert runner.threads == ((socket.gethostname(), max(1, host_cores() // 2)),)
    report = run_batch(batch, tmp_path, runner, SETTINGS)
    assert _status(report) == _status(ref_report) == {"a": "done", "b": "done", "bad": "failed"}
    assert outputs(tmp_path, GOOD) == outputs(ref_out, GOOD)
    for name in GOOD:
        lines, quality = outputs(tmp_path, (name,))[name]
        assert [d["frame"] for d in lines] == list(range(1, 9))  # every frame once, in order
        assert quality["chunks"] == [{"index": 0, "first": 1, "last": 5}, {"index": 1, "first": 4, "last": 8}]
        assert (tmp_path / name / "quality.png").stat().st_size > 0
    # both workers did some of the work, each chunk once
    facts = [c for t in report["takes"] if t["name"] in GOOD for c in t["chunks"] if c["kind"] == "chunk"]
    assert sorted((c["index"], c["first"]) for c in facts) == [(0, 1), (0, 1), (1, 4), (1, 4)]
    assert len({c["pid"] for c in facts}) == 2
    assert all(c["threads"] == max(1, host_cores() // 2) for c in facts)
    # the failing take: reported with its chunk and reason, nothing written, the others went on
    bad = next(t for t in report["takes"] if t["name"] == "bad")
    assert "chunk 0 (frames 1-4)" in bad["reason"] and "voxel model is empty" in bad["reason"]
    assert not (tmp_path / "bad").exists()
    saved = json.loads((tmp_path / "batch.json").read_text())
    assert _status(saved) == _status(report)


def test_a_killed_worker_costs_nothing(batch, reference, cluster, tmp_path):
    ref_out, _ = reference
    flags = tmp_path / "flags"
    flags.mkdir()
    out = tmp_path / "out"
    killed = {}

    def killer():
        deadline = time.monotonic() + 120
        while not (flags / "started").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.2)  # the pid is written before the file is closed
        pid = int((flags / "started").read_text())
        killed["pid"] = pid
        os.kill(pid, signal.SIGKILL)  # while it holds chunk 1 of take a

    thread = threading.Thread(target=killer, daemon=True)
    try:
        thread.start()
        hook = functools.partial(hold_first_attempt, str(flags), "a", 1)
        report = run_batch(batch, out, DaskRunner(cluster, hook=hook, timeout=TIMEOUT), SETTINGS)
    finally:
        (flags / "release").touch()
        thread.join(timeout=10)
    assert "pid" in killed  # the chunk was held and its worker killed
    assert _status(report) == {"a": "done", "b": "done", "bad": "failed"}
    assert outputs(out, GOOD) == outputs(ref_out, GOOD)
    a = next(t for t in report["takes"] if t["name"] == "a")
    chunks = [c for c in a["chunks"] if c["kind"] == "chunk"]
    assert sorted(c["index"] for c in chunks) == [0, 1]  # taken once each
    rerun = next(c for c in chunks if c["index"] == 1)
    assert rerun["pid"] != killed["pid"]  # it ran again elsewhere
    frames = [d["frame"] for d in outputs(out, ("a",))["a"][0]]
    assert frames == list(range(1, 9))


def test_an_unreachable_scheduler_is_one_clear_error():
    with pytest.raises(HandHullError, match="cannot reach the Dask scheduler tcp://127.0.0.1:9"):
        open_client("tcp://127.0.0.1:9", timeout=2)
