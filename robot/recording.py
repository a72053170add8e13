"""An episode's record: video, per-step log, safety events, the tool's path and a JSON summary.

Folder layout (one episode)::

    video.mp4         H.264, the camera frames the policy saw (one per control step)
    steps.jsonl       one JSON object per step: predicted and sent action, clips, poses, latencies
    events.json       the safety layer's clips and stops during the episode, each with its step
    trajectory.txt    TUM (stamp tx ty tz qx qy qz qw), the measured camera-to-world path
    summary.json      outcome, success, counts, latency statistics, the request and the policy

Example::

    rec = EpisodeRecorder(folder, fps=10)
    rec.frame(obs.image); rec.step({...}, pose=obs.pose, stamp=0.1)
    rec.finish({"outcome": "success"})
"""

from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from core.geometry import quat_xyzw_from_matrix

SUMMARY, STEPS, EVENTS, VIDEO, TRAJECTORY = "summary.json", "steps.jsonl", "events.json", "video.mp4", "trajectory.txt"
FILES = (SUMMARY, STEPS, EVENTS, VIDEO, TRAJECTORY)


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    return v


class VideoFile:
    """H.264 in MP4, one frame per control step, opened on the first frame (its size)."""

    def __init__(self, path: Path, fps: float) -> None:
        self.path, self.fps = path, fps
        self.container = None
        self.stream = None
        self.count = 0

    def write(self, img: np.ndarray) -> None:
        if self.container is None:
            h, w = img.shape[:2]
            self.container = av.open(str(self.path), mode="w")
            rate = Fraction(self.fps).limit_denominator(1000)
            self.stream = self.container.add_stream("libx264", rate=rate)
            # yuv420p needs even sizes
            self.stream.width, self.stream.height = w - w % 2, h - h % 2
            self.stream.pix_fmt = "yuv420p"
            self.stream.options = {"crf": "23", "preset": "veryfast"}
        img = np.ascontiguousarray(img[: self.stream.height, : self.stream.width])
        frame = av.VideoFrame.from_ndarray(img, format="rgb24")
        frame.pts = self.count
        self.count += 1
        for packet in self.stream.encode(frame):
            self.container.mux(packet)

    def close(self) -> None:
        if self.container is not None:
            for packet in self.stream.encode():
                self.container.mux(packet)
            self.container.close()
            self.container = None


class EpisodeRecorder:
    def __init__(self, folder: str | Path, fps: float) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.video = VideoFile(self.folder / VIDEO, fps)
        self._steps = (self.folder / STEPS).open("w")
        self._poses: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.count = 0

    def frame(self, image: np.ndarray) -> None:
        self.video.write(image)

    def step(self, record: dict, pose: tuple[np.ndarray, np.ndarray] | None = None, stamp: float = 0.0) -> None:
        self._steps.write(json.dumps(_jsonable(record)) + "\n")
        self._steps.flush()  # a crash or a lost server still leaves every finished step on disk
        if pose is not None:
            self._poses.append((stamp, np.asarray(pose[0]), np.asarray(pose[1])))
        self.count += 1

    def finish(self, summary: dict, events: list[dict]) -> dict:
        self.video.close()
        self._steps.close()
        lines = [
            f"{t:.6f} {c[0]:.6f} {c[1]:.6f} {c[2]:.6f} " + " ".join(f"{q:.7f}" for q in quat_xyzw_from_matrix(R))
            for t, R, c in self._poses
        ]
        (self.folder / TRAJECTORY).write_text(
            "# stamp tx ty tz qx qy qz qw (camera-to-world, measured)\n" + "".join(line + "\n" for line in lines)
        )
        (self.folder / EVENTS).write_text(json.dumps(_jsonable(events), indent=1) + "\n")
        summary = _jsonable(summary)
        (self.folder / SUMMARY).write_text(json.dumps(summary, indent=1) + "\n")
        return summary


def read_steps(folder: str | Path) -> list[dict]:
    path = Path(folder) / STEPS
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
