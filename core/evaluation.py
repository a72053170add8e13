"""Closed-loop evaluation conventions: fixed seed lists per split, Wilson 95 % intervals, the
paper's partial success per task (``MILESTONE``: push *reached* the object, stack *grasped* it),
and a failed episode's failure mode read from the simulator's milestones (``failure_mode``).

Every compared arm runs the same episodes: ``seed_list(split, n)`` is a fixed list (the first ``n``
of an endless one), so 50 episodes of one policy and of another meet the same scenes and starts.

Example::

    >>> seed_list("heldout", 3)
    [700000, 700001, 700002]
    >>> lo, hi = wilson_interval(43, 50); round(lo, 3), round(hi, 3)
    (0.738, 0.93)
"""

from __future__ import annotations

import math

MILESTONE = {"push": "reached", "stack": "grasped"}  # judged by the simulator (sim.demonstrators.Milestones)

# far from the recording seeds (demonstrations use 0…599 999 in the benches): no overlap
SEED_BASES = {"heldout": 700_000, "train": 800_000}


def seed_list(split: str, n: int) -> list[int]:
    if split not in SEED_BASES:
        raise ValueError(f"split must be one of {', '.join(SEED_BASES)}, not {split!r}")
    if n < 0:
        raise ValueError("n must not be negative")
    return [SEED_BASES[split] + i for i in range(n)]


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval for a success rate (95 % with the default z)."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


NEAR_M = 0.05  # the tool's centre point came this close to the object's side: it got there
DOWN_M = 0.03  # ... no higher than this above the small object's top: it came down to it (stack)
LATE = 0.7  # a grasp after this share of the episode's steps came too late to finish the stack
FAILURE_MODES = {
    "push": (
        "never near the object",
        "passed beside the object",
        "pushed it away from the target",
        "pushed it short of the target or off line",
    ),
    "stack": (
        "never near the object",
        "over the object, never down to it",
        "fingers did not hold it",
        "grasped too late",
        "not lifted high enough",
        "put down beside the large object",
        "on the large object, not stacked",
    ),
}


def failure_mode(task: str, success: bool | None, milestones: dict | None, max_steps: int) -> str:
    """What went wrong in a closed-loop episode, from the simulator's milestones
    (``sim.demonstrators.Milestones``): ``"success"``; ``"unjudged"`` without milestones (a real
    robot's episode) or before a verdict; else one of ``FAILURE_MODES[task]`` — the paper saw
    fingers not wrapping round the object, grasping too late and not lifting high enough."""
    if success:
        return "success"
    m = milestones or {}
    if success is None or MILESTONE[task] not in m:
        return "unjudged"
    closest = m.get("closest_gap_m")
    if not m[MILESTONE[task]]:
        if closest is None or closest > NEAR_M:
            return "never near the object"
        if task == "push":
            return "passed beside the object"
        # older records keep no closest_low_gap_m: whether the tool came down is unknown there
        low = m.get("closest_low_gap_m", 0.0)
        return "over the object, never down to it" if low is None or low > NEAR_M else "fingers did not hold it"
    need = ("to_target_m", "start_to_target_m") if task == "push" else ("clearance_m", "to_base_m", "base_radius_m")
    if any(m.get(k) is None for k in need):  # an older record, with the milestone only
        return "unjudged"
    if task == "push":
        if m["to_target_m"] > m["start_to_target_m"]:
            return "pushed it away from the target"
        return "pushed it short of the target or off line"
    if m.get("grasped_at_step") is not None and m["grasped_at_step"] > LATE * max_steps:
        return "grasped too late"
    if m["clearance_m"] < 0:
        return "not lifted high enough"
    if m["to_base_m"] > m["base_radius_m"]:
        return "put down beside the large object"
    return "on the large object, not stacked"
