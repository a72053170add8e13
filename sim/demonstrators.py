"""Scripted demonstrators for push and stack that handle the grabber the way people do.

Each script is a generator of frames that looks at the world between moves (people watch what
they do): it re-aims a push that drifts, notices a missed grasp and grasps again, and corrects
where it holds the object before placing it. Paths, speeds, pauses and tremor vary per episode.

With ``Plan.slips`` > 0 a move sometimes starts with a slip off course — the hand wanders part of
the way with a sideways and upward error and a turn — and the demonstrator then corrects it,
carrying on to where the move was going (a push that a slip knocked off line is lifted and
re-aimed, as any drift is). Behaviour cloning learns only from the states demonstrations visit;
slips show it states off the planned path and the way back from them (the idea of DART, Laskey et
al. 2017, with the corrections made by the demonstrator itself). The slip's frames are marked
(``Frame.slip``; ``slip`` in the recording's per-frame metadata).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from core.evaluation import DOWN_M, MILESTONE
from sim.hand import Frame, Hand, ToolPose
from sim.scene import TABLE_TOP, TARGET_RADIUS
from sim.tasks import MOVED_OBJECT
from sim.tool import tool_orientation
from sim.world import World

# Below this TCP height the finger ends would scrape the table.
MIN_TCP_HEIGHT = 0.03


@dataclass
class Plan:
    """What the demonstrator will do, drawn from the episode's seed."""

    regrasp: bool = False  # first grasp misses on purpose, as people's sometimes do
    give_up_after_s: float | None = None  # an aberrant demonstrator who stops half-way
    swing_at_s: float | None = None  # an aberrant careless fast swing
    slips: float = 0.0  # chance that a move starts with a slip off course, then corrected
    slip_rng: np.random.Generator | None = None  # its own stream: slips leave every other draw unchanged
    approach: str = "above"  # stack's grasp: from straight above, "sighted" or "low" (APPROACHES)
    stroke: str = "legs"  # push's stroke: stop-and-go legs re-aimed by lifting, or one steered "glide" (STROKES)


# Where stack's demonstrator starts its last move onto the small object: 10 cm straight above its
# grasp point ("above"), or back up the camera's line of sight to 10 cm above it ("sighted"), the
# way one points a grabber at a thing and pushes it in. From above, the tool's shaft hides the
# object for most of the descent (the camera looks down past the shaft at the fingers); along the
# line of sight it stays in view between the fingers all the way in.
# Or ("low") at the grasp's own height, 8–16 cm short of it along the heading, sliding the open
# fingers in along the table, the way one gets a grabber round a thing on the floor: it shows the
# tool down at the table and the object still ahead, the state stack's policies end in when they
# come down short of the object and press the table there, never having seen it.
APPROACHES = ("above", "sighted", "low")
APPROACH_HEIGHT_M = 0.1
LOW_APPROACH_M = (0.08, 0.16)

# How push's demonstrator pushes once down behind the object: in "legs" of up to 4.5 cm, each from
# rest to rest, looking between them and lifting off to come at the object again whenever it has
# drifted 1.2 cm off the pusher's line or the line 25° off the target; or in one "glide", the way
# one slides a thing along a table with a stick: moving on without stopping, steering the pusher's
# path and heading back through the object towards the target as it drifts, and lifting off to
# come at it again only when the object has got away (GLIDE_LOST_M off the line, or no longer in
# front of the jaws). Steering keeps the pusher behind the object: the states a policy's imprecise
# push drifts into are then followed in the demonstrations by the steer back, not by a lift-off.
STROKES = ("legs", "glide")
GLIDE_LOST_M = 0.025
GLIDE_TURN_RAD_S = 1.2  # the most the pusher's heading turns per second while gliding
GLIDE_RAMP_S = 0.4  # from rest to the stroke's speed
GLIDE_LEAD_M = 0.02  # how far ahead on the object's line to the target the pusher's path aims
GLIDE_MAX_S = 12.0
# While gliding the hand sometimes slips (GLIDE_SLIPS_PER_S): 0.5–1.5 cm up or to one side over
# 0.2–0.4 s, and is brought back — down to the pushing height over about GLIDE_BACK_S, and onto the
# object's line by the steering. The slip's frames are marked (``Frame.slip``), so training leaves
# their motion out and imitates the way back (DART's idea, Laskey et al. 2017, as ``Plan.slips``):
# a policy's push in session 32's closed loops let the object slide out beside the jaws (11 of the
# 16 reached-and-failed episodes of one training) or crept upwards until a die slipped under the
# fingers (3), states demonstrations held exactly on course never show the way out of.
GLIDE_SLIPS_PER_S = 0.5
GLIDE_SLIP_M = (0.005, 0.015)
GLIDE_SLIP_S = (0.2, 0.4)
GLIDE_BACK_S = 0.25


