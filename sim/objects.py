"""The object library, with a fixed split into training and held-out objects.

Each kind is a shape family with a size range; an episode draws sizes, colour and mass from the
seed. The held-out kinds never appear in training episodes, so closed-loop evaluation on them
measures generalisation to unseen objects, as the paper's did.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

SPLITS = ("train", "heldout")


@dataclass(frozen=True)
class ObjectKind:
    name: str
    shape: str  # box | cylinder | mug
    # half-extents (box: x, y, z), or (radius, radius, half-height) for cylinders and mugs
    size_lo: tuple[float, float, float]
    size_hi: tuple[float, float, float]
    split: str
    graspable: bool  # small enough for the grabber's 9 cm opening


@dataclass
class ObjectSpec:
    kind: str
    shape: str
    size: list[float]
    rgba: list[float]
    mass: float
    friction: float
    role: str = ""  # push: "object"; stack: "top" (small) or "base" (large)
    xy: list[float] = field(default_factory=lambda: [0.0, 0.0])
    yaw: float = 0.0

    @property
    def half_height(self) -> float:
        return self.size[2]

    def vertical_half_extent(self, R: np.ndarray) -> float:
        """Half the object's height as it stands now (``R``: its body-to-world rotation): its
        ``half_height`` upright; lying on a side, another half-extent (a box) or its radius (a
        cylinder or mug, whose handle is left out).

        >>> spec = ObjectSpec("can", "cylinder", [0.02, 0.02, 0.03], [1, 1, 1, 1], 0.1, 0.8)
        >>> round(spec.vertical_half_extent(np.eye(3)), 3), round(spec.vertical_half_extent(np.eye(3)[[0, 2, 1]]), 3)
        (0.03, 0.02)
        """
        up = np.abs(np.asarray(R, dtype=float)[2])  # the world's up axis in the body's frame
        if self.shape == "box":
            return float(up @ np.asarray(self.size, dtype=float))
        return float(up[2] * self.size[2] + np.sqrt(max(0.0, 1.0 - up[2] ** 2)) * self.size[0])

    @property
    def footprint_radius(self) -> float:
        if self.shape == "box":
            return float(np.hypot(self.size[0], self.size[1]))
        return self.size[0]

    def to_json(self) -> dict:
        return asdict(self)


KINDS: tuple[ObjectKind, ...] = (
    # training objects
    ObjectKind("cube", "box", (0.018, 0.018, 0.018), (0.024, 0.024, 0.024), "train", True),
    ObjectKind("brick", "box", (0.018, 0.028, 0.018), (0.022, 0.035, 0.022), "train", True),
    ObjectKind("can", "cylinder", (0.018, 0.018, 0.022), (0.024, 0.024, 0.03), "train", True),
    ObjectKind("puck", "cylinder", (0.022, 0.022, 0.015), (0.026, 0.026, 0.02), "train", True),
    ObjectKind("crate", "box", (0.04, 0.04, 0.03), (0.055, 0.055, 0.045), "train", False),
    ObjectKind("tin", "cylinder", (0.04, 0.04, 0.03), (0.05, 0.05, 0.045), "train", False),
    ObjectKind("mug", "mug", (0.025, 0.025, 0.03), (0.03, 0.03, 0.04), "train", False),
    ObjectKind("book", "box", (0.05, 0.065, 0.02), (0.06, 0.075, 0.03), "train", False),
    # held-out objects: other proportions and families
    ObjectKind("dice", "box", (0.015, 0.015, 0.015), (0.02, 0.02, 0.02), "heldout", True),
    ObjectKind("spool", "cylinder", (0.02, 0.02, 0.028), (0.023, 0.023, 0.035), "heldout", True),
    ObjectKind("shoebox", "box", (0.05, 0.045, 0.035), (0.06, 0.055, 0.05), "heldout", False),
    ObjectKind("jar", "cylinder", (0.035, 0.035, 0.04), (0.045, 0.045, 0.05), "heldout", False),
    ObjectKind("teacup", "mug", (0.03, 0.03, 0.025), (0.035, 0.035, 0.03), "heldout", False),
)


def pushable(kind: ObjectKind) -> bool:
    """Low enough that the slanted fingers meet its side, small enough not to spin off the pusher."""
    return kind.size_hi[2] <= 0.04 and max(kind.size_hi[:2]) <= 0.04


def kinds(
    split: str, *, graspable: bool | None = None, shapes: tuple[str, ...] | None = None, push: bool = False
) -> list[ObjectKind]:
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, not {split!r}")
    return [
        k
        for k in KINDS
        if k.split == split
        and (graspable is None or k.graspable == graspable)
        and (shapes is None or k.shape in shapes)
        and (not push or pushable(k))
    ]


def draw(rng: np.random.Generator, kind: ObjectKind, role: str) -> ObjectSpec:
    size = [float(rng.uniform(lo, hi)) for lo, hi in zip(kind.size_lo, kind.size_hi, strict=True)]
    if kind.shape != "box":
        size[1] = size[0]
    hue = rng.random(3)
    rgba = [float(0.15 + 0.8 * h) for h in hue] + [1.0]
    volume = 8 * size[0] * size[1] * size[2] if kind.shape == "box" else np.pi * size[0] ** 2 * 2 * size[2]
    density = rng.uniform(250, 700)  # kg/m³: wood, cardboard, plastic
    return ObjectSpec(
        kind=kind.name,
        shape=kind.shape,
        size=size,
        rgba=rgba,
        mass=float(max(0.02, volume * density)),
        friction=float(rng.uniform(0.7, 1.0)),
        role=role,
    )
