"""The paper's study in the simulated world, resumable: demonstrations → snapshot → policies →
closed-loop success on held-out rooms and objects, with each arm's offline BC-MSE beside it.

Every stage caches its results under ``--out`` and skips what is done, so a run that stops (a
session's end) loses nothing; run it again with the same arguments to go on, or ``--report`` to
print the tables of what is finished. Closed-loop episodes run through the robot controller service
(``demoat robot serve`` in its own process, ``robot.local_service``, called with the deployment
job's client) on the fixed held-out seed list (``core.evaluation.seed_list``), so every arm meets
the same episodes.

    .venv/bin/python bench/study.py --task push --demos 300 --offline-heldout 30 --episodes 50 --out study/
    .venv/bin/python bench/study.py --task push --out study/ --report

Arms (``--arms``, comma-separated; default every one): the paper net naive and with the paper's
best augmentations for the task at 10, 50 and 100 % of the data, and the ResNet-18 with them at 100 %.
Labels: the simulator's ground truth (the default: what the policy could learn with perfect labels),
or, for the arms named ``…-pipeline``, the pipeline's: every demonstration (and ``--aberrant`` aberrant
ones, the paper's ~6 %) through the offline pipeline (``workers.pipeline.offline.run_offline``: SfM
with the device's calibration and the tool mask, actions, quality flags), then reviewed as an
annotator does with the flags (a flagged demo is discarded; ``…-unreviewed`` arms keep them all),
with the ground truth beside the pipeline's labels in the snapshot (``actions_gt``) so the labels
themselves can be scored (``--report`` prints how far they are from the truth, and how many
aberrant demos slipped through the review and how many good ones it lost).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from core.action import GRIPPER  # noqa: E402
from core.evaluation import FAILURE_MODES, MILESTONE, failure_mode, seed_list, wilson_interval  # noqa: E402
from core.training import PAPER_BEST_AUGMENTATIONS  # noqa: E402
from sim.scene import LOOKS  # noqa: E402
from workers.pipeline.options import MAPPERS  # noqa: E402

RECORD_SEED = {"train": 600_000, "heldout": 650_000}  # demonstrations; evaluation seeds are 700 000+
ABERRANT_SEED = 690_000  # aberrant demonstrations in the training rooms (the paper saw about 6 %)
HOME_EMA = 0.999  # the home recipe's moving average of the weights: a horizon of about 1 000 of its 8 000 steps


def averaged(defined: dict[str, dict], trained_arm: str) -> dict:
    """An arm that is ``trained_arm``'s moving average of the weights (its ``ema`` folder)."""
    return {**defined[trained_arm], "kept_of": (trained_arm, "ema")}