def start_pose(rng: np.random.Generator) -> ToolPose:
    return ToolPose(
        tcp=np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.36, -0.26), TABLE_TOP + rng.uniform(0.16, 0.26)]),
        yaw=np.pi / 2 + rng.uniform(-0.25, 0.25),
        pitch=np.radians(rng.uniform(32, 45)),
        roll=rng.uniform(-0.06, 0.06),
    )


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(1e-9, float(np.linalg.norm(v)))


class GaveUp(Exception):
    pass


class Script:
    def __init__(self, world: World, hand: Hand, rng: np.random.Generator, plan: Plan) -> None:
        self.world, self.hand, self.rng, self.plan = world, hand, rng, plan
        self._swung = False

    def _watch(self, frames: Iterator[Frame]) -> Iterator[Frame]:
        """Pass frames through, inserting the plan's aberrations at their times."""
        for f in frames:
            yield f
            t = self.hand.frame_index / self.hand.fps
            if self.plan.swing_at_s is not None and not self._swung and t >= self.plan.swing_at_s:
                self._swung = True
                yield from self.hand.swing()
            if self.plan.give_up_after_s is not None and t >= self.plan.give_up_after_s:
                raise GaveUp()

    def move(self, goal: ToolPose, **kw) -> Iterator[Frame]:
        rng = self.plan.slip_rng
        if self.plan.slips > 0 and rng is not None and rng.random() < self.plan.slips:
            yield from self._slip(goal, rng)
        yield from self._watch(self.hand.move(goal, **kw))

    def _slip(self, goal: ToolPose, rng: np.random.Generator) -> Iterator[Frame]:
        """Part of the way towards ``goal`` with an error of 2–5 cm sideways, up to 3 cm up and up
        to 0.3 rad of yaw; the move that follows corrects it."""
        start = self.hand.pose
        d = goal.tcp - start.tcp
        flat = np.array([d[0], d[1], 0.0])
        side = np.cross(flat, [0.0, 0.0, 1.0])
        side = _unit(side) if np.linalg.norm(side) > 1e-6 else np.array([1.0, 0.0, 0.0])
        tcp = start.tcp + rng.uniform(0.2, 0.6) * d + side * rng.choice([-1, 1]) * rng.uniform(0.02, 0.05)
        tcp[2] = max(tcp[2] + rng.uniform(0.0, 0.03), TABLE_TOP + MIN_TCP_HEIGHT + 0.01)
        wrong = start.moved(tcp=tcp, yaw=start.yaw + rng.uniform(-0.3, 0.3))
        self.hand.slipping = True
        try:
            yield from self._watch(self.hand.move(wrong, speed=rng.uniform(0.12, 0.25)))
        finally:
            self.hand.slipping = False

    def pause(self, seconds: float) -> Iterator[Frame]:
        yield from self._watch(self.hand.pause(seconds))

    def grip(self, closed: bool) -> Iterator[Frame]:
        yield from self._watch(self.hand.grip(closed))

    def human_pause(self) -> Iterator[Frame]:
        if self.rng.random() < 0.4:
            yield from self.pause(self.rng.uniform(0.1, 0.6))

    def run(self) -> Iterator[Frame]:
        try:
            yield from self.pause(self.rng.uniform(0.3, 0.8))
            yield from self.task()
            yield from self.retreat()
        except GaveUp:
            yield from self.hand.grip(False) if self.hand.gripper_closed else iter(())
            away = self.hand.pose.moved(tcp=self.hand.pose.tcp + np.array([0, -0.15, 0.12]))
            yield from self.hand.move(away)
            yield from self.hand.pause(0.5)

    def retreat(self) -> Iterator[Frame]:
        p = self.hand.pose
        back = -np.array([np.cos(p.yaw), np.sin(p.yaw), 0.0]) * self.rng.uniform(0.05, 0.12)
        yield from self.move(
            p.moved(
                tcp=p.tcp + back + np.array([0, 0, self.rng.uniform(0.08, 0.14)]),
                pitch=p.pitch - self.rng.uniform(0.0, 0.2),
            )
        )
        yield from self.pause(self.rng.uniform(0.3, 0.7))

    def task(self) -> Iterator[Frame]:
        raise NotImplementedError


