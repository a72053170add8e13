"""The study through the product, as its users would run it (issue 15, parts 1–3): simulated
demonstrations uploaded as a phone uploads them (tus), reconstructed by the workers, their fingers
labelled through the labels API on at most 155 frames and a finger detector trained and accepted
from them, every demo reviewed through the review API by its quality flags, the accepted ones
frozen into a dataset held out by room, policies trained by ``train_policy`` jobs, and each run
closed loop by a ``deploy_policy`` job through the robot controller service on the fixed held-out
seed list. The results land where the dashboard shows them (``/results.html``, ``/api/evaluations``).

    .venv/bin/python bench/product_study.py --task push --demos 300 --heldout 20 --episodes 50 \\
        --arms paper-aug-100,spatial-aug-100 --out bench-results/product

It starts the product itself (``demoat up`` with the embedded defaults, data under ``--out``; set
``DEMOAT_DATABASE_URL``/``DEMOAT_BROKER_URL`` for PostgreSQL and Redis) and a robot controller
service (``robot.local_service``), or talks to a running server with ``--url``/``--password``.
Everything is resumable: the recordings are the study's cache (bench/study.py), the server keeps
what it has (demos are uploaded once: the same bytes give the same demo), and each stage's ids go
to ``--out/state.json``. The labels come from the simulator's fingertips, standing in for an
annotator's clicks; the review follows the flags as an annotator would (a flagged demo is
discarded with the flag's reason), and the table counts what that let through and lost.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
os.environ.setdefault("MUJOCO_GL", "egl")

import httpx  # noqa: E402
import study  # noqa: E402  (bench/study.py: the recordings, the arms, the seed conventions)

from robot.local_service import free_port, local_service  # noqa: E402
from sim.scene import LOOKS  # noqa: E402

DEVICE = "sim-grabber"
ROBOT = "sim-study"
ROBOT_TOKEN = "product-study-robot-token"
PASSWORD = "product-study-admin"
# a flag → the review's discard reason an annotator would give for it (server.review.DISCARD_REASONS)
REASON = {
    "low_registration": "incomplete",
    "split_trajectory": "incomplete",
    "too_short": "incomplete",
    "step_outliers": "trajectory_jumps",
    "rotation_outliers": "trajectory_jumps",
    "high_reprojection": "trajectory_jumps",
    "short_tracks": "trajectory_jumps",
    "few_points": "bad_video",
    "scale_inconsistent": "wrong_scale",
    "dark_frames": "bad_video",
    "motion_blur": "bad_video",
    "textureless": "bad_video",
    "dropped_frames": "bad_video",
    "fingers_uncertain": "gripper_wrong",
}


class Api:
    """The admin's session with the server: JSON in and out, errors with the server's words."""

    def __init__(self, base: str, password: str) -> None:
        self.base = base.rstrip("/")
        self.http = httpx.Client(base_url=self.base, timeout=120)
        r = self.http.post("/api/auth/login", json={"username": "admin", "password": password})
        r.raise_for_status()
        r = self.http.post("/api/auth/tokens", json={"name": "product-study"}, headers={"X-DemoAT-CSRF": "1"})
        r.raise_for_status()
        token = r.json()["token"]
        self.headers = {"Authorization": f"Bearer {token}"}
        self.http.cookies.clear()

    def call(self, method: str, path: str, ok=(200, 201), **kw):
        r = self.http.request(method, path, headers=self.headers, **kw)
        if r.status_code not in ok:
            raise RuntimeError(f"{method} {path}: {r.status_code} {r.text[:500]}")
        return r.json() if r.content and r.headers.get("content-type", "").startswith("application/json") else r

    def wait_job(self, job_id: int, what: str, timeout_s: float = 6 * 3600) -> dict:
        from tqdm import tqdm

        deadline = time.monotonic() + timeout_s
        with tqdm(total=100, desc=what, unit="%") as bar:
            while True:
                job = self.call("GET", f"/api/jobs/{job_id}")
                bar.n = round(100 * float(job.get("progress") or 0))
                bar.set_postfix_str((job.get("message") or "")[:60])
                bar.refresh()
                if job["status"] in ("succeeded", "failed", "cancelled"):
                    if job["status"] != "succeeded":
                        raise RuntimeError(f"{what}: job {job_id} {job['status']}: {job.get('error')}")
                    return job
                if time.monotonic() > deadline:
                    raise TimeoutError(f"{what}: job {job_id} still {job['status']} after {timeout_s:.0f} s")
                time.sleep(2.0)


@contextlib.contextmanager
def product(out: Path):
    """``demoat up`` with its data under ``out/server`` on a free loopback port; yields the URL."""
    port = free_port()
    data = out / "server"
    data.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "DEMOAT_LOG_LEVEL": "WARNING", "DEMOAT_SECRET_KEY": "product-study"}
    argv = [sys.executable, "-m", "server.cli", "up", "--host", "127.0.0.1", "--port", str(port)]
    argv += ["--data-dir", str(data), "--admin-password", PASSWORD]
    with open(out / "server.log", "a") as log:
        proc = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
        base = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + 120
            while True:
                with contextlib.suppress(httpx.HTTPError):
                    if httpx.get(f"{base}/api/health", timeout=2).json().get("workers"):
                        break
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"the product did not start: see {out / 'server.log'}")
                time.sleep(1.0)
            yield base
        finally:
            proc.terminate()
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(30)
            if proc.poll() is None:
                proc.kill()


class State:
    """What each stage left (demo ids, model and policy versions, job ids), kept in ``state.json``."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.data = json.loads(path.read_text()) if path.exists() else {}

    def __getitem__(self, k):
        return self.data.setdefault(k, {})

    def save(self) -> None:
        self.path.write_text(json.dumps(self.data, indent=1))