def arms(task: str) -> dict[str, dict]:
    best = list(PAPER_BEST_AUGMENTATIONS[task])
    out = {}
    for frac in (0.1, 0.5, 1.0):
        out[f"paper-naive-{int(frac * 100)}"] = {"model": "paper", "augmentations": [], "fraction": frac}
        out[f"paper-aug-{int(frac * 100)}"] = {"model": "paper", "augmentations": best, "fraction": frac}
    out["resnet18-aug-100"] = {"model": "resnet18", "augmentations": best, "fraction": 1.0}
    # ours: a small spatial-softmax encoder at 64×64, idle steps left out, larger batches and steps
    out["spatial-aug-100"] = {
        "model": "spatial",
        "model_params": {"width": 32},
        "preprocess": {"size": 72, "crop": 64},
        "augmentations": best,
        "fraction": 1.0,
        "min_step_norm": 0.05,
        "batch_size": 32,
        "lr": 3e-4,
    }
    # the same, trained twice as long (resumed from the 8000-step run when its folder is copied over)
    out["spatial-aug-100-16k"] = {**out["spatial-aug-100"], "steps": 16_000}
    # the same net predicting a chunk of the next 10 poses (1 s at 10 Hz), acting on their temporal ensemble
    out["spatial-chunk-100"] = {**out["spatial-aug-100"], "chunk": 10}
    # the spatial arm on the pipeline's labels: reviewed (flagged demos discarded) and unreviewed
    out["spatial-aug-100-pipeline"] = {**out["spatial-aug-100"], "snapshot": "pipeline"}
    out["spatial-aug-100-pipeline-unreviewed"] = {**out["spatial-aug-100"], "snapshot": "pipeline-unreviewed"}
    # the spatial arm on demonstrations that slip off course and correct it (states off the planned path)
    out["spatial-aug-100-slips"] = {**out["spatial-aug-100"], "snapshot": "ground_truth-slips"}
    # the spatial arm in rooms that look like homes (wood, cloth, paper, paint), trained and run there
    # (from session 17 it also keeps the moving average of its weights, which changes nothing in them)
    out["spatial-aug-100-home"] = {
        **out["spatial-aug-100"],
        "snapshot": "ground_truth-home",
        "look": "home",
        "ema": HOME_EMA,
    }
    # the same training's moving average of the weights (policy.train's ema), acting as the policy:
    # Diffusion Policy and robomimic act on averaged weights; the last step's weights at a constant
    # learning rate carry that step's noise, which may be part of the trainings' spread in the closed
    # loop (12–25 of 50 from one recipe)
    out["spatial-aug-100-home-ema"] = averaged(out, "spatial-aug-100-home")
    # the same, trained twice as long (resumed from the 8000-step run when its checkpoints are copied
    # over); the 8000-step checkpoint kept, so one run gives both lengths
    out["spatial-aug-100-home-16k"] = {**out["spatial-aug-100-home"], "steps": 16_000, "keep_every": 8000}
    # that run's weights at 8000 steps (its kept checkpoint): the 8000-step arm from another training
    out["spatial-aug-100-home-16k-at-8k"] = {
        **out["spatial-aug-100-home"],
        "kept_of": ("spatial-aug-100-home-16k", 8000),
    }
    # the same recipe from another training seed: how far one training's success is from another's
    out["spatial-aug-100-home-seed1"] = {**out["spatial-aug-100-home"], "seed": 1}
    # the 16 000-step run from other training seeds, each keeping its step-8000 weights as an arm too
    for seed in (1, 2):
        long = f"spatial-aug-100-home-16k-seed{seed}"
        out[long] = {**out["spatial-aug-100-home-16k"], "seed": seed}
        out[f"{long}-at-8k"] = {**out["spatial-aug-100-home"], "seed": seed, "kept_of": (long, 8000)}
    # two trainings acting as one (policy.ensemble: their mean action each step), nothing trained
    for length in ("-at-8k", ""):
        out[f"spatial-ens2-100-home-16k{length}"] = {
            **out["spatial-aug-100-home"],
            "ensemble_of": [f"spatial-aug-100-home-16k-seed{seed}{length}" for seed in (1, 2)],
        }
    # a third seed at 8 000 steps (and two more, for the moving average's pairs), and the three
    # 8 000-step trainings as one
    for seed in (3, 4, 5):
        out[f"spatial-aug-100-home-seed{seed}"] = {**out["spatial-aug-100-home"], "seed": seed}
    # those trainings' moving averages of the weights
    for seed in (1, 3, 4, 5):
        out[f"spatial-aug-100-home-seed{seed}-ema"] = averaged(out, f"spatial-aug-100-home-seed{seed}")
    # the averages acting on the mean action of five crops of each frame (the centre and the
    # corners: the extremes of training's random crop), alone and as one
    for name in ("spatial-aug-100-home-seed4-ema", "spatial-aug-100-home-seed5-ema"):
        out[f"{name}-crops5"] = {**out[name], "test_crops": 5}
    # two trainings acting as one, as their last step's weights and as their averages: do the
    # ensemble's gain (session 12) and the average's (session 17) add up?
    for kind in ("", "-ema"):
        out[f"spatial-ens2-100-home-seed45{kind}"] = {
            **out["spatial-aug-100-home"],
            "ensemble_of": [f"spatial-aug-100-home-seed{seed}{kind}" for seed in (4, 5)],
        }
    out["spatial-ens2-100-home-seed45-ema-crops5"] = {**out["spatial-ens2-100-home-seed45-ema"], "test_crops": 5}
    out["spatial-ens3-100-home-16k-at-8k"] = {
        **out["spatial-aug-100-home"],
        "ensemble_of": [*out["spatial-ens2-100-home-16k-at-8k"]["ensemble_of"], "spatial-aug-100-home-seed3"],
    }
    # three trainings of the home recipe from seeds 0, 1 and 3, two and three acting as one (session
    # 31: one training made 30/50 where the same recipe had made 21 and 22)
    out["spatial-ens2-100-home-seed01"] = {
        **out["spatial-aug-100-home"],
        "ensemble_of": ["spatial-aug-100-home", "spatial-aug-100-home-seed1"],
    }
    out["spatial-ens3-100-home-seed013"] = {
        **out["spatial-aug-100-home"],
        "ensemble_of": ["spatial-aug-100-home", "spatial-aug-100-home-seed1", "spatial-aug-100-home-seed3"],
    }
    # all four of those checkpoints as one: two trainings, each at 8 000 and 16 000 steps
    out["spatial-ens4-100-home-16k"] = {
        **out["spatial-aug-100-home"],
        "ensemble_of": [f"spatial-aug-100-home-16k-seed{seed}{length}" for seed in (1, 2) for length in ("", "-at-8k")],
    }
    # the paper's count of demonstrations, 1 000 home-room ones, and 10 % and 50 % of them (the
    # snapshot's nested ranks): success against the data, one recipe (``curve``) at every size
    for pct in (10, 50, 100):
        out[f"spatial-aug-{pct}-home1k-16k"] = {
            **out["spatial-aug-100-home-16k"],
            "demos": 1000,
            "fraction": pct / 100,
            "curve": "spatial, home, 16 000 steps",
        }
    # the home arm at 16 000 steps in the lived-in rooms (the table in use: sim.textures.lived_in_table)
    out["spatial-aug-100-lived-16k"] = {
        **out["spatial-aug-100-home-16k"],
        "snapshot": "ground_truth-lived-in",
        "look": "lived-in",
    }
    # the home arm's recipe in the lived-in rooms, on the simulator's labels and on the pipeline's
    # (reviewed and not; reconstructed with the global mapper, which keeps the look's accuracy): what
    # structure from motion and the finger detector cost in success, where both can be had
    out["spatial-aug-100-lived"] = {
        **out["spatial-aug-100-home"],
        "snapshot": "ground_truth-lived-in",
        "look": "lived-in",
    }
    out["spatial-aug-100-lived-pipeline"] = {**out["spatial-aug-100-lived"], "snapshot": "pipeline-lived-in"}
    out["spatial-aug-100-lived-pipeline-unreviewed"] = {
        **out["spatial-aug-100-lived"],
        "snapshot": "pipeline-lived-in-unreviewed",
    }
    # the home arm at 16 000 steps without the random crop (jitter alone): a crop moves the object
    # in the image by up to 4 px of 72 (3.6° of bearing across, 2.8° up and down) under the same
    # label, which may teach the net to aim loosely; the frame is then always the centre crop, as
    # at inference
    out["spatial-jitter-100-home-16k"] = {**out["spatial-aug-100-home-16k"], "augmentations": ["jitter"]}
    # the other way: the crop's span doubled (8 px of 80 each way; the centre crop then sees 80 % of
    # the frame's width, not 89 %, each pixel a little larger)
    out["spatial-crop2x-100-home-16k"] = {
        **out["spatial-aug-100-home-16k"],
        "preprocess": {**out["spatial-aug-100-home-16k"]["preprocess"], "size": 80},
    }
    # DAgger's states (sim.takeover): the home arm's demonstrations and, in the same scenes, the
    # demonstrator's corrections from wherever the home arm's own policy had taken the tool
    out["spatial-dagger-100-home-16k"] = {
        **out["spatial-aug-100-home-16k"],
        "takeover_of": "spatial-aug-100-home-16k",
    }
    # the same at 8 000 steps, from the states of the 16 000-step run's 8 000-step weights
    out["spatial-dagger-100-home"] = {
        **out["spatial-aug-100-home"],
        "takeover_of": "spatial-aug-100-home-16k-at-8k",
    }
    # the same, with the demonstrator taking over only once the policy has reached the object (a
    # random few steps after), so that the corrections start from the policy's own contact: session
    # 15's corrections mostly started before it, and their frames taught the approach, not the push
    out["spatial-dagger-reached-100-home"] = {
        **out["spatial-aug-100-home"],
        "takeover_of": "spatial-aug-100-home",
        "takeover_when": "reached",
    }
    # the same trained from another seed (how much of its success is the training's luck)
    out["spatial-dagger-reached-100-home-seed1"] = {**out["spatial-dagger-reached-100-home"], "seed": 1}
    # those two trainings' moving averages of the weights
    for seed in ("", "-seed1"):
        out[f"spatial-dagger-reached-100-home{seed}-ema"] = averaged(out, f"spatial-dagger-reached-100-home{seed}")
    # DAgger's second round: the demonstrator takes over from that arm's policy in the same way,
    # and the arm trains on the demonstrations and both rounds' corrections
    out["spatial-dagger-reached2-100-home"] = {
        **out["spatial-dagger-reached-100-home"],
        "takeover_of": "spatial-dagger-reached-100-home",
    }
    # and a third round from the second's policy (three rounds' corrections and the demonstrations)
    out["spatial-dagger-reached3-100-home"] = {
        **out["spatial-dagger-reached-100-home"],
        "takeover_of": "spatial-dagger-reached2-100-home",
    }
    for rounds in ("2", "3"):
        out[f"spatial-dagger-reached{rounds}-100-home-ema"] = averaged(out, f"spatial-dagger-reached{rounds}-100-home")
    # round 3's data trained from another seed (one training is one draw of the spread), and the
    # two trainings acting as one (the same snapshot, so the same normalisation)
    out["spatial-dagger-reached3-100-home-seed1"] = {**out["spatial-dagger-reached3-100-home"], "seed": 1}
    out["spatial-ens2-dagger-reached3-100-home"] = {
        **out["spatial-dagger-reached3-100-home"],
        "ensemble_of": ["spatial-dagger-reached3-100-home", "spatial-dagger-reached3-100-home-seed1"],
    }
    # DAgger's last two rounds acting as one: different snapshots, their steps averaged in metres
    # (policy.ensemble); round 3 first, so the ensemble speaks in its units and runs on its snapshot
    out["spatial-ens-dagger-reached23-100-home"] = {
        **out["spatial-dagger-reached3-100-home"],
        "ensemble_of": ["spatial-dagger-reached3-100-home", "spatial-dagger-reached2-100-home"],
    }
    # the random zoom added (policy.augment: objects up to 13 % smaller or 18 % larger), the generic
    # cure for held-out objects smaller than any trained on (the dice): on the demonstrations alone,
    # and on round 3's data
    for name in ("spatial-aug-100-home", "spatial-dagger-reached3-100-home"):
        out[f"{name}-zoom"] = {**out[name], "augmentations": [*best, "zoom"]}
    # the demonstrations' lift and retreat after the push not imitated (bench.study.after_push): the
    # closed loop ends when the object is in the circle, so no policy needs to lift away; the short
    # pushes of session 30 lifted off before the object was there (it made 6/50, the base 21)
    out["spatial-aug-100-home-noretreat"] = {**out["spatial-aug-100-home"], "retreat": "unimitated"}
    # DAgger taken over where the short pushes go wrong: a few steps after the tool, having reached
    # the object, lifts off it (takeover "lifted"), so the corrections start from the very states
    # the policy leaves the object in; round 1 from the base arm, round 2 from round 1's policy
    out["spatial-dagger-lifted-100-home"] = {
        **out["spatial-aug-100-home"],
        "takeover_of": "spatial-aug-100-home",
        "takeover_when": "lifted",
    }
    out["spatial-dagger-lifted2-100-home"] = {
        **out["spatial-dagger-lifted-100-home"],
        "takeover_of": "spatial-dagger-lifted-100-home",
    }
    # the lifted round and its base acting as one (different snapshots: their steps averaged in
    # metres; the lifted round first, so the ensemble speaks in its units and runs on its snapshot)
    out["spatial-ens-dagger-lifted-100-home"] = {
        **out["spatial-dagger-lifted-100-home"],
        "ensemble_of": ["spatial-dagger-lifted-100-home", "spatial-aug-100-home"],
    }
    # push's demonstrations slid in one steered stroke (sim.demonstrators.STROKES "glide") instead of
    # stop-and-go legs re-aimed by lifting off: in every arm of sessions 29–31 the reached-and-failed
    # pushes lifted off the object, and in the legs' demonstrations a drift off the line is followed
    # by a lift; in the glide's by a steer back. Three training seeds, the recipe's spread being 17–30
    for seed in (0, 1, 3):
        name = "spatial-aug-100-home-glide" + ("" if seed == 0 else f"-seed{seed}")
        out[name] = {**out["spatial-aug-100-home"], "snapshot": "ground_truth-home-glide", "seed": seed}
    # the translation as a mixture of five Gaussians (policy.models.heads), acting on its mode: where
    # one view is left both ways (push on; lift away, the object home) a regression head learns the
    # mean, a step half up — the short pushes' slow lift-off; on the demonstrations alone and on
    # the lifted round's data
    for name in ("spatial-aug-100-home", "spatial-dagger-lifted-100-home"):
        gmm = name.replace("spatial-", "spatial-gmm5-", 1)
        out[gmm] = {**out[name], "model_params": {**out[name]["model_params"], "mixture": 5}}
    # the home recipe's trainings at 300 demos on the data curve too; marked last, so that the arms
    # derived from them above (other looks, other recipes) are not points of it
    for name in ("spatial-aug-100-home-16k", "spatial-aug-100-home-16k-seed1", "spatial-aug-100-home-16k-seed2"):
        out[name]["curve"] = "spatial, home, 16 000 steps"
    # the home arm with its idle steps kept for the gripper head (a grasp's pause is when the fingers close)
    out["spatial-grip-100-home"] = {**out["spatial-aug-100-home"], "idle_steps": "gripper"}
    # the same seeing two steps' frames (t − 1, t): the tool slowing down, when the fingers close
    # (checkpoints kept every 1000 steps: the gripper's F1 along the way)
    out["spatial-grip2-100-home"] = {
        **out["spatial-grip-100-home"],
        "preprocess": {**out["spatial-grip-100-home"]["preprocess"], "history": 2},
        "keep_every": 1000,
    }
    # home rooms, demonstrators who slip and correct it, the slips' motion not imitated (DART's idea)
    out["spatial-dart-100-home"] = {**out["spatial-aug-100-home"], "snapshot": "ground_truth-home-slips"}
    # three steps' frames: two displacements, so the tool's deceleration itself (the step before a change
    # of the gripper moves about 0.15, the change step's own frame 0.05: median normalised steps, stack)
    out["spatial-grip3-100-home"] = {
        **out["spatial-grip2-100-home"],
        "preprocess": {**out["spatial-grip-100-home"]["preprocess"], "history": 3},
    }
    # the same trained twice as long (resumed from the 8000-step run when its folder is copied over)
    out["spatial-grip3-100-home-16k"] = {**out["spatial-grip3-100-home"], "steps": 16_000}
    # the same predicting the next 10 poses (1 s at 10 Hz) and acting on their temporal ensemble (ACT,
    # Zhao et al. 2023, whose chunks were what made its fine grasps work): stack's policy hovers over
    # the small object or closes a median 5 cm beside it, step by step unsure where it is going
    out["spatial-grip3-chunk-100-home"] = {**out["spatial-grip3-100-home"], "chunk": 10}
    # the same on demonstrations whose grasps come in along the camera's line of sight, not from
    # straight above (sim.demonstrators.APPROACHES): from above, the tool's shaft hides the small
    # object for most of the descent, so no demonstration shows where it is while the hand aims
    out["spatial-grip3-sighted-100-home"] = {**out["spatial-grip3-100-home"], "snapshot": "ground_truth-home-sighted"}
    # the same on sighted demonstrations whose moves sometimes slip 2–5 cm sideways and are corrected,
    # the slips not imitated (DART): on sighted grasps the policy comes down onto the object but
    # closes a median 4.4 cm beside it across the heading, and no sighted demonstration shows a
    # sideways correction with the object in view (from above, the DART arm's never could: the
    # shaft hid the object)
    out["spatial-grip3-sighted-dart-100-home"] = {
        **out["spatial-grip3-100-home"],
        "snapshot": "ground_truth-home-slips-sighted",
    }
    # the same at the paper's count of demonstrations, 1 000 home-room ones, twice as long (about the
    # passes over each demonstration that 300 get in 8 000 steps): stack's aim may want data first
    out["spatial-grip3-100-home1k-16k"] = {**out["spatial-grip3-100-home"], "demos": 1000, "steps": 16_000}
    # its moving average of the weights, as the stack arms' averages above
    out["spatial-grip3-100-home1k-16k-ema"] = averaged(out, "spatial-grip3-100-home1k-16k")
    # the same on demonstrations whose grasps slide in along the table from 8–16 cm short of the
    # object, at its height (approach "low"): stack's closed loops press the table short of the
    # object (the sighted DART arm: a median 103 of 250 steps, 40 of 50 episodes over 30 such
    # steps, 19 cm from it; bench/closes.py), a state no demonstration showed, where the policy
    # takes "down at the table" for "at the grasp" and stops
    out["spatial-grip3-low-100-home"] = {**out["spatial-grip3-100-home"], "snapshot": "ground_truth-home-low"}
    # the same trained from another seed (one recipe's spread), and with the mirror added to its
    # augmentations (image and action mirrored together, policy.augment's flip; never tried in a
    # study arm): stack's low and sighted-DART arms grasped in none of the 18 held-out scenes whose
    # small object starts right of the camera's heading, against 5 and 4 of the 32 left of it
    out["spatial-grip3-low-100-home-seed1"] = {**out["spatial-grip3-low-100-home"], "seed": 1}
    out["spatial-grip3-low-flip-100-home"] = {
        **out["spatial-grip3-low-100-home"],
        "augmentations": ["rotate", "jitter", "flip"],
    }
    # their moving averages of the weights (closed loop only: the averages were kept while training)
    for name in ("spatial-grip3-low-100-home", "spatial-grip3-low-100-home-seed1"):
        out[f"{name}-ema"] = averaged(out, name)
    # DAgger from where the low arm's closed loop fails: the demonstrator takes over a few steps
    # (0–30, from the seed) after the tool was first driven into the table (sim.takeover.presses_table),
    # or at step 200 of 250 where it never was, and slides the open fingers in along the table from
    # there (its grasps approached "low", as the arm's demonstrations): the one state the low arm's
    # 35 of 50 held-out episodes pressed in for 30 steps or more, 12–22 cm short of the object
    out["spatial-grip3-low-dagger-press-100-home"] = {
        **out["spatial-grip3-low-100-home"],
        "takeover_of": "spatial-grip3-low-100-home",
        "takeover_when": "pressing",
    }
    out["spatial-grip3-low-dagger-press-100-home-ema"] = averaged(out, "spatial-grip3-low-dagger-press-100-home")
    # low grasps at the paper's count, twice as long, and their average
    out["spatial-grip3-low-100-home1k-16k"] = {**out["spatial-grip3-low-100-home"], "demos": 1000, "steps": 16_000}
    out["spatial-grip3-low-100-home1k-16k-ema"] = averaged(out, "spatial-grip3-low-100-home1k-16k")
    # sighted grasps at that count and length, and their average (the two moves that shifted stack's
    # closes toward the object, together)
    out["spatial-grip3-sighted-100-home1k-16k"] = {
        **out["spatial-grip3-100-home1k-16k"],
        "snapshot": "ground_truth-home-sighted",
    }
    out["spatial-grip3-sighted-100-home1k-16k-ema"] = averaged(out, "spatial-grip3-sighted-100-home1k-16k")
    # stack's three-frame arm in the lived-in rooms, on the simulator's labels and on the pipeline's,
    # reviewed and not (as push's spatial-aug-100-lived arms): what the pipeline's labels cost stack
    out["spatial-grip3-100-lived"] = {
        **out["spatial-grip3-100-home"],
        "snapshot": "ground_truth-lived-in",
        "look": "lived-in",
    }
    for kind in ("", "-unreviewed"):
        out[f"spatial-grip3-100-lived-pipeline{kind}"] = {
            **out["spatial-grip3-100-lived"],
            "snapshot": f"pipeline-lived-in{kind}",
        }
    # the same seeing 96-pixel frames, not 64 (the crop's span scaled with them): at 64 the 4.3 cm
    # spool between the fingers is about 6 pixels wide, and stack's grasps miss by about that much
    # (sessions 21-22); 2.25 times the pixels, so about that many times the training time
    out["spatial-grip3-96-100-home"] = {
        **out["spatial-grip3-100-home"],
        "preprocess": {**out["spatial-grip3-100-home"]["preprocess"], "size": 108, "crop": 96},
    }
    # its weights part way (kept every 1000 steps): at 1.0–1.6 steps/s on two cores, the 8000-step
    # run and its closed loop outlast a session, the part-way checkpoints' closed loops do not
    for k in (5, 6):
        out[f"spatial-grip3-96-100-home-at-{k}k"] = {
            **out["spatial-grip3-96-100-home"],
            "kept_of": ("spatial-grip3-96-100-home", 1000 * k),
        }
    # stack's three-frame arm on its demonstrations and the corrections from where it took the tool
    out["spatial-grip3-dagger-100-home"] = {**out["spatial-grip3-100-home"], "takeover_of": "spatial-grip3-100-home"}
    # the same with corrections from the first 150 scenes only (half the time: stack's takeovers took
    # 30 s a scene in each of two processes)
    out["spatial-grip3-dagger150-100-home"] = {**out["spatial-grip3-dagger-100-home"], "takeover_scenes": 150}
    # the stack arms' moving averages of the weights (on push the average never lost a pair)
    for name in ("spatial-grip3-100-home", "spatial-grip3-dagger-100-home", "spatial-grip3-dagger150-100-home"):
        out[f"{name}-ema"] = averaged(out, name)
    # the same taken over a few steps after the grasp, or at 200 of 250 steps where it never grasped
    out["spatial-grip3-dagger-reached-100-home"] = {
        **out["spatial-grip3-dagger-100-home"],
        "takeover_when": "reached",
    }
    # the same taken over a few steps after the tool first came to the small object, or at 200 of
    # 250 steps where it never did (the policy hovers there unsure, or presses beside it: the grasp
    # is decided there), from the first 150 scenes as the arm above
    out["spatial-grip3-dagger-near150-100-home"] = {
        **out["spatial-grip3-dagger150-100-home"],
        "takeover_when": "near",
    }
    out["spatial-grip3-dagger-near150-100-home-ema"] = averaged(out, "spatial-grip3-dagger-near150-100-home")
    # stack's three-frame arm on demonstrations whose moves sometimes slip 2–5 cm sideways and are
    # corrected, the slips not imitated (DART): its closes beside the small object miss it by a
    # median 5 cm at its height (bench/closes.py, session 21), and no demonstration's straight
    # descent onto the object shows a sideways correction
    out["spatial-grip3-dart-100-home"] = {**out["spatial-grip3-100-home"], "snapshot": "ground_truth-home-slips"}
    # the same, the demonstrations' retreat after the release not imitated: the only open-fingered
    # climb a stack demonstration shows, where session 21's policy ended 22 of 50 episodes over 35 cm
    # high, 16 of them never having closed
    out["spatial-grip3-dart-noretreat-100-home"] = {**out["spatial-grip3-dart-100-home"], "retreat": "unimitated"}
    # stack's three-frame arm with push's random crop added to its rotation and jitter (on push the
    # crop was what held the closed loop together: without it 9/50, with it 26–28)
    out["spatial-grip3-crop-100-home"] = {
        **out["spatial-grip3-100-home"],
        "augmentations": ["crop", "rotate", "jitter"],
    }
    # the home arm seeing two steps' frames (for push: the object's drift shows between them)
    out["spatial-aug2-100-home"] = {
        **out["spatial-aug-100-home"],
        "preprocess": {**out["spatial-aug-100-home"]["preprocess"], "history": 2},
    }
    # three steps' frames on push (stack's grasps gained most from three: the tool's deceleration shows)
    out["spatial-aug3-100-home"] = {
        **out["spatial-aug-100-home"],
        "preprocess": {**out["spatial-aug-100-home"]["preprocess"], "history": 3},
        "keep_every": 2000,
    }
    # the paper net, exactly the paper's recipe, in home rooms; 4000 steps (1000 underfit the gripper)
    out["paper-aug-100-home"] = {**out["paper-aug-100"], "snapshot": "ground_truth-home", "look": "home", "steps": 4000}
    # the paper's recipe seeing two steps' frames, 2000 steps (its best gripper F1 came at 2000 with one)
    out["paper-aug2-100-home"] = {
        **out["paper-aug-100-home"],
        "preprocess": {"size": 240, "crop": 224, "history": 2},
        "steps": 2000,
        "keep_every": 500,
    }
    return out


