"""Recording devices: a tool and camera with its static mask and, when calibrated, intrinsics."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, Form, HTTPException, UploadFile, status
from sqlalchemy import select

from server.api.deps import AdminUser, CurrentUser, SessionDep, SettingsDep
from server.api.schemas import DeviceOut
from server.models import Device
from server.storage import get_blob_store

router = APIRouter(prefix="/api/devices", tags=["devices"])


@router.get("", response_model=list[DeviceOut])
def list_devices(user: CurrentUser, db: SessionDep) -> list[Device]:
    return list(db.execute(select(Device).order_by(Device.name)).scalars())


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
    device = Device(name=name, width=width, height=height, intrinsics=K)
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
