"""``demoat dataset``: snapshots offline — from recorded simulated episodes (their ground truth, or
the pipeline's labels with the ground truth beside them), described, and exported to LeRobot."""

from __future__ import annotations

import json
from pathlib import Path

import click


@click.group("dataset")
def cli() -> None:
    """Dataset snapshots: build from simulated episodes, inspect, export to LeRobot v3.0."""


@cli.command("from-sim")
@click.argument("episodes", nargs=-1, required=True, type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="The snapshot folder to write (must not exist yet).",
)
@click.option(
    "--pipeline",
    "workspaces",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    default=None,
    help="A folder of pipeline workspaces named like the episodes (from `demoat reconstruct`): "
    "their labels become the actions, the simulator's ride along as ground truth.",
)
@click.option(
    "--fps",
    "frames_fps",
    type=click.FloatRange(0.1, 120),
    default=10.0,
    show_default=True,
    help="Frames sampled per second of video (the pipeline's rate).",
)
@click.option("--test-scenes", default="", help="Comma-separated scenes (e.g. room12,room13) held out for test.")
@click.option("--test-objects", default="", help="Comma-separated object kinds held out for test.")
@click.option(
    "--held-out-split",
    is_flag=True,
    help="Episodes recorded with --split heldout (held-out rooms and objects) go to test.",
)
@click.option("--val-fraction", type=click.FloatRange(0, 0.9), default=0.1, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
def from_sim(
    episodes, out, workspaces, frames_fps, test_scenes, test_objects, held_out_split, val_fraction, seed
) -> None:
    """A snapshot from recorded simulated episodes (``demoat sim record``)."""
    from tqdm import tqdm

    from policy.snapshot import SnapshotError, assign_splits, write_snapshot
    from workers.datasets.episodes import EpisodeError, from_sim_episode

    eps, tasks = [], set()
    for folder in tqdm(episodes, unit="episode", desc="episodes"):
        meta = json.loads((folder / "meta.json").read_text())
        tasks.add(meta["task"])
        ws = workspaces / folder.name if workspaces else None
        try:
            eps.append(from_sim_episode(folder, frames_fps=frames_fps, workspace=ws))
        except EpisodeError as e:
            raise click.ClickException(str(e)) from e
    if len(tasks) != 1:
        raise click.ClickException(f"the episodes mix tasks ({', '.join(sorted(tasks))}): one task per snapshot")
    split = lambda s: [x for x in s.split(",") if x]  # noqa: E731
    assign_splits(eps, split(test_scenes), split(test_objects), 0.0, val_fraction, seed)
    if held_out_split:
        for ep in eps:
            if ep.labels.get("sim_split") == "heldout":
                ep.split = "test"
    try:
        manifest = write_snapshot(
            out, eps, {"task": tasks.pop(), "seed": seed, "label_source": "pipeline" if workspaces else "ground_truth"}
        )
    except SnapshotError as e:
        raise click.ClickException(str(e)) from e
    counts = {s: sum(1 for e in manifest["episodes"] if e["split"] == s) for s in ("train", "val", "test")}
    click.echo(
        f"{len(eps)} episodes ({', '.join(f'{k} {v}' for k, v in counts.items())}) in {out}, "
        f"hash {manifest['hash'][:12]}"
    )


@cli.command("info")
@click.argument("snapshot", type=click.Path(exists=True, file_okay=False, path_type=Path))
def info(snapshot: Path) -> None:
    """Episodes and steps per split, scene and object; checks the content hash."""
    from policy.snapshot import SnapshotError, load_snapshot
    from workers.datasets.job import snapshot_counts

    try:
        snap = load_snapshot(snapshot, verify=True)
    except SnapshotError as e:
        raise click.ClickException(str(e)) from e
    counts = snapshot_counts(snapshot)
    click.echo(
        f"{snap.id}: task {snap.task}, hash {snap.hash[:12]} (verified), {counts['episodes']} episodes, "
        f"{counts['steps']} steps"
    )
    for key in ("by_split", "by_scene", "by_object"):
        rows = ", ".join(f"{k} {v['episodes']}/{v['steps']}" for k, v in counts[key].items())
        click.echo(f"  {key.removeprefix('by_')} (episodes/steps): {rows}")


@cli.command("export-lerobot")
@click.argument("snapshot", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
@click.option("--fps", type=click.FloatRange(0.1, 120), default=10.0, show_default=True)
def export_lerobot_cmd(snapshot: Path, out: Path, fps: float) -> None:
    """Write the snapshot in the LeRobot dataset v3.0 layout (docs/datasets.md)."""
    from tqdm import tqdm

    from workers.datasets.lerobot import export_lerobot

    with tqdm(total=100, unit="%", desc="export") as bar:

        def progress(fraction: float, message: str) -> None:
            bar.n = round(100 * fraction)
            bar.set_postfix_str(message[:40])
            bar.refresh()

        try:
            path = export_lerobot(snapshot, out, fps=fps, progress=progress)
        except ValueError as e:
            raise click.ClickException(str(e)) from e
    click.echo(f"wrote {path}")