# an arm's keys for this bench alone (where its data come from, what it is made of), not the training's
STUDY_KEYS = (
    "snapshot",
    "look",
    "demos",
    "curve",
    "kept_of",
    "ensemble_of",
    "takeover_of",
    "takeover_when",
    "takeover_scenes",
    "test_crops",
    "retreat",
)


def training_recipe(arm: dict) -> dict:
    """The arm's training configuration: the arm without :data:`STUDY_KEYS`."""
    return {k: v for k, v in arm.items() if k not in STUDY_KEYS}


SLIPS = 0.3  # the slip arms' demonstrators: a move starts with a slip they correct this often


def stage_record(
    task: str,
    n: int,
    split: str,
    out: Path,
    size: tuple[int, int],
    slips: float = 0.0,
    look: str = "studio",
    shard: tuple[int, int] = (0, 1),
    approach: str = "above",
    stroke: str = "legs",
) -> list[Path]:
    """``n`` scripted demonstrations (cached); ``slips`` > 0: the same seeds and scenes, recorded by
    demonstrators who sometimes slip off course and correct it (sim.demonstrators); ``look``
    "home" or "lived-in": the same again in rooms with those surfaces (sim.scene.LOOKS);
    ``approach`` "sighted": stack's grasps approached along the camera's line of sight
    (sim.demonstrators.APPROACHES); ``stroke`` "glide": push's object slid in one steered stroke
    (sim.demonstrators.STROKES). ``shard`` (i, k): this process records every k-th from the
    i-th, and returns those already recorded."""
    from tqdm import tqdm

    from sim.record import EpisodeConfig

    folders = []
    where = split + ("-slips" if slips else "") + ("" if look == "studio" else f"-{look}")
    where += ("" if approach == "above" else f"-{approach}") + ("" if stroke == "legs" else f"-{stroke}")
    for i in tqdm(range(n), desc=f"record {where}", unit="demo"):
        seed = RECORD_SEED[split] + i
        folder = out / "episodes" / where / f"{task}_{seed:06d}"
        if i % shard[1] != shard[0] and not (folder / "meta.json").exists():
            continue  # another process's, not recorded yet
        config = EpisodeConfig(
            task=task,
            seed=seed,
            split=split,
            width=size[0],
            height=size[1],
            slips=slips,
            look=look,
            approach=approach,
            stroke=stroke,
        )
        if recorded(config, folder)["success"]:  # a failed scripted demonstration is no demonstration
            folders.append(folder)
    return folders


def recorded(config, folder: Path) -> dict:
    """The episode ``config`` describes, recorded into ``folder`` unless it is there already; its meta."""
    from sim.record import record_episode

    if not (folder / "meta.json").exists():
        record_episode(config, folder)
    return json.loads((folder / "meta.json").read_text())


def stage_aberrant(
    task: str, n: int, out: Path, size: tuple[int, int], look: str = "studio", shard: tuple[int, int] = (0, 1)
) -> list[Path]:
    """``n`` aberrant demonstrations in the training rooms (in ``look``), one kind after another
    (sim.record); ``shard`` as :func:`stage_record`'s (the others' are left out)."""
    from tqdm import tqdm

    from sim.record import ABERRATIONS, EpisodeConfig

    folders = []
    where = "aberrant" + ("" if look == "studio" else f"-{look}")
    for i in tqdm(range(n), desc="record aberrant", unit="demo"):
        seed = ABERRANT_SEED + i
        folder = out / "episodes" / where / f"{task}_{seed:06d}"
        kind = ABERRATIONS[i % len(ABERRATIONS)]
        if i % shard[1] != shard[0] and not (folder / "meta.json").exists():
            continue
        config = EpisodeConfig(
            task=task, seed=seed, split="train", width=size[0], height=size[1], aberrant=kind, look=look
        )
        recorded(config, folder)
        folders.append(folder)
    return folders


FINGER_LABELS = 155  # the issue's budget of labelled frames for the detector
# the labelled frames come one from each of the first 155 training demos, as the product's labelling
# queue spreads them (server.labels.next_frames: round robin over demos); until session 25 they came
# from the first 8 demos, and no brick's grasp among them left 36 of 150 stack demos reading open
FINGER_EPISODES = FINGER_LABELS
GOLDEN = (5**0.5 - 1) / 2  # each demo's frame at another point of its demonstration: k · 0.618… mod 1
DETECTOR_WAIT_S = 3600.0  # how long a later shard waits for the first shard's detector (500 steps: ~7 min)


def spread_labels(names: list[str], budget: int = FINGER_LABELS) -> list[str]:
    """``budget`` of the frames ``names`` (``<demo>_<frame>.jpg``, workers.fingers.sim_labels), one per
    demonstration while demonstrations last (the labelling queue's round robin), demo k's taken at
    the fraction k · 0.618… mod 1 of its frames."""
    by_demo: dict[str, list[str]] = {}
    for name in names:
        by_demo.setdefault(name.rsplit("_", 1)[0], []).append(name)
    orders = []  # each demo's frames, its own first, the rest spread by the same rule
    for k, frames in enumerate(by_demo.values()):
        first = int((k * GOLDEN % 1) * len(frames))
        orders.append(
            [frames[i] for i in sorted(range(len(frames)), key=lambda i: (i - first) % len(frames) * GOLDEN % 1)]
        )
    rounds = max(map(len, orders), default=0)
    chosen = [order[r] for r in range(rounds) for order in orders if r < len(order)]
    return chosen[:budget]


def stage_detector(
    task: str,
    train: list[Path],
    out: Path,
    steps: int = 500,
    look: str = "studio",
    wait: bool = False,
    wait_limit_s: float = DETECTOR_WAIT_S,
) -> Path:
    """The fingertip detector the pipeline labels the gripper with, trained from ``FINGER_LABELS``
    frames of the first demonstrations (the simulator's fingertips standing in for an annotator's
    clicks, spread over the pool as the labelling queue spreads them). ``wait``: another process
    (the first shard) trains it; wait until it is written, and stop with a clear message after
    ``wait_limit_s`` (the first shard died) rather than wait for ever."""
    import torch

    from core import coco
    from workers.fingers import train as fingers
    from workers.fingers.detector import save
    from workers.fingers.sim_labels import frame_names, from_sim_episodes

    name = task if look == "studio" else f"{task}-{look}"
    path = out / "fingers" / f"{name}.pt"
    summary = out / "fingers" / f"{name}.json"  # written last: the detector is whole
    waited_since = time.monotonic()
    while wait and not summary.exists():
        if time.monotonic() - waited_since > wait_limit_s:
            raise SystemExit(
                f"the finger detector {summary} did not appear in {wait_limit_s:.0f} s: "
                "is the first shard (--shard 0/n) still running? Start it, then run this shard again"
            )
        time.sleep(min(10.0, wait_limit_s))
    if summary.exists() or (path.exists() and not wait):
        return path
    pool = out / "fingers" / f"{name}-labels"
    names = spread_labels(frame_names(train[:FINGER_EPISODES], every=9))
    written = {lab.file_name: lab for lab in coco.read(from_sim_episodes(train[:FINGER_EPISODES], pool, 9, set(names)))}
    chosen = [written[n] for n in names]  # only the chosen frames are written, in the queue's order
    t = time.perf_counter()
    ckpt = fingers.train(chosen, pool, steps=steps, batch=16, seed=0, threads=torch.get_num_threads())
    ckpt["train_metrics"] = fingers.evaluate(ckpt, chosen, pool)
    save(ckpt, path)
    (out / "fingers" / f"{name}.json").write_text(
        json.dumps({"labels": len(chosen), "steps": steps, "seconds": time.perf_counter() - t, **ckpt["train_metrics"]})
    )
    return path


def stage_pipeline(
    folders: list[Path],
    out: Path,
    finger_model: Path | None,
    shard: tuple[int, int] = (0, 1),
    mapper: str = "incremental",
) -> dict:
    """Each demonstration through the offline pipeline (cached per demo): the device's calibration
    (the simulated camera's intrinsics, as a ChArUco calibration gives them), the tool mask and the
    fingertip detector. ``shard`` (i, n): only every n-th demo from the i-th (parallel processes);
    ``mapper``: COLMAP's mapper (workers.pipeline.options.MAPPERS), each cached apart."""
    from tqdm import tqdm

    from workers.pipeline.offline import run_offline
    from workers.pipeline.options import PipelineOptions

    reports = {}
    for k, folder in enumerate(tqdm(folders, desc="pipeline", unit="demo")):
        ws = pipeline_workspace(out, folder, mapper)
        cache = ws / "report.json"
        if k % shard[1] != shard[0]:
            continue  # another process's: read below, once this one's are done
        if not cache.exists():
            cam = json.loads((folder / "meta.json").read_text())["intrinsics"]
            try:
                intrinsics = [cam["fx"], cam["fy"], cam["cx"], cam["cy"]]
                run_offline(
                    folder / "video.mp4",
                    ws,
                    PipelineOptions(mapper=mapper),
                    mask=folder / "tool_mask.png",
                    intrinsics=intrinsics,
                    finger_model=finger_model,
                )
            except ValueError as exc:  # nothing reconstructed: the review sees a failed demo
                ws.mkdir(parents=True, exist_ok=True)
                cache.write_text(json.dumps({"failed": str(exc), "flags": [{"flag": "failed"}]}))
        reports[folder.name] = json.loads(cache.read_text())
    for folder in folders:  # the other processes' demos finished so far
        cache = pipeline_workspace(out, folder, mapper) / "report.json"
        if folder.name not in reports and cache.exists():
            reports[folder.name] = json.loads(cache.read_text())
    return reports


def pipeline_workspace(out: Path, folder: Path, mapper: str = "incremental") -> Path:
    return out / ("pipeline" if mapper == "incremental" else f"pipeline-{mapper}") / folder.parent.name / folder.name


def review(reports: dict[str, dict], folders: list[Path]) -> dict:
    """The annotator's rule with the quality flags: a flagged demo is discarded. Counts what slipped
    through (aberrant or failed demonstrations kept) and what was lost (good ones discarded)."""
    kept, slipped, lost = [], [], []
    for folder in folders:
        meta = json.loads((folder / "meta.json").read_text())
        bad = bool(meta.get("aberrant")) or not meta["success"]
        flagged = bool(reports[folder.name].get("flags"))
        if not flagged:
            kept.append(folder)
            if bad:
                slipped.append(folder.name)
        elif not bad:
            lost.append(folder.name)
    return {"kept": kept, "slipped": slipped, "lost": lost}


def after_release(gripper: np.ndarray) -> list[int]:
    """The steps after a demonstration's last release (the gripper's command going from closed to
    open, ``gripper`` per step): the retreat once the object is put down. Empty when it never let go."""
    closed = np.asarray(gripper) > 0.5
    released = np.flatnonzero(closed[:-1] & ~closed[1:])
    return list(range(int(released[-1]) + 2, len(closed))) if len(released) else []


PUSH_HEIGHT_BAND_M = 0.01  # push: the tool's centre point this near its lowest is at pushing height


def after_push(folder: Path, steps: int) -> list[int]:
    """A push demonstration's steps (of ``steps``, at the snapshot's 10 Hz sampling) from the last
    frame at pushing height on (the tool's centre point within ``PUSH_HEIGHT_BAND_M`` of its lowest,
    from the recording's ground-truth poses): the lift and retreat once the object is in the circle.
    Empty when the demonstration ends at pushing height."""
    from core.trajectory import read_tum
    from sim.tool import TCP
    from workers.datasets.episodes import sample_every

    meta = json.loads((folder / "meta.json").read_text())
    gt = read_tum(folder / "groundtruth.txt")
    index = np.arange(0, len(gt.c), sample_every(meta["fps"], 10.0))[: steps + 1]
    z = (gt.c[index] + gt.R[index] @ TCP)[:, 2]
    last = int(np.flatnonzero(z <= z.min() + PUSH_HEIGHT_BAND_M)[-1])
    return list(range(last, steps))


