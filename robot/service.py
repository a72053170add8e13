"""The robot controller service: an HTTP API over one robot (FastAPI; its own process).

Every route but ``GET /api/health`` and ``POST /api/estop`` needs ``Authorization: Bearer
<token>``: the service moves hardware, so a wrong or missing token is answered 401 before anything
else happens. The e-stop takes no token on purpose: stopping is always allowed. Errors have
FastAPI's one shape, ``{"detail": "<what to do about it>"}``. The routes are listed in
docs/robot.md.

Example::

    app = create_app(ServiceConfig(driver="sim", token="s3cret", episodes_dir=Path("episodes")))
    uvicorn.run(app, host="127.0.0.1", port=8765)
"""

from __future__ import annotations

import secrets
from contextlib import asynccontextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from fastapi import Depends, FastAPI, HTTPException, Request
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import BaseModel, Field

from core.action import MAX_ENSEMBLE_MEMBERS, TEST_CROPS
from robot.controller import Controller, Refusal
from robot.drivers import make_robot
from robot.recording import FILES, VIDEO


@dataclass
class ServiceConfig:
    driver: str = "sim"
    token: str = ""
    robot: dict[str, Any] = field(default_factory=dict)  # the driver's config fields
    episodes_dir: Path = Path("robot-episodes")
    policy_cache: Path = Path("robot-policy-cache")
    client_timeout_s: float = 30.0
    torch_threads: int | None = 1  # inference threads for checkpoints (None: torch's default)
    host: str = "127.0.0.1"
    port: int = 8765


class PolicySource(BaseModel):
    kind: Literal["checkpoint", "replay", "constant", "ensemble"] = "checkpoint"
    path: str | None = Field(None, description="a folder on the robot's computer")
    url: str | None = Field(None, description="http(s) URL of the policy (an archive of the folder)")
    sha256: str | None = Field(None, description="the URL's expected sha256 (required with url)")
    action: list[float] | None = Field(None, description="constant policies: the 10-vector")
    members: list[PolicySource] | None = Field(
        None,
        max_length=MAX_ENSEMBLE_MEMBERS,
        description="ensembles: checkpoint sources (path, or url and sha256) whose mean action is taken",
    )
    test_crops: Literal[TEST_CROPS] = Field(  # type: ignore[valid-type]
        1,
        description="checkpoints and ensembles: act on the mean action of this many crops of each frame "
        "(1 the centre, as trained; 5 the centre and the corners; 9 a 3×3 grid)",
    )
    step_m: float | None = None
    task: str | None = None
    action_layout: list[str] | None = None


class EpisodeRequest(BaseModel):
    policy: PolicySource
    task: str | None = Field(None, description="must match the policy's task (and a simulated robot's scene)")
    seed: int | None = Field(None, description="simulation: the scene's seed")
    split: str = Field("heldout", description="simulation: train or heldout rooms and objects")
    max_steps: int = Field(200, ge=1, le=100000)
    step_length_m: float | None = Field(None, gt=0, description="default: the policy's median metric step")
    min_step_norm: float | None = Field(
        None, ge=0, le=1, description="lengthen shorter predicted translations to this (normalised units)"
    )
    mode: Literal["stepwise", "streaming"] = "stepwise"
    rate_hz: float = Field(10.0, ge=0.5, le=100)
    gripper_close: float = Field(0.6, ge=0, le=1)
    gripper_open: float = Field(0.4, ge=0, le=1)
    start_from_policy: bool = True
    record_video: bool = True
    client_timeout_s: float | None = Field(None, gt=0, description="stop safely when not polled for this long")


class Operator(BaseModel):
    operator: str = "operator"


