"""Issue 11, item 8: a 3D view's private viser server answers only our relay; an open view stops
after logout; one annotator cannot take every viewer slot, and admins are never locked out."""

from __future__ import annotations

import asyncio
import time

import httpx
import pytest
import websockets


def _cookie(base: str, person) -> str:
    r = httpx.post(f"{base}/api/auth/login", json={"username": person.username, "password": person.password})
    assert r.status_code == 200, r.text
    return r.cookies["demoat_session"]


def _proto() -> list[str]:
    import viser

    return [f"viser-v{viser.__version__}"]


async def _receive(url: str, headers: dict, seconds: float = 2.0) -> int:
    async with websockets.connect(url, additional_headers=headers, subprotocols=_proto(), open_timeout=10) as ws:
        n = 0
        while True:
            try:
                n += len(await asyncio.wait_for(ws.recv(), timeout=seconds))
            except TimeoutError:
                return n


def test_the_viser_port_refuses_everyone_but_the_relay(live_server, people, processed_demo):
    from server.viewer import SECRET_HEADER, registry

    d = processed_demo()
    a = people["annotator"]
    view = httpx.post(f"{live_server}/api/demos/{d.id}/viewer", headers=a.headers, timeout=60).json()
    session = registry.get(view["id"])
    direct = f"ws://127.0.0.1:{session.port}"
    with pytest.raises(websockets.exceptions.InvalidStatus) as e:
        asyncio.run(_receive(direct, {}))
    assert e.value.response.status_code == 403
    with pytest.raises(websockets.exceptions.InvalidStatus):
        asyncio.run(_receive(direct, {SECRET_HEADER: "guess"}))
    assert httpx.get(f"http://127.0.0.1:{session.port}/", timeout=5).status_code == 403  # nor its HTTP files
    # the relay (with the page's session) still gets the whole scene
    relay = live_server.replace("http://", "ws://") + view["url"].rstrip("/")
    assert asyncio.run(_receive(relay, {"Cookie": f"demoat_session={_cookie(live_server, a)}"})) > 10_000


def test_an_open_view_stops_streaming_after_logout(live_server, people, processed_demo):
    d = processed_demo()
    a = people["annotator"]
    cookie = _cookie(live_server, a)
    view = httpx.post(f"{live_server}/api/demos/{d.id}/viewer", headers=a.headers, timeout=60).json()
    relay = live_server.replace("http://", "ws://") + view["url"].rstrip("/")

    async def scenario() -> float:
        async with websockets.connect(
            relay, additional_headers={"Cookie": f"demoat_session={cookie}"}, subprotocols=_proto(), open_timeout=10
        ) as ws:
            await asyncio.wait_for(ws.recv(), timeout=10)
            r = await asyncio.to_thread(
                httpx.post,
                f"{live_server}/api/auth/logout",
                cookies={"demoat_session": cookie},
                headers={"X-DemoAT-CSRF": "1"},
            )
            assert r.status_code == 204
            t = time.monotonic()
            with pytest.raises(websockets.exceptions.ConnectionClosed):
                while True:
                    await asyncio.wait_for(ws.recv(), timeout=15)
            return time.monotonic() - t

    assert asyncio.run(scenario()) < 10


def test_viewer_slots_per_user_and_admins_never_locked_out(live_server, people, processed_demo, db):
    from server.auth import create_user, issue_token
    from server.models import Role, TokenKind
    from server.settings import get_settings

    settings = get_settings()
    old = settings.max_viewers, settings.max_viewers_per_user
    settings.max_viewers, settings.max_viewers_per_user = 3, 2
    d = processed_demo()
    tokens = {}
    for name in ("ann-a", "ann-b"):
        u = create_user(db, name, Role.annotator, "pw-long-enough-1")
        tokens[name] = {"Authorization": f"Bearer {issue_token(db, u, TokenKind.api)[1]}"}
    db.commit()

    def open_view(headers):
        return httpx.post(f"{live_server}/api/demos/{d.id}/viewer", headers=headers, timeout=60)

    try:
        first = open_view(tokens["ann-a"]).json()["id"]
        second = open_view(tokens["ann-a"]).json()["id"]
        third = open_view(tokens["ann-a"])  # past the per-user cap: the own least recently used closes
        assert third.status_code == 201
        assert httpx.get(f"{live_server}/api/viewer/{first}", headers=tokens["ann-a"]).status_code == 404
        assert httpx.get(f"{live_server}/api/viewer/{second}", headers=tokens["ann-a"]).status_code == 200
        other = open_view(tokens["ann-b"])  # 3 of 3 taken now
        assert other.status_code == 201
        busy = open_view(people["annotator"].headers)
        assert busy.status_code == 503 and "open already" in busy.json()["detail"]
        r = open_view(people["admin"].headers)  # an admin always gets one: the least recently used closes
        assert r.status_code == 201
        from server.viewer import registry

        left = [sid for sid in (second, third.json()["id"], other.json()["id"]) if registry._sessions.get(sid)]
        assert len(left) == 2  # exactly one view (the least recently used) made room for the admin
    finally:
        settings.max_viewers, settings.max_viewers_per_user = old
        from server.viewer import registry

        registry.close_all()
