"""``python -m engine bench WHAT``: run one benchmark of :mod:`engine.bench` and print its table."""

from __future__ import annotations

import argparse

from ..bench.accuracy import DEFAULT_OUT, INITS, NOISES, SOLVERS
from ..bench.subjects import DEFAULT_OUT as SUBJECTS_OUT
from ..bench.subjects import FOREARM_MODES, HELD_OUT_SEED, MODELS, POSE_MIX, SUBJECT_KINDS
from ..bench.subjects import INITS as SUBJECT_INITS
from ..errors import HandHullError
from ..synth.poses import ALL_CLASSES

#: The benchmarks, in the order of ``--help``.
BENCHMARKS = (
    "simulate",
    "carve",
    "policy",
    "track",
    "load",
    "takes",
    "accuracy",
    "peer",
    "pipeline",
    "calib",
)


def add_command(sub) -> None:
    s = sub.add_parser("bench", help="benchmarks that print tables (not tests)")
    s.add_argument("what", choices=BENCHMARKS, help="which benchmark")
    s.add_argument(
        "--repeats",
        type=int,
        default=None,
        help="simulate, carve, load: timed repeats per row (default 30, 15 and 7 rounds)",
    )
    add_accuracy_args(s)
    s.add_argument(
        "--render", default=None, metavar="DIR", help="peer: render the subject poses as shaded images"
    )
    s.add_argument(
        "--score", default=None, metavar="DIR", help="peer: score DIR/detections.json and HandHull"
    )
    s.add_argument(
        "--detections", default=None, help="peer --score: the peer's JSON (default DIR/detections.json)"
    )
    s.add_argument(
        "--lengths", type=int, nargs="+", default=None, help="pipeline: frame counts (default 60 240)"
    )
    s.add_argument("--kind", default="organic", choices=SUBJECT_KINDS, help="peer --render: subject kind")
    s.add_argument(
        "--part",
        choices=("all", "accuracy", "scale"),
        default="all",
        help="calib: the rendered rigs' accuracy table, the scale table, or both",
    )
    s.set_defaults(func=run)


def _kinds(text: str) -> tuple:
    """``--subjects``: comma-separated kinds, or ``all``."""
    if text.strip() == "all":
        return SUBJECT_KINDS
    kinds = tuple(k.strip() for k in text.split(",") if k.strip())
    bad = [k for k in kinds if k not in SUBJECT_KINDS]
    if bad or not kinds:
        raise argparse.ArgumentTypeError(
            f"{text!r}: unknown kind {bad[0] if bad else ''!r}; "
            f"give some of {','.join(SUBJECT_KINDS)} (comma-separated) or all"
        )
    return kinds


def add_accuracy_args(p) -> None:
    """Options of ``bench accuracy`` (the bench subparser's). Defaults left at None are resolved
    per mode: the rig's pose set (no ``--subjects``) or the subject rows (``--subjects``)."""
    p.add_argument(
        "--poses", type=int, default=None, help="accuracy: poses (default 105; 21 per kind with --subjects)"
    )
    p.add_argument(
        "--cameras",
        type=int,
        nargs="+",
        default=None,
        help="accuracy: layouts (camera counts; default 4 6 8, or 8); track: camera counts (default 8)",
    )
    p.add_argument(
        "--levels",
        type=int,
        nargs="+",
        default=None,
        help="accuracy: octree levels (default 6 7 8 9, or 8); track: levels (default 7 8 9)",
    )
    p.add_argument("--noises", nargs="+", choices=NOISES, default=None, help="accuracy: noise conditions")
    p.add_argument("--solvers", nargs="+", choices=SOLVERS, default=None, help="accuracy: solvers")
    p.add_argument(
        "--inits",
        nargs="+",
        choices=SUBJECT_INITS,
        default=None,
        help="accuracy: start poses (default rest track)",
    )
    p.add_argument("--seed", type=int, default=None, help="accuracy: pose and noise seed (default 0)")
    p.add_argument(
        "--held-out",
        action="store_true",
        help=f"accuracy: use the held-out seed {HELD_OUT_SEED} (for reported tables; never tune on it)",
    )
    p.add_argument("--out", default=None, help="accuracy: folder for CSV and PNG files")
    p.add_argument(
        "--subjects",
        type=_kinds,
        default=None,
        metavar="KINDS",
        help=f"accuracy: subject rows instead, for these kinds ({','.join(SUBJECT_KINDS)} or all)",
    )
    p.add_argument(
        "--models",
        nargs="+",
        choices=tuple(MODELS),
        default=None,
        help="accuracy --subjects: the rigs the fit uses (default: the rig file at the hand's length)",
    )
    p.add_argument(
        "--forearm",
        nargs="+",
        choices=FOREARM_MODES,
        default=None,
        help="accuracy --subjects: forearm modes of the fit, as fit --forearm (default off: the hand alone)",
    )
    p.add_argument(
        "--classes",
        nargs="+",
        choices=ALL_CLASSES,
        default=None,
        help="accuracy --subjects: pose classes, cycled (default two natural poses to one of the others)",
    )
    p.add_argument(
        "--mask-noise-px",
        type=int,
        default=None,
        help="accuracy --subjects: outline noise of the subjects' masks in pixels (default 1)",
    )


