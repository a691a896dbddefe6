"""``python -m engine warmup``: compile every numba kernel now (or load them from the cache).

After it, the first ``fit`` or ``track`` of a fresh install starts without compiling. It prints
``compiling kernels (first run only)`` on stderr when it compiles (as every command does) and the
seconds it took.
"""

from __future__ import annotations


def add_command(sub) -> None:
    s = sub.add_parser("warmup", help="compile every numba kernel now (the first run's cost, paid ahead)")
    s.set_defaults(func=run)


def run(args) -> None:
    from ..warmup import warm_all

    seconds = warm_all()
    print(f"kernels ready in {seconds:.1f} s")
