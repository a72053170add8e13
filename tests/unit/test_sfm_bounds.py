"""The reconstruction's time is bounded: loop matching grows linearly with the video's length, and
incremental mapping stops at its time limit keeping the model it has (issue 12, item 3)."""

import pytest

from tests.helpers import ROOT
from workers.sfm import SfmOptions, loop_pairs, reconstruct
from workers.video import write_frames


def test_loop_pairs_grow_linearly_and_still_span_the_video():
    for n in (100, 600, 3000):
        names = [f"{i:06d}.jpg" for i in range(n)]
        pairs = loop_pairs(names, every=5, overlap=10, per_frame=2.0)
        assert len(pairs) <= 2.0 * n
        far = max(int(b[:6]) - int(a[:6]) for a, b in pairs)
        assert far > 0.9 * n  # the first keyframe is still matched with one near the end
    # a demo of 100 sampled frames (10 s) keeps every 5th frame as a keyframe: 153 pairs, as before
    names = [f"{i:06d}.jpg" for i in range(100)]
    assert loop_pairs(names, 5, 10, 2.0) == loop_pairs(names, 5, 10, float("inf"))
    assert len(loop_pairs(names, 5, 10, 2.0)) == 153


RPY = ROOT.parent / "shared" / "data" / "video" / "tum-fr1-rpy" / "video.mp4"


@pytest.mark.slow
@pytest.mark.skipif(not RPY.exists(), reason=f"no real video at {RPY} (the team's shared data)")
def test_mapping_stops_at_its_limit_and_keeps_what_it_has(tmp_path):
    """The real rotation-dominant clip, whose mapper starts model after model: stopped after 4 s,
    the largest model so far is kept (the mapper finishes the step under way, then stops)."""
    sampled = write_frames(RPY, tmp_path / "frames", every=3)
    opts = SfmOptions(mapping_seconds_per_frame=0.0, mapping_min_seconds=4)
    result = reconstruct(tmp_path / "frames", [f.name for f in sampled], tmp_path / "sfm", opts)
    assert result.seconds["mapping_limit"] == 4
    assert result.seconds.get("mapping_stopped_at_limit") == 1, result.seconds
    assert result.seconds["mapping"] < 20, result.seconds
    assert 2 <= len(result.poses) < len(sampled), f"{len(result.poses)}/{len(sampled)}"