def _seed(args) -> int:
    if args.held_out and args.seed is not None:
        raise HandHullError(f"give --seed or --held-out, not both (--held-out is seed {HELD_OUT_SEED})")
    return HELD_OUT_SEED if args.held_out else (0 if args.seed is None else args.seed)


def _one(values, default, name):
    if values is None:
        return default
    if len(values) != 1:
        raise HandHullError(f"--subjects runs one {name}: give one value, e.g. --{name}s {default}")
    return values[0]


def run_accuracy(args) -> None:
    """``bench accuracy``: the rig's pose set over the condition grid, or the subject rows."""
    seed = _seed(args)
    if args.subjects is not None:
        from ..bench.subjects import run_subjects

        if args.noises is not None:
            raise HandHullError("--noises is for the rig's pose set; with --subjects give --mask-noise-px")
        run_subjects(
            kinds=args.subjects,
            n_poses=21 if args.poses is None else args.poses,
            seed=seed,
            models=tuple(args.models or ("default",)),
            forearms=tuple(args.forearm or ("off",)),
            inits=tuple(args.inits or ("rest", "track")),
            solvers=tuple(args.solvers or ("lm",)),
            classes=tuple(args.classes or POSE_MIX),
            n_cameras=_one(args.cameras, 8, "camera"),
            level=_one(args.levels, 8, "level"),
            noise_px=1 if args.mask_noise_px is None else args.mask_noise_px,
            out=SUBJECTS_OUT if args.out is None else args.out,
        )
        return
    for name in ("models", "forearm", "classes", "mask_noise_px"):
        if getattr(args, name) is not None:
            raise HandHullError(
                f"--{name.replace('_', '-')} is an option of the subject rows: add --subjects KINDS"
            )
    if args.inits is not None and "truth" in args.inits:
        raise HandHullError("the start 'truth' is an option of the subject rows: add --subjects KINDS")
    from ..bench import accuracy

    accuracy.run(
        n_poses=105 if args.poses is None else args.poses,
        cameras=tuple(args.cameras or (4, 6, 8)),
        levels=tuple(args.levels or (6, 7, 8, 9)),
        noises=tuple(args.noises or NOISES),
        solvers=tuple(args.solvers or SOLVERS),
        inits=tuple(args.inits or INITS),
        seed=seed,
        out=DEFAULT_OUT if args.out is None else args.out,
    )


def run_peer(args) -> None:
    """``bench peer --render DIR`` or ``--score DIR`` (:mod:`engine.bench.peer`)."""
    from ..bench import peer

    if (args.render is None) == (args.score is None):
        raise HandHullError("bench peer: give --render DIR or --score DIR (make bench-peer runs both)")
    if args.render is not None:
        peer.render_peer_views(
            args.render,
            kind=args.kind,
            n_poses=24 if args.poses is None else args.poses,
            seed=_seed(args),
            classes=None if args.classes is None else tuple(args.classes),
            n_cameras=_one(args.cameras, 8, "camera"),
        )
        return
    peer.score_peer(
        args.score,
        detections=args.detections,
        init=_one(args.inits, "rest", "init"),
        forearm=_one(args.forearm, "auto", "forearm"),
        level=_one(args.levels, 8, "level"),
        noise_px=1 if args.mask_noise_px is None else args.mask_noise_px,
    )


def run(args) -> None:
    if args.repeats is not None and args.repeats < 1:
        raise HandHullError(f"--repeats must be at least 1, got {args.repeats}")
    repeats = {} if args.repeats is None else {"repeats": args.repeats}  # else each one's default
    if args.what == "simulate":
        from ..bench.simulate import bench_simulate

        bench_simulate(**repeats)
    elif args.what == "carve":
        from ..bench.carve import print_bench

        print_bench(**repeats)
    elif args.what == "policy":
        from ..bench.carve import print_policy_table, run_policy_table

        print_policy_table(run_policy_table())
    elif args.what == "track":
        from ..bench.track import print_table, run_bench_track

        kw = {} if args.levels is None else {"levels": tuple(args.levels)}
        for n in args.cameras or (None,):
            print_table(run_bench_track(**kw) if n is None else run_bench_track(cameras=n, **kw))
    elif args.what == "load":
        from ..bench.load import print_bench_load

        print_bench_load(**({} if args.repeats is None else {"rounds": args.repeats}))
    elif args.what == "takes":
        from ..bench.takes import print_table, run_bench_takes

        print_table(run_bench_takes())
    elif args.what == "accuracy":
        run_accuracy(args)
    elif args.what == "peer":
        run_peer(args)
    elif args.what == "pipeline":
        from ..bench.pipeline import CAMERAS, LENGTHS, LEVEL, print_table, run_bench_pipeline

        lengths = tuple(args.lengths or LENGTHS)
        if min(lengths) < 2:
            raise HandHullError("--lengths: give frame counts of at least 2, e.g. --lengths 60 240")
        print_table(
            run_bench_pipeline(
                lengths, _one(args.cameras, CAMERAS, "camera"), _one(args.levels, LEVEL, "level"), args.out
            )
        )
    elif args.what == "calib":
        from ..bench.calib import run_calib_bench

        run_calib_bench(
            seed=0 if args.seed is None else args.seed,
            accuracy=args.part in ("all", "accuracy"),
            scale=args.part in ("all", "scale"),
        )
