"""From videos to animation in one call: :func:`run_pipeline` (behind ``python -m engine run``).

The stages, each the engine's own function: calibration from the board videos
(:class:`engine.cameras.calib.detect.FolderDetection`, the steps behind ``detect_folder``, and
:func:`~engine.cameras.calib.calibrate`, or the cameras given), the background of the learn
method (:meth:`.stream.StreamingCutter.learn`), then cutting and tracking together, frame by
frame (:class:`.stream.StreamingCutter` feeding :class:`engine.tracking.sequence.SequenceJob`;
``poses.jsonl`` by :class:`engine.tracking.records.PosesWriter`), then the fit-quality plot and
the contact sheet (:mod:`.report`). The run record (:mod:`.record`) is rewritten after every
stage.

Every input is checked before anything is written: the videos folder and its videos, the cameras
(given or the board videos), which must name the same cameras as the videos, the plates, the
board, the rig, the start pose, the frames (every one in every video), the output folder (new, or
``force``). Ctrl-C keeps what is done: the frames tracked (``poses.jsonl`` ends with a stop
record), their quality plot, and a run record whose ``stopped`` says where; the
:class:`KeyboardInterrupt` is raised again with a one-line message.

Outputs in ``out``: ``cameras.json`` (+ ``calibration.json``, the calibration report, when
calibrated), ``masks/`` (``write_masks``), ``poses.jsonl``, ``poses.bvh`` (``bvh``),
``keypoints.csv`` (or ``.npy``, ``.npz``: ``keypoints``), ``quality.png``, ``quality.csv``,
``sheet.png``, ``run.json``.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from ..errors import CameraError, HandHullError, MaskError
from .record import RunRecord, file_entry

RECORD = "run.json"


def _stderr(msg) -> None:
    print(msg, file=sys.stderr, flush=True)


def _bar(enabled, total, desc, position=0):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(
        total=total,
        desc=desc,
        unit="view" if desc == "detect" else "frame",
        file=sys.stderr,
        position=position,
        disable=None,
        leave=True,
    )


def _video_sources(v):
    from ..capture.silhouettes import find_sources

    folder = v["videos"]
    if not folder.is_dir():
        raise MaskError(f"videos folder {folder} not found (one video per camera, <camera>.avi or .mp4)")
    sources = find_sources(folder, v["offsets"])
    if any(s.kind == "single" for s in sources.values()):
        raise MaskError(f"{folder} holds single images: a run needs one video (or frame sequence) per camera")
    return sources


def _match(names, videos, what):
    """Refuse cameras that do not match the videos one to one."""
    missing = [n for n in names if n not in videos]
    extra = [n for n in videos if n not in names]
    if missing or extra:
        why = f"camera {missing[0]!r} has no video" if missing else f"the video of {extra[0]!r} has no camera"
        raise CameraError(
            f"{what} has {len(names)} cameras but the videos folder holds {len(videos)} videos: {why} "
            f"(cameras: {', '.join(names) or 'none'}; videos: {', '.join(videos)})"
        )


def _frames(v, sources) -> list:
    have = {n: s.frames() for n, s in sources.items()}
    empty = [n for n, h in have.items() if not h]
    if empty:
        raise MaskError(f"the video of camera {empty[0]!r} holds no frame (after its offset)")
    last = min(len(h) for h in have.values()) - 1
    frames = list(range(last + 1)) if v["frames"] is None else list(v["frames"])
    if frames[-1] > last:
        short = min(have, key=lambda n: len(have[n]))
        raise MaskError(
            f"frames {frames[0]}-{frames[-1]}: the video of camera {short!r} has frames 0-{last} only "
            "(after its offset): give frames within every video"
        )
    return frames


def _inputs(v, sources, config) -> dict:
    inputs = {"videos": {n: file_entry(s.path) for n, s in sources.items() if s.path.is_file()}}
    if v["plates"] is not None and v["method"] == "plate":
        from ..capture.silhouettes import IMAGE_SUFFIXES

        inputs["plates"] = {}
        for n in sources:
            p = next(v["plates"] / f"{n}{s}" for s in IMAGE_SUFFIXES if (v["plates"] / f"{n}{s}").is_file())
            inputs["plates"][n] = file_entry(p)
    if v["board_videos"] is not None:
        inputs["board_videos"] = {
            p.parent.name: file_entry(p) for p in sorted(v["board_videos"].glob("*/*")) if p.is_file()
        }
    for key in ("board", "cameras", "init"):
        if v[key] is not None:
            inputs[key] = file_entry(v[key])
    if config is not None:
        inputs["config"] = file_entry(config)
    return inputs


def _params(v):
    from ..capture.silhouettes import SilhouetteParams

    p = SilhouetteParams(method=v["method"])
    names = {
        "threshold": "threshold",
        "blur": "blur_px",
        "key": "key",
        "key_threshold": "key_threshold",
        "open": "open_px",
        "close": "close_px",
        "components": "components",
        "min_area": "min_area",
        "learner": "learner",
        "var_threshold": "var_threshold",
    }
    kw = {field: v[k] for k, field in names.items() if v[k] is not None}
    kw.update(fill_holes=v["fill"], refine_edges=v["refine"])
    from dataclasses import replace

    return replace(p, **kw).checked()


def _check_sizes(v, sources, first, cams, plates) -> None:
    """Refuse, up front, videos whose image size is not their camera's, their plate's or their
    board video's (read from the first frame of each)."""
    sizes = {n: s.read(first).shape[1::-1] for n, s in sources.items()}
    if v["board_videos"] is not None:
        from ..cameras.calib import camera_views

        for n in sources:
            view = next(camera_views(v["board_videos"] / n, 1, v["board_offsets"].get(n, 0)), None)
            if view is not None and view[1].shape[1::-1] != sizes[n]:
                w, h = view[1].shape[1::-1]
                raise CameraError(
                    f"camera {n!r}: its board video is {w}x{h} but its video {sizes[n][0]}x{sizes[n][1]}"
                )
    for c in cams or ():
        if sizes[c.name] != (c.width, c.height):
            w, h = sizes[c.name]
            raise CameraError(f"camera {c.name!r} is {c.width}x{c.height} but its video is {w}x{h}")
    for n, plate in plates.items():
        if plate.shape[1::-1] != sizes[n]:
            raise MaskError(
                f"camera {n!r}: its clean plate is {plate.shape[1]}x{plate.shape[0]} but its video is "
                f"{sizes[n][0]}x{sizes[n][1]}: shoot the plate with the same camera and size"
            )


