"""The mutation check of issue 18 (``make mutants``): break the product on purpose, see which tests notice.

Each mutant is a small named source edit (an anchor text, which must occur exactly once, and its
replacement) applied to a copy of the repository at a git revision (``git archive``: the working
tree is never touched, uncommitted changes are not in the copy). The copy gets symlinks to the
checkout's ``.venv`` and ``build/wheels`` (so the installed-zip test builds the mutated code
without downloading its wheels again). First the union of the selected mutants' test lists runs
on the unmutated copy, where every test must pass, or a failure under a mutant would mean
nothing. Then each mutant runs its own list in its own copy (copied from the unmutated one with
its numba cache, so only the edited files recompile): a listed test that fails *catches* the
mutant, one that passes *misses* it. The table (mutant | test | role | outcome) is printed and,
with ``--markdown``, written to a file.

A test's role is ``issue`` (a test of issue 18's list that a working suite must fail on this
mutant) or ``control`` (a test expected to catch the mutant already: it proves the edit is live,
so a miss elsewhere is the test's fault, not the mutant's).

Usage::

    python tools/mutants.py                     # every mutant (slow: the photoreal and the
                                                # installed-zip tests take minutes each)
    python tools/mutants.py --list              # the mutants, their edits and tests
    python tools/mutants.py --mutant fit-returns-start --mutant retarget-copies-local
    python tools/mutants.py --mutant fit-returns-start --tests tests/engine/solvers/lm/test_fit.py::test_x
    python tools/mutants.py --skip-slow         # leave out the slow tests (the check is then incomplete)

Exit status: 0 every listed test passed unmutated and caught its mutant; 1 a test missed its
mutant (or failed unmutated, or was skipped); 2 the check could not run (an anchor not found
exactly once, a test id that does not exist, pytest failing to start).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import textwrap
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: Untracked things of the checkout the copy links to (the venv; the extension's wheel cache).
LINKS = (".venv", "build/wheels")


@dataclass(frozen=True)
class Edit:
    """Replace ``anchor`` (exactly one occurrence) in ``path`` by ``replacement``."""

    path: str
    anchor: str
    replacement: str


@dataclass(frozen=True)
class Mutant:
    name: str
    doc: str
    edits: tuple
    #: (test node id, role): role "issue" or "control" (see the module doc)
    tests: tuple = field(default=())


# -- the mutants --------------------------------------------------------------------------------

# Every fit goes through a class of engine.solvers.SOLVERS (engine.fit, make_fit, the tracker,
# Blender's operators and batch, the CLI, and the tests that build LMFit/TorqueFit directly: the
# package __init__ runs before any of its submodules is used). Patching the classes right after
# the registry covers them all with one anchor. The solver still runs its iterations (progress,
# steps and iteration counts are unchanged, so a test can only catch the mutant by its outcome),
# then reports its start pose (init, or the rest pose) with its quality evaluated at that pose.
_FIT_RETURNS_START = """

# MUTANT fit-returns-start (tools/mutants.py): every solver reports its start pose as its result.
def _mutant_returns_start(cls):
    import functools
    import inspect as _inspect

    import numpy as _np

    real_init, real_result = cls.__init__, cls.result
    signature = _inspect.signature(real_init)

    @functools.wraps(real_init)  # inspect.signature (make_fit's option check) sees the real one
    def __init__(self, *args, **kwargs):
        real_init(self, *args, **kwargs)
        init = signature.bind(self, *args, **kwargs).arguments.get("init")
        self._mutant_start = self.rig.zero_pose() if init is None else _np.array(init, _np.float64)

    def result(self):
        start = self._mutant_start.copy()
        if hasattr(self, "_q") and hasattr(self, "_cur"):  # lm: the pose and its cached objective
            self._q, self._cur = start.copy(), None
        elif hasattr(self, "q") and hasattr(self, "_evaluate"):  # torque: the pose and its cache
            self.q = start.copy()
            self._cache = self._evaluate()
        else:
            raise RuntimeError(f"mutant fit-returns-start: no pose state found on {cls.__name__}")
        return real_result(self)

    cls.__init__, cls.result = __init__, result
    if isinstance(getattr(cls, "pose", None), property):
        cls.pose = property(lambda self: self._mutant_start.copy())


