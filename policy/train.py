"""Training a policy on a snapshot: a short loop over named helpers, resumable after a kill.

``train(config, snapshot, out_dir)`` writes a checkpoint folder (``policy.checkpoint``) with loss
curves (``curves.json``: train loss per step, validation loss every ``eval_every`` steps) and keeps
its resumable state under ``out_dir/training`` every ``checkpoint_every`` steps. Started again with
``resume=True`` (a job redelivered after its worker died), it continues from that state and ends
with the same number of steps; on the CPU the result is the same as an uninterrupted run's.

With ``ema`` (a decay per step, e.g. 0.999), training also keeps an exponential moving average of
the weights (``torch.optim.swa_utils.AveragedModel``; Diffusion Policy and robomimic act on such
averaged weights) and writes it as a checkpoint folder of its own, ``out_dir/ema``; the folder
itself keeps the last step's weights. The average changes nothing in the training itself.

A ``progress`` callback receives a :class:`Progress` each step; returning False cancels: the state
is saved and :class:`TrainingCancelled` raised (an exception from the callback saves and propagates).

Example::

    >>> cfg = TrainConfig(model="paper", steps=2000, augmentations=["crop", "flip"])
    >>> train(cfg, "snapshots/push-1a2b", "runs/push-paper", progress=print)   # doctest: +SKIP
    PosixPath('runs/push-paper')
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import torch
from torch import nn
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

from core.training import AUGMENTATIONS
from policy.augment import Augment, check_names, flip_actions
from policy.checkpoint import save_checkpoint, write_atomic
from policy.chunk import target_width
from policy.dataset import IDLE_STEPS, SnapshotSteps
from policy.loss import LossWeights, bc_loss
from policy.models import MODELS, ModelError, build_model
from policy.preprocess import Preprocess, from_config
from policy.resume import STATE_DIR, latest_step, load_state, save_state
from policy.snapshot import Snapshot, SnapshotError, load_snapshot

KEPT_DIR = "checkpoints"  # the intermediate checkpoints keep_every asks for
EMA_DIR = "ema"  # the moving average of the weights, a checkpoint folder of its own (``ema``)
PAPER_AUGMENTATIONS = AUGMENTATIONS  # every augmentation of the paper (core.training)


@dataclass
class TrainConfig:
    """Everything a run depends on; saved in the checkpoint (``training`` and the top-level keys)."""

    model: str = "paper"
    model_params: dict = field(default_factory=dict)
    augmentations: list[str] = field(default_factory=lambda: list(PAPER_AUGMENTATIONS))
    steps: int = 10_000
    batch_size: int = 16
    lr: float = 1e-4
    seed: int = 0
    fraction: float = 1.0  # of the training split, by the snapshot's nested ranks
    train_split: str = "train"
    val_split: str = "val"
    label_source: str = "pipeline"  # or "ground_truth": the snapshot's simulator labels
    min_step_norm: float = 0.0  # > 0: training leaves out idle steps (policy.dataset.moving_steps)
    idle_steps: str = "drop"  # or "gripper": the idle steps teach the gripper head alone
    chunk: int = 1  # > 1: the model also predicts the poses 2 … chunk steps ahead (policy.chunk)
    loss: dict = field(default_factory=lambda: LossWeights().to_config())
    preprocess: dict = field(default_factory=lambda: Preprocess().to_config())
    checkpoint_every: int = 500
    keep_every: int = 0  # > 0: a loadable checkpoint every N steps in out/checkpoints/step-N (to choose by rollout)
    eval_every: int = 250
    val_batches: int = 4
    ema: float = 0.0  # > 0: also an exponential moving average of the weights (this decay per step) in out/ema
    device: str = "auto"

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown training settings {sorted(unknown)}: use {[f.name for f in fields(cls)]}")
        return cls(**d)

    def checked(self) -> TrainConfig:
        """Validated, with canonical augmentation order and the model's input size filled in."""
        if self.model not in MODELS:
            raise ModelError(f"unknown model {self.model!r}: choose from {list(MODELS)}")
        if self.steps < 1 or self.batch_size < 1:
            raise ValueError(f"steps ({self.steps}) and batch_size ({self.batch_size}) must be positive")
        if self.keep_every < 0:
            raise ValueError(f"keep_every ({self.keep_every}) must be 0 (off) or a number of steps")
        if not 0 <= self.min_step_norm < 1:
            raise ValueError(f"min_step_norm {self.min_step_norm} must lie in [0, 1) (normalised steps are at most 1)")
        if not 0 <= self.ema < 1:
            raise ValueError(f"ema {self.ema} must be 0 (off) or a decay per step in (0, 1), e.g. 0.999")
        if self.idle_steps not in IDLE_STEPS:
            raise ValueError(f"idle_steps {self.idle_steps!r}: use one of {list(IDLE_STEPS)}")
        if self.label_source not in ("pipeline", "ground_truth"):
            raise ValueError(f"label_source {self.label_source!r}: use 'pipeline' or 'ground_truth'")
        target_width(self.chunk)  # refuses a chunk below 1
        if self.chunk > 1 and not getattr(MODELS[self.model], "trainable", True):
            raise ModelError(f"model {self.model!r} predicts no action chunk: use chunk 1")
        pre = from_config(self.preprocess)
        params = {"input_size": pre.crop, **self.model_params}
        if params.pop("history", pre.history) != pre.history:  # the preprocessing decides what the network sees
            raise ModelError(
                f"model_params history {self.model_params['history']} differs from the preprocessing's "
                f"{pre.history}: set preprocess history (--history) instead"
            )
        if pre.history > 1:
            params["history"] = pre.history
        if self.chunk > 1:
            params["chunk"] = self.chunk
        return TrainConfig(
            **{
                **asdict(self),
                "augmentations": list(check_names(self.augmentations)),
                "model_params": params,
                "preprocess": pre.to_config(),
                "loss": LossWeights.from_config(self.loss).to_config(),
            }
        )


