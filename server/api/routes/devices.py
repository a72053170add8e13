"""Recording devices: a tool and camera with its static mask and, when calibrated, intrinsics.

A device is calibrated from a short video of the printed board (``GET /api/devices/board.png``):
the video is stored, a worker job calibrates it, and only an accepted calibration replaces the
device's intrinsics — a refused one is kept as a record with its reason (docs/pipeline.md).
"""

from __future__ import annotations

import asyncio
import time
import uuid
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, File, Form, HTTPException, Query, Response, UploadFile, status
from sqlalchemy import select
from sqlalchemy.orm import selectinload
from starlette.concurrency import run_in_threadpool

from core.calibration_board import BOARD
from core.video import VideoError, probe
from server.api.deps import AdminUser, CurrentUser, SessionDep, SettingsDep
from server.api.schemas import CalibrationOut, DeviceOut
from server.db import get_sessionmaker
from server.models import CalibrationStatus, Device, DeviceCalibration, JobKind, Role, User, utcnow
from server.queue import BrokerUnavailable, launch_job
from server.settings import Settings
from server.storage import LocalBlobStore, get_blob_store

router = APIRouter(prefix="/api/devices", tags=["devices"])

MAX_WAIT_S = 300  # ?wait= lets a script (or a test) have the outcome in the answer
MAX_CALIBRATION_VIDEO_BYTES = 1 << 30  # a 10–20 s clip is tens of MB even in 4K


@router.get("", response_model=list[DeviceOut])
def list_devices(user: CurrentUser, db: SessionDep) -> list[Device]:
    # each device's demonstrator and calibrations in one query each, not one per device
    query = select(Device).options(selectinload(Device.demonstrator), selectinload(Device.calibrations))
    return list(db.execute(query.order_by(Device.name)).scalars())


@router.post("", response_model=DeviceOut, status_code=status.HTTP_201_CREATED)
def add_device(
    admin: AdminUser,
    db: SessionDep,
    settings: SettingsDep,
    name: Annotated[str, Form(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9_.-]+$")],
    width: Annotated[int, Form(ge=16, le=8192)],
    height: Annotated[int, Form(ge=16, le=8192)],
    intrinsics: Annotated[str | None, Form(description="PINHOLE 'fx,fy,cx,cy' at width×height")] = None,
    mask: Annotated[UploadFile | None, File(description="PNG, black where the tool is")] = None,
    demonstrator: Annotated[
        str | None, Form(max_length=64, description="username of who records with it (may calibrate it)")
    ] = None,
) -> Device:
    if db.execute(select(Device.id).where(Device.name == name)).first():
        raise HTTPException(status.HTTP_409_CONFLICT, f"Device {name!r} already exists")
    K = None
    if intrinsics:
        try:
            K = [float(v) for v in intrinsics.split(",")]
        except ValueError:
            K = None
        if K is None or len(K) != 4 or min(K[0], K[1]) <= 0:
            raise HTTPException(
                status.HTTP_422_UNPROCESSABLE_CONTENT, "intrinsics must be 'fx,fy,cx,cy' with fx, fy > 0"
            )
    person = None
    if demonstrator:
        person = db.execute(select(User).where(User.username == demonstrator)).scalar_one_or_none()
        if person is None:
            raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, f"There is no user {demonstrator!r}")
    device = Device(name=name, width=width, height=height, intrinsics=K, demonstrator=person)
    db.add(device)
    db.flush()
    if mask is not None:
        data = mask.file.read()
        if not data.startswith(b"\x89PNG"):
            db.rollback()
            raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, "The mask must be a PNG image")
        key = f"devices/{device.id}/mask.png"
        get_blob_store(settings.storage_dir).put(key, data)
        device.mask_key = key
    db.commit()
    return device


@router.get("/board.png", response_class=Response, responses={200: {"content": {"image/png": {}}}})
def calibration_board(user: CurrentUser) -> Response:
    """The ChArUco board calibration expects, to print at 100 % (A4 or Letter, landscape)."""
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, BOARD.dictionary))
    board = cv2.aruco.CharucoBoard((BOARD.squares_x, BOARD.squares_y), BOARD.square_mm, BOARD.marker_mm, dictionary)
    margin = round(BOARD.margin_mm * BOARD.print_px_per_mm)
    ok, png = cv2.imencode(".png", board.generateImage(BOARD.image_px, marginSize=margin, borderBits=1))
    w, h = BOARD.board_mm
    return Response(
        png.tobytes(),
        media_type="image/png",
        headers={
            "Content-Disposition": 'inline; filename="demoat-charuco-board.png"',
            "X-Board": f"ChArUco {BOARD.squares_x}x{BOARD.squares_y} squares of {BOARD.square_mm:g} mm, "
            f"markers {BOARD.marker_mm:g} mm, {BOARD.dictionary}, {w:g}x{h:g} mm",
            "Cache-Control": "max-age=3600",
        },
    )


def _device_for_calibration(db, device_id: int, user: User) -> Device:
    device = db.get(Device, device_id)
    if device is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"There is no device {device_id}")
    if user.role != Role.admin and device.demonstrator_id != user.id:
        raise HTTPException(
            status.HTTP_403_FORBIDDEN, f"Only an admin or device {device.name!r}'s demonstrator may calibrate it"
        )
    return device


