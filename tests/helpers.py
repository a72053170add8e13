"""Helpers shared by the test modules (no test module imports another): services' addresses,
waiting, the people of the permission matrix, small videos, demos with stages run for real, and the
browser.

Imports of DemoAT stay inside the functions: the test environment (tests/conftest.py) must be set
before settings, the database engine and the Celery app are first read.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import time
from contextlib import contextmanager
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pytest

from core.evaluation import MILESTONE as MILESTONE_NAMES

ROOT = Path(__file__).resolve().parent.parent
ARTIFACTS = ROOT / "test-artifacts"
PG_SERVER = os.environ.get("DEMOAT_TEST_PG", "postgresql+psycopg://postgres@127.0.0.1:5432")
REDIS_SERVER = os.environ.get("DEMOAT_TEST_REDIS", "redis://127.0.0.1:6379")
RUN_ID = f"{os.getpid()}_{secrets.token_hex(3)}"
TEST_DB = f"demoat_test_{RUN_ID}"  # created by tests/service/conftest.py
REDIS_DB = int(os.environ.get("DEMOAT_TEST_REDIS_DB", "9"))  # runs side by side need their own


def wait_for(predicate, timeout: float = 30.0, interval: float = 0.2, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout}s waiting for {what}")


# --- PostgreSQL -------------------------------------------------------------------------------


def _admin_engine():
    from sqlalchemy import create_engine

    return create_engine(f"{PG_SERVER}/postgres", isolation_level="AUTOCOMMIT")


def create_pg_database(name: str) -> str:
    eng = _admin_engine()
    with eng.connect() as c:
        c.exec_driver_sql(f'CREATE DATABASE "{name}"')
    eng.dispose()
    return f"{PG_SERVER}/{name}"


def drop_pg_database(name: str) -> None:
    eng = _admin_engine()
    with eng.connect() as c:
        c.exec_driver_sql(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
    eng.dispose()


# --- people -----------------------------------------------------------------------------------


class Person:
    def __init__(self, user_id: int, username: str, role: str, token: str, password: str) -> None:
        self.id, self.username, self.role, self.token, self.password = user_id, username, role, token, password

    @property
    def headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"}


# --- videos and demos -------------------------------------------------------------------------


def make_video(path, seconds=3.0, codec="libx264", fps=30, size=(96, 64), fmt=None, image=None, display_ccw=0):
    """Random frames of ``size``, or ``image`` in every frame; ``display_ccw``: the display
    rotation a phone stores (counter-clockwise degrees, PyAV's convention)."""
    if image is not None:
        size = (image.shape[1], image.shape[0])
    with av.open(str(path), "w", format=fmt) as c:
        s = c.add_stream(codec, rate=fps)
        s.width, s.height = size
        s.pix_fmt = "yuv420p" if codec != "png" else "rgb24"
        s.codec_context.time_base = Fraction(1, fps)
        if display_ccw:
            s.set_display_rotation(display_ccw)
        rng = np.random.default_rng(0)
        for i in range(int(seconds * fps)):
            img = image if image is not None else rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
            f = av.VideoFrame.from_ndarray(img, format="rgb24")
            f.pts = i
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return path


def untrained_checkpoint(folder, seed, task="push", history=1, norm=None):
    """A small spatial net with weights drawn from ``seed``, saved as training saves one (its
    normalisation ``norm``, by default a 0.006 m median step at 0.5 normalised)."""
    import torch

    from policy.checkpoint import save_checkpoint
    from policy.models import build_model

    params = {"width": 8, "keypoints": 4, **({"history": history} if history > 1 else {})}
    preprocess = {"size": 40, "crop": 32, **({"history": history} if history > 1 else {})}
    torch.manual_seed(seed)
    cfg = {"model": "spatial", "model_params": params, "task": task, "preprocess": preprocess}
    save_checkpoint(
        folder, build_model("spatial", params), cfg, norm or {"median_step_norm": 0.5, "median_metric_step_m": 0.006}
    )
    return folder


def make_demo(db, owner_id: int, episode, scene: str, tmp_path) -> int:
    """A demo uploaded from a simulated episode, with its probe and frames stages run for real."""
    from server.models import Task, User
    from server.settings import get_settings
    from server.uploads import DemoFields, complete
    from workers.pipeline.service import run_stage

    data = tmp_path / f"{scene}.mp4"
    shutil.copy(episode / "video.mp4", data)
    meta = json.loads((episode / "meta.json").read_text())
    demo, _ = complete(
        db,
        get_settings(),
        db.get(User, owner_id),
        data,
        DemoFields(task=Task(meta.get("task", "push")), scene=scene, filename="video.mp4"),
    )
    assert run_stage(demo.id, "probe") == "done"
    assert run_stage(demo.id, "frames") == "done"
    return demo.id


def truth(episode, frames_json: dict, frame: int) -> dict:
    """The simulator's ground truth for one sampled frame, as a label body (full-resolution pixels)."""
    meta = json.loads((episode / "meta.json").read_text())
    rec = meta["frames"][frames_json["frames"][frame]["index"]]
    return {
        "tips": [{"u": t["u"], "v": t["v"], "visibility": t["visibility"]} for t in rec["fingertips"]],
        "gripper": rec["gripper"],
    }


# --- the browser ------------------------------------------------------------------------------

CHROMIUM = os.environ.get("DEMOAT_CHROMIUM", "/usr/bin/chromium")
BROWSER_FLAGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
PHONE = {"viewport": {"width": 390, "height": 844}, "device_scale_factor": 2, "is_mobile": True, "has_touch": True}


# WebGL for viser's client: software rendering (SwiftShader) instead of no GPU at all
WEBGL_BROWSER_FLAGS = [
    "--headless=new",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
DESK = {"viewport": {"width": 1440, "height": 1000}}


def launch_chromium(args: list[str]):
    """Debian's Chromium under Playwright (a generator for module-scoped fixtures).

    Without Chromium the browser tests are skipped, except in CI (``CI`` set), where a skipped
    browser test would let a broken page pass: there it is an error.
    """
    if not os.path.exists(CHROMIUM):
        why = f"no Chromium at {CHROMIUM}: scripts/services.sh installs Debian's chromium"
        if os.environ.get("CI"):
            pytest.fail(why)
        pytest.skip(why)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=args)
        yield b
        b.close()


def login(page, base, person, then="/upload.html"):
    """Log in through the start page, arriving at ``then``."""
    page.goto(f"{base}{then}")
    page.wait_for_url(lambda u: "/?next=" in u)  # not logged in: sent to log in first
    page.fill("input[name=username]", person.username)
    page.fill("input[name=password]", person.password)
    page.click("button[type=submit]")
    page.wait_for_url(f"{base}{then}")


# --- the robot controller ---------------------------------------------------------------------


def robot_service(
    folder: Path, token: str, task: str = "push", driver: str = "sim", size=(64, 48), watchdog_stop_s: float = 10.0
):
    """``demoat robot serve`` in its own process on a free loopback port (a generator for
    fixtures; robot.local_service): yields its URL; the simulated robot renders ``size`` frames.
    The watchdog waits longer than on a robot (a loaded 2-core test machine can take seconds for a
    step; the watchdog itself is tested in tests/unit/test_robot_*)."""
    from robot.local_service import local_service

    robot = {
        "task": task,
        "width": size[0],
        "height": size[1],
        "safety": {"watchdog_hold_s": watchdog_stop_s / 2, "watchdog_stop_s": watchdog_stop_s},
    }
    with local_service(folder, token, robot, driver) as url:
        yield url


# The ML flow through the API. ``api`` is anything with ``get`` and ``post`` on paths: FastAPI's
# TestClient, or ``httpx.Client(base_url=live_server)`` beside a browser.


def accept_demo(api, processed_demo, annotator, scene: str, objects=("can",)) -> int:
    """A processed demo in ``scene``, accepted by the annotator; its id."""
    d = processed_demo(flags=[], scene=scene, objects=list(objects))
    r = api.post(f"/api/demos/{d.id}/reviews", headers=annotator.headers, json={"verdict": "accept"})
    assert r.status_code == 201, r.text
    return d.id


def wait_job(api, admin, job_id: int, timeout: float = 600) -> dict:
    """The job once it has finished (succeeded, failed or cancelled)."""

    def done():
        j = api.get(f"/api/jobs/{job_id}", headers=admin.headers).json()
        return j if j["status"] in ("succeeded", "failed", "cancelled") else None

    return wait_for(done, timeout=timeout, interval=0.5, what=f"job {job_id}")


def build_push_dataset(api, admin, test_scene: str = "garage") -> int:
    """A dataset of the accepted push demos, ``test_scene`` held out, no validation split; its id."""
    body = {
        "name": "push",
        "selection": {"task": "push"},
        "splits": {"test_scenes": [test_scene], "val_fraction": 0.0, "missing_gripper": "open"},
    }
    r = api.post("/api/datasets", headers=admin.headers, json=body)
    assert r.status_code == 201, r.text
    job = wait_job(api, admin, r.json()["job_id"])
    assert job["status"] == "succeeded", job["error"]
    return r.json()["id"]


def _milestones(task: str, met: bool, success: bool) -> dict:
    """What sim.demonstrators.Milestones leaves in a summary: met or not, and where things ended
    (a failure after the milestone: pushed short of the target; carried high, put down beside)."""
    name = MILESTONE_NAMES[task]
    out = {name: met, f"{name}_at_step": 5 if met else None, "closest_gap_m": 0.01 if met else 0.12}
    if task == "push":
        return {**out, "start_to_target_m": 0.15, "to_target_m": 0.02 if success else (0.1 if met else 0.15)}
    return {**out, "clearance_m": 0.02 if met else -0.03, "to_base_m": 0.01 if success else 0.1, "base_radius_m": 0.04}


def record_deployment(
    *,
    version: int,
    successes: list[bool | None],
    milestones: list[bool] | None,
    model: str = "paper",
    augmentations: tuple[str, ...] = (),
    fraction: float = 1.0,
    bc_mse: float = 0.02,
    random_bc_mse: float = 0.5,
    robot: str = "sim-1",
    driver: str = "sim",
    task: str = "push",
    split: str = "heldout",
    ensemble_with: tuple[int, ...] = (),
    test_crops: int = 1,
) -> int:
    """A finished deployment as the worker leaves it in the database: the policy it ran (registered
    with its recipe and offline metrics when that version is new; an existing version keeps its
    own), the robot, the job and one evaluation episode per entry of ``successes`` (None: not
    judged yet), each with the simulator's partial success from ``milestones`` (None: a real
    robot's, which has none). Returns the job's id."""
    from sqlalchemy import select

    from server.db import session_scope
    from server.models import EvaluationEpisode, Job, JobKind, JobStatus, Policy, Robot, Task

    with session_scope() as s:
        policy = s.scalars(select(Policy).where(Policy.version == version)).first()
        if policy is None:
            policy = Policy(
                version=version,
                task=Task(task),
                model=model,
                key=f"policies/v{version}",
                config={  # the checkpoint's config.json, as policy.train writes it
                    "model": model,
                    "augmentations": list(augmentations),
                    "training": {"steps": 8, "fraction": fraction, "config": {"chunk": 1}},
                },
                metrics={
                    "split": "test",
                    "bc_mse": {"value": bc_mse, "ci95": [bc_mse * 0.9, bc_mse * 1.1]},
                    "random": {"bc_mse": {"value": random_bc_mse}},
                },
            )
            s.add(policy)
        arm = s.scalars(select(Robot).where(Robot.name == robot)).first()
        if arm is None:
            arm = Robot(name=robot, url="http://127.0.0.1:9", driver=driver, token="t" * 16)
            s.add(arm)
        s.flush()
        job = Job(
            kind=JobKind.deploy_policy,
            status=JobStatus.succeeded,
            params={
                "policy_version": version,
                "robot_id": arm.id,
                "split": split,
                "episodes": len(successes),
                **({"ensemble_with": list(ensemble_with)} if ensemble_with else {}),
                **({"test_crops": test_crops} if test_crops != 1 else {}),
            },
        )
        s.add(job)
        s.flush()
        for k, ok in enumerate(successes):
            summary = {"outcome": "success" if ok else "max_steps", "success": ok}
            if milestones is not None:
                summary["milestones"] = _milestones(task, milestones[k], bool(ok))
            s.add(
                EvaluationEpisode(
                    job_id=job.id,
                    policy_id=policy.id,
                    robot_id=arm.id,
                    task=Task(task),
                    split=split,
                    seed=700_000 + k,
                    index=k,
                    outcome=summary["outcome"],
                    success=ok,
                    steps=10,
                    summary=summary,
                )
            )
        return job.id


@contextmanager
def armed_sim_controller(tmp_path, task: str = "push"):
    """The robot controller over a simulated robot (64×48 frames), opened and armed; closed after."""
    from robot.controller import Controller
    from robot.drivers import make_robot

    robot = make_robot("sim", {"task": task, "width": 64, "height": 48})
    ctl = Controller(robot, tmp_path / "episodes", tmp_path / "cache")
    ctl.open()
    try:
        ctl.arm("tester")
        yield ctl
    finally:
        ctl.close()


def run_to_end(ctl, request: dict) -> dict:
    """Start an episode on the controller ``ctl``, wait for it to end, and return its view."""
    view = ctl.start_episode(request)
    ctl.runs[view["id"]].thread.join(timeout=60)
    return ctl.episode(view["id"])


def tcp_path(folder: Path) -> np.ndarray:
    """A recorded episode's tool centre point, frame by frame (world metres), from its ground truth."""
    from core.trajectory import read_tum
    from sim.tool import TCP

    tr = read_tum(Path(folder) / "groundtruth.txt")
    return np.array([c + R @ TCP for R, c in zip(tr.R, tr.c, strict=True)])
