"""Policy checkpoints: folders read without pickle (DESIGN.md).

::

    config.json           format, model and its parameters, preprocessing, task, action layout,
                          augmentations, loss weights, training settings, snapshot id and hash, code version
    model.safetensors     the weights (the kNN baseline's feature bank too: it is a buffer)
    normalisation.json    the snapshot's action statistics (median step norm, metric step when known)
    curves.json           training and validation loss curves (written by policy.train)

Loading checks the layout and task against what the caller expects and never writes to the folder.

Example::

    >>> import tempfile
    >>> from policy.models import build_model
    >>> folder = tempfile.mkdtemp()
    >>> cfg = {"model": "paper", "model_params": {"input_size": 64}, "task": "push"}
    >>> save_checkpoint(folder, build_model("paper", {"input_size": 64}), cfg, {"median_step_norm": 0.7})
    >>> load_checkpoint(folder, task="push").config["model"]
    'paper'
"""

from __future__ import annotations

import json
import os
import subprocess
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import torch
from safetensors.torch import load as load_safetensors
from safetensors.torch import save as save_safetensors
from torch import nn

from core.action import ACTION_LAYOUT
from policy.models import ModelError, build_model

FORMAT = "demoat-policy/1"
CONFIG, WEIGHTS, NORMALISATION = "config.json", "model.safetensors", "normalisation.json"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used as asked; the message says what to change."""


@dataclass
class Checkpoint:
    folder: Path
    config: dict
    model: nn.Module
    normalisation: dict


def code_version() -> dict:
    """The package version and, when this is a git checkout, its commit (None otherwise)."""
    try:
        version = metadata.version("demoat")
    except metadata.PackageNotFoundError:
        version = None
    try:
        commit = (
            subprocess.run(
                ["git", "rev-parse", "HEAD"],
                cwd=Path(__file__).resolve().parent,
                capture_output=True,
                text=True,
                timeout=5,
                check=True,
            ).stdout.strip()
            or None
        )
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {"package": version, "git_commit": commit}


def write_atomic(path: Path, data: bytes) -> None:
    """Write through a temporary file and rename: a killed process leaves the old file or the new one."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with tmp.open("wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def state_bytes(tensors: dict[str, torch.Tensor]) -> bytes:
    # safetensors wants contiguous tensors that share no storage (kNN buffers and views may)
    return save_safetensors({k: v.detach().cpu().contiguous().clone() for k, v in tensors.items()})


def save_checkpoint(folder: str | os.PathLike, model: nn.Module, config: dict, normalisation: dict) -> None:
    """Write config, weights and normalisation into ``folder`` (created if needed); ``config`` gets
    the format, the action layout and the code version added when it lacks them."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    config = {"format": FORMAT, "action_layout": list(ACTION_LAYOUT), "code_version": code_version(), **config}
    # weights first and config last: a folder with a config.json is complete
    write_atomic(folder / WEIGHTS, state_bytes(model.state_dict()))
    write_atomic(folder / NORMALISATION, json.dumps(normalisation, indent=1).encode())
    write_atomic(folder / CONFIG, json.dumps(config, indent=1).encode())


def read_config(folder: str | os.PathLike) -> dict:
    path = Path(folder) / CONFIG
    if not path.exists():
        raise CheckpointError(f"{folder} has no {CONFIG}: is it a finished policy checkpoint?")
    try:
        config = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{path} is not valid JSON ({exc}): retrain or restore the checkpoint") from exc
    if config.get("format") != FORMAT:
        raise CheckpointError(f"{folder}: format {config.get('format')!r}, this code reads {FORMAT!r}")
    return config


def read_weights(path: Path) -> dict[str, torch.Tensor]:
    try:
        return load_safetensors(path.read_bytes())
    except FileNotFoundError as exc:
        raise CheckpointError(f"{path} is missing: the checkpoint is incomplete, retrain or restore it") from exc
    except Exception as exc:  # safetensors raises its own error type for truncated or corrupt files
        raise CheckpointError(f"{path} is corrupt or truncated ({exc}): retrain or restore the checkpoint") from exc


def load_checkpoint(folder: str | os.PathLike, task: str | None = None, action_layout=ACTION_LAYOUT) -> Checkpoint:
    """Read a checkpoint, refusing one of another action layout or (when given) another task."""
    folder = Path(folder)
    config = read_config(folder)
    if config.get("action_layout") != list(action_layout):
        raise CheckpointError(
            f"{folder} predicts actions laid out {config.get('action_layout')}, expected {list(action_layout)}: "
            "retrain the policy on a snapshot built with the current layout"
        )
    if task is not None and config.get("task") != task:
        raise CheckpointError(
            f"{folder} is a {config.get('task')!r} policy, not {task!r}: choose a checkpoint trained for {task!r}"
        )
    try:
        model = build_model(config["model"], config.get("model_params", {}))
    except (KeyError, ModelError) as exc:
        raise CheckpointError(f"{folder}: cannot rebuild the model from config.json ({exc})") from exc
    weights = read_weights(folder / WEIGHTS)
    try:
        model.load_state_dict(weights, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(f"{folder}: the weights do not fit model {config['model']!r} ({exc})") from exc
    norm_path = folder / NORMALISATION
    normalisation = json.loads(norm_path.read_text()) if norm_path.exists() else {}
    return Checkpoint(folder=folder, config=config, model=model.eval(), normalisation=normalisation)
