"""Offline metrics, in one place: BC-MSE (and the same for random actions), direction and rotation
errors, gripper accuracy and F1, per split, with bootstrap 95 % intervals over episodes.

**Gripper F1** counts "closed" as the positive class, step by step. ``gripper_f1_one_step`` is the
same F1 with a prediction forgiven where it matches the label one step before or after: a change
of state predicted one step (0.1 s at 10 Hz) early or late. The step at which a demonstrator
squeezes the trigger is not in its frame (the frame before it looks the same), so most of a
good policy's strict errors are that step; the two figures together tell timing from state.

**Speed ratio**: the predicted translations' summed length over the recorded ones', on the steps
that move (recorded length at least ``MIN_NORM``). Below one, a robot that follows the policy with
the demonstrations' step length moves slower than the demonstrators did: a regression that is
unsure of a step's direction averages the candidates into a shorter vector.

**BC-MSE** (docs/policy.md): over every step t of the split's episodes, the mean of the squared
differences between the predicted and recorded entries ``dx, dy, dz`` (translation normalised by the
trajectory's scale) and ``r11, r21, r31, r12, r22, r32`` (the 6D rotation), i.e.
``mean_t (1/9) Σ_j (â_tj − a_tj)²``, pooled over steps; the predicted 6D is the policy's output
(orthonormalised) and the gripper is left out (it has its own accuracy and F1). **Random actions**
go through the same function: translation uniform in the unit ball, rotation uniform on SO(3)
(a normalised Gaussian quaternion), gripper probability uniform in [0, 1]; seeded.

Example::

    >>> report = evaluate(load_policy("runs/push-paper"), load_snapshot("snapshots/push"), "test")  # doctest: +SKIP
    >>> report["bc_mse"]["value"], report["bc_mse"]["ci95"]                                          # doctest: +SKIP
    (0.021, [0.017, 0.026])
"""

from __future__ import annotations

import numpy as np

from core.action import GRIPPER, ROTATION_6D, TRANSLATION
from core.geometry import matrix_from_quat_wxyz, matrix_from_rot6d
from policy.snapshot import Snapshot

MIN_NORM = 1e-3  # recorded translations shorter than this have no direction


def random_actions(n: int, seed: int = 0) -> np.ndarray:
    """``(n, 10)`` random actions, drawn as the module docstring says."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t = d * rng.uniform(size=(n, 1)) ** (1 / 3)  # uniform in the ball: radius density ∝ r²
    q = rng.normal(size=(n, 4))
    R = np.stack([matrix_from_quat_wxyz(qi) for qi in q])
    r6 = np.concatenate([R[:, :, 0], R[:, :, 1]], axis=1)
    return np.concatenate([t, r6, rng.uniform(size=(n, 1))], axis=1).astype(np.float32)


def step_terms(pred: np.ndarray, true: np.ndarray) -> dict[str, np.ndarray]:
    """Per-step quantities the metrics pool: squared errors, angles (degrees, NaN where undefined), gripper."""
    pred, true = np.asarray(pred, dtype=np.float64), np.asarray(true, dtype=np.float64)
    se = (pred[:, :9] - true[:, :9]) ** 2
    pt, tt = pred[:, TRANSLATION], true[:, TRANSLATION]
    norms = np.linalg.norm(pt, axis=1) * np.linalg.norm(tt, axis=1)
    cos = np.sum(pt * tt, axis=1) / np.maximum(norms, 1e-12)
    moving = np.linalg.norm(tt, axis=1) >= MIN_NORM
    direction = np.where(moving, np.degrees(np.arccos(np.clip(cos, -1, 1))), np.nan)
    Rp, Rt = matrix_from_rot6d(pred[:, ROTATION_6D]), matrix_from_rot6d(true[:, ROTATION_6D])
    trace = np.einsum("nij,nij->n", Rp, Rt)  # tr(Rpᵀ Rt)
    rotation = np.degrees(np.arccos(np.clip((trace - 1) / 2, -1, 1)))
    g_pred, g_true = pred[:, GRIPPER] >= 0.5, true[:, GRIPPER] >= 0.5
    # the label one step either side: a change predicted a step early or late is on time for this
    before, after = np.r_[g_true[:1], g_true[:-1]], np.r_[g_true[1:], g_true[-1:]]
    g_near = np.where((g_pred == before) | (g_pred == after), g_pred, g_true)
    return {
        "bc_mse": se.mean(axis=1),
        "translation_mse": se[:, :3].mean(axis=1),
        "rotation_mse": se[:, 3:9].mean(axis=1),
        "direction_error_deg": direction,
        "predicted_length": np.where(moving, np.linalg.norm(pt, axis=1), 0.0),
        "recorded_length": np.where(moving, np.linalg.norm(tt, axis=1), 0.0),
        "rotation_error_deg": rotation,
        "gripper_correct": (g_pred == g_true).astype(float),
        "tp": (g_pred & g_true).astype(float),
        "fp": (g_pred & ~g_true).astype(float),
        "fn": (~g_pred & g_true).astype(float),
        "tp_near": (g_pred & g_near).astype(float),
        "fp_near": (g_pred & ~g_near).astype(float),
        "fn_near": (~g_pred & g_near).astype(float),
    }


def _pooled(sums: dict[str, np.ndarray], counts: np.ndarray) -> dict[str, np.ndarray]:
    """Metrics from per-episode sums weighted by ``counts`` (``(B, E)``: how often each episode is drawn)."""
    s = {k: counts @ v for k, v in sums.items()}
    out = {
        k: s[k] / np.maximum(s["n"], 1)
        for k in ("bc_mse", "translation_mse", "rotation_mse", "rotation_error_deg", "gripper_correct")
    }
    out["direction_error_deg"] = s["direction_error_deg"] / np.maximum(s["n_direction"], 1)
    out["speed_ratio"] = s["predicted_length"] / np.maximum(s["recorded_length"], 1e-12)
    out["gripper_f1"] = 2 * s["tp"] / np.maximum(2 * s["tp"] + s["fp"] + s["fn"], 1)
    out["gripper_f1_one_step"] = 2 * s["tp_near"] / np.maximum(2 * s["tp_near"] + s["fp_near"] + s["fn_near"], 1)
    return out


def summarise(per_episode: list[dict[str, np.ndarray]], bootstrap: int = 1000, seed: int = 0) -> dict:
    """Pooled metrics over episodes' step terms, each with a bootstrap 95 % interval (episodes resampled)."""
    keys = ["bc_mse", "translation_mse", "rotation_mse", "rotation_error_deg", "gripper_correct", "tp", "fp", "fn"]
    keys += ["tp_near", "fp_near", "fn_near", "predicted_length", "recorded_length"]
    sums = {k: np.array([np.sum(e[k]) for e in per_episode]) for k in keys}
    sums["direction_error_deg"] = np.array([np.nansum(e["direction_error_deg"]) for e in per_episode])
    sums["n_direction"] = np.array([np.sum(~np.isnan(e["direction_error_deg"])) for e in per_episode], dtype=float)
    sums["n"] = np.array([len(e["bc_mse"]) for e in per_episode], dtype=float)
    n_ep = len(per_episode)
    point = _pooled(sums, np.ones((1, n_ep)))
    draws = np.random.default_rng(seed).multinomial(n_ep, np.full(n_ep, 1 / n_ep), size=bootstrap).astype(float)
    boot = _pooled(sums, draws)
    names = {"gripper_correct": "gripper_accuracy"}
    return {
        names.get(k, k): {"value": float(point[k][0]), "ci95": np.percentile(boot[k], [2.5, 97.5]).tolist()}
        for k in point
    }