def stage_snapshot(
    task: str,
    train: list[Path],
    heldout: list[Path],
    out: Path,
    labels: str = "ground_truth",
    workspaces=None,
    retreat: bool = True,
) -> Path:
    """A snapshot of ``train`` (held-out demos as "test"); ``labels`` "pipeline…": the pipeline's
    labels from ``workspaces`` (demo name → workspace), the ground truth beside them. ``retreat``
    False: the training demos' steps after their last release (stack) or from their last frame at
    pushing height (push, :func:`after_push`) are not imitated (their frames seen, the gripper's
    state learnt, the motion not: a closed loop ends at the task's success, so no policy needs to
    climb away from it)."""
    from tqdm import tqdm

    from policy.snapshot import SnapshotError, assign_splits, write_snapshot
    from workers.datasets.episodes import EpisodeError, from_sim_episode

    tag = "gt" + labels.removeprefix("ground_truth") if labels.startswith("ground_truth") else labels
    tag += "" if retreat else "-noretreat"
    folder = out / "snapshots" / f"{task}-{tag}-{len(train)}-{len(heldout)}"
    if (folder / "manifest.json").exists():
        return folder
    eps = []
    for f in tqdm(train + heldout, desc=f"snapshot {tag}", unit="demo"):
        ws = None if workspaces is None or f in heldout else workspaces.get(f.name)
        try:
            ep = from_sim_episode(f, workspace=ws)
        except (EpisodeError, FileNotFoundError, ValueError) as exc:  # the pipeline left nothing usable
            print(f"snapshot: {f.name} left out ({exc})")
            continue
        if ws is None and labels.startswith("pipeline"):  # held-out demos: scored on the truth, labels both ways
            ep.actions_gt = ep.actions.copy()
        if labels == "ground_truth-slips":  # session 7's arm: the slips imitated as recorded
            ep.unimitated = []
        if not retreat and f not in heldout:
            away = after_push(f, len(ep.actions)) if task == "push" else after_release(ep.actions[:, GRIPPER])
            ep.unimitated = sorted(set(ep.unimitated) | set(away))
        eps.append(ep)
    assign_splits(eps, val_fraction=0.1, seed=0)
    for ep in eps:
        if ep.labels.get("sim_split") == "heldout":
            ep.split = "test"
    source = "pipeline" if labels.startswith("pipeline") else "ground_truth"
    try:
        write_snapshot(folder, eps, {"task": task, "label_source": source, "seed": 0})
    except SnapshotError:
        if not (folder / "manifest.json").exists():
            raise
        print(f"snapshot {tag}: another of the study's processes wrote it meanwhile, from the same recordings")
    return folder


def shard_arg(text: str) -> tuple[int, int]:
    """``--shard i/n``: the i-th of n processes, counted from 0."""
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--shard wants i/n, two whole numbers, not {text!r}") from None
    if not 0 <= i < n:
        raise argparse.ArgumentTypeError(f"--shard {text}: i counts from 0 to n - 1 (0/{n} … {n - 1}/{n})")
    return i, n


def aberrant_count(args, good: int | None = None) -> int:
    """``--aberrant``, or the paper's share: about 6 % of all the demos are aberrant, beside
    ``good`` good ones (``--pipeline-demos``, else ``--demos``)."""
    n = good if good is not None else (args.pipeline_demos or args.demos)
    return args.aberrant if args.aberrant >= 0 else round(0.06 * n / 0.94)


def pipeline_key(look: str) -> str:
    """The reviewed pipeline snapshot's key for recordings in ``look`` ("pipeline" in the studio,
    "pipeline-<look>" elsewhere); the unreviewed one's adds "-unreviewed"."""
    return "pipeline" if look == "studio" else f"pipeline-{look}"


def truth_key(look: str) -> str:
    """The ground-truth snapshot's key for recordings in ``look``: the inverse of :func:`recording`
    for demonstrators who do not slip."""
    return "ground_truth" if look == "studio" else f"ground_truth-{look}"


def pipeline_look(key: str) -> str:
    """The look of a pipeline snapshot's key: the inverse of :func:`pipeline_key`."""
    return key.removeprefix("pipeline").removesuffix("-unreviewed").removeprefix("-") or "studio"


def pipeline_summary(out: Path, task: str, look: str) -> Path:
    """Where :func:`stage_pipeline_snapshots` writes what the pipeline and the review did in ``look``."""
    return out / (f"pipeline-{task}.json" if look == "studio" else f"pipeline-{task}-{look}.json")


def pipeline_mapper(look: str) -> str:
    """COLMAP's mapper for the study's pipeline runs: the incremental one in the studio rooms (the
    runs of session 6), the global one in the others (session 13: it keeps the lived-in look as
    accurate as the studio, where the incremental one lost two demos in twelve)."""
    return "incremental" if look == "studio" else "global"


def stage_pipeline_snapshots(
    args, train_eps: list[Path], heldout_eps: list[Path], size, look: str = "studio"
) -> dict[str, Path]:
    """The pipeline's labels for the first ``--pipeline-demos`` demos (recorded in ``look``) and
    the aberrant ones beside them: reviewed and unreviewed snapshots, and what the review let
    through and lost."""
    good = train_eps[: args.pipeline_demos or len(train_eps)]
    n_bad = aberrant_count(args, len(good))
    demos = good + stage_aberrant(args.task, n_bad, args.out, size, look)
    detector = stage_detector(args.task, train_eps, args.out, look=look, wait=args.shard[0] != 0)
    mapper, key = pipeline_mapper(look), pipeline_key(look)
    reports = stage_pipeline(demos, args.out, detector, args.shard, mapper)
    if len(reports) < len(demos):  # other shards still running: their process builds the snapshots
        return {}
    verdict = review(reports, demos)
    workspaces = {f.name: pipeline_workspace(args.out, f, mapper) for f in demos}
    reviewed = stage_snapshot(args.task, verdict["kept"], heldout_eps, args.out, key, workspaces)
    unreviewed = stage_snapshot(args.task, demos, heldout_eps, args.out, f"{key}-unreviewed", workspaces)
    summary = {
        "demos": len(demos),
        "aberrant": n_bad,
        "kept": len(verdict["kept"]),
        "slipped": verdict["slipped"],
        "lost": verdict["lost"],
        "flags": {f.name: [x["flag"] for x in reports[f.name].get("flags", [])] for f in demos},
        "seconds": {f.name: reports[f.name].get("seconds", {}) for f in demos},
        "labels": label_accuracy(reviewed),
        "labels_unreviewed": label_accuracy(unreviewed),
        "per_demo": labels_per_demo(unreviewed),
        "mapper": mapper,
    }
    pipeline_summary(args.out, args.task, look).write_text(json.dumps(summary, indent=1))
    return {key: reviewed, f"{key}-unreviewed": unreviewed}