@dataclass
class Progress:
    step: int
    steps: int
    loss: float
    eta_s: float
    val_loss: float | None = None


class TrainingCancelled(RuntimeError):
    """The progress callback asked to stop; the state at ``step`` is saved and resumable."""

    def __init__(self, step: int) -> None:
        super().__init__(f"training cancelled at step {step} (its state is saved: train again to resume)")
        self.step = step


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def train(
    config: TrainConfig | dict,
    snapshot: Snapshot | str | os.PathLike,
    out_dir: str | os.PathLike,
    progress: Callable[[Progress], bool | None] | None = None,
    resume: bool = True,
) -> Path:
    """Train (or fit, for kNN) and write the checkpoint folder ``out_dir``; returns its path."""
    cfg = (TrainConfig.from_dict(config) if isinstance(config, dict) else config).checked()
    snap = snapshot if isinstance(snapshot, Snapshot) else load_snapshot(snapshot)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pre = from_config(cfg.preprocess)
    ground_truth = cfg.label_source == "ground_truth"
    train_steps = SnapshotSteps(
        snap.select(cfg.train_split, cfg.fraction),
        pre,
        ground_truth,
        min_step_norm=cfg.min_step_norm,
        chunk=cfg.chunk,
        idle=cfg.idle_steps,
    )
    val_steps = _optional_split(snap, cfg.val_split, pre, ground_truth, cfg.chunk)
    device = pick_device(cfg.device)
    torch.manual_seed(cfg.seed)  # the weights' initialisation
    model = build_model(cfg.model, cfg.model_params).to(device)
    if not model.trainable:
        return _fit_bank(model, cfg, snap, train_steps, val_steps, out, device)
    if resume and _finished(out, cfg):
        return out
    if not resume:  # a fresh start must not leave the old run's state for a later resume to pick up
        for stale in (out / "config.json", out / "curves.json"):
            stale.unlink(missing_ok=True)
        shutil.rmtree(out / STATE_DIR, ignore_errors=True)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    generator = torch.Generator().manual_seed(cfg.seed)
    average = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(cfg.ema), use_buffers=True) if cfg.ema else None
    run_config = asdict(cfg)
    state = load_state(out, model, optimizer, generator, run_config, asdict(TrainConfig()), average) if resume else None
    start, curves = (state.step, state.curves) if state else (0, {"train": [], "val": []})
    if average is not None:
        curves.setdefault("val_ema", [])
    augment = Augment(cfg.augmentations, crop=pre.crop)
    weights = LossWeights.from_config(cfg.loss)
    clock = time.monotonic()
    for step in range(start + 1, cfg.steps + 1):
        loss = train_step(model, optimizer, train_steps, augment, pre, weights, cfg.batch_size, generator, device)
        if average is not None:
            average.update_parameters(model)
        curves["train"].append([step, loss])
        val = None
        if val_steps is not None and (step % cfg.eval_every == 0 or step == cfg.steps):
            val = validation_loss(model, val_steps, pre, weights, cfg.batch_size, cfg.val_batches, device)
            curves["val"].append([step, val])
            if average is not None:
                averaged = validation_loss(
                    average.module, val_steps, pre, weights, cfg.batch_size, cfg.val_batches, device
                )
                curves["val_ema"].append([step, averaged])
        if step % cfg.checkpoint_every == 0 and step < cfg.steps:
            save_state(out, step, model, optimizer, generator, curves, run_config, average)
        if cfg.keep_every and step % cfg.keep_every == 0 and step < cfg.steps:
            _write_result(out / KEPT_DIR / f"step-{step:06d}", model, cfg, snap, train_steps, curves, step)
        eta = (time.monotonic() - clock) / (step - start) * (cfg.steps - step)
        _report(
            progress,
            Progress(step, cfg.steps, loss, eta, val),
            lambda s=step: save_state(out, s, model, optimizer, generator, curves, run_config, average),
        )
    save_state(out, cfg.steps, model, optimizer, generator, curves, run_config, average)
    if average is not None:  # before the folder's own result: a folder with a config.json is complete
        own = {"train": curves["train"], "val": curves["val_ema"]}  # its validation curve is the average's
        _write_result(out / EMA_DIR, average.module, cfg, snap, train_steps, own)
    _write_result(out, model, cfg, snap, train_steps, curves)
    return out


