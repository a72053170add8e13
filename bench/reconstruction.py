"""Reconstruction accuracy and speed on simulated episodes (with ground truth), on the real posed
photographs in ../shared/data/sfm and the real hand-held video in ../shared/data/video, and how well
quality flags catch aberrant episodes.

    .venv/bin/python bench/reconstruction.py --episodes 50 --aberrant 20 --out /tmp/recon-bench
    .venv/bin/python bench/reconstruction.py --episodes 10 --aberrant 0 --skip-real --look home --out /tmp/recon-home
    nice -n 10 .venv/bin/python bench/reconstruction.py --skip-sim --video-repeats 3 --video-fps 10,30

Real video rows say where the reconstruction's time goes (SIFT extraction, sequential matching,
keyframe loop matching, incremental mapping with the models it started), with the load average
they ran under; each finished run is a line of OUT/video-rows-<config>.jsonl (resumable).

Prints Markdown tables; docs/benchmarks.md records the figures with the machine they ran on.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

import sim  # noqa: E402,F401
from core.geometry import relative_motion, rotation_angle  # noqa: E402
from core.trajectory import Trajectory, ate_rmse, path_length, read_tum  # noqa: E402
from sim.record import ABERRATIONS, EpisodeConfig, record_episode  # noqa: E402
from sim.scene import LOOKS  # noqa: E402
from workers.pipeline.offline import run_offline  # noqa: E402
from workers.pipeline.options import PipelineOptions  # noqa: E402


def evaluate(est: Trajectory, gt: Trajectory) -> dict:
    """Accuracy of an estimated trajectory against ground truth at the same stamps."""
    ate, (s, Ra, _t) = ate_rmse(est.c, gt.c)
    length = path_length(gt.c)
    rot_err, dir_err = [], []
    for k in range(len(est) - 1):
        dx_e, dR_e = relative_motion(est.R[k], est.c[k], est.R[k + 1], est.c[k + 1])
        dx_g, dR_g = relative_motion(gt.R[k], gt.c[k], gt.R[k + 1], gt.c[k + 1])
        rot_err.append(np.degrees(rotation_angle(dR_e.T @ dR_g)))
        if np.linalg.norm(dx_g) > 0.002 and np.linalg.norm(dx_e) > 0:
            cos = dx_e @ dx_g / (np.linalg.norm(dx_e) * np.linalg.norm(dx_g))
            dir_err.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return {
        "ate_m": ate,
        "ate_frac": ate / max(length, 1e-9),
        "path_m": length,
        "rot_med_deg": float(np.median(rot_err)) if rot_err else float("nan"),
        "dir_med_deg": float(np.median(dir_err)) if dir_err else float("nan"),
    }


def matched(est_path: Path, gt: Trajectory, stamp_to_index) -> tuple[Trajectory, Trajectory]:
    est = read_tum(est_path)
    idx = [stamp_to_index(s) for s in est.stamps]
    return est, Trajectory(gt.stamps[idx], gt.R[idx], gt.c[idx])


def run_tag(sfm: dict) -> str:
    """Names a configuration's rows file, so runs of different settings never mix."""
    return sfm["mapper"] + ("-upsample" if sfm["upsample"] else "")


