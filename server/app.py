"""The FastAPI application: the API under /api, metrics at /metrics, the web app under /."""

from __future__ import annotations

import asyncio
from contextlib import asynccontextmanager
from pathlib import Path

import structlog
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from sqlalchemy.exc import DataError
from starlette.exceptions import HTTPException as StarletteHTTPException

from server.api.routes import (
    auth,
    datasets,
    demos,
    devices,
    finger_models,
    health,
    jobs,
    labels,
    pages,
    policies,
    review,
    robots,
    uploads,
    users,
    viewer,
)
from server.logs import configure_logging
from server.metrics import registry
from server.middleware import (
    BodyLimitMiddleware,
    CanonicalPathMiddleware,
    RequestLogMiddleware,
    SecurityHeadersMiddleware,
)
from server.queue import sweeper_loop
from server.settings import get_settings
from server.viewer import registry as viewer_registry

WEB_DIR = Path(__file__).resolve().parent.parent / "web"
log = structlog.get_logger("demoat.app")


@asynccontextmanager
async def lifespan(app: FastAPI):
    # queued pipeline chains, stages whose worker died, expired uploads (server/queue.py)
    sweeper = asyncio.create_task(sweeper_loop())
    yield
    sweeper.cancel()
    viewer_registry.close_all()  # the private viser servers of open 3D views


def create_app() -> FastAPI:
    settings = get_settings()
    configure_logging(settings.log_level, settings.log_json)
    app = FastAPI(
        title="DemoAT",
        version="0.1.0",
        description="Reacher-grabber demonstrations in, robot skills out.",
        openapi_url="/api/openapi.json",
        docs_url=None,  # /api/docs is served from web/static with Swagger UI's own files (server/api/routes/pages.py)
        redoc_url=None,
        lifespan=lifespan,
    )
    for module in (
        pages,
        health,
        auth,
        users,
        demos,
        review,
        viewer,
        uploads,
        devices,
        jobs,
        labels,
        finger_models,
        datasets,
        policies,
        robots,
    ):
        app.include_router(module.router)
    app.include_router(policies.jobs_router)
    app.include_router(robots.episodes_router)

    @app.get("/metrics", include_in_schema=False)
    def metrics() -> Response:
        return Response(generate_latest(registry), media_type=CONTENT_TYPE_LATEST)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's shape, with the raw input removed: it may be huge or hold a password.
        errors = [{k: v for k, v in e.items() if k not in ("input", "ctx", "url")} for e in exc.errors()]
        return JSONResponse({"detail": errors}, status_code=422)

    @app.exception_handler(DataError)
    @app.exception_handler(OverflowError)
    async def _out_of_range(request: Request, exc: Exception) -> JSONResponse:
        # a number beyond the database's 64-bit integers (ids, offsets) or text it cannot store
        return JSONResponse({"detail": "A value in the request is out of range or not storable"}, status_code=422)

    @app.exception_handler(Exception)
    async def _unhandled(request: Request, exc: Exception) -> JSONResponse:
        log.exception("http.unhandled", path=request.url.path)
        return JSONResponse({"detail": "Internal error; the server log has the details"}, status_code=500)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        detail = exc.detail
        if exc.status_code == 404 and detail == "Not Found":
            detail = f"No such path: {request.url.path}"
        elif exc.status_code == 405:
            detail = f"{request.method} is not allowed on {request.url.path}"
        return JSONResponse({"detail": detail}, status_code=exc.status_code, headers=exc.headers)

    if (WEB_DIR / "static").is_dir():
        app.mount("/", StaticFiles(directory=WEB_DIR / "static", html=True), name="web")

    app.add_middleware(
        BodyLimitMiddleware,
        max_bytes=settings.max_request_bytes,
        max_upload_bytes=settings.max_upload_bytes,
        upload_routes=(
            ("POST", "/api/demos"),
            ("PATCH", "/api/uploads/"),
            ("POST", "/api/uploads"),
            ("POST", "/api/devices"),
            ("POST", "/api/devices/"),  # a calibration video (POST /api/devices/{id}/calibrations)
        ),
    )
    app.add_middleware(SecurityHeadersMiddleware)
    app.add_middleware(CanonicalPathMiddleware)
    app.add_middleware(RequestLogMiddleware)
    return app
