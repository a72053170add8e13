"""``demoat sim``: record scripted demonstrations in the simulated world."""

from __future__ import annotations

import json
from pathlib import Path

import click

from sim.scene import LOOKS


@click.group("sim")
def cli() -> None:
    """The simulated world: record demonstrations with ground truth."""


def _resolution(_ctx, _param, value: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError as e:
        raise click.BadParameter("use WIDTHxHEIGHT, e.g. 640x480") from e
    if not (32 <= w <= 4096 and 32 <= h <= 4096):
        raise click.BadParameter("width and height must be between 32 and 4096")
    return w, h


@cli.command("record")
@click.option("--task", type=click.Choice(["push", "stack"]), required=True)
@click.option("--episodes", type=click.IntRange(1, 100000), default=1, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True, help="Episode i uses seed SEED+i.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
@click.option(
    "--split",
    type=click.Choice(["train", "heldout"]),
    default="train",
    show_default=True,
    help="Training or held-out objects and rooms.",
)
@click.option("--fps", type=click.IntRange(5, 120), default=30, show_default=True)
@click.option("--resolution", default="640x480", show_default=True, callback=_resolution)
@click.option(
    "--aberrant-rate",
    type=click.FloatRange(0, 1),
    default=0.0,
    show_default=True,
    help="Share of episodes recorded the way real ones go wrong.",
)
@click.option(
    "--look",
    type=click.Choice(LOOKS),
    default="studio",
    show_default=True,
    help="The rooms' surfaces: random shapes for structure from motion; wood, cloth, paper and paint;"
    " or that with the table in use (printed cloth or worn wood under magazines, books and mats).",
)
def sim_record(task, episodes, seed, out, split, fps, resolution, aberrant_rate, look) -> None:
    """Record scripted demonstrations: video.mp4, groundtruth.txt and meta.json per episode."""
    from tqdm import tqdm

    from sim.record import episode_configs, record_episode

    width, height = resolution
    configs = episode_configs(
        task, episodes, seed, split, aberrant_rate, fps=fps, width=width, height=height, look=look
    )
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    with tqdm(configs, unit="episode", desc=f"recording {task}") as bar:
        for cfg in bar:
            r = record_episode(cfg, out / f"{task}_{cfg.seed:06d}")
            rows.append(
                {
                    "episode": Path(r.path).name,
                    "seed": cfg.seed,
                    "frames": r.frames,
                    "success": r.success,
                    "aberrant": r.aberrant,
                }
            )
            bar.set_postfix(success=f"{sum(x['success'] for x in rows)}/{len(rows)}")
    index = out / "index.json"
    previous = json.loads(index.read_text()) if index.exists() else []
    keep = [p for p in previous if p["episode"] not in {r["episode"] for r in rows}]
    index.write_text(json.dumps(keep + rows, indent=1) + "\n")
    click.echo(f"{len(rows)} episodes in {out}: {sum(r['success'] for r in rows)} succeeded")
