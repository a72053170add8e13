from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from server.api.deps import SessionDep, SettingsDep
from server.api.schemas import HealthOut
from server.health import health

router = APIRouter(prefix="/api", tags=["health"])


@router.get("/health", response_model=HealthOut, responses={503: {"model": HealthOut}})
def get_health(db: SessionDep, settings: SettingsDep) -> JSONResponse:
    """Database, broker, storage and live workers; 503 when any of them is down."""
    report = health(db, settings)
    return JSONResponse(report.model_dump(mode="json"), status_code=200 if report.status == "ok" else 503)
