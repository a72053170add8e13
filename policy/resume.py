"""Training state that survives a killed process: model, optimizer, step, RNG, curves (no pickle).

Each save writes ``<out>/training/step-NNNNNNNN/`` under a temporary name, renames it into place
and then points ``<out>/training/latest.json`` at it (an atomic replace), so a process killed at any
moment leaves the previous state or the new one, never half of one. Older states are removed.

Example::

    >>> save_state(out, step, model, optimizer, generator, curves, config)   # doctest: +SKIP
    >>> state = load_state(out, model, optimizer, generator, config)          # doctest: +SKIP
    >>> state.step                                                            # doctest: +SKIP
    500
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from policy.checkpoint import CheckpointError, read_weights, state_bytes, write_atomic

STATE_DIR = "training"
LATEST = "latest.json"
AVERAGE = "average.safetensors"  # the moving average of the weights, when the run keeps one


@dataclass
class ResumedState:
    step: int
    curves: dict


def _optimizer_split(optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    """The optimizer's state dict as flat tensors plus JSON (param groups, non-tensor entries)."""
    sd = optimizer.state_dict()
    tensors, plain = {}, {}
    for pid, entries in sd["state"].items():
        for key, value in entries.items():
            if torch.is_tensor(value):
                tensors[f"state.{pid}.{key}"] = value
            else:
                plain[f"{pid}.{key}"] = value
    return tensors, {"param_groups": sd["param_groups"], "plain": plain}


def _optimizer_join(tensors: dict[str, torch.Tensor], meta: dict) -> dict:
    state: dict[int, dict] = {}
    for name, value in tensors.items():
        if name.startswith("state."):
            _, pid, key = name.split(".", 2)
            state.setdefault(int(pid), {})[key] = value
    for name, value in meta["plain"].items():
        pid, key = name.split(".", 1)
        state.setdefault(int(pid), {})[key] = value
    return {"state": state, "param_groups": meta["param_groups"]}


def save_state(
    out_dir: Path,
    step: int,
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    generator: torch.Generator,
    curves: dict,
    config: dict,
    average: nn.Module | None = None,
) -> None:
    """``average``: the moving average of the weights (``policy.train``'s ``ema``), saved beside them."""
    root = Path(out_dir) / STATE_DIR
    root.mkdir(parents=True, exist_ok=True)
    name = f"step-{step:08d}"
    tmp = root / f".tmp-{name}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    opt_tensors, opt_meta = _optimizer_split(optimizer)
    opt_tensors["rng.generator"] = generator.get_state()
    write_atomic(tmp / "model.safetensors", state_bytes(model.state_dict()))
    if average is not None:
        write_atomic(tmp / AVERAGE, state_bytes(average.state_dict()))
    write_atomic(tmp / "optimizer.safetensors", state_bytes(opt_tensors))
    write_atomic(
        tmp / "state.json",
        json.dumps({"step": step, "optimizer": opt_meta, "curves": curves, "config": config}).encode(),
    )
    shutil.rmtree(root / name, ignore_errors=True)
    tmp.rename(root / name)
    write_atomic(root / LATEST, json.dumps({"step": step, "folder": name}).encode())
    for old in root.glob("step-*"):
        if old.name != name:
            shutil.rmtree(old, ignore_errors=True)


def latest_step(out_dir: Path) -> int | None:
    path = Path(out_dir) / STATE_DIR / LATEST
    return json.loads(path.read_text())["step"] if path.exists() else None


def load_state(
    out_dir: Path,
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    generator: torch.Generator,
    config: dict,
    defaults: dict | None = None,
    average: nn.Module | None = None,
) -> ResumedState | None:
    """Restore the latest saved state into ``model``, ``optimizer``, ``generator`` (and ``average``,
    the weights' moving average); None when there is none.

    Refuses a state saved by a run of another configuration (all but the step count and
    ``keep_every`` must match). A
    setting the saved run did not have (added to the code since) matches when ``config`` leaves it
    at its value in ``defaults``.
    """
    root = Path(out_dir) / STATE_DIR
    if not (root / LATEST).exists():
        return None
    folder = root / json.loads((root / LATEST).read_text())["folder"]
    meta = json.loads((folder / "state.json").read_text())
    defaults = defaults or {}
    free = ("steps", "keep_every")  # how long to go on and what to keep on the way do not change the weights
    saved = {k: v for k, v in meta["config"].items() if k not in free}
    wanted = {
        k: v for k, v in config.items() if k not in free and not (k not in saved and k in defaults and defaults[k] == v)
    }
    if saved != wanted:
        diff = sorted(k for k in set(saved) | set(wanted) if saved.get(k) != wanted.get(k))
        raise CheckpointError(
            f"{out_dir} holds a run with another configuration (differs in {diff}): "
            "use another output folder, or resume=False to start over"
        )
    model.load_state_dict(read_weights(folder / "model.safetensors"))
    if average is not None:
        if not (folder / AVERAGE).exists():
            raise CheckpointError(f"{folder} has no {AVERAGE}: the run kept no average of its weights to go on from")
        average.load_state_dict(read_weights(folder / AVERAGE))
    opt_tensors = read_weights(folder / "optimizer.safetensors")
    generator.set_state(opt_tensors.pop("rng.generator"))
    optimizer.load_state_dict(_optimizer_join(opt_tensors, meta["optimizer"]))
    return ResumedState(step=int(meta["step"]), curves=meta["curves"])
