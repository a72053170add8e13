"""The control loop: camera → policy → step length and gripper → safety → driver, recorded.

Two modes:

- ``stepwise`` (the paper's way): observe, act, wait until the motion is done, repeat. The robot's
  time advances one period per step however long inference takes.
- ``streaming``: a fixed-rate clock; each action is stamped with its observation's capture time
  and dropped (the robot holds for that period) when it is ready later than one period after it.

An episode ends on success (simulation only, from privileged state), max steps, an operator stop,
an e-stop, the watchdog (no command within the limits' stop time, or a client that stopped
polling), a stuck tool, a fault, a driver's refusal (an unreachable target) or an error (a policy
or driver that raised: the robot is stopped and the record kept). Every step logs its latencies
per stage (capture, inference, safety, command), and the episode is recorded (``robot.recording``).

Example::

    spec = EpisodeSpec(task="push", seed=3, split="heldout", max_steps=120, rate_hz=10)
    result = run_episode(robot, ReplayPolicy.from_episode(demo, 10), spec, "episodes/e1")
    result.outcome, result.success        # ("success", True)
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from core.action import GRIPPER, ROTATION_6D, TRANSLATION, Action
from core.geometry import matrix_from_rot6d
from robot.base import Robot, RobotError, RobotFault
from robot.policies import Policy, check_policy
from robot.recording import EpisodeRecorder
from robot.safety import Refused

MODES = ("stepwise", "streaming")
DEFAULT_STEP_M = 0.01  # when neither the request nor the policy knows its metric step
STAGES = ("capture_s", "inference_s", "safety_s", "command_s")


@dataclass
class EpisodeSpec:
    task: str | None = None  # None: the robot's own (simulation) or the policy's
    seed: int | None = None  # simulation: the scene, as `demoat sim record --seed`
    split: str = "heldout"
    max_steps: int = 200
    step_length_m: float | None = None  # None: from the policy's config (see step_length)
    # a predicted translation shorter than this (normalised units) is lengthened to it, its direction
    # kept (None: as predicted): a one-frame policy that starts from rest reads the demonstrators'
    # slow first steps in its own start and stalls there
    min_step_norm: float | None = None
    mode: str = "stepwise"
    rate_hz: float = 10.0
    gripper_close: float = 0.6  # hysteresis: close at or above, open at or below gripper_open
    gripper_open: float = 0.4
    start_from_policy: bool = True  # an oracle replay starts where its demonstration did
    record_video: bool = True

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, not {self.mode!r}")
        if not 0.5 <= self.rate_hz <= 100:
            raise ValueError("rate_hz must lie in 0.5..100")
        if self.max_steps < 1:
            raise ValueError("max_steps must be at least 1")
        if not 0 <= self.gripper_open <= self.gripper_close <= 1:
            raise ValueError("need 0 <= gripper_open <= gripper_close <= 1")
        if self.step_length_m is not None and self.step_length_m <= 0:
            raise ValueError("step_length_m must be positive")
        if self.min_step_norm is not None and not 0 <= self.min_step_norm <= 1:
            raise ValueError("min_step_norm must lie in 0..1 (normalised units)")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class EpisodeResult:
    outcome: str  # success max_steps operator_stop estop watchdog lost_client stuck fault driver_refused error
    success: bool | None
    steps: int
    folder: str
    summary: dict = field(default_factory=dict)


class GripperHysteresis:
    """Closed at ``p >= close``, open at ``p <= open``, unchanged in between (no chatter)."""

    def __init__(self, close: float = 0.6, open_: float = 0.4, state: int = 0) -> None:
        self.close, self.open, self.state = close, open_, int(state)

    def __call__(self, p: float) -> int:
        if p >= self.close:
            self.state = 1
        elif p <= self.open:
            self.state = 0
        return self.state


def step_length(requested: float | None, policy_config: dict, max_step_m: float) -> tuple[float, str]:
    """The metres one unit of normalised translation means, never above the safety limit.

    In order: the request's; the policy's ``median_metric_step_m / median_step_norm`` (so a step of
    the training data's median normalised length moves the data's median metric step: training
    divides each trajectory by its largest step, which makes normalised steps shorter than one);
    the policy's ``median_metric_step_m`` or ``median_step_m`` alone; a small default.
    """
    metric = policy_config.get("median_metric_step_m") or policy_config.get("median_step_m")
    norm = policy_config.get("median_step_norm")
    if requested is not None:
        length, source = float(requested), "request"
    elif metric and norm:
        length, source = float(metric) / float(norm), "policy median_metric_step_m / median_step_norm"
    elif metric:
        length, source = float(metric), "policy median metric step"
    else:
        length, source = DEFAULT_STEP_M, "default"
    if length > max_step_m:
        return max_step_m, f"{source}, capped at the safety limit"
    return length, source


def to_action(
    vector: np.ndarray, length_m: float, gripper: GripperHysteresis, min_step_norm: float | None = None
) -> Action:
    """A policy's output ``[dx/L, rot6d, p(closed)]`` as a metric action; with ``min_step_norm``, a
    translation shorter than it (normalised units) lengthened to it in its own direction.

    >>> g = GripperHysteresis()
    >>> a = to_action(np.array([0.01, 0, 0, 1, 0, 0, 0, 1, 0, 0]), 0.05, g, min_step_norm=0.2)
    >>> a.dx.round(4).tolist()
    [0.01, 0.0, 0.0]
    """
    v = np.asarray(vector, dtype=float).reshape(-1)
    t = v[TRANSLATION]
    n = float(np.linalg.norm(t))
    if min_step_norm is not None and 1e-9 < n < min_step_norm:
        t = t * (min_step_norm / n)
    return Action(dx=t * length_m, dR=matrix_from_rot6d(v[ROTATION_6D]), gripper=gripper(float(v[GRIPPER])))


@contextmanager
def watchdog_thread(robot: Robot, interval_s: float = 0.02):
    """Tick the robot's watchdog from its own thread while the loop runs (a hung policy is caught)."""
    done = threading.Event()

    def run() -> None:
        while not done.wait(interval_s):
            robot.watchdog_tick()

    t = threading.Thread(target=run, name="watchdog", daemon=True)
    t.start()
    try:
        yield
    finally:
        done.set()
        t.join()


