"""``demoat up``: API, Celery worker and review view as child processes of one supervisor.

Ctrl-C (SIGINT) or SIGTERM stops the children (SIGTERM, then SIGKILL after a grace period); if one
child dies, the others are stopped too and the exit status says so.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field


@dataclass
class Child:
    name: str
    argv: list[str]
    proc: subprocess.Popen | None = field(default=None, repr=False)


def api_argv(host: str, port: int) -> list[str]:
    return [
        sys.executable, "-m", "uvicorn", "server.app:create_app", "--factory",
        "--host", host, "--port", str(port), "--no-access-log", "--timeout-graceful-shutdown", "5",
    ]


def worker_argv(concurrency: int, queues: str, hostname: str) -> list[str]:
    return [
        sys.executable, "-m", "celery", "-A", "workers.celery_app", "worker",
        "--queues", queues, "--concurrency", str(concurrency), "--hostname", hostname,
        "--loglevel", "INFO", "--without-gossip", "--without-mingle",
    ]


class Supervisor:
    def __init__(self, children: list[Child], env: dict[str, str], grace_s: float = 15.0) -> None:
        self.children, self.env, self.grace_s = children, env, grace_s
        self._stopping = False

    def start(self) -> None:
        for c in self.children:
            # A process group of its own: the terminal's Ctrl-C reaches only us, and we stop the
            # children in order instead of all of them racing.
            c.proc = subprocess.Popen(c.argv, env=self.env, start_new_session=True)

    def _on_signal(self, signum, _frame) -> None:
        self._stopping = True

    def wait(self) -> int:
        signal.signal(signal.SIGINT, self._on_signal)
        signal.signal(signal.SIGTERM, self._on_signal)
        code = 0
        while not self._stopping:
            for c in self.children:
                rc = c.proc.poll() if c.proc else None
                if rc is not None:
                    print(f"demoat: {c.name} exited with status {rc}; stopping the rest", file=sys.stderr)
                    code = rc or 1
                    self._stopping = True
                    break
            time.sleep(0.2)
        self.stop()
        return code

    def stop(self) -> None:
        live = [c for c in self.children if c.proc and c.proc.poll() is None]
        for c in live:
            # SIGTERM to the leader only: Celery then finishes its running task (warm shutdown)
            # and stops its own pool; signalling the whole group would kill tasks mid-way.
            c.proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + self.grace_s
        for c in live:
            try:
                c.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                print(f"demoat: {c.name} did not stop in {self.grace_s:.0f}s; killing it", file=sys.stderr)
                os.killpg(c.proc.pid, signal.SIGKILL)
                c.proc.wait()
