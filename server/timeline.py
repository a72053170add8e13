"""A processed demo as one timeline for review: per sampled frame its pose, action, gripper state,
image statistics and flags, read from the artifacts the pipeline published.

The demo page draws its scrubber overlays and plots from this, and the 3D viewer its frustums and
trajectory. Poses follow DESIGN.md: camera-to-world, OpenCV camera frame; the action at frame t is
the motion from t to t+1 in camera frame t, normalised by the trajectory's scale, carrying g_{t+1}.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass

import numpy as np

from core.geometry import matrix_from_rot6d, rotation_angle
from server.storage import BlobNotFound, BlobStore, derived_key


class TimelineMissing(LookupError):
    """The demo has not been reconstructed (yet)."""


@dataclass
class Timeline:
    frames: list[dict]
    flags: list[dict]
    camera: dict
    scale: float | None
    size: tuple[int, int]  # width, height of the full frames

    def to_json(self) -> dict:
        return {
            "frames": self.frames,
            "flags": self.flags,
            "camera": self.camera,
            "scale": self.scale,
            "width": self.size[0],
            "height": self.size[1],
        }


def _json(store: BlobStore, demo_id: int, name: str, default=None):
    try:
        return json.loads(store.read_bytes(derived_key(demo_id, name)))
    except BlobNotFound:
        if default is not None:
            return default
        raise TimelineMissing(f"demo {demo_id} has no {name} yet") from None


def load_timeline(store: BlobStore, demo_id: int, flags: list[dict] | None = None) -> Timeline:
    """``flags``: the demo's current flags (the database's); by default those of quality.json."""
    frames_doc = _json(store, demo_id, "frames.json")
    rec = _json(store, demo_id, "reconstruction.json")
    quality = _json(store, demo_id, "quality.json", default={"flags": [], "metrics": {}})
    grip = _json(store, demo_id, "gripper.json", default={"frames": []})
    probe = _json(store, demo_id, "probe.json", default={})
    try:
        rows = list(csv.DictReader(io.StringIO(store.read_bytes(derived_key(demo_id, "actions.csv")).decode())))
    except BlobNotFound:
        rows = []
    by_stamp = {round(float(r["stamp"]), 4): r for r in rows}
    grip_frames = grip.get("frames", [])
    flags = quality.get("flags", []) if flags is None else flags
    flagged: dict[int, list[str]] = {}
    for f in flags:
        for i in f.get("frames", []):
            flagged.setdefault(int(i), []).append(f["flag"])
    scale = float(rows[0]["scale"]) if rows else None

    out = []
    for k, fr in enumerate(frames_doc["frames"]):
        pose = rec["poses"].get(fr["name"])
        item = {
            "i": k,
            "name": fr["name"],
            "stamp": fr["stamp"],
            "registered": pose is not None,
            "brightness": fr.get("brightness"),
            "sharpness": fr.get("sharpness"),
            "flags": flagged.get(k, []),
        }
        if pose is not None:
            item["R"] = np.round(np.asarray(pose["R"]), 6).tolist()
            item["c"] = np.round(np.asarray(pose["c"]), 6).tolist()
        if len(grip_frames) == len(frames_doc["frames"]):
            g = grip_frames[k]
            item["gripper"] = g.get("state")
            item["finger_confidence"] = g.get("confidence")
        row = by_stamp.get(round(float(fr["stamp"]), 4))
        if row is not None:
            dx = [float(row["dx"]), float(row["dy"]), float(row["dz"])]
            dR = matrix_from_rot6d(np.array([float(row[c]) for c in ("r11", "r21", "r31", "r12", "r22", "r32")]))
            item["action"] = {
                "dx": dx,
                "rot_deg": round(float(np.degrees(rotation_angle(dR))), 4),
                "segment": int(row["segment"]),
                "gripper": int(row["gripper"]) if row.get("gripper") not in (None, "") else None,
            }
        out.append(item)
    cam = rec.get("camera") or {}
    size = (int(probe.get("width") or cam.get("width") or 0), int(probe.get("height") or cam.get("height") or 0))
    if probe.get("rotation") in (90, 270):
        size = (size[1], size[0])
    return Timeline(frames=out, flags=flags, camera=cam, scale=scale, size=size)


def load_points(store: BlobStore, demo_id: int, limit: int = 20000) -> tuple[np.ndarray, np.ndarray]:
    """The sparse point cloud (xyz float32, rgb uint8), at most ``limit`` points."""
    try:
        data = np.load(io.BytesIO(store.read_bytes(derived_key(demo_id, "points.npz"))))
    except BlobNotFound:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8)
    xyz, rgb = data["xyz"], data["rgb"]
    if len(xyz) > limit:
        keep = np.random.default_rng(0).permutation(len(xyz))[:limit]
        xyz, rgb = xyz[keep], rgb[keep]
    return xyz.astype(np.float32), rgb.astype(np.uint8)
