"""How fast the 3D review view of a long demo opens: a processed simulated episode tiled to N
frames (300 by default) with the densest point cloud the viewer sends (20,000 points), then the
viewer session is built and its scene streamed to a websocket client as viser's client would get it.

    .venv/bin/python bench/review_viewer.py --frames 300

Prints a Markdown table; docs/benchmarks.md records it.
"""

from __future__ import annotations

import argparse
import asyncio
import io
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

import sim  # noqa: E402,F401


def processed_episode(work: Path) -> Path:
    from sim.record import EpisodeConfig, record_episode
    from workers.pipeline.offline import run_offline

    ep = work / "episode"
    record_episode(EpisodeConfig(task="push", seed=41), ep)
    run_offline(ep / "video.mp4", work / "ws", mask=ep / "tool_mask.png")
    return work / "ws"


def tiled_demo(store, ws: Path, demo_id: int, n: int) -> None:
    """The episode's artifacts repeated to n frames (each lap shifted), and 20,000 points."""
    from server.storage import derived_key

    frames = json.loads((ws / "frames.json").read_text())
    rec = json.loads((ws / "reconstruction.json").read_text())
    src = [r for r in frames["frames"] if r["name"] in rec["poses"]]
    rows, poses = [], {}
    c0 = np.array([rec["poses"][r["name"]]["c"] for r in src])
    lap_shift = (c0.max(0) - c0.min(0)) * np.array([1.2, 0, 0])
    for k in range(n):
        r = src[k % len(src)]
        name = f"{k:06d}.jpg"
        rows.append({**r, "name": name, "index": k, "stamp": round(k / 10, 3)})
        p = rec["poses"][r["name"]]
        poses[name] = {"R": p["R"], "c": (np.array(p["c"]) + (k // len(src)) * lap_shift).tolist()}
        for size in ("full", "small"):
            store.put(derived_key(demo_id, "frames", size, name), (ws / "frames" / size / r["name"]).read_bytes())
    store.put(derived_key(demo_id, "frames.json"), json.dumps({**frames, "frames": rows}).encode())
    store.put(
        derived_key(demo_id, "reconstruction.json"),
        json.dumps({**rec, "names": [r["name"] for r in rows], "poses": poses}).encode(),
    )
    pts = np.load(ws / "points.npz")
    rng = np.random.default_rng(0)
    idx = rng.integers(0, len(pts["xyz"]), 20_000)
    buf = io.BytesIO()
    np.savez_compressed(
        buf, xyz=pts["xyz"][idx] + rng.normal(0, 0.01, (20_000, 3)).astype(np.float32), rgb=pts["rgb"][idx]
    )
    store.put(derived_key(demo_id, "points.npz"), buf.getvalue())
    for name in ("quality.json", "probe.json"):
        store.put(derived_key(demo_id, name), (ws / name).read_bytes())


async def receive_scene(port: int) -> tuple[float, int, int]:
    """Seconds until the scene has arrived (the stream then goes quiet), bytes and messages."""
    import viser
    import websockets

    t = time.perf_counter()
    last, total, n = t, 0, 0
    async with websockets.connect(
        f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None
    ) as ws:
        while True:
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=1.0)
            except TimeoutError:
                return last - t, total, n
            last, total, n = time.perf_counter(), total + len(msg), n + 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    from server.storage import LocalBlobStore
    from server.viewer import ViewerRegistry

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        ws = processed_episode(work)
        store = LocalBlobStore(work / "blobs")
        tiled_demo(store, ws, 1, args.frames)
        registry = ViewerRegistry()
        print(
            f"machine: {platform.machine()}, python {platform.python_version()}; {args.frames} frames, 20000 points\n"
        )
        print(
            "| run | build scene s | scene streamed s | total s | MB sent | messages |\n"
            "| --- | --- | --- | --- | --- | --- |"
        )
        totals = []
        for k in range(args.runs):
            t = time.perf_counter()
            session = registry.open(store, 1, user_id=1)
            build = time.perf_counter() - t
            secs, size, n = asyncio.run(receive_scene(session.port))
            totals.append(build + secs)
            print(f"| {k + 1} | {build:.2f} | {secs:.2f} | {build + secs:.2f} | {size / 1e6:.2f} | {n} |")
            registry.close(session.id)
        print(f"\nmedian total: {np.median(totals):.2f} s (target < 2 s)")


if __name__ == "__main__":
    main()