def _start_calibration(device_id: int, user_id: int, file: UploadFile, settings: Settings) -> int:
    """Store the video and launch the job; returns the attempt's id (checks first: nothing half-stored)."""
    with get_sessionmaker()() as db:
        user = db.get(User, user_id)
        device = _device_for_calibration(db, device_id, user)
        settings.upload_dir.mkdir(parents=True, exist_ok=True)
        part = settings.upload_dir / f"calibration-{uuid.uuid4().hex}.part"
        try:
            size = 0
            with open(part, "wb") as out:
                while chunk := file.file.read(1 << 20):
                    size += len(chunk)
                    if size > MAX_CALIBRATION_VIDEO_BYTES:
                        raise HTTPException(
                            status.HTTP_413_CONTENT_TOO_LARGE,
                            f"A calibration video of more than {MAX_CALIBRATION_VIDEO_BYTES >> 20} MiB is "
                            "more than needed: 10–20 seconds are enough",
                        )
                    out.write(chunk)
            try:
                probe(part, decode_one=True)
            except VideoError as e:
                raise HTTPException(
                    status.HTTP_422_UNPROCESSABLE_CONTENT, f"The calibration file is not a video that can be read: {e}"
                ) from e
            cal = DeviceCalibration(device=device, video_key="", board=BOARD.to_json(), created_by=user)
            db.add(cal)
            db.flush()
            suffix = Path(file.filename or "").suffix.lower()[:8] or ".mp4"
            cal.video_key = f"devices/{device.id}/calibrations/{cal.id}/video{suffix}"
            store = get_blob_store(settings.storage_dir)
            if isinstance(store, LocalBlobStore):
                store.adopt(cal.video_key, part, immutable=True)
            else:  # pragma: no cover - remote stores
                with open(part, "rb") as f:
                    store.put(cal.video_key, f, immutable=True)
            db.commit()
        finally:
            part.unlink(missing_ok=True)
        try:
            job = launch_job(db, JobKind.calibrate_device, {"calibration_id": cal.id, "device_id": device.id}, user)
        except BrokerUnavailable as e:
            cal.status, cal.message, cal.finished_at = CalibrationStatus.failed, f"Not started: {e}", utcnow()
            db.commit()
            raise HTTPException(
                status.HTTP_503_SERVICE_UNAVAILABLE, f"The calibration could not be started ({e}); try again"
            ) from e
        cal.job_id = job.id
        db.commit()
        return cal.id


def _calibration(device_id: int, calibration_id: int) -> CalibrationOut:
    with get_sessionmaker()() as db:
        cal = db.get(DeviceCalibration, calibration_id)
        if cal is None or cal.device_id != device_id:
            raise HTTPException(status.HTTP_404_NOT_FOUND, f"Device {device_id} has no calibration {calibration_id}")
        return CalibrationOut.model_validate(cal)


@router.post(
    "/{device_id}/calibrations",
    response_model=CalibrationOut,
    status_code=status.HTTP_202_ACCEPTED,
    responses={
        201: {"model": CalibrationOut, "description": "Accepted: the device's reconstructions use it from now on"},
        422: {"description": "Not a video, or refused (too few frames with the board, a poor fit or coverage)"},
    },
)
async def calibrate_device(
    device_id: int,
    user: CurrentUser,
    settings: SettingsDep,
    response: Response,
    file: Annotated[UploadFile, File(description="A 10–20 s video of the printed board, taken with the device")],
    wait: Annotated[
        float, Query(ge=0, le=MAX_WAIT_S, description="seconds to wait for the outcome (0: answer 202 at once)")
    ] = 0,
) -> CalibrationOut:
    """Calibrate a device from a video of the board (an admin, or the device's demonstrator).

    Answers 202 with the queued attempt (poll ``GET …/calibrations/{id}``), or, within ``wait``
    seconds, 201 when it was accepted and 422 with the reason when it was refused — the device's
    previous calibration is kept then.
    """
    cal_id = await run_in_threadpool(_start_calibration, device_id, user.id, file, settings)
    deadline = time.monotonic() + wait
    cal = await run_in_threadpool(_calibration, device_id, cal_id)
    while not cal.status.finished and time.monotonic() < deadline:
        await asyncio.sleep(0.5)
        cal = await run_in_threadpool(_calibration, device_id, cal_id)
    if cal.status == CalibrationStatus.refused:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, cal.message)
    if cal.status == CalibrationStatus.accepted:
        response.status_code = status.HTTP_201_CREATED
    return cal


@router.get("/{device_id}/calibrations", response_model=list[CalibrationOut])
def list_calibrations(device_id: int, user: CurrentUser, db: SessionDep) -> list[DeviceCalibration]:
    """Every attempt to calibrate the device, newest first (accepted, refused and in progress)."""
    if db.get(Device, device_id) is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"There is no device {device_id}")
    q = select(DeviceCalibration).where(DeviceCalibration.device_id == device_id).order_by(DeviceCalibration.id.desc())
    return list(db.execute(q).scalars())


@router.get("/{device_id}/calibrations/{calibration_id}", response_model=CalibrationOut)
def get_calibration(device_id: int, calibration_id: int, user: CurrentUser) -> CalibrationOut:
    return _calibration(device_id, calibration_id)