def create_app(config: ServiceConfig, controller: Controller | None = None) -> FastAPI:
    if not config.token:
        raise ValueError("the robot service needs a token: it moves hardware")
    if controller is None:
        robot = make_robot(config.driver, config.robot)
        controller = Controller(
            robot, config.episodes_dir, config.policy_cache, config.client_timeout_s, config.torch_threads
        )

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        controller.open()
        try:
            yield
        finally:
            controller.close()

    app = FastAPI(
        title="DemoAT robot controller",
        lifespan=lifespan,
        description="Closed-loop episodes on one robot: arm, e-stop, run policies, fetch records.",
    )
    app.state.controller = controller
    bearer = HTTPBearer(auto_error=False)

    def authorised(creds: HTTPAuthorizationCredentials | None = Depends(bearer)) -> None:
        if creds is None or not secrets.compare_digest(creds.credentials.encode(), config.token.encode()):
            raise HTTPException(
                401,
                "a valid bearer token is needed (Authorization: Bearer <token>)",
                headers={"WWW-Authenticate": "Bearer"},
            )

    Auth = Depends(authorised)

    @app.exception_handler(Refusal)
    async def refusal(_request: Request, exc: Refusal) -> JSONResponse:
        return JSONResponse({"detail": exc.message}, status_code=exc.status)

    @app.get("/api/health")
    def health() -> dict:
        return {"ok": True, "driver": controller.robot.name}

    @app.get("/api/status", dependencies=[Auth])
    def status() -> dict:
        return controller.status()

    @app.post("/api/arm", dependencies=[Auth])
    def arm(body: Operator | None = None) -> dict:
        return controller.arm((body or Operator()).operator)

    @app.post("/api/disarm", dependencies=[Auth])
    def disarm(body: Operator | None = None) -> dict:
        return controller.disarm((body or Operator()).operator)

    @app.post("/api/estop")
    def estop(body: Operator | None = None) -> dict:
        return controller.estop((body or Operator()).operator)

    @app.post("/api/reset", dependencies=[Auth])
    def reset(body: Operator | None = None) -> dict:
        return controller.reset((body or Operator()).operator)

    @app.post("/api/episodes", dependencies=[Auth], status_code=202)
    def start_episode(body: EpisodeRequest) -> dict:
        request = body.model_dump()
        request["policy"] = {k: v for k, v in request["policy"].items() if v is not None}
        return controller.start_episode(request)

    @app.get("/api/episodes", dependencies=[Auth])
    def list_episodes() -> list[dict]:
        return controller.list_episodes()

    @app.get("/api/episodes/{run_id}", dependencies=[Auth])
    def episode(run_id: str) -> dict:
        return controller.episode(run_id)

    @app.post("/api/episodes/{run_id}/heartbeat", dependencies=[Auth])
    def heartbeat(run_id: str) -> dict:
        return controller.heartbeat(run_id)

    @app.post("/api/episodes/{run_id}/stop", dependencies=[Auth])
    def stop_episode(run_id: str) -> dict:
        return controller.stop_episode(run_id)

    @app.get("/api/episodes/{run_id}/log", dependencies=[Auth])
    def log(run_id: str) -> dict:
        return controller.log(run_id)

    @app.get("/api/episodes/{run_id}/video", dependencies=[Auth])
    def video(run_id: str) -> FileResponse:
        return _file(controller, run_id, VIDEO)

    @app.get("/api/episodes/{run_id}/files/{name}", dependencies=[Auth])
    def episode_file(run_id: str, name: str) -> FileResponse:
        return _file(controller, run_id, name)

    @app.get("/api/camera.jpg", dependencies=[Auth])
    def camera() -> Response:
        import cv2

        rgb = controller.camera_image()
        ok, jpg = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 85])
        if not ok:
            raise HTTPException(500, "could not encode the camera frame")
        return Response(jpg.tobytes(), media_type="image/jpeg", headers={"Cache-Control": "no-store"})

    return app


def _file(controller: Controller, run_id: str, name: str) -> FileResponse:
    if name not in FILES:
        raise HTTPException(404, f"an episode has the files {list(FILES)}")
    path = controller.folder(run_id) / name
    if not path.exists():
        raise HTTPException(404, f"episode {run_id} has no {name} (yet)")
    media = {"video.mp4": "video/mp4", "summary.json": "application/json", "events.json": "application/json"}
    return FileResponse(path, media_type=media.get(name, "text/plain"))
