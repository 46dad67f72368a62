"""One sequence through the method, frame by frame: :func:`frames` yields a :class:`FrameResult`
per frame, and :func:`run` hands each to its consumers.

One frame's way: images -> prior-free features per view (``features.extract_view``: silhouette,
skin, a first labelling; done by the source, :mod:`mvpose.sources`) -> ``features.relabel`` with
the pose predicted from the previous frames -> ``fit.init.initialise`` in the first frame, the
prediction later -> ``fit.stages.fit_frame`` (six stages of Nelder-Mead) -> a
:class:`FrameResult`. What is done with the results are consumers, each in its own module: the
recording (:class:`mvpose.workers.Recording`, over :mod:`mvpose.record`), the evaluation against
ground truth (:class:`mvpose.evaluate.Evaluation`), the feature quality
(:class:`mvpose.features.quality.FeatureQuality`), the joint files
(:class:`mvpose.export.JointsExport`), the timings and the log of the summary
(:mod:`mvpose.summary`), and the whole take's steps (:class:`mvpose.take.Take`: the backward
pass and the trajectory filter), which run once the take is fitted forwards, log their skeletons
beside the per-frame fit and give the result to the joint files. Where the work runs (a feature process and a recorder process, threads,
or one thread) is :mod:`mvpose.workers`'s choice; the three give identical results. Frames are
streamed (the backward pass keeps each frame's features, compressed, until the take's end). A frame that fails is a result with an
``error``, and the run goes on.
"""
from __future__ import annotations

import functools
import json
import time
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

from .errors import InputError, MvposeError
from .options import RunOptions  # noqa: F401 - the library's entry point takes it from here too


@dataclass
class FrameResult:
    """Everything one frame gave: its images, the features of every view (relabelled with the
    prior), the fit, the skeleton it was fitted with, the ground truth and the prior-free
    quality figures when known, the seconds per stage, warnings, and the error of a failed
    frame."""

    frame: int
    images: dict | None = None
    features: dict | None = None  # camera -> ViewFeatures
    fit: object = None  # FrameFit
    skeleton: object = None  # Skeleton
    gt_joints: np.ndarray | None = None
    pre_quality: dict | None = None  # camera -> prior-free quality figures (ground-truth maps)
    seconds: dict[str, float] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    error: str | None = None
    init_yaw: float = 0.0  # the first frame's facing direction (for the evaluation's baseline)
    height_profile: object = None  # the height profile made at this frame (mvpose.fit.proportions), if any
    crown: dict | None = None  # the height read from the crown (Tracker.crown_reading), on the take's first frame
    floor_estimate: object = None  # the floor estimated at this frame (mvpose.fit.proportions.FloorEstimate), if any
    floor: float | None = None  # the floor (m) the tracker took from it, None where it kept z = 0

    @functools.cached_property
    def errors_mm(self) -> np.ndarray | None:
        """The 3D error of every joint (mm) when both the fit and the ground truth exist."""
        if self.fit is None or self.gt_joints is None:
            return None
        from .evaluate import joint_errors

        return joint_errors(self.fit.joints, self.gt_joints)