def stage_look_check(task: str, out: Path, size: tuple[int, int], n: int, mapper: str = "incremental") -> dict:
    """Reconstruction in each look (issue 15: a plainer look must keep the reconstruction's
    accuracy): the first ``n`` training demos in the studio, the home and the lived-in rooms — the same seeds,
    scenes and paths — through the offline pipeline (no finger detector: the camera's path is what
    is measured); per look, how many failed or were flagged, and the labels' direction and rotation
    error against the simulator's (scale-free; 95 % intervals over demos)."""
    from policy.metrics import step_terms, summarise
    from workers.datasets.episodes import EpisodeError, from_sim_episode

    result = {}
    for look in LOOKS:
        demos = stage_record(task, n, "train", out, size, look=look)
        reports = stage_pipeline(demos, out, None, mapper=mapper)
        terms, failed, flags = [], 0, {}
        for f in demos:
            for flag in reports[f.name].get("flags", []):
                flags[flag["flag"]] = flags.get(flag["flag"], 0) + 1
            try:
                ep = from_sim_episode(f, workspace=pipeline_workspace(out, f, mapper))
            except (EpisodeError, FileNotFoundError, ValueError):
                failed += 1
                continue
            terms.append(step_terms(ep.actions, ep.actions_gt))
        metrics = summarise(terms, bootstrap=500) if terms else {}
        result[look] = {
            "demos": len(demos),
            "failed": failed,
            "flagged": sum(bool(reports[f.name].get("flags")) for f in demos),
            "flags": flags,
            **{k: metrics[k] for k in ("direction_error_deg", "rotation_error_deg") if k in metrics},
            # each demo's own direction error, and the reconstruction's seconds
            "per_demo_direction_deg": [summarise([t], bootstrap=2)["direction_error_deg"]["value"] for t in terms],
            "reconstruct_s": [reports[f.name].get("seconds", {}).get("reconstruct") for f in demos],
        }
    tag = "" if mapper == "incremental" else f"-{mapper}"
    (out / f"look-check-{task}{tag}.json").write_text(json.dumps(result, indent=1))
    print("| look | demos | failed | flagged | direction error ° [95 %] | median of the demos | rotation error ° |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for look, r in result.items():
        d, rot = r.get("direction_error_deg"), r.get("rotation_error_deg")
        flagged = f"{r['flagged']} ({', '.join(f'{k} {v}' for k, v in r['flags'].items()) or 'none'})"
        median = float(np.median(r["per_demo_direction_deg"])) if r["per_demo_direction_deg"] else None
        errors = (
            f"{d['value']:.1f} [{d['ci95'][0]:.1f}, {d['ci95'][1]:.1f}] | {median:.1f} | {rot['value']:.2f}"
            if d and rot
            else "— | — | —"
        )
        print(f"| {look} | {r['demos']} | {r['failed']} | {flagged} | {errors} |")
    return result


def metric_step(snapshots: dict[str, Path], snapshot: Path, key: str = "ground_truth") -> float | None:
    """The step length for a policy trained on ``snapshot`` (``snapshots[key]``): its own (None)
    when the snapshot knows the metric scale; for the pipeline's (SfM knows no scale) the operator's
    setting that a metric scale would give — the demonstrations' median metric step (the same
    look's ground-truth snapshot's) per median normalised step of the pipeline's labels, the rule
    ``robot.control.step_length`` applies."""
    from policy.snapshot import load_snapshot

    own = load_snapshot(snapshot).normalisation
    if own.get("median_metric_step_m"):
        return None
    look = pipeline_look(key) if key.startswith("pipeline") else "studio"
    truth = load_snapshot(snapshots[truth_key(look)]).normalisation
    return float(truth["median_metric_step_m"]) / float(own["median_step_norm"])


def label_accuracy(snapshot: Path) -> dict:
    """The pipeline's labels scored against the simulator's on the training demos, by the offline
    metrics' own code (BC-MSE, direction and rotation error, gripper F1; 95 % intervals over demos)."""
    from policy.metrics import step_terms, summarise
    from policy.snapshot import load_snapshot

    episodes = [e for e in load_snapshot(snapshot).episodes if e.split != "test"]
    return summarise([step_terms(e.actions(), e.actions(True)) for e in episodes], bootstrap=500)


def labels_per_demo(snapshot: Path) -> dict[str, dict[str, float]]:
    """Each training demo's pipeline labels against the simulator's: BC-MSE and direction error
    (the offline metrics' code, one demo at a time), by the demo's id."""
    from policy.metrics import step_terms
    from policy.snapshot import load_snapshot

    result = {}
    for e in load_snapshot(snapshot).episodes:
        if e.split == "test":
            continue
        terms = step_terms(e.actions(), e.actions(True))
        direction = terms["direction_error_deg"]
        result[e.id] = {
            "bc_mse": float(np.mean(terms["bc_mse"])),
            "direction_error_deg": float(np.nanmean(direction)) if np.any(~np.isnan(direction)) else None,
        }
    return result


def review_groups(summary: dict) -> dict[str, list[str]]:
    """The pipeline's demos as the review sorted them: the good ones kept and lost, the aberrant
    ones (those of the aberrant seeds) caught, and what slipped through (:func:`review`'s: aberrant
    or failed demos kept)."""
    aberrant = {n for n in summary["flags"] if int(n.rsplit("_", 1)[-1]) >= ABERRANT_SEED}
    lost, slipped = set(summary["lost"]), set(summary["slipped"])
    return {
        "kept": sorted(n for n in summary["flags"] if n not in aberrant | lost | slipped),
        "lost": sorted(lost),
        "caught": sorted(aberrant - slipped),
        "slipped": sorted(slipped),
    }


def arm_dir(out: Path, task: str, name: str) -> Path:
    """An arm's checkpoint, offline metrics and episodes: one folder per task and arm."""
    return out / "arms" / task / name


def stage_train(name: str, arm: dict, snapshot: Path, out: Path, steps: int, task: str, keep_every: int = 0) -> Path:
    from tqdm import tqdm

    from policy.train import train

    folder = arm_dir(out, task, name)
    t0 = time.perf_counter()
    config = {
        "steps": steps,
        "batch_size": 16,
        "lr": 1e-4,
        "seed": 0,
        "checkpoint_every": 250,
        "eval_every": 250,
        "keep_every": keep_every,  # checkpoints on the way, for --select
        **arm,  # an arm may set its own steps, batch, learning rate and preprocessing
    }
    with tqdm(total=config["steps"], desc=f"train {name}", unit="step") as bar:

        def progress(p) -> None:
            bar.n = p.step
            bar.set_postfix(loss=f"{p.loss:.4f}")
            bar.refresh()

        train(config, snapshot, folder, progress=progress, resume=True)
    timing = folder / "seconds.json"
    if not timing.exists():
        timing.write_text(json.dumps({"train_s": round(time.perf_counter() - t0, 1)}))
    return folder


def stage_kept(name: str, source: str, step: int | str, out: Path, task: str) -> Path:
    """The arm ``name``'s folder: the checkpoint the arm ``source`` kept at ``step``, or with
    ``step`` "ema" the moving average of its weights (``policy.train``'s ``ema``), copied once."""
    from policy.train import EMA_DIR

    folder = arm_dir(out, task, name)
    if not folder.exists():
        trained_dir = arm_dir(out, task, source)
        kept = trained_dir / EMA_DIR if step == "ema" else trained_dir / "checkpoints" / f"step-{step:06d}"
        if not (kept / "config.json").exists():
            raise SystemExit(f"{name} is {source}'s checkpoint {kept.name}: train {source} first")
        shutil.copytree(kept, folder)
    return folder


ENSEMBLE = "ensemble.json"  # an ensemble arm's folder: its members' folders, instead of a checkpoint


def trained(out: Path, task: str, name: str) -> bool:
    """Whether the arm ``name`` has a checkpoint trained to its arm's steps (a 16 000-step run's folder
    may hold an 8 000-step result it resumes from)."""
    config = arm_dir(out, task, name) / "config.json"
    want = arms(task)[name].get("steps")
    done = json.loads(config.read_text())["training"] if config.exists() else None
    return done is not None and not (want and done.get("trained_steps", done.get("steps")) != want)


def stage_ensemble(name: str, members: list[str], out: Path, task: str) -> Path:
    """The arm ``name``'s folder for the trained arms ``members`` acting as one (policy.ensemble):
    their names in ``ensemble.json`` (sibling folders), and the first one's normalisation (the
    ensemble refuses members whose normalisations differ). Each member must be trained to its
    arm's steps: a 16 000-step run's folder may hold an 8 000-step result it resumes from."""
    folder = arm_dir(out, task, name)
    for m in members:
        if not trained(out, task, m):
            raise SystemExit(f"{name} is the ensemble of {', '.join(members)}: train {m} first")
    folder.mkdir(parents=True, exist_ok=True)
    (folder / ENSEMBLE).write_text(json.dumps({"members": members}, indent=1))
    shutil.copy2(arm_dir(out, task, members[0]) / "normalisation.json", folder / "normalisation.json")
    return folder


def ensemble_members(folder: Path) -> list[Path] | None:
    """An ensemble arm's members' folders (its siblings); None for a trained arm."""
    if not (folder / ENSEMBLE).exists():
        return None
    return [(folder.parent / m).resolve() for m in json.loads((folder / ENSEMBLE).read_text())["members"]]


TEST_CROPS = "test_crops.json"  # an arm's folder: the crops of each frame its policy acts on the mean of


def stage_test_crops(folder: Path, crops: int) -> None:
    """Mark the arm's folder as acting on the mean action of ``crops`` crops (policy.runtime)."""
    if crops != 1:
        (folder / TEST_CROPS).write_text(json.dumps({"test_crops": crops}))


def test_crops_of(folder: Path) -> int:
    file = folder / TEST_CROPS
    return json.loads(file.read_text())["test_crops"] if file.exists() else 1


def policy_source(folder: Path) -> dict:
    """The controller service's ``policy`` field for an arm's folder: its checkpoint, or its ensemble
    (with its test-time crops)."""
    members = ensemble_members(folder)
    crops = {"test_crops": test_crops_of(folder)}
    if members:
        return {"kind": "ensemble", "members": [{"kind": "checkpoint", "path": str(m)} for m in members], **crops}
    return {"kind": "checkpoint", "path": str(folder.resolve()), **crops}


def load_arm_policy(folder: Path):
    from policy.ensemble import load_ensemble
    from policy.runtime import load_policy

    members, crops = ensemble_members(folder), test_crops_of(folder)
    return load_ensemble(members, test_crops=crops) if members else load_policy(folder, test_crops=crops)


def stage_offline(folder: Path, snapshot: Path, split: str = "test") -> dict:
    """Offline metrics on ``split``: "test" (held-out rooms and objects) for the table, and "train"
    beside it — a test error near the training error says the policy underfits, not that it fails
    to generalise."""
    from policy.metrics import evaluate
    from policy.snapshot import load_snapshot

    cache = folder / ("offline.json" if split == "test" else f"offline-{split}.json")
    if cache.exists():
        return json.loads(cache.read_text())
    report = evaluate(load_arm_policy(folder), load_snapshot(snapshot), split=split, bootstrap=500)
    cache.write_text(json.dumps(report))
    return report


VIDEOS_PER_ARM = 3


def _tcp_floor() -> dict:
    from robot.drivers.sim import sim_safety_limits
    from sim.scene import TABLE_HALF, TABLE_TOP

    lo = (-TABLE_HALF[0], -TABLE_HALF[1] - 0.1, TABLE_TOP + 0.025)
    return sim_safety_limits(workspace_lo=lo, tool_points=()).to_dict()


def _table_top_floor() -> dict:
    from robot.drivers.sim import sim_safety_limits

    return sim_safety_limits(finger_clearance_m=0.0).to_dict()


# the closed loop's workspace floor: "fingers", the sim driver's own (no tool point into the table,
# 2 mm clear of it); "tcp-25mm", the one before session 10 (the TCP alone, 25 mm above the table:
# the fingertips pressed into it); "fingers-0mm", the one of sessions 10–27 (the fingertips down to
# the table top itself: driven on into it they dragged and the tool pivoted), for comparison
FLOORS = {"fingers": None, "tcp-25mm": _tcp_floor, "fingers-0mm": _table_top_floor}


def condition(driver: str, floor: str = "fingers", least_step: str = "none") -> str:
    """The name a closed loop's results are kept under: the driver, and the floor and least step
    where not the defaults."""
    return driver + ("" if floor == "fingers" else f"+{floor}") + ("" if least_step == "none" else "+least-step")


def least_step_norm(folder: Path, least_step: str) -> float | None:
    """``EpisodeSpec.min_step_norm`` for ``--least-step``: None, or the policy's training data's
    median normalised step ("median")."""
    if least_step == "none":
        return None
    return float(json.loads((folder / "normalisation.json").read_text())["median_step_norm"])


def episodes_dir(folder: Path, driver: str, split: str = "heldout") -> Path:
    """Where an arm's closed-loop results on ``driver`` are cached (``split`` "train": the
    validation rollouts that choose a checkpoint, in training rooms on seeds no demo used)."""
    name = "closed_loop" if driver == "sim" else f"closed_loop-{driver}"
    return folder / (name if split == "heldout" else f"{name}-{split}")


def episode_results(folder: Path, driver: str) -> list[dict]:
    """An arm's held-out closed-loop episodes under ``driver`` (a condition), in seed order."""
    return [json.loads(p.read_text()) for p in sorted(episodes_dir(folder, driver).glob("*.json"))]


def stage_closed_loop(
    task: str,
    folder: Path,
    n: int,
    max_steps: int,
    size: tuple[int, int],
    driver: str = "sim",
    split: str = "heldout",
    step_length_m: float | None = None,
    look: str = "studio",
    floor: str = "fingers",
    least_step: str = "none",
) -> list[dict]:
    """``n`` closed-loop episodes of the policy in ``folder`` (cached per seed), each through the
    robot controller service as a deployment runs it: ``demoat robot serve`` in its own process
    (``robot.local_service``) with the ``driver`` robot, the checkpoint folder as the policy, an
    episode started and polled with the deployment job's client (``server.robot_client``), its
    record fetched over the service's API. ``step_length_m``: the metres one normalised unit
    moves (None: the policy's own, from its snapshot's metric scale). ``floor``: the workspace's
    floor (``FLOORS``); ``least_step`` "median": predicted translations shorter than the training
    data's median step lengthened to it (``EpisodeSpec.min_step_norm``). Results under another floor
    or least step than the defaults are kept apart."""
    import secrets
    import tempfile

    from tqdm import tqdm

    from robot.local_service import local_service
    from robot.recording import FILES, VIDEO
    from server.robot_client import RobotClient, RobotRefused

    seeds = seed_list(split, n)
    label = condition(driver, floor, least_step)
    least = least_step_norm(folder, least_step)
    cache = {seed: episodes_dir(folder, label, split) / f"{seed}.json" for seed in seeds}
    records = episodes_dir(folder, label, split).parent / ("episodes" if label == "sim" else f"episodes-{label}")
    todo = [seed for seed in seeds if not cache[seed].exists()]
    if todo:
        token = secrets.token_urlsafe(16)
        robot = {"task": task, "width": size[0], "height": size[1], "look": look}
        if FLOORS[floor] is not None:
            robot["safety"] = FLOORS[floor]()
        with (
            tempfile.TemporaryDirectory(prefix="study-robot-") as tmp,
            local_service(Path(tmp), token, robot, driver) as url,
        ):
            client = RobotClient(url, token, timeout_s=30.0)
            for seed in tqdm(todo, desc=f"closed loop {folder.name}", unit="episode"):
                video = seeds.index(seed) < VIDEOS_PER_ARM and split == "heldout"  # examples for the report
                try:
                    client.reset("study")  # a stopped episode (stuck, refused) leaves the robot to be reset and armed
                except RobotRefused:
                    pass
                client.arm("study")
                request = {
                    "policy": policy_source(folder),
                    "task": task,
                    "seed": seed,
                    "split": split,
                    "max_steps": max_steps,
                    "rate_hz": 10,
                    "step_length_m": step_length_m,
                    "min_step_norm": least,
                    "record_video": video,
                }
                view = client.run_episode(request, poll_s=0.2)
                r = view.get("result") or {}
                record = records / (str(seed) if split == "heldout" else f"{split}-{seed}")
                record.mkdir(parents=True, exist_ok=True)
                for name in FILES:
                    if name != VIDEO or video:
                        (record / name).write_bytes(client.episode_file(view["id"], name))
                cache[seed].parent.mkdir(parents=True, exist_ok=True)
                cache[seed].write_text(
                    json.dumps(
                        {
                            "seed": seed,
                            "outcome": r.get("outcome") or view.get("state"),
                            "success": bool(r.get("success")),
                            "steps": int(r.get("steps") or 0),
                            "max_steps": max_steps,
                            **(r.get("milestones") or {}),
                        }
                    )
                )
    return [json.loads(cache[seed].read_text()) for seed in seeds]


# the share of an episode's steps the policy drives before the demonstrator takes over is drawn from
# the seed: at least TAKEOVER_FIRST steps, at most TAKEOVER_LAST of the closed loop's length
TAKEOVER_FIRST, TAKEOVER_LAST = 5, 0.8


def takeover_step(seed: int, max_steps: int) -> int:
    """After how many of the policy's steps the demonstrator of ``seed`` takes over."""
    return int(np.random.default_rng([seed, 17]).integers(TAKEOVER_FIRST, int(TAKEOVER_LAST * max_steps) + 1))


# takeovers "reached": the demonstrator takes over up to TAKEOVER_DELAY steps (drawn from the seed)
# after the policy met the task's milestone, or at TAKEOVER_LAST of the closed loop if it has not;
# "near": the same from the first step the tool was at the object (sim.takeover.tool_at_object),
# where stack's grasp is decided, whether or not the fingers then closed on it; push's "lifted":
# up to LIFT_DELAY steps after the tool, having reached the object, first rose LIFT_OFF_M above the
# lowest it had been since (the short pushes' failure: the tool leaves the object mid-push and never
# comes back down behind it), or at TAKEOVER_LAST of the closed loop if it never did
TAKEOVER_DELAY = 30
LIFT_OFF_M, LIFT_DELAY = 0.02, 3
TAKEOVER_WHEN = ("step", "reached", "near", "pressing", "lifted")


def takeover_rounds(task: str, name: str) -> list[tuple[str, str]]:
    """The arms whose policies drove a DAgger arm's corrections, with when the demonstrator took
    over, the first round first: the arm's ``takeover_of`` and, where that arm was itself trained
    on corrections, its rounds before it (DAgger aggregates every round's corrections)."""
    rounds, arm = [], arms(task)[name]
    while arm.get("takeover_of"):
        rounds.insert(0, (arm["takeover_of"], arm.get("takeover_when", "step")))
        arm = arms(task)[arm["takeover_of"]]
    return rounds


def takeover_folder_name(base: str, when: str) -> str:
    """The folder of the corrections taken over from the policy of arm ``base``."""
    return f"takeover-{base}" if when == "step" else f"takeover-{when}-{base}"


def takeover_scenes(arm: dict, demos: int) -> int:
    """How many training scenes DAgger ``arm`` takes over in: its ``takeover_scenes``, else all ``demos``."""
    return arm.get("takeover_scenes", demos)


def takeover_snapshot_tag(task: str, name: str, demos: int) -> str:
    """The snapshot name's suffix of DAgger arm ``name`` trained beside ``demos`` demonstrations:
    one snapshot per policy that drove the last round, and per count of scenes taken over where
    the arm's ``takeover_scenes`` takes fewer than ``demos`` (their corrections' folder is shared)."""
    tag = takeover_folder_name(*takeover_rounds(task, name)[-1])
    scenes = takeover_scenes(arms(task)[name], demos)
    return tag if scenes == demos else f"{tag}-{scenes}-scenes"


def takeover_after_milestone(robot, task: str, seed: int, max_steps: int, stop, when: str = "reached"):
    """``run_episode``'s ``on_step`` for takeovers "reached", "near", "pressing" and "lifted": sets
    ``stop`` once the policy has met ``task``'s milestone (push: reached the object; stack: grasped
    it), or with ``when`` "near" once the tool was at the object (``sim.takeover.tool_at_object``),
    or with "pressing" once the tool was driven into the table (``sim.takeover.presses_table``, read
    from the step's record), and then driven ``TAKEOVER_DELAY``-at-most more steps; with "lifted"
    (push only) once the tool, after reaching the object, rose ``LIFT_OFF_M`` above the lowest its
    centre point had been since, and ``LIFT_DELAY``-at-most more steps; or after
    ``TAKEOVER_LAST · max_steps`` steps without it. The milestones are judged from privileged state
    by a tracker of its own (the episode's is not shared), first read after the policy's first step."""
    from sim.demonstrators import Milestones
    from sim.takeover import presses_table, tool_at_object

    if when not in TAKEOVER_WHEN[1:]:  # every trigger but a fixed step
        raise ValueError(f"when must be reached, near, pressing or lifted, not {when!r}")
    if when == "lifted" and task != "push":
        raise ValueError('the takeover "lifted" is push\'s: a stack tool lifts the object it holds')
    tracker = Milestones(task) if when in ("reached", "lifted") else None
    most = LIFT_DELAY if when == "lifted" else TAKEOVER_DELAY
    delay = int(np.random.default_rng([seed, 18]).integers(0, most + 1))
    deadline = [int(TAKEOVER_LAST * max_steps)]
    lowest = [float("inf")]  # "lifted": the tool centre point's lowest height since it reached the object

    def met(world) -> bool:
        if tracker is None:
            return tool_at_object(world, task)
        tracker.update(world)
        if tracker.first_step is None or when == "reached":
            return tracker.first_step is not None
        z = float(world.tcp()[2])
        lowest[0] = min(lowest[0], z)
        return z >= lowest[0] + LIFT_OFF_M

    def came(record: dict) -> bool:
        if when == "pressing":  # read from the step's record, not the world
            return presses_table(record)
        return robot.on_sim_thread(lambda: met(robot.env.world))

    def on_step(record: dict) -> None:
        if came(record):
            deadline[0] = min(deadline[0], record["step"] + 1 + delay)
        if record["step"] + 1 >= deadline[0]:
            stop.set()

    return on_step


def stage_takeover(
    task: str,
    base: Path,
    n: int,
    out: Path,
    size: tuple[int, int],
    max_steps: int,
    look: str = "studio",
    least_step: str = "none",
    step_length_m: float | None = None,
    shard: tuple[int, int] = (0, 1),
    when: str = "step",
    approach: str = "above",
    stroke: str = "legs",
) -> list[Path]:
    """DAgger's states (``sim.takeover``), cached: in each of the first ``n`` training scenes the
    policy in ``base`` drives the sim robot — in this process, through the safety layer and the
    control loop the closed loop uses (``robot.control.run_episode``), with its step length and
    least step — for :func:`takeover_step` steps (``when`` "step") or until a few steps after it
    met the task's milestone, came to the object, pressed the table or lifted off the object (``when``
    "reached", "near", "pressing" or "lifted": :func:`takeover_after_milestone`; folder
    ``takeover-<when>-<base>``), and then the scene's demonstrator takes over from wherever the
    tool is and its correction is recorded as a demonstration (stack's grasps
    approached as ``approach`` says and push's stroke as ``stroke``, the way the base arm's
    demonstrations were). Scenes the policy
    finished on its own before then, and corrections that failed, are left out (``skipped.json``
    says why). ``shard`` as :func:`stage_record`'s."""
    import tempfile
    import threading
    from functools import partial

    from tqdm import tqdm

    from robot.control import EpisodeSpec, run_episode
    from robot.drivers.sim import SimConfig, SimRobot
    from sim.record import MAX_SECONDS, EpisodeConfig
    from sim.takeover import record_takeover, scene_state, why_correction_failed

    if when not in TAKEOVER_WHEN:
        raise ValueError(f"takeover_when must be one of {', '.join(TAKEOVER_WHEN)}, not {when!r}")
    where = out / "episodes" / takeover_folder_name(base.name, when)
    folders = []
    policy, least, robot = None, least_step_norm(base, least_step), None
    try:
        for i in tqdm(range(n), desc=f"takeover {base.name}", unit="demo"):
            seed = RECORD_SEED["train"] + i
            folder = where / f"{task}_{seed:06d}"
            skipped = folder / "skipped.json"
            if not (folder / "meta.json").exists() and not skipped.exists():
                if i % shard[1] != shard[0]:
                    continue  # another process's, not recorded yet
                if robot is None:
                    policy = load_arm_policy(base)
                    robot = SimRobot(SimConfig(task=task, width=size[0], height=size[1], look=look))
                    robot.connect()
                robot.reset_fault("study")
                robot.arm("study")
                stop, on_step = threading.Event(), None
                steps = takeover_step(seed, max_steps) if when == "step" else max_steps
                if when != "step":
                    on_step = takeover_after_milestone(robot, task, seed, max_steps, stop, when)
                spec = EpisodeSpec(
                    task=task,
                    seed=seed,
                    split="train",
                    max_steps=steps,
                    step_length_m=step_length_m,
                    min_step_norm=least,
                    record_video=False,
                )
                with tempfile.TemporaryDirectory(prefix="takeover-") as tmp:
                    result = run_episode(robot, policy, spec, tmp, stop=stop, on_step=on_step)
                if result.success:
                    folder.mkdir(parents=True, exist_ok=True)
                    skipped.write_text(json.dumps({"why": "the policy succeeded", "steps": result.steps}))
                    continue
                cfg = EpisodeConfig(
                    task=task,
                    seed=seed,
                    split="train",
                    width=size[0],
                    height=size[1],
                    look=look,
                    approach=approach,
                    stroke=stroke,
                )
                at_takeover = robot.on_sim_thread(partial(scene_state, robot.env.world))
                recorded_ = robot.on_sim_thread(
                    partial(record_takeover, robot.env.world, cfg, folder, after_steps=result.steps, by=base.name)
                )
                if not recorded_.success:
                    at_end = robot.on_sim_thread(partial(scene_state, robot.env.world))
                    timed_out = recorded_.frames >= int(MAX_SECONDS * cfg.fps)
                    why = {"why": "the correction failed", "steps": result.steps, "frames": recorded_.frames}
                    why["cause"] = why_correction_failed(task, at_takeover, at_end, timed_out)
                    skipped.write_text(json.dumps({**why, "at_takeover": at_takeover, "at_end": at_end}))
            if (folder / "meta.json").exists() and not skipped.exists():
                folders.append(folder)
    finally:
        if robot is not None:
            robot.disconnect()
    causes = correction_causes(where)
    if causes:
        listed = "; ".join(f"{c}: {k}" for c, k in causes.items())
        print(f"{where.name}: {sum(causes.values())} corrections failed ({listed})")
    by_state = corrections_by_state(where, task)
    if by_state:
        print("| what the demonstrator found | recorded | failed |\n| --- | --- | --- |")
        for state, (ok, failed) in by_state.items():
            print(f"| {state} | {ok} | {failed} |")
    return folders


def corrections_by_state(where: Path, task: str) -> dict[str, tuple[int, int]]:
    """Per state the demonstrator found at the takeover (``sim.takeover.takeover_state``, from the
    meta's ``at_start``): corrections recorded, corrections failed. Scenes the policy finished, and
    those cached before ``at_start`` was kept, are not counted."""
    from sim.takeover import takeover_state

    counts: dict[str, list[int]] = {}
    for meta_path in sorted(where.glob("*/meta.json")):
        at_start = json.loads(meta_path.read_text()).get("takeover", {}).get("at_start")
        if at_start is None:
            continue
        skipped = meta_path.parent / "skipped.json"
        failed = skipped.exists() and json.loads(skipped.read_text()).get("why") == "the correction failed"
        counts.setdefault(takeover_state(task, at_start), [0, 0])[int(failed)] += 1
    return {k: (v[0], v[1]) for k, v in sorted(counts.items(), key=lambda kv: -sum(kv[1]))}


def correction_causes(where: Path) -> dict[str, int]:
    """How the failed corrections in a takeover folder failed (``skipped.json``'s cause, from
    ``sim.takeover.why_correction_failed``; "not recorded" for those cached before it was kept),
    most frequent first."""
    from collections import Counter

    causes = Counter()
    for skipped in sorted(where.glob("*/skipped.json")):
        why = json.loads(skipped.read_text())
        if why.get("why") == "the correction failed":
            causes[why.get("cause", "not recorded")] += 1
    return dict(causes.most_common())


def stage_select(
    task: str, folder: Path, n: int, max_steps: int, size: tuple[int, int], driver: str = "sim", look: str = "studio"
) -> list[dict]:
    """Issue 15 part 4: the checkpoint the validation loss picks against the one a short rollout
    picks. Candidates: the kept checkpoints (``keep_every``: ``checkpoints/step-N``) and the final one;
    each runs ``n`` episodes in training rooms on seeds no demonstration used (``seed_list("train")``),
    never the test seeds. Returns a row per candidate, with its held-out success when measured."""
    curves = json.loads((folder / "curves.json").read_text())
    val = {int(step): loss for step, loss in curves.get("val", [])}
    rows = []
    for candidate in [*sorted((folder / "checkpoints").glob("step-*")), folder]:
        config = json.loads((candidate / "config.json").read_text())
        step = int(config["training"].get("trained_steps", config["training"]["steps"]))
        rollouts = stage_closed_loop(task, candidate, n, max_steps, size, driver, split="train", look=look)
        heldout = episode_results(candidate, driver)
        rows.append(
            {
                "checkpoint": str(candidate.relative_to(folder)) if candidate != folder else "final",
                "step": step,
                "val_loss": val.get(step),
                "rollout_success": sum(e["success"] for e in rollouts),
                "rollout_partial": sum(bool(e.get("reached", e.get("grasped"))) for e in rollouts),
                "rollouts": len(rollouts),
                "heldout_success": sum(e["success"] for e in heldout) if heldout else None,
                "heldout_episodes": len(heldout),
            }
        )
    by_val = min((r for r in rows if r["val_loss"] is not None), key=lambda r: r["val_loss"], default=None)
    by_rollout = max(rows, key=lambda r: (r["rollout_success"], r["rollout_partial"], r["step"]))
    print(f"\n### {task}, {folder.name}: choosing a checkpoint\n")
    print("| checkpoint | step | validation loss | rollout success (train rooms) | held-out success | chosen by |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in rows:
        chosen = [w for w, pick in (("validation loss", by_val), ("rollout", by_rollout)) if pick is r]
        loss = f"{r['val_loss']:.4f}" if r["val_loss"] is not None else "—"
        held = rate(r["heldout_success"], r["heldout_episodes"]) if r["heldout_episodes"] else "—"
        print(
            f"| {r['checkpoint']} | {r['step']} | {loss} | {r['rollout_success']}/{r['rollouts']} "
            f"({r['rollout_partial']} partial) | {held} | {', '.join(chosen) or ''} |"
        )
    return rows


def rate(k: int, n: int) -> str:
    if not n:
        return "—"
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} = {100 * k / n:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]"


@functools.cache
def moved_kind(task: str, seed: int, look: str = "studio", split: str = "heldout") -> str:
    """The kind of object the task moves in episode ``seed`` (push: the pushed one; stack: the small
    one), as ``sim.env.GrabberEnv.reset`` draws the scene: held-out kinds are where a policy
    generalises. Cached: every arm of a report runs the same seed list."""
    from sim.record import random_streams
    from sim.tasks import MOVED_OBJECT, task_scene

    return task_scene(random_streams(seed)["scene"], task, split, look=look).objects[MOVED_OBJECT[task]].kind


def success_by_kind(task: str, episodes: list[dict], look: str = "studio") -> dict[str, tuple[int, int]]:
    """Successes and episodes per moved object's kind (:func:`moved_kind`), kinds in name order."""
    counts: dict[str, list[int]] = {}
    for e in episodes:
        k = counts.setdefault(moved_kind(task, e["seed"], look), [0, 0])
        k[0] += bool(e["success"])
        k[1] += 1
    return {kind: (k[0], k[1]) for kind, k in sorted(counts.items())}


SHORT_OR_OFF = FAILURE_MODES["push"][3]  # core.evaluation's "pushed it short of the target or off line"


def line_misses(episodes: list[dict]) -> dict | None:
    """Push's episodes that failed :data:`SHORT_OR_OFF`, split by where the object ended against the
    line from where it stood to the target (``sim.demonstrators.Milestones``' ``along_line_m`` and
    ``across_line_m``): *off line* — further than the target's radius off the line, so no push along
    it could have ended in the circle; *short* — near enough the line but not yet at the circle;
    *past* — pushed beyond it. With the medians of the line still ahead of the object and of its
    distance off the line (metres). None where no such episode records them (older records)."""
    from sim.scene import TARGET_RADIUS

    misses = [
        e
        for e in episodes
        if "along_line_m" in e and failure_mode("push", e["success"], e, e.get("max_steps", 150)) == SHORT_OR_OFF
    ]
    if not misses:
        return None
    out = {"off line": 0, "short": 0, "past": 0}
    ahead, off = [], []
    for e in misses:
        left, across = e["start_to_target_m"] - e["along_line_m"], abs(e["across_line_m"])
        ahead.append(left)
        off.append(across)
        if across > TARGET_RADIUS:
            out["off line"] += 1
        else:
            out["short" if left > 0 else "past"] += 1
    return {
        **out,
        "episodes": len(misses),
        "median_ahead_m": float(np.median(ahead)),
        "median_off_m": float(np.median(off)),
    }


def jaws_left(episodes: list[dict]) -> dict | None:
    """Push's episodes that reached the object, by outcome (failed, succeeded): how many let it
    leave the jaws beside them, under the fingers, or never (``sim.demonstrators.Milestones``'
    ``left_jaws``). None where no episode records it (older records).

    >>> jaws_left([{"success": False, "reached": True, "left_jaws": "beside"},
    ...            {"success": True, "reached": True, "left_jaws": None}, {"success": False, "reached": False}])
    {'failed': {'beside': 1, 'under': 0, 'never': 0}, 'succeeded': {'beside': 0, 'under': 0, 'never': 1}}
    """
    told = [e for e in episodes if e.get("reached") and "left_jaws" in e]
    if not told:
        return None
    out = {}
    for outcome, ok in (("failed", False), ("succeeded", True)):
        left = [e["left_jaws"] for e in told if e["success"] is ok]
        out[outcome] = {"beside": left.count("beside"), "under": left.count("under"), "never": left.count(None)}
    return out


def report(out: Path, task: str, driver: str = "sim") -> None:
    """The paper's table for ``task``: partial and full success (Wilson 95 %) beside offline BC-MSE."""
    partial = MILESTONE[task]
    rows, failures, by_kind, lines, jaws = [], [], {}, {}, {}
    for name in arms(task):
        folder = arm_dir(out, task, name)
        offline = json.loads((folder / "offline.json").read_text()) if (folder / "offline.json").exists() else None
        episodes = episode_results(folder, driver)
        if offline is None and not episodes:
            continue
        k = sum(e["success"] for e in episodes)
        with_partial = [e for e in episodes if partial in e]
        reached = sum(e[partial] for e in with_partial)
        outcomes = {}
        for e in episodes:
            outcomes[e["outcome"]] = outcomes.get(e["outcome"], 0) + 1
        fit = folder / "offline-train.json"
        train_dir = json.loads(fit.read_text())["direction_error_deg"]["value"] if fit.exists() else None
        test_dir = offline["direction_error_deg"]["value"] if offline else None
        direction = f"{train_dir:.0f} / {test_dir:.0f}" if train_dir is not None and test_dir is not None else "—"
        bc = f"{offline['bc_mse']['value']:.4f}" if offline else "—"
        f1 = offline.get("gripper_f1") if offline else None
        grip = f"{f1['value']:.3f} [{f1['ci95'][0]:.3f}, {f1['ci95'][1]:.3f}]" if f1 else "—"
        if offline and offline.get("gripper_f1_one_step"):
            grip += f" / {offline['gripper_f1_one_step']['value']:.3f}"
        ratio = f"{offline['random_over_model_bc_mse']:.1f}×" if offline else "—"
        speed = f"{offline['speed_ratio']['value']:.2f}" if offline and "speed_ratio" in offline else "—"
        timing = folder / "seconds.json"
        seconds = json.loads(timing.read_text()).get("train_s") if timing.exists() else None
        ends = ", ".join(f"{o} {c}" for o, c in sorted(outcomes.items()))
        modes = [failure_mode(task, e["success"], e, e.get("max_steps", 150)) for e in episodes]
        if episodes:
            by_kind[name] = success_by_kind(task, episodes, arms(task)[name].get("look", "studio"))
            if task == "push" and (split := line_misses(episodes)):
                lines[name] = split
            if task == "push" and (left := jaws_left(episodes)):
                jaws[name] = left
            failures.append(
                f"| {name} | " + " | ".join(str(modes.count(m)) for m in (*FAILURE_MODES[task], "success")) + " |"
            )
        rows.append(
            f"| {name} | {bc} | {ratio} | {direction} | {speed} | {grip} | {rate(reached, len(with_partial))} "
            f"| {rate(k, len(episodes))} "
            f"| {ends} | "
            f"{seconds if seconds is not None else '—'} |"
        )
    print(f"\n### {task} on `{driver}`: success on held-out rooms and objects (Wilson 95 %), offline BC-MSE\n")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}\n")
    print(
        "| arm | BC-MSE (test) | random / policy | direction ° train / test | speed ratio (test) "
        f"| gripper F1 (test) / one step | {partial} | success | episode ends | train s |\n"
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    )
    print("\n".join(rows))
    print(f"\n### {task} on `{driver}`: how the episodes failed (core.evaluation.failure_mode)\n")
    print("| arm | " + " | ".join((*FAILURE_MODES[task], "success")) + " |")
    print("| --- |" + " --- |" * (len(FAILURE_MODES[task]) + 1))
    print("\n".join(failures))
    kinds = sorted({k for counts in by_kind.values() for k in counts})
    if kinds:
        print(f"\n### {task} on `{driver}`: success by the held-out kind of the object moved\n")
        print("| arm | " + " | ".join(kinds) + " |\n| --- |" + " --- |" * len(kinds))
        for name, counts in by_kind.items():
            cells = (f"{counts[k][0]}/{counts[k][1]}" if k in counts else "—" for k in kinds)
            print(f"| {name} | " + " | ".join(cells) + " |")
    if lines:
        print(f"\n### {task} on `{driver}`: {SHORT_OR_OFF}, against the line from the object's start to the target\n")
        print(
            "| arm | episodes | off line (over the target's radius) | short | past the target "
            "| median line ahead cm | median off the line cm |\n| --- | --- | --- | --- | --- | --- | --- |"
        )
        for name, m in lines.items():
            print(
                f"| {name} | {m['episodes']} | {m['off line']} | {m['short']} | {m['past']} "
                f"| {100 * m['median_ahead_m']:.1f} | {100 * m['median_off_m']:.1f} |"
            )
    if jaws:
        print(f"\n### {task} on `{driver}`: where the object left the jaws after the tool reached it\n")
        print("| arm | reached, failed: beside / under / never | reached, succeeded: the same |")
        print("| --- | --- | --- |")
        for name, m in jaws.items():
            cells = (" / ".join(str(m[o][k]) for k in ("beside", "under", "never")) for o in ("failed", "succeeded"))
            print(f"| {name} | " + " | ".join(cells) + " |")
    pipeline_report(out, task)