def check_run(v: dict, config=None) -> dict:
    """Every input and the output folder checked (module doc) -> the pieces the run needs."""
    from ..capture.silhouettes import load_plates
    from ..io.atomic import check_output
    from ..model.rig import load_rig

    out = check_output(v["out"], "dir")
    if out.is_dir() and any(out.iterdir()) and not v["force"]:
        raise HandHullError(f"output folder {out} is not empty: give a new one, or force = true (--force)")
    sources = _video_sources(v)
    names = list(sources)
    board = cams = None
    if v["cameras"] is not None:
        from ..cameras.camera import load_cameras

        cams = load_cameras(v["cameras"])
        _match([c.name for c in cams], names, f"cameras file {v['cameras']}")
        cams = sorted(cams, key=lambda c: names.index(c.name))
    else:
        from ..cameras.calib import load_board

        folder = v["board_videos"]
        if not folder.is_dir():
            raise HandHullError(f"board videos folder {folder} not found (<camera>/<one video> each)")
        _match(sorted(p.name for p in folder.iterdir() if p.is_dir()), names, f"board videos folder {folder}")
        board = load_board(v["board"])
    params = _params(v)
    plates = load_plates(v["plates"], names) if params.method == "plate" else {}
    frames = _frames(v, sources)
    _check_sizes(v, sources, frames[0], cams, plates)
    rig = load_rig(v["rig"], side=v["side"], hand_length_mm=v["hand_length"])
    init = None
    if v["init"] is not None:
        from ..model.forearm import with_forearm
        from ..model.pose import load_pose

        if rig.optional_links:
            rig = with_forearm(rig, True)
        init = load_pose(v["init"], rig)
    if not 1 <= v["level"] <= 10:
        raise HandHullError(f"level must be 1..10, got {v['level']}")
    return {
        "out": out,
        "sources": sources,
        "names": names,
        "cameras": cams,
        "board": board,
        "params": params,
        "plates": plates,
        "frames": frames,
        "rig": rig,
        "init": init,
        "inputs": _inputs(v, sources, config),
    }


