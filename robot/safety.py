"""The one safety layer between every policy and every driver.

Every motion a driver makes has passed :meth:`SafetyLayer.filter`, which turns a relative action
(DESIGN.md's camera-frame motion) into an absolute target after clipping it, in this order:

1. per-step translation and rotation limits;
2. speed caps (translation and rotation per second of the control period);
3. an acceleration cap (the change of velocity from the previous step);
4. a workspace box for the tool: its centre point and the fingers' far corners (the target is
   pushed back until every one of them is inside, so the fingers never dig into the table below).

It also holds the stops: an operator must :meth:`arm` before any motion (disarmed refuses), an
e-stop latches until :meth:`reset`, a watchdog holds the robot when no fresh command arrives within
``watchdog_hold_s`` and stops it after ``watchdog_stop_s``, and a stuck detector stops it when
the measured tool stays away from its command for ``stuck_steps`` steps. Every clip and stop is
recorded as a :class:`SafetyEvent` with its step.

The layer is pure NumPy and thread-safe: the control thread filters, while the service's
monitor thread ticks the watchdog and an operator's request may e-stop at any time.

Example::

    >>> import numpy as np
    >>> from core.action import Action
    >>> s = SafetyLayer(SafetyLimits(max_step_m=0.02))
    >>> s.arm("operator")
    >>> cmd = s.filter(Action(dx=np.array([0.0, 0.0, 0.05])), (np.eye(3), np.zeros(3)), period_s=0.1, step=0)
    >>> round(float(np.linalg.norm(cmd.sent.dx)), 3), [e.kind for e in s.events]
    (0.02, ['arm', 'max_step_m'])
"""

from __future__ import annotations

import threading
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from core.action import Action
from core.geometry import apply_motion, axis_angle, relative_motion, rotation_angle, rotvec

# The grabber's tool centre point in the camera frame (between the finger pads); the same number
# as sim.tool.TCP, repeated because the safety layer must not import the simulator.
GRABBER_TCP = (0.0, 0.055, 0.36)
# The fingers' far corners in the camera frame, wide open (sim.tool's finger boxes: centre y 0.055,
# z 0.34, half-extents 0.005 × 0.011 × 0.045, outer faces at most 0.056 from the axis). Tilted down
# 50°, the lowest of them sits 26 mm below the TCP: a box that confined the TCP alone let the
# fingertips press 1–2 mm into a table the TCP stayed 25 mm above.
GRABBER_FINGER_CORNERS = tuple((x, y, 0.385) for x in (-0.056, 0.056) for y in (0.044, 0.066))

CLIPS = ("max_step_m", "max_step_rad", "max_speed", "max_angular_speed", "max_accel", "workspace")
STOPS = ("estop", "watchdog_stop", "lost_client", "stuck", "fault", "operator_stop")


class Refused(RuntimeError):
    """The safety layer will not let the robot move (disarmed, e-stopped, stopped)."""


@dataclass
class SafetyLimits:
    """Limits for one robot; lengths in metres, angles in radians, times in seconds.

    The defaults let the recorded demonstrators' motions through at 10 Hz (their fastest stack
    moves reach 0.54 m/s and 3.9 m/s²) with a margin, and stay under the xArm7's 1 m/s.
    """

    max_step_m: float = 0.08
    max_step_rad: float = float(np.radians(15))
    max_speed_m_s: float = 0.8
    max_angular_speed_rad_s: float = 2.0
    max_accel_m_s2: float = 8.0
    workspace_lo: tuple[float, float, float] = (-1.0, -1.0, 0.0)
    workspace_hi: tuple[float, float, float] = (1.0, 1.0, 1.5)
    tcp: tuple[float, float, float] = GRABBER_TCP  # the tool's centre point, camera frame
    # further points of the tool the workspace box confines beside the TCP, camera frame
    tool_points: tuple[tuple[float, float, float], ...] = GRABBER_FINGER_CORNERS
    watchdog_hold_s: float = 0.5
    watchdog_stop_s: float = 2.0
    stuck_error_m: float = 0.03
    stuck_steps: int = 5

    @classmethod
    def from_dict(cls, d: dict | None) -> SafetyLimits:
        d = dict(d or {})
        for k in ("workspace_lo", "workspace_hi", "tcp"):
            if k in d:
                d[k] = tuple(float(v) for v in d[k])
        if "tool_points" in d:
            points = np.asarray(d["tool_points"], dtype=float).reshape(-1, 3)
            d["tool_points"] = tuple(tuple(float(v) for v in p) for p in points)
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown safety limits {sorted(unknown)}; known: {sorted(cls.__dataclass_fields__)}")
        return cls(**d)

    def to_dict(self) -> dict:
        return asdict(self)

    def confined_points(self) -> np.ndarray:
        """``(N, 3)``: the TCP first, then the other tool points, camera frame."""
        return np.asarray([self.tcp, *self.tool_points], dtype=float).reshape(-1, 3)

    def reach_m(self) -> float:
        """How far the farthest confined point lies from the camera."""
        return float(np.linalg.norm(self.confined_points(), axis=1).max())


