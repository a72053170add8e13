"""The calibration job: one DeviceCalibration row's video calibrated, and the device updated only
when the calibration is accepted — a refused or failed attempt leaves the device's previous
calibration (or its absence) exactly as it was.

A redelivered message for an attempt already finished returns what it ended with (idempotent).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from sqlalchemy.exc import SQLAlchemyError

from core.geometry import scale_intrinsics
from server.db import session_scope
from server.models import CalibrationStatus, Device, DeviceCalibration, utcnow
from server.settings import get_settings
from server.storage import LocalBlobStore, get_blob_store
from workers.devices.calibration import CAMERA_MODEL, CalibrationRefused, calibrate_video
from workers.jobs import JobCancelled, JobReporter

ASPECT_TOLERANCE = 0.01  # relative: 4:3 vs 16:9 (or portrait vs landscape) is a different crop of the sensor


def _outcome(cal: DeviceCalibration) -> dict[str, Any]:
    return {
        "calibration_id": cal.id,
        "device_id": cal.device_id,
        "status": cal.status.value,
        "message": cal.message,
        "rms_px": cal.rms_px,
        "params": cal.params,
    }


def _finish(cal_id: int, status: CalibrationStatus, message: str, fields: dict | None = None) -> dict[str, Any]:
    with session_scope() as db:
        cal = db.get(DeviceCalibration, cal_id)
        for k, v in (fields or {}).items():
            setattr(cal, k, v)
        cal.status, cal.message, cal.finished_at = status, message, utcnow()
        if status == CalibrationStatus.accepted:
            device = db.get(Device, cal.device_id)
            # the calibration's video size → the device's nominal size (same aspect ratio)
            device.intrinsics = scale_intrinsics(cal.params, (cal.width, cal.height), (device.width, device.height))
            device.distortion = list(cal.params[4:])
        return _outcome(cal)


def run(params: dict[str, Any], reporter: JobReporter) -> dict[str, Any]:
    cal_id = int(params["calibration_id"])
    with session_scope() as db:
        cal = db.get(DeviceCalibration, cal_id)
        if cal is None:
            raise ValueError(f"calibration {cal_id} does not exist")
        if cal.status.finished:
            return _outcome(cal)
        cal.status = CalibrationStatus.running
        key, device_size = cal.video_key, (cal.device.width, cal.device.height)
    store = get_blob_store(get_settings().storage_dir)
    with tempfile.TemporaryDirectory() as tmp:
        if isinstance(store, LocalBlobStore):
            video = store.path(key)
        else:  # pragma: no cover - remote stores
            video = Path(tmp) / Path(key).name
            video.write_bytes(store.read_bytes(key))
        try:
            result = calibrate_video(video, progress=lambda f, m: reporter.progress(f, m))
        except CalibrationRefused as e:
            reporter.log(f"refused: {e}", level="warning")
            return _finish(cal_id, CalibrationStatus.refused, f"Calibration refused: {e}")
        except (SQLAlchemyError, JobCancelled):
            raise  # a database blip is retried by the task; a cancelled job is the job's to record
        except Exception as e:
            _finish(cal_id, CalibrationStatus.failed, f"Calibration failed: {type(e).__name__}: {e}")
            raise
    fields = result.to_json()  # every figure is a column of the attempt, refused or not
    aspect, device_aspect = result.width / result.height, device_size[0] / device_size[1]
    if abs(aspect / device_aspect - 1) > ASPECT_TOLERANCE:
        return _finish(
            cal_id,
            CalibrationStatus.refused,
            f"Calibration refused: the video is {result.width}×{result.height} but the device records "
            f"{device_size[0]}×{device_size[1]}, another shape of image: film the board with the device's own "
            "video setting and orientation",
            fields,
        )
    fx, fy = result.params[:2]
    message = (
        f"{CAMERA_MODEL} fx {fx:.1f} fy {fy:.1f} px at {result.width}×{result.height}, RMS {result.rms_px:.2f} px, "
        f"{result.frames_used} frames used of {result.frames_with_board} with the board, "
        f"coverage {100 * result.coverage:.0f} %"
    )
    reporter.log(message)
    return _finish(cal_id, CalibrationStatus.accepted, message, fields)
