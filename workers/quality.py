"""Quality metrics of a reconstruction, and flags with reasons, so annotators start from the
demos most likely to be aberrant. The flags and their thresholds are ``core.flags``' registry."""

from __future__ import annotations

import numpy as np

from core.flags import FLAGS, Thresholds
from core.geometry import rotation_angle


def image_stats(img: np.ndarray) -> dict[str, float]:
    """Brightness and sharpness (mean absolute gradient) of a frame."""
    g = img.astype(np.float32).mean(axis=2)
    sharp = float(np.mean(np.abs(np.diff(g, axis=0))) + np.mean(np.abs(np.diff(g, axis=1))))
    return {"brightness": float(g.mean()), "sharpness": sharp}


def assess(
    *,
    stamps: list[float],
    registered: list[bool],
    R: list,
    c: list,
    frame_stats: list[dict],
    reprojection_px: float,
    track_length: float,
    source_fps: float,
    segments: list,
    low_confidence: list[bool] | None = None,
    points_seen: list[int | None] | None = None,
    t: Thresholds | None = None,
) -> dict:
    """Metrics and flags (``[{"flag", "reason", "frames"}]``) for one demo. ``points_seen``: the 3D
    points each frame observes (None where it is not registered; absent for reconstructions made
    before it was recorded)."""
    t = t or Thresholds()
    n = len(stamps)
    flags: list[dict] = []

    def flag(name: str, reason: str, frames: list[int] | None = None) -> None:
        assert name in FLAGS, f"{name} is not in core.flags' registry"
        flags.append({"flag": name, "reason": reason, "frames": frames or []})

    reg_ratio = sum(registered) / max(1, n)
    if reg_ratio < t.min_registered:
        flag(
            "low_registration",
            f"only {reg_ratio:.0%} of frames were reconstructed",
            [i for i, ok in enumerate(registered) if not ok],
        )
    if len(segments) > 1:
        flag("split_trajectory", f"the trajectory breaks into {len(segments)} segments")
    if not np.isfinite(reprojection_px) or reprojection_px > t.max_reprojection_px:
        flag("high_reprojection", f"mean reprojection error {reprojection_px:.2f} px")
    if track_length < t.min_track_length:
        flag("short_tracks", f"points are seen in {track_length:.1f} frames on average")
    seen = [(i, k) for i, k in enumerate(points_seen or []) if k is not None and registered[i]]
    seen_median = float(np.median([k for _, k in seen])) if seen else None
    if seen_median is not None and seen_median < t.min_points_seen:
        flag(
            "few_points",
            f"the median frame sees {seen_median:.0f} 3D points",
            [i for i, k in seen if k < t.min_points_seen],
        )

    steps, rots, step_frames = [], [], []
    for seg in segments:
        for k in range(len(seg.indices) - 1):
            i, j = seg.indices[k], seg.indices[k + 1]
            steps.append(float(np.linalg.norm(np.asarray(c[j]) - np.asarray(c[i]))))
            rots.append(float(np.degrees(rotation_angle(np.asarray(R[i]).T @ np.asarray(R[j])))))
            step_frames.append(j)
    steps_a, rots_a = np.array(steps), np.array(rots)
    if len(steps_a) > 4:
        # People speed up and slow down smoothly; a reconstruction that slips jumps in one step.
        med = float(np.median(steps_a))
        jumps = []
        for k, s in enumerate(steps_a):
            # A jump is large against both neighbouring steps; a hand speeding up or a short
            # quick move is large against at most one of them.
            sides = [float(steps_a[j]) for j in (k - 1, k + 1) if 0 <= j < len(steps_a)]
            local = max(max(sides) if sides else 0.0, 0.2 * med, 1e-12)
            if s > t.step_outlier_factor * local:
                jumps.append(step_frames[k])
        if jumps:
            flag("step_outliers", f"{len(jumps)} steps jump over {t.step_outlier_factor:g}× both neighbours", jumps)
        spins = [step_frames[k] for k in np.nonzero(rots_a > t.max_rotation_step_deg)[0]]
        if spins:
            flag("rotation_outliers", f"{len(spins)} steps turn more than {t.max_rotation_step_deg:g}°", spins)
    seg_medians = [
        float(np.median(np.linalg.norm(s.actions.dx, axis=1) * s.actions.scale))
        for s in segments
        if len(s.actions.dx) >= 3
    ]
    if len(seg_medians) > 1 and min(seg_medians) > 0 and max(seg_medians) / min(seg_medians) > t.scale_ratio:
        flag("scale_inconsistent", "segments move at very different scales")

    bright = np.array([s["brightness"] for s in frame_stats]) if frame_stats else np.zeros(0)
    sharp = np.array([s["sharpness"] for s in frame_stats]) if frame_stats else np.zeros(0)
    if len(bright):
        dark = list(np.nonzero(bright < t.dark_brightness)[0])
        if len(dark) > t.max_dark_share * len(bright):
            flag("dark_frames", f"{len(dark)} frames are nearly black (lens covered?)", [int(i) for i in dark])
        med = float(np.median(sharp))
        blurred = [int(i) for i in np.nonzero(sharp < t.blur_factor * med)[0] if bright[i] >= t.dark_brightness]
        if len(blurred) > t.max_blurred_share * len(sharp):
            flag("motion_blur", f"{len(blurred)} frames are blurred", blurred)
        if med < t.min_sharpness:
            flag("textureless", f"the images have little texture (sharpness {med:.1f})")
    gaps = np.diff(stamps) if n > 1 else np.zeros(0)
    if len(gaps):
        expected = float(np.median(gaps))
        dropped = [int(i) + 1 for i in np.nonzero(gaps > t.gap_factor * expected)[0]]
        if dropped:
            flag("dropped_frames", f"time jumps at {len(dropped)} places", dropped)
    if low_confidence:
        runs, run = [], []
        for i, lo in enumerate([*low_confidence, False]):
            if lo:
                run.append(i)
            elif run:
                runs.append(run)
                run = []
        spans = [r for r in runs if len(r) >= t.min_uncertain_run]
        if spans:
            flag(
                "fingers_uncertain",
                f"the finger detector is unsure over {len(spans)} spans",
                [i for r in spans for i in r],
            )
    duration = (stamps[-1] - stamps[0]) if n > 1 else 0.0
    if duration < t.min_duration_s:
        flag("too_short", f"the demonstration lasts only {duration:.1f} s")

    metrics = {
        "frames": n,
        "registered": int(sum(registered)),
        "registered_ratio": reg_ratio,
        "segments": len(segments),
        "reprojection_px": reprojection_px,
        "track_length": track_length,
        "median_points_seen": seen_median,
        "median_step": float(np.median(steps_a)) if len(steps_a) else None,
        "max_rotation_step_deg": float(rots_a.max()) if len(rots_a) else None,
        "duration_s": duration,
        "median_sharpness": float(np.median(sharp)) if len(sharp) else None,
        "min_brightness": float(bright.min()) if len(bright) else None,
    }
    return {"metrics": metrics, "flags": flags}