def frames(source, options: RunOptions, trial=None) -> Iterator[FrameResult]:
    """The method over a source's frames (which arrive with their prior-free views): relabel
    with the predicted pose, initialise or track, fit. No recorder, no files: a pure sequence.
    ``trial``: ``options.skeleton_from``'s :func:`static_trial` when already read."""
    from .features import relabel
    from .fit.track import Tracker
    from .skeleton import Skeleton

    config = fit_config(options)
    trial = trial if trial is not None else static_trial(options)

    def tracker_at(skeleton=None):
        return Tracker(source.rig, config=config, relabel=relabel, skeleton=skeleton,
                       fps=getattr(source, "fps", None) or 25.0, lengths=trial.lengths if trial else None,
                       person_masks=bool(getattr(source, "person_masks", False)))

    tracker = tracker_at(Skeleton.default(options.height) if options.height else None)
    state = {"skeleton": None, "init_yaw": 0.0}
    held: list = []  # the first frames, until the tracker has read the height from the crown

    def fitted(fr, tracker) -> FrameResult:
        result = FrameResult(fr.frame, fr.images, gt_joints=fr.gt_joints, pre_quality=fr.pre_quality,
                             seconds=dict(fr.seconds), error=fr.error)
        warnings: list[str] = []
        if result.error is None:
            try:
                _fit_one(fr.views, tracker, options.fit, result, warnings, state)
            except MvposeError as e:
                result.error = str(e)
            except Exception as e:  # noqa: BLE001 - a frame that fails is logged as failed, the run goes on
                result.error = f"{type(e).__name__}: {e}"
        if result.error is not None:
            warnings.append(result.error)
        result.skeleton, result.init_yaw, result.warnings = state["skeleton"], state["init_yaw"], tuple(warnings)
        return result

    for fr in source.frames():
        pending = tracker.crown_pending
        result = fitted(fr, tracker)
        if not pending:
            yield result
            continue
        held.append((fr, result))
        if tracker.crown_pending:
            continue
        reading = tracker.crown_reading()
        if tracker.crown_height is not None:  # the first frames again, from the first, at the crown's height
            tracker = restarted(tracker, tracker_at(Skeleton.default(tracker.crown_height)))
            state = {"skeleton": None, "init_yaw": 0.0}
            held = [(f, fitted(f, tracker)) for f, _ in held]
        held[0][1].crown = reading
        yield from (r for _, r in held)
        held = []
    yield from (r for _, r in held)


def restarted(old, new):
    """``new`` (a tracker at the crown's height) with the floor ``old`` measured before it."""
    new.floor, new.floor_estimate, new.floor_measured = old.floor, old.floor_estimate, old.floor_measured
    return new


def _fit_one(views, tracker, fit: bool, result: FrameResult, warnings: list, state: dict) -> None:
    """One frame's labelling and fit, into ``result`` (``state``: the skeleton and the first
    frame's facing direction, kept across frames)."""
    from .features import relabel
    from .fit.stages import predicted_joints_2d, samples_later

    rig = tracker.rig
    for v in views:
        warnings.extend(f"{v.camera}: {w}" for w in v.warnings)
    if all(v.silhouette.area == 0 for v in views):
        raise MvposeError("empty silhouette in every view (the person is not in the picture)")
    if fit and tracker.history:  # left/right naming from the predicted pose
        t0 = time.thread_time()
        views = tracker.relabelled(views)
        _add(result.seconds, "features", time.thread_time() - t0)
    result.features = {v.camera: v for v in views}
    if not fit:
        return
    first = not tracker.history
    t0, c0, h0 = time.perf_counter(), time.thread_time(), tracker.height_seconds
    with samples_later():  # the recording computes the kept fit's samples if it shows them
        ff = tracker.step(views, frame=result.frame)
    height = tracker.height_seconds - h0  # the height's profiles (mvpose.fit.proportions), their own line
    dt, cpu = time.perf_counter() - t0 - height, time.thread_time() - c0 - height
    if height:
        _add(result.seconds, "height", height)
    stages_share = min(1.0, sum(st.seconds for st in ff.stages) / max(dt, 1e-9))
    state["skeleton"] = tracker.skeleton
    if first and tracker.height_profiles:
        result.height_profile = tracker.height_profiles[-1][1]
    if first and tracker.floor_estimate is not None:
        result.floor_estimate = tracker.floor_estimate
        result.floor = tracker.floor if tracker.floor_measured else None
    if first:  # the initialisation's own search, and the views relabelled with its pose
        _add(result.seconds, "init", cpu * (1.0 - stages_share))
        result.features = {v.camera: relabel(v, predicted_joints_2d(tracker.init.params, tracker.skeleton, rig[v.camera]))
                           for v in views}
        state["init_yaw"] = float(tracker.init.info.get("yaw", 0.0))
    _add(result.seconds, "fit", cpu * stages_share if first else cpu)
    for st in ff.stages:
        _add(result.seconds, f"fit.{st.name}", st.seconds)
    warnings.extend(ff.warnings)
    result.fit = ff


def fit_config(options: RunOptions):
    """The run's :class:`mvpose.fit.config.FitConfig`: ``options.fit_config``, else the named preset."""
    from .fit.config import FitConfig

    return options.fit_config if options.fit_config is not None else FitConfig.named(options.preset)


