"""Driving a batch: check each take, cut it into chunks, run them, stitch, write: :func:`run_batch`.

Each take is checked on its own first (its cameras, every mask of every frame, its rig, the
forearm decided once on its first frame's masks); a take that fails the check, a chunk that
raises (an empty hull, an unreadable mask, a worker that died too often) or a bridge that fails
fails that take only: it is reported with the reason, writes nothing, and the other takes go on.
A take is stitched (:mod:`.seams`) and written (:mod:`.outputs`) as soon as its last chunk is in,
so a batch stopped half way keeps the takes finished. Chunks of every take are submitted at once;
the order in which they finish does not change any output.
"""

from __future__ import annotations

import pickle
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..errors import HandHullError
from .plan import CHUNK, OVERLAP, ChunkSpec, chunk_bounds


@dataclass(frozen=True)
class Settings:
    """What every chunk of the batch shares (the ``takes`` command's options)."""

    level: int = 8
    partial: str = "keep"
    solver: str | None = None
    options: tuple = ()
    chunk: int = CHUNK
    overlap: int = OVERLAP


@dataclass
class TakeOutcome:
    """One take's fate: ``status`` "done" or "failed" (``reason``), its quality summary when done
    and its chunks' run facts (seconds, bytes, where they ran)."""

    name: str
    status: str = "pending"
    reason: str = ""
    summary: dict = field(default_factory=dict)
    chunks: list = field(default_factory=list)

    def as_dict(self) -> dict:
        d = {"name": self.name, "status": self.status}
        if self.reason:
            d["reason"] = self.reason
        if self.summary:
            d["frames"] = self.summary["frames"]
            d["lost"] = self.summary["lost"]
            d["seams"] = len(self.summary["seams"])
            d["bridged"] = sum(1 for s in self.summary["seams"] if s["bridge_frames"])
        d["chunks"] = self.chunks
        return d


def prepare(take, settings: Settings):
    """Check ``take``'s inputs -> (rig, list of ChunkSpec, chunk bounds); raises HandHullError."""
    from ..cameras.camera import load_cameras
    from ..capture.border import forearm_rig
    from ..capture.masks import check_sequence, load_masks
    from ..model.rig import load_rig

    cams = load_cameras(take.cameras)
    if not Path(take.masks).is_dir():
        raise HandHullError(f"masks folder {take.masks} not found")
    check_sequence(take.masks, cams, list(take.frames))
    base = load_rig(take.rig, side=take.side, hand_length_mm=take.hand_length)
    first = load_masks(take.masks, cams, frame=take.frames[0]) if take.forearm == "auto" else None
    rig = forearm_rig(base, take.forearm, first)
    bounds = chunk_bounds(len(take.frames), settings.chunk, settings.overlap)
    specs = [
        ChunkSpec(
            take=take.name,
            index=i,
            frames=tuple(take.frames[a:b]),
            cameras=str(take.cameras),
            masks=str(take.masks),
            rig=take.rig,
            side=take.side,
            hand_length=take.hand_length,
            forearm="on" if rig.has_forearm else "off",
            level=settings.level,
            partial=settings.partial,
            solver=settings.solver,
            options=settings.options,
        )
        for i, (a, b) in enumerate(bounds)
    ]
    return rig, specs, bounds


def _message(e) -> str:
    text = " ".join(str(e).split())
    return text if isinstance(e, HandHullError) else f"{type(e).__name__}: {text}"


