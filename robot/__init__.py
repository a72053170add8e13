"""The robot controller: one Robot interface, its drivers (sim, sim-xarm7, xarm7), one safety layer,
the control loop that records episodes, and the controller service (its own process, HTTP).

See docs/robot.md. ``robot`` imports ``core``; ``policy`` only lazily where a checkpoint is loaded;
``sim`` only inside the simulated drivers; never ``server`` or ``workers``.
"""
