"""The 3D view behind our auth: viewer sessions, viser's client page, and its websocket relay.

See server/viewer.py for the design. The page asks for a session, embeds ``/viewer/{sid}/`` and
polls ``GET /api/viewer/{sid}`` for frustum clicks; its scrubber posts ``/select``.
"""

from __future__ import annotations

import asyncio
import gzip
import time
from functools import lru_cache
from pathlib import Path
from urllib.parse import urlsplit

import websockets
from fastapi import APIRouter, HTTPException, Request, Response, WebSocket, status
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool

from server.api.deps import SESSION_COOKIE, AnnotatorUser, SessionDep, SettingsDep, cookie_user
from server.api.routes.demos import visible_demo
from server.api.schemas import Strict
from server.models import ROLE_RANK, Role, User
from server.storage import get_blob_store
from server.timeline import TimelineMissing
from server.viewer import SECRET_HEADER, ViewerBusy, ViewerSession, registry

router = APIRouter(tags=["viewer"])
RECHECK_S = 3.0  # how often an open 3D view re-checks its page's session


class ViewerOut(BaseModel):
    id: str
    demo_id: int | None = Field(description="the demo shown; None for an evaluation episode's view")
    episode_id: int | None = Field(default=None, description="the evaluation episode shown, if one is")
    url: str = Field(description="embed this page (viser's client); it connects back through our relay")
    frustums: int
    points: int
    clients: int = Field(description="viser clients connected now")
    selected: int | None = Field(description="the frame last selected, in the view or on the page")
    selected_by: str
    seq: int = Field(description="increases with every selection")
    legend: dict[str, list] = Field(
        description="the view's colours as RGB: time (first to last frame), flagged, selected"
    )


class SelectIn(Strict):
    frame: int = Field(ge=0)


def viewer_out(s: ViewerSession) -> dict:
    """A view's state as the API shows it (demo and evaluation-episode views alike)."""
    return {**s.state(), "episode_id": s.episode_id, "url": f"/viewer/{s.id}/"}


def _session_for(sid: str, user: User) -> ViewerSession:
    s = registry.get(sid)
    rank = ROLE_RANK[user.role]
    if s is None or rank < ROLE_RANK[Role(s.role)] or (s.user_id != user.id and rank < ROLE_RANK[Role.admin]):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"No 3D view {sid!r} (it may have been closed when idle)")
    return s


@router.post("/api/demos/{demo_id}/viewer", response_model=ViewerOut, status_code=status.HTTP_201_CREATED)
def open_viewer(demo_id: int, user: AnnotatorUser, db: SessionDep, settings: SettingsDep) -> dict:
    """Start a private 3D view of this demo for the caller's page."""
    demo = visible_demo(db, user, demo_id)
    try:
        is_admin = ROLE_RANK[user.role] >= ROLE_RANK[Role.admin]
        return viewer_out(
            registry.open(
                get_blob_store(settings.storage_dir), demo.id, user.id, demo.quality.get("flags"), is_admin=is_admin
            )
        )
    except TimelineMissing as e:
        raise HTTPException(status.HTTP_409_CONFLICT, f"Demo {demo_id} has not been reconstructed yet") from e
    except ViewerBusy as e:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, str(e)) from e


@router.get("/api/viewer/{sid}", response_model=ViewerOut)
def viewer_state(sid: str, user: AnnotatorUser) -> dict:
    return viewer_out(_session_for(sid, user))


@router.post("/api/viewer/{sid}/select", response_model=ViewerOut)
def viewer_select(sid: str, body: SelectIn, user: AnnotatorUser) -> dict:
    """The page's scrubber moved: highlight that frame's frustum."""
    s = _session_for(sid, user)
    s.select(body.frame, "page")
    return viewer_out(s)


@router.delete("/api/viewer/{sid}", status_code=status.HTTP_204_NO_CONTENT)
def close_viewer(sid: str, user: AnnotatorUser) -> None:
    _session_for(sid, user)
    registry.close(sid)


@lru_cache(maxsize=1)
def _client_page() -> tuple[bytes, bytes]:
    import viser

    raw = (Path(viser.__file__).resolve().parent / "client" / "build" / "index.html").read_bytes()
    return raw, gzip.compress(raw, 6)


@router.get("/viewer/{sid}/", response_class=Response)
def viewer_page(sid: str, request: Request, user: AnnotatorUser) -> Response:
    """viser's own client, served by us so its websocket comes back to our relay."""
    _session_for(sid, user)
    raw, packed = _client_page()
    headers = {"Cache-Control": "private, max-age=3600"}
    if "gzip" in request.headers.get("accept-encoding", ""):
        return Response(packed, media_type="text/html", headers={**headers, "Content-Encoding": "gzip"})
    return Response(raw, media_type="text/html", headers=headers)


@router.websocket("/viewer/{sid}")
async def viewer_socket(websocket: WebSocket, sid: str) -> None:
    """Relay between the browser's viser client and the session's private viser server."""
    user = await run_in_threadpool(cookie_user, websocket.cookies.get(SESSION_COOKIE))
    session = registry.get(sid)
    origin = websocket.headers.get("origin")
    foreign = origin is not None and urlsplit(origin).netloc != websocket.headers.get("host")
    if (
        foreign
        or user is None
        or session is None
        or ROLE_RANK[user.role] < ROLE_RANK[Role(session.role)]
        or (session.user_id != user.id and ROLE_RANK[user.role] < ROLE_RANK[Role.admin])
    ):
        await websocket.close(code=1008)  # before accept: the handshake is refused (HTTP 403)
        return
    proto = next((p for p in websocket.scope.get("subprotocols", []) if p.startswith("viser-v")), None)
    cookie = websocket.cookies.get(SESSION_COOKIE)
    async with websockets.connect(
        f"ws://127.0.0.1:{session.port}",
        subprotocols=[proto] if proto else None,
        additional_headers={SECRET_HEADER: session.secret},
        max_size=None,
        compression=None,
        open_timeout=10,
    ) as upstream:
        await websocket.accept(subprotocol=proto)

        async def to_browser() -> None:
            async for msg in upstream:
                session.last_seen = time.monotonic()
                if isinstance(msg, bytes):
                    await websocket.send_bytes(msg)
                else:
                    await websocket.send_text(msg)

        async def to_viewer() -> None:
            while True:
                msg = await websocket.receive()
                if msg["type"] == "websocket.disconnect":
                    return
                if msg.get("bytes") is not None:
                    await upstream.send(msg["bytes"])
                elif msg.get("text") is not None:
                    await upstream.send(msg["text"])

        async def still_logged_in() -> None:
            # a logout (or a revoked session, a lowered role) ends the stream within a few seconds
            while True:
                await asyncio.sleep(RECHECK_S)
                u = await run_in_threadpool(cookie_user, cookie)
                if u is None or ROLE_RANK[u.role] < ROLE_RANK[Role(session.role)] or registry.get(sid) is None:
                    return

        tasks = [
            asyncio.create_task(to_browser()),
            asyncio.create_task(to_viewer()),
            asyncio.create_task(still_logged_in()),
        ]
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
    try:
        await websocket.close()
    except RuntimeError:
        pass  # already closed by the browser
