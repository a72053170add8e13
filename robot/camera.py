"""The robot's camera: OpenCV capture, newest frame first, each frame with its capture time.

A reader thread keeps only the latest frame, so an observation is never a stale frame from the
driver's buffer; its stamp is taken when the frame arrived (``time.monotonic()``) and is what the
control loop stamps actions from.

Example::

    cam = OpenCVCamera(0, 640, 480)
    cam.open()
    rgb, stamp, wall_time = cam.read()
    cam.close()
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np


class Camera(Protocol):
    def open(self) -> None: ...

    def read(self) -> tuple[np.ndarray, float, float]: ...

    def close(self) -> None: ...


class CameraError(RuntimeError):
    pass


def _cv2_capture(device: int | str) -> Any:
    import cv2

    return cv2.VideoCapture(device)


class OpenCVCamera:
    def __init__(
        self,
        device: int | str = 0,
        width: int = 640,
        height: int = 480,
        timeout_s: float = 1.0,
        capture_factory: Callable[[int | str], Any] | None = None,
    ) -> None:
        self.device, self.width, self.height, self.timeout_s = device, width, height, timeout_s
        self._factory = capture_factory or _cv2_capture
        self._cap: Any = None
        self._latest: tuple[np.ndarray, float, float] | None = None
        self._fresh = threading.Condition()
        self._running = False
        self._thread: threading.Thread | None = None

    def open(self) -> None:
        import cv2

        self._cap = self._factory(self.device)
        if not self._cap.isOpened():
            raise CameraError(f"camera {self.device!r} did not open")
        self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
        self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
        self._running = True
        self._thread = threading.Thread(target=self._reader, name="camera", daemon=True)
        self._thread.start()

    def _reader(self) -> None:
        import cv2

        while self._running:
            ok, bgr = self._cap.read()
            stamp, wall = time.monotonic(), time.time()
            if not ok:
                time.sleep(0.005)
                continue
            with self._fresh:
                self._latest = (cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), stamp, wall)
                self._fresh.notify_all()

    def read(self) -> tuple[np.ndarray, float, float]:
        """The newest frame (RGB), its monotonic capture time and wall-clock time."""
        with self._fresh:
            if self._latest is None and not self._fresh.wait_for(lambda: self._latest is not None, self.timeout_s):
                raise CameraError(f"no frame from camera {self.device!r} within {self.timeout_s} s")
            return self._latest

    def close(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._cap is not None:
            self._cap.release()
            self._cap = None
