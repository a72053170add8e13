"""What the API and the training code agree on before any torch is imported: the policy models,
the augmentations, the splitting protocol's fields. The API checks a job's parameters against these
(a clear 422 instead of a failed job); ``policy/`` builds exactly these (a test keeps them equal).
"""

from __future__ import annotations

MODELS = ("paper", "resnet18", "spatial", "knn")
AUGMENTATIONS = ("crop", "jitter", "rotate", "cutout", "flip")  # the paper's: its grids, and the default
# beyond the paper's set: a job may name them, no study grid or default includes them
EXTRA_AUGMENTATIONS = ("zoom",)
KNOWN_AUGMENTATIONS = AUGMENTATIONS + EXTRA_AUGMENTATIONS
# The paper's best per task (Young et al., CoRL 2020): crop + jitter for push, rotation + jitter for stack
PAPER_BEST_AUGMENTATIONS = {"push": ("crop", "jitter"), "stack": ("rotate", "jitter")}
SPLITS = ("train", "val", "test")
MISSING_GRIPPER = ("refuse", "open", "closed")


class TrainingParamsError(ValueError):
    """Parameters of a dataset or training job that cannot work; the message says what to change."""


def check_augmentations(names: list[str] | tuple[str, ...]) -> list[str]:
    unknown = [n for n in names if n not in KNOWN_AUGMENTATIONS]
    if unknown:
        raise TrainingParamsError(
            f"unknown augmentation {', '.join(map(repr, unknown))}: "
            f"choose from {', '.join(KNOWN_AUGMENTATIONS)} (or none)"
        )
    return [n for n in KNOWN_AUGMENTATIONS if n in names]


def check_model(name: str) -> str:
    if name not in MODELS:
        raise TrainingParamsError(f"unknown model {name!r}: choose from {', '.join(MODELS)}")
    return name


MAX_HISTORY = 4  # the most steps' frames a policy may see together (policy.preprocess)
IDLE_STEPS = ("drop", "gripper")  # what training does with the steps it counts as idle (min_step_norm)

# job parameters → policy.train.TrainConfig fields (the rest keep TrainConfig's defaults)
TRAIN_FIELDS = (
    "model",
    "model_params",
    "augmentations",
    "steps",
    "batch_size",
    "lr",
    "seed",
    "fraction",
    "label_source",
    "loss",
    "checkpoint_every",
    "eval_every",
    "chunk",
    "min_step_norm",
    "idle_steps",
    "preprocess",
    "ema",
)


def check_train_params(params: dict) -> dict:
    """The API's check (no torch needed): a dataset id, known model and augmentations, sane numbers."""
    unknown = set(params) - {"dataset_id", *TRAIN_FIELDS}
    if unknown:
        raise TrainingParamsError(
            f"unknown train_policy params: {', '.join(sorted(unknown))}; known: dataset_id, " + ", ".join(TRAIN_FIELDS)
        )
    if not isinstance(params.get("dataset_id"), int):
        raise TrainingParamsError("train_policy needs dataset_id: the dataset to train on")
    out = dict(params)
    out["model"] = check_model(params.get("model", "paper"))
    if "augmentations" in params:
        if not isinstance(params["augmentations"], list):
            raise TrainingParamsError('augmentations must be a list of names, e.g. ["crop", "jitter"]')
        out["augmentations"] = check_augmentations(params["augmentations"])
    limits = {
        "steps": (1, 1_000_000),
        "batch_size": (1, 1024),
        "seed": (0, 2**31 - 1),
        "checkpoint_every": (1, 1_000_000),
        "eval_every": (1, 1_000_000),
        "chunk": (1, 100),
    }
    for k, (lo, hi) in limits.items():
        if k in out and (not isinstance(out[k], int) or isinstance(out[k], bool) or not lo <= out[k] <= hi):
            raise TrainingParamsError(f"{k} must be a whole number from {lo} to {hi}")
    if "model_params" in out:
        out["model_params"] = check_model_params(out["model"], out["model_params"])
    if "fraction" in out and not (isinstance(out["fraction"], int | float) and 0 < out["fraction"] <= 1):
        raise TrainingParamsError("fraction must be above 0 and at most 1 (of the training split)")
    if "min_step_norm" in out and not (isinstance(out["min_step_norm"], int | float) and 0 <= out["min_step_norm"] < 1):
        raise TrainingParamsError("min_step_norm must lie in [0, 1): normalised steps are at most 1")
    if "preprocess" in out:
        out["preprocess"] = check_preprocess(out["preprocess"])
    if out.get("idle_steps", "drop") not in IDLE_STEPS:
        raise TrainingParamsError('idle_steps must be "drop" (left out) or "gripper" (they teach the gripper alone)')
    ema = out.get("ema", 0)
    if not (isinstance(ema, int | float) and not isinstance(ema, bool) and 0 <= ema < 1):
        raise TrainingParamsError("ema must be 0 (off) or a decay per step in (0, 1), e.g. 0.999")
    if "lr" in out and not (isinstance(out["lr"], int | float) and 0 < out["lr"] < 1):
        raise TrainingParamsError("lr must be a learning rate above 0 and below 1")
    if out.get("label_source", "pipeline") not in ("pipeline", "ground_truth"):
        raise TrainingParamsError("label_source must be pipeline or ground_truth")
    return out