class PushScript(Script):
    """Slide object 0 into the red circle with the closed fingers, re-aiming as it drifts."""

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        spec = self.world.spec
        self.target = np.array(spec.target)
        self.radius = spec.objects[0].footprint_radius
        self.pitch = np.radians(self.rng.uniform(45, 55))
        self.height = TABLE_TOP + MIN_TCP_HEIGHT + self.rng.uniform(0.0, 0.006)

    def _object_xy(self) -> np.ndarray:
        return self.world.object_position(0)[:2]

    def _behind(self, o: np.ndarray, d: np.ndarray, gap: float) -> np.ndarray:
        return o - d * (self.radius + gap)

    def _in_line(self) -> bool:
        """The pusher is at pushing height behind the object, heading through it towards the target
        (within the drift a push tolerates): carrying on pushing is the way from here."""
        o = self._object_xy()
        rem = self.target - o
        dist = float(np.linalg.norm(rem))
        p = self.hand.pose
        if dist < 0.012 or abs(p.tcp[2] - self.height) > 0.012:
            return False
        heading = np.array([np.cos(p.yaw), np.sin(p.yaw)])
        rel = o - p.tcp[:2]
        off = abs(float(heading[0] * rel[1] - heading[1] * rel[0]))
        ahead = float(heading @ rel)  # the object in front of the pusher, not beside or behind it
        aimed = float(heading @ (rem / dist)) >= np.cos(np.radians(25))
        return off <= 0.012 and aimed and 0 < ahead < self.radius + 0.06

    def task(self) -> Iterator[Frame]:
        yield from self.grip(True)  # people push with the jaws shut
        for approach in range(6):
            o = self._object_xy()
            if np.linalg.norm(self.target - o) < 0.012:
                return
            # taking over a push under way (sim.takeover): no lift and fresh approach while it is in line
            if not (approach == 0 and self._in_line()):
                d = _unit(self.target - o)
                yaw = float(np.arctan2(d[1], d[0]))
                xy = self._behind(o, d, 0.04)
                yield from self.move(
                    ToolPose(np.array([*xy, self.height + 0.09]), yaw, self.pitch, self.hand.pose.roll)
                )
                yield from self.human_pause()
                yield from self.move(ToolPose(np.array([*xy, self.height]), yaw, self.pitch, 0.0), speed=0.12)
            yield from (self._glide() if self.plan.stroke == "glide" else self._legs())
            o = self._object_xy()
            p = self.hand.pose
            back = -np.array([np.cos(p.yaw), np.sin(p.yaw), 0.0]) * 0.03
            yield from self.move(p.moved(tcp=p.tcp + back + np.array([0, 0, 0.05])), speed=0.15)
            if np.linalg.norm(self.target - o) < 0.012:
                return

    def _legs(self) -> Iterator[Frame]:
        """Pushes of up to 4.5 cm, each from rest to rest, until the object is home or has drifted
        off the pusher's line (the caller then lifts off and comes at it again)."""
        for _leg in range(12):
            o = self._object_xy()
            rem = self.target - o
            dist = float(np.linalg.norm(rem))
            if dist < 0.012:
                return
            dn = rem / dist
            tcp = self.hand.pose.tcp[:2]
            # how far the object sits off the line the pusher is moving along
            heading = np.array([np.cos(self.hand.pose.yaw), np.sin(self.hand.pose.yaw)])
            rel = o - tcp
            off = abs(float(heading[0] * rel[1] - heading[1] * rel[0]))
            if off > 0.012 or float(heading @ dn) < np.cos(np.radians(25)):
                return  # drifted: lift and come at it again
            step = min(0.045, dist + 0.002)
            nyaw = float(np.arctan2(dn[1], dn[0]))
            # aim the pusher through the object's centre towards the target
            aim = o - dn * float(np.linalg.norm(o - tcp))
            goal_xy = aim + dn * step
            yield from self.move(
                ToolPose(np.array([*goal_xy, self.height]), nyaw, self.pitch, 0.0),
                speed=self.rng.uniform(0.06, 0.1),
                bow=0.0,
            )

    def _glide(self) -> Iterator[Frame]:
        """One steered stroke at pushing height, frame by frame, until the object is home (within
        1.2 cm of the target's centre, slowing down over its last 4 cm) or has got away from the
        jaws; the caller then lifts off as after the last leg."""
        speed = self.rng.uniform(0.06, 0.1) * self.hand.speed
        dt = 1.0 / self.hand.fps
        slip_left, slip_step, above = 0, np.zeros(3), 0.0  # a slip under way; the height it left
        try:
            for k in range(int(GLIDE_MAX_S * self.hand.fps)):
                o = self._object_xy()
                rem = self.target - o
                dist = float(np.linalg.norm(rem))
                if dist < 0.012:
                    return
                p = self.hand.pose
                heading = np.array([np.cos(p.yaw), np.sin(p.yaw)])
                rel = o - p.tcp[:2]
                if abs(float(heading[0] * rel[1] - heading[1] * rel[0])) > GLIDE_LOST_M or not (
                    0 < float(heading @ rel) < self.radius + 0.08
                ):
                    return  # the object got away: lift and come at it again
                # head for the point of the object's line to the target that is level with the
                # pusher, a little beyond it: off that line, the path bends back onto it behind the
                # object, as the legs' aim does; the jaws turn towards the target's direction at a
                # hand's rate
                dn = rem / dist
                way = _unit(o - dn * (float(np.linalg.norm(rel)) - GLIDE_LEAD_M) - p.tcp[:2])
                v = speed * min(1.0, (k + 1) * dt / GLIDE_RAMP_S) * float(np.clip(dist / 0.04, 0.3, 1.0))
                turn = (float(np.arctan2(dn[1], dn[0])) - p.yaw + np.pi) % (2 * np.pi) - np.pi
                yaw = p.yaw + float(np.clip(turn, -GLIDE_TURN_RAD_S * dt, GLIDE_TURN_RAD_S * dt))
                if not slip_left and k * dt > GLIDE_RAMP_S and self.rng.random() < GLIDE_SLIPS_PER_S * dt:
                    slip_left, slip_step = self._glide_slip(heading)
                self.hand.slipping = slip_left > 0
                if slip_left:
                    slip_left -= 1
                    above += float(slip_step[2])
                else:  # back down to the pushing height; a slip aside the steering takes back
                    above *= 1 - dt / GLIDE_BACK_S
                drift = slip_step[:2] if self.hand.slipping else np.zeros(2)
                tcp = np.array([*(p.tcp[:2] + way * v * dt + drift), self.height + max(0.0, above)])
                yield from self._watch(self.hand.step_to(ToolPose(tcp, yaw, self.pitch, 0.0)))
        finally:
            self.hand.slipping = False

    def _glide_slip(self, heading: np.ndarray) -> tuple[int, np.ndarray]:
        """A slip of the hand while gliding: GLIDE_SLIP_M up or to either side over GLIDE_SLIP_S, as
        a number of frames and the step of each."""
        n = max(1, int(round(self.rng.uniform(*GLIDE_SLIP_S) * self.hand.fps)))
        size = self.rng.uniform(*GLIDE_SLIP_M)
        if self.rng.random() < 0.5:
            way = np.array([0.0, 0.0, 1.0])
        else:
            way = np.array([-heading[1], heading[0], 0.0]) * self.rng.choice([-1.0, 1.0])
        return n, way * size / n


