"""The ``demoat`` command line: each area registers its commands from its own module.

The root knows each command only by name and where it lives; a command's module is imported when
the command runs (or ``--help`` lists it), and those modules import their heavy libraries
(reconstruction, simulation, training) inside the commands, so ``demoat --help``, ``demoat up``
and the API stay light, and no area's commands import another's.
"""

from __future__ import annotations

import importlib

import click

# command name -> "module:attribute" of a click command or group
COMMANDS: dict[str, str] = {
    # the service
    "up": "server.commands:up",
    "api": "server.commands:api",
    "worker": "server.commands:worker",
    "db": "server.commands:db",
    "user": "server.commands:user",
    "health": "server.commands:health",
    # the pipeline and the finger detector
    "reconstruct": "workers.pipeline.cli:reconstruct",
    "fingers": "workers.fingers.cli:cli",
    # the simulated world
    "sim": "sim.cli:cli",
    # datasets, policies and the robot
    "dataset": "workers.datasets.cli:cli",
    "policy": "policy.cli:cli",
    "robot": "robot.cli:cli",
}


class AreaGroup(click.Group):
    """A group whose commands are imported from their areas' modules on first use."""

    def __init__(self, *args, commands_by_name: dict[str, str], **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._where = commands_by_name

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(name for name in self._where if self._load(name) is not None)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        return self._load(name) if name in self._where else None

    def _load(self, name: str) -> click.Command | None:
        module, attr = self._where[name].split(":")
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as e:
            if e.name and module.startswith(e.name):
                return None  # an area not installed here (e.g. a controller machine without the pipeline)
            raise
        cmd = getattr(mod, attr)
        cmd.name = name
        return cmd


@click.command(cls=AreaGroup, commands_by_name=COMMANDS, context_settings={"help_option_names": ["-h", "--help"]})
def main() -> None:
    """DemoAT: reacher-grabber demonstrations in, robot skills out."""


if __name__ == "__main__":
    main()
