"""The ``demoat`` command line.

Commands that need the pipeline's heavy libraries (simulation, reconstruction, training) import
them inside the command, so ``demoat up`` and the API stay light.
"""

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


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def main() -> None:
    """DemoAT: reacher-grabber demonstrations in, robot skills out."""


@main.command()
@click.option("--host", default="127.0.0.1", show_default=True, help="Address the API listens on.")
@click.option("--port", default=8000, show_default=True, type=int, help="Port of the API and web pages.")
@data_dir_option
@click.option("--workers", "concurrency", default=1, show_default=True, type=click.IntRange(1, 64),
              help="Celery worker processes for the cpu and gpu queues.")
@click.option("--admin-password", envvar="DEMOAT_ADMIN_PASSWORD", default=None,
              help="Password for the first admin (default: random, printed once).")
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


@main.command()
@click.option("--host", default="0.0.0.0", show_default=True)
@click.option("--port", default=8000, show_default=True, type=int)
def api(host: str, port: int) -> None:
    """Run only the API (for a multi-machine deployment); settings from DEMOAT_* variables."""
    from server.up import api_argv

    os.execv(sys.executable, api_argv(host, port))


@main.command()
@click.option("--queues", default="cpu", show_default=True, help="Comma-separated: cpu, gpu.")
@click.option("--concurrency", default=1, show_default=True, type=click.IntRange(1, 256))
def worker(queues: str, concurrency: int) -> None:
    """Run one Celery worker (add these on more machines, pointed at the same Redis/PostgreSQL)."""
    from server.up import worker_argv

    os.execv(sys.executable, worker_argv(concurrency, queues, f"{queues.replace(',', '+')}@{socket.gethostname()}"))


@main.group()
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


@main.group()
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
    click.echo(secret)


@main.command()
@click.argument("source", type=click.Path(exists=True, path_type=Path))
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
@click.option("--fps", "frames_fps", type=click.FloatRange(0.1, 120), default=10.0, show_default=True,
              help="Frames sampled per second of video.")
@click.option("--mask", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="Static tool mask (PNG, black where the grabber is).")
@click.option("--intrinsics", default=None, help="Known PINHOLE intrinsics 'fx,fy,cx,cy' (else self-calibrate).")
@click.option("--mapper", type=click.Choice(["incremental", "global"]), default="incremental", show_default=True)
@click.option("--upsample", is_flag=True,
              help="SIFT on frames upsampled ×2: about 3× slower, finer trajectories from small frames.")
def reconstruct(source: Path, out: Path, frames_fps: float, mask: Path | None, intrinsics: str | None,
                mapper: str, upsample: bool) -> None:
    """Recover the camera trajectory and actions of a video or an image folder (sorted names).

    Writes OUT/trajectory.txt (TUM), OUT/actions.csv and OUT/report.json.
    """
    from tqdm import tqdm

    from workers.pipeline.offline import run_offline

    K = None
    if intrinsics:
        try:
            K = [float(v) for v in intrinsics.split(",")]
            assert len(K) == 4
        except (ValueError, AssertionError) as e:
            raise click.BadParameter("use fx,fy,cx,cy", param_hint="--intrinsics") from e
    with tqdm(total=100, unit="%", desc="reconstruct", bar_format="{l_bar}{bar}| {n:.0f}% {postfix}") as bar:
        try:
            report = run_offline(source, out, frames_fps=frames_fps, mask=mask, intrinsics=K, mapper=mapper,
                                 upsample=upsample, bar=bar)
        except ValueError as e:
            raise click.ClickException(str(e)) from e
    click.echo(f"{report['registered']}/{report['frames']} frames registered; "
               f"{len(report['flags'])} flags: {', '.join(f['flag'] for f in report['flags']) or 'none'}")
    click.echo(f"wrote {out / 'trajectory.txt'}, {out / 'actions.csv'}, {out / 'report.json'}")


@main.group()
def fingers() -> None:
    """The fingertip detector: train it from labelled frames, label the gripper in videos."""


@fingers.command("train")
@click.option("--labels", "labels_path", type=click.Path(exists=True, dir_okay=False, path_type=Path), required=True,
              help="COCO keypoints (left_tip, right_tip) with attributes.gripper.")
@click.option("--images", type=click.Path(exists=True, file_okay=False, path_type=Path), default=None,
              help="Folder of the labelled images (default: the labels file's folder).")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True)
