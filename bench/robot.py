"""Robot controller benchmarks: per-stage latency and control rate per simulated driver, e-stop
latency, watchdog behaviour, and the oracle's replay success over recorded demonstrations.

    .venv/bin/python bench/robot.py --oracle-demos 50 --cache /tmp/demoat-robot-bench
    .venv/bin/python bench/robot.py --skip-oracle                  # latency, e-stop, watchdog only
    .venv/bin/python bench/robot.py --report --cache DIR           # the oracle table from the cache

The oracle part is resumable: demonstrations are recorded once into ``--cache`` and each replay's
result is appended to a rows file there, so a rerun continues where the last one stopped.
Prints Markdown tables; docs/benchmarks.md records the figures with the machine they ran on.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from core.action import ACTION_LAYOUT  # noqa: E402
from core.evaluation import wilson_interval  # noqa: E402
from robot.control import EpisodeSpec, run_episode  # noqa: E402
from robot.drivers import make_robot  # noqa: E402
from robot.policies import ConstantPolicy, ReplayPolicy  # noqa: E402
from robot.recording import read_steps  # noqa: E402

DRIVERS = ("sim", "sim-xarm7")


def paper_policy(threads: int):
    """The paper's network (random weights; the latency does not depend on them) behind policy.runtime."""
    import torch

    from policy.models import build_model
    from policy.preprocess import Preprocess
    from policy.runtime import LoadedPolicy

    torch.set_num_threads(threads)
    pre = Preprocess()
    net = build_model("paper", {"input_size": pre.crop})
    cfg = {"task": "push", "action_layout": list(ACTION_LAYOUT), "median_metric_step_m": 0.012, "median_step_norm": 0.6}
    return LoadedPolicy(net, pre, cfg)


def latency(driver: str, policy, steps: int, width: int, height: int, out: Path) -> dict:
    robot = make_robot(driver, {"task": "push", "width": width, "height": height})
    with robot:
        robot.arm("bench")
        for _ in range(3):
            policy.predict(np.zeros((height, width, 3), np.uint8))  # warm up
        t = time.perf_counter()
        result = run_episode(
            robot, policy, EpisodeSpec(seed=3, split="heldout", max_steps=steps, rate_hz=10, record_video=False), out
        )
        wall = time.perf_counter() - t
    rows = [s["latency"] for s in read_steps(out) if "latency" in s and "safety_s" in s["latency"]]
    stage = {k: np.array([r[k] for r in rows]) * 1000 for k in ("capture_s", "inference_s", "safety_s", "command_s")}
    no_render = stage["inference_s"] + stage["safety_s"] + stage["command_s"]
    return {
        "driver": driver,
        "steps": len(rows),
        "outcome": result.outcome,
        "stage": stage,
        "inference_safety": stage["inference_s"] + stage["safety_s"],
        "rate_no_render": 1000 / float(np.mean(no_render)),
        "rate_all": len(rows) / (wall - 0.0),
        "rate_loop": result.summary["achieved_rate_hz"],
    }


def cpu_costs(threads: int, calls: int = 30) -> dict:
    """Wall and CPU time per call of the paper net's predict (1 and ``threads`` torch threads) and of
    the safety filter. CPU time barely depends on other processes: on a shared machine it is the
    better estimate of what an idle one would take."""
    import torch

    from core.action import Action
    from robot.safety import SafetyLayer, SafetyLimits

    out = {}
    img = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    for n in sorted({1, 2, threads}):
        policy = paper_policy(n)
        for _ in range(3):
            policy.predict(img)
        wall, cpu = [], []
        for _ in range(calls):
            w, c = time.perf_counter(), time.process_time()
            policy.predict(img)
            wall.append(time.perf_counter() - w)
            cpu.append(time.process_time() - c)
        out[f"inference, {n} thread{'s' if n > 1 else ''}"] = (np.median(wall) * 1000, np.median(cpu) * 1000)
    out.update(inference_stages(img))
    torch.set_num_threads(threads)
    layer = SafetyLayer(SafetyLimits())
    layer.arm("bench")
    ref = (np.eye(3), np.array([0.0, 0.0, 0.5]))
    a = Action(dx=np.array([0.01, 0.0, 0.005]))
    wall, cpu = [], []
    for _ in range(1000):
        w, c = time.perf_counter(), time.thread_time()
        layer.filter(a, ref, 0.1)
        wall.append(time.perf_counter() - w)
        cpu.append(time.thread_time() - c)
    out["safety filter"] = (np.median(wall) * 1000, np.median(cpu) * 1000)
    return out