def train_step(
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    steps: SnapshotSteps,
    augment: Augment,
    pre: Preprocess,
    weights: LossWeights,
    batch_size: int,
    generator: torch.Generator,
    device: torch.device,
) -> float:
    """One gradient step on a freshly drawn, augmented batch; returns its loss."""
    model.train()
    drawn = steps.sample(batch_size, generator)
    frames, actions = steps.batch(drawn)
    images, actions = augment(frames.to(device), actions.to(device), generator)
    moving = None if steps.all_moving else steps.moving[drawn].to(device)
    loss, _ = bc_loss(model(pre.normalise(images)), actions, weights, moving)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return float(loss.detach())


@torch.no_grad()
def validation_loss(
    model: nn.Module,
    steps: SnapshotSteps,
    pre: Preprocess,
    weights: LossWeights,
    batch_size: int,
    batches: int,
    device: torch.device,
) -> float:
    """Mean loss on centre crops of a fixed, evenly spread set of held-out steps (no RNG drawn)."""
    model.eval()
    n = min(len(steps), batch_size * batches)
    idx = torch.linspace(0, len(steps) - 1, n).round().long()
    total = 0.0
    for chunk in idx.split(batch_size):
        frames, actions = steps.batch(chunk)
        x = pre.normalise(pre.centre_crop(frames.to(device).float().div_(255.0)))
        loss, _ = bc_loss(model(x), actions.to(device), weights)
        total += float(loss) * len(chunk)
    return total / n


