"""Closed-loop evaluation conventions: fixed seed lists per split, Wilson 95 % intervals, and the
paper's partial success per task (``MILESTONE``: push *reached* the object, stack *grasped* it).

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