def register_device(api: Api, folder: Path) -> None:
    if any(d["name"] == DEVICE for d in api.call("GET", "/api/devices")):
        return
    meta = json.loads((folder / "meta.json").read_text())
    files = {"mask": ("mask.png", (folder / "tool_mask.png").read_bytes(), "image/png")}
    data = {"name": DEVICE, "width": str(meta["width"]), "height": str(meta["height"])}
    api.call("POST", "/api/devices", data=data, files=files)


def upload(api: Api, folder: Path, state: State) -> int:
    """One recording uploaded over tus as a phone does (once: its demo id is remembered)."""
    from tusclient import client as tus

    if folder.name in state["demos"]:
        return state["demos"][folder.name]
    meta = json.loads((folder / "meta.json").read_text())
    objects = [o["kind"] for o in meta.get("objects", []) if o.get("role") in ("object", "top", "base")]
    fields = {"task": meta["task"], "device": DEVICE, "filename": f"{folder.name}.mp4"}
    fields |= {"scene": f"room{meta['room']}", "objects": ",".join(objects)}
    up = tus.TusClient(f"{api.base}/api/uploads", headers=api.headers).uploader(
        str(folder / "video.mp4"), chunk_size=1 << 20, metadata=fields
    )
    up.upload()
    head = httpx.head(up.url, headers={**api.headers, "Tus-Resumable": "1.0.0"})
    demo_id = int(head.headers["X-Demo-Id"])
    state["demos"][folder.name] = demo_id
    state.save()
    return demo_id


def wait_processed(api: Api, ids: list[int], what: str) -> dict[int, dict]:
    """Every demo once the pipeline has finished with it (needs review, or failed)."""
    from tqdm import tqdm

    done: dict[int, dict] = {}
    with tqdm(total=len(ids), desc=what, unit="demo") as bar:
        while len(done) < len(ids):
            for i in ids:
                if i not in done:
                    d = api.call("GET", f"/api/demos/{i}")
                    if d["status"] not in ("uploading", "queued", "processing"):
                        done[i] = d
                        bar.update(1)
            time.sleep(2.0)
    return done