def sim_rows(
    n: int, n_aberrant: int, out: Path, sfm: dict, seed_offset: int = 0, look: str = "studio"
) -> tuple[list[dict], list[dict]]:
    good, bad = [], []
    base_good, base_bad = 20_000 + seed_offset, 30_000 + seed_offset
    good_plan = [("push" if i % 2 == 0 else "stack", base_good + i, None) for i in range(n)]
    bad_plan = [
        ("push" if i % 2 == 0 else "stack", base_bad + i, ABERRATIONS[i % len(ABERRATIONS)]) for i in range(n_aberrant)
    ]
    # interleaved, so that a run cut short has measured both kinds in proportion
    order = {p: k / len(good_plan) for k, p in enumerate(good_plan)}
    order.update({p: (k + 0.5) / len(bad_plan) for k, p in enumerate(bad_plan)})
    plan = sorted(good_plan + bad_plan, key=order.__getitem__)
    done_file = out / f"rows-{run_tag(sfm)}.jsonl"  # one finished episode per line: an interrupted run resumes
    done = {}
    if done_file.exists():
        for line in done_file.read_text().splitlines():
            r = json.loads(line)
            done[(r["task"], r["seed"])] = r
    for k, (task, seed, ab) in enumerate(plan):
        if (task, seed) in done:
            (bad if ab else good).append(done[(task, seed)])
            continue
        ep = out / f"{task}_{seed}"
        if not (ep / "meta.json").exists():
            record_episode(EpisodeConfig(task=task, seed=seed, aberrant=ab, look=look), ep)
        meta = json.loads((ep / "meta.json").read_text())
        if meta.get("look", "studio") != look:
            was = meta.get("look", "studio")
            raise SystemExit(f"{ep} was recorded in the {was} look: give each look its own --out")
        gt = read_tum(ep / "groundtruth.txt")
        recon = ep / f"recon-{run_tag(sfm)}"  # one workspace per configuration: runs never overwrite each other
        t = time.perf_counter()
        try:
            report = run_offline(ep / "video.mp4", recon, PipelineOptions(**sfm), mask=ep / "tool_mask.png")
        except ValueError as e:  # nothing reconstructed: a failure the annotator would see
            report = {"frames": 0, "registered": 0, "flags": [{"flag": "failed", "reason": str(e)}], "seconds": {}}
        secs = time.perf_counter() - t
        row = {
            "task": task,
            "seed": seed,
            "aberrant": ab,
            "frames": report["frames"],
            "registered": report["registered"],
            "flags": [f["flag"] for f in report["flags"]],
            "points_seen": report.get("metrics", {}).get("median_points_seen"),
            "seconds": secs,
            "video_frames": len(meta["frames"]),
        }
        if report["registered"] >= 2:
            stamp_index = {round(s, 4): i for i, s in enumerate(gt.stamps)}
            est, g = matched(recon / "trajectory.txt", gt, lambda s, index=stamp_index: index[round(s, 4)])
            row.update(evaluate(est, g))
        (bad if ab else good).append(row)
        with open(done_file, "a") as f:
            f.write(json.dumps(row) + "\n")
        print(
            f"  {k + 1}/{len(plan)} {task} {seed} {ab or 'good'}: {row['registered']}/{row['frames']} "
            f"flags={row['flags']} {secs:.0f}s",
            file=sys.stderr,
            flush=True,
        )
    return good, bad


def real_rows(sfm: dict, out: Path) -> list[dict]:
    rows = []
    base = ROOT.parent / "shared" / "data" / "sfm"
    if not base.exists():
        print(f"(skipping real photographs: {base} is absent)", file=sys.stderr)
        return rows
    for name in ("templeRing", "fountain-P11"):
        d = base / name
        gt = read_tum(d / "groundtruth.txt")
        K = json.loads((d / "intrinsics.json").read_text())
        for known in (False, True):
            intr = None
            if known:
                k = K["frames"][0]  # one camera for the whole set
                intr = [k["fx"], k["fy"], k["cx"], k["cy"]]
            t = time.perf_counter()
            recon = out / f"{name}-{'K' if known else 'self'}-{run_tag(sfm)}"
            report = run_offline(d / "images", recon, PipelineOptions(**sfm), intrinsics=intr)
            secs = time.perf_counter() - t
            est, g = matched(recon / "trajectory.txt", gt, lambda s: int(round(s)))
            rows.append(
                {
                    "set": name,
                    "intrinsics": "given" if known else "self-calibrated",
                    "frames": report["frames"],
                    "registered": report["registered"],
                    "flags": [f["flag"] for f in report["flags"]],
                    "points_seen": report["metrics"].get("median_points_seen"),
                    "seconds": secs,
                    **evaluate(est, g),
                }
            )
    return rows


def video_rows(sfm: dict, out: Path, repeats: int, fps_list: list[float]) -> list[dict]:
    """Each real video at each sampling rate, ``repeats`` times: accuracy and the time per phase."""
    import os

    from bench.calibration import pose_errors  # the same errors as the calibration benchmark's

    base = ROOT.parent / "shared" / "data" / "video"
    sets = sorted(d for d in base.glob("*") if (d / "video.mp4").exists() and (d / "groundtruth.txt").exists())
    if not sets:
        print(f"(skipping real video: none under {base})", file=sys.stderr)
        return []
    cache = out / f"video-rows-{run_tag(sfm)}.jsonl"
    done = {}
    if cache.exists():
        for line in cache.read_text().splitlines():
            r = json.loads(line)
            done[(r["set"], r["fps"], r["repeat"])] = r
    rows = []
    for d in sets:
        gt = read_tum(d / "groundtruth.txt")
        for fps in fps_list:
            for k in range(repeats):
                key = (d.name, fps, k)
                if key not in done:
                    print(f"  {d.name} at {fps:g} fps, run {k + 1}/{repeats}…", file=sys.stderr, flush=True)
                    recon = out / f"video-{d.name}-{fps:g}fps-{k}-{run_tag(sfm)}"
                    load = os.getloadavg()[0]
                    t = time.perf_counter()
                    report = run_offline(d / "video.mp4", recon, PipelineOptions(frames_fps=fps, **sfm))
                    secs = time.perf_counter() - t
                    rec = json.loads((recon / "reconstruction.json").read_text())
                    errors = pose_errors(read_tum(recon / "trajectory.txt"), gt)
                    done[key] = {
                        "set": d.name,
                        "fps": fps,
                        "repeat": k,
                        "frames": report["frames"],
                        "registered": report["registered"],
                        "ate_frac": errors["ate_frac"],
                        "orient_med_deg": errors["rot_med_deg"],
                        "flags": [f["flag"] for f in report["flags"]],
                        "points_seen": report["metrics"].get("median_points_seen"),
                        "seconds": secs,
                        "video_frames": int(len(gt.stamps)),
                        "sfm": rec["seconds"],
                        "load": (load + os.getloadavg()[0]) / 2,
                    }
                    with open(cache, "a") as f:
                        f.write(json.dumps(done[key]) + "\n")
                rows.append(done[key])
    return rows


