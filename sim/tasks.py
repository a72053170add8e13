"""Task set-ups: which objects go where, and the push target."""

from __future__ import annotations

import numpy as np

from sim.objects import draw, kinds
from sim.scene import SceneSpec, random_scene

TASKS = ("push", "stack")
# the object a task moves: push's only object; stack's small one, stacked on the large one (0)
MOVED_OBJECT = {"push": 0, "stack": 1}


def task_scene(
    rng: np.random.Generator, task: str, split: str, *, textureless: bool = False, look: str = "studio"
) -> SceneSpec:
    if task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, not {task!r}")
    spec = random_scene(rng, split, textureless=textureless, look=look)
    if task == "push":
        kind = rng.choice(kinds(split, push=True))
        obj = draw(rng, kind, "object")
        obj.xy = [float(rng.uniform(-0.08, 0.08)), float(rng.uniform(-0.06, 0.02))]
        obj.yaw = float(rng.uniform(0, np.pi))
        heading = np.pi / 2 + rng.uniform(-0.6, 0.6)
        dist = rng.uniform(0.12, 0.2)
        spec.target = [float(obj.xy[0] + dist * np.cos(heading)), float(obj.xy[1] + dist * np.sin(heading))]
        spec.objects = [obj]
    else:
        base = draw(rng, rng.choice(kinds(split, graspable=False, shapes=("box", "cylinder"))), "base")
        top = draw(rng, rng.choice(kinds(split, graspable=True)), "top")
        base.xy = [float(rng.uniform(-0.08, 0.08)), float(rng.uniform(0.06, 0.12))]
        base.yaw = float(rng.uniform(0, np.pi))
        # the small object stands in front of the large one, between it and the demonstrator
        gap = base.footprint_radius + top.footprint_radius + rng.uniform(0.05, 0.09)
        a = -np.pi / 2 + rng.uniform(-0.35, 0.35)
        top.xy = [float(base.xy[0] + gap * np.cos(a)), float(base.xy[1] + gap * np.sin(a))]
        top.yaw = float(rng.uniform(-0.4, 0.4))
        spec.objects = [base, top]
    return spec
