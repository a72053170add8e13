"""Record demonstration episodes: video as a phone would upload it, plus exact ground truth.

Each episode folder holds ``video.mp4`` (H.264), ``groundtruth.txt`` (TUM, camera-to-world, one
line per video frame, stamp = presentation time) and ``meta.json`` (intrinsics, per-frame gripper
state and fingertips, objects, success, and the aberration if any).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from core.trajectory import Trajectory, write_tum
from sim.demonstrators import APPROACHES, SCRIPTS, STROKES, SUCCESS, Plan, start_pose
from sim.hand import Hand
from sim.tasks import task_scene
from sim.textures import png_bytes
from sim.tool import FINGER_Y, TCP, TIP_Z
from sim.world import World

ABERRATIONS = ("textureless", "motion_blur", "lens_covered", "dropped_frames", "gave_up")
MAX_SECONDS = 25.0


@dataclass
class EpisodeConfig:
    task: str
    seed: int
    split: str = "train"
    fps: int = 30
    width: int = 640
    height: int = 480
    aberrant: str | None = None
    samples: int = 2  # MSAA samples when rendering
    slips: float = 0.0  # chance that a demonstrator's move starts with a slip it corrects (sim.demonstrators)
    look: str = "studio"  # the room's surfaces (sim.scene.LOOKS)
    approach: str = "above"  # stack's grasp approach (sim.demonstrators.APPROACHES)
    stroke: str = "legs"  # push's stroke (sim.demonstrators.STROKES)


@dataclass
class EpisodeResult:
    path: str
    frames: int
    success: bool
    aberrant: str | None
    seconds_of_video: float


def random_streams(seed: int) -> dict[str, np.random.Generator]:
    """Independent random streams, so e.g. a different aberration leaves the scene unchanged."""
    ss = np.random.SeedSequence(seed)
    # a new stream goes last: spawned children are numbered, so the others keep their draws
    names = ("scene", "plan", "hand", "script", "aberration", "slips")
    return dict(zip(names, (np.random.default_rng(s) for s in ss.spawn(len(names))), strict=True))


def _cover(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A finger over the lens: dark, warm, out of focus, with sensor noise."""
    h, w, _ = img.shape
    yy, xx = np.mgrid[0:h, 0:w]
    glow = np.exp(-(((xx - w * 0.7) / (w * 0.6)) ** 2 + ((yy - h * 0.2) / (h * 0.6)) ** 2))
    base = np.array([70.0, 35.0, 25.0]) * glow[..., None] + 6
    return np.clip(base + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)


class VideoWriter:
    """H.264 in MP4 with explicit presentation times (dropped frames leave gaps, as on phones)."""

    def __init__(self, path: Path, fps: int, width: int, height: int) -> None:
        self.container = av.open(str(path), mode="w")
        self.stream = self.container.add_stream("libx264", rate=fps)
        self.stream.width, self.stream.height = width, height
        self.stream.pix_fmt = "yuv420p"
        self.stream.codec_context.time_base = Fraction(1, fps)
        self.stream.options = {"crf": "18", "preset": "veryfast"}

    def write(self, img: np.ndarray, pts: int) -> None:
        frame = av.VideoFrame.from_ndarray(img, format="rgb24")
        frame.pts = pts
        for packet in self.stream.encode(frame):
            self.container.mux(packet)

    def close(self) -> None:
        for packet in self.stream.encode():
            self.container.mux(packet)
        self.container.close()