@click.option("--steps", type=click.IntRange(10, 100000), default=800, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
def fingers_train(labels_path: Path, images: Path | None, out: Path, steps: int, seed: int) -> None:
    """Train a detector (from scratch, CPU) and calibrate the open/closed threshold."""
    from tqdm import tqdm

    from core import coco
    from workers.fingers.train import evaluate, save, train

    labels = coco.read(labels_path)
    if not labels:
        raise click.ClickException(f"{labels_path} holds no grabber annotations")
    images = images or labels_path.parent
    with tqdm(total=steps, unit="step", desc="training") as bar:
        def progress(f: float, msg: str) -> None:
            bar.n = int(f * steps)
            bar.set_postfix_str(msg.split(" ", 2)[-1])
            bar.refresh()

        try:
            ckpt = train(labels, images, steps=steps, seed=seed, progress=progress)
        except ValueError as e:
            raise click.ClickException(str(e)) from e
    ckpt["train_metrics"] = evaluate(ckpt, labels, images)
    out.parent.mkdir(parents=True, exist_ok=True)
    save(ckpt, out)
    m = ckpt["train_metrics"]
    click.echo(f"{len(labels)} labelled frames, {ckpt['seconds']:.0f} s: PCK@5px {m['pck5']:.3f}, "
               f"gripper accuracy {m['gripper_accuracy']:.3f} (threshold {ckpt['gripper']['threshold_px']:.1f} px)")


@fingers.command("predict")
@click.option("--model", type=click.Path(exists=True, dir_okay=False, path_type=Path), required=True)
@click.argument("source", type=click.Path(exists=True, path_type=Path))
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
def fingers_predict(model: Path, source: Path, out: Path) -> None:
    """Gripper state per frame of a video or image folder: OUT/gripper.csv."""
    from tqdm import tqdm

    from workers.fingers.predict import predict_source, write_csv
    from workers.fingers.train import load

    ckpt = load(model)
    out.mkdir(parents=True, exist_ok=True)
    with tqdm(unit="frame", desc="fingers") as bar:
        rows = predict_source(ckpt, source, progress=lambda _f, m: bar.update(int(m.split()[0]) - bar.n))
    write_csv(out / "gripper.csv", rows)
    closed = sum(r["state"] for r in rows)
    click.echo(f"{len(rows)} frames: {closed} closed, {len(rows) - closed} open, "
               f"{sum(r['low_confidence'] for r in rows)} low-confidence; wrote {out / 'gripper.csv'}")


@fingers.command("labels-from-sim")
@click.argument("episodes", nargs=-1, required=True, type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
@click.option("--every", type=click.IntRange(1, 1000), default=5, show_default=True)
def fingers_labels_from_sim(episodes: tuple[Path, ...], out: Path, every: int) -> None:
    """COCO labels (240×240 frames) from simulated episodes' ground truth."""
    from core import coco

    path = coco.from_sim_episodes(list(episodes), out, every=every)
    click.echo(f"{len(coco.read(path))} labelled frames in {path}")


@main.group()
def sim() -> None:
    """The simulated world: record demonstrations with ground truth."""


def _resolution(_ctx, _param, value: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError as e:
        raise click.BadParameter("use WIDTHxHEIGHT, e.g. 640x480") from e
    if not (32 <= w <= 4096 and 32 <= h <= 4096):
        raise click.BadParameter("width and height must be between 32 and 4096")
    return w, h


@sim.command("record")
@click.option("--task", type=click.Choice(["push", "stack"]), required=True)
@click.option("--episodes", type=click.IntRange(1, 100000), default=1, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True, help="Episode i uses seed SEED+i.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
@click.option("--split", type=click.Choice(["train", "heldout"]), default="train", show_default=True,
              help="Training or held-out objects and rooms.")
@click.option("--fps", type=click.IntRange(5, 120), default=30, show_default=True)
@click.option("--resolution", default="640x480", show_default=True, callback=_resolution)
@click.option("--aberrant-rate", type=click.FloatRange(0, 1), default=0.0, show_default=True,
              help="Share of episodes recorded the way real ones go wrong.")
def sim_record(task, episodes, seed, out, split, fps, resolution, aberrant_rate) -> None:
    """Record scripted demonstrations: video.mp4, groundtruth.txt and meta.json per episode."""
    from tqdm import tqdm

    from sim.record import episode_configs, record_episode

    width, height = resolution
    configs = episode_configs(task, episodes, seed, split, aberrant_rate, fps=fps, width=width, height=height)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    with tqdm(configs, unit="episode", desc=f"recording {task}") as bar:
        for cfg in bar:
            r = record_episode(cfg, out / f"{task}_{cfg.seed:06d}")
            rows.append({"episode": Path(r.path).name, "seed": cfg.seed, "frames": r.frames,
                         "success": r.success, "aberrant": r.aberrant})
            bar.set_postfix(success=f"{sum(x['success'] for x in rows)}/{len(rows)}")
    index = out / "index.json"
    previous = json.loads(index.read_text()) if index.exists() else []
    keep = [p for p in previous if p["episode"] not in {r["episode"] for r in rows}]
    index.write_text(json.dumps(keep + rows, indent=1) + "\n")
    click.echo(f"{len(rows)} episodes in {out}: {sum(r['success'] for r in rows)} succeeded")


@main.command()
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


if __name__ == "__main__":
    main()
