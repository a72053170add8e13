"""``demoat up``: API, Celery worker and review view as child processes of one supervisor.

Ctrl-C (SIGINT) or SIGTERM stops the children (SIGTERM, then SIGKILL after a grace period). A child
that dies after it has been up a while (a worker killed by the OOM killer, a crash) is started again,
with a growing pause; the API's sweeper re-queues the stage it was running. A child that keeps dying
right after its start (a port in use, a bad setting) stops everything, and the exit status says so.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field

# A child that ran at least this long before dying is restarted; one that dies sooner, this many
# times in a row, is given up on.
HEALTHY_RUN_S = 10.0
MAX_QUICK_DEATHS = 3


@dataclass
class Child:
    name: str
    argv: list[str]
    proc: subprocess.Popen | None = field(default=None, repr=False)
    started: float = 0.0
    quick_deaths: int = 0
    restart_at: float | None = None


def api_argv(host: str, port: int) -> list[str]:
    return [
        sys.executable,
        "-m",
        "uvicorn",
        "server.app:create_app",
        "--factory",
        "--host",
        host,
        "--port",
        str(port),
        "--no-access-log",
        "--timeout-graceful-shutdown",
        "5",
    ]


def worker_argv(concurrency: int, queues: str, hostname: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "celery",
        "-A",
        "workers.celery_app",
        "worker",
        "--queues",
        queues,
        "--concurrency",
        str(concurrency),
        "--hostname",
        hostname,
        "--loglevel",
        "INFO",
        "--without-gossip",
        "--without-mingle",
    ]


class Supervisor:
    def __init__(self, children: list[Child], env: dict[str, str], grace_s: float = 15.0) -> None:
        self.children, self.env, self.grace_s = children, env, grace_s
        self._stopping = False

    def start(self) -> None:
        os.umask(0o077)  # the children's files (database, videos, logs) are the owner's alone
        for c in self.children:
            self._spawn(c)

    def _spawn(self, c: Child) -> None:
        # A process group of its own: the terminal's Ctrl-C reaches only us, and we stop the
        # children in order instead of all of them racing.
        c.proc = subprocess.Popen(c.argv, env=self.env, start_new_session=True)
        c.started, c.restart_at = time.monotonic(), None

    def _on_signal(self, signum, _frame) -> None:
        self._stopping = True

    def _child_exited(self, c: Child, rc: int) -> int | None:
        """Schedule a restart; return an exit code when the child is given up on."""
        ran = time.monotonic() - c.started
        try:  # what the child left behind (a worker's pool processes) goes with it
            os.killpg(c.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        c.quick_deaths = c.quick_deaths + 1 if ran < HEALTHY_RUN_S else 0
        if c.quick_deaths >= MAX_QUICK_DEATHS:
            print(
                f"demoat: {c.name} exited with status {rc} {c.quick_deaths} times right after starting; "
                "stopping the rest",
                file=sys.stderr,
            )
            return rc or 1
        pause = min(30.0, 2.0**c.quick_deaths)
        print(f"demoat: {c.name} exited with status {rc}; starting it again in {pause:.0f} s", file=sys.stderr)
        c.proc, c.restart_at = None, time.monotonic() + pause
        return None

    def wait(self) -> int:
        signal.signal(signal.SIGINT, self._on_signal)
        signal.signal(signal.SIGTERM, self._on_signal)
        code = 0
        while not self._stopping:
            for c in self.children:
                if c.proc is None:
                    if c.restart_at is not None and time.monotonic() >= c.restart_at:
                        self._spawn(c)
                    continue
                rc = c.proc.poll()
                if rc is not None:
                    given_up = self._child_exited(c, rc)
                    if given_up is not None:
                        code, self._stopping = given_up, True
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
