"""A trivial but real job: proves that API, broker, worker and database talk to each other."""

from __future__ import annotations

import socket
import time
from typing import Any, Protocol


class Reporter(Protocol):
    def progress(self, fraction: float, message: str | None = None) -> None: ...
    def log(self, message: str, level: str = "info") -> None: ...


def run(params: dict[str, Any], report: Reporter) -> dict[str, Any]:
    """Sum the squares 0..n-1 in ``steps`` slices, reporting progress after each.

    ``fail`` makes it raise (to exercise failure reporting); ``sleep_s`` slows each step.
    """
    n = int(params.get("n", 1000))
    steps = max(1, int(params.get("steps", 4)))
    total = 0
    for i in range(steps):
        lo, hi = n * i // steps, n * (i + 1) // steps
        total += sum(k * k for k in range(lo, hi))
        time.sleep(float(params.get("sleep_s", 0.0)))
        report.progress((i + 1) / steps, f"step {i + 1}/{steps}")
    if params.get("fail"):
        raise ValueError("self-test asked to fail")
    report.log(f"sum of squares below {n} is {total}")
    return {"n": n, "sum_of_squares": total, "worker": socket.gethostname()}