def _timed(fn, calls: int) -> tuple[float, float]:
    """Median wall and CPU time of ``fn()`` in ms, after three warm-up calls."""
    for _ in range(3):
        fn()
    wall, cpu = [], []
    for _ in range(calls):
        w, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w)
        cpu.append(time.process_time() - c)
    return float(np.median(wall) * 1000), float(np.median(cpu) * 1000)


def _interleaved(fns: dict, calls: int) -> dict[str, tuple[float, float]]:
    """Median wall and CPU ms of each function, called in turn (order alternating), so that the
    machine's changing load falls on all of them alike."""
    times = {k: ([], []) for k in fns}
    names = list(fns)
    for k in names:
        for _ in range(3):
            fns[k]()
    for i in range(calls):
        for k in names if i % 2 else names[::-1]:
            w, c = time.perf_counter(), time.process_time()
            fns[k]()
            times[k][0].append(time.perf_counter() - w)
            times[k][1].append(time.process_time() - c)
    return {k: (float(np.median(w) * 1000), float(np.median(c) * 1000)) for k, (w, c) in times.items()}


def inference_stages(img: np.ndarray, calls: int = 30) -> dict:
    """Where one predict's time goes (one torch thread): the squash to 240×240, the preprocessing
    whole (the runtime's table look-up on the uint8 crop, and the float path it replaced: the same
    numbers), the network, and the action vector from its outputs."""
    import torch

    from policy.runtime import action_vectors

    torch.set_num_threads(1)
    policy = paper_policy(1)
    pre, net = policy.preprocess, policy.model
    x = pre(img)

    def float_path():  # the preprocessing before the table look-up, then the same network and vector
        x = pre.normalise(pre.centre_crop(pre.small_tensor(img))).contiguous(memory_format=torch.channels_last)
        return action_vectors(net(x)).float().cpu().numpy()

    with torch.inference_mode():
        y = net(x)
        assert np.array_equal(float_path()[0], policy.predict(img))  # the same numbers
        both = _interleaved({"now": lambda: policy.predict(img), "before": float_path}, 4 * calls)
        return {
            "  whole predict, in turn with the next row (now)": both["now"],
            "  whole predict with the float preprocessing (before)": both["before"],
            "  squash to 240×240 (cv2 INTER_AREA)": _timed(lambda: pre.small(img), calls),
            "  preprocessing, table look-up on the uint8 crop (now)": _timed(lambda: pre(img), calls),
            "  preprocessing, float path (before)": _timed(
                lambda: pre.normalise(pre.centre_crop(pre.small_tensor(img))).contiguous(
                    memory_format=torch.channels_last
                ),
                calls,
            ),
            "  network forward": _timed(lambda: net(x), calls),
            "  action vector (Gram–Schmidt, sigmoid, to NumPy)": _timed(
                lambda: action_vectors(y).float().cpu().numpy(), calls
            ),
        }


def oracle_loop_rate(driver: str, cache: Path) -> dict:
    """The loop's own rate with a policy that costs nothing (the oracle), rendering excluded."""
    folder = record_demos(cache, [("push", 7000)])["push", 7000]
    robot = make_robot(driver, {"task": "push", "width": 320, "height": 240})
    with robot, tempfile.TemporaryDirectory() as tmp:
        robot.arm("bench")
        policy = ReplayPolicy.from_episode(folder, 10)
        run_episode(
            robot, policy, EpisodeSpec(seed=7000, split="heldout", max_steps=len(policy) + 20, record_video=False), tmp
        )
        rows = [s["latency"] for s in read_steps(tmp) if "safety_s" in s.get("latency", {})]
    per = np.array([r["inference_s"] + r["safety_s"] + r["command_s"] for r in rows])
    return {"steps": len(rows), "median_ms": float(np.median(per)) * 1000, "rate": 1 / float(np.mean(per))}


