"""ASGI middleware: request ids and logs, metrics, and request body limits."""

from __future__ import annotations

import time
import uuid

import structlog
from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.metrics import http_latency, http_requests

log = structlog.get_logger("demoat.http")


async def _send_error(send: Send, status: int, detail: str) -> None:
    import json

    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())],
        }
    )
    await send({"type": "http.response.body", "body": body})


class BodyTooLarge(HTTPException):
    """Raised from ``receive``; an HTTPException, so body parsers pass it on as a 413."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"Request body over the {limit}-byte limit")


class BodyLimitMiddleware:
    """413 for bodies over the limit, whether announced by Content-Length or streamed in chunks.

    Upload routes (method and path, or path prefix ending in ``/``) get the larger upload limit.
    """

    def __init__(
        self, app: ASGIApp, max_bytes: int, max_upload_bytes: int, upload_routes: tuple[tuple[str, str], ...] = ()
    ) -> None:
        self.app, self.max_bytes, self.max_upload_bytes = app, max_bytes, max_upload_bytes
        self.upload_routes = upload_routes

    def _is_upload(self, method: str, path: str) -> bool:
        return any(
            method == m and (path == p or (p.endswith("/") and path.startswith(p))) for m, p in self.upload_routes
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        upload = self._is_upload(scope["method"], scope["path"])
        limit = self.max_upload_bytes if upload else self.max_bytes
        headers = dict(scope.get("headers") or [])
        length = headers.get(b"content-length")
        if length is not None:
            try:
                announced = int(length)
            except ValueError:
                return await _send_error(send, 400, "Content-Length is not a number")
            if announced > limit:
                return await _send_error(send, 413, f"Request body over the {limit}-byte limit")
        seen = 0
        started = False

        async def limited_receive() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise BodyTooLarge(limit)
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyTooLarge as e:
            if not started:
                await _send_error(send, 413, e.detail)


class RequestLogMiddleware:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        request_id = uuid.uuid4().hex[:16]
        structlog.contextvars.bind_contextvars(request_id=request_id)
        start = time.perf_counter()
        status = 500

        async def send_with_id(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
                message.setdefault("headers", [])
                message["headers"] = [*message["headers"], (b"x-request-id", request_id.encode())]
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        finally:
            elapsed = time.perf_counter() - start
            route = scope.get("route")
            template = getattr(route, "path", None) or ("static" if status < 400 else "unmatched")
            http_requests.labels(scope["method"], template, str(status)).inc()
            http_latency.labels(scope["method"], template).observe(elapsed)
            log.info(
                "http.request",
                method=scope["method"],
                path=scope["path"],
                route=template,
                status=status,
                ms=round(elapsed * 1000, 1),
            )
            structlog.contextvars.unbind_contextvars("request_id")


# The pages' policy: everything from this origin (labs are offline, nothing from a CDN), no
# framing by other sites, no plugins. viser's client (under /viewer/) is one self-unpacking page
# that evaluates its own code; it gets only the framing and plugin rules.
PAGE_CSP = (
    "default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; script-src 'self'; "
    "connect-src 'self'; worker-src 'self' blob:; font-src 'self' data:; object-src 'none'; "
    "base-uri 'self'; form-action 'self'; frame-ancestors 'self'"
)
VIEWER_CSP = "object-src 'none'; base-uri 'self'; frame-ancestors 'self'"
SECURITY_HEADERS = [
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"SAMEORIGIN"),
    (b"referrer-policy", b"same-origin"),
]


class SecurityHeadersMiddleware:
    """CSP, X-Frame-Options and X-Content-Type-Options on every HTTP response."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        csp = (VIEWER_CSP if scope["path"].startswith("/viewer/") else PAGE_CSP).encode()

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                present = {k.lower() for k, _ in message.get("headers", [])}
                extra = [(k, v) for k, v in [*SECURITY_HEADERS, (b"content-security-policy", csp)] if k not in present]
                message["headers"] = [*message.get("headers", []), *extra]
            await send(message)

        await self.app(scope, receive, send_with_headers)


class CanonicalPathMiddleware:
    """One spelling per path: ``//review.html``, ``/./review.html`` or ``/review.html/`` would reach
    the static files around the guarded page routes. A page (GET or HEAD) is redirected to the
    canonical path, where the guard applies; anything else, and every API path, gets 404."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    @staticmethod
    def canonical(path: str) -> str:
        import posixpath

        clean = posixpath.normpath("/" + path.lstrip("/").replace("\\", "/")) if path else "/"
        clean = "/" + clean.lstrip("/")
        if path.endswith("/") and clean != "/" and not clean.endswith(".html"):
            clean += "/"  # a directory (the viewer's /viewer/{sid}/ page); "/review.html/" is the page
        return clean

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        path = scope["path"]
        clean = self.canonical(path)
        if clean == path:
            return await self.app(scope, receive, send)
        if scope["method"] not in ("GET", "HEAD") or clean.startswith("/api/"):
            # the API has one spelling per resource; "..", "//" and friends are simply not found
            return await _send_error(send, 404, f"No such path: {path[:200]}")
        from urllib.parse import quote

        location = quote(clean) + (("?" + scope["query_string"].decode("latin-1")) if scope.get("query_string") else "")
        await send(
            {
                "type": "http.response.start",
                "status": 308,
                "headers": [(b"location", location.encode()), (b"content-length", b"0")],
            }
        )
        await send({"type": "http.response.body", "body": b""})
