"""``demoat fingers``: train the fingertip detector, label the gripper in videos."""

from __future__ import annotations

from pathlib import Path

import click


@click.group("fingers")
def cli() -> None:
    """The fingertip detector: train it from labelled frames, label the gripper in videos."""


@cli.command("train")
@click.option(
    "--labels",
    "labels_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    required=True,
    help="COCO keypoints (left_tip, right_tip) with attributes.gripper.",
)
@click.option(
    "--images",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    default=None,
    help="Folder of the labelled images (default: the labels file's folder).",
)
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True)
@click.option("--steps", type=click.IntRange(10, 100000), default=800, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
def fingers_train(labels_path: Path, images: Path | None, out: Path, steps: int, seed: int) -> None:
    """Train a detector (from scratch, CPU) and calibrate the open/closed threshold."""
    from tqdm import tqdm

    from core import coco
    from workers.fingers.detector import save
    from workers.fingers.train import evaluate, train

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
    click.echo(
        f"{len(labels)} labelled frames, {ckpt['seconds']:.0f} s: PCK@5px {m['pck5']:.3f}, "
        f"gripper accuracy {m['gripper_accuracy']:.3f} (threshold {ckpt['gripper']['threshold_px']:.1f} px)"
    )


@cli.command("predict")
@click.option("--model", type=click.Path(exists=True, dir_okay=False, path_type=Path), required=True)
@click.argument("source", type=click.Path(exists=True, path_type=Path))
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
def fingers_predict(model: Path, source: Path, out: Path) -> None:
    """Gripper state per frame of a video or image folder: OUT/gripper.csv."""
    from tqdm import tqdm

    from workers.fingers.detector import load
    from workers.fingers.predict import predict_source, write_csv

    ckpt = load(model)
    out.mkdir(parents=True, exist_ok=True)
    with tqdm(unit="frame", desc="fingers") as bar:
        rows = predict_source(ckpt, source, progress=lambda _f, m: bar.update(int(m.split()[0]) - bar.n))
    write_csv(out / "gripper.csv", rows)
    closed = sum(r["state"] for r in rows)
    click.echo(
        f"{len(rows)} frames: {closed} closed, {len(rows) - closed} open, "
        f"{sum(r['low_confidence'] for r in rows)} low-confidence; wrote {out / 'gripper.csv'}"
    )


@cli.command("labels-from-sim")
@click.argument("episodes", nargs=-1, required=True, type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
@click.option("--every", type=click.IntRange(1, 1000), default=5, show_default=True)
def fingers_labels_from_sim(episodes: tuple[Path, ...], out: Path, every: int) -> None:
    """COCO labels (240×240 frames) from simulated episodes' ground truth."""
    from core import coco
    from workers.fingers.sim_labels import from_sim_episodes

    path = from_sim_episodes(list(episodes), out, every=every)
    click.echo(f"{len(coco.read(path))} labelled frames in {path}")