def predict_episode(policy, episode, batch_size: int = 32) -> np.ndarray:
    """The policy's actions for every frame of a snapshot episode (each batch led by the frames a
    policy with ``history`` needs before it, their own actions dropped)."""
    past = int(getattr(policy, "history", 1)) - 1
    out = []
    for i in range(0, episode.steps, batch_size):
        lead = min(past, i)
        frames = [episode.frame(t) for t in range(i - lead, min(i + batch_size, episode.steps))]
        out.append(policy.predict_batch(frames)[lead:])
    return np.concatenate(out)


def evaluate(
    policy,
    snapshot: Snapshot,
    split: str = "test",
    ground_truth: bool = False,
    bootstrap: int = 1000,
    seed: int = 0,
    fraction: float = 1.0,
) -> dict:
    """Every metric on ``split`` for ``policy`` (anything with ``predict_batch``) and for random actions.

    ``ground_truth=True`` scores against the simulator's labels instead of the pipeline's.
    """
    episodes = snapshot.select(split, fraction)
    model_terms, random_terms = [], []
    for i, ep in enumerate(episodes):
        true = ep.actions(ground_truth)
        model_terms.append(step_terms(predict_episode(policy, ep), true))
        random_terms.append(step_terms(random_actions(len(true), seed=seed * 100_003 + i), true))
    model = summarise(model_terms, bootstrap, seed)
    rand = summarise(random_terms, bootstrap, seed)
    return {
        "split": split,
        "episodes": len(episodes),
        "steps": int(sum(len(t["bc_mse"]) for t in model_terms)),
        "labels": "ground_truth" if ground_truth else snapshot.manifest.get("label_source", "pipeline"),
        **model,
        "random": rand,
        "random_over_model_bc_mse": rand["bc_mse"]["value"] / max(model["bc_mse"]["value"], 1e-12),
    }


def format_table(report: dict) -> str:
    """A Markdown table of a report from :func:`evaluate`."""
    rows = ["| metric | policy | 95 % CI | random |", "| --- | --- | --- | --- |"]
    for key in (
        "bc_mse",
        "translation_mse",
        "rotation_mse",
        "direction_error_deg",
        "rotation_error_deg",
        "gripper_accuracy",
        "gripper_f1",
        "gripper_f1_one_step",
    ):
        m, r = report[key], report["random"][key]
        rows.append(f"| {key} | {m['value']:.4f} | [{m['ci95'][0]:.4f}, {m['ci95'][1]:.4f}] | {r['value']:.4f} |")
    rows.append(
        f"\n{report['split']}: {report['episodes']} episodes, {report['steps']} steps; "
        f"random / policy BC-MSE = {report['random_over_model_bc_mse']:.1f}×"
    )
    return "\n".join(rows)
