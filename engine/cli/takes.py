"""``python -m engine takes``: track many takes, long ones in overlapping chunks, on Dask.

(Named ``takes``, not ``batch``: ``python -m addon.batch`` is already the headless *Estimate
Range* of one Blender scene.) The batch file and the chunks are :mod:`engine.batch.plan`'s, the
seams :mod:`engine.batch.seams`', the outputs :mod:`engine.batch.outputs`'. By default the chunks
run on an in-process Dask ``LocalCluster`` (``--workers`` processes, default one per core);
``--scheduler tcp://HOST:8786`` runs them on a running cluster instead, ``--in-process`` without
Dask, one after the other. Dask is imported only here, when the command runs.

One line per take on stdout as it ends; a take that fails prints one ``error:`` line on stderr and
the others go on; the exit code is 2 when any take failed (``OUT/batch.json`` says which and why).
"""

from __future__ import annotations

import sys

from ..errors import HandHullError
from .track import solver_option


def add_command(sub) -> None:
    from ..batch.plan import CHUNK, OVERLAP

    s = sub.add_parser(
        "takes",
        help="track many takes (long ones in overlapping chunks) on Dask -> OUT/<take>/poses.jsonl",
        description="Track every take of a batch file, each long take in overlapping chunks that "
        "start with the global search and are joined where they agree, on a Dask cluster (an "
        "in-process LocalCluster by default). Writes OUT/<take>/poses.jsonl, quality.json and "
        "quality.png per take, and OUT/batch.json.",
    )
    s.add_argument(
        "batch", help='batch file (JSON: {"defaults": {...}, "takes": [{"name", "masks", "frames", ...}]})'
    )
    s.add_argument("--out", required=True, help="output folder (one subfolder per take)")
    s.add_argument("--level", type=int, default=8, help="octree level, 1-10 (default 8: 2 mm voxels)")
    s.add_argument(
        "--partial", choices=("keep", "drop"), default="keep", help="partial leaves (default keep)"
    )
    s.add_argument("--solver", default=None, help="fitting method (default: the engine's default, lm)")
    s.add_argument(
        "--option", action="append", default=[], metavar="NAME=VALUE", help="solver option, repeatable"
    )
    s.add_argument("--chunk", type=int, default=CHUNK, help=f"frames per chunk (default {CHUNK})")
    s.add_argument(
        "--overlap", type=int, default=OVERLAP, help=f"frames consecutive chunks share (default {OVERLAP})"
    )
    where = s.add_mutually_exclusive_group()
    where.add_argument(
        "--workers", type=int, default=None, help="LocalCluster worker processes (default: one per core)"
    )
    where.add_argument(
        "--scheduler", default=None, metavar="tcp://HOST:8786", help="a running Dask scheduler"
    )
    where.add_argument(
        "--in-process", action="store_true", help="no Dask: the chunks one after the other here"
    )
    s.add_argument(
        "--timeout",
        type=float,
        default=None,
        metavar="S",
        help="on a cluster: give up on the takes not done after S seconds (they fail)",
    )
    s.set_defaults(func=run)


def _line(o) -> str:
    if o.status == "failed":
        return f"{o.name}: failed: {o.reason}"
    q = o.summary
    bridged = sum(1 for s in q["seams"] if s["bridge_frames"])
    return (
        f"{o.name}: {q['frames']} frames in {len(q['chunks'])} chunks, {q['lost']} lost, "
        f"{len(q['seams'])} seams ({bridged} bridged)"
    )


def run(args) -> None:
    from ..batch.plan import chunk_bounds, load_batch
    from ..batch.run import Settings, run_batch
    from ..io.atomic import check_output

    takes = load_batch(args.batch)
    settings = Settings(
        level=args.level,
        partial=args.partial,
        solver=args.solver,
        options=tuple(solver_option(o) for o in args.option),
        chunk=args.chunk,
        overlap=args.overlap,
    )
    chunk_bounds(args.chunk + 1, args.chunk, args.overlap)  # refuses a bad --chunk / --overlap now
    if not 1 <= args.level <= 10:
        raise HandHullError(f"--level must be 1 to 10, got {args.level}")
    if args.workers is not None and args.workers < 1:
        raise HandHullError(f"--workers must be at least 1, got {args.workers}")
    if args.timeout is not None and not args.timeout > 0:
        raise HandHullError(f"--timeout must be a positive number of seconds, got {args.timeout}")
    check_output(args.out, "dir")

    def on_take(o):
        if o.status == "failed":
            print(f"error: {_line(o)}", file=sys.stderr, flush=True)
        else:
            print(_line(o), flush=True)

    client = cluster = None
    if args.in_process:
        from ..batch.cluster import InProcess

        runner = InProcess()
    else:
        from ..batch.cluster import DaskRunner, open_client

        client, cluster = open_client(args.scheduler, args.workers)
    try:
        if client is not None:
            runner = DaskRunner(client, timeout=args.timeout)
        report = run_batch(takes, args.out, runner, settings, on_take=on_take)
    finally:
        if client is not None:
            from ..batch.cluster import close_client

            close_client(client, cluster)
    failed = [t for t in report["takes"] if t["status"] == "failed"]
    print(
        f"{len(report['takes']) - len(failed)} of {len(report['takes'])} takes done, {report['frames']} "
        f"frames in {report['elapsed_s']:.1f} s ({report['frames_per_s'] or 0:.1f} fps) on "
        f"{report['workers'] or 'no'} workers; wrote {args.out}/batch.json"
    )
    if failed:
        raise HandHullError(
            f"{len(failed)} of {len(report['takes'])} takes failed: "
            + ", ".join(t["name"] for t in failed)
            + f" (reasons above and in {args.out}/batch.json)"
        )