def estop_trials(driver: str, trials: int, out: Path) -> list[float]:
    robot = make_robot(driver, {"task": "push", "width": 160, "height": 120})
    rng = np.random.default_rng(0)
    lat = []
    with robot:
        for i in range(trials):
            robot.reset_fault("bench")
            robot.arm("bench")
            delay = float(rng.uniform(0.2, 0.6))
            started = threading.Event()

            def press(delay=delay, started=started):
                started.wait()
                time.sleep(delay)
                robot.emergency_stop("bench")

            threading.Thread(target=press, daemon=True).start()
            policy = ConstantPolicy(np.r_[0, 0, 1.0, 1, 0, 0, 0, 1, 0, 0], task="push", step_m=0.005)
            result = run_episode(
                robot,
                policy,
                EpisodeSpec(seed=5, split="heldout", max_steps=10000, rate_hz=10, record_video=False),
                out / f"estop{i}",
                on_step=lambda r, s=started: s.set(),
            )
            assert result.outcome == "estop", result.outcome
            lat.append(result.summary["estop_latency_s"])
        robot.reset_fault("bench")
    return lat


class Hang:
    """Answers three times, then hangs in inference longer than the watchdog's stop time."""

    def __init__(self, hang_s: float) -> None:
        self.n, self.hang_s, self.hung_at = 0, hang_s, None
        self.config = {"task": "push", "action_layout": list(ACTION_LAYOUT), "median_step_m": 0.005}

    def predict(self, image):
        self.n += 1
        if self.n == 4:
            self.hung_at = time.time()
            time.sleep(self.hang_s)
        return np.r_[0, 0, 1.0, 1, 0, 0, 0, 1, 0, 0]


def watchdog(driver: str, out: Path) -> dict:
    robot = make_robot(driver, {"task": "push", "width": 64, "height": 48})
    with robot:
        robot.arm("bench")
        lim = robot.safety.limits
        policy = Hang(lim.watchdog_stop_s + 0.5)
        result = run_episode(
            robot, policy, EpisodeSpec(seed=5, split="heldout", max_steps=50, rate_hz=10, record_video=False), out
        )
        events = json.loads((out / "events.json").read_text())
    hold = next(e for e in events if e["kind"] == "hold")
    stop = next(e for e in events if e["kind"] == "watchdog_stop")
    return {
        "driver": driver,
        "outcome": result.outcome,
        "hold_s": hold["time"] - policy.hung_at,
        "stop_s": stop["time"] - policy.hung_at,
        "hold_cfg": lim.watchdog_hold_s,
        "stop_cfg": lim.watchdog_stop_s,
        "steps": result.steps,
    }


# --- oracle ---------------------------------------------------------------------------------------


def demo_list(n: int) -> list[tuple[str, int]]:
    """Half push, half stack, held-out rooms and objects, seeds disjoint from the test suite's."""
    return [("push" if i % 2 == 0 else "stack", 7000 + i) for i in range(n)]


def record_demos(cache: Path, demos: list[tuple[str, int]]) -> dict[tuple[str, int], Path]:
    from sim.record import EpisodeConfig, record_episode

    out = {}
    for task, seed in demos:
        folder = cache / "demos" / f"{task}_{seed}"
        if not (folder / "meta.json").exists():
            t = time.perf_counter()
            r = record_episode(EpisodeConfig(task=task, seed=seed, split="heldout", width=64, height=48), folder)
            print(f"  recorded {task} {seed}: success {r.success} ({time.perf_counter() - t:.1f} s)", file=sys.stderr)
        out[task, seed] = folder
    return out


