"""What a device calibration is worth: each real set reconstructed by the pipeline with its known
intrinsics (what a calibration gives: pinhole and, for the TUM Kinect, its distortion, held fixed)
and self-calibrated (SIMPLE_RADIAL refined in bundle adjustment), against the sets' ground truth.

    nice -n 10 .venv/bin/python bench/calibration.py --out /tmp/demoat-calibration-bench
    nice -n 10 .venv/bin/python bench/calibration.py --mapper global --out /tmp/demoat-calibration-bench

Sets: ../shared/data/video/tum-fr1-rpy (hand-held Kinect video, 300 frames, 100 sampled at the
pipeline's 10 fps) and ../shared/data/sfm/{templeRing,fountain-P11} (posed photographs). Each
finished run is one line of OUT/rows.jsonl, so an interrupted run resumes; --report only prints.
--mapper picks COLMAP's mapper (workers.pipeline.options.MAPPERS; each cached apart, the table has
every mapper run so far).
Focal error is the self-calibrated focal length against the true fx (with known intrinsics it is
held at the true value); trajectory errors are after a Sim(3) alignment of the camera centres.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from core.geometry import rotation_angle  # noqa: E402
from core.trajectory import Trajectory, ate_rmse, path_length, read_tum  # noqa: E402
from workers.pipeline.offline import run_offline  # noqa: E402
from workers.pipeline.options import MAPPERS, PipelineOptions  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"


def sets() -> list[dict]:
    """The real sets present, each with its source, ground truth, true intrinsics and frame stamps."""
    out = []
    tum = SHARED / "video" / "tum-fr1-rpy"
    if (tum / "video.mp4").exists():
        k = json.loads((tum / "intrinsics.json").read_text())
        out.append(
            {
                "set": "tum-fr1-rpy",
                "source": tum / "video.mp4",
                "gt": tum / "groundtruth.txt",
                "K": [k["fx"], k["fy"], k["cx"], k["cy"]],
                "distortion": k["distortion_k1_k2_p1_p2_k3"],
            }
        )
    for name in ("templeRing", "fountain-P11"):
        d = SHARED / "sfm" / name
        if (d / "images").exists():
            k = json.loads((d / "intrinsics.json").read_text())["frames"][0]  # one camera for the set
            out.append(
                {
                    "set": name,
                    "source": d / "images",
                    "gt": d / "groundtruth.txt",
                    "K": [k["fx"], k["fy"], k["cx"], k["cy"]],
                    "distortion": None,
                }
            )
    return out


def focal(camera: dict) -> float:
    """The reconstruction's focal length in pixels: f, or fx for the models with fx and fy."""
    p = camera["params"]
    return float(p[0])


def pose_errors(est: Trajectory, gt: Trajectory) -> dict:
    """ATE (Sim(3)-aligned centres) and the median orientation error after the same alignment, each
    estimated frame against the ground truth nearest in time."""
    idx = [int(np.argmin(np.abs(gt.stamps - s))) for s in est.stamps]
    gc, gR = gt.c[idx], gt.R[idx]
    ate, (_s, R_align, _t) = ate_rmse(est.c, gc)
    rot = [np.degrees(rotation_angle((R_align @ Re).T @ Rg)) for Re, Rg in zip(est.R, gR, strict=True)]
    return {
        "ate_m": ate,
        "ate_frac": ate / max(path_length(gc), 1e-9),
        "rot_med_deg": float(np.median(rot)),
    }


def run(s: dict, arm: str, out: Path, mapper: str = "incremental") -> dict:
    known = arm == "known"
    ws = out / (f"{s['set']}-{arm}" + ("" if mapper == "incremental" else f"-{mapper}"))
    t = time.perf_counter()
    try:
        report = run_offline(
            s["source"],
            ws,
            PipelineOptions(mapper=mapper),
            intrinsics=s["K"] if known else None,
            distortion=s["distortion"] if known else None,
        )
    except ValueError as e:
        return {"set": s["set"], "arm": arm, "mapper": mapper, "error": str(e), "seconds": time.perf_counter() - t}
    row = {
        "set": s["set"],
        "arm": arm,
        "mapper": mapper,
        "frames": report["frames"],
        "registered": report["registered"],
        "model": report["camera"]["model"],
        "focal_px": focal(report["camera"]),
        "true_fx": s["K"][0],
        "flags": [f["flag"] for f in report["flags"]],
        "seconds": time.perf_counter() - t,
        "sfm_seconds": json.loads((ws / "reconstruction.json").read_text())["seconds"],
        "load": os.getloadavg()[0],
    }
    row["focal_err"] = row["focal_px"] / s["K"][0] - 1
    row.update(pose_errors(read_tum(ws / "trajectory.txt"), read_tum(s["gt"])))
    return row


def table(rows: list[dict]) -> str:
    lines = [
        "| set | intrinsics | mapper | camera | registered | focal (true fx) | focal error | ATE / path | "
        "median orientation error | flags | seconds (load) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        arm = "known, held fixed" if r["arm"] == "known" else "self-calibrated"
        mapper = r.get("mapper", "incremental")  # rows from before the mapper was a choice
        if "error" in r:
            lines.append(f"| {r['set']} | {arm} | {mapper} | — | failed: {r['error']} | | | | | | {r['seconds']:.0f} |")
            continue
        lines.append(
            f"| {r['set']} | {arm} | {mapper} | {r['model']} | {r['registered']}/{r['frames']} | "
            f"{r['focal_px']:.1f} ({r['true_fx']:.1f}) | {100 * r['focal_err']:+.1f} % | "
            f"{100 * r['ate_frac']:.2f} % ({1000 * r['ate_m']:.1f} mm) | {r['rot_med_deg']:.2f}° | "
            f"{', '.join(r['flags']) or 'none'} | {r['seconds']:.0f} ({r['load']:.1f}) |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("/tmp/demoat-calibration-bench"))
    ap.add_argument("--report", action="store_true", help="only print the table of the runs finished so far")
    ap.add_argument("--mapper", choices=MAPPERS, default="incremental", help="COLMAP's mapper for the runs")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    cache = args.out / "rows.jsonl"
    done = {}
    if cache.exists():
        for line in cache.read_text().splitlines():
            r = json.loads(line)
            done[(r["set"], r["arm"], r.get("mapper", "incremental"))] = r
    rows = []
    for s in sets():
        for arm in ("self", "known"):
            key = (s["set"], arm, args.mapper)
            if key not in done and not args.report:
                print(f"  {s['set']} {arm} ({args.mapper})…", file=sys.stderr, flush=True)
                done[key] = run(s, arm, args.out, args.mapper)
                with open(cache, "a") as f:
                    f.write(json.dumps(done[key]) + "\n")
        rows += [done[k] for k in done if k[0] == s["set"]]
    if not rows:
        print(f"(no real sets under {SHARED}: nothing to measure)")
        return
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}\n")
    print(table(rows))


if __name__ == "__main__":
    main()
