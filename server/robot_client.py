"""Talking to a robot controller service (robot/service.py, docs/robot.md) over HTTP: the API uses
it for a robot's status, arming and the e-stop; the deployment job for its episodes. Short
timeouts: a controller that does not answer is reported as offline, never waited on. Only hosts
that ``DEMOAT_ROBOT_HOSTS`` allows are called (server/robot_hosts.py), every time: a robot
registered before the setting was narrowed is reported unavailable, with the reason.

Example::

    ctl = RobotClient("http://robot:8765", token)
    ctl.status()["armed"]
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import httpx

from server.robot_hosts import RobotHostRefused, RobotHosts


class RobotUnavailable(RuntimeError):
    """The controller did not answer (offline, wrong address) or refused the token."""


class RobotRefused(RuntimeError):
    """The controller answered with a refusal (disarmed, faulted, busy, a mismatched policy…)."""

    def __init__(self, status: int, detail: str) -> None:
        super().__init__(detail)
        self.status, self.detail = status, detail


class RobotClient:
    def __init__(self, url: str, token: str, timeout_s: float = 5.0) -> None:
        self.url, self.token, self.timeout_s = url.rstrip("/"), token, timeout_s

    def check_host(self) -> None:
        """RobotHostRefused when ``DEMOAT_ROBOT_HOSTS`` does not allow this controller's host."""
        from server.settings import get_settings

        RobotHosts.parse(get_settings().robot_hosts).check(self.url)

    def _call(self, method: str, path: str, json: dict | None = None, timeout_s: float | None = None) -> httpx.Response:
        try:
            self.check_host()
        except RobotHostRefused as e:
            raise RobotUnavailable(str(e)) from e
        try:
            r = httpx.request(
                method,
                f"{self.url}{path}",
                json=json,
                timeout=timeout_s or self.timeout_s,
                headers={"Authorization": f"Bearer {self.token}"},
            )
        except (httpx.HTTPError, httpx.InvalidURL, ValueError) as e:  # ValueError: a URL httpx cannot use
            raise RobotUnavailable(f"the robot controller at {self.url} does not answer ({type(e).__name__})") from e
        if r.status_code == 401:
            raise RobotUnavailable(f"the robot controller at {self.url} refused our token: register it again")
        if r.status_code >= 400:
            try:
                detail = r.json().get("detail", r.text)
            except ValueError:
                detail = r.text
            raise RobotRefused(r.status_code, str(detail))
        return r

    def _json(self, method: str, path: str, json: dict | None = None, timeout_s: float | None = None) -> Any:
        return self._call(method, path, json, timeout_s).json()

    def status(self) -> dict:
        return self._json("GET", "/api/status")

    def arm(self, operator: str) -> dict:
        return self._json("POST", "/api/arm", {"operator": operator})

    def disarm(self, operator: str) -> dict:
        return self._json("POST", "/api/disarm", {"operator": operator})

    def estop(self, operator: str) -> dict:
        return self._json("POST", "/api/estop", {"operator": operator})

    def reset(self, operator: str) -> dict:
        return self._json("POST", "/api/reset", {"operator": operator})

    def start_episode(self, request: dict) -> dict:
        # the controller fetches and loads the policy (each member of an ensemble) before it answers
        members = len((request.get("policy") or {}).get("members") or []) or 1
        return self._json("POST", "/api/episodes", request, timeout_s=max(self.timeout_s, 120.0 * members))

    def episode(self, episode_id: str) -> dict:
        """The episode's view; asking renews the controller's lease on it (it stops if nobody asks)."""
        return self._json("GET", f"/api/episodes/{episode_id}")

    def run_episode(self, request: dict, poll_s: float = 1.0, on_poll: Callable[[dict], None] | None = None) -> dict:
        """Start an episode and ask about it every ``poll_s`` (which keeps its lease) until it
        ends; its last view, with ``result`` (the episode's summary). ``on_poll(view)`` runs after
        each answer while it runs; when it raises, the episode is stopped and the error passes on."""
        view = self.start_episode(request)
        while view["state"] == "running":
            time.sleep(poll_s)
            if on_poll is not None:
                try:
                    on_poll(view)
                except BaseException:
                    self.stop_episode(view["id"])
                    raise
            view = self.episode(view["id"])
        return view

    def stop_episode(self, episode_id: str) -> dict:
        return self._json("POST", f"/api/episodes/{episode_id}/stop", timeout_s=60.0)

    def episode_file(self, episode_id: str, name: str) -> bytes:
        return self._call("GET", f"/api/episodes/{episode_id}/files/{name}", timeout_s=60.0).content

    def camera_jpeg(self) -> bytes:
        return self._call("GET", "/api/camera.jpg").content