def record_episode(cfg: EpisodeConfig, out: Path | str) -> EpisodeResult:
    if cfg.aberrant is not None and cfg.aberrant not in ABERRATIONS:
        raise ValueError(f"aberrant must be one of {ABERRATIONS} or None, not {cfg.aberrant!r}")
    if cfg.approach not in APPROACHES:
        raise ValueError(f"approach must be one of {APPROACHES}, not {cfg.approach!r}")
    if cfg.stroke not in STROKES:
        raise ValueError(f"stroke must be one of {STROKES}, not {cfg.stroke!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rs = random_streams(cfg.seed)
    spec = task_scene(rs["scene"], cfg.task, cfg.split, textureless=cfg.aberrant == "textureless", look=cfg.look)
    plan = Plan(
        regrasp=bool(rs["plan"].random() < 0.2),
        slips=cfg.slips,
        slip_rng=rs["slips"],
        approach=cfg.approach,
        stroke=cfg.stroke,
    )
    ab = rs["aberration"]
    covered = dropped = range(0)
    if cfg.aberrant == "gave_up":
        plan.give_up_after_s = float(ab.uniform(1.8, 3.0))
    elif cfg.aberrant == "motion_blur":
        plan.swing_at_s = float(ab.uniform(1.5, 3.0))
    elif cfg.aberrant == "lens_covered":
        start = int(ab.uniform(1.5, 3.0) * cfg.fps)
        covered = range(start, start + int(ab.uniform(1.0, 2.0) * cfg.fps))
    elif cfg.aberrant == "dropped_frames":
        start = int(ab.uniform(1.5, 3.5) * cfg.fps)
        dropped = range(start, start + int(ab.uniform(0.4, 0.8) * cfg.fps))

    world = World(spec, width=cfg.width, height=cfg.height, fps=cfg.fps, samples=cfg.samples)
    world.settle(5)  # objects come to rest on the table before the camera rolls
    hand = Hand(rs["hand"], cfg.fps, start_pose(rs["hand"]))
    script = SCRIPTS[cfg.task](world, hand, rs["script"], plan)
    first = hand.current()
    world.set_tool_pose(first.R_wc, first.c)
    try:
        return capture(world, script, cfg, out, covered=covered, dropped=dropped)
    finally:
        world.close()


def capture(
    world: World,
    script,
    cfg: EpisodeConfig,
    out: Path,
    *,
    covered: range = range(0),
    dropped: range = range(0),
    extra: dict | None = None,
) -> EpisodeResult:
    """Film ``script`` acting in ``world`` from where the tool is now: the episode's files in ``out``
    (``extra``: more fields for its meta). The world stays open (the caller's)."""
    spec = world.spec
    (out / "tool_mask.png").write_bytes(
        png_bytes(np.where(world.tool_mask(), 0, 255).astype(np.uint8)[..., None].repeat(3, 2))
    )

    writer = VideoWriter(out / "video.mp4", cfg.fps, cfg.width, cfg.height)
    stamps, Rs, cs, per_frame = [], [], [], []
    noise = np.random.default_rng(cfg.seed ^ 0x5EED)
    index = 0
    max_frames = int(MAX_SECONDS * cfg.fps)
    try:
        frames = script.run()
        frame = None
        while index < max_frames:
            before = world.tool_pose()
            if frame is not None:
                world.advance(frame.R_wc, frame.c, frame.gripper_closed)
            if index not in dropped:
                img = world.render_blurred(before) if frame is not None and frame.blur else world.render()
                if index in covered:
                    img = _cover(img, noise)
                writer.write(img, index)
                R, c = world.tool_pose()
                stamps.append(index / cfg.fps)
                Rs.append(R)
                cs.append(c)
                per_frame.append(
                    {
                        "index": index,
                        "stamp": round(index / cfg.fps, 6),
                        "gripper": int(world.gripper_closed),
                        "opening_m": round(world.finger_opening(), 6),
                        "finger_travel_m": [round(q, 7) for q in world.finger_travel()],
                        "slip": bool(frame is not None and frame.slip),
                        "fingertips": [
                            {"u": round(t["u"], 3), "v": round(t["v"], 3), "visibility": t["visibility"]}
                            for t in world.fingertips()
                        ],
                    }
                )
            index += 1
            frame = next(frames, None)
            if frame is None:
                break
    finally:
        writer.close()
    success = SUCCESS[cfg.task](world)
    if cfg.aberrant == "gave_up":
        success = False

    write_tum(out / "groundtruth.txt", Trajectory(np.array(stamps), np.array(Rs), np.array(cs)))
    objects = []
    for i, o in enumerate(spec.objects):
        d = o.to_json()
        d["final_position"] = [round(float(v), 6) for v in world.object_position(i)]
        objects.append(d)
    meta = {
        "task": cfg.task,
        "seed": cfg.seed,
        "split": cfg.split,
        "fps": cfg.fps,
        "width": cfg.width,
        "height": cfg.height,
        "intrinsics": world.intrinsics.to_json(),
        "camera_model": "PINHOLE",
        "room": spec.room,
        "objects": objects,
        "target": spec.target,
        "target_radius": 0.05 if spec.target else None,
        "success": success,
        "aberrant": cfg.aberrant,
        "slips": cfg.slips,
        "approach": cfg.approach,
        "stroke": cfg.stroke,
        "look": cfg.look,
        **(extra or {}),
        "tool": {
            "tcp_camera_frame": TCP.tolist(),
            "fingertip_depth": TIP_Z,
            "finger_y": FINGER_Y,
            "mask": "tool_mask.png",
        },
        "frames": per_frame,
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
    return EpisodeResult(str(out), len(per_frame), success, cfg.aberrant, len(per_frame) / cfg.fps)


def episode_configs(task: str, episodes: int, seed: int, split: str, aberrant_rate: float, **kw) -> list[EpisodeConfig]:
    """Configs for a batch: episode i has seed ``seed + i``; a fraction are aberrant."""
    rng = np.random.default_rng([seed, 1])
    out = []
    for i in range(episodes):
        ab = str(rng.choice(ABERRATIONS)) if rng.random() < aberrant_rate else None
        out.append(EpisodeConfig(task=task, seed=seed + i, split=split, aberrant=ab, **kw))
    return out