def oracle(cache: Path, demos: list[tuple[str, int]], drivers: list[str], rate: float) -> list[dict]:
    folders = record_demos(cache, demos)
    rows_path = cache / "oracle_rows.jsonl"
    done = {}
    if rows_path.exists():
        for line in rows_path.read_text().splitlines():
            r = json.loads(line)
            done[r["driver"], r["task"], r["seed"], r["rate_hz"]] = r
    robots = {}
    try:
        with rows_path.open("a") as rows:
            for driver in drivers:
                for task, seed in demos:
                    key = (driver, task, seed, rate)
                    if key in done:
                        continue
                    meta = json.loads((folders[task, seed] / "meta.json").read_text())
                    if not meta["success"]:
                        row = {"driver": driver, "task": task, "seed": seed, "rate_hz": rate, "demo_success": False}
                    else:
                        if (driver, task) not in robots:
                            robots[driver, task] = make_robot(driver, {"task": task, "width": 64, "height": 48})
                            robots[driver, task].connect()
                        robot = robots[driver, task]
                        robot.reset_fault("bench")
                        robot.arm("bench")
                        policy = ReplayPolicy.from_episode(folders[task, seed], rate_hz=rate)
                        with tempfile.TemporaryDirectory() as tmp:
                            t = time.perf_counter()
                            try:
                                res = run_episode(
                                    robot,
                                    policy,
                                    EpisodeSpec(
                                        seed=seed,
                                        split="heldout",
                                        max_steps=len(policy) + 20,
                                        rate_hz=rate,
                                        record_video=False,
                                    ),
                                    tmp,
                                )
                                outcome, clipped = res.outcome, res.summary["clipped_steps"]
                            except Exception as e:  # noqa: BLE001 - an unreachable start is a failed replay
                                outcome, clipped = f"error: {e}", None
                        row = {
                            "driver": driver,
                            "task": task,
                            "seed": seed,
                            "rate_hz": rate,
                            "demo_success": True,
                            "outcome": outcome,
                            "success": outcome == "success",
                            "clipped_steps": clipped,
                            "steps": len(policy),
                            "seconds": round(time.perf_counter() - t, 2),
                        }
                        print(f"  {driver} {task} {seed}: {outcome}", file=sys.stderr)
                    rows.write(json.dumps(row) + "\n")
                    rows.flush()
                    done[key] = row
    finally:
        for r in robots.values():
            r.disconnect()
    return [done[k] for k in done if k[0] in drivers and k[3] == rate and (k[1], k[2]) in set(demos)]


