"""Running a pipeline stage for a stored demo: the one place that writes stage status.

The stage works in a local workspace (``<data>/work/demos/<id>``); inputs missing there (a fresh
worker machine) come from the blob store, and the stage's outputs go back under the demo's
derived prefix. A stage already done is skipped, so a redelivered or retried message finishes
the work without duplicating it. A worker that dies mid-stage, or between a stage and the sending
of the next, leaves a beat that stops (``beat_at``), which the API's sweeper answers.
"""

from __future__ import annotations

import time
from datetime import timedelta
from pathlib import Path

import structlog

from core.jsonable import finite
from server.db import session_scope
from server.models import Demo, DemoStage, DemoStatus, StageStatus, utcnow
from server.settings import get_settings
from server.storage import LocalBlobStore, demo_prefix, derived_key, get_blob_store
from workers.pipeline.options import PipelineOptions
from workers.pipeline.stages import OUTPUTS, STAGES, StageContext, StageInputs

log = structlog.get_logger(__name__)
TERMINAL = (StageStatus.done, StageStatus.skipped)
RUNNING_ELSEWHERE = "running elsewhere"  # a duplicate stage task's answer: its chain stops there


class StageFailed(Exception):
    """A stage could not do its work (bad input); retrying without a change will not help."""


def workspace(demo_id: int) -> Path:
    return get_settings().work_dir / "demos" / str(demo_id)


def _fetch_inputs(store, demo: Demo, ws: Path) -> Path:
    """Make the original and earlier outputs available in ``ws``; return the video path."""
    ws.mkdir(parents=True, exist_ok=True)
    if isinstance(store, LocalBlobStore):
        video = store.path(demo.original_key)
    else:  # pragma: no cover - remote stores
        video = ws / Path(demo.original_key).name
        if not video.exists():
            video.write_bytes(store.read_bytes(demo.original_key))
    prefix = f"{demo_prefix(demo.id)}/derived/"
    for key in store.list(prefix.rstrip("/")):
        target = ws / key[len(prefix) :]
        if not target.exists():
            target.parent.mkdir(parents=True, exist_ok=True)
            with store.open(key) as src:
                target.write_bytes(src.read())
    return video


def publish_outputs(store, demo_id: int, ws: Path, stage: str) -> list[str]:
    keys = []
    for pattern in OUTPUTS[stage]:
        for path in sorted(ws.glob(pattern)):
            if path.is_file():
                key = derived_key(demo_id, *path.relative_to(ws).parts)
                with open(path, "rb") as f:
                    store.put(key, f)
                keys.append(key)
    return keys


def beating_elsewhere(demo_id: int, name: str) -> bool:
    """Stage ``name`` is running on a worker that is alive: its beat moves on within three beat
    periods. Asked by a stage task before it starts beating itself; a copy that finds the stage so
    is a second chain's (the sweeper sent it again after a hand-off beat went stale), and stops.
    A beat that does not move (a pool process killed, its message delivered again) is taken over."""
    settings = get_settings()

    def beat() -> tuple[StageStatus, object] | None:
        with session_scope() as db:
            s = db.query(DemoStage).filter_by(demo_id=demo_id, name=name).one_or_none()
            return (s.status, s.beat_at) if s is not None else None

    first = beat()
    if first is None or first[0] != StageStatus.running or first[1] is None:
        return False
    if first[1] < utcnow() - timedelta(seconds=settings.stage_stale_seconds):
        return False  # stale: its worker is gone (the sweeper would say the same)
    deadline = time.monotonic() + 3 * settings.worker_heartbeat_seconds
    while time.monotonic() < deadline:
        time.sleep(min(1.0, settings.worker_heartbeat_seconds / 2))
        now = beat()
        if now is None or now[0] != StageStatus.running:
            return False
        if now[1] is not None and now[1] > first[1]:
            return True
    return False


