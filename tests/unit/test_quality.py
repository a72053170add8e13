"""Quality flags on synthetic trajectories: smooth human motion passes, and every flag of the
registry (core/flags.py) is raised by the defect it names, and only by it. A flag added to the
registry without a case here fails the test."""

import numpy as np
import pytest

from core.flags import FLAGS, Thresholds, registry_json
from core.geometry import axis_angle
from workers.quality import assess
from workers.trajectory import segments


def run(
    c,
    registered=None,
    stats=None,
    stamps=None,
    R=None,
    reprojection_px=0.5,
    track_length=12.0,
    low_confidence=None,
    points_seen=None,
    t=None,
):
    n = len(c)
    registered = registered or [True] * n
    R = R or [np.eye(3)] * n
    Rs = [r if ok else None for r, ok in zip(R, registered, strict=True)]
    cs = [np.asarray(p) if ok else None for p, ok in zip(c, registered, strict=True)]
    stamps = stamps or [i / 10 for i in range(n)]
    stats = stats or [{"brightness": 120.0, "sharpness": 10.0}] * n
    segs = segments(registered, Rs, cs)
    report = assess(
        stamps=stamps,
        registered=registered,
        R=Rs,
        c=cs,
        frame_stats=stats,
        reprojection_px=reprojection_px,
        track_length=track_length,
        source_fps=30,
        segments=segs,
        low_confidence=low_confidence,
        points_seen=points_seen,
        t=t,
    )
    return {f["flag"] for f in report["flags"]}


def human_path(n=80):
    # pause, a fast minimum-jerk reach, pause, another reach
    s = np.linspace(0, 1, n)
    x = np.where(s < 0.5, 10 * (2 * s) ** 3 - 15 * (2 * s) ** 4 + 6 * (2 * s) ** 5, 1 + (s - 0.5) * 0.6)
    return [np.array([v * 0.3, 0.0, 0.0]) for v in x]


def steady_path(n=80):
    return [np.array([0.01 * i, 0.0, 0.0]) for i in range(n)]


def _jump():
    return {"c": [p + (np.array([0.5, 0, 0]) if i >= 40 else 0) for i, p in enumerate(human_path())]}


def _spin():
    R = [axis_angle([0, 0, 1], np.radians(40) if i >= 40 else 0.0) for i in range(80)]
    return {"c": human_path(), "R": R}


def _scales():
    # two segments (one unregistered frame between), the second moving ten times as far per step
    c = steady_path(40) + [np.array([0.4 + 0.1 * i, 0, 0]) for i in range(40)]
    reg = [i != 40 for i in range(80)]
    return {"c": c, "registered": reg}


def _stats(fn):
    return {"c": human_path(), "stats": [fn(i) for i in range(80)]}


CASES = {
    "low_registration": (
        {"c": steady_path(), "registered": [not (30 <= i < 40) for i in range(80)]},
        {"split_trajectory"},
    ),
    "split_trajectory": ({"c": steady_path(), "registered": [i != 40 for i in range(80)]}, set()),
    "high_reprojection": ({"c": human_path(), "reprojection_px": 3.0}, set()),
    "short_tracks": ({"c": human_path(), "track_length": 2.2}, set()),
    # every frame registered, each on a dozen points (what the global mapper makes of flat colours)
    "few_points": ({"c": human_path(), "points_seen": [12 + i % 5 for i in range(80)]}, set()),
    "step_outliers": (_jump(), set()),
    "rotation_outliers": (_spin(), set()),
    "scale_inconsistent": (_scales(), {"split_trajectory"}),
    "dark_frames": (_stats(lambda i: {"brightness": 10.0 if 20 <= i < 35 else 120.0, "sharpness": 10.0}), set()),
    "motion_blur": (_stats(lambda i: {"brightness": 120.0, "sharpness": 3.0 if 20 <= i < 30 else 10.0}), set()),
    "textureless": (_stats(lambda i: {"brightness": 120.0, "sharpness": 2.0}), set()),
    "dropped_frames": ({"c": human_path(), "stamps": [i / 10 + (1.0 if i >= 50 else 0) for i in range(80)]}, set()),
    "fingers_uncertain": ({"c": human_path(), "low_confidence": [20 <= i < 26 for i in range(80)]}, set()),
    "too_short": ({"c": human_path()[:20]}, set()),
}


def test_smooth_human_motion_raises_no_flag():
    assert run(human_path()) == set()
    assert run(human_path(), low_confidence=[i in (10, 30) for i in range(80)]) == set()  # lone doubts
    # a few frames on few points (a glance at a blank wall) among well-seen ones
    assert run(human_path(), points_seen=[8 if 30 <= i < 45 else 400 for i in range(80)]) == set()


def test_few_points_names_the_thin_frames_and_ignores_unregistered_ones():
    seen = [None if i < 5 else (10 if i < 60 else 300) for i in range(80)]
    reg = [i >= 5 for i in range(80)]
    R = [np.eye(3) if ok else None for ok in reg]
    c = [p if ok else None for p, ok in zip(human_path(), reg, strict=True)]
    report = assess(
        stamps=[i / 10 for i in range(80)],
        registered=reg,
        R=R,
        c=c,
        frame_stats=[{"brightness": 120.0, "sharpness": 10.0}] * 80,
        reprojection_px=0.5,
        track_length=12.0,
        source_fps=30,
        segments=segments(reg, R, c),
        points_seen=seen,
    )
    (few,) = [f for f in report["flags"] if f["flag"] == "few_points"]
    assert few["frames"] == list(range(5, 60))
    assert report["metrics"]["median_points_seen"] == 10


def test_every_flag_of_the_registry_has_a_case():
    assert set(CASES) == set(FLAGS)


@pytest.mark.parametrize("name", sorted(FLAGS))
def test_each_flag_is_raised_by_its_defect_only(name):
    case, also = CASES[name]
    assert run(**case) == {name} | also


@pytest.mark.parametrize(
    ("name", "field", "value"),
    [
        ("high_reprojection", "max_reprojection_px", 5.0),
        ("short_tracks", "min_track_length", 2.0),
        ("few_points", "min_points_seen", 10),
        ("textureless", "min_sharpness", 1.0),
        ("fingers_uncertain", "min_uncertain_run", 10),
    ],
)
def test_the_registrys_thresholds_decide(name, field, value):
    case, also = CASES[name]
    assert run(**case, t=Thresholds(**{field: value})) == also


def test_the_registry_names_its_thresholds():
    rows = registry_json()
    assert [r["name"] for r in rows] == list(FLAGS)
    defaults = Thresholds()
    for r in rows:
        assert r["why"] and r["measures"] and r["title"]
        for k, v in r["thresholds"].items():
            assert getattr(defaults, k) == v