def print_video(rows: list[dict]) -> None:
    print(
        "\n| video | sampled fps | run | registered | ATE / path | median orientation error | "
        "3D points per frame (median) | flags | "
        "features s | matching s | loop matching s | mapping s (models started) | whole pipeline s | "
        "s per video frame | load |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        s = r["sfm"]
        stopped = " stopped at its limit" if s.get("mapping_stopped_at_limit") else ""
        print(
            f"| {r['set']} | {r['fps']:g} | {r['repeat'] + 1} | {r['registered']}/{r['frames']} | "
            f"{100 * r['ate_frac']:.2f} % | {r['orient_med_deg']:.1f}° | {seen(r)} | "
            f"{', '.join(r['flags']) or 'none'} | "
            f"{s['features']:.1f} | {s['matching']:.1f} | {s.get('loop_matching', 0):.1f} | "
            f"{s['mapping']:.1f} ({s.get('mapping_models_started', '?')}){stopped} | {r['seconds']:.0f} | "
            f"{r['seconds'] / r['video_frames']:.3f} | {r['load']:.1f} |"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--aberrant", type=int, default=20)
    ap.add_argument("--mapper", choices=["incremental", "global"], default="incremental")
    ap.add_argument("--upsample", action="store_true", help="SIFT on frames upsampled ×2 (COLMAP's default)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/demoat-recon-bench"))
    ap.add_argument("--skip-sim", action="store_true")
    ap.add_argument("--skip-real", action="store_true", help="only the simulated episodes")
    ap.add_argument("--video-repeats", type=int, default=1, help="runs of each real video (its time varies)")
    ap.add_argument("--video-fps", default="10", help="sampling rates for the real video, e.g. 10,30")
    ap.add_argument(
        "--seed-offset",
        type=int,
        default=0,
        help="shift episode seeds (good from 20000, aberrant from 30000) to measure on unseen episodes",
    )
    ap.add_argument("--reassess", action="store_true", help="only recompute flags of the run in --out")
    ap.add_argument("--report", action="store_true", help="only print the tables of the episodes measured so far")
    ap.add_argument("--look", choices=LOOKS, default="studio", help="the rooms' surfaces (sim.scene.LOOKS); own --out")
    args = ap.parse_args()
    sfm = {"mapper": args.mapper, "upsample": args.upsample}
    if args.report:
        report(args.out, sfm)
        return
    if args.reassess:
        reassess(args.out, sfm)
        return
    args.out.mkdir(parents=True, exist_ok=True)
    print(
        f"machine: {platform.machine()}, python {platform.python_version()}, {run_tag(sfm)}, "
        f"seed offset {args.seed_offset}\n"
    )

    real = [] if args.skip_real else real_rows(sfm, args.out)
    if real:
        print(
            "| set | intrinsics | registered | ATE | ATE / path | median rel. rotation error | "
            "median action direction error | 3D points per frame (median) | flags | seconds |\n"
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
        )
        for r in real:
            print(
                f"| {r['set']} | {r['intrinsics']} | {r['registered']}/{r['frames']} | {1000 * r['ate_m']:.1f} mm | "
                f"{100 * r['ate_frac']:.2f} % | {r['rot_med_deg']:.3f}° | {r['dir_med_deg']:.2f}° | "
                f"{seen(r)} | {', '.join(r['flags']) or 'none'} | {r['seconds']:.0f} |"
            )
    if not args.skip_real:
        print_video(video_rows(sfm, args.out, args.video_repeats, [float(v) for v in args.video_fps.split(",")]))
    if args.skip_sim:
        return
    good, bad = sim_rows(args.episodes, args.aberrant, args.out, sfm, args.seed_offset, args.look)
    print_sim(good, bad)
    (args.out / f"rows-{run_tag(sfm)}.json").write_text(
        json.dumps({"good": good, "aberrant": bad, "real": real}, indent=1)
    )


def print_sim(good: list[dict], bad: list[dict]) -> None:
    print(
        "\n| task | episodes | fully registered | frames registered | ATE / path (median, worst) | "
        "median rel. rotation error | median action direction error | s per sampled frame | s per video frame |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for task in ("push", "stack", "all"):
        rows = [r for r in good if task in ("all", r["task"])]
        if not rows:
            continue
        full = sum(r["registered"] == r["frames"] for r in rows)
        reg = sum(r["registered"] for r in rows) / max(1, sum(r["frames"] for r in rows))
        ok = [r for r in rows if "ate_frac" in r]
        fr = np.array([r["ate_frac"] for r in ok])
        print(
            f"| {task} | {len(rows)} | {full}/{len(rows)} ({100 * full / len(rows):.0f} %) | {100 * reg:.1f} % | "
            f"{100 * np.median(fr):.3f} %, {100 * fr.max():.3f} % | {np.median([r['rot_med_deg'] for r in ok]):.3f}° | "
            f"{np.nanmedian([r['dir_med_deg'] for r in ok]):.2f}° | "
            f"{sum(r['seconds'] for r in rows) / sum(r['frames'] for r in rows):.2f} | "
            f"{sum(r['seconds'] for r in rows) / sum(r['video_frames'] for r in rows):.3f} |"
        )
    print_flags(good, bad)


def report(out: Path, sfm: dict) -> None:
    """The tables of the episodes a run (finished or not) has measured so far."""
    rows = [json.loads(line) for line in (out / f"rows-{run_tag(sfm)}.jsonl").read_text().splitlines()]
    print_sim([r for r in rows if not r["aberrant"]], [r for r in rows if r["aberrant"]])


def seen(r: dict) -> str:
    """A row's median 3D points per registered frame (rows measured before it was kept: –)."""
    return "–" if r.get("points_seen") is None else f"{r['points_seen']:.0f}"


def seen_range(rows: list[dict]) -> str:
    """The least and the most of the rows' median 3D points per frame."""
    v = [r["points_seen"] for r in rows if r.get("points_seen") is not None]
    return f"{min(v):.0f}–{max(v):.0f}" if v else "–"


def print_flags(good: list[dict], bad: list[dict]) -> None:
    flagged_good = [r for r in good if r["flags"]]
    print(
        f"\ngood episodes flagged: {len(flagged_good)}/{len(good)} "
        f"({', '.join(sorted({f for r in flagged_good for f in r['flags']})) or 'none'}); "
        f"3D points per frame (median of each): {seen_range(good)}"
    )
    print(
        "\n| aberration | episodes | flagged | flags raised | 3D points per frame (median of each) |\n"
        "| --- | --- | --- | --- | --- |"
    )
    for ab in ABERRATIONS:
        rows = [r for r in bad if r["aberrant"] == ab]
        if rows:
            n = sum(bool(r["flags"]) for r in rows)
            print(
                f"| {ab} | {len(rows)} | {n}/{len(rows)} | "
                f"{', '.join(sorted({f for r in rows for f in r['flags']}))} | {seen_range(rows)} |"
            )
    if bad:
        n = sum(bool(r["flags"]) for r in bad)
        print(f"\naberrant episodes flagged: {n}/{len(bad)} ({100 * n / len(bad):.0f} %)")


def reassess(out: Path, sfm: dict) -> None:
    """Recompute the quality flags of a finished run with the current rules (no reconstruction)."""
    from workers.pipeline.stages import StageContext, StageInputs, quality

    rows = json.loads((out / f"rows-{run_tag(sfm)}.json").read_text())
    for r in rows["good"] + rows["aberrant"]:
        ep = out / f"{r['task']}_{r['seed']}"
        recon = ep / f"recon-{run_tag(sfm)}"
        if (recon / "reconstruction.json").exists() and r["registered"] >= 2:
            r["flags"] = [f["flag"] for f in quality(StageContext(recon, StageInputs(video=ep / "video.mp4")))["flags"]]
    print_flags(rows["good"], rows["aberrant"])


if __name__ == "__main__":
    main()
