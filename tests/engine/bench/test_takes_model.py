"""The README's model of N machines (``bench takes``): the session's chunks, rounds and bounds."""

import math

from engine.batch.plan import CHUNK, OVERLAP, chunk_bounds
from engine.bench.takes import SESSION_FRAMES, SESSION_TAKES, model_rows


def test_the_model_counts_chunks_rounds_and_storage():
    bounds = chunk_bounds(SESSION_FRAMES, CHUNK, OVERLAP)
    n = SESSION_TAKES * len(bounds)
    length = sum(b - a for a, b in bounds) / len(bounds)
    rows = model_rows(0.5, 0.04, 20e3, 1e3, machines=(1, 8), cores=2, mb_s=100.0)
    assert [r["chunks"] for r in rows] == [n, n] and n == 1650
    chunk_s = 0.5 + (length - 1) * 0.04
    for r, machines in zip(rows, (1, 8)):
        rounds = math.ceil(n / (2 * machines))
        assert r["workers"] == 2 * machines
        assert float(r["compute h"]) == round(rounds * chunk_s / 3600, 2)
        assert float(r["storage h"]) == round(n * length * 21e3 / 100e6 / 3600, 3)
        assert r["bound"] == "compute"
    # a slow store bounds it instead
    (slow,) = model_rows(0.5, 0.04, 20e6, 1e3, machines=(64,), mb_s=1.0)
    assert slow["bound"] == "storage"
    assert float(slow["session h"]) == round(n * length * (20e6 + 1e3) / 1e6 / 3600, 2)
