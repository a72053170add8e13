"""A simulated DemoAT world on MuJoCo: the reacher-grabber, scenes, objects, demonstrators.

Rendering is headless: EGL where a libEGL is present, OSMesa otherwise. The choice must be made
before MuJoCo is imported, so it happens here (an explicit ``MUJOCO_GL`` wins).
"""

from __future__ import annotations

import ctypes.util
import os

if "MUJOCO_GL" not in os.environ:
    os.environ["MUJOCO_GL"] = "egl" if ctypes.util.find_library("EGL") else "osmesa"
if os.environ["MUJOCO_GL"] == "osmesa":
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
