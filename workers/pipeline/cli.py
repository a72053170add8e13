"""``demoat reconstruct``: the pipeline on a local video or image folder, without the service."""

from __future__ import annotations

from pathlib import Path

import click

from workers.pipeline.options import MAPPERS, PipelineOptions

DEFAULTS = PipelineOptions()


@click.command()
@click.argument("source", type=click.Path(exists=True, path_type=Path))
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True)
@click.option(
    "--fps",
    "frames_fps",
    type=click.FloatRange(0.1, 120),
    default=DEFAULTS.frames_fps,
    show_default=True,
    help="Frames sampled per second of video.",
)
@click.option(
    "--mask",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Static tool mask (PNG, black where the grabber is).",
)
@click.option("--intrinsics", default=None, help="Known PINHOLE intrinsics 'fx,fy,cx,cy' (else self-calibrate).")
@click.option(
    "--distortion",
    default=None,
    help="With --intrinsics: OpenCV's distortion 'k1,k2,p1,p2[,k3]' (COLMAP's OPENCV / FULL_OPENCV camera).",
)
@click.option("--mapper", type=click.Choice(MAPPERS), default=DEFAULTS.mapper, show_default=True)
@click.option(
    "--upsample",
    is_flag=True,
    help="SIFT on frames upsampled ×2: about 3× slower, finer trajectories from small frames.",
)
def reconstruct(
    source: Path,
    out: Path,
    frames_fps: float,
    mask: Path | None,
    intrinsics: str | None,
    distortion: str | None,
    mapper: str,
    upsample: bool,
) -> None:
    """Recover the camera trajectory and actions of a video or an image folder (sorted names).

    Writes OUT/trajectory.txt (TUM), OUT/actions.csv and OUT/report.json.
    """
    from tqdm import tqdm

    from workers.pipeline.offline import run_offline

    K = None
    if intrinsics:
        try:
            K = [float(v) for v in intrinsics.split(",")]
            assert len(K) == 4
        except (ValueError, AssertionError) as e:
            raise click.BadParameter("use fx,fy,cx,cy", param_hint="--intrinsics") from e
    dist = None
    if distortion:
        try:
            dist = [float(v) for v in distortion.split(",")]
            assert len(dist) in (4, 5) and K is not None
        except (ValueError, AssertionError) as e:
            raise click.BadParameter("use k1,k2,p1,p2[,k3], with --intrinsics", param_hint="--distortion") from e
    with tqdm(total=100, unit="%", desc="reconstruct", bar_format="{l_bar}{bar}| {n:.0f}% {postfix}") as bar:
        try:
            options = PipelineOptions(frames_fps=frames_fps, mapper=mapper, upsample=upsample)
            report = run_offline(source, out, options, mask=mask, intrinsics=K, distortion=dist, bar=bar)
        except ValueError as e:
            raise click.ClickException(str(e)) from e
    click.echo(
        f"{report['registered']}/{report['frames']} frames registered; "
        f"{len(report['flags'])} flags: {', '.join(f['flag'] for f in report['flags']) or 'none'}"
    )
    click.echo(f"wrote {out / 'trajectory.txt'}, {out / 'actions.csv'}, {out / 'report.json'}")