for _mutant_cls in SOLVERS.values():
    _mutant_returns_start(_mutant_cls)
"""

# The export mutant: mute the armature's animation before the FBX exporter bakes it, so the file
# holds the right bones and frame range but one pose on every frame ("a static FBX").
_FBX_STATIC = """        _ad = obj.animation_data  # MUTANT fbx-static (tools/mutants.py): the animation muted
        if _ad is not None and _ad.action is not None:
            from ..core.compat import object_fcurves

            for _fc in object_fcurves(obj):
                _fc.mute = True
        with _Selected(ctx, objs):
            result = bpy.ops.export_scene.fbx(
"""

_OPS = "tests/addon/ui/test_operators.py"
_SEQ = "tests/engine/tracking/test_sequence.py"
_LM = "tests/engine/solvers/lm/test_fit.py"
_TORQUE = "tests/engine/solvers/test_torque.py"
#: tracking a subject that is not the rig while its fingers move (the issue's "never tested")
_TRUTH = "tests/engine/tracking/test_tracking_truth.py::test_tracks_a_subject_while_the_fingers_move"

MUTANTS = (
    Mutant(
        "fit-returns-start",
        "Every solver (lm and torque; single frames, tracking, Blender, CLI) returns its start pose.",
        (
            Edit(
                "engine/solvers/__init__.py",
                'SOLVERS = {"lm": LMFit, "torque": TorqueFit}\n',
                'SOLVERS = {"lm": LMFit, "torque": TorqueFit}\n' + _FIT_RETURNS_START,
            ),
        ),
        (
            (f"{_OPS}::test_estimate_frame_keys_the_pose", "issue"),
            ("tests/addon/test_extension.py::test_installed_zip_estimates_a_frame", "issue"),
            ("tests/addon/test_photoreal.py::test_end_to_end_error_close_to_synthetic", "issue"),
            (f"{_OPS}::test_estimate_range_tracks_and_keeps_the_scene", "issue"),
            (f"{_SEQ}::test_tracks_the_fingers_while_they_move", "issue"),
            (_TRUTH, "issue"),
            (f"{_LM}::test_lm_beats_torque_on_exact_silhouettes", "issue"),
            (f"{_LM}::test_hull_only_objective_tracks", "issue"),
            (f"{_TORQUE}::test_adaptive_steps_halve_on_oscillation", "issue"),
            # the batch tests that estimate (test_batch_refuses_bad_input only checks refusals)
            ("tests/addon/test_batch.py::test_batch_keys_and_saves", "issue"),
            ("tests/addon/test_batch.py::test_batch_runs_as_a_module", "issue"),
            (f"{_LM}::test_from_rest_recovers_an_open_hand", "control"),
            ("tests/addon/jobs/test_estimate.py::test_a_lost_frame_is_recovered_the_same_way", "control"),
        ),
    ),
    Mutant(
        "tracker-ignores-masks",
        "The sequence tracker carves and fits every frame against the first frame's masks.",
        (
            Edit(
                "engine/tracking/sequence.py",
                "        masks = self._first.pop(frame) if frame in self._first else self._masks(frame)\n",
                "        masks = self._masks(self.frames[0])"
                "  # MUTANT tracker-ignores-masks (tools/mutants.py)\n",
            ),
        ),
        (
            (f"{_SEQ}::test_tracks_the_fingers_while_they_move", "issue"),
            (_TRUTH, "issue"),
            (f"{_OPS}::test_estimate_range_tracks_and_keeps_the_scene", "issue"),
            (
                "tests/addon/jobs/test_estimate.py"
                "::test_an_empty_frame_fails_with_the_engines_message_and_keeps_the_rest",
                "control",
            ),
        ),
    ),
    Mutant(
        "retarget-copies-local",
        "Retargeting copies each source bone's local rotation instead of mapping it through the "
        "rest orientations.",
        (
            Edit(
                "addon/convert/retarget.py",
                "            local = _rot(chain).T @ want\n",
                "            local = _rot(np.array(source.pose.bones[mapped[name]].matrix_basis))"
                "  # MUTANT retarget-copies-local (tools/mutants.py)\n",
            ),
        ),
        (("tests/addon/convert/test_retarget.py::test_retarget_matches_world_directions", "issue"),),
    ),
    # two more rows of the table, each with the mutant its "what a do-nothing fit scores"
    # column describes
    Mutant(
        "torque-ignores-adaptive",
        "The torque method ignores adaptive=True (fixed steps always).",
        (
            Edit(
                "engine/solvers/torque.py",
                "self.max_iter, self.adaptive, self.min_step = max_iter, adaptive, float(min_step_deg)\n",
                "self.max_iter, self.adaptive, self.min_step = max_iter, False, float(min_step_deg)"
                "  # MUTANT torque-ignores-adaptive (tools/mutants.py)\n",
            ),
        ),
        ((f"{_TORQUE}::test_adaptive_steps_halve_on_oscillation", "issue"),),
    ),
    Mutant(
        "fbx-static",
        "The FBX export writes the right bones and frame range but a motionless animation.",
        (
            Edit(
                "addon/convert/export.py",
                "        with _Selected(ctx, objs):\n            result = bpy.ops.export_scene.fbx(\n",
                _FBX_STATIC,
            ),
        ),
        (("tests/addon/convert/test_export.py::test_fbx_round_trip", "issue"),),
    ),
    Mutant(
        "seam-at-first-shared-frame",
        "python -m engine takes joins chunks at the later chunk's first frame, where its global "
        "search may not have settled, instead of where the two chunks agree.",
        (
            Edit(
                "engine/batch/seams.py",
                "        frame, d = choose_seam(cur, b.records)\n",
                "        frame, d = b.records[0].frame, 0.0  # MUTANT seam-at-first-shared-frame\n",
            ),
        ),
        (
            (
                "tests/engine/batch/test_plan.py::test_seam_at_the_best_agreeing_frame_whatever_the_order",
                "issue",
            ),
            (
                "tests/engine/batch/test_takes_lm.py"
                "::test_chunks_start_with_the_search_and_the_seam_does_not_jump",
                "issue",
            ),
        ),
    ),
)

#: Tests that take minutes (Cycles renders, building and installing the extension zip).
SLOW = (
    "tests/addon/test_extension.py::test_installed_zip_estimates_a_frame",
    "tests/addon/test_photoreal.py::test_end_to_end_error_close_to_synthetic",
)

# -- the outcome plugin (loaded into the copy's pytest with -p) ---------------------------------

_PLUGIN = '''
"""Per-test outcome for tools/mutants.py: JSON {nodeid: {outcome, message, seconds}}."""
import json
import os

_OUT = {}


def pytest_runtest_logreport(report):
    rec = _OUT.setdefault(report.nodeid, {"outcome": "passed", "message": "", "seconds": 0.0})
    rec["seconds"] += report.duration
    if report.failed:
        if rec["outcome"] != "failed":
            rec["outcome"] = "failed" if report.when == "call" else "error"
            crash = getattr(report.longrepr, "reprcrash", None)
            text = crash.message if crash is not None else str(report.longrepr)
            rec["message"] = " ".join(text.split())[:160]
    elif report.skipped and rec["outcome"] == "passed":
        rec["outcome"] = "skipped"
        rec["message"] = str(report.longrepr[-1]) if isinstance(report.longrepr, tuple) else ""


def pytest_collectreport(report):
    if report.failed:  # a module that does not import: no test of it ran
        crash = getattr(report.longrepr, "reprcrash", None)
        text = crash.message if crash is not None else str(report.longrepr)
        rec = {"outcome": "collect-error", "message": text[-400:], "seconds": 0.0}
        _OUT["collect:" + report.nodeid] = rec


def pytest_sessionfinish(session):
    with open(os.environ["HANDHULL_MUTANTS_OUT"], "w", encoding="utf-8") as fh:
        json.dump(_OUT, fh)
'''


class CheckError(Exception):
    """The check cannot run (exit 2)."""


# -- copies and edits ---------------------------------------------------------------------------


def _git(*args, cwd=ROOT) -> str:
    r = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True)
    if r.returncode != 0:
        raise CheckError(f"git {' '.join(args)}: {r.stderr.strip()}")
    return r.stdout.strip()


def make_copy(rev: str, dest: Path) -> None:
    """Extract ``rev`` of the repository into ``dest`` and link the untracked tools in."""
    dest.mkdir(parents=True)
    archive = subprocess.run(["git", "archive", "--format=tar", rev], cwd=ROOT, capture_output=True)
    if archive.returncode != 0:
        raise CheckError(f"git archive {rev}: {archive.stderr.decode().strip()}")
    with tempfile.TemporaryFile() as fh:
        fh.write(archive.stdout)
        fh.seek(0)
        with tarfile.open(fileobj=fh) as tar:
            tar.extractall(dest, filter="tar")
    # this checkout's, else the main worktree's (a linked worktree often has no build/ of its own)
    common = Path(_git("rev-parse", "--path-format=absolute", "--git-common-dir"))
    for rel in LINKS:
        src = next((r / rel for r in (ROOT, common.parent) if (r / rel).exists()), None)
        if src is not None:
            link = dest / rel
            link.parent.mkdir(parents=True, exist_ok=True)
            link.symlink_to(src.resolve(), target_is_directory=True)


def _anchor_problem(mutant: Mutant, edit: Edit, text: str | None) -> str | None:
    if text is None:
        return f"{mutant.name}: {edit.path} does not exist (the code moved?)"
    n = text.count(edit.anchor)
    if n == 1:
        return None
    first = edit.anchor.strip().splitlines()[0]
    what = "not found" if n == 0 else f"found {n} times"
    return f"{mutant.name}: anchor {first!r} {what} in {edit.path} (the code moved: update tools/mutants.py)"


def check_anchors(mutants, rev: str) -> None:
    """Every edit's anchor occurs exactly once in ``rev``'s file; else CheckError naming them all."""
    problems = []
    for m in mutants:
        for e in m.edits:
            r = subprocess.run(["git", "show", f"{rev}:{e.path}"], cwd=ROOT, capture_output=True, text=True)
            problems.append(_anchor_problem(m, e, r.stdout if r.returncode == 0 else None))
    problems = [p for p in problems if p]
    if problems:
        raise CheckError("mutant anchors:\n  " + "\n  ".join(problems))


def apply_mutant(mutant: Mutant, tree: Path) -> None:
    """Apply the mutant's edits in ``tree`` (anchor exactly once, result still compiles)."""
    for e in mutant.edits:
        path = tree / e.path
        text = path.read_text(encoding="utf-8") if path.is_file() else None
        problem = _anchor_problem(mutant, e, text)
        if problem:
            raise CheckError(problem)
        new = text.replace(e.anchor, e.replacement)
        compile(new, str(path), "exec")
        path.write_text(new, encoding="utf-8")
        if e.replacement not in path.read_text(encoding="utf-8"):
            raise CheckError(f"{mutant.name}: the edit of {e.path} did not stick")


# -- running the tests --------------------------------------------------------------------------


def _matches(listed: str, nodeid: str) -> bool:
    """``listed`` (a file, a test, or a parametrised test's base id) selects ``nodeid``."""
    return nodeid == listed or nodeid.startswith(listed + "[") or nodeid.startswith(listed + "::")


def run_tests(tree: Path, ids: list, log: Path, plugin_dir: Path) -> dict:
    """Run ``ids`` with pytest in ``tree``; returns {listed id: [(nodeid, outcome, message, s)]}."""
    python = tree / ".venv" / "bin" / "python"
    if not python.exists():
        python = Path(sys.executable)
    out = log.with_suffix(".json")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(plugin_dir), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["HANDHULL_MUTANTS_OUT"] = str(out)
    cmd = [
        str(python),
        "-m",
        "pytest",
        "-p",
        "no:cacheprovider",
        "-q",
        "-rA",
        "-p",
        "_mutants_outcomes",
        *ids,
    ]
    t0 = time.perf_counter()
    with open(log, "w", encoding="utf-8") as fh:
        fh.write(" ".join(cmd) + "\n\n")
        fh.flush()
        code = subprocess.run(cmd, cwd=tree, env=env, stdout=fh, stderr=subprocess.STDOUT).returncode
    print(f"  pytest exit {code} in {time.perf_counter() - t0:.0f} s; log {log}", flush=True)
    if code not in (0, 1) or not out.is_file():  # 2 interrupted/usage, 4 id not found, 5 none ran
        tail = "".join(log.read_text(encoding="utf-8").splitlines(True)[-15:])
        raise CheckError(f"pytest exit {code} in {tree}:\n{tail}")
    outcomes = json.loads(out.read_text(encoding="utf-8"))
    broken = {n: r["message"] for n, r in outcomes.items() if r["outcome"] == "collect-error"}
    if broken:  # not a catch: the copy (or a mutated module) does not import
        raise CheckError(f"collection failed in {tree} (see {log}): {broken}")
    found = {}
    for listed in ids:
        rows = [
            (n, r["outcome"], r["message"], r["seconds"]) for n, r in outcomes.items() if _matches(listed, n)
        ]
        if not rows:
            raise CheckError(f"{listed}: no such test ran (renamed? see {log})")
        found[listed] = rows
    return found


# -- the table ----------------------------------------------------------------------------------


def verdict(mutant: str | None, outcome: str, baseline_ok: bool) -> tuple:
    """(text, ok) of one row: the unmutated copy must pass; a mutant must make the test fail."""
    if mutant is None:
        return ("passes", True) if outcome == "passed" else (f"FAILS UNMUTATED ({outcome})", False)
    if not baseline_ok:
        return (f"no verdict ({outcome}; fails unmutated)", False)
    if outcome in ("failed", "error"):
        return (f"caught ({outcome})", True)
    if outcome == "passed":
        return ("MISSED (passed)", False)
    return (f"MISSED ({outcome})", False)


def format_table(rows: list) -> str:
    """Markdown table of (mutant, test, role, verdict, seconds, message) rows."""
    lines = ["| mutant | test | role | outcome | s | failure |", "|---|---|---|---|---|---|"]
    for m, test, role, text, secs, msg in rows:
        msg = msg.replace("|", "\\|")
        lines.append(f"| {m} | `{test}` | {role} | {text} | {secs:.0f} | {msg} |")
    return "\n".join(lines)


def describe(mutants) -> str:
    out = []
    for m in mutants:
        out.append(f"{m.name}: {m.doc}")
        for e in m.edits:
            out.append(f"  edit {e.path}: {e.anchor.strip().splitlines()[0]!r}")
        for t, role in m.tests:
            out.append(f"  {role:8s} {t}{'  (slow)' if t in SLOW else ''}")
    return "\n".join(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python tools/mutants.py",
        description="The mutation check of issue 18: which tests catch a broken product.",
    )
    p.add_argument("--list", action="store_true", help="print the mutants, their edits and tests")
    p.add_argument("--mutant", action="append", default=[], metavar="NAME", help="only this one (repeatable)")
    p.add_argument("--tests", nargs="+", metavar="ID", help="these test ids instead of the mutants' lists")
    p.add_argument("--rev", default="HEAD", help="git revision to copy (default HEAD; not the working tree)")
    p.add_argument("--workdir", default=None, help="where the copies go (default a new temp folder)")
    p.add_argument("--keep", action="store_true", help="keep the copies and logs")
    p.add_argument("--skip-slow", action="store_true", help="leave out the slow tests (incomplete)")
    p.add_argument("--markdown", default=None, metavar="PATH", help="also write the table to this file")
    args = p.parse_args(argv)

    names = [m.name for m in MUTANTS]
    unknown = [n for n in args.mutant if n not in names]
    if unknown:
        p.error(f"unknown mutant {unknown[0]!r}; mutants: {', '.join(names)}")
    chosen = [m for m in MUTANTS if not args.mutant or m.name in args.mutant]
    if args.list:
        print(describe(chosen))
        return 0

    def tests_of(m):
        tests = [(t, "given") for t in args.tests] if args.tests else list(m.tests)
        return [(t, r) for t, r in tests if not (args.skip_slow and t in SLOW)]

    work = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="handhull-mutants-"))
    work.mkdir(parents=True, exist_ok=True)
    plugin_dir = work / "plugin"
    plugin_dir.mkdir(exist_ok=True)
    (plugin_dir / "_mutants_outcomes.py").write_text(textwrap.dedent(_PLUGIN), encoding="utf-8")
    rows = []
    try:
        commit = _git("rev-parse", args.rev)
        check_anchors(chosen, commit)
        union = list(dict.fromkeys(t for m in chosen for t, _ in tests_of(m)))
        subject = _git("log", "-1", "--format=%s", commit)
        print(f"revision {commit[:12]} ({subject}); work in {work}", flush=True)
        base = work / "unmutated"
        if base.exists():
            shutil.rmtree(base)
        make_copy(commit, base)
        print(f"unmutated: {len(union)} test ids", flush=True)
        base_res = run_tests(base, union, work / "unmutated.log", plugin_dir)
        base_ok = {}
        for t in union:
            for nodeid, outcome, msg, secs in base_res[t]:
                text, ok = verdict(None, outcome, True)
                base_ok[nodeid] = ok
                rows.append(("(none)", nodeid, "-", text, secs, "" if ok else msg))
        for m in chosen:
            tests = tests_of(m)
            if not tests:
                continue
            tree = work / ("mutant_" + m.name.replace("-", "_"))  # an identifier: the root is a package
            if tree.exists():
                shutil.rmtree(tree)
            shutil.copytree(base, tree, symlinks=True)  # keeps mtimes: numba's cache stays valid
            apply_mutant(m, tree)
            print(f"{m.name}: {len(tests)} test ids", flush=True)
            res = run_tests(tree, [t for t, _ in tests], work / f"{m.name}.log", plugin_dir)
            for t, role in tests:
                for nodeid, outcome, msg, secs in res[t]:
                    text, ok = verdict(m.name, outcome, base_ok.get(nodeid, False))
                    rows.append((m.name, nodeid, role, text, secs, msg if outcome != "passed" else ""))
            if not args.keep:
                shutil.rmtree(tree)
    except CheckError as e:
        print(f"error: {e}", file=sys.stderr)
        if rows:
            print(format_table(rows))
        return 2
    finally:
        if not args.keep:
            shutil.rmtree(work / "unmutated", ignore_errors=True)

    table = format_table(rows)
    print()
    print(table)
    bad = [r for r in rows if r[3].startswith(("FAILS", "MISSED", "no verdict"))]
    summary = f"{len(bad)} of {len(rows)} rows not as they must be" if bad else "every mutant caught"
    if args.skip_slow:
        summary += " (slow tests left out: incomplete)"
    print(f"\n{summary}; logs in {work}")
    if args.markdown:
        Path(args.markdown).write_text(f"revision {commit[:12]}\n\n{table}\n\n{summary}\n", encoding="utf-8")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
