"""bench/study.py: its command line refuses what it cannot run, before any work starts; its stages
build what its arms name."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

STUDY = Path(__file__).resolve().parents[2] / "bench" / "study.py"


@pytest.mark.parametrize("shard", ["2/2", "1/1", "-1/2", "a/2", "1"])
def test_a_shard_outside_its_processes_is_refused(shard, tmp_path):
    # shards count from 0: "2/2" would match no demo and record nothing, silently, as 1/2 and 2/2 once did
    run = subprocess.run(
        [sys.executable, str(STUDY), "--record-only", "--shard", shard, "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2, run.stderr
    assert "--shard" in run.stderr
    assert not any(tmp_path.iterdir())


def test_the_shards_of_n_processes_are_0_to_n_minus_1():
    sys.path.insert(0, str(STUDY.parent.parent))
    from bench.study import shard_arg

    assert [shard_arg(f"{i}/3") for i in range(3)] == [(0, 3), (1, 3), (2, 3)]


def test_a_pipeline_arm_in_the_lived_in_rooms_records_that_look_and_its_aberrant_demos(tmp_path):
    # the pipeline's labels in another look come from that look's recordings, beside aberrant ones
    # recorded there too; nothing of the studio rooms is needed
    run = subprocess.run(
        [
            sys.executable,
            str(STUDY),
            "--task",
            "push",
            "--record-only",
            "--arms",
            "spatial-aug-100-lived-pipeline",
            "--demos",
            "1",
            "--offline-heldout",
            "1",
            "--aberrant",
            "1",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    assert run.returncode == 0, run.stderr[-2000:]
    recorded = sorted(p.parent.parent.name for p in (tmp_path / "episodes").glob("*/*/meta.json"))
    assert recorded == ["aberrant-lived-in", "heldout-lived-in", "train-lived-in"]
    aberrant = json.loads(next((tmp_path / "episodes" / "aberrant-lived-in").glob("*/meta.json")).read_text())
    assert aberrant["look"] == "lived-in" and aberrant["aberrant"]


@pytest.mark.parametrize(
    ("arm", "train_folder", "slipping"),
    [
        ("spatial-grip3-sighted-100-home", "train-home-sighted", False),
        ("spatial-grip3-sighted-dart-100-home", "train-slips-home-sighted", True),
        ("spatial-grip3-low-100-home", "train-home-low", False),
    ],
)
def test_a_stack_arm_on_sighted_grasps_records_them_in_folders_of_their_own(tmp_path, arm, train_folder, slipping):
    sys.path.insert(0, str(STUDY.parent.parent))
    from bench.study import arms, recording

    legs = {"approach": "above", "stroke": "legs"}
    assert recording("ground_truth") == ("studio", 0.0, legs)
    assert recording("ground_truth-lived-in")[0] == "lived-in"
    assert recording("ground_truth-home-sighted") == ("home", 0.0, {**legs, "approach": "sighted"})
    slips = recording("ground_truth-home-slips")[1]
    assert slips > 0 and recording("ground_truth-home-slips")[2] == legs
    assert recording("ground_truth-home-slips-low") == ("home", slips, {**legs, "approach": "low"})
    assert recording("ground_truth-home-glide") == ("home", 0.0, {**legs, "stroke": "glide"})
    snapshot = arms("stack")[arm]["snapshot"]
    run = subprocess.run(
        [sys.executable, str(STUDY), "--task", "stack", "--record-only", "--arms", arm]
        + ["--demos", "1", "--offline-heldout", "1", "--resolution", "96x72", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    assert run.returncode == 0, run.stderr[-2000:]
    metas = {p.parent.parent.name: json.loads(p.read_text()) for p in (tmp_path / "episodes").glob("*/*/meta.json")}
    approach = recording(snapshot)[2]["approach"]
    heldout = f"heldout-home-{approach}"
    assert sorted(metas) == [heldout, train_folder], snapshot
    assert all(m["approach"] == approach and m["look"] == "home" for m in metas.values())
    # the held-out demonstrations never slip: the offline metrics meet the plain ones
    assert metas[heldout]["slips"] == 0 and (metas[train_folder]["slips"] > 0) == slipping


def test_the_pipeline_snapshots_keys_name_their_look_and_mapper():
    sys.path.insert(0, str(STUDY.parent.parent))
    from bench.study import arms, pipeline_key, pipeline_look, pipeline_mapper
    from sim.scene import LOOKS

    for look in LOOKS:
        assert pipeline_look(pipeline_key(look)) == look == pipeline_look(pipeline_key(look) + "-unreviewed")
    # every pipeline arm's snapshot is of the look it runs in
    for arm in arms("push").values():
        if arm.get("snapshot", "").startswith("pipeline"):
            assert pipeline_look(arm["snapshot"]) == arm.get("look", "studio")
    assert pipeline_mapper("studio") == "incremental" and pipeline_mapper("lived-in") == "global"


def test_the_steps_after_the_last_release_are_the_retreat():
    sys.path.insert(0, str(STUDY.parent.parent))
    from bench.study import after_release

    #             0  1  2  3  4  5  6  7  8  9   (g(t+1): the label of step 5 is the release)
    gripper = [0, 0, 1, 1, 1, 0, 0, 1, 0, 0]
    assert after_release(gripper) == [9]  # the last release is step 8's; the first (5) is a missed grasp
    assert after_release([0, 0, 1, 1, 0, 0, 0]) == [5, 6]
    assert after_release([0, 0, 1, 1]) == [] == after_release([0, 0, 0])


def test_a_stack_snapshot_without_the_retreat_leaves_its_climb_unimitated(tmp_path):
    sys.path.insert(0, str(STUDY.parent.parent))
    from bench.study import after_release, stage_record, stage_snapshot
    from core.action import GRIPPER
    from policy.snapshot import load_snapshot

    (demo,) = stage_record("stack", 1, "train", tmp_path, (96, 72))
    (held,) = stage_record("stack", 1, "heldout", tmp_path, (96, 72))
    whole = load_snapshot(stage_snapshot("stack", [demo], [held], tmp_path))
    cut = load_snapshot(stage_snapshot("stack", [demo], [held], tmp_path, retreat=False))
    train = {e.split != "test": e for e in cut.episodes}[True]
    test = {e.split != "test": e for e in cut.episodes}[False]
    retreat = after_release(train.actions()[:, GRIPPER])
    assert len(retreat) >= 5 and set(train.unimitated) == set(retreat)
    # what it leaves out is the climb away, fingers open
    a = train.actions()[retreat]
    assert (a[:, GRIPPER] < 0.5).all()
    assert all(not e.unimitated for e in whole.episodes) and not test.unimitated  # held out: scored as recorded


def test_a_push_snapshot_without_the_retreat_leaves_the_lift_after_the_push_unimitated(tmp_path):
    sys.path.insert(0, str(STUDY.parent.parent))
    from bench.study import PUSH_HEIGHT_BAND_M, after_push, stage_record, stage_snapshot
    from core.trajectory import read_tum
    from policy.snapshot import load_snapshot
    from sim.tool import TCP

    (demo,) = stage_record("push", 1, "train", tmp_path, (96, 72))
    (held,) = stage_record("push", 1, "heldout", tmp_path, (96, 72))
    cut = load_snapshot(stage_snapshot("push", [demo], [held], tmp_path, retreat=False))
    train = {e.split != "test": e for e in cut.episodes}[True]
    test = {e.split != "test": e for e in cut.episodes}[False]
    away = after_push(demo, train.steps)
    assert len(away) >= 5 and set(train.unimitated) == set(away) and away[-1] == train.steps - 1
    assert not test.unimitated  # held out: scored as recorded
    # the steps left out start at the last frame at pushing height and climb from there
    gt = read_tum(demo / "groundtruth.txt")
    z = (gt.c + gt.R @ TCP)[:, 2][::3][: train.steps + 1]
    assert z[away[0]] <= z.min() + PUSH_HEIGHT_BAND_M < z[away[0] + 1]
    assert (z[away[0] + 1 :] > z.min() + PUSH_HEIGHT_BAND_M).all() and z[-1] > z.min() + 0.08
    assert json.loads((demo / "meta.json").read_text())["success"]  # the push was done before the lift


def test_a_later_shard_stops_with_a_clear_message_when_the_first_shard_never_writes_the_detector(tmp_path):
    # shard 0 trains the finger detector and the others wait for it; if shard 0 died they must not wait for ever
    sys.path.insert(0, str(STUDY.parent.parent))
    from bench.study import stage_detector

    with pytest.raises(SystemExit, match=r"--shard 0/n"):
        stage_detector("push", [], tmp_path, look="lived-in", wait=True, wait_limit_s=0.2)
    assert not (tmp_path / "fingers").exists()  # waiting wrote nothing


def _review_summary(tmp_path=None):
    # two good demos kept (labels near the truth), one good demo lost and one aberrant demo slipped
    # through (labels far off), one aberrant demo caught with no labels at all (it failed)
    per = {
        "push_600000": {"bc_mse": 1e-5, "direction_error_deg": 8.0},
        "push_600001": {"bc_mse": 3e-5, "direction_error_deg": 10.0},
        "push_600002": {"bc_mse": 2e-2, "direction_error_deg": 14.0},
        "push_690001": {"bc_mse": 1e-2, "direction_error_deg": 55.0},
    }
    flags = {"push_600000": [], "push_600001": [], "push_600002": ["rotation_outliers"]}
    flags |= {"push_690000": ["failed"], "push_690001": []}
    return {"flags": flags, "lost": ["push_600002"], "slipped": ["push_690001"], "per_demo": per}


def test_the_review_groups_split_good_from_aberrant_and_kept_from_discarded():
    sys.path.insert(0, str(STUDY.parent.parent))
    from bench.study import review_group_table, review_groups

    groups = review_groups(_review_summary())
    assert groups == {
        "kept": ["push_600000", "push_600001"],
        "lost": ["push_600002"],
        "caught": ["push_690000"],
        "slipped": ["push_690001"],
    }
    rows = {line.split(" | ")[0].strip("| "): line.split(" | ") for line in review_group_table(_review_summary())[2:]}
    # the kept demos' median BC-MSE is 2e-5: the lost and the slipped demo are over 5x it, the kept ones not
    assert rows["kept"][-1].strip(" |") == "0" and rows["lost"][-1].strip(" |") == "1"
    assert rows["slipped"][-1].strip(" |") == "1"
    assert rows["caught"][2] == "0"  # the failed aberrant demo left no labels to score


def test_the_labels_per_demo_picture_is_drawn_from_the_pipeline_summary(tmp_path):
    sys.path.insert(0, str(STUDY.parent.parent))
    from bench.study import pipeline_summary, plot_pipeline_labels

    out = tmp_path / "study"
    assert plot_pipeline_labels(out, "push", out / "labels.png") is None  # no pipeline run yet
    path = pipeline_summary(out, "push", "lived-in")
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({**_review_summary(), "mapper": "global"}))
    picture = plot_pipeline_labels(out, "push", out / "labels.png")
    assert picture is not None and picture.stat().st_size > 10_000


def test_the_detectors_labelled_frames_spread_one_per_demo_as_the_labelling_queue_spreads_them():
    from bench.study import spread_labels

    labels = [f"stack_{600_000 + d}_{k:05d}.jpg" for d in range(20) for k in range(0, 45, 9)]
    few = spread_labels(labels, budget=10)
    assert len({name.rsplit("_", 1)[0] for name in few}) == 10  # ten demos, one frame each
    assert len({name.rsplit("_", 1)[1] for name in few}) > 1  # not all at one point of their demo
    more = spread_labels(labels, budget=30)
    per_demo = [sum(name.startswith(f"stack_{600_000 + d}_") for name in more) for d in range(20)]
    assert len(set(more)) == 30 and sorted(set(per_demo)) == [1, 2]
    assert sorted(spread_labels(labels, budget=500)) == sorted(labels)


def test_the_report_reads_each_episodes_object_kind_as_the_simulator_draws_it():
    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.path.insert(0, str(STUDY.parent.parent))
    from bench.study import moved_kind, success_by_kind
    from sim.env import GrabberEnv
    from sim.tasks import MOVED_OBJECT

    seeds = [700_000 + i for i in range(6)]
    for task in ("push", "stack"):
        env = GrabberEnv(task, width=64, height=48, look="home")
        try:
            drawn = []
            for seed in seeds:
                env.reset(seed=seed, split="heldout")
                drawn.append(env.world.spec.objects[MOVED_OBJECT[task]].kind)
        finally:
            env.close()
        assert [moved_kind(task, s, "home") for s in seeds] == drawn
        # the look draws its rooms from the same stream, so another look may draw other kinds
        episodes = [{"seed": s, "success": i % 2 == 0} for i, s in enumerate(seeds)]
        counts = success_by_kind(task, episodes, "home")
        assert sum(n for _, n in counts.values()) == len(seeds)
        for kind, (won, n) in counts.items():
            assert won == sum(e["success"] for e, k in zip(episodes, drawn, strict=True) if k == kind)
            assert n == drawn.count(kind)


def test_the_report_splits_pushes_short_of_the_target_from_those_off_its_line():
    import math

    sys.path.insert(0, str(STUDY.parent.parent))
    from bench.study import line_misses

    def episode(along, across, success=False):
        start = 0.2  # the object stood 20 cm from the target
        return {
            "success": success,
            "reached": True,
            "closest_gap_m": 0.0,
            "start_to_target_m": start,
            "to_target_m": math.hypot(start - along, across),
            "along_line_m": along,
            "across_line_m": across,
        }

    episodes = [
        episode(0.19, -0.08),  # 8 cm off the line: off line, though level with the target
        episode(0.10, 0.01),  # half way along the line: short
        episode(0.04, 0.0),  # short
        episode(0.30, 0.02),  # beyond the circle on the line: past
        episode(0.2, 0.0, success=True),  # a success is no miss
        episode(-0.05, 0.0),  # pushed away from the target: another failure mode
        {"success": False, "reached": True, "closest_gap_m": 0.0, "start_to_target_m": 0.2, "to_target_m": 0.1},
    ]
    got = line_misses(episodes)
    assert (got["episodes"], got["off line"], got["short"], got["past"]) == (4, 1, 2, 1)
    assert got["median_ahead_m"] == pytest.approx((0.01 + 0.10) / 2)  # of 0.01, 0.10, 0.16, -0.10
    assert got["median_off_m"] == pytest.approx((0.01 + 0.02) / 2)  # of 0.08, 0.01, 0, 0.02
    assert line_misses(episodes[4:]) is None  # no miss of that kind recorded with its line
