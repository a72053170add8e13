"""From reconstructed poses to a trajectory and actions, split where frames went unregistered."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.action import Actions, actions_from_poses
from core.trajectory import Trajectory, write_tum


@dataclass
class Segment:
    """A run of consecutive sampled frames that all registered."""

    id: int
    indices: list[int]  # positions in the sampled-frame list
    actions: Actions


def segments(registered: list[bool], R: list, c: list, min_len: int = 2) -> list[Segment]:
    """Split at every unregistered frame: a gap is never bridged (its motion is unknown)."""
    out: list[Segment] = []
    run: list[int] = []
    for i, ok in enumerate([*registered, False]):
        if ok:
            run.append(i)
            continue
        if len(run) >= min_len:
            Rs = np.array([R[j] for j in run])
            cs = np.array([c[j] for j in run])
            out.append(Segment(len(out), run, actions_from_poses(Rs, cs)))
        run = []
    return out


def write_trajectory(path: Path, stamps: list[float], R: list, c: list, registered: list[bool]) -> None:
    keep = [i for i, ok in enumerate(registered) if ok]
    traj = Trajectory(
        np.array([stamps[i] for i in keep]),
        np.array([R[i] for i in keep]).reshape(-1, 3, 3),
        np.array([c[i] for i in keep]).reshape(-1, 3),
    )
    write_tum(path, traj)


ACTION_COLUMNS = [
    "stamp",
    "next_stamp",
    "segment",
    "dx",
    "dy",
    "dz",
    "r11",
    "r21",
    "r31",
    "r12",
    "r22",
    "r32",
    "scale",
    "gripper",
]


def write_actions(path: Path, segs: list[Segment], stamps: list[float], gripper: list[int] | None = None) -> None:
    """One row per step: normalised translation, 6D rotation, segment id, and the segment's scale.

    ``gripper`` (per sampled frame) gives the action at t the state at t+1; empty until the
    finger stage has run.
    """
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(ACTION_COLUMNS)
        for s in segs:
            for k in range(len(s.indices) - 1):
                i, j = s.indices[k], s.indices[k + 1]
                g = "" if gripper is None else gripper[j]
                w.writerow(
                    [
                        f"{stamps[i]:.6f}",
                        f"{stamps[j]:.6f}",
                        s.id,
                        *(f"{v:.8f}" for v in s.actions.dx[k]),
                        *(f"{v:.8f}" for v in s.actions.rot6d[k]),
                        f"{s.actions.scale:.8f}",
                        g,
                    ]
                )


def read_actions(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))
