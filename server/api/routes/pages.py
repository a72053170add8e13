"""Pages that need a role: served only to users who hold it (the API checks again on every call).

Without a session the browser is sent to log in and come back; with too low a role it gets a 403
page instead of a dashboard that would fail on every request.
"""

from __future__ import annotations

from pathlib import Path
from urllib.parse import quote

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, HTMLResponse, RedirectResponse, Response

from server.api.deps import SESSION_COOKIE, cookie_user
from server.models import ROLE_RANK, Role

STATIC = Path(__file__).resolve().parents[3] / "web" / "static"
router = APIRouter(include_in_schema=False)

# The header (web/src/header.ts) fills in the pages this user may open, who is logged in, and logout.
NOT_FOR_YOUR_ROLE = (
    "<!doctype html><html lang=en><meta charset=utf-8>"
    "<meta name=viewport content='width=device-width, initial-scale=1'>"
    "<title>DemoAT · Not for your role</title><link rel=stylesheet href=/style.css>"
    "<header><a href=/ class=brand>DemoAT</a><span id=who></span></header>"
    "<main><h1>Not for your role</h1><p>This page is for {need}s; you are logged in as a {role}. "
    "The pages you can open are in the menu above; an admin can change your role.</p></main>"
    "<script type=module src=/dist/header.js></script></html>"
)

# page → least role
GUARDED = {
    "devices.html": Role.demonstrator,  # a device's demonstrator calibrates it; the page says who may
    "review.html": Role.annotator,
    "demo.html": Role.annotator,
    "label.html": Role.annotator,
    "datasets.html": Role.admin,
    "policies.html": Role.admin,
    "robots.html": Role.admin,
    "results.html": Role.admin,
    "jobs.html": Role.admin,
    "users.html": Role.admin,
    "files.html": Role.admin,
}


def guarded_page(request: Request, page: str) -> Response:
    user = cookie_user(request.cookies.get(SESSION_COOKIE))
    role = user.role if user is not None else None
    if role is None:
        target = quote(f"/{page}" + (f"?{request.url.query}" if request.url.query else ""), safe="")
        return RedirectResponse(f"/?next={target}", status_code=303)
    need = GUARDED[page]
    if ROLE_RANK[role] < ROLE_RANK[need]:
        return HTMLResponse(NOT_FOR_YOUR_ROLE.format(need=need.value, role=role.value), status_code=403)
    return FileResponse(STATIC / page, headers={"Cache-Control": "no-store"})


def _serve(page: str):
    def serve(request: Request) -> Response:
        return guarded_page(request, page)

    return serve


for _page in GUARDED:
    router.add_api_route(f"/{_page}", _serve(_page), methods=["GET"])


@router.get("/api/docs")
def api_docs() -> FileResponse:
    """Swagger UI over /api/openapi.json, every asset from this server: labs are often offline."""
    return FileResponse(STATIC / "api-docs.html")