MAX_MIXTURE = 16  # the most Gaussians a mixture head may have (policy.models.heads)


def check_model_params(model: str, params) -> dict:
    """The model's own settings (each model checks its own when built); here what the API can tell
    without torch: a mapping, and ``mixture`` — the translation as a mixture of that many Gaussians
    (1: a regression head) — a whole number from 1 to ``MAX_MIXTURE`` on a trained model."""
    if not isinstance(params, dict):
        raise TrainingParamsError('model_params must be a mapping, e.g. {"width": 32}')
    if "mixture" in params:
        m = params["mixture"]
        if not isinstance(m, int) or isinstance(m, bool) or not 1 <= m <= MAX_MIXTURE:
            raise TrainingParamsError(f"model_params mixture must be a whole number from 1 to {MAX_MIXTURE}")
        if model == "knn":
            raise TrainingParamsError("model_params mixture: the knn model averages its neighbours, it has no head")
    return dict(params)


def check_preprocess(pre) -> dict:
    """The input a policy sees: ``size`` (the 240×240 frame squashed to it), ``crop`` (the square
    the network takes, random in training, centred at run time), 32 ≤ crop ≤ size ≤ 240, and
    ``history`` (how many steps' frames it sees together, 1 to 4: policy.preprocess)."""
    if not isinstance(pre, dict) or set(pre) - {"size", "crop", "history"}:
        raise TrainingParamsError('preprocess takes size, crop and history only, e.g. {"size": 72, "crop": 64}')
    size, crop, history = pre.get("size", 240), pre.get("crop", 224), pre.get("history", 1)
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in (size, crop)) or not 32 <= crop <= size <= 240:
        raise TrainingParamsError("preprocess needs whole numbers with 32 ≤ crop ≤ size ≤ 240 (pixels)")
    if not isinstance(history, int) or isinstance(history, bool) or not 1 <= history <= MAX_HISTORY:
        raise TrainingParamsError(f"preprocess history must be a whole number of steps from 1 to {MAX_HISTORY}")
    return {"size": size, "crop": crop, **({"history": history} if history > 1 else {})}


# --- studies: a grid of training runs ---------------------------------------------------------

STUDY_FIELDS = ("dataset_id", "model", "grid", "fractions", "seeds", "steps", "batch_size", "lr", "label_source")


def augmentation_grid(kind: str | list) -> list[list[str]]:
    """``"pairs"``: none, each augmentation alone, every pair (the paper's heatmap); ``"each"``: none
    and each alone; or an explicit list of augmentation lists."""
    if kind == "pairs":
        return (
            [[]]
            + [[a] for a in AUGMENTATIONS]
            + [[a, b] for i, a in enumerate(AUGMENTATIONS) for b in AUGMENTATIONS[i + 1 :]]
        )
    if kind == "each":
        return [[]] + [[a] for a in AUGMENTATIONS]
    if isinstance(kind, list) and all(isinstance(x, list) for x in kind):
        return [check_augmentations(x) for x in kind]
    raise TrainingParamsError('grid must be "pairs", "each", or a list of augmentation lists')


def check_study_params(params: dict) -> dict:
    """A policy_study job's grid: augmentations × data fractions × seeds, each cell a training run."""
    unknown = set(params) - set(STUDY_FIELDS)
    if unknown:
        raise TrainingParamsError(
            f"unknown policy_study params: {', '.join(sorted(unknown))}; known: " + ", ".join(STUDY_FIELDS)
        )
    out = {"model": "paper", "grid": "pairs", "fractions": [1.0], "seeds": [0], "steps": 2000, **params}
    check_train_params({k: out[k] for k in ("dataset_id", "model", "steps") if k in out})
    augmentation_grid(out["grid"])
    if not (
        isinstance(out["fractions"], list)
        and out["fractions"]
        and all(isinstance(f, int | float) and 0 < f <= 1 for f in out["fractions"])
    ):
        raise TrainingParamsError("fractions must be a list of training fractions above 0 and at most 1")
    if not (isinstance(out["seeds"], list) and out["seeds"] and all(isinstance(s, int) for s in out["seeds"])):
        raise TrainingParamsError("seeds must be a list of whole numbers")
    cells = len(augmentation_grid(out["grid"])) * len(out["fractions"]) * len(out["seeds"])
    if cells > 500:
        raise TrainingParamsError(f"the grid has {cells} runs; at most 500 per study")
    return out


def study_cells(params: dict) -> list[dict]:
    """Every run of the study, named ``<augmentations or none>@<fraction>#<seed>``, in a fixed order."""
    out = []
    for augs in augmentation_grid(params["grid"]):
        for frac in params["fractions"]:
            for seed in params["seeds"]:
                name = f"{'+'.join(augs) or 'none'}@{frac:g}#{seed}"
                out.append({"name": name, "augmentations": augs, "fraction": frac, "seed": seed})
    return out
