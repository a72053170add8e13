"""POST /api/robots refuses, with 422 and the allowed list, a controller whose host
DEMOAT_ROBOT_HOSTS does not allow, and sends it no request at all; a robot registered before the
setting was narrowed is reported offline with the same reason, and still never called."""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from robot.local_service import free_port


@pytest.fixture
def controller():
    """An HTTP server on loopback that answers like a sim controller and counts what it is asked."""
    calls: list[str] = []

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 - http.server's name
            calls.append(self.path)
            body = json.dumps({"driver": "sim", "armed": False, "task": "push"}).encode()
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    server = ThreadingHTTPServer(("127.0.0.1", free_port()), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{server.server_port}", calls
    server.shutdown()
    server.server_close()


def test_a_robot_outside_the_allowed_hosts_is_refused_and_never_called(client, people, controller, monkeypatch):
    from server.settings import get_settings

    url, calls = controller
    admin = people["admin"]
    body = {"name": "arm-1", "url": url, "driver": "sim", "token": "t" * 16}

    for far in ("http://169.254.169.254/latest", "http://8.8.8.8:8765"):
        r = client.post("/api/robots", headers=admin.headers, json={**body, "url": far})
        assert r.status_code == 422, r.text
        assert "DEMOAT_ROBOT_HOSTS (127.0.0.0/8, ::1, 10.0.0.0/8" in r.json()["detail"]

    r = client.post("/api/robots", headers=admin.headers, json=body)  # loopback: allowed by default
    assert r.status_code == 201, r.text
    assert calls == ["/api/status"]
    rid = r.json()["id"]

    monkeypatch.setattr(get_settings(), "robot_hosts", ("10.0.0.0/8",))
    r = client.post("/api/robots", headers=admin.headers, json={**body, "name": "arm-2"})
    assert r.status_code == 422
    assert r.json()["detail"] == (
        "Cannot register arm-2: the server will not call 127.0.0.1: robot URLs may only name hosts in "
        "DEMOAT_ROBOT_HOSTS (10.0.0.0/8). An admin of this server can add it there."
    )
    got = client.get(f"/api/robots/{rid}", headers=admin.headers).json()  # registered before: offline, why
    assert got["online"] is False and "will not call 127.0.0.1" in got["status"]["error"]
    assert client.post(f"/api/robots/{rid}/arm", headers=admin.headers).status_code == 503
    assert calls == ["/api/status"]  # nothing more reached the controller
    assert [x["name"] for x in client.get("/api/robots", headers=admin.headers).json()] == ["arm-1"]