def pipeline_report(out: Path, task: str) -> None:
    """What the pipeline and the review did to the demonstrations (``stage_pipeline_snapshots``), each look."""
    for look in LOOKS:
        path = pipeline_summary(out, task, look)
        if path.exists():
            pipeline_look_report(json.loads(path.read_text()), task, look)


def pipeline_look_report(p: dict, task: str, look: str) -> None:
    mapper = p.get("mapper", "incremental")
    print(f"\n### {task}, {look} rooms ({mapper} mapper): the pipeline's labels and the review\n")
    print(
        f"{p['demos']} demos through the pipeline ({p['aberrant']} aberrant); the review kept {p['kept']}: "
        f"{len(p['slipped'])} aberrant slipped through ({', '.join(p['slipped']) or 'none'}), "
        f"{len(p['lost'])} good ones lost ({', '.join(p['lost']) or 'none'})\n"
    )
    print("| snapshot | BC-MSE of the labels against the truth | direction error ° | rotation error ° | gripper F1 |")
    print("| --- | --- | --- | --- | --- |")

    def cell(m: dict, k: str, f: str) -> str:
        return f"{m[k]['value']:{f}} [{m[k]['ci95'][0]:{f}}, {m[k]['ci95'][1]:{f}}]"

    for name, key in (("reviewed", "labels"), ("unreviewed", "labels_unreviewed")):
        m = p[key]
        print(
            f"| {name} | {cell(m, 'bc_mse', '.5f')} | {cell(m, 'direction_error_deg', '.1f')} "
            f"| {cell(m, 'rotation_error_deg', '.2f')} | {cell(m, 'gripper_f1', '.3f')} |"
        )
    secs = [sum(v.values()) for v in p["seconds"].values() if v]
    if secs:
        print(f"\npipeline seconds per demo: median {np.median(secs):.1f}, total {sum(secs):.0f}")
    if p.get("per_demo"):
        print("\n" + "\n".join(review_group_table(p)))


