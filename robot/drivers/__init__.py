"""The drivers, by name; each imports its dependencies (MuJoCo, the xArm SDK) only when made.

Example::

    robot = make_robot("sim", {"task": "push", "width": 160, "height": 120})
"""

from __future__ import annotations

import importlib

from robot.base import Robot, RobotConfig

DRIVERS = {
    "sim": ("robot.drivers.sim", "SimRobot"),
    "sim-xarm7": ("robot.drivers.sim_xarm7", "SimXArm7Robot"),
    "xarm7": ("robot.drivers.xarm7", "XArm7Robot"),
}


def driver_class(name: str) -> type[Robot]:
    if name not in DRIVERS:
        raise ValueError(f"unknown driver {name!r}; one of {sorted(DRIVERS)}")
    module, cls = DRIVERS[name]
    return getattr(importlib.import_module(module), cls)


def make_robot(name: str, config: dict | RobotConfig | None = None, **kw) -> Robot:
    """A robot of driver ``name`` from its config (a dict of its config class's fields, or the object)."""
    cls = driver_class(name)
    if not isinstance(config, RobotConfig):
        config = cls.config_class.from_dict(config)
    return cls(config, **kw)
