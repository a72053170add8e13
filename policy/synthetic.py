"""Tiny synthetic demonstrations whose frames determine their actions, for tests, benches and
notebooks: a red square on a grey floor, whose position sets the translation, the rotation (a turn
about the optical axis) and the gripper (closed in the lower half).

Example::

    >>> eps = synthetic_episodes(2, steps=4)
    >>> eps[0].frames.shape, eps[0].actions.shape
    ((4, 240, 240, 3), (4, 10))
"""

from __future__ import annotations

import numpy as np

from core.action import Action
from core.frames import SMALL
from core.geometry import rot_z
from policy.snapshot import EpisodeData

SQUARE = 40


def action_for(u: float, v: float) -> np.ndarray:
    """The action a square centred at pixel ``(u, v)`` stands for."""
    x, y = (u - SMALL / 2) / (SMALL / 2), (v - SMALL / 2) / (SMALL / 2)
    dx = np.array([x, y, 0.5]) / np.sqrt(1.25 + 1e-9)
    return Action(dx=dx, dR=rot_z(0.3 * x), gripper=int(y > 0)).to_vector().astype(np.float32)


def frame_for(u: float, v: float, rng: np.random.Generator | None = None) -> np.ndarray:
    frame = np.full((SMALL, SMALL, 3), 110, np.uint8)
    if rng is not None:  # a little texture, so frames are not bit-identical apart from the square
        frame = (frame + rng.integers(-8, 9, frame.shape)).clip(0, 255).astype(np.uint8)
    u0, v0 = int(round(u - SQUARE / 2)), int(round(v - SQUARE / 2))
    frame[max(v0, 0) : v0 + SQUARE, max(u0, 0) : u0 + SQUARE] = (220, 30, 30)
    return frame


def synthetic_episodes(
    n: int, steps: int = 8, seed: int = 0, splits: tuple[str, ...] = ("train",), metric_scale_m: float | None = 0.02
) -> list[EpisodeData]:
    """``n`` episodes of ``steps`` random square positions; split ``i`` is ``splits[i % len(splits)]``."""
    rng = np.random.default_rng(seed)
    episodes = []
    for i in range(n):
        uv = rng.uniform(SQUARE, SMALL - SQUARE, size=(steps, 2))
        episodes.append(
            EpisodeData(
                id=f"ep{i:03d}",
                frames=np.stack([frame_for(u, v, rng) for u, v in uv]),
                actions=np.stack([action_for(u, v) for u, v in uv]),
                split=splits[i % len(splits)],
                scene=f"room{i % 3}",
                objects=[f"object{i % 2}"],
                demo_id=i,
                scale=1.0,
                metric_scale_m=metric_scale_m,
                labels={"source": "synthetic"},
            )
        )
    return episodes