def _calibrate(v, run, record, out):
    from ..cameras.calib import DEFAULT_MIN_CORNERS, DEFAULT_MIN_VIEWS, calibrate
    from ..cameras.calib.detect import FolderDetection
    from ..cameras.camera import save_cameras

    t0 = time.perf_counter()
    if run["cameras"] is not None:
        cams = run["cameras"]
        save_cameras(out / "cameras.json", cams)
        record.stage("calibration", "given", cameras=len(cams))
        return cams
    record.stage("calibration", "running")
    job = FolderDetection(v["board_videos"], run["board"], v["every"], v["board_offsets"])
    bar = _bar(v["progress"], job.total or None, "detect")
    try:
        while job.step():
            if bar is not None:
                bar.update(job.done - bar.n)
    finally:
        if bar is not None:
            bar.close()
    dets, sizes = job.result()
    res = calibrate(
        dets,
        sizes,
        run["board"],
        world=v["world"],
        world_view=v["world_view"],
        min_corners=DEFAULT_MIN_CORNERS if v["min_corners"] is None else v["min_corners"],
        min_views=DEFAULT_MIN_VIEWS if v["min_views"] is None else v["min_views"],
        fix_k3=not v["k3"],
        zero_distortion=not v["distortion"],
        refine_intrinsics=v["refine_intrinsics"],
    )
    by_name = {c.name: c for c in res.cameras}
    cams = [by_name[n] for n in run["names"]]
    save_cameras(out / "cameras.json", cams)
    from ..io.atomic import write_text

    write_text(out / "calibration.json", json.dumps(res.to_dict(), indent=1) + "\n")
    record.output("calibration", out / "calibration.json")
    record.stage(
        "calibration", "done", seconds=round(time.perf_counter() - t0, 3), rms_px=res.to_dict()["rms_px"]
    )
    return cams


def run_pipeline(values: dict, command=(), config=None, log=_stderr) -> dict:
    """Run every stage (module doc) with the resolved options ``values``
    (:func:`engine.pipeline.options.resolve`) -> the run record's data. ``log`` gets the
    warning line of every lost frame (default: stderr)."""
    from ..tracking.records import PosesWriter
    from ..tracking.sequence import SequenceJob
    from .options import jsonable
    from .report import contact_sheet_of, quality_plot, write_image, write_quality_csv
    from .stream import StreamingCutter

    v = values
    run = check_run(v, config)
    out, frames = run["out"], run["frames"]
    poses_path = out / "poses.jsonl"
    out.mkdir(parents=True, exist_ok=True)
    record = RunRecord(out / RECORD, command, run["inputs"], jsonable(v))
    record.save()
    stage, job, writer, cutter, bars = "calibration", None, None, None, []
    try:
        cams = _calibrate(v, run, record, out)
        record.output("cameras", out / "cameras.json")
        k = min(v["sheet_frames"], len(frames))
        keep = sorted({frames[int(i)] for i in np.linspace(0, len(frames) - 1, k).round()}) if k else []
        params = run["params"]
        cut_bar = None
        cutter = StreamingCutter(
            cams,
            run["sources"],
            params,
            run["plates"],
            out / "masks" if v["write_masks"] else None,
            keep,
            on_cut=lambda f: cut_bar is not None and cut_bar.update(1),
        )
        if params.method == "learn":
            stage = "learning"
            record.stage(stage, "running")
            t0 = time.perf_counter()
            learn_bar = _bar(v["progress"], len(cams) * len(frames) * max(1, params.learn_passes), "learn")
            bars.append(learn_bar)
            cutter.learn(frames, None if learn_bar is None else lambda: learn_bar.update(1))
            record.stage(stage, "done", seconds=round(time.perf_counter() - t0, 3))
        stage = "tracking"
        rig = run["rig"]
        cut_bar = _bar(v["progress"], len(frames), "cut", 0)
        track_bar = _bar(v["progress"], len(frames), "track", 1)
        bars += [cut_bar, track_bar]

        def on_record(rec):
            writer.write(rec)
            rec.fit = None  # the solver's whole result: not kept, so memory stays flat in frames
            if track_bar is not None:
                lost = int(sum(r.lost for r in job.records))
                track_bar.set_postfix(frame=rec.frame, lost=lost, refresh=False)
                track_bar.update(1)
            if rec.lost:
                if track_bar is not None:
                    track_bar.write(rec.warning(), file=sys.stderr)
                else:
                    log(rec.warning())

        job = SequenceJob(
            rig,
            cams,
            cutter,
            frames,
            level=v["level"],
            solver=v["solver"],
            init=run["init"],
            recovery=v["recover"],
            filter=None if v["filter"] == "none" else v["filter"],
            on_record=on_record,
            forearm=v["forearm"],
        )
        writer = PosesWriter(poses_path, job.rig)
        record.stage(stage, "running", frames=len(frames), first=frames[0], last=frames[-1])
        t0 = time.perf_counter()
        while job.step():
            pass
        writer.close()
        res = job.result()
        record.output("poses", poses_path)
        record.stage(
            stage,
            "done",
            frames_done=len(res.records),
            seconds=round(time.perf_counter() - t0, 3),
            lost=int(res.lost.sum()),
            recovered=int(res.recovered.sum()),
            forearm=bool(job.rig.has_forearm),
        )
        _close(bars)
        stage = "report"
        _exports(out, job.rig, res.records, v, record)
        _quality(out, res.records, record, write_quality_csv, quality_plot, write_image)
        sheet = contact_sheet_of(job.rig, cams, res.records, cutter.kept, job.surface)
        if sheet is not None:
            write_image(out / "sheet.png", sheet)
            record.output("sheet", out / "sheet.png")
        if v["write_masks"]:
            record.output("masks", out / "masks")
        record.stage(stage, "done")
        record.finish("done")
        return record.data
    except KeyboardInterrupt:
        _close(bars)
        stopped = _stop(stage, job, writer, frames, "Ctrl-C", "interrupted")
        if job is not None and job.records:
            done = job.result().records
            _exports(out, job.rig, done, v, record)
            _quality(out, done, record, write_quality_csv, quality_plot, write_image)
        record.stage(stage, "interrupted", **{k: x for k, x in stopped.items() if k != "stage"})
        record.finish("interrupted", stopped)
        done = stopped.get("frames_done", 0)
        raise KeyboardInterrupt(
            f"interrupted in {stage}: {done} frames done in {poses_path}; where it stopped: {out / RECORD}"
        ) from None
    except BaseException as e:
        _close(bars)
        reason = str(e) if isinstance(e, HandHullError) else f"{type(e).__name__}: {e}"
        stopped = _stop(stage, job, writer, frames, reason, "error")
        record.stage(stage, "error", reason=reason)
        record.finish("error", stopped)
        raise
    finally:
        if cutter is not None:
            cutter.close()
        else:
            for s in run["sources"].values():
                s.close()