def _outcome_of_refusal(robot: Robot) -> str:
    s = robot.safety
    if s.estopped or robot.estop_requested:
        return "estop"
    if robot.fault:
        return "fault"
    return {
        "watchdog_stop": "watchdog",
        "stuck": "stuck",
        "operator_stop": "operator_stop",
        "lost_client": "lost_client",
    }.get(s.stopped or "", "refused")


def _stats(values: list[float]) -> dict:
    if not values:
        return {}
    a = np.asarray(values) * 1000
    return {
        "median_ms": round(float(np.median(a)), 3),
        "p95_ms": round(float(np.percentile(a, 95)), 3),
        "max_ms": round(float(a.max()), 3),
    }


def run_episode(
    robot: Robot,
    policy: Policy,
    spec: EpisodeSpec,
    folder: str | Path,
    stop: threading.Event | None = None,
    keep_going: Callable[[], bool] | None = None,
    on_step: Callable[[dict], None] | None = None,
    policy_info: dict | None = None,
) -> EpisodeResult:
    """Run one episode on a connected, armed robot and record it in ``folder``.

    ``stop``: an operator's stop. ``keep_going``: asked every step; False means the client that
    started the episode has gone silent, and the robot stops safely (outcome ``lost_client``).
    Refusals before the first step (policy mismatch, disarmed) raise; everything after is recorded.
    """
    task = spec.task or robot.task or policy.config.get("task")
    check_policy(policy, task)
    length, length_source = step_length(spec.step_length_m, policy.config, robot.safety.limits.max_step_m)
    start = getattr(policy, "start_pose", None) if spec.start_from_policy else None
    robot.begin_episode(seed=spec.seed, split=spec.split, task=task, start=start)
    robot.safety.new_episode()
    if hasattr(policy, "reset"):
        policy.reset()
    robot.safety.check_may_move(None)  # disarmed, e-stopped or stopped: refuse before any motion
    episode = _Episode(
        robot,
        policy,
        spec,
        EpisodeRecorder(folder, fps=spec.rate_hz),
        length,
        stop or threading.Event(),
        keep_going,
        on_step,
    )
    try:
        episode.run()
    except Exception as e:  # noqa: BLE001 - a broken policy or driver ends the episode; the record stays
        episode.outcome, episode.error = "error", f"{type(e).__name__}: {e}"
        robot.stop("fault", f"episode error: {episode.error}")
    summary = episode.finish(task, length_source, policy_info)
    return EpisodeResult(
        outcome=episode.outcome, success=episode.success, steps=episode.rec.count, folder=str(folder), summary=summary
    )


