"""``demoat reconstruct``: the pipeline's stages on a local video or image folder."""

from __future__ import annotations

import json
import time
from pathlib import Path

from core.frames import IMAGE_SUFFIXES
from workers.pipeline.options import PipelineOptions
from workers.pipeline.stages import STAGES, StageContext, StageInputs


def run_offline(
    source: Path,
    out: Path,
    options: PipelineOptions | None = None,
    *,
    mask: Path | None = None,
    intrinsics: list[float] | None = None,
    distortion: list[float] | None = None,
    finger_model: Path | None = None,
    bar=None,
) -> dict:
    """Every stage on ``source`` (a video, or a folder of images) into the workspace ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    if source.is_dir() and not any(p.suffix.lower() in IMAGE_SUFFIXES for p in source.iterdir()):
        raise ValueError(f"{source} holds no images ({', '.join(sorted(IMAGE_SUFFIXES))})")
    inputs = StageInputs(
        video=None if source.is_dir() else source,
        images=source if source.is_dir() else None,
        mask=mask,
        intrinsics=intrinsics,
        distortion=distortion,
        finger_model=finger_model,
    )
    ctx = StageContext(out, inputs, options or PipelineOptions())
    seconds: dict[str, float] = {}
    summaries: dict[str, dict] = {}
    names = list(STAGES)
    for k, name in enumerate(names):

        def progress(f: float, msg: str, k=k, name=name) -> None:
            if bar is not None:
                bar.n = round(100 * (k + min(1.0, f)) / len(names), 1)
                bar.set_postfix_str(f"{name}: {msg}"[:60])
                bar.refresh()

        ctx.progress = progress
        t = time.perf_counter()
        summaries[name] = STAGES[name](ctx)
        seconds[name] = round(time.perf_counter() - t, 3)
        progress(1.0, "done")
    rec = ctx.read_json("reconstruction.json")
    q = ctx.read_json("quality.json")
    report = {
        "input": str(source),
        "frames": len(rec["names"]),
        "registered": len(rec["poses"]),
        "camera": rec["camera"],
        "metrics": q["metrics"],
        "flags": q["flags"],
        "scale": summaries["actions"]["scale"],
        "segments": summaries["actions"]["segments"],
        "seconds": seconds,
    }
    (out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    return report
