"""A controller service (``demoat robot serve``) in its own process on this machine, on a free
loopback port: the study's robot (bench/study.py runs every closed-loop episode through it, as a
deployment does) and the tests'. Its config, log and episode records live in ``folder``.

Example::

    with local_service(Path("robot"), token, {"task": "push", "width": 320, "height": 240}) as url:
        RobotClient(url, token).status()
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def local_service(
    folder: Path,
    token: str,
    robot: dict,
    driver: str = "sim",
    start_timeout_s: float = 90.0,
    torch_threads: int = 1,
    client_timeout_s: float = 30.0,
) -> Iterator[str]:
    """Start the service with ``robot`` (the driver's config fields) and yield its URL once
    ``/api/health`` answers; stop it on exit. A service that dies while starting raises
    RuntimeError with the end of its log."""
    folder.mkdir(parents=True, exist_ok=True)
    cfg = {
        "driver": driver,
        "token": token,
        "episodes_dir": str(folder / "episodes"),
        "policy_cache": str(folder / "cache"),
        "torch_threads": torch_threads,
        "client_timeout_s": client_timeout_s,
        "robot": robot,
    }
    (folder / "robot.json").write_text(json.dumps(cfg))
    port = free_port()
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env.pop("DEMOAT_ROBOT_TOKEN", None)
    url = f"http://127.0.0.1:{port}"
    with open(folder / "robot.log", "w") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "robot.cli", "serve", "--config", str(folder / "robot.json"), "--port", str(port)],
            cwd=ROOT,
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        try:
            deadline = time.monotonic() + start_timeout_s
            while not _healthy(url):
                if proc.poll() is not None:
                    raise RuntimeError(f"the robot service exited: {(folder / 'robot.log').read_text()[-3000:]}")
                if time.monotonic() > deadline:
                    raise RuntimeError(f"the robot service did not answer within {start_timeout_s:.0f} s")
                time.sleep(0.2)
            yield url
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()


def _healthy(url: str) -> bool:
    try:
        return httpx.get(url + "/api/health", timeout=1).status_code == 200
    except httpx.HTTPError:
        return False