class _Episode:
    """One episode's state; :meth:`run` steps it, :meth:`finish` writes its record."""

    def __init__(
        self,
        robot: Robot,
        policy: Policy,
        spec: EpisodeSpec,
        rec: EpisodeRecorder,
        length: float,
        stop: threading.Event,
        keep_going: Callable[[], bool] | None,
        on_step: Callable[[dict], None] | None,
    ) -> None:
        self.robot, self.policy, self.spec, self.rec, self.length = robot, policy, spec, rec, length
        self.stop, self.keep_going, self.on_step = stop, keep_going, on_step
        self.period = 1.0 / spec.rate_hz
        self.gripper = GripperHysteresis(spec.gripper_close, spec.gripper_open)
        self.outcome: str | None = None
        self.success: bool | None = None
        self.milestones: dict | None = None  # the partial success (simulation only)
        self.error: str | None = None
        self.sent = self.dropped = self.clipped = 0
        self.latencies: dict[str, list[float]] = {k: [] for k in STAGES}
        self.first_event = len(robot.safety.events)
        self.t_start = time.monotonic()

    def run(self) -> None:
        next_tick = time.monotonic()
        with watchdog_thread(self.robot):
            for step in range(self.spec.max_steps):
                self.outcome = _check_stops(self.robot, self.stop, self.keep_going, step) or self.step(step)
                if self.outcome:
                    return
                if self.spec.mode == "streaming":
                    next_tick = _next_tick(next_tick, self.period, time.monotonic())
                    time.sleep(max(0.0, next_tick - time.monotonic()))
        self.outcome = "max_steps"

    def step(self, step: int) -> str | None:
        """Observe, infer, send (or drop); the outcome when this step ends the episode."""
        robot, spec = self.robot, self.spec
        t0 = time.perf_counter()
        obs = robot.get_observation()
        t1 = time.perf_counter()
        cmd = robot.last_command
        if cmd is not None and robot.safety.track((cmd.R, cmd.c), obs.pose, step):
            return "stuck"
        vector = np.asarray(self.policy.predict(obs.image), dtype=float)
        t2 = time.perf_counter()
        action = to_action(vector, self.length, self.gripper, self.spec.min_step_norm)
        record = {
            "step": step,
            "t": round(obs.stamp - self.t_start, 6),
            "predicted": vector,
            "action": action.to_vector(),
            "pose": {"R": obs.pose[0], "c": obs.pose[1]},
            "gripper_observed": obs.gripper,
        }
        if spec.record_video:
            self.rec.frame(obs.image)
        outcome = None
        if spec.mode == "streaming" and time.monotonic() - obs.stamp > self.period:
            robot.hold(self.period)  # late: this action is stale, the robot holds for its period
            self.dropped += 1
            record.update(dropped=True, latency={"capture_s": t1 - t0, "inference_s": t2 - t1})
        else:
            outcome = self._send(action, step, record, {"capture_s": t1 - t0, "inference_s": t2 - t1})
        self.rec.step(record, obs.pose, obs.stamp - self.t_start)
        if outcome:
            return outcome
        if self.on_step is not None:
            self.on_step(record)
        self.milestones = robot.privileged_milestones()
        self.success = robot.privileged_success()
        return "success" if self.success else None

    def _send(self, action: Action, step: int, record: dict, lat: dict) -> str | None:
        robot = self.robot
        try:
            sent = robot.send_action(action, period_s=self.period, step=step, wait=self.spec.mode == "stepwise")
        except (Refused, RobotFault):
            outcome = _outcome_of_refusal(robot)
            record.update(refused=outcome)
            return outcome
        except RobotError as e:  # the driver would not (an unreachable target): nothing moved
            self.error = str(e)
            record.update(refused="driver_refused", error=self.error)
            return "driver_refused"
        cmd = robot.last_command
        self.sent += 1
        self.clipped += bool(cmd.clipped)
        lat.update(robot.last_timing)
        for k in STAGES:
            self.latencies[k].append(lat.get(k, 0.0))
        record.update(sent=sent.to_vector(), clipped=cmd.clipped, latency=lat, commanded={"R": cmd.R, "c": cmd.c})
        return None

    def finish(self, task: str | None, length_source: str, policy_info: dict | None) -> dict:
        robot, spec = self.robot, self.spec
        steps = self.rec.count
        final = robot.get_observation() if robot.connected else None
        if final is not None and spec.record_video and self.outcome != "estop":
            self.rec.frame(final.image)
        if self.success is None:
            self.success = robot.privileged_success()
        elapsed = time.monotonic() - self.t_start
        s = robot.safety
        events = [e.to_dict() for e in s.events[self.first_event :]]
        estop_latency = None
        if self.outcome == "estop" and robot.estop_stopped_at and s.estop_requested_at:
            estop_latency = robot.estop_stopped_at - s.estop_requested_at
        summary = {
            "outcome": self.outcome,
            "error": self.error,
            "success": self.success,
            "milestones": self.milestones,
            "steps": steps,
            "sent": self.sent,
            "dropped": self.dropped,
            "clipped_steps": self.clipped,
            "elapsed_s": round(elapsed, 4),
            "achieved_rate_hz": round(steps / elapsed, 3) if elapsed > 0 else None,
            "step_length_m": self.length,
            "step_length_source": length_source,
            "spec": spec.to_dict(),
            "task": task,
            "driver": robot.name,
            "features": robot.features.to_dict(),
            "policy": policy_info or {k: v for k, v in self.policy.config.items() if isinstance(v, str | int | float)},
            "latency": {k: _stats(v) for k, v in self.latencies.items()},
            "final_pose": {"R": final.pose[0], "c": final.pose[1]} if final is not None else None,
            "estop_latency_s": estop_latency,
            "events": {k: sum(1 for e in events if e["kind"] == k) for k in {e["kind"] for e in events}},
        }
        return self.rec.finish(summary, events)


def _next_tick(tick: float, period: float, now: float) -> float:
    """The clock's next tick after ``now``; ticks missed by a slow step are skipped, not crammed in."""
    tick += period
    if tick < now:
        tick += math.ceil((now - tick) / period) * period
    return tick


def _check_stops(robot: Robot, stop: threading.Event, keep_going: Callable[[], bool] | None, step: int) -> str | None:
    if robot.estop_requested or robot.safety.estopped:
        return "estop"
    if robot.fault:
        return "fault"
    if stop.is_set():
        return "operator_stop"
    if keep_going is not None and not keep_going():
        robot.stop("lost_client", "the client stopped polling the episode", step)
        return "lost_client"
    if robot.safety.stopped:
        return _outcome_of_refusal(robot)
    return None
