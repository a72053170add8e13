"""Quality flags on synthetic trajectories: smooth human motion passes, defects are flagged."""

import numpy as np

from workers.quality import assess
from workers.trajectory import segments


def run(c, registered=None, stats=None, stamps=None):
    n = len(c)
    registered = registered or [True] * n
    R = [np.eye(3) if ok else None for ok in registered]
    cs = [np.asarray(p) if ok else None for p, ok in zip(c, registered, strict=True)]
    stamps = stamps or [i / 10 for i in range(n)]
    stats = stats or [{"brightness": 120.0, "sharpness": 10.0}] * n
    segs = segments(registered, R, cs)
    return {f["flag"] for f in assess(stamps=stamps, registered=registered, R=R, c=cs, frame_stats=stats,
                                        reprojection_px=0.5, track_length=12.0, source_fps=30, segments=segs)["flags"]}


def human_path(n=80):
    # pause, a fast minimum-jerk reach, pause, another reach
    s = np.linspace(0, 1, n)
    x = np.where(s < 0.5, 10 * (2 * s) ** 3 - 15 * (2 * s) ** 4 + 6 * (2 * s) ** 5, 1 + (s - 0.5) * 0.6)
    return [np.array([v * 0.3, 0.0, 0.0]) for v in x]


def test_smooth_human_motion_raises_no_flag():
    assert run(human_path()) == set()


def test_a_jump_a_gap_darkness_and_dropped_frames_are_flagged():
    c = human_path()
    jumped = [p + (np.array([0.5, 0, 0]) if i >= 40 else 0) for i, p in enumerate(c)]
    assert "step_outliers" in run(jumped)
    reg = [not (30 <= i < 40) for i in range(len(c))]
    flags = run(c, registered=reg)
    assert {"low_registration", "split_trajectory"} <= flags
    dark = [{"brightness": 10.0 if 20 <= i < 35 else 120.0, "sharpness": 10.0} for i in range(len(c))]
    assert "dark_frames" in run(c, stats=dark)
    stamps = [i / 10 + (1.0 if i >= 50 else 0) for i in range(len(c))]
    assert "dropped_frames" in run(c, stamps=stamps)
    assert "too_short" in run(c[:20])