WRONG_LABELS = 5.0  # a demo's labels are "wrong" at this many times the kept demos' median BC-MSE


def review_group_table(p: dict) -> list[str]:
    """Each of the review's groups (the good demos kept and lost, the aberrant ones caught and
    slipped through) with its labels' BC-MSE and direction error against the truth, per demo: were
    the discarded good demos' labels wrong?"""
    per, groups = p["per_demo"], review_groups(p)
    kept = [per[n]["bc_mse"] for n in groups["kept"] if n in per]
    bar = WRONG_LABELS * float(np.median(kept)) if kept else float("inf")
    lines = [
        "| review group | demos | with labels | median BC-MSE | median direction ° "
        f"| BC-MSE > {WRONG_LABELS:g}× the kept median |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for group, names in groups.items():
        scored = [per[n] for n in names if n in per]
        bc = [d["bc_mse"] for d in scored]
        dirs = [d["direction_error_deg"] for d in scored if d["direction_error_deg"] is not None]
        lines.append(
            f"| {group} | {len(names)} | {len(scored)} | {np.median(bc) if bc else float('nan'):.5f} "
            f"| {np.median(dirs) if dirs else float('nan'):.1f} | {sum(b > bar for b in bc)} |"
        )
    return lines


def plot_pipeline_labels(out: Path, task: str, path: Path) -> Path | None:
    """Each demo's pipeline labels against the truth (BC-MSE, log scale, and direction error), by
    what the review did with it, one row per look that went through the pipeline."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = [(look, pipeline_summary(out, task, look)) for look in LOOKS]
    summaries = [(look, json.loads(path.read_text())) for look, path in paths if path.exists()]
    summaries = [(look, p) for look, p in summaries if p.get("per_demo")]
    if not summaries:
        return None
    colours = {"kept": "tab:green", "lost": "tab:orange", "caught": "tab:grey", "slipped": "tab:red"}
    fig, axes = plt.subplots(len(summaries), 2, figsize=(11, 3.6 * len(summaries)), squeeze=False)
    for (look, p), (ax_bc, ax_dir) in zip(summaries, axes, strict=True):
        per = p["per_demo"]
        for group, names in review_groups(p).items():
            scored = [per[n] for n in names if n in per]
            if not scored:
                continue
            bc = np.maximum([d["bc_mse"] for d in scored], 1e-7)
            dirs = [d["direction_error_deg"] for d in scored if d["direction_error_deg"] is not None]
            label = f"{group} ({len(scored)})"
            ax_bc.hist(bc, bins=np.logspace(-7, 0, 36), color=colours[group], alpha=0.6, label=label)
            ax_dir.hist(dirs, bins=np.linspace(0, 90, 37), color=colours[group], alpha=0.6, label=label)
        ax_bc.set_xscale("log")
        ax_bc.set_xlabel("the demo's labels: BC-MSE against the simulator's")
        ax_dir.set_xlabel("the demo's labels: mean direction error (°)")
        for ax in (ax_bc, ax_dir):
            ax.set_ylabel("demos")
            ax.set_title(f"{task}, {look} rooms ({p.get('mapper', 'incremental')} mapper)", fontsize=9)
            ax.legend(fontsize=8)
    fig.suptitle("the pipeline's labels per demo, by the review: good demos kept / lost, aberrant caught / slipped")
    return save_figure(fig, path)


def save_figure(fig, path: Path) -> Path:
    """Lay out, write (as PNG at 90 dpi, its folder made) and close a report's figure."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_report(out: Path, task: str, driver: str, path: Path, paths_per_arm: int = 12) -> Path | None:
    """A picture of the study: success and the partial success per arm (Wilson 95 %), and, seen from
    above, the tool's path in each arm's first episodes with the object's start and the goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from core.trajectory import read_tum
    from sim.env import random_streams
    from sim.scene import TARGET_RADIUS
    from sim.tasks import MOVED_OBJECT, task_scene
    from sim.tool import TCP

    partial = MILESTONE[task]
    done = []
    for name in arms(task):
        eps = episode_results(arm_dir(out, task, name), driver)
        if eps:
            done.append((name, eps))
    if not done:
        return None
    cols = min(1 + len(done), 5)  # a grid of at most five panels a row: many arms stay readable
    rows = -(-(1 + len(done)) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.2 * rows), squeeze=False)
    axes = axes.ravel()
    for unused in axes[1 + len(done) :]:
        unused.set_visible(False)
    ax = axes[0]
    for i, (_name, eps) in enumerate(done):
        for j, (key, colour) in enumerate(((partial, "tab:orange"), ("success", "tab:green"))):
            k = sum(bool(e.get(key)) for e in eps)
            lo, hi = wilson_interval(k, len(eps))
            x = i + (j - 0.5) * 0.35
            ax.bar(x, 100 * k / len(eps), 0.35, color=colour, label=key if i == 0 else None)
            ax.errorbar(
                x, 100 * k / len(eps), yerr=[[100 * (k / len(eps) - lo)], [100 * (hi - k / len(eps))]], color="k"
            )
    ax.set_xticks(range(len(done)), [n for n, _ in done], rotation=20, fontsize=8)
    ax.set_ylabel("% of held-out episodes (Wilson 95 %)")
    ax.set_ylim(0, 100)
    ax.set_title(f"{task} on {driver}")
    ax.legend(fontsize=8)
    for ax, (name, eps) in zip(axes[1 : 1 + len(done)], done, strict=True):
        for e in eps[:paths_per_arm]:
            folder = (
                arm_dir(out, task, name) / ("episodes" if driver == "sim" else f"episodes-{driver}") / str(e["seed"])
            )
            if not (folder / "trajectory.txt").exists():
                continue
            traj = read_tum(folder / "trajectory.txt")
            tcp = traj.c + np.einsum("nij,j->ni", traj.R, TCP)
            colour = "tab:green" if e["success"] else ("tab:orange" if e.get(partial) else "tab:red")
            ax.plot(tcp[:, 0], tcp[:, 1], color=colour, lw=1)
            spec = task_scene(random_streams(e["seed"])["scene"], task, "heldout")
            moved = spec.objects[MOVED_OBJECT[task]].xy
            ax.plot(*moved, "s", color=colour, ms=5)
            goal = spec.target if task == "push" else spec.objects[0].xy
            ax.add_patch(plt.Circle(goal, TARGET_RADIUS, fill=False, color=colour, lw=0.8, ls="--"))
        ax.set_aspect("equal")
        ax.set_title(f"{name}: tool path, first {min(paths_per_arm, len(eps))}", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.suptitle("green: success · orange: " + partial + " only · red: neither · square: object · dashed: goal")
    return save_figure(fig, path)


def plot_average_curves(out: Path, task: str, path: Path) -> Path | None:
    """Validation loss of the last step's weights and of their moving average (``ema``) over the
    steps, for each trained arm that kept one."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = []
    for name in arms(task):
        curves_file = arm_dir(out, task, name) / "curves.json"
        curves = json.loads(curves_file.read_text()) if curves_file.exists() else {}
        if curves.get("val_ema"):
            runs.append((name, curves))
    if not runs:
        return None
    fig, ax = plt.subplots(figsize=(7.2, 4.4))
    for c, (name, curves) in enumerate(runs):
        for key, style, what in (("val", "-", "weights"), ("val_ema", "--", "average")):
            steps, losses = zip(*curves[key], strict=True)
            ax.plot(steps, losses, style, color=f"C{c}", lw=1.2, label=f"{name}: {what}")
    ax.set_yscale("log")
    ax.set_xlabel("training step")
    ax.set_ylabel("validation loss (held-out demonstrations)")
    ax.set_title(f"{task}: the last step's weights against their moving average")
    ax.legend(fontsize=7)
    return save_figure(fig, path)


def plot_data_curve(out: Path, task: str, driver: str, path: Path) -> Path | None:
    """Success (and the partial success) against the number of training demonstrations, for each
    recipe whose arms share a ``curve`` (Wilson 95 %); arms at one size (other seeds) side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    partial = MILESTONE[task]
    curves: dict[str, list[tuple[int, list[dict]]]] = {}
    for name, arm in arms(task).items():
        folder = arm_dir(out, task, name)
        eps = episode_results(folder, driver)
        if "curve" not in arm or not eps or not (folder / "config.json").exists():
            continue
        demos = len(json.loads((folder / "config.json").read_text())["training"]["train_episodes"])
        curves.setdefault(arm["curve"], []).append((demos, eps))
    if not curves:
        return None
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for c, (curve, points) in enumerate(sorted(curves.items())):
        for key, style in ((partial, "--"), ("success", "-")):
            xs, ys, lo, hi = [], [], [], []
            for demos, eps in sorted(points, key=lambda p: p[0]):
                k = sum(bool(e.get(key)) for e in eps)
                low, high = wilson_interval(k, len(eps))
                xs.append(demos)
                ys.append(100 * k / len(eps))
                lo.append(ys[-1] - 100 * low)
                hi.append(100 * high - ys[-1])
            ax.errorbar(
                xs, ys, yerr=[lo, hi], fmt="o" + style, color=f"C{c}", capsize=3, label=f"{curve}: {key}", alpha=0.85
            )
    ax.set_xscale("log")
    ax.set_xlabel("training demonstrations")
    ax.set_ylabel("% of held-out episodes (Wilson 95 %)")
    ax.set_ylim(0, 100)
    ax.set_title(f"{task} on {driver}: success against the data")
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def recording(snapshot: str) -> tuple[str, float, dict]:
    """A ground-truth snapshot's recordings, ``ground_truth[-<look>][-slips][-<approach>][-<stroke>]``:
    their look, slips, and the demonstrator's style — stack's grasp approach
    (sim.demonstrators.APPROACHES) and push's stroke (STROKES) — as ``stage_record``'s keywords.

    >>> recording("ground_truth-home-glide")
    ('home', 0.0, {'approach': 'above', 'stroke': 'glide'})
    """
    from sim.demonstrators import APPROACHES, STROKES

    words = snapshot.removeprefix("ground_truth").removeprefix("-").split("-")
    look = "-".join(w for w in words if w != "slips" and w not in APPROACHES + STROKES) or "studio"
    style = {
        "approach": next((w for w in words if w in APPROACHES), "above"),
        "stroke": next((w for w in words if w in STROKES), "legs"),
    }
    return look, SLIPS if "slips" in words else 0.0, style


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", choices=["push", "stack"], required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--demos", type=int, default=300, help="training demonstrations (training rooms and objects)")
    ap.add_argument("--offline-heldout", type=int, default=30, help="held-out demonstrations for offline metrics")
    ap.add_argument("--episodes", type=int, default=50, help="closed-loop episodes per arm")
    ap.add_argument("--steps", type=int, default=3000, help="training steps per arm")
    ap.add_argument("--max-steps", type=int, default=150, help="control steps per closed-loop episode (10 Hz)")
    ap.add_argument("--arms", default="", help="comma-separated arm names (default: all)")
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--report", action="store_true", help="only print the tables of what is finished")
    ap.add_argument("--driver", default="sim", choices=["sim", "sim-xarm7"], help="the closed loop's robot")
    ap.add_argument(
        "--floor", default="fingers", choices=sorted(FLOORS), help="the closed loop's workspace floor (FLOORS)"
    )
    ap.add_argument(
        "--least-step",
        default="none",
        choices=["none", "median"],
        help="median: predicted steps shorter than the training data's median lengthened to it",
    )
    ap.add_argument(
        "--select",
        type=int,
        default=0,
        help="after training: N validation rollouts per kept checkpoint, against choosing by validation loss",
    )
    ap.add_argument("--record-only", action="store_true", help="record (and cache) the demonstrations, then stop")
    ap.add_argument(
        "--takeover-only",
        action="store_true",
        help="record (and cache) the chosen DAgger arms' corrections (this process's --shard), then stop",
    )
    ap.add_argument(
        "--pipeline-demos",
        type=int,
        default=0,
        help="the first N training demos through the pipeline (default: all of them, when a pipeline arm runs)",
    )
    ap.add_argument(
        "--aberrant", type=int, default=-1, help="aberrant demos beside them (default: 6 %% of the pipeline demos)"
    )
    ap.add_argument("--pipeline-only", action="store_true", help="run the pipeline and its snapshots, then stop")
    ap.add_argument(
        "--look-check", type=int, default=0, help="only: the first N demos of both looks through the pipeline, compared"
    )
    ap.add_argument("--mapper", default="incremental", choices=MAPPERS, help="the look check's COLMAP mapper")
    ap.add_argument(
        "--shard",
        type=shard_arg,
        default="0/1",
        help="i/n: this process records (--record-only) or runs through the pipeline every n-th demo from the i-th",
    )
    ap.add_argument(
        "--threads", type=int, default=0, help="torch threads for training (0: torch's default; 1 on a shared machine)"
    )
    args = ap.parse_args()
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    label = condition(args.driver, args.floor, args.least_step)
    if args.report:
        report(args.out, args.task, label)
        picture = plot_report(args.out, args.task, label, args.out / f"report-{args.task}-{label}.png")
        if picture:
            print(f"\npicture: {picture}")
        curve = plot_data_curve(args.out, args.task, label, args.out / f"report-{args.task}-{label}-data.png")
        if curve:
            print(f"success against the data: {curve}")
        labels = plot_pipeline_labels(args.out, args.task, args.out / f"report-{args.task}-pipeline-labels.png")
        if labels:
            print(f"the pipeline's labels per demo, by the review: {labels}")
        averages = plot_average_curves(args.out, args.task, args.out / f"report-{args.task}-average.png")
        if averages:
            print(f"validation loss of the weights and their average: {averages}")
        return
    size = tuple(int(v) for v in args.resolution.split("x"))
    if args.look_check:
        stage_look_check(args.task, args.out, size, args.look_check, args.mapper)
        return
    stamps: dict[str, float] = {}
    chosen = [a for a in args.arms.split(",") if a] or list(arms(args.task))
    for name in chosen:  # an arm made for a number of demonstrations runs on that many
        if arms(args.task)[name].get("demos", args.demos) != args.demos:
            raise SystemExit(f"{name} is trained on {arms(args.task)[name]['demos']} demos: run it with that --demos")
    wanted = {arms(args.task)[a].get("snapshot", "ground_truth") for a in chosen}
    # the studio rooms' demonstrations: every snapshot but the home one starts from them
    # the other looks' ground-truth snapshots: "ground_truth-<look>", with "-slips" for slipping demonstrators
    # and "-sighted" or "-low" for stack's grasps approached that way (sim.demonstrators.APPROACHES),
    # "-glide" for push's objects slid in one stroke (STROKES)
    elsewhere = {
        f"ground_truth-{look}{slips}{way}"
        for look in LOOKS
        if look != "studio"
        for slips in ("", "-slips")
        for way in ("", "-sighted", "-low", "-glide")
    }
    # the pipeline's snapshots in other looks: their labels come from that look's recordings
    # (--pipeline-demos alone: the studio's)
    piped = {pipeline_look(w) for w in wanted if w.startswith("pipeline")} or (
        {"studio"} if args.pipeline_demos else set()
    )
    elsewhere_piped = {w for w in wanted if w.startswith("pipeline") and pipeline_look(w) != "studio"}
    studio = wanted - elsewhere - elsewhere_piped or "studio" in piped
    wanted |= {truth_key(look) for look in piped if look != "studio"}  # the truth beside their labels
    shard = args.shard
    if args.record_only:  # what the chosen arms need, in every look they need, this process's share
        for key in sorted({k if k.startswith("ground_truth") else "ground_truth" for k in wanted - elsewhere_piped}):
            look, slips, style = recording(key)
            stage_record(args.task, args.offline_heldout, "heldout", args.out, size, look=look, shard=shard, **style)
            stage_record(args.task, args.demos, "train", args.out, size, slips=slips, look=look, shard=shard, **style)
        for look in sorted(piped):  # and the aberrant demonstrations the review must catch
            stage_aberrant(args.task, aberrant_count(args), args.out, size, look, shard)
        return
    t = time.perf_counter()
    train_eps = stage_record(args.task, args.demos, "train", args.out, size) if studio else []
    heldout_eps = stage_record(args.task, args.offline_heldout, "heldout", args.out, size) if studio else []
    stamps["record_s"] = time.perf_counter() - t
    t = time.perf_counter()
    snapshots = {"ground_truth": stage_snapshot(args.task, train_eps, heldout_eps, args.out)} if studio else {}
    stamps["snapshot_s"] = time.perf_counter() - t
    if "ground_truth-slips" in wanted:
        slipping = stage_record(args.task, args.demos, "train", args.out, size, slips=SLIPS)
        snapshots["ground_truth-slips"] = stage_snapshot(
            args.task, slipping, heldout_eps, args.out, "ground_truth-slips"
        )
    recordings = {"ground_truth": (train_eps, heldout_eps)}
    for key in sorted(wanted & elsewhere):  # the offline metrics meet the same look
        look, slips, style = recording(key)
        heldout = stage_record(args.task, args.offline_heldout, "heldout", args.out, size, look=look, **style)
        demos = stage_record(args.task, args.demos, "train", args.out, size, slips=slips, look=look, **style)
        recordings[key] = (demos, heldout)
        snapshots[key] = stage_snapshot(args.task, demos, heldout, args.out, key)
    for look in sorted(piped):
        t = time.perf_counter()
        demos, heldout = recordings[truth_key(look)]
        snapshots.update(stage_pipeline_snapshots(args, demos, heldout, size, look))
        stamps[f"{pipeline_key(look)}_s"] = time.perf_counter() - t
    if args.pipeline_only:
        return
    for name in chosen:
        arm = arms(args.task)[name]
        snapshot = snapshots[arm.get("snapshot", "ground_truth")]
        look = arm.get("look", "studio")
        if arm.get("retreat") == "unimitated":  # the same demonstrations, their retreat not imitated
            key = arm.get("snapshot", "ground_truth")
            snapshot = stage_snapshot(args.task, *recordings[key], args.out, key, retreat=False)
        if arm.get("takeover_of"):  # the base arm's demonstrations and the corrections from its policy's states
            key, t = arm.get("snapshot", "ground_truth"), time.perf_counter()
            length = metric_step(snapshots, snapshot, key)
            takeovers, rounds = [], takeover_rounds(args.task, name)
            scenes = takeover_scenes(arm, args.demos)  # the first this many training scenes
            for driver_arm, when in rounds:  # DAgger's rounds, the first first
                if not trained(args.out, args.task, driver_arm):
                    raise SystemExit(f"{name} needs {driver_arm} trained first: run that arm")
                base = arm_dir(args.out, args.task, driver_arm)
                takeovers += stage_takeover(
                    args.task,
                    base,
                    scenes,
                    args.out,
                    size,
                    args.max_steps,
                    look,
                    args.least_step,
                    length,
                    shard,
                    when,
                    **recording(key)[2],
                )
            stamps[f"{name}_takeover_s"] = time.perf_counter() - t
            if args.takeover_only:
                continue
            demos, heldout = recordings[key]
            tag = takeover_snapshot_tag(args.task, name, args.demos)
            snapshot = stage_snapshot(args.task, demos + takeovers, heldout, args.out, f"{key}-{tag}")
        elif args.takeover_only:
            continue
        t = time.perf_counter()
        kept, members = arm.get("kept_of"), arm.get("ensemble_of")
        if kept:
            folder = stage_kept(name, *kept, args.out, args.task)
        elif members:
            folder = stage_ensemble(name, members, args.out, args.task)
        else:
            recipe = training_recipe(arm)
            folder = stage_train(name, recipe, snapshot, args.out, args.steps, args.task, 1000 if args.select else 0)
        stage_test_crops(folder, arm.get("test_crops", 1))
        stage_offline(folder, snapshot)
        stage_offline(folder, snapshot, "train")
        length = metric_step(snapshots, snapshot, arm.get("snapshot", "ground_truth"))
        stage_closed_loop(
            args.task,
            folder,
            args.episodes,
            args.max_steps,
            size,
            args.driver,
            step_length_m=length,
            look=look,
            floor=args.floor,
            least_step=args.least_step,
        )
        if args.select and not members:  # an ensemble has no checkpoints of its own to choose among
            stage_select(args.task, folder, args.select, args.max_steps, size, args.driver, look)
        stamps[f"{name}_s"] = time.perf_counter() - t
    (args.out / f"timing-{int(time.time())}.json").write_text(json.dumps(stamps, indent=1))
    report(args.out, args.task, label)


if __name__ == "__main__":
    main()