def run_stage(demo_id: int, name: str) -> str:
    """Run stage ``name`` of demo ``demo_id``; returns what happened (done, skipped, ...)."""
    settings = get_settings()
    with session_scope() as db:
        demo = db.get(Demo, demo_id)
        if demo is None:
            return "missing"
        stage = next((s for s in demo.stages if s.name == name), None)
        if stage is None or stage.status in TERMINAL:
            return "already done"
        if demo.status in (DemoStatus.rejected,):
            return "rejected"
        stage.status, stage.progress, stage.error = StageStatus.running, 0.0, None
        stage.beat_at = utcnow()  # beating from the start (workers.heartbeat.StageBeat goes on)
        stage.attempts += 1
        stage.started_at = utcnow()
        demo.status = DemoStatus.processing
        device = demo.device
        mask_key = device.mask_key if device else None
        intrinsics = device.intrinsics if device else None
        distortion = device.distortion if device else None
        intrinsics_size = (device.width, device.height) if device else None

    store = get_blob_store(settings.storage_dir)
    ws = workspace(demo_id)
    with session_scope() as db:
        demo = db.get(Demo, demo_id)
        video = _fetch_inputs(store, demo, ws)
    mask = None
    if mask_key:
        mask = ws / "device_mask.png"
        mask.write_bytes(store.read_bytes(mask_key))

    last = [0.0]

    def progress(fraction: float, message: str) -> None:
        now = time.monotonic()
        if now - last[0] < 1.0 and fraction < 1.0:
            return  # one database write a second is plenty for a progress bar
        last[0] = now
        with session_scope() as db:
            s = db.query(DemoStage).filter_by(demo_id=demo_id, name=name).one()
            s.progress = max(0.0, min(1.0, fraction))

    finger_model, finger_model_name = settings.finger_model, None
    if name == "fingers":  # the newest accepted detector, else DEMOAT_FINGER_MODEL
        from workers.fingers.job import model_for_pipeline

        finger_model, finger_model_name = model_for_pipeline()
    inputs = StageInputs(
        video=video,
        mask=mask,
        intrinsics=intrinsics,
        distortion=distortion,
        intrinsics_size=intrinsics_size,
        finger_model=finger_model,
        finger_model_name=finger_model_name,
    )
    ctx = StageContext(ws, inputs, PipelineOptions.from_settings(settings), progress)
    started = time.perf_counter()
    try:
        summary = finite(STAGES[name](ctx))
        keys = publish_outputs(store, demo_id, ws, name)
        _record_success(demo_id, name, summary, keys, time.perf_counter() - started)
    except Exception as e:
        _record_failure(demo_id, name, e)
        raise StageFailed(f"{name}: {e}") from e
    log.info("stage.done", demo_id=demo_id, stage=name)
    return "skipped" if "skipped" in summary else "done"


def _record_success(demo_id: int, name: str, summary: dict, keys: list[str], seconds: float) -> None:
    with session_scope() as db:
        demo = db.get(Demo, demo_id)
        stage = next(s for s in demo.stages if s.name == name)
        skipped = "skipped" in summary
        stage.status = StageStatus.skipped if skipped else StageStatus.done
        stage.progress = 1.0
        stage.finished_at = utcnow()
        stage.outputs = {
            "keys": len(keys),
            "seconds": round(seconds, 3),
            **{k: v for k, v in summary.items() if k not in ("flags", "metrics", "video")},
        }
        if name == "probe":
            demo.video = summary["video"]
        elif name == "actions":
            demo.scale = summary["scale"]
        elif name == "quality":
            demo.quality = {"metrics": summary["metrics"], "flags": summary["flags"]}
            demo.flag_count = len(summary["flags"])
        if all(s.status in TERMINAL for s in demo.stages):
            demo.status = DemoStatus.needs_review
            demo.failed_stage = demo.failure_reason = None
        else:
            # The hand-off beat: Celery sends the chain's next stage only after this task returns.
            # Should the worker die in between, the next stage would wait for ever; with a beat and
            # no task beating it, the API's sweeper sends it again (server/queue.py). The stage
            # task clears it once the next link is sent (:func:`handed_off`).
            nxt = min(
                (s for s in demo.stages if s.status == StageStatus.pending), key=lambda s: s.position, default=None
            )
            if nxt is not None:
                nxt.beat_at = utcnow()


def handed_off(demo_id: int, name: str) -> None:
    """Stage ``name`` is done and Celery has sent the next: that one's hand-off beat (see
    ``_record_success``) goes. Only that one: a later stage may hold a hand-off of its own."""
    with session_scope() as db:
        demo = db.get(Demo, demo_id)
        done = next((s for s in demo.stages if s.name == name), None) if demo is not None else None
        if done is None:
            return
        later = [s for s in demo.stages if s.position > done.position]
        nxt = min(later, key=lambda s: s.position, default=None)
        if nxt is not None and nxt.status == StageStatus.pending:
            nxt.beat_at = None


def _record_failure(demo_id: int, name: str, exc: BaseException) -> None:
    with session_scope() as db:
        demo = db.get(Demo, demo_id)
        stage = next(s for s in demo.stages if s.name == name)
        stage.status = StageStatus.failed
        stage.error = f"{type(exc).__name__}: {exc}"
        stage.finished_at = utcnow()
        demo.status = DemoStatus.failed
        demo.failed_stage = name
        demo.failure_reason = f"{name} failed: {exc}"
    log.warning("stage.failed", demo_id=demo_id, stage=name, error=str(exc))