def workspace_shift(points_world: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The translation that brings every point inside ``[lo, hi]`` (zero when all are): along each
    axis, up to the lowest point's floor, else down to the highest point's ceiling (the floor wins
    where the points span more than the box).

    >>> workspace_shift(np.array([[0.0, 0, 0.5], [0, 0, -0.02]]), np.zeros(3), np.ones(3)).tolist()
    [0.0, 0.0, 0.02]
    """
    below = np.maximum(lo - points_world.min(axis=0), 0.0)
    above = np.maximum(points_world.max(axis=0) - hi, 0.0)
    return np.where(below > 0, below, -above)


@dataclass
class SafetyEvent:
    step: int | None
    kind: str  # one of CLIPS, STOPS, or arm / disarm / hold / reset / refused
    detail: str = ""
    time: float = field(default_factory=time.time)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Command:
    """What the driver is told: an absolute target and the action that reaches it from the reference."""

    R: np.ndarray
    c: np.ndarray
    gripper: int
    sent: Action  # the action actually sent, relative to the reference pose
    clipped: list[str]


class SafetyLayer:
    """Limits, arming, e-stop, watchdog and stuck detection for one robot (see the module doc)."""

    def __init__(self, limits: SafetyLimits | None = None) -> None:
        self.limits = limits or SafetyLimits()
        self.events: list[SafetyEvent] = []
        self.armed = False
        self.estopped = False
        self.holding = False
        self.stopped: str | None = None  # why the last non-e-stop stop happened
        self.last_command_time: float | None = None
        self.estop_requested_at: float | None = None  # monotonic, for the e-stop latency
        self.in_motion = False  # a driver is carrying out a (blocking) command
        self._last_velocity = np.zeros(3)
        self._off_track = 0
        self._lock = threading.RLock()

    # --- operator ------------------------------------------------------------------------------

    def arm(self, who: str = "operator") -> None:
        with self._lock:
            if self.estopped:
                raise Refused("e-stopped: reset the e-stop before arming")
            self.armed, self.stopped = True, None
            self.new_episode()  # from rest, nothing commanded yet (the lock is re-entrant)
            self.record(None, "arm", who)

    def disarm(self, why: str = "operator") -> None:
        with self._lock:
            self.armed = False
            self.record(None, "disarm", why)

    def estop(self, why: str = "e-stop", step: int | None = None) -> None:
        """Latch the e-stop (the driver's own stop is the caller's job: :meth:`Robot.emergency_stop`)."""
        with self._lock:
            self.estop_requested_at = time.monotonic()
            self.estopped, self.armed = True, False
            self.record(step, "estop", why)

    def stop(self, kind: str, why: str = "", step: int | None = None) -> None:
        """A stop that needs an operator to re-arm (watchdog, stuck, fault, operator stop)."""
        with self._lock:
            self.armed, self.stopped = False, kind
            self.record(step, kind, why)

    def reset(self, who: str = "operator") -> None:
        """Release the e-stop; the robot stays disarmed until armed again."""
        with self._lock:
            self.estopped, self.armed, self.holding, self.stopped = False, False, False, None
            self.record(None, "reset", who)

    @property
    def state(self) -> str:
        if self.estopped:
            return "estopped"
        if self.stopped:
            return f"stopped:{self.stopped}"
        if not self.armed:
            return "disarmed"
        return "holding" if self.holding else "armed"

    def check_may_move(self, step: int | None = None) -> None:
        with self._lock:
            why = None
            if self.estopped:
                why = "e-stopped"
            elif self.stopped:
                why = f"stopped by {self.stopped}: an operator must arm again"
            elif not self.armed:
                why = "disarmed: an operator must arm the robot before any motion"
            if why:
                self.record(step, "refused", why)
                raise Refused(why)

    # --- the filter -----------------------------------------------------------------------------

    def filter(
        self, action: Action, reference: tuple[np.ndarray, np.ndarray], period_s: float, step: int | None = None
    ) -> Command:
        """Clip ``action`` applied at ``reference`` (camera-to-world) for a step of ``period_s``."""
        with self._lock:
            self.check_may_move(step)
            lim = self.limits
            R0, c0 = np.asarray(reference[0], dtype=float), np.asarray(reference[1], dtype=float)
            clipped: list[str] = []
            dx = np.asarray(action.dx, dtype=float).copy()
            dR = np.asarray(action.dR, dtype=float)

            step_m = min(lim.max_step_m, lim.max_speed_m_s * period_s)
            dx = self._clip_norm(dx, lim.max_step_m, "max_step_m", clipped, step)
            dx = self._clip_norm(dx, step_m, "max_speed", clipped, step)
            w = rotvec(dR)
            w = self._clip_norm(w, lim.max_step_rad, "max_step_rad", clipped, step)
            w = self._clip_norm(w, lim.max_angular_speed_rad_s * period_s, "max_angular_speed", clipped, step)
            dR = axis_angle(w, float(np.linalg.norm(w))) if clipped else dR

            # acceleration: the world-frame velocity may change by at most a·T per step
            v = R0 @ dx / period_s
            dv = v - self._last_velocity
            dv_max = lim.max_accel_m_s2 * period_s
            if np.linalg.norm(dv) > dv_max * (1 + 1e-9):
                v = self._last_velocity + dv * (dv_max / np.linalg.norm(dv))
                dx = R0.T @ v * period_s
                clipped.append("max_accel")
                self.record(step, "max_accel", f"|dv| {np.linalg.norm(dv):.3f} > {dv_max:.3f} m/s")

            R, c = apply_motion(R0, c0, dx, dR)
            points = c + lim.confined_points() @ R.T
            shift = workspace_shift(points, np.asarray(lim.workspace_lo), np.asarray(lim.workspace_hi))
            if np.abs(shift).max() > 1e-12:
                c = c + shift
                clipped.append("workspace")
                self.record(
                    step,
                    "workspace",
                    f"tcp {np.round(points[0], 4).tolist()} moved by {np.round(shift, 4).tolist()} "
                    "(every tool point inside)",
                )

            sent_dx, sent_dR = relative_motion(R0, c0, R, c)
            self._last_velocity = R0 @ sent_dx / period_s
            self.last_command_time = time.monotonic()
            self.holding = False
            return Command(
                R=R,
                c=c,
                gripper=int(action.gripper),
                sent=Action(dx=sent_dx, dR=sent_dR, gripper=int(action.gripper)),
                clipped=clipped,
            )

    def _clip_norm(self, v: np.ndarray, limit: float, kind: str, clipped: list[str], step: int | None) -> np.ndarray:
        n = float(np.linalg.norm(v))
        if n <= limit * (1 + 1e-9):
            return v
        clipped.append(kind)
        self.record(step, kind, f"{n:.4f} > {limit:.4f}")
        return v * (limit / n)

    def idle(self) -> None:
        """The robot stood still on purpose (a dropped late action): it starts again from rest."""
        with self._lock:
            self._last_velocity = np.zeros(3)
            self.last_command_time = time.monotonic()

    def new_episode(self) -> None:
        """An episode starts from rest with nothing commanded yet: the watchdog counts from its first
        command, not from the last one of the episode before (the time between episodes — records
        fetched, a scene built, a policy loaded — is no silence of a running loop)."""
        with self._lock:
            self._last_velocity = np.zeros(3)
            self._off_track = 0
            self.last_command_time = None
            self.holding = False

    # --- monitors -------------------------------------------------------------------------------

    def watchdog(self, now: float | None = None, step: int | None = None) -> str:
        """``"ok"``, ``"hold"`` (first time past the hold time) or ``"stop"`` (past the stop time).

        Only an armed robot that has been commanded is watched, and not while a driver carries out
        a blocking move (the time counts from its end); the caller carries out the hold or stop.
        """
        with self._lock:
            if not self.armed or self.last_command_time is None or self.in_motion:
                return "ok"
            silent = (time.monotonic() if now is None else now) - self.last_command_time
            if silent >= self.limits.watchdog_stop_s:
                self.stop("watchdog_stop", f"no command for {silent:.2f} s", step)
                return "stop"
            if silent >= self.limits.watchdog_hold_s and not self.holding:
                self.holding = True
                self._last_velocity = np.zeros(3)
                self.record(step, "hold", f"no command for {silent:.2f} s")
                return "hold"
            return "ok"

    def track(
        self, commanded: tuple[np.ndarray, np.ndarray], measured: tuple[np.ndarray, np.ndarray], step: int | None = None
    ) -> bool:
        """Stuck detection after a step; True when it stopped the robot."""
        with self._lock:
            err = float(np.linalg.norm(np.asarray(commanded[1]) - np.asarray(measured[1])))
            err_rad = rotation_angle(np.asarray(commanded[0]).T @ np.asarray(measured[0]))
            off = err > self.limits.stuck_error_m or err_rad > 4 * self.limits.max_step_rad
            self._off_track = self._off_track + 1 if off else 0
            if self._off_track >= self.limits.stuck_steps:
                self.stop("stuck", f"tool {err * 1000:.0f} mm from its command for {self._off_track} steps", step)
                return True
            return False

    def record(self, step: int | None, kind: str, detail: str) -> None:
        self.events.append(SafetyEvent(step=step, kind=kind, detail=detail))