class StackScript(Script):
    """Grasp the small object (1) and put it on the large one (0)."""

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        objs = self.world.spec.objects
        self.base, self.top = objs[0], objs[1]
        self.pitch = np.radians(self.rng.uniform(55, 65))

    def _underside(self) -> float:
        return float(self.world.object_position(1)[2] - self.world.object_half_height(1))

    def _held(self, rested_at: float) -> bool:
        """In both fingers, and its underside 2 cm or more above where it rested (the table, or the
        large object it was left on), upright or not."""
        return self.world.object_in_fingers(1) and self._underside() >= rested_at + 0.02

    def _grasp_yaw(self, index: int, spec) -> float:
        if spec.shape != "box":
            return np.pi / 2 + self.rng.uniform(-0.2, 0.2)
        R = self.world.object_rotation(index)
        obj_yaw = float(np.arctan2(R[1, 0], R[0, 0]))
        # close across the box's narrower side, heading as near "away from me" as possible
        across = obj_yaw if spec.size[1] <= spec.size[0] else obj_yaw + np.pi / 2
        candidates = [across + np.pi / 2 + k * np.pi for k in range(-2, 3)]
        return min(candidates, key=lambda a: abs((a - np.pi / 2 + np.pi) % (2 * np.pi) - np.pi))

    def _base_top(self) -> float:
        return float(self.world.object_position(0)[2] + self.world.object_half_height(0))

    def _approach_from(self, grasp: np.ndarray, yaw: float) -> np.ndarray:
        """Where the last move onto the grasp point ``grasp`` starts (``Plan.approach``)."""
        if self.plan.approach == "sighted":
            axis = tool_orientation(yaw, self.pitch)[:, 2]  # the optical axis: forward and down
            return grasp - axis * (APPROACH_HEIGHT_M / np.sin(self.pitch))
        if self.plan.approach == "low":
            heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
            return grasp - heading * self.rng.uniform(*LOW_APPROACH_M)
        return grasp + np.array([0.0, 0.0, APPROACH_HEIGHT_M])

    def task(self) -> Iterator[Frame]:
        # heights as the objects stand now: the policy may have knocked the small one onto a side
        top_h = self.world.object_half_height(1)
        lift_z = self._base_top() + 2 * top_h + 0.07
        # taking over with the object already in the fingers, off the table (sim.takeover): carry it
        held = self.hand.gripper_closed and self._held(TABLE_TOP + 0.01)
        for attempt in range(0 if held else 4):
            o, top_h = self.world.object_position(1), self.world.object_half_height(1)
            yaw = self._grasp_yaw(1, self.top)
            heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
            miss = heading * 0.035 if (attempt == 0 and self.plan.regrasp) else np.zeros(3)
            rested_at = self._underside()
            # the grasp height above what it rests on: the table, or the large object a policy left it on
            support = rested_at if rested_at > TABLE_TOP + 0.01 else TABLE_TOP
            grasp_z = support + max(top_h, MIN_TCP_HEIGHT)
            grasp = np.array([o[0], o[1], grasp_z]) + miss
            above = ToolPose(self._approach_from(grasp, yaw), yaw, self.pitch, self.hand.pose.roll)
            if self.hand.gripper_closed:
                yield from self.grip(False)
            # taking over beside the object at grasping height: close in on it from here, not from above
            tcp = self.hand.pose.tcp
            beside = np.linalg.norm(tcp[:2] - o[:2]) < 0.025 and abs(tcp[2] - grasp_z) < 0.03
            if not (attempt == 0 and beside):
                yield from self.move(above)
                yield from self.human_pause()
            yield from self.move(above.moved(tcp=grasp, roll=0.0), speed=0.1)
            yield from self.grip(True)
            yield from self.move(self.hand.pose.moved(tcp=np.array([*self.hand.pose.tcp[:2], lift_z])), speed=0.15)
            if self._held(rested_at):
                held = True
                break
            yield from self.pause(self.rng.uniform(0.2, 0.5))  # "missed it"
        if not held:
            return
        b = self.world.object_position(0)
        base_top = self._base_top()
        # where the object hangs relative to the hand, so it lands centred on the base
        offset = self.world.object_position(1) - self.hand.pose.tcp
        carry = self.hand.pose.moved(tcp=np.array([b[0], b[1], lift_z]) - np.array([offset[0], offset[1], 0.0]))
        yield from self.move(carry, speed=0.18)
        yield from self.human_pause()
        offset = self.world.object_position(1) - self.hand.pose.tcp
        place_z = base_top + self.world.object_half_height(1) + 0.006 - offset[2]
        yield from self.move(carry.moved(tcp=np.array([b[0] - offset[0], b[1] - offset[1], place_z])), speed=0.08)
        yield from self.grip(False)
        yield from self.move(self.hand.pose.moved(tcp=self.hand.pose.tcp + np.array([0, 0, 0.06])), speed=0.12)