def _close(bars):
    for b in bars:
        if b is not None:
            b.close()
    bars.clear()


def _stop(stage, job, writer, frames, reason, kind) -> dict:
    """Where the run stopped (the record's ``stopped``); closes the poses file with its stop record."""
    stopped = {"stage": stage, "reason": reason}
    if job is not None:
        job.finish()  # a delaying filter writes its last frames
        done = [r.frame for r in job.records]
        stopped.update(frames_done=len(done), last_frame=done[-1] if done else None)
        rest = [f for f in frames if f not in set(done)]
        stopped["next_frame"] = rest[0] if rest else None
    if writer is not None:
        writer.close(kind, reason)
    return stopped


def _exports(out, rig, records, v, record) -> None:
    """``poses.bvh`` and ``keypoints.<format>`` of the frames tracked (:mod:`engine.export`)."""
    if not records:
        return
    frames = np.array([r.frame for r in records], np.int64)
    poses = np.array([r.pose for r in records])
    if v["bvh"]:
        from ..export.bvh import write_bvh

        write_bvh(out / "poses.bvh", rig, frames, poses, unit=v["bvh_unit"], fps=v["fps"])
        record.output("bvh", out / "poses.bvh")
    if v["keypoints"] != "none":
        from ..export.keypoints import motion_keypoints, write_keypoints

        path = out / f"keypoints.{v['keypoints']}"
        write_keypoints(path, frames, motion_keypoints(rig, poses))
        record.output("keypoints", path)


def _quality(out, records, record, write_quality_csv, plot, write_image):
    write_quality_csv(out / "quality.csv", records)
    write_image(out / "quality.png", plot(records))
    record.output("quality", out / "quality.png")
    record.output("quality_table", out / "quality.csv")


def summary(data: dict) -> str:
    """One line of a finished run's record."""
    t = data["stages"].get("tracking", {})
    return (
        f"{data['status']}: {t.get('frames_done', 0)} frames tracked, {t.get('lost', 0)} lost; outputs: "
        + ", ".join(sorted(data["outputs"].values()))
    )