def static_trial(options: RunOptions):
    """The :class:`mvpose.fit.proportions.StaticTrial` of ``options.skeleton_from`` (None without
    one); a file that cannot be used is an InputError naming it."""
    if options.skeleton_from is None:
        return None
    from .fit.proportions import limb_lengths
    from .io.footage import read_reference

    path = options.skeleton_from
    _, joints = read_reference(path)  # InputError naming the file when it cannot be read
    try:
        return limb_lengths(joints, where=str(path))
    except ValueError as e:
        raise InputError(str(e)) from None


def _import_the_fit() -> None:
    """Import what :func:`frames` and the run's consumers need (numpy, scipy, OpenCV and the
    fit: most of this process's start-up)."""
    import importlib

    for name in ("evaluate", "export", "features", "features.quality", "fit.backward", "fit.quality", "fit.track", "summary", "take"):
        importlib.import_module(f"{__package__}.{name}")


def _add(seconds: dict, name: str, dt: float) -> None:
    seconds[name] = seconds.get(name, 0.0) + dt


def run(options: RunOptions, progress: Callable[[int, int], None] | None = None,
        on_frame: Callable[[int, dict], None] | None = None) -> dict:
    """Run the whole pipeline; returns the summary (the ``--summary`` JSON, see docs/recording.md).

    ``progress(done, total)`` and ``on_frame(frame, {"error_mm": mean or None})`` are called
    after every frame. Reading, feature extraction, fitting and logging overlap as
    :func:`mvpose.workers.start` arranges.
    """
    from . import workers
    from .options import PRESETS
    from .summary import description_markdown

    if options.preset not in PRESETS:
        raise InputError(f"unknown preset {options.preset!r}; choose one of {', '.join(PRESETS)}")
    trial, t_start = static_trial(options), time.perf_counter()  # a bad trial stops the run before anything starts
    # the fit's modules imported while the feature process starts and opens the footage
    source, recording = workers.start(options, lambda src: description_markdown(src, options), meanwhile=_import_the_fit)
    from .evaluate import Evaluation
    from .export import JointsExport
    from .features.quality import FeatureQuality
    from .fit.quality import FitQualityLog
    from .summary import RunLog, Timings, build_summary
    from .take import Take

    quality = recording.scores(FeatureQuality(source.rig))  # on the recorder's thread, off the fit's path
    timings, log, evaluation, fit_quality = Timings(), RunLog(source.warnings, trial, options.skeleton_from), Evaluation(source.rig), FitQualityLog()
    exports, take = JointsExport(options, source.fps), Take(options, source.fps, source.rig, fit_config(options))
    interrupted = False
    try:
        for k, result in enumerate(frames(source, options, trial)):
            for consumer in (timings, log, evaluation, exports, fit_quality, take, recording):
                consumer.add(result)
            if progress:
                progress(k + 1, len(source.frame_ids))
            if on_frame:
                e = result.errors_mm
                on_frame(result.frame, {"error_mm": None if e is None else float(np.mean(e))})
    except KeyboardInterrupt:
        interrupted = True
    except BaseException:  # the run cannot go on: no recording is left behind
        recording.abort(keep=False)
        raise
    finally:
        source.close()
    backward, filtered, fused = take.finish(evaluation, recording, exports, timings)  # the whole take (mvpose.take)
    timings.add_seconds("record", recording.wait())
    summary = build_summary(source.rig, source.description(), timings, time.perf_counter() - t_start, quality,
                            evaluation, log, interrupted, (source.fps, source.fps_source))
    summary["fit_quality"] = fit_quality.figures()  # the self-check (mvpose.fit.quality)
    summary.update(take.summary_keys(summary["error_mm"], backward, filtered, fused))  # error_mm of the run's result
    summary["recording"] = {"detail": options.detail, "video_cameras": sorted(source.videos)}
    recording.finish(summary, evaluation.table2_text(), interrupted)
    summary["warnings"] += exports.write()
    if options.summary:
        from .io.atomic import write_text

        write_text(options.summary, json.dumps(summary, indent=2) + "\n")
    if interrupted:
        raise KeyboardInterrupt
    return summary