def oracle_table(rows: list[dict]) -> None:
    print("\n| driver | task | demos (successful) | oracle successes | rate | Wilson 95 % | clipped steps |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for driver in sorted({r["driver"] for r in rows}):
        for task in ("push", "stack", "all"):
            sel = [r for r in rows if r["driver"] == driver and (task == "all" or r["task"] == task)]
            good = [r for r in sel if r["demo_success"]]
            k = sum(r["success"] for r in good)
            lo, hi = wilson_interval(k, len(good))
            clipped = sum(r.get("clipped_steps") or 0 for r in good)
            rate = f"{100 * k / len(good):.1f} %" if good else "-"
            print(
                f"| {driver} | {task} | {len(sel)} ({len(good)}) | {k} | {rate} | {100 * lo:.1f}–{100 * hi:.1f} % "
                f"| {clipped} |"
            )
    fails = [r for r in rows if r["demo_success"] and not r["success"]]
    for r in fails:
        print(f"- failed: {r['driver']} {r['task']} seed {r['seed']}: {r['outcome']}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=60, help="steps per latency episode")
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads for the paper net (1: two threads on two shared cores wait on each other)",
    )
    ap.add_argument("--estop-trials", type=int, default=10)
    ap.add_argument("--oracle-demos", type=int, default=50)
    ap.add_argument("--oracle-drivers", default="sim,sim-xarm7")
    ap.add_argument("--rate", type=float, default=10.0, help="oracle control rate, Hz")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/demoat-robot-bench"))
    ap.add_argument("--skip-oracle", action="store_true")
    ap.add_argument("--only-oracle", action="store_true")
    ap.add_argument("--report", action="store_true", help="print the oracle table from the cache; run nothing")
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    drivers = [d for d in args.oracle_drivers.split(",") if d]

    print(
        f"machine: {platform.machine()}, {os.cpu_count()} CPU cores, python {platform.python_version()}, "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    if args.report:
        rows_path = args.cache / "oracle_rows.jsonl"
        rows = [json.loads(x) for x in rows_path.read_text().splitlines()] if rows_path.exists() else []
        oracle_table([r for r in rows if r["rate_hz"] == args.rate and r["driver"] in drivers])
        return
    if not args.only_oracle:
        policy = paper_policy(args.threads)
        print(
            "\nPer-stage latency, stepwise at 10 Hz, the paper's network (224×224 input, random weights) "
            f"on {args.threads} torch threads, 320×240 camera:\n"
        )
        print(
            "| driver | steps | capture (render) | inference | safety | command | inference + safety "
            "| steps/s without rendering | steps/s with rendering |"
        )
        print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
        with tempfile.TemporaryDirectory() as tmp:
            for driver in DRIVERS:
                r = latency(driver, policy, args.steps, 320, 240, Path(tmp) / driver)
                s = r["stage"]

                def ms(a):
                    return f"{np.median(a):.2f} / {np.percentile(a, 95):.2f}"

                print(
                    f"| {driver} | {r['steps']} | {ms(s['capture_s'])} | {ms(s['inference_s'])} "
                    f"| {ms(s['safety_s'])} | {ms(s['command_s'])} | {ms(r['inference_safety'])} "
                    f"| {r['rate_no_render']:.1f} | {r['rate_loop']:.1f} |"
                )
            print("\n(milliseconds, median / 95th percentile)")
            print(
                "\nWall and CPU time per call (median of 30; 1000 for the safety filter; CPU time is the "
                "estimate for an idle machine; the indented rows are one predict's parts, on one thread):\n"
            )
            print("| stage | wall (ms) | CPU (ms) |\n| --- | --- | --- |")
            for name, (wall, cpu) in cpu_costs(args.threads).items():
                print(f"| {name} | {wall:.2f} | {cpu:.2f} |")
            print("\nThe loop's own cost with the oracle policy (inference + safety + command, rendering excluded):\n")
            print("| driver | steps | median per step (ms) | steps/s |\n| --- | --- | --- | --- |")
            for driver in DRIVERS:
                r = oracle_loop_rate(driver, args.cache)
                print(f"| {driver} | {r['steps']} | {r['median_ms']:.2f} | {r['rate']:.0f} |")
            print(
                "\nE-stop, request to the driver's confirmed stop, during stepwise episodes at 10 Hz (period 100 ms):\n"
            )
            print("| driver | trials | median | max | within one period |\n| --- | --- | --- | --- | --- |")
            for driver in DRIVERS:
                lat = np.array(estop_trials(driver, args.estop_trials, Path(tmp) / f"estop-{driver}")) * 1000
                print(
                    f"| {driver} | {len(lat)} | {np.median(lat):.2f} ms | {lat.max():.2f} ms "
                    f"| {int((lat < 100).sum())}/{len(lat)} |"
                )
            print("\nWatchdog: inference hangs after three steps (configured hold / stop times):\n")
            print("| driver | outcome | hold after | stop after | configured | steps recorded |")
            print("| --- | --- | --- | --- | --- | --- |")
            for driver in DRIVERS:
                w = watchdog(driver, Path(tmp) / f"wd-{driver}")
                print(
                    f"| {driver} | {w['outcome']} | {w['hold_s']:.3f} s | {w['stop_s']:.3f} s "
                    f"| {w['hold_cfg']} / {w['stop_cfg']} s | {w['steps']} |"
                )
    if not args.skip_oracle:
        t = time.perf_counter()
        rows = oracle(args.cache, demo_list(args.oracle_demos), drivers, args.rate)
        print(
            f"\nOracle replay at {args.rate:g} Hz of {args.oracle_demos} recorded held-out demonstrations "
            f"({time.perf_counter() - t:.0f} s this run):"
        )
        oracle_table(rows)


if __name__ == "__main__":
    main()