def push_success(world: World) -> bool:
    o = world.object_position(0)
    return bool(np.linalg.norm(o[:2] - np.array(world.spec.target)) < TARGET_RADIUS)


def stack_success(world: World) -> bool:
    base = world.spec.objects[0]
    b, t = world.object_position(0), world.object_position(1)
    # the small object's underside on the large one's top, whichever face each stands on
    on_top = abs((t[2] - world.object_half_height(1)) - (b[2] + world.object_half_height(0))) < 0.012
    inside = np.linalg.norm(t[:2] - b[:2]) < max(base.size[0], base.size[1]) * 0.95
    released = not world.gripper_closed
    return bool(on_top and inside and released and world.object_speed(1) < 0.02)


SCRIPTS = {"push": PushScript, "stack": StackScript}
SUCCESS = {"push": push_success, "stack": stack_success}

MOVED_M = 0.01  # push: the object moved this far from where it stood, so the tool reached it
# push, once reached: the object has left the jaws when its centre is no more than JAWS_M ahead of
# the tool's centre point along the heading (or behind it) and within JAWS_NEAR_M of it — beside
# the jaws if JAWS_ASIDE_M or more off their line, under the fingers if less
JAWS_M, JAWS_NEAR_M, JAWS_ASIDE_M = 0.01, 0.08, 0.015
LIFTED_M = 0.02  # stack: the small object rose this far off the table, so the grasp held