def _optional_split(
    snap: Snapshot, split: str, pre: Preprocess, ground_truth: bool, chunk: int = 1
) -> SnapshotSteps | None:
    try:
        return SnapshotSteps(snap.select(split), pre, ground_truth, chunk=chunk)
    except SnapshotError:
        return None  # no validation curve for a snapshot without that split


def _report(progress, info: Progress, save) -> None:
    if progress is None:
        return
    try:
        keep_going = progress(info)
    except BaseException:
        save()
        raise
    if keep_going is False:
        save()
        raise TrainingCancelled(info.step)


def _finished(out: Path, cfg: TrainConfig) -> bool:
    """A completed run of this configuration is already in ``out`` (a redelivered job's no-op)."""
    path = out / "config.json"
    return (
        path.exists()
        and latest_step(out) == cfg.steps
        and json.loads(path.read_text()).get("training", {}).get("config") == asdict(cfg)
    )


def _checkpoint_config(cfg: TrainConfig, snap: Snapshot, steps: SnapshotSteps, model: nn.Module) -> dict:
    return {
        "model": cfg.model,
        "model_params": getattr(model, "saved_params", cfg.model_params),
        "preprocess": cfg.preprocess,
        "task": snap.task,
        "augmentations": cfg.augmentations,
        "loss_weights": cfg.loss,
        "training": {
            "steps": cfg.steps,
            "batch_size": cfg.batch_size,
            "lr": cfg.lr,
            "seed": cfg.seed,
            "fraction": cfg.fraction,
            "train_split": cfg.train_split,
            "label_source": cfg.label_source,
            "train_episodes": [e.id for e in steps.episodes],
            "train_frames": len(steps),
            "config": asdict(cfg),
        },
        "snapshot": {"id": snap.id, "hash": snap.hash},
    }


def _write_result(
    out: Path,
    model: nn.Module,
    cfg: TrainConfig,
    snap: Snapshot,
    steps: SnapshotSteps,
    curves: dict,
    step: int | None = None,
) -> None:
    """The checkpoint folder; ``step``: an intermediate one's step (its weights after that many)."""
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "curves.json", json.dumps(curves).encode())
    config = _checkpoint_config(cfg, snap, steps, model)
    config["training"]["trained_steps"] = cfg.steps if step is None else step
    save_checkpoint(out, model, config, snap.normalisation)


@torch.no_grad()
def _fit_bank(
    model: nn.Module,
    cfg: TrainConfig,
    snap: Snapshot,
    steps: SnapshotSteps,
    val_steps: SnapshotSteps | None,
    out: Path,
    device: torch.device,
) -> Path:
    """kNN: the bank is every training frame's features (and its mirror, when ``flip`` is on)."""
    pre = from_config(cfg.preprocess)
    feats, acts = [], []
    for chunk in torch.arange(len(steps)).split(64):
        frames, actions = steps.batch(chunk)
        x = pre.centre_crop(frames.to(device).float().div_(255.0))
        feats.append(model.features(pre.normalise(x)))
        acts.append(actions.to(device))
        if "flip" in cfg.augmentations:
            feats.append(model.features(pre.normalise(x.flip(-1))))
            acts.append(flip_actions(actions.to(device)))
    model.fit(torch.cat(feats), torch.cat(acts))
    model.saved_params = {**cfg.model_params, "bank_size": model.bank_size}
    weights = LossWeights.from_config(cfg.loss)
    curves = {
        "train": [[0, validation_loss(model, steps, pre, weights, cfg.batch_size, cfg.val_batches, device)]],
        "val": [],
    }
    if val_steps is not None:
        curves["val"].append(
            [0, validation_loss(model, val_steps, pre, weights, cfg.batch_size, cfg.val_batches, device)]
        )
    _write_result(out, model, cfg, snap, steps, curves)
    return out
