"""``demoat policy train|eval``: the offline counterparts of the training job and the metrics page.

The click group :data:`cli` is registered into the ``demoat`` command elsewhere; on its own::

    .venv/bin/python -m policy.cli train SNAPSHOT --model paper --augment crop,flip --steps 2000 --out runs/p
    .venv/bin/python -m policy.cli eval runs/p SNAPSHOT --split test

Example::

    >>> from click.testing import CliRunner
    >>> CliRunner().invoke(cli, ["--help"]).exit_code
    0
"""

from __future__ import annotations

import json

import click

from core.training import AUGMENTATIONS as NAMES
from core.training import EXTRA_AUGMENTATIONS, IDLE_STEPS, MODELS

# torch and the training code load inside the commands: `demoat --help` stays light


def _user_errors() -> tuple[type[Exception], ...]:
    from policy.augment import AugmentationError
    from policy.checkpoint import CheckpointError
    from policy.models import ModelError
    from policy.snapshot import SnapshotError

    return (SnapshotError, CheckpointError, AugmentationError, ModelError, ValueError)


def _augmentations(value: str) -> list[str]:
    if value.strip().lower() in ("", "none"):
        return []
    if value.strip().lower() == "paper":
        return list(NAMES)
    return [v.strip() for v in value.split(",") if v.strip()]


@click.group("policy")
def cli() -> None:
    """Train and evaluate behaviour-cloning policies on dataset snapshots."""


@cli.command("train")
@click.argument("snapshot", type=click.Path(exists=True, file_okay=False))
@click.option("--model", type=click.Choice(list(MODELS)), default="paper", show_default=True)
@click.option(
    "--model-param",
    "model_params",
    multiple=True,
    metavar="KEY=VALUE",
    help="a model hyper-parameter (JSON value), e.g. width=32; repeatable",
)
@click.option(
    "--augment",
    default="paper",
    show_default=True,
    help=f"comma-separated from {', '.join(NAMES + EXTRA_AUGMENTATIONS)}; 'paper' for all the paper's "
    f"({', '.join(NAMES)}), 'none' for none",
)
@click.option("--steps", type=int, default=10_000, show_default=True)
@click.option("--batch-size", type=int, default=16, show_default=True)
@click.option("--lr", type=float, default=1e-4, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--fraction", type=float, default=1.0, show_default=True, help="of the training split (nested)")
@click.option("--labels", type=click.Choice(["pipeline", "ground_truth"]), default="pipeline", show_default=True)
@click.option("--size", type=int, default=240, show_default=True, help="squashed frame side (preprocessing)")
@click.option("--crop", type=int, default=224, show_default=True, help="crop side (preprocessing)")
@click.option("--history", type=int, default=1, show_default=True, help="steps whose frames the policy sees")
@click.option("--checkpoint-every", type=int, default=500, show_default=True)
@click.option("--chunk", type=int, default=1, show_default=True, help="predict the poses up to CHUNK steps ahead")
@click.option("--min-step-norm", type=float, default=0.0, show_default=True, help="idle: steps shorter than this")
@click.option(
    "--idle-steps",
    type=click.Choice(list(IDLE_STEPS)),
    default="drop",
    show_default=True,
    help="idle steps left out, or teaching the gripper alone",
)
@click.option(
    "--ema",
    type=float,
    default=0.0,
    show_default=True,
    help="also keep a moving average of the weights (this decay per step, e.g. 0.999) in OUT/ema",
)
@click.option("--device", default="auto", show_default=True)
@click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True, help="checkpoint folder")
@click.option("--fresh", is_flag=True, help="start over instead of resuming the run in --out")
def train_command(
    snapshot,
    model,
    model_params,
    augment,
    steps,
    batch_size,
    lr,
    seed,
    fraction,
    labels,
    size,
    crop,
    history,
    checkpoint_every,
    chunk,
    min_step_norm,
    idle_steps,
    ema,
    device,
    out_dir,
    fresh,
) -> None:
    """Train a policy on SNAPSHOT into the checkpoint folder --out (resuming a run found there)."""
    from tqdm import tqdm

    from policy.train import TrainConfig, TrainingCancelled, train

    try:
        params = {k: json.loads(v) for k, v in (p.split("=", 1) for p in model_params)}
    except (ValueError, json.JSONDecodeError) as exc:
        raise click.UsageError(f"--model-param takes KEY=JSON_VALUE ({exc})") from exc
    cfg = TrainConfig(
        model=model,
        model_params=params,
        augmentations=_augmentations(augment),
        steps=steps,
        batch_size=batch_size,
        lr=lr,
        seed=seed,
        fraction=fraction,
        label_source=labels,
        preprocess={"size": size, "crop": crop, "history": history},
        checkpoint_every=checkpoint_every,
        chunk=chunk,
        min_step_norm=min_step_norm,
        idle_steps=idle_steps,
        ema=ema,
        device=device,
    )
    with tqdm(total=steps, desc=f"train {model}", unit="step") as bar:

        def progress(p):
            bar.n = p.step
            bar.set_postfix(loss=f"{p.loss:.4f}", **({} if p.val_loss is None else {"val": f"{p.val_loss:.4f}"}))
            bar.refresh()

        try:
            out = train(cfg, snapshot, out_dir, progress=progress, resume=not fresh)
        except TrainingCancelled as exc:
            raise click.ClickException(str(exc)) from exc
        except _user_errors() as exc:
            raise click.ClickException(str(exc)) from exc
    click.echo(f"checkpoint: {out}")


@cli.command("eval")
@click.argument("checkpoint", type=click.Path(exists=True, file_okay=False))
@click.argument("snapshot", type=click.Path(exists=True, file_okay=False))
@click.option("--split", type=click.Choice(["train", "val", "test"]), default="test", show_default=True)
@click.option("--labels", type=click.Choice(["pipeline", "ground_truth"]), default="pipeline", show_default=True)
@click.option("--bootstrap", type=int, default=1000, show_default=True)
@click.option("--json", "as_json", type=click.Path(dir_okay=False), help="also write the report here")
def eval_command(checkpoint, snapshot, split, labels, bootstrap, as_json) -> None:
    """Offline metrics of CHECKPOINT on a split of SNAPSHOT (BC-MSE against random, angles, gripper)."""
    from policy.metrics import evaluate, format_table
    from policy.runtime import load_policy
    from policy.snapshot import load_snapshot

    try:
        snap = load_snapshot(snapshot)
        policy = load_policy(checkpoint, task=snap.task)
        report = evaluate(policy, snap, split, ground_truth=labels == "ground_truth", bootstrap=bootstrap)
    except _user_errors() as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(format_table(report))
    if as_json:
        with open(as_json, "w") as f:
            json.dump(report, f, indent=1)


if __name__ == "__main__":
    cli()