def label_fingers(api: Api, folders: list[Path], state: State, n_labels: int, steps: int) -> int:
    """≤ ``n_labels`` frames of the labelling demos labelled through the labels API (the simulator's
    fingertips in place of an annotator's clicks), a detector trained from them and accepted."""
    if state["fingers"].get("version"):
        return state["fingers"]["version"]
    per_demo = max(1, n_labels // len(folders))
    labelled = 0
    for folder in folders:
        demo_id = state["demos"][folder.name]
        frames = api.call("GET", f"/api/demos/{demo_id}/artifacts/frames.json")
        meta = json.loads((folder / "meta.json").read_text())
        rows = frames["frames"]
        for k in range(per_demo):
            if labelled >= n_labels:
                break
            t = round(k * (len(rows) - 1) / max(1, per_demo - 1))
            rec = meta["frames"][rows[t]["index"]]
            body = {"tips": [{"u": p["u"], "v": p["v"], "visibility": p["visibility"]} for p in rec["fingertips"]]}
            body["gripper"] = rec["gripper"]
            api.call("PUT", f"/api/labels/demos/{demo_id}/frames/{t}", json=body)
            labelled += 1
    job = api.call("POST", "/api/jobs", json={"kind": "train_fingers", "params": {"steps": steps}})
    result = api.wait_job(job["id"], "train the finger detector")["result"]
    version = int(result["version"])
    api.call("POST", f"/api/finger-models/{version}/accept", ok=(200, 409))
    state["fingers"].update(version=version, labels=labelled, job=job["id"], metrics=result.get("metrics"))
    state.save()
    return version


def review(api: Api, demos: dict[int, dict], state: State) -> dict:
    """Every demo through the review API: accepted when the quality stage raised no flag, else
    discarded with the reason the first flag gives. Returns the verdicts by demo id."""
    verdicts = state["verdicts"]
    for demo_id, d in demos.items():
        key = str(demo_id)
        if key in verdicts:
            continue
        if d["status"] != "needs_review":  # the pipeline failed it (or it was rejected at upload)
            verdicts[key] = {"verdict": d["status"]}
            continue
        flags = [f["flag"] for f in d["quality"].get("flags", [])]
        body = {"verdict": "accept"} if not flags else {"verdict": "discard", "reason": REASON.get(flags[0], "other")}
        if flags:
            body["comment"] = "flags: " + ", ".join(flags)
        api.call("POST", f"/api/demos/{demo_id}/reviews", json=body)
        verdicts[key] = {"verdict": body["verdict"], "flags": flags}
    state.save()
    return verdicts


def build_dataset(api: Api, task: str, demo_ids: list[int], state: State) -> int:
    if state["dataset"].get("id"):
        return state["dataset"]["id"]
    heldout = [f"room{r}" for r in study_rooms("heldout")]
    body = {
        "name": f"{task} study",
        "selection": {"task": task, "demo_ids": demo_ids},
        "splits": {"test_scenes": heldout, "val_fraction": 0.1, "missing_gripper": "open"},
    }
    ds = api.call("POST", "/api/datasets", json=body)
    api.wait_job(ds["job_id"], "freeze the dataset")
    state["dataset"].update(id=ds["id"], counts=api.call("GET", f"/api/datasets/{ds['id']}")["counts"])
    state.save()
    return ds["id"]


def study_rooms(split: str) -> list[int]:
    from sim.scene import ROOMS

    return list(ROOMS[split])


def train_arm(api: Api, name: str, arm: dict, dataset_id: int, steps: int, state: State) -> int:
    """The arm's recipe as a ``train_policy`` job (on the gpu queue); the policy version it made."""
    if state["policies"].get(name):
        return state["policies"][name]["version"]
    recipe = study.training_recipe(arm)
    params = {"dataset_id": dataset_id, "steps": steps, "label_source": "pipeline", **recipe}
    job = api.call("POST", "/api/jobs", json={"kind": "train_policy", "params": params})
    result = api.wait_job(job["id"], f"train {name}")["result"]
    state["policies"][name] = {"version": int(result["version"]), "job": job["id"]}
    state.save()
    return state["policies"][name]["version"]


def register_robot(api: Api, url: str, driver: str) -> int:
    for r in api.call("GET", "/api/robots"):
        if r["name"] == ROBOT:
            api.call("DELETE", f"/api/robots/{r['id']}", ok=(200, 204))
    robot = api.call("POST", "/api/robots", json={"name": ROBOT, "url": url, "token": ROBOT_TOKEN, "driver": driver})
    api.call("POST", f"/api/robots/{robot['id']}/arm")
    return robot["id"]


def deploy_arm(api: Api, name: str, version: int, robot_id: int, args, step_length_m: float, state: State) -> dict:
    key = f"{name}@{args.driver}"
    if state["deployments"].get(key):
        return state["deployments"][key]
    params = {
        "policy_version": version,
        "robot_id": robot_id,
        "split": "heldout",
        "episodes": args.episodes,
        "max_steps": args.max_steps,
        "step_length_m": step_length_m,
        "registry_url": api.base,  # where the robot fetches the policy: this server, on its own port
    }
    job = api.call("POST", "/api/jobs", json={"kind": "deploy_policy", "params": params})
    api.wait_job(job["id"], f"deploy {name} on {args.driver}")
    state["deployments"][key] = {"job": job["id"], "version": version}
    state.save()
    return state["deployments"][key]


def demo_metric_step(folders: list[Path]) -> float:
    """The demonstrations' median metric step in metres (SfM knows no scale; the simulator's poses do),
    from the first 40 training recordings."""
    from policy.snapshot import normalisation_stats
    from workers.datasets.episodes import from_sim_episode

    return float(normalisation_stats([from_sim_episode(f) for f in folders[:40]])["median_metric_step_m"])


def step_length(api: Api, version: int, metric_step_m: float) -> float:
    """The operator's step-length setting for a policy trained on the pipeline's labels: the metric
    step per median normalised step of its training labels, the rule ``robot.control.step_length``
    applies when both are known (``study.metric_step`` for the study's pipeline arms)."""
    import io
    import tarfile

    archive = api.call("GET", f"/api/policies/{version}/archive.tar").content
    with tarfile.open(fileobj=io.BytesIO(archive)) as t:
        norm = json.load(t.extractfile(f"policy-v{version}/normalisation.json"))
    return min(0.2, metric_step_m / float(norm["median_step_norm"]))  # the deployment's own upper bound


def report(api: Api, task: str, state: State, aberrant: set[int]) -> None:
    verdicts = state["verdicts"]
    kept = {int(k) for k, v in verdicts.items() if v["verdict"] == "accept"}
    reviewed = {int(k) for k, v in verdicts.items() if v["verdict"] in ("accept", "discard")}
    failed = {int(k) for k in verdicts} - reviewed  # failed in the pipeline, or rejected at upload
    slipped, lost = len(kept & aberrant), len((reviewed - kept) - aberrant)
    print(f"\n### {task} through the product\n")
    print(f"demos {len(verdicts)}: {len(kept)} accepted, {len(reviewed - kept)} discarded, {len(failed)} failed")
    caught = len(aberrant & failed), len(aberrant & (reviewed - kept))
    print(
        f"aberrant {len(aberrant)}: {caught[0]} failed in the pipeline, {caught[1]} discarded by the review, "
        f"{slipped} slipped through; good ones lost: {lost} discarded, {len(failed - aberrant)} failed"
    )
    if state["fingers"]:
        print(f"finger detector v{state['fingers']['version']} from {state['fingers']['labels']} labelled frames")
    if state["dataset"]:
        print(f"dataset {state['dataset']['id']}: {json.dumps(state['dataset'].get('counts', {}).get('by_split'))}")
    rows = api.call("GET", "/api/evaluations", params={"task": task})["items"]
    print("\n| policy | recipe | BC-MSE (test) | random / policy | robot | partial | success (Wilson 95 %) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        p, m = r["policy"], r.get("milestone") or {}
        recipe = (
            f"{p.get('model')} {'+'.join(p.get('augmentations') or []) or 'naive'} {100 * p.get('fraction', 1):.0f} %"
        )
        bc = f"{p['bc_mse']:.4f}" if p.get("bc_mse") else "—"
        ratio = f"{p['random_ratio']:.1f}×" if p.get("random_ratio") else "—"
        part = f"{m['count']}/{m['judged']}" if m else "—"
        lo, hi = r["ci95"]
        print(
            f"| v{p.get('version')} | {recipe} | {bc} | {ratio} | {(r.get('robot') or {}).get('driver')} | {part} "
            f"| {r['successes']}/{r['judged']} [{100 * lo:.0f}, {100 * hi:.0f}] |"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", choices=["push", "stack"], required=True)
    ap.add_argument("--out", type=Path, required=True, help="state, server data and logs")
    ap.add_argument("--recordings", type=Path, default=ROOT / "bench-results" / "study", help="the study's cache")
    ap.add_argument("--demos", type=int, default=300, help="training demonstrations")
    ap.add_argument("--heldout", type=int, default=20, help="held-out demonstrations (the dataset's test split)")
    ap.add_argument("--aberrant", type=int, default=-1, help="aberrant demos beside them (default: 6 %% of --demos)")
    ap.add_argument("--label-demos", type=int, default=5, help="demos whose frames are labelled for the detector")
    ap.add_argument("--labels", type=int, default=155, help="labelled frames (the paper's 155)")
    ap.add_argument("--finger-steps", type=int, default=500)
    ap.add_argument("--arms", default="paper-aug-100", help="comma-separated arm names of bench/study.py")
    ap.add_argument("--steps", type=int, default=8000, help="training steps (an arm may set its own)")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--max-steps", type=int, default=150)
    ap.add_argument("--driver", default="sim", choices=["sim", "sim-xarm7"])
    ap.add_argument("--look", default="studio", choices=LOOKS)
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--url", help="a running server instead of starting one (admin password: --password)")
    ap.add_argument("--password", default=PASSWORD)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    size = tuple(int(v) for v in args.resolution.split("x"))
    state = State(args.out / "state.json")
    # the recordings: the study's cache, so both benches meet the same demonstrations
    train = study.stage_record(args.task, args.demos, "train", args.recordings, size, look=args.look)
    heldout = study.stage_record(args.task, args.heldout, "heldout", args.recordings, size, look=args.look)
    n_aberrant = round(0.06 * args.demos) if args.aberrant < 0 else args.aberrant
    aberrant = study.stage_aberrant(args.task, n_aberrant, args.recordings, size) if n_aberrant else []
    labelling = train[: args.label_demos]
    with contextlib.ExitStack() as stack:
        base = args.url or stack.enter_context(product(args.out))
        api = Api(base, args.password)
        register_device(api, train[0])
        # first the demos whose frames are labelled, then the detector, then everything else with it
        first = [upload(api, f, state) for f in labelling]
        wait_processed(api, first, "reconstruct the labelling demos")
        label_fingers(api, labelling, state, args.labels, args.finger_steps)
        rest = [upload(api, f, state) for f in [*train[args.label_demos :], *aberrant, *heldout]]
        demos = wait_processed(api, first + rest, "reconstruct and label the demos")
        verdicts = review(api, demos, state)
        # the labelling demos were reconstructed before the detector existed: no gripper labels, left out
        kept = [int(k) for k, v in verdicts.items() if v["verdict"] == "accept" and int(k) not in first]
        dataset_id = build_dataset(api, args.task, kept, state)
        robot = {"task": args.task, "width": size[0], "height": size[1], "look": args.look}
        url = stack.enter_context(local_service(args.out / "robot", ROBOT_TOKEN, robot, args.driver))
        robot_id = register_robot(api, url, args.driver)
        metric_step = demo_metric_step(train)
        for name in [a for a in args.arms.split(",") if a]:
            arm = dict(study.arms(args.task)[name])
            if "kept_of" in arm:
                raise SystemExit(f"{name} is another arm's kept checkpoint: train {arm['kept_of'][0]} instead")
            if "ensemble_of" in arm:  # the product deploys one policy version at a time
                raise SystemExit(f"{name} is an ensemble of other arms: bench/study.py runs it")
            version = train_arm(api, name, arm, dataset_id, arm.pop("steps", args.steps), state)
            deploy_arm(api, name, version, robot_id, args, step_length(api, version, metric_step), state)
        report(api, args.task, state, {state["demos"][f.name] for f in aberrant})


if __name__ == "__main__":
    main()
