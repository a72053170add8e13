"""``demoat robot …``: serve the controller, and talk to a running one (status, arm, e-stop).

``cli`` is the click group (named ``robot``) that the main ``demoat`` command registers; it also
runs alone: ``python -m robot.cli serve --driver sim --port 8765``.

The config file (JSON, or TOML by its ``.toml`` suffix) holds the service's fields::

    {"driver": "xarm7", "token": "…", "episodes_dir": "/data/episodes",
     "robot": {"ip": "192.168.1.185", "camera_device": 0, "safety": {"max_speed_m_s": 0.2}}}

The token comes from ``--token``, else ``$DEMOAT_ROBOT_TOKEN``, else the file; with none, ``serve``
makes one and prints it once.

Examples::

    demoat robot serve --driver sim --config robot.json --port 8765
    demoat robot estop --url http://127.0.0.1:8765
    demoat robot arm --url http://127.0.0.1:8765 --operator alice      # token from $DEMOAT_ROBOT_TOKEN
"""

from __future__ import annotations

import json
import os
import secrets
import sys
import tomllib
from pathlib import Path

import click

from robot.drivers import DRIVERS

TOKEN_ENV = "DEMOAT_ROBOT_TOKEN"


def load_config(path: Path | None) -> dict:
    if path is None:
        return {}
    text = path.read_text()
    return tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)


@click.group("robot")
def cli() -> None:
    """The robot controller service and its operator commands."""


@cli.command()
@click.option("--driver", type=click.Choice(sorted(DRIVERS)), default=None, help="default: the config's, else sim")
@click.option("--config", "config_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None)
@click.option("--host", default=None, help="default 127.0.0.1 (the robot's computer only)")
@click.option("--port", type=int, default=None, help="default 8765")
@click.option("--token", default=None, help=f"bearer token; default ${TOKEN_ENV} or the config's")
@click.option("--episodes-dir", type=click.Path(file_okay=False, path_type=Path), default=None)
def serve(driver, config_path, host, port, token, episodes_dir) -> None:
    """Run the controller service (FastAPI + uvicorn) for one robot."""
    import uvicorn

    from robot.service import ServiceConfig, create_app

    raw = load_config(config_path)
    known = set(ServiceConfig.__dataclass_fields__)
    unknown = set(raw) - known
    if unknown:
        raise click.UsageError(f"unknown config keys {sorted(unknown)}; known: {sorted(known)}")
    cfg = ServiceConfig(**raw)
    cfg.driver = driver or cfg.driver
    cfg.host = host or cfg.host
    cfg.port = port or cfg.port
    cfg.episodes_dir = Path(episodes_dir or cfg.episodes_dir)
    cfg.policy_cache = Path(cfg.policy_cache)
    cfg.token = token or os.environ.get(TOKEN_ENV) or cfg.token
    if not cfg.token:
        cfg.token = secrets.token_urlsafe(24)
        click.echo(f"no token given: this run's token is {cfg.token}", err=True)
    app = create_app(cfg)
    click.echo(f"robot service: driver {cfg.driver} on http://{cfg.host}:{cfg.port}", err=True)
    uvicorn.run(app, host=cfg.host, port=cfg.port, log_level="warning")


def _client(url: str, token: str | None):
    import httpx

    headers = {}
    token = token or os.environ.get(TOKEN_ENV)
    if token:
        headers["Authorization"] = f"Bearer {token}"
    return httpx.Client(base_url=url.rstrip("/"), headers=headers, timeout=10)


def _post(url: str, token: str | None, route: str, body: dict | None = None) -> None:
    import httpx

    try:
        with _client(url, token) as c:
            r = c.post(route, json=body or {})
    except httpx.HTTPError as e:
        click.echo(f"could not reach the robot service at {url}: {e}", err=True)
        sys.exit(1)
    click.echo(json.dumps(r.json(), indent=1))
    if r.status_code >= 400:
        sys.exit(1)


url_option = click.option("--url", default="http://127.0.0.1:8765", show_default=True)
token_option = click.option("--token", default=None, help=f"default ${TOKEN_ENV}")


@cli.command()
@url_option
@click.option("--operator", default="cli")
def estop(url, operator) -> None:
    """E-stop the robot now (no token needed: stopping is always allowed)."""
    _post(url, None, "/api/estop", {"operator": operator})


@cli.command()
@url_option
@token_option
@click.option("--operator", required=True, help="who takes responsibility for the robot's motion")
def arm(url, token, operator) -> None:
    """Arm the robot: nothing moves until an operator has."""
    _post(url, token, "/api/arm", {"operator": operator})


@cli.command()
@url_option
@token_option
def disarm(url, token) -> None:
    """Disarm the robot: it refuses motion until armed again."""
    _post(url, token, "/api/disarm", {"operator": "cli"})


@cli.command()
@url_option
@token_option
def reset(url, token) -> None:
    """Release the e-stop and clear a fault (the robot stays disarmed)."""
    _post(url, token, "/api/reset", {"operator": "cli"})


@cli.command()
@url_option
@token_option
def status(url, token) -> None:
    """Print the service's status (driver, armed, fault, busy, last episode, counts)."""
    with _client(url, token) as c:
        r = c.get("/api/status")
    click.echo(json.dumps(r.json(), indent=1))
    if r.status_code >= 400:
        sys.exit(1)


if __name__ == "__main__":
    cli()
