"""``python -m engine track``: track a mask sequence frame to frame -> ``poses.jsonl`` (deg / mm).

The run is :class:`engine.tracking.sequence.SequenceJob`, the file :mod:`engine.tracking.records`;
this module reads and checks every option and input first (every frame of every camera must
exist), then shows a progress bar on stderr (on a terminal only, once the first frame is under
way), prints one warning line on stderr for every frame that looks lost (its record says
``"lost": true``) and, on Ctrl-C or a failure in mid-run, keeps the frames done followed by a stop
record (:mod:`engine.tracking.records`) and exits with 130 or 2.
"""

from __future__ import annotations

import json
import sys

from ..errors import HandHullError
from ..tracking.quality import LOST_OUTSIDE, LOST_RESIDUAL_MM
from ..tracking.sequence import RECOVERY
from .common import add_rig_args, load_rig, load_rig_cameras

#: The options of each temporal filter (argparse dests).
FILTER_OPTIONS = {"one-euro": ("min_cutoff", "beta", "rate"), "savgol": ("window", "order")}


def solver_option(text: str):
    """``"max_iter=200"`` -> ("max_iter", 200): the value is JSON when it parses, else a string."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise HandHullError(f"--option must look like NAME=VALUE (e.g. max_iter=200), got {text!r}")
    from ..jsonio import loads

    try:
        json.loads(value)
    except (ValueError, RecursionError):  # not JSON (a JSONDecodeError is a ValueError): a string
        return key, value
    return key, loads(value, HandHullError, f"--option {key}")


def add_command(sub) -> None:
    s = sub.add_parser(
        "track",
        help="track a mask sequence frame to frame -> poses.jsonl",
        description="Carve and fit every frame of a mask sequence, each frame starting from "
        "the previous estimate; write one pose per line with its quality.",
    )
    add_rig_args(s, auto=True)
    s.add_argument("--cameras", required=True, help="cameras.json")
    s.add_argument("--masks", required=True, help="folder of <camera name>/<frame:06d>.png masks")
    s.add_argument("--frames", required=True, help="frame range START-END (inclusive), e.g. 1-240")
    s.add_argument("--level", type=int, default=8, help="octree level, 1-10 (default 8: 2 mm voxels)")
    s.add_argument(
        "--partial", choices=("keep", "drop"), default="keep", help="partial leaves (default keep)"
    )
    s.add_argument("--init", default=None, help="start pose file of the first frame (default: rest pose)")
    s.add_argument("--solver", default=None, help="fitting method (default: engine.fitting's default)")
    s.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="solver option, repeatable (e.g. --option max_iter=200); values are JSON",
    )
    s.add_argument(
        "--recover",
        choices=RECOVERY,
        default="last_good",
        help="re-fits of a lost frame (default last_good: the last good frame, then rest fingers)",
    )
    s.add_argument(
        "--lost-outside",
        type=float,
        default=LOST_OUTSIDE,
        metavar="FRACTION",
        help="a fit of the hull alone (torque) looks lost above this share of vertices outside "
        f"(default {LOST_OUTSIDE}); a fit of the silhouettes has its own rule",
    )
    s.add_argument(
        "--lost-residual",
        type=float,
        default=LOST_RESIDUAL_MM,
        metavar="MM",
        help=f"... or above this RMS distance to the hull (default {LOST_RESIDUAL_MM} mm)",
    )
    s.add_argument(
        "--filter",
        choices=("none", "one-euro", "savgol"),
        default="none",
        help="temporal filter of the output angles (default none)",
    )
    s.add_argument("--min-cutoff", type=float, default=None, help="one-euro: min cutoff, Hz (default 1)")
    s.add_argument("--beta", type=float, default=None, help="one-euro: speed coefficient (default 0.05)")
    s.add_argument("--rate", type=float, default=None, help="one-euro: frames per second (default 30)")
    s.add_argument("--window", type=int, default=None, help="savgol: window, odd frames (default 7)")
    s.add_argument("--order", type=int, default=None, help="savgol: polynomial order (default 2)")
    s.add_argument(
        "--adapt-shape",
        type=int,
        default=0,
        metavar="N",
        help="first estimate the hand's shape (engine shape) over the first N frames (at least 3; "
        "best a calibration motion: open and spread, then a slow fist), then track every frame "
        "with it frozen (default 0: the rig as given)",
    )
    s.add_argument("--shape-out", default=None, help="with --adapt-shape: also write the shape's rig file")
    s.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    s.add_argument("--out", required=True, help="poses.jsonl to write (one pose per line)")
    s.set_defaults(func=run)


def filter_params(args) -> dict:
    """The filter options given, refusing one that does not belong to ``--filter``."""
    names = FILTER_OPTIONS.get(args.filter, ())
    given = {
        k: getattr(args, k)
        for k in ("min_cutoff", "beta", "rate", "window", "order")
        if getattr(args, k) is not None
    }
    wrong = sorted(set(given) - set(names))
    if wrong:
        raise HandHullError(f"--{wrong[0].replace('_', '-')} does not apply to --filter {args.filter}")
    return given


def _ctrl_c(e) -> bool:
    """Is ``e`` Ctrl-C: a KeyboardInterrupt, or the SystemError numba raises when the interrupt
    lands while a kernel calls back into Python (its cause chain holds the KeyboardInterrupt)."""
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def _close_bar(bar) -> None:
    if bar is not None:
        bar.close()


def adapt_shape(args, cams, frames, rig):
    """``--adapt-shape N``: the shape over the first N frames (:func:`engine.shape.fit_shape`),
    printed; returns the rig to track with and a function that writes it (``--shape-out``), to be
    called once every other input has been checked."""
    from pathlib import Path

    from ..capture.masks import load_masks
    from ..shape import fit_shape, write_rig
    from ..shape.fit import MIN_FRAMES

    n = args.adapt_shape
    if not args.adapt_shape:
        raise HandHullError("--shape-out needs --adapt-shape N")
    if n < MIN_FRAMES or n > len(frames):
        raise HandHullError(f"--adapt-shape {n}: give {MIN_FRAMES} to {len(frames)} (the frames tracked)")
    if args.shape_out is not None:
        out = Path(args.shape_out)
        if (
            out.suffix != ".toml"
            or out.exists()
            or not (out.parent if str(out.parent) else Path(".")).is_dir()
        ):
            raise HandHullError(f"--shape-out {out}: give a new .toml file in an existing folder")
    masks = [load_masks(args.masks, cams, frame=f) for f in frames[:n]]
    res = fit_shape(
        masks,
        cams,
        base=args.rig,
        side=args.side,
        hand_length_mm=rig.hand_length_mm,
        forearm=rig.has_forearm,
        level=args.level,
    )
    print(f"shape over frames {frames[0]}-{frames[n - 1]}:\n{res.summary()}")

    def save():  # called once every other input has been checked: a refusal leaves no rig file
        if args.shape_out is not None:
            write_rig(res.shape, args.shape_out, comment=f"HandHull rig fitted by track --adapt-shape {n}")
            print(f"wrote {args.shape_out}")

    return res.shape.rig(args.side, rig.has_forearm, name=rig.name), save


def run(args) -> None:
    from ..capture.frames import parse_frame_range
    from ..model.forearm import with_forearm
    from ..model.pose import load_pose
    from ..tracking.records import PosesWriter
    from ..tracking.sequence import SequenceJob

    cams = load_rig_cameras(args.cameras)  # fisheye cameras as their virtual pinholes
    frames = parse_frame_range(args.frames)
    rig = load_rig(args, mode="off")  # the job applies --forearm, decided on the first frame's masks
    forearm = args.forearm
    options = dict(solver_option(o) for o in args.option)  # checked before the shape's fit
    save_shape = None
    if args.adapt_shape or args.shape_out:  # the forearm decided here: the shape is fitted with it
        from ..capture.border import forearm_rig
        from ..capture.masks import load_masks

        rig, save_shape = adapt_shape(
            args, cams, frames, forearm_rig(rig, args.forearm, load_masks(args.masks, cams, frame=frames[0]))
        )
        forearm = None  # the adapted rig as it is
    init = None
    if args.init is not None:
        if rig.optional_links and forearm is not None:  # the start's wrist too; dropped if the arm is off
            rig = with_forearm(rig, True)
        init = load_pose(args.init, rig)
    bar = None

    def on_record(rec):
        writer.write(rec)
        if rec.lost:  # one line per lost frame, above the progress bar
            if bar is not None:
                bar.write(rec.warning(), file=sys.stderr)
            else:
                print(rec.warning(), file=sys.stderr, flush=True)

    job = SequenceJob(
        rig,
        cams,
        args.masks,
        frames,
        level=args.level,
        partial=args.partial,
        solver=args.solver,
        solver_options=options,
        init=init,
        recovery=args.recover,
        lost_outside=args.lost_outside,
        lost_residual_mm=args.lost_residual,
        filter=None if args.filter == "none" else args.filter,
        filter_params=filter_params(args),
        on_record=on_record,
        forearm=forearm,
    )
    rig = job.rig
    writer = PosesWriter(args.out, rig)  # checks the output path; creates nothing yet
    if save_shape is not None:
        save_shape()
    try:
        while True:
            more = job.step()
            if bar is None and not args.no_progress:
                # after the first step: the first frame's fit has checked the solver options
                from tqdm import tqdm

                bar = tqdm(total=len(frames), unit="frame", file=sys.stderr, dynamic_ncols=True, disable=None)
            if bar is not None:
                rec = job.records[-1] if job.records else None
                bar.update(job.frames_done - bar.n)
                if rec is not None:
                    bar.set_postfix(
                        frame=rec.frame,
                        out=f"{100 * rec.outside_fraction:.2f}%",
                        lost=int(sum(r.lost for r in job.records)),
                        refresh=False,
                    )
            if not more:
                break
    except (KeyboardInterrupt, SystemError) as e:
        if not _ctrl_c(e):
            _close_bar(bar)
            writer.close("error", f"{type(e).__name__}: {e}")
            raise
        job.finish()  # a delaying filter writes its last frames
        _close_bar(bar)
        writer.close("interrupted", "Ctrl-C")
        raise KeyboardInterrupt(f"interrupted: {writer.count} frames written to {args.out}") from None
    except HandHullError as e:
        _close_bar(bar)
        done = writer.count
        writer.close("error", str(e))
        if done:
            raise type(e)(
                f"{e} (the {done} frames done are in {args.out}, ending with a stop record)"
            ) from None
        raise
    except BaseException as e:
        _close_bar(bar)
        writer.close("error", f"{type(e).__name__}: {e}")
        raise
    _close_bar(bar)
    writer.close()
    res = job.result()
    n_lost, n_rec = int(res.lost.sum()), int(res.recovered.sum())
    print(
        f"tracked {len(res.records)} frames at level {args.level} in {res.elapsed_s:.1f} s "
        f"({res.fps:.1f} fps); {n_lost} lost, {n_rec} recovered; mean {100 * res.outside.mean():.2f}% of "
        f"the hand's surface outside; forearm {'on' if rig.has_forearm else 'off'}; wrote {args.out}"
    )
