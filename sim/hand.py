"""A human hand holding the grabber: smooth, curved, varied motions with tremor and pauses.

Motions are minimum-jerk (bell-shaped speed, as human reaching is; Flash & Hogan 1985) along a
bowed path, with a per-person speed, physiological tremor (8–12 Hz, a fraction of a millimetre)
and slow drift. Scripts ``yield from`` the hand's moves; each item is one video frame.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from sim.tool import camera_centre_for_tcp, tool_orientation


@dataclass
class ToolPose:
    tcp: np.ndarray  # world position of the tool centre point
    yaw: float
    pitch: float
    roll: float = 0.0

    def moved(self, **kw) -> ToolPose:
        return replace(self, **kw)


@dataclass
class Frame:
    R_wc: np.ndarray
    c: np.ndarray
    gripper_closed: bool
    blur: bool = False  # moving so fast that the camera smears (rendered with motion blur)
    slip: bool = False  # part of a slip off course that the demonstrator then corrects (sim.demonstrators)


def _wrap(a: float) -> float:
    return (a + np.pi) % (2 * np.pi) - np.pi


def min_jerk(s: np.ndarray) -> np.ndarray:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


class Tremor:
    """Sum of sinusoids: tremor and drift, deterministic from the seed."""

    def __init__(self, rng: np.random.Generator, scale: float = 1.0) -> None:
        def bank(n, f_lo, f_hi, amp):
            return (
                rng.uniform(f_lo, f_hi, (n, 6)),
                rng.uniform(0, 2 * np.pi, (n, 6)),
                amp * rng.uniform(0.5, 1.0, (n, 6)),
            )

        self.banks = [
            bank(3, 8.0, 12.0, np.array([0.00025] * 3 + [0.0012] * 3) * scale),  # tremor
            bank(3, 0.2, 1.2, np.array([0.0012] * 3 + [0.004] * 3) * scale),  # drift
        ]

    def __call__(self, t: float) -> np.ndarray:
        out = np.zeros(6)
        for f, ph, a in self.banks:
            out += (a * np.sin(2 * np.pi * f * t + ph)).sum(axis=0)
        return out  # dx, dy, dz (m), droll, dpitch, dyaw (rad)


class Hand:
    def __init__(self, rng: np.random.Generator, fps: float, start: ToolPose, *, tremor: float = 1.0) -> None:
        self.rng = rng
        self.fps = fps
        self.pose = start
        self.gripper_closed = False
        self.frame_index = 0
        self.speed = rng.uniform(0.7, 1.3)  # this person's pace
        self.tremor = Tremor(rng, tremor)
        self.slipping = False  # the frames being made belong to a slip (Script.move sets it)

    def _frame(self, pose: ToolPose, blur: bool = False) -> Frame:
        t = self.frame_index / self.fps
        self.frame_index += 1
        n = self.tremor(t)
        R = tool_orientation(pose.yaw + n[5], pose.pitch + n[4], pose.roll + n[3])
        c = camera_centre_for_tcp(R, pose.tcp + n[:3])
        return Frame(R, c, self.gripper_closed, blur, self.slipping)

    def current(self) -> Frame:
        """The frame for the present pose (for the first image of an episode)."""
        return self._frame(self.pose)

    def move(
        self,
        goal: ToolPose,
        *,
        speed: float = 0.25,
        bow: float | None = None,
        min_s: float = 0.35,
        duration: float | None = None,
        blur: bool = False,
    ) -> Iterator[Frame]:
        """Reach ``goal`` along a bowed minimum-jerk path; ``speed`` in m/s before the person's pace."""
        start = self.pose
        d = goal.tcp - start.tcp
        dist = float(np.linalg.norm(d))
        dyaw = _wrap(goal.yaw - start.yaw)
        dang = max(abs(dyaw), abs(goal.pitch - start.pitch), abs(goal.roll - start.roll))
        if duration is None:
            duration = max(min_s, dist / (speed * self.speed) + dang / (1.2 * self.speed))
        n = max(1, int(round(duration * self.fps)))
        if bow is None:
            bow = self.rng.uniform(-0.25, 0.25)
        side = np.cross(d, [0.0, 0.0, 1.0])
        side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-9 else np.zeros(3)
        via = start.tcp + d / 2 + side * bow * dist + np.array([0, 0, 1.0]) * abs(bow) * 0.3 * dist
        for k in range(1, n + 1):
            s = float(min_jerk(np.array(k / n)))
            p = (1 - s) ** 2 * start.tcp + 2 * (1 - s) * s * via + s**2 * goal.tcp
            pose = ToolPose(
                p,
                start.yaw + s * dyaw,
                start.pitch + s * (goal.pitch - start.pitch),
                start.roll + s * (goal.roll - start.roll),
            )
            self.pose = pose
            yield self._frame(pose, blur)
        self.pose = goal

    def step_to(self, pose: ToolPose) -> Iterator[Frame]:
        """One frame at ``pose``: a motion the script steers frame by frame (push's glide)."""
        self.pose = pose
        yield self._frame(pose)

    def pause(self, seconds: float) -> Iterator[Frame]:
        for _ in range(max(0, int(round(seconds * self.fps)))):
            yield self._frame(self.pose)

    def grip(self, closed: bool) -> Iterator[Frame]:
        """Squeeze or release the trigger, and hold still while the fingers move."""
        self.gripper_closed = closed
        yield from self.pause(self.rng.uniform(0.35, 0.6))

    def swing(self) -> Iterator[Frame]:
        """A careless fast swing away and back (an aberrant recording: motion blur)."""
        home = self.pose
        away = home.moved(
            yaw=home.yaw + self.rng.choice([-1, 1]) * self.rng.uniform(0.6, 0.9), tcp=home.tcp + np.array([0, 0, 0.05])
        )
        yield from self.move(away, duration=0.2, blur=True, bow=0.0)
        yield from self.move(home, duration=0.2, blur=True, bow=0.0)
