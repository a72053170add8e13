"""The quality flags' registry: each flag's name, what it measures, why a flagged demo is unreliable,
and the thresholds that raise it. The pipeline's quality stage (``workers.quality``) raises them,
the API serves this registry (``GET /api/review/flags``) and the review pages read it from there.

Example::

    >>> FLAGS["split_trajectory"].title
    'Trajectory split'
    >>> Thresholds().min_registered
    0.9
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields


@dataclass(frozen=True)
class Thresholds:
    """Where each flag is raised (the one statement of every default)."""

    min_registered: float = 0.9  # share of sampled frames that must reconstruct
    max_reprojection_px: float = 1.5
    min_track_length: float = 3.0  # frames a 3D point is seen in, on average
    # 3D points the median registered frame observes: COLMAP starts no model from a pair of frames
    # that share fewer inlier matches than this (its init_min_num_inliers); the global mapper
    # places frames from their pairwise rotations and keeps those that see almost nothing
    min_points_seen: int = 100
    step_outlier_factor: float = 4.0  # a step this many times both neighbouring steps (a jump)
    max_rotation_step_deg: float = 25.0
    scale_ratio: float = 3.0  # segments whose median steps differ this much
    dark_brightness: float = 40.0  # mean grey level of a frame that sees nothing
    max_dark_share: float = 0.03
    blur_factor: float = 0.55  # sharpness below this fraction of the video's median
    max_blurred_share: float = 0.03
    min_sharpness: float = 4.0  # the video's median mean-absolute-gradient
    gap_factor: float = 2.5  # a time gap this many frame intervals is dropped frames
    min_uncertain_run: int = 3  # consecutive frames the finger detector is unsure about
    min_duration_s: float = 4.5


@dataclass(frozen=True)
class QualityFlag:
    name: str
    title: str  # for people, in the review pages
    measures: str  # what is measured
    why: str  # why a demo with this flag is unreliable
    thresholds: tuple[str, ...]  # the Thresholds fields that decide it

    def to_json(self, t: Thresholds | None = None) -> dict:
        values = asdict(t or Thresholds())
        return {
            "name": self.name,
            "title": self.title,
            "measures": self.measures,
            "why": self.why,
            "thresholds": {k: values[k] for k in self.thresholds},
        }


_FLAGS = (
    QualityFlag(
        "low_registration",
        "Frames not reconstructed",
        "the share of sampled frames whose camera pose was recovered",
        "the actions of missing frames are unknown, so the demo holds gaps",
        ("min_registered",),
    ),
    QualityFlag(
        "split_trajectory",
        "Trajectory split",
        "how many separate runs of consecutive reconstructed frames there are",
        "each piece has its own scale and nothing links them; when the camera mostly turns on the "
        "spot (little translation) structure from motion cannot triangulate and breaks apart",
        (),
    ),
    QualityFlag(
        "high_reprojection",
        "High reprojection error",
        "the mean distance in pixels between detected features and their reprojected 3D points",
        "poses that do not explain the images are likely wrong",
        ("max_reprojection_px",),
    ),
    QualityFlag(
        "short_tracks",
        "Short feature tracks",
        "how many frames each 3D point is seen in, on average",
        "points seen briefly constrain the poses weakly: drift and wrong scale",
        ("min_track_length",),
    ),
    QualityFlag(
        "few_points",
        "Poses on few points",
        "how many 3D points the median reconstructed frame observes",
        "a pose held by a handful of points is barely constrained: flat or empty surroundings "
        "give frames that register yet sit in the wrong place",
        ("min_points_seen",),
    ),
    QualityFlag(
        "step_outliers",
        "Trajectory jumps",
        "steps much longer than both neighbouring steps",
        "hands move smoothly; a jump is a reconstruction that slipped, and its action is wrong",
        ("step_outlier_factor",),
    ),
    QualityFlag(
        "rotation_outliers",
        "Sudden turns",
        "steps that turn more than a hand can between two sampled frames",
        "a spin between frames is a wrong pose, and its action is wrong",
        ("max_rotation_step_deg",),
    ),
    QualityFlag(
        "scale_inconsistent",
        "Inconsistent scale",
        "the median step length of each trajectory segment, compared",
        "segments at different scales give actions of different sizes for the same motion",
        ("scale_ratio",),
    ),
    QualityFlag(
        "dark_frames",
        "Dark frames",
        "frames that are nearly black",
        "the lens was covered: nothing to reconstruct or learn from",
        ("dark_brightness", "max_dark_share"),
    ),
    QualityFlag(
        "motion_blur",
        "Motion blur",
        "frames much less sharp than the video's median",
        "blurred frames reconstruct poorly and teach the policy from smeared images",
        ("blur_factor", "max_blurred_share"),
    ),
    QualityFlag(
        "textureless",
        "Little texture",
        "the video's median sharpness (mean absolute image gradient)",
        "without texture there are no features to match: poses are unreliable",
        ("min_sharpness",),
    ),
    QualityFlag(
        "dropped_frames",
        "Dropped frames",
        "time gaps between frames longer than the usual interval",
        "motion across a gap is unknown, and the steps around it are too long",
        ("gap_factor",),
    ),
    QualityFlag(
        "fingers_uncertain",
        "Gripper state uncertain",
        "runs of frames where the finger detector is unsure",
        "the gripper labels there may be wrong",
        ("min_uncertain_run",),
    ),
    QualityFlag(
        "too_short",
        "Too short",
        "the demonstration's duration",
        "a task is not done in so little time: probably a false start or a give-up",
        ("min_duration_s",),
    ),
)
FLAGS: dict[str, QualityFlag] = {f.name: f for f in _FLAGS}
THRESHOLD_NAMES = frozenset(f.name for f in fields(Thresholds))


def registry_json(t: Thresholds | None = None) -> list[dict]:
    """The registry as the API serves it, in the order the review pages list the flags."""
    return [f.to_json(t) for f in _FLAGS]