def tool_beside(world: World, index: int) -> tuple[float, bool]:
    """The tool's centre point (between the finger pads) against object ``index``: its gap to the
    object's side across the table (m; negative over it), and whether it is down at the object, no
    higher than ``core.evaluation.DOWN_M`` above its top."""
    p, tcp = world.object_position(index), world.tcp()
    gap = float(np.linalg.norm(tcp[:2] - p[:2])) - world.spec.objects[index].footprint_radius
    return gap, bool(tcp[2] <= p[2] + world.object_half_height(index) + DOWN_M)


class Milestones:
    """The paper's partial successes, from privileged state: push — *reached* the object (it moved
    at least ``MOVED_M`` across the table from where it stood); stack — *grasped* (the small object
    rose at least ``LIFTED_M``). :meth:`update` after every control step keeps the most so far, and
    what tells one failure from another (``core.evaluation.failure_mode``): how near the tool's
    centre point came to the object's side (across the table; on stack also while it was down at
    the small object, no higher than ``core.evaluation.DOWN_M`` above its top), when the milestone was first met,
    and where the object ended — push: its distance to the target at the start and now, and how far
    it has come along the line from where it stood to the target (``along_line_m``) and off it
    (``across_line_m``, signed: positive to the line's left seen from above), and whether, once
    reached, it left the jaws and at which step (``left_jaws``: "beside" them or "under" the
    fingers, ``JAWS_M``; None while it stays in front); stack: how high above the large object's
    top it was carried and how far it ends from the large object's centre."""

    def __init__(self, task: str) -> None:
        self.task = task
        self.index = MOVED_OBJECT[task]
        self.start: np.ndarray | None = None
        self.line: np.ndarray | None = None  # push: the unit direction from the object's start to the target
        self.moved = 0.0
        self.lifted = 0.0
        self.closest = float("inf")
        self.closest_low = float("inf")  # stack: the same while down at the small object (core.evaluation.DOWN_M)
        self.first_step: int | None = None
        self.steps = 0
        self.last: dict = {}
        if task == "push":  # where the object left the jaws after the tool reached it (None: it never did)
            self.last.update(left_jaws=None, left_jaws_at_step=None)

    def update(self, world: World) -> dict:
        p = world.object_position(self.index)
        if self.task == "push":
            self.last["to_target_m"] = round(float(np.linalg.norm(p[:2] - np.array(world.spec.target))), 4)
        if self.start is None:  # the episode's start, before any step
            self.start = p.copy()
            if self.task == "push":
                self.last["start_to_target_m"] = self.last["to_target_m"]
                line = np.array(world.spec.target) - self.start[:2]
                self.line = line / max(float(np.linalg.norm(line)), 1e-9)
        else:
            self.steps += 1
            gap, down = tool_beside(world, self.index)
            self.closest = min(self.closest, gap)
            if self.task == "stack" and down:
                self.closest_low = min(self.closest_low, gap)
        if self.task == "push":  # the object's way so far, along the line from its start to the target and off it
            u, moved = self.line, p[:2] - self.start[:2]
            self.last["along_line_m"] = round(float(u @ moved), 4)
            self.last["across_line_m"] = round(float(u[0] * moved[1] - u[1] * moved[0]), 4)
        self.moved = max(self.moved, float(np.linalg.norm(p[:2] - self.start[:2])))
        self.lifted = max(self.lifted, float(p[2] - self.start[2]))
        if self.task == "stack":
            base = world.spec.objects[0]
            base_top = float(world.object_position(0)[2] + world.object_half_height(0))
            bottom = float(p[2] - world.object_half_height(1))  # the small object's underside
            self.last["clearance_m"] = round(max(self.last.get("clearance_m", -1.0), bottom - base_top), 4)
            self.last["to_base_m"] = round(float(np.linalg.norm(p[:2] - world.object_position(0)[:2])), 4)
            self.last["base_radius_m"] = round(float(max(base.size[0], base.size[1])), 4)
        if self.first_step is None and self._met():
            self.first_step = self.steps
        if self.task == "push" and self.first_step is not None and self.last["left_jaws"] is None:
            self._watch_jaws(world, p)
        return self.result()

    def _watch_jaws(self, world: World, p: np.ndarray) -> None:
        """Push, after reaching: whether the object has just left the jaws (``JAWS_M``), and how."""
        R, _ = world.tool_pose()
        heading = _unit(np.array([R[0, 2], R[1, 2]]))
        rel = p[:2] - world.tcp()[:2]
        if float(heading @ rel) <= JAWS_M and float(np.linalg.norm(rel)) <= JAWS_NEAR_M:
            aside = abs(float(heading[0] * rel[1] - heading[1] * rel[0]))
            self.last["left_jaws"] = "beside" if aside >= JAWS_ASIDE_M else "under"
            self.last["left_jaws_at_step"] = self.steps

    def _met(self) -> bool:
        return self.moved >= MOVED_M if self.task == "push" else self.lifted >= LIFTED_M

    def result(self) -> dict:
        name = MILESTONE[self.task]
        out = {
            name: self._met(),
            f"{name}_at_step": self.first_step,
            "closest_gap_m": round(self.closest, 4) if np.isfinite(self.closest) else None,
            **self.last,
        }
        if self.task == "push":
            return {"object_moved_m": round(self.moved, 4), **out}
        low = round(self.closest_low, 4) if np.isfinite(self.closest_low) else None
        return {"object_lifted_m": round(self.lifted, 4), **out, "closest_low_gap_m": low}
