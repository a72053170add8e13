"""The controller behind the service: one robot, one episode at a time, episodes on disk.

It owns the connected robot, runs each episode in its own thread, and refuses with a reason a
person can act on (:class:`Refusal` carries the HTTP status the service answers with). A client
that starts an episode must keep asking about it (any request on the episode, or a heartbeat)
within ``client_timeout_s``; when it goes silent, the episode stops the robot safely and keeps
its record (outcome ``lost_client``).

Example::

    ctl = Controller(robot, Path("episodes"), Path("policy-cache"))
    ctl.open()
    ctl.arm("alice")
    ep = ctl.start_episode({"policy": {"kind": "replay", "path": demo}, "seed": 11, "split": "train"})
    ctl.episode(ep["id"])["state"]      # "running" … "finished"
"""

from __future__ import annotations

import itertools
import json
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from robot.base import Robot, RobotError
from robot.control import EpisodeSpec, run_episode
from robot.policies import PolicyMismatch, check_policy
from robot.policy_store import PolicySourceError, resolve_policy
from robot.recording import EVENTS, SUMMARY, read_steps
from robot.safety import Refused


class Refusal(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status, self.message = status, message


class ImageTap:
    """Wraps a policy to keep the last camera frame it saw (the live view while an episode runs)."""

    def __init__(self, policy) -> None:
        self.policy, self.image = policy, None
        self.config = policy.config
        if hasattr(policy, "start_pose"):
            self.start_pose = policy.start_pose

    def reset(self) -> None:
        if hasattr(self.policy, "reset"):
            self.policy.reset()

    def predict(self, image: np.ndarray) -> np.ndarray:
        self.image = image
        return self.policy.predict(image)


@dataclass
class EpisodeRun:
    id: str
    folder: Path
    request: dict
    spec: EpisodeSpec
    client_timeout_s: float
    started: float = field(default_factory=time.time)
    last_poll: float = field(default_factory=time.monotonic)
    state: str = "running"  # running, finished, failed
    step: int = 0
    last: dict | None = None
    result: dict | None = None
    error: str | None = None
    stop: threading.Event = field(default_factory=threading.Event)
    thread: threading.Thread | None = None
    tap: ImageTap | None = None

    def view(self) -> dict:
        out = {
            "id": self.id,
            "state": self.state,
            "step": self.step,
            "max_steps": self.spec.max_steps,
            "started": self.started,
            "request": self.request,
            "error": self.error,
        }
        if self.last is not None:
            out["last_step"] = {
                k: self.last[k] for k in ("step", "t", "clipped", "dropped", "refused", "latency") if k in self.last
            }
        if self.result is not None:
            out["result"] = self.result
        return out


class Controller:
    def __init__(
        self,
        robot: Robot,
        episodes_dir: Path,
        policy_cache: Path,
        client_timeout_s: float = 30.0,
        torch_threads: int | None = 1,
    ) -> None:
        self.robot = robot
        self.torch_threads = torch_threads
        self.episodes_dir, self.policy_cache = Path(episodes_dir), Path(policy_cache)
        self.client_timeout_s = client_timeout_s
        self.runs: dict[str, EpisodeRun] = {}
        self.current: EpisodeRun | None = None
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self.counts = {"total": 0, "success": 0}

    # --- life cycle --------------------------------------------------------------------------------

    def open(self) -> None:
        self.episodes_dir.mkdir(parents=True, exist_ok=True)
        self.robot.connect()
        if self.robot.features.simulated:
            self.robot.begin_episode(seed=0, split="train")  # a scene for the live camera before any episode
        for summary in sorted(self.episodes_dir.glob(f"*/{SUMMARY}")):
            s = json.loads(summary.read_text())
            self.counts["total"] += 1
            self.counts["success"] += bool(s.get("success"))

    def close(self) -> None:
        run = self.current
        if run is not None and run.thread is not None:
            run.stop.set()
            run.thread.join(timeout=10)
        self.robot.disconnect()

    # --- operator ----------------------------------------------------------------------------------

    def status(self) -> dict:
        r = self.robot
        last = None
        if self.runs:
            last = list(self.runs.values())[-1].view()
        return {
            "driver": r.name,
            "features": r.features.to_dict(),
            "connected": r.connected,
            "armed": r.safety.armed,
            "safety": r.safety.state,
            "fault": r.fault,
            "estopped": r.safety.estopped,
            "busy": self.busy,
            "current_episode": self.current.id if self.busy else None,
            "last_episode": last,
            "episodes": dict(self.counts),
            "limits": r.safety.limits.to_dict(),
            "task": r.task,
        }

    @property
    def busy(self) -> bool:
        return self.current is not None and self.current.state == "running"

    def arm(self, who: str) -> dict:
        try:
            self.robot.arm(who)
        except (Refused, RobotError) as e:
            raise Refusal(409, str(e)) from e
        return self.status()

    def disarm(self, who: str) -> dict:
        self.robot.disarm(who)
        return self.status()

    def estop(self, who: str) -> dict:
        t = self.robot.emergency_stop(f"e-stop by {who}")
        run = self.current
        if run is not None:
            run.stop.set()
        return {"requested_at": t, **self.status()}

    def reset(self, who: str) -> dict:
        if self.busy:
            raise Refusal(409, "an episode is still stopping; reset when it has finished")
        self.robot.reset_fault(who)
        return self.status()

    # --- episodes ----------------------------------------------------------------------------------

    def start_episode(self, request: dict) -> dict:
        """Start an episode (see the service's ``EpisodeRequest`` for the fields)."""
        with self._lock:
            r = self.robot
            if self.busy:
                raise Refusal(409, f"busy: episode {self.current.id} is running; stop it or wait")
            if r.fault:
                raise Refusal(409, f"robot in fault: {r.fault}; reset the fault, then arm")
            if r.safety.estopped:
                raise Refusal(409, "e-stopped: release the e-stop (reset), then arm")
            if not r.safety.armed:
                why = f" (stopped by {r.safety.stopped})" if r.safety.stopped else ""
                raise Refusal(409, f"disarmed{why}: an operator must arm the robot before an episode")
            try:
                spec = EpisodeSpec(
                    **{
                        k: request[k]
                        for k in EpisodeSpec.__dataclass_fields__
                        if k in request and request[k] is not None
                    }
                )
            except (TypeError, ValueError) as e:
                raise Refusal(422, str(e)) from e
            task = spec.task or r.task
            try:
                resolved = resolve_policy(request["policy"], self.policy_cache, spec.rate_hz, task, self.torch_threads)
                check_policy(resolved.policy, task or resolved.policy.config.get("task"))
            except PolicyMismatch as e:
                raise Refusal(422, f"policy refused: {e}") from e
            except PolicySourceError as e:
                raise Refusal(422, str(e)) from e
            if r.features.simulated and spec.seed is None:
                raise Refusal(422, "a simulated robot needs the episode's seed (and split)")
            run_id = f"ep_{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}_{next(self._ids):04d}"
            folder = self.episodes_dir / run_id
            run = EpisodeRun(
                id=run_id,
                folder=folder,
                request=request,
                spec=spec,
                client_timeout_s=float(request.get("client_timeout_s") or self.client_timeout_s),
            )
            run.tap = ImageTap(resolved.policy)
            run.thread = threading.Thread(target=self._run, args=(run, resolved.info), name=run_id, daemon=True)
            self.runs[run_id] = run
            self.current = run
            run.thread.start()
            return run.view()

    def _run(self, run: EpisodeRun, policy_info: dict) -> None:
        def on_step(record: dict) -> None:
            run.step, run.last = record["step"] + 1, record

        def keep_going() -> bool:
            if run.step == 0 and run.last is None:  # the lease starts with the first step, not the scene build
                run.last_poll = max(run.last_poll, time.monotonic())
            return time.monotonic() - run.last_poll < run.client_timeout_s

        try:
            result = run_episode(
                self.robot,
                run.tap,
                run.spec,
                run.folder,
                stop=run.stop,
                keep_going=keep_going,
                on_step=on_step,
                policy_info=policy_info,
            )
            run.result = result.summary
            run.state = "finished"
            self.counts["total"] += 1
            self.counts["success"] += bool(result.success)
        except Exception as e:  # noqa: BLE001 - the episode fails; the service stays up and says why
            run.error, run.state = f"{type(e).__name__}: {e}", "failed"
            if self.robot.connected:
                self.robot.stop("fault", f"episode {run.id} failed: {e}")

    def _run_of(self, run_id: str) -> EpisodeRun | None:
        return self.runs.get(run_id)

    def episode(self, run_id: str) -> dict:
        run = self._run_of(run_id)
        if run is not None:
            run.last_poll = time.monotonic()
            return run.view()
        folder = self.folder(run_id)
        return {"id": run_id, "state": "finished", "result": json.loads((folder / SUMMARY).read_text())}

    def heartbeat(self, run_id: str) -> dict:
        return self.episode(run_id)

    def stop_episode(self, run_id: str) -> dict:
        run = self._run_of(run_id)
        if run is None:
            raise Refusal(404, f"no running episode {run_id}")
        run.stop.set()
        if run.thread is not None:
            run.thread.join(timeout=30)  # the loop sees the stop within a step; a scene build may be under way
        return run.view()

    def folder(self, run_id: str) -> Path:
        if not run_id.replace("_", "").isalnum():
            raise Refusal(404, f"no episode {run_id}")
        folder = self.episodes_dir / run_id
        if not folder.is_dir():
            raise Refusal(404, f"no episode {run_id}")
        return folder

    def log(self, run_id: str) -> dict:
        folder = self.folder(run_id)
        events = json.loads((folder / EVENTS).read_text()) if (folder / EVENTS).exists() else None
        return {"id": run_id, "steps": read_steps(folder), "events": events}

    def list_episodes(self) -> list[dict]:
        out = []
        for folder in sorted(p for p in self.episodes_dir.iterdir() if p.is_dir()):
            run = self.runs.get(folder.name)
            if run is not None:
                out.append({"id": run.id, "state": run.state, "outcome": (run.result or {}).get("outcome")})
                continue
            path = folder / SUMMARY
            summary = json.loads(path.read_text()) if path.exists() else {}
            out.append(
                {"id": folder.name, "state": "finished" if summary else "incomplete", "outcome": summary.get("outcome")}
            )
        return out

    def camera_image(self) -> np.ndarray:
        run = self.current
        if self.busy and run is not None and run.tap is not None and run.tap.image is not None:
            return run.tap.image
        if self.busy:
            raise Refusal(409, "the episode has not captured a frame yet")
        try:
            return self.robot.get_observation().image
        except RobotError as e:
            raise Refusal(409, str(e)) from e
