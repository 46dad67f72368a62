"""The ``mvpose`` command line: a thin shell that parses options and calls the library."""
from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import Optional

import typer

from .errors import MvposeError
from .options import OptionError, parse_cameras, parse_detail, parse_filter, parse_frames, parse_size

app = typer.Typer(
    help="Markerless multi-camera 3D human pose estimation; every intermediate recorded in Rerun.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,  # plain usage errors: one "Error: Invalid value for '--frames': ..." line
)
skin_app = typer.Typer(help="Skin colour model (the 32x32x32 RGB histograms of eq. 1).", no_args_is_help=True)
calib_app = typer.Typer(help="Calibration files: anipose / Pose2Sim TOML, EasyMocap YAML, Qualisys QCA (read).", no_args_is_help=True)
app.add_typer(skin_app, name="skin")
app.add_typer(calib_app, name="calib")


def _fail(msg: str, code: int = 1):
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code)


def friendly(fn):
    """Turn library errors into one line on stderr and a non-zero exit (no traceback)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except (typer.Exit, typer.BadParameter):  # a usage error: typer prints it, naming the option
            raise
        except MvposeError as e:
            _fail(str(e).splitlines()[0] if str(e) else type(e).__name__)
        except KeyboardInterrupt:
            typer.echo("interrupted", err=True)
            raise typer.Exit(130)
        except (OSError, ValueError) as e:
            if os.environ.get("MVPOSE_DEBUG"):
                raise
            _fail(f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
        except Exception as e:  # noqa: BLE001 - last line of defence: one line, not a traceback
            if os.environ.get("MVPOSE_DEBUG"):
                raise
            _fail(f"internal error {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''} "
                  "(set MVPOSE_DEBUG=1 for the traceback)")

    return wrapper


def _parsed(parse):
    """A typer callback that parses an option's text with ``parse`` (from :mod:`mvpose.options`);
    a bad value is a usage error naming the option."""

    def callback(ctx: typer.Context, param: typer.CallbackParam, value):
        if value is None or ctx.resilient_parsing:
            return value
        try:
            return parse(value, option=param.opts[0])
        except OptionError as e:
            raise typer.BadParameter(e.message, ctx=ctx, param=param) from None

    return callback


def _progress(label: str):
    """A rich progress bar (typer's own) on stderr; returns (callback, context manager)."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    prog = Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                    console=Console(stderr=True), transient=False)
    task = prog.add_task(label, total=None)

    def update(done: int, total: int):
        prog.update(task, completed=done, total=total)

    return update, prog


@app.command()
@friendly
def run(
    data: Optional[Path] = typer.Option(None, "--data", help="Capture folder (image folders or videos per camera + calibration). Default: the embedded synthetic walking sequence."),
    calibration: Optional[Path] = typer.Option(None, "--calibration", "-c", help="Calibration file (TOML, Qualisys .qca.txt, or EasyMocap intri.yml/extri.yml folder); default: found in --data (or its calibration/ folder)."),
    cameras: Optional[str] = typer.Option(None, "--cameras", callback=_parsed(parse_cameras), help="Cameras to use, e.g. cam3,cam5,cam7 (at least 2)."),
    frames: Optional[str] = typer.Option(None, "--frames", callback=_parsed(parse_frames), help="Frames A:B or A:B:STEP (B exclusive)."),
    background_frames: int = typer.Option(0, "--background-frames", min=0, help="Use the first K frames of each camera as the empty background plate."),
    save: Optional[Path] = typer.Option(None, "--save", help="Write the Rerun recording to this .rrd file."),
    connect: bool = typer.Option(False, "--connect", help="Stream into a running Rerun viewer (at --url)."),
    url: str = typer.Option("rerun+http://127.0.0.1:9876/proxy", "--url", help="The viewer's gRPC URL for --connect."),
    spawn: bool = typer.Option(False, "--spawn", help="Start a Rerun viewer and stream into it."),
    summary: Optional[Path] = typer.Option(None, "--summary", help="Write the run summary as JSON."),
    csv: Optional[Path] = typer.Option(None, "--csv", help="Write the estimated joints as long-form CSV (frame,joint,x,y,z; metres)."),
    trc: Optional[Path] = typer.Option(None, "--trc", help="Write the estimated joints as a TRC marker file (OpenSim, Pose2Sim; Y up)."),
    c3d: Optional[Path] = typer.Option(None, "--c3d", help="Write the estimated joints as C3D points named as the joints (mm, Z up)."),
    bvh: Optional[Path] = typer.Option(None, "--bvh", help="Write the fitted skeleton as an animated BVH (Blender, MotionBuilder; Y up, metres)."),
    fps: Optional[float] = typer.Option(None, "--fps", min=0.1, max=10000.0, help="The capture's frame rate (default: the data's capture.json or videos, else 25)."),
    raw_images: bool = typer.Option(False, "--raw-images", help="Log images uncompressed (default: JPEG quality 85; MP4 videos are logged as they are)."),
    detail: str = typer.Option("default", "--detail", callback=_parsed(parse_detail),
                               help="What the recording holds: 'full' (every Nelder-Mead iteration of every frame), 'default' (the searches of every 10th frame and of flagged ones), 'light' (images, silhouette outlines, skeletons, errors and the self-check)."),
    no_fit: bool = typer.Option(False, "--no-fit", help="Stop after feature extraction."),
    preset: str = typer.Option("robust", "--preset", "--objective", help="Fitting preset (mvpose/fit/config.py): 'robust' (eq. 4 per bone plus keypoint anchors, silhouette terms, tracking prior; the default), 'paper' (eqs. 3-4 exactly) or 'crown' (robust, the height read from the crown over the first 0.4 s and the take's start tracked again at it; docs/benchmarks.md). --objective is an older name for it. See README."),
    threads: int = typer.Option(2, "--threads", min=1, max=64, help="Threads for per-view feature extraction."),
    feature_process: bool = typer.Option(True, "--feature-process/--no-feature-process",
                                         help="Read frames and extract features in a second process while this one fits (same results)."),
    height: Optional[float] = typer.Option(None, "--height", min=0.9, max=2.5, help="The subject's standing height in metres (default: estimated from the silhouettes)."),
    skeleton_from: Optional[Path] = typer.Option(None, "--skeleton-from", help="A static trial of the subject (joints CSV frame,joint,x,y,z in metres, or a TRC; Pose2Sim's markers read as ours): the upper arms, forearms, thighs and shins and the shoulder and hip widths are taken from it (medians over its frames, left and right alike), the torso and head from the silhouettes."),
    backward: bool = typer.Option(False, "--backward/--no-backward",
                                  help="Track the whole take a second time, from its last frame to its first, and fuse each frame's two fits (their mean where they agree, the better self-checked where not); the summary's error_mm and the exports then hold the fused joints. Off by default: it more than doubles the fit's CPU time (docs/benchmarks.md)."),
    repair_start: bool = typer.Option(True, "--repair-start/--no-repair-start",
                                      help="Without --backward: track the take's start again backwards -- the frames before the forward pass's self-check first comes within its spread of the take's median, from that frame to the first -- and fuse them with their forward fits; and the frames before a jump of the fit (a limb joint faster than 8 m/s) tracked again backwards from the frame after it (on by default; docs/method.md)."),
    filter: str = typer.Option("none", "--filter", callback=_parsed(parse_filter),
                               help="Filter the take's trajectories once it is fitted: 'butterworth' (zero-phase, over the pose parameters, bone lengths kept; the exports then hold the filtered joints) or 'none' (the default: the per-frame fit)."),
    filter_hz: float = typer.Option(6.0, "--filter-hz", min=0.1, max=1000.0, help="The Butterworth filter's cut-off frequency (Hz; Pose2Sim's default 6)."),
    masks: Optional[Path] = typer.Option(None, "--masks", help="Folder of person masks <cam>/<frame>.png (any non-zero pixel = person), used instead of background subtraction; default: DIR/masks when present."),
    reference: Optional[Path] = typer.Option(None, "--reference", help="Joints to score against (CSV frame,joint,x,y,z or a TRC), instead of DIR/ground_truth/joints.csv."),
    seed: int = typer.Option(0, "--seed", help="Seed of the synthetic default sequence."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
):
    """Run the whole pipeline and record every intermediate."""
    from .options import RunOptions
    from .pipeline import run as run_pipeline

    if data is not None and not data.exists():
        _fail(f"{data}: data folder not found")
    if data is not None and not data.is_dir():
        _fail(f"{data}: not a folder")
    if no_fit and (c3d or bvh):
        _fail(f"{c3d or bvh}: C3D and BVH hold fitted joints; drop --no-fit")
    if save is None and not connect and not spawn:
        save = Path("mvpose.rrd")
        typer.echo(f"no --save/--connect/--spawn given: writing {save}", err=True)
    if save is not None and save.suffix != ".rrd":
        _fail(f"{save}: the recording must end in .rrd")
    from .export import check_writable

    check_writable([summary, csv, trc, c3d, bvh])  # before minutes of frames, not after
    from .options import PRESETS

    if preset not in PRESETS:
        raise typer.BadParameter(f"{preset!r}: choose one of {', '.join(PRESETS)}", param_hint="--preset / --objective")
    opts = RunOptions(data=data, calibration=calibration, cameras=cameras, frames=frames,
                      background_frames=background_frames, save=save, connect=url if connect else None, spawn=spawn, summary=summary,
                      csv=csv, trc=trc, c3d=c3d, bvh=bvh, fps=fps, raw_images=raw_images, fit=not no_fit, preset=preset, threads=threads,
                      feature_process=feature_process, seed=seed, height=height, skeleton_from=skeleton_from, masks=masks, reference=reference,
                      detail=detail, backward="full" if backward else ("start" if repair_start else "none"), filter=filter, filter_hz=filter_hz)
    if quiet:
        result = run_pipeline(opts)
    else:
        update, prog = _progress("frames")
        with prog:
            result = run_pipeline(opts, progress=update)
    e = result["error_mm"]["mean"]
    t = result["seconds_per_frame"].get("total")
    typer.echo(f"{result['frames']} frames, {len(result['cameras'])} cameras, {t} s/frame"
               + (f", mean joint error {e} mm" if e is not None else "")
               + (f" ({ef} mm filtered)" if (ef := ((result.get("filter") or {}).get("error_mm") or {}).get("mean")) is not None else "")
               + (f", {len(result['failed_frames'])} failed frames" if result["failed_frames"] else "")
               + (f"; recording {save}" if save else ""))
    if any((csv, trc, c3d, bvh)):
        typer.echo(f"the joint files hold {(result.get('filter') or {}).get('holds', 'the per-frame fit')}", err=True)
    for w in [w for w in result.get("warnings", []) if not w.startswith("frame ")][:10]:  # the input's, not per frame
        typer.echo(f"warning: {w}", err=True)
    if result.get("frame_rate_source") == "default":
        typer.echo(f"note: no frame rate in the data; assumed {result['frame_rate']:g} fps (set --fps)", err=True)


@app.command()
@friendly
def export(
    recording: Path = typer.Argument(..., help="An .rrd recording written by mvpose run (with the fit)."),
    csv: Optional[Path] = typer.Option(None, "--csv", help="Long-form CSV (frame,joint,x,y,z; metres, Z up)."),
    trc: Optional[Path] = typer.Option(None, "--trc", help="TRC marker file (OpenSim, Pose2Sim; metres, Y up)."),
    c3d: Optional[Path] = typer.Option(None, "--c3d", help="C3D points named as the joints (mm, Z up)."),
    bvh: Optional[Path] = typer.Option(None, "--bvh", help="Animated BVH skeleton (metres, Y up)."),
    fps: Optional[float] = typer.Option(None, "--fps", min=0.1, max=10000.0, help="Override the frame rate (default: the recording's)."),
    per_frame_fit: bool = typer.Option(False, "--per-frame-fit", help="Write the per-frame fit, not the filtered joints (which a run with --filter recorded, and exported)."),
):
    """Write the fitted joints of a saved recording as CSV, TRC, C3D or BVH (no rerun of the pipeline)."""
    from .export import check_writable, trajectory_from_recording, write

    targets = {"csv": csv, "trc": trc, "c3d": c3d, "bvh": bvh}
    if not any(targets.values()):
        _fail("name at least one output: --csv, --trc, --c3d or --bvh")
    check_writable(targets.values())
    motion, rate_from, holds = trajectory_from_recording(recording, fps, per_frame_fit)
    notes = write(targets, motion)
    for n in notes:
        typer.echo(f"warning: {n}", err=True)
    written = ", ".join(str(p) for p in targets.values() if p is not None)
    typer.echo(f"{len(motion)} frames at {motion.fps:g} fps ({rate_from}) of {holds} -> {written}")


@app.command()
@friendly
def synth(
    out_dir: Path = typer.Argument(..., help="Folder to write the sequence into (created)."),
    motion: Optional[Path] = typer.Option(None, "--motion", help="BVH motion file (default: the shipped CMU walk 07_06)."),
    frames: str = typer.Option("0:50", "--frames", callback=_parsed(parse_frames), help="Frames A:B[:STEP] of the motion at --fps (the default sequence is 0:50)."),
    fps: float = typer.Option(25.0, "--fps", min=1.0, max=120.0, help="Frame rate the motion is resampled to."),
    proportions: str = typer.Option("standard", "--proportions", help="standard (retarget onto the default skeleton's proportions) or clip (the BVH's own)."),
    cameras: int = typer.Option(8, "--cameras", min=2, max=64, help="Number of cameras on the circle."),
    size: str = typer.Option("1920x1080", "--size", callback=_parsed(parse_size), help="Image size WxH."),
    radius: float = typer.Option(4.0, "--radius", min=1.0, max=50.0, help="Camera circle radius, metres."),
    camera_height: float = typer.Option(1.7, "--camera-height", min=0.2, max=10.0, help="Camera height, metres."),
    skin_tone: str = typer.Option("medium", "--skin-tone", help="light, medium, dark, or R,G,B."),
    sleeves: str = typer.Option("short", "--sleeves", help="short or long."),
    noise: float = typer.Option(2.0, "--noise", min=0.0, max=50.0, help="Sensor noise sigma, grey levels."),
    seed: int = typer.Option(0, "--seed", help="Random seed."),
    distortion: Optional[str] = typer.Option(None, "--distortion", help="Lens distortion k1,k2[,p1,p2,k3] for every camera."),
    force: bool = typer.Option(False, "--force", help="Write into a non-empty folder."),
    quiet: bool = typer.Option(False, "--quiet", "-q"),
):
    """Render a synthetic multi-camera walking sequence to disk, with exact ground truth."""
    from .synth.sequence import SynthOptions, SyntheticSequence, write_sequence

    if proportions not in ("standard", "clip"):
        raise typer.BadParameter(f"{proportions!r}: choose standard or clip", param_hint="--proportions")
    if sleeves not in ("short", "long"):
        raise typer.BadParameter(f"{sleeves!r}: choose short or long", param_hint="--sleeves")
    tone: object = skin_tone
    if skin_tone not in ("light", "medium", "dark"):
        try:
            rgb = tuple(int(v) for v in skin_tone.split(","))
            assert len(rgb) == 3 and all(0 <= v <= 255 for v in rgb)
            tone = rgb
        except (ValueError, AssertionError):
            raise typer.BadParameter(f"{skin_tone!r}: choose light, medium, dark or R,G,B", param_hint="--skin-tone") from None
    dist = None
    if distortion:
        try:
            dist = tuple(float(v) for v in distortion.split(","))
        except ValueError:
            raise typer.BadParameter(f"{distortion!r}: comma-separated numbers", param_hint="--distortion") from None
    if motion is not None and not motion.is_file():
        _fail(f"{motion}: motion file not found")
    if out_dir.exists() and not out_dir.is_dir():
        _fail(f"{out_dir}: exists and is not a folder")
    if out_dir.is_dir() and any(out_dir.iterdir()) and not force:
        _fail(f"{out_dir}: folder is not empty (use --force to write into it)")
    kw = dict(motion=motion, frames=frames, cameras=cameras, size=size, radius=radius,
              camera_height=camera_height, skin_tone=tone, sleeves=sleeves, noise=noise, seed=seed, fps=fps,
              proportions=proportions)
    if dist is not None:
        kw["distortion"] = dist
    seq = SyntheticSequence(SynthOptions(**kw))
    if quiet:
        write_sequence(seq, out_dir)
    else:
        update, prog = _progress("rendering")
        with prog:
            write_sequence(seq, out_dir, progress=update)
    typer.echo(f"wrote {len(seq.frame_ids)} frames x {len(seq.rig)} cameras to {out_dir}")


@app.command()
@friendly
def inspect(recording: Path = typer.Argument(..., help="An .rrd recording written by mvpose.")):
    """Print what a recording holds: frames, cameras, entities, summary figures."""
    from .inspect import print_inspect

    print_inspect(recording)


@app.command("masks")
@friendly
def masks_command(
    data: Path = typer.Argument(..., help="Data folder: videos/<cam>.mp4 or images/<cam>/ (or <cam>.mp4, <cam>/)."),
    frames: Optional[str] = typer.Option(None, "--frames", callback=_parsed(parse_frames), help="Frames A:B or A:B:STEP (B exclusive); default all."),
    cameras: Optional[str] = typer.Option(None, "--cameras", help="Cameras to segment, e.g. cam01,cam02 (default all)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
):
    """Person masks DATA/masks/<cam>/<frame>.png from the footage, for mvpose run (needs the 'masks' extra)."""
    from .masks import opencv_mix, segmenter_name, write_masks

    segmenter_name()  # one line of what to install, before any progress bar
    mix = opencv_mix()
    if mix:
        typer.echo(f"warning: {mix}", err=True)
    names = [c.strip() for c in cameras.split(",") if c.strip()] if cameras else None
    if quiet:
        rep = write_masks(data, frames, names)
    else:
        update, prog = _progress("masks")
        with prog:
            rep = write_masks(data, frames, names, progress=update)
    typer.echo(f"{rep.written} masks ({rep.frames} frames of {len(rep.cameras)} cameras: {', '.join(rep.cameras)}) in {rep.root}; "
               f"{rep.wall_seconds / max(1, rep.frames):.2f} s per frame in all, {rep.seconds_per_image:.3f} s per image "
               f"to segment ({rep.segmenter})")
    if rep.empty:
        typer.echo(f"warning: no person found in {len(rep.empty)} images ({', '.join(rep.empty[:5])}"
                   f"{', ...' if len(rep.empty) > 5 else ''}): their masks are empty and mvpose run fails those frames", err=True)


@skin_app.command("train")
@friendly
def skin_train(
    source: Path = typer.Argument(..., help="UCI Skin_NonSkin.txt (B,G,R,label rows) or a folder of images."),
    masks: Optional[Path] = typer.Option(None, "--masks", help="Folder of skin masks (same file names) when SOURCE is a folder of images."),
    out: Path = typer.Option(Path("skin_histograms.npz"), "--out", "-o", help="Where to write the histograms (.npz)."),
):
    """Rebuild the skin / non-skin histograms from labelled pixels."""
    from .features.skin import train

    model = train(source, masks, out)
    typer.echo(f"wrote {out}" + (f" ({model})" if model is not None else ""))


@calib_app.command("convert")
@friendly
def calib_convert(
    src: Path = typer.Argument(..., help="Input calibration: .toml, a Qualisys .qca.txt, or an EasyMocap folder / intri.yml."),
    dst: Path = typer.Argument(..., help="Output: a .toml file, or a folder for intri.yml + extri.yml."),
):
    """Convert a calibration between anipose / Pose2Sim TOML and EasyMocap YAML (a Qualisys
    .qca.txt reads as Pose2Sim converts it)."""
    from .io.calibration import load_calibration, save_toml
    from .io.easymocap import save_easymocap

    rig = load_calibration(src)
    if dst.suffix.lower() == ".toml":
        save_toml(rig, dst)
        typer.echo(f"wrote {dst} ({len(rig)} cameras)")
    else:
        if dst.suffix.lower() in (".yml", ".yaml"):
            dst = dst.parent
        a, b = save_easymocap(rig, dst)
        typer.echo(f"wrote {a} and {b} ({len(rig)} cameras)")


@calib_app.command("check")
@friendly
def calib_check(
    data: Path = typer.Argument(..., help="Capture folder (as for run --data)."),
    calibration: Optional[Path] = typer.Option(None, "--calibration", "-c"),
):
    """Sanity-check a calibration against its footage: image sizes, capture volume, reprojection."""
    from .io.check import check_footage

    report = check_footage(data, calibration)
    typer.echo(report.text())
    if not report.ok:
        raise typer.Exit(1)


@app.command()
@friendly
def batch(
    manifest: Path = typer.Argument(..., help="TOML manifest of [[session]] tables (name, data, run options)."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder: one sub-folder per session, batch.json, batch.md."),
    workers: int = typer.Option(2, "--workers", "-j", min=1, max=256, help="Local worker processes."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Address of a Dask distributed scheduler (needs mvpose[dask])."),
    force: bool = typer.Option(False, "--force", help="Redo sessions whose outputs are already complete."),
    collect: bool = typer.Option(False, "--collect", help="With --scheduler: bring each session's outputs back through "
                                 "Dask and write them here (workers without a shared filesystem; holds one "
                                 "session's outputs in memory on the worker and here)."),
    quiet: bool = typer.Option(False, "--quiet", "-q"),
):
    """Run many sessions: locally in worker processes, or on a Dask cluster."""
    from .batch import run_batch

    if quiet:
        report = run_batch(manifest, out, workers=workers, scheduler=scheduler, force=force, collect=collect)
    else:
        update, prog = _progress("sessions")
        with prog:
            report = run_batch(manifest, out, workers=workers, scheduler=scheduler, force=force, collect=collect,
                               progress=update)
    bad = [r for r in report["sessions"] if r["status"] == "failed"]
    for r in report["sessions"]:
        typer.echo(f"{r['name']}: {r['status']}" + (f" ({r['error']})" if r.get("error") else "")
                   + (f", mean error {r['error_mm_mean']} mm" if r.get("error_mm_mean") is not None else ""))
    typer.echo(f"wrote {out / 'batch.json'} and {out / 'batch.md'}")
    if bad:
        raise typer.Exit(1)


@app.command()
@friendly
def bench(
    out: Path = typer.Option(Path("benchmarks/results"), "--out", "-o", help="Folder for bench.json and bench.md."),
    quick: bool = typer.Option(False, "--quick", help="One small configuration (a smoke test)."),
    workdir: Optional[Path] = typer.Option(None, "--workdir", help="Keep the rendered sequences here (default: a temporary folder)."),
    only: Optional[str] = typer.Option(None, "--only", help="Run only the configurations whose names contain this text."),
    reference: bool = typer.Option(True, "--reference/--no-reference",
                                   help="Also run the first configuration on the unoptimised path (one thread, no worker processes)."),
    suite: bool = typer.Option(False, "--suite", help="The variant suite instead (rigs, sizes, clips, rates, noise, skin, "
                                                      "sleeves): accuracy per case, the worst first; writes suite.json and suite.md."),
    mocap: Optional[Path] = typer.Option(None, "--mocap", help="With --suite: a folder holding 35_07.bvh (the other CMU subject)."),
    selfcheck: Optional[list[Path]] = typer.Option(None, "--selfcheck", help="Instead: the self-check's rank correlation with the "
                                                   "per-frame error in these run summaries (--summary JSON of runs with ground "
                                                   "truth or a reference), per run and pooled."),
    ablation: bool = typer.Option(False, "--ablation", help="With --suite: every rung from the paper's objective to the default, "
                                                            "one addition at a time, on a subset of the cases (--only to choose); "
                                                            "writes ablation.json and ablation.md."),
    preset: str = typer.Option("robust", "--preset", help="With --suite: the fitting preset the cases run with (the default 'robust'; 'crown' reads the height from the crown, docs/benchmarks.md)."),
):
    """Sweep cameras, resolution and length on synthetic sequences: per-stage ms/frame, memory, accuracy."""
    from .bench import markdown, run_bench, sweep

    if ablation and not suite:
        _fail("--ablation goes with --suite")
    if selfcheck:
        _selfcheck(selfcheck)
        return
    from .options import PRESETS

    if preset not in PRESETS:
        raise typer.BadParameter(f"{preset!r}: choose one of {', '.join(PRESETS)}", param_hint="--preset")
    if suite:
        _suite(out, workdir, only, mocap, ablation, preset)
        return
    cfgs = [c for c in sweep(quick) if only is None or only in c.name]
    if not cfgs:
        _fail(f"no configuration matches {only!r}")
    update, prog = _progress("configurations")
    with prog:
        rows = run_bench(out, cfgs, workdir, progress=update, reference=reference)
    typer.echo(markdown(rows))
    typer.echo(f"wrote {out / 'bench.json'} and {out / 'bench.md'}")


def _selfcheck(paths: list[Path]) -> None:
    import json

    from .suite import pooled_rank_correlation, rank_correlation, score_error_pairs

    rows = []
    for p in paths:
        try:
            pairs = score_error_pairs(json.loads(p.read_text()))
        except (OSError, ValueError) as e:
            _fail(f"{p}: not a run summary ({e})")
        rows.append({"score_error": pairs})
        typer.echo(f"{p}: {len(pairs)} frames, rank correlation {rank_correlation(pairs)}")
    rho, n = pooled_rank_correlation(rows)
    typer.echo(f"pooled: {n} frames, rank correlation of the self-check's score with the per-frame error {rho}")


def _suite(out: Path, workdir: Optional[Path], only: Optional[str], mocap: Optional[Path], ablation: bool = False,
           preset: str = "robust") -> None:
    import tempfile

    from .suite import ABLATION_CASES, ablation_markdown, markdown, run_ablation, run_suite, suite_cases

    if only is not None:
        cases = [c for c in suite_cases() if only in c.name]
    else:
        cases = [c for c in suite_cases() if not ablation or c.name in ABLATION_CASES]
    if not cases:
        _fail(f"no suite case matches {only!r}")
    if mocap is not None and not mocap.is_dir():
        _fail(f"{mocap}: not a folder")
    tmp = tempfile.TemporaryDirectory(prefix="mvpose-suite-") if workdir is None else None
    update, prog = _progress("cases")
    try:
        with prog:
            if ablation:
                rows = run_ablation(out, cases, Path(tmp.name) if tmp else workdir, mocap, progress=update)
            else:
                from .fit.config import FitConfig

                rows = run_suite(out, cases, Path(tmp.name) if tmp else workdir, mocap, progress=update,
                                 fit_config=None if preset == "robust" else FitConfig.named(preset))
    finally:
        if tmp is not None:
            tmp.cleanup()
    if ablation:
        typer.echo(ablation_markdown(rows))
        typer.echo(f"wrote {out / 'ablation.json'} and {out / 'ablation.md'}")
        return
    typer.echo(markdown(rows))
    typer.echo(f"wrote {out / 'suite.json'} and {out / 'suite.md'}")


def main():  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