def _frame_s(records) -> float:
    if not records:
        return 0.0
    return float(sorted(r.carve_ms + r.fit_ms for r in records)[len(records) // 2]) / 1000.0


def _facts(res) -> dict:
    return {
        "index": res.index,
        "kind": res.kind,
        "first": res.frames[0] if res.frames else None,
        "frames": len(res.frames),
        "seconds": round(res.seconds, 3),
        # the first frame (a chunk's global search) and the median of the others, for the benchmark
        "first_frame_s": round(_frame_s(res.records[:1]), 4),
        "frame_s": round(_frame_s(res.records[1:]), 4),
        "mask_bytes": res.mask_bytes,
        "result_bytes": len(pickle.dumps(res)),
        "host": res.host,
        "pid": res.pid,
        "threads": res.threads,
    }


def run_batch(takes, out, runner, settings: Settings | None = None, on_take=None) -> dict:
    """Run every take of ``takes`` (:func:`engine.batch.plan.load_batch`) on ``runner``
    (:mod:`.cluster`) into the folder ``out`` -> the run report (also ``out/batch.json``).

    ``on_take(outcome)`` is called as each take ends (done or failed), in the order they end.
    """
    from ..io.atomic import check_output
    from .outputs import write_report, write_take
    from .seams import stitch

    settings = Settings() if settings is None else settings
    out = check_output(out, "dir")
    for take in takes:
        check_output(out / take.name, "dir")
    t0 = time.perf_counter()
    outcomes = {t.name: TakeOutcome(t.name) for t in takes}
    plans, specs = {}, []

    def fail(name, reason):
        outcomes[name].status, outcomes[name].reason = "failed", reason
        if on_take is not None:
            on_take(outcomes[name])

    for take in takes:
        try:
            rig, chunk_specs, bounds = prepare(take, settings)
        except (HandHullError, OSError) as e:
            fail(take.name, _message(e))
            continue
        chunk_specs = [replace(s, threads=runner.threads) for s in chunk_specs]
        plans[take.name] = (take, rig, chunk_specs, bounds, {})
        specs += chunk_specs

    def finish(name):
        take, rig, chunk_specs, bounds, done = plans[name]

        def bridge(after, init, frames, until):
            spec = replace(
                chunk_specs[after], kind="bridge", frames=frames, init=tuple(init), until=until, index=after
            )
            res = runner.one(spec)
            outcomes[name].chunks.append(_facts(res))
            return res

        records, seams = stitch(list(done.values()), bridge)
        outcomes[name].summary = write_take(out / name, take, rig, records, seams, bounds)
        outcomes[name].status = "done"
        if on_take is not None:
            on_take(outcomes[name])

    try:
        _collect(runner.run(specs), outcomes, plans, fail, finish)
    except TimeoutError:
        pass  # the takes not finished are failed below
    for o in outcomes.values():
        if o.status == "pending":
            fail(o.name, "not finished within the batch's timeout")
    elapsed = time.perf_counter() - t0
    frames = sum(o.summary.get("frames", 0) for o in outcomes.values())
    for o in outcomes.values():
        o.chunks.sort(key=lambda c: (c["kind"], c["index"], c["first"] or 0))
    report = {
        "workers": runner.workers,
        "threads": [list(t) for t in runner.threads],
        "chunk": settings.chunk,
        "overlap": settings.overlap,
        "level": settings.level,
        "elapsed_s": round(elapsed, 3),
        "frames": frames,
        "frames_per_s": round(frames / elapsed, 3) if elapsed > 0 else None,
        "takes": [outcomes[t.name].as_dict() for t in takes],
    }
    write_report(out / "batch.json", report)
    return report


def _collect(results, outcomes, plans, fail, finish) -> None:
    """Take each chunk's result as it comes; finish a take when its last chunk is in."""
    for spec, res, err in results:
        name = spec.take
        if outcomes[name].status != "pending":
            continue  # a take that failed already: its other chunks' results are dropped
        if err is not None:
            a, b = spec.frames[0], spec.frames[-1]
            fail(name, f"chunk {spec.index} (frames {a}-{b}): {_message(err)}")
            continue
        done = plans[name][4]
        if spec.index in done:  # pragma: no cover (each task's result arrives once)
            continue
        done[spec.index] = res
        outcomes[name].chunks.append(_facts(res))
        if len(done) == len(plans[name][2]):
            try:
                finish(name)
            except Exception as e:  # bad input, an OS error, a bridge's worker failures: this take only
                fail(name, _message(e))
