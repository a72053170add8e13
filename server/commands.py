"""The service's commands: ``demoat up``, ``api``, ``worker``, ``db``, ``user``, ``health``."""

from __future__ import annotations

import json
import os
import socket
import sys
from pathlib import Path

import click

from server.models import Role


def _apply_data_dir(data_dir: Path | None) -> None:
    if data_dir is not None:
        os.environ["DEMOAT_DATA_DIR"] = str(data_dir.expanduser().resolve())
    from server.db import get_engine, get_sessionmaker
    from server.settings import get_settings

    get_settings.cache_clear()
    get_engine.cache_clear()
    get_sessionmaker.cache_clear()


data_dir_option = click.option(
    "--data-dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Where the embedded database, broker and blobs live (env DEMOAT_DATA_DIR; default ./demoat-data).",
)


@click.command()
@click.option("--host", default="127.0.0.1", show_default=True, help="Address the API listens on.")
@click.option("--port", default=8000, show_default=True, type=int, help="Port of the API and web pages.")
@data_dir_option
@click.option(
    "--workers",
    "concurrency",
    default=1,
    show_default=True,
    type=click.IntRange(1, 64),
    help="Celery worker processes for the cpu and gpu queues.",
)
@click.option(
    "--admin-password",
    envvar="DEMOAT_ADMIN_PASSWORD",
    default=None,
    help="Password for the first admin (default: random, printed once).",
)
def up(host: str, port: int, data_dir: Path | None, concurrency: int, admin_password: str | None) -> None:
    """Start the whole product on this machine: API, web pages and a worker.

    With the embedded defaults (SQLite, an SQLite-backed broker, a local blob directory) nothing
    else needs installing. Ctrl-C stops everything.
    """
    _apply_data_dir(data_dir)
    from server.bootstrap import prepare_database
    from server.settings import get_settings
    from server.up import Child, Supervisor, api_argv, worker_argv

    settings = get_settings()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, DEMOAT_DATA_DIR=str(settings.data_dir))
    if not os.environ.get("DEMOAT_SECRET_KEY"):
        env["DEMOAT_SECRET_KEY"] = settings.resolved_secret_key()
    first_admin = prepare_database(settings.database_url, admin_password)

    base = f"http://{'127.0.0.1' if host in ('0.0.0.0', '::') else host}:{port}"
    sup = Supervisor(
        [
            Child("api", api_argv(host, port)),
            Child("worker", worker_argv(concurrency, "cpu,gpu", f"demoat-{os.getpid()}@{socket.gethostname()}")),
        ],
        env=env,
    )
    sup.start()
    click.echo(f"DemoAT is starting at {base}/  (health: {base}/api/health)")
    click.echo(f"Data directory: {settings.data_dir}")
    if first_admin:
        click.echo(f"First start: log in as '{first_admin.username}' with password '{first_admin.password}'")
        click.echo("  (shown once; add users with `demoat user create --role ROLE NAME`)")
    click.echo("Press Ctrl-C to stop.")
    code = sup.wait()
    click.echo("DemoAT stopped.")
    sys.exit(code)


@click.command()
@click.option("--host", default="0.0.0.0", show_default=True)
@click.option("--port", default=8000, show_default=True, type=int)
def api(host: str, port: int) -> None:
    """Run only the API (for a multi-machine deployment); settings from DEMOAT_* variables."""
    from server.up import api_argv

    os.execv(sys.executable, api_argv(host, port))


@click.command()
@click.option("--queues", default="cpu", show_default=True, help="Comma-separated: cpu, gpu.")
@click.option("--concurrency", default=1, show_default=True, type=click.IntRange(1, 256))
def worker(queues: str, concurrency: int) -> None:
    """Run one Celery worker (add these on more machines, pointed at the same Redis/PostgreSQL)."""
    from server.up import worker_argv

    os.execv(sys.executable, worker_argv(concurrency, queues, f"{queues.replace(',', '+')}@{socket.gethostname()}"))


@click.group()
def db() -> None:
    """Database schema migrations."""


@db.command("upgrade")
@click.argument("revision", default="head")
@data_dir_option
def db_upgrade(revision: str, data_dir: Path | None) -> None:
    """Upgrade the schema (default: to the newest revision)."""
    _apply_data_dir(data_dir)
    from server.migrate import upgrade

    upgrade(None, revision)


@db.command("downgrade")
@click.argument("revision")
@data_dir_option
def db_downgrade(revision: str, data_dir: Path | None) -> None:
    """Downgrade the schema to REVISION ('base' removes every table)."""
    _apply_data_dir(data_dir)
    from server.migrate import downgrade

    downgrade(None, revision)


@click.group()
def user() -> None:
    """Users and their API tokens."""


@user.command("create")
@click.argument("name")
@click.option("--role", type=click.Choice([r.value for r in Role]), required=True)
@click.option("--password", default=None, help="Allow browser login with this password.")
@data_dir_option
def user_create(name: str, role: str, password: str | None, data_dir: Path | None) -> None:
    """Create user NAME and print an API token for it (shown once)."""
    _apply_data_dir(data_dir)
    from sqlalchemy import select

    from server.auth import create_user, issue_token
    from server.db import session_scope
    from server.migrate import upgrade
    from server.models import TokenKind, User

    upgrade()
    with session_scope() as s:
        if s.execute(select(User.id).where(User.username == name)).first():
            raise click.ClickException(f"user {name!r} already exists")
        try:
            u = create_user(s, name, Role(role), password)
        except ValueError as e:
            raise click.ClickException(str(e)) from e
        _, secret = issue_token(s, u, TokenKind.api, name="cli")
    click.echo(f"API token for {name} ({role}), shown once; send it as 'Authorization: Bearer <token>':", err=True)
    click.echo(secret)


@click.command()
@data_dir_option
def health(data_dir: Path | None) -> None:
    """Check database, broker, storage and workers; exit 1 when something is down."""
    _apply_data_dir(data_dir)
    from server.db import get_sessionmaker
    from server.health import health as check
    from server.settings import get_settings

    with get_sessionmaker()() as s:
        report = check(s, get_settings())
    click.echo(json.dumps(report.model_dump(mode="json"), indent=2))
    sys.exit(0 if report.status == "ok" else 1)
