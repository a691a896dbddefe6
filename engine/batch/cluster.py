"""Running chunks: on Dask distributed (:class:`DaskRunner`) or in this process (:class:`InProcess`).

The only module of the engine that imports Dask, and only inside :func:`open_client`, so that the
engine, its other commands and the Blender extension (which bundles no Dask wheel,
``tools/build_extension.py``) never load it. ``open_client()`` starts an in-process
``LocalCluster`` (nothing to install or start: worker processes on this machine, one task thread
each); ``open_client("tcp://HOST:8786")`` joins a running scheduler (``dask scheduler`` there,
``dask worker tcp://HOST:8786 --nthreads 1`` on every machine; the workers must see the masks and
cameras under the same paths, e.g. a shared file system).

A worker that dies (killed, out of memory, its machine gone) loses the task it was running; the
scheduler runs it again on another worker (a task whose workers died more than Dask's
``distributed.scheduler.allowed-failures``, 3 by default, fails with ``KilledWorker``, and its take
fails). A chunk is a pure function of its spec, so a re-run gives the same result, and each chunk's
result is taken once by its key, so nothing is lost or duplicated.

Both runners give ``run(specs)``: an iterator of ``(spec, result, error)`` in the order chunks
finish (the caller must not depend on it), and ``one(spec)``: one chunk's result or its error.
"""

from __future__ import annotations

import os
import socket

from ..errors import HandHullError
from .chunk import run_chunk

#: The pin of requirements.txt, for the message when Dask is missing.
DASK_PIN = "dask[distributed]==2026.11.0"


def host_cores() -> int:
    """Cores this process may use (its CPU affinity where the OS tells, else the CPU count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (macOS, Windows)
        return os.cpu_count() or 1


def open_client(scheduler: str | None = None, workers: int | None = None, timeout: float = 30.0):
    """(client, cluster or None): a ``LocalCluster`` of ``workers`` processes (default: the cores)
    with one task thread each, or the scheduler at ``scheduler``; refuses within ``timeout`` s."""
    try:
        import logging

        from distributed import Client, LocalCluster
    except ImportError:
        raise HandHullError(
            f"python -m engine takes needs Dask distributed: pip install '{DASK_PIN}' (requirements.txt)"
        ) from None
    if scheduler is not None:
        try:
            return Client(scheduler, timeout=timeout), None
        except (OSError, TimeoutError, ValueError) as e:
            raise HandHullError(f"cannot reach the Dask scheduler {scheduler}: {e}") from None
    n = host_cores() if workers is None else workers
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=logging.ERROR,
    )
    try:
        return Client(cluster, timeout=timeout), cluster
    except BaseException:
        cluster.close()
        raise


def close_client(client, cluster) -> None:
    """Close the client and, when we started it, the cluster."""
    client.close()
    if cluster is not None:
        cluster.close()


def threads_plan(client) -> tuple:
    """``((host, numba threads per worker process), ...)``: each host's cores shared evenly among
    its worker processes (at least 1), so that the workers do not oversubscribe the cores."""
    hosts = client.run(socket.gethostname)
    cores = client.run(host_cores)
    per_host: dict = {}
    for addr, host in hosts.items():
        per_host.setdefault(host, []).append(cores[addr])
    return tuple(sorted((h, max(1, min(c) // len(c))) for h, c in per_host.items()))


class DaskRunner:
    """Chunks as Dask tasks on ``client``; ``hook`` is passed to :func:`~.chunk.run_chunk`;
    ``timeout`` (s, None: none) bounds the wait for the whole ``run`` and for each ``one``."""

    def __init__(self, client, hook=None, timeout=None):
        self.client, self.hook, self.timeout = client, hook, timeout
        self.threads = threads_plan(client)
        self.workers = len(client.nthreads())

    def _submit(self, spec):
        return self.client.submit(run_chunk, spec, self.hook, key=spec.key, pure=False)

    def run(self, specs):
        from distributed import as_completed

        futures = {self._submit(s): s for s in specs}
        try:
            for fut in as_completed(list(futures), timeout=self.timeout):
                spec = futures[fut]
                if fut.status == "finished":
                    yield spec, fut.result(), None
                else:
                    yield spec, None, _error(fut)
                fut.release()
        finally:
            for fut in futures:
                fut.release()

    def one(self, spec):
        fut = self._submit(spec)
        try:
            return fut.result(timeout=self.timeout)
        finally:
            fut.release()


def _error(fut):
    try:
        return fut.exception()
    except Exception as e:  # a cancelled future raises instead of returning
        return e


class InProcess:
    """Chunks run one after the other in this process (``--in-process``, and the reference the
    tests compare a cluster's results with). numba keeps this process's thread count."""

    threads: tuple = ()
    workers = 0

    def __init__(self, hook=None):
        self.hook = hook

    def run(self, specs):
        for spec in specs:
            try:
                res = run_chunk(spec, self.hook)
            except Exception as e:
                yield spec, None, e
                continue
            yield spec, res, None

    def one(self, spec):
        return run_chunk(spec, self.hook)
