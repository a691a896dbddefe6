"""``python -m tests.helpers.fuzz_report [--subprocess] [--jobs N] [--only TEXT]``: run every bad
input of :mod:`tests.helpers.fuzz_cases` and print the table of categories (issue 17), then each
case that is not ``ok`` with its first stderr line."""

from __future__ import annotations

import argparse
import collections
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from tests.helpers.fuzz import CATEGORIES, build_workspace, run_case, stderr_lines, verdict
from tests.helpers.fuzz_cases import generate


def main(argv=None) -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--subprocess", action="store_true", help="every case in its own process")
    p.add_argument("--jobs", type=int, default=1, help="parallel cases (subprocess mode)")
    p.add_argument("--only", default=None, help="cases whose name contains this")
    p.add_argument("--timeout", type=int, default=60)
    args = p.parse_args(argv)
    cases = [c for c in generate() if args.only is None or args.only in c.name]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        b = build_workspace(tmp / "base")

        def one(ic):
            i, c = ic
            return c, run_case(c, b, tmp / f"case{i}", subprocess_mode=args.subprocess, timeout=args.timeout)

        numbered = list(enumerate(cases))
        results = []
        if args.subprocess:  # (injected faults run in-process all the same)
            with ThreadPoolExecutor(args.jobs) as ex:
                results = list(ex.map(one, [ic for ic in numbered if ic[1].fault is None]))
            numbered = [ic for ic in numbered if ic[1].fault is not None]
        results += [one(ic) for ic in numbered]  # in-process: the main thread (SIGALRM timeout)
        table = collections.Counter()
        per_command = collections.defaultdict(collections.Counter)
        bad = []
        for c, res in results:
            v = verdict(res)
            table[v] += 1
            per_command[c.command][v] += 1
            if v != "ok":
                lines = stderr_lines(res["stderr"])
                bad.append((v, c.name, res["code"], len(lines), (lines[-1] if lines else "")[:150]))
    print(f"{len(cases)} cases in {time.perf_counter() - t0:.1f} s")
    print("| category | count |\n|---|---:|")
    for k in CATEGORIES:
        print(f"| {k} | {table[k]} |")
    print()
    print("| command | " + " | ".join(CATEGORIES) + " |")
    for cmd, cnt in sorted(per_command.items()):
        print(f"| {cmd} | " + " | ".join(str(cnt[k]) for k in CATEGORIES) + " |")
    for row in sorted(bad):
        print(*row, sep=" | ")


if __name__ == "__main__":
    main()
