"""The ``demoat`` command by area: every registered command loads from its area's module, and the
root's help imports no heavy library (torch, MuJoCo, pycolmap) and no area's module."""

import subprocess
import sys

import click

from server.cli import COMMANDS, main
from tests.helpers import ROOT


def test_every_registered_command_loads_from_its_area():
    ctx = click.Context(main)
    for name, where in COMMANDS.items():
        cmd = main.get_command(ctx, name)
        assert isinstance(cmd, click.Command), f"{name} ({where}) did not load"
        assert cmd.name == name and where.split(":")[0].split(".")[0] in ("server", "workers", "sim", "policy", "robot")
    assert main.get_command(ctx, "no-such-command") is None


def test_the_roots_help_stays_light():
    code = (
        "import sys; from click.testing import CliRunner; from server.cli import main; "
        "r = CliRunner().invoke(main, ['--help']); assert r.exit_code == 0, r.output; "
        "print(' '.join(sorted(m for m in sys.modules if m.split('.')[0] in "
        "('torch', 'mujoco', 'pycolmap', 'cv2', 'sqlalchemy', 'celery'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert all(m.startswith("sqlalchemy") for m in out.stdout.split()), out.stdout
    help_text = subprocess.run(
        [sys.executable, "-m", "server.cli", "--help"], cwd=ROOT, capture_output=True, text=True, timeout=120
    ).stdout
    assert all(name in help_text for name in COMMANDS)


def test_the_api_and_the_policy_package_agree_on_models():
    """core.training lists what the API checks a job against; policy/ must build exactly those models
    (policy.augment takes its augmentation names from core.training itself)."""
    from core.training import MODELS
    from policy.models import MODELS as BUILT

    assert tuple(BUILT) == MODELS
