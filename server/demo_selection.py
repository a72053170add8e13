"""Which accepted demos a dataset holds: the selection an admin describes, checked, and the query
that finds them. Shared by the API (it refuses a selection that matches nothing) and the build job.

Example::

    sel = Selection.parse({"task": "push", "scenes": ["kitchen"], "since": "2026-12-01"})
    demos = accepted_demos(db, sel)
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from core.training import MISSING_GRIPPER, TrainingParamsError
from server.models import Demo, DemoStatus, Device, Task


@dataclass(frozen=True)
class Selection:
    task: str
    scenes: list[str] = field(default_factory=list)  # empty: every scene
    objects: list[str] = field(default_factory=list)  # demos with any of these objects; empty: all
    devices: list[str] = field(default_factory=list)  # device names; empty: all
    since: str | None = None  # ISO dates (uploaded at or after / before)
    until: str | None = None
    demo_ids: list[int] = field(default_factory=list)  # exactly these (still only accepted ones)

    @classmethod
    def parse(cls, data: dict[str, Any]) -> Selection:
        if not isinstance(data, dict):
            raise TrainingParamsError('the selection must be an object such as {"task": "push"}')
        unknown = set(data) - {f for f in cls.__dataclass_fields__}
        if unknown:
            raise TrainingParamsError(
                f"unknown selection fields: {', '.join(sorted(unknown))}; known: {', '.join(cls.__dataclass_fields__)}"
            )
        task = data.get("task")
        if task not in {t.value for t in Task}:
            raise TrainingParamsError(f"the selection needs a task: {', '.join(t.value for t in Task)}")
        lists = {}
        for k in ("scenes", "objects", "devices"):
            v = data.get(k) or []
            if not isinstance(v, list) or not all(isinstance(x, str) and 0 < len(x) <= 200 for x in v):
                raise TrainingParamsError(f"{k} must be a list of names")
            lists[k] = v
        ids = data.get("demo_ids") or []
        if not isinstance(ids, list) or not all(
            isinstance(i, int) and not isinstance(i, bool) and 0 < i < 2**31 for i in ids
        ):
            raise TrainingParamsError("demo_ids must be a list of demo ids")
        for k in ("since", "until"):
            if data.get(k) is not None:
                _when(data[k], k)
        return cls(task=task, demo_ids=ids, since=data.get("since"), until=data.get("until"), **lists)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def _when(value: Any, name: str) -> datetime:
    try:
        t = datetime.fromisoformat(str(value).replace("Z", "+00:00"))
    except ValueError as e:
        raise TrainingParamsError(f"{name} must be an ISO date such as 2026-12-01") from e
    return t if t.tzinfo else t.replace(tzinfo=UTC)


def accepted_demos(db: Session, sel: Selection) -> list[Demo]:
    """The accepted demos the selection describes, oldest first."""
    q = select(Demo).where(Demo.status == DemoStatus.accepted, Demo.task == Task(sel.task))
    if sel.scenes:
        q = q.where(Demo.scene.in_(sel.scenes))
    if sel.devices:
        q = q.join(Device, Demo.device_id == Device.id).where(Device.name.in_(sel.devices))
    if sel.since:
        q = q.where(Demo.created_at >= _when(sel.since, "since"))
    if sel.until:
        q = q.where(Demo.created_at < _when(sel.until, "until"))
    if sel.demo_ids:
        q = q.where(Demo.id.in_(sel.demo_ids))
    demos = list(db.scalars(q.order_by(Demo.id)))
    if sel.objects:  # a JSON list column: filtered here, portable across SQLite and PostgreSQL
        want = set(sel.objects)
        demos = [d for d in demos if want.intersection(d.objects or [])]
    return demos


@dataclass(frozen=True)
class SplitProtocol:
    """How a dataset's episodes are split (policy.snapshot.assign_splits does it)."""

    test_scenes: list[str] = field(default_factory=list)
    test_objects: list[str] = field(default_factory=list)
    test_fraction: float = 0.0
    val_fraction: float = 0.1
    seed: int = 0
    missing_gripper: str = "refuse"

    @classmethod
    def parse(cls, data: dict[str, Any] | None) -> SplitProtocol:
        data = data or {}
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise TrainingParamsError(
                f"unknown split fields: {', '.join(sorted(unknown))}; known: {', '.join(cls.__dataclass_fields__)}"
            )
        out = cls(**{**asdict(cls()), **data})
        for k in ("test_fraction", "val_fraction"):
            v = getattr(out, k)
            if not isinstance(v, int | float) or isinstance(v, bool) or not 0.0 <= v < 1.0:
                raise TrainingParamsError(f"{k} must be a fraction from 0 to below 1")
        if out.test_fraction + out.val_fraction >= 1.0:
            raise TrainingParamsError("test_fraction + val_fraction leaves nothing to train on")
        if out.missing_gripper not in MISSING_GRIPPER:
            raise TrainingParamsError(f"missing_gripper must be one of {', '.join(MISSING_GRIPPER)}")
        if not isinstance(out.seed, int) or isinstance(out.seed, bool):
            raise TrainingParamsError("seed must be a whole number")
        return out

    def to_json(self) -> dict[str, Any]:
        return asdict(self)
