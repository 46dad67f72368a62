"""Run one sequence through every stage, frame by frame, and hand the results to the recorder.

One frame's way: images -> ``features.extract_view`` per camera (prior-free: silhouette, skin,
a first labelling) -> ``features.relabel`` with the pose predicted from the previous frames ->
``fit.init.initialise`` in the first frame, the prediction later -> ``fit.stages.fit_frame``
(six stages of Nelder-Mead) -> errors against ground truth when it exists ->
``record.Recorder.log_frame``. Reading and the prior-free extraction run ahead in a feature
process and the recorder in another (:mod:`mvpose.workers`), so that the fit owns a core; with
``feature_process=False`` they are threads of this process, with ``parallel=False`` everything
runs in turn on one thread; the three give identical results. Frames are streamed: memory
stays flat however long the sequence. A frame that fails is logged as failed and the run goes on.
"""
from __future__ import annotations

import collections
import json
import queue
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np

from .cameras import Rig
from .errors import InputError, MvposeError
from .skeleton import JOINTS

SUMMARY_SCHEMA_VERSION = 1


@dataclass
class RunOptions:
    """Everything ``mvpose run`` takes. ``data=None`` runs the embedded default sequence."""

    data: Path | None = None
    calibration: Path | None = None
    cameras: Sequence[str] | None = None
    frames: tuple[int, int, int] | None = None
    background_frames: int = 0
    save: Path | None = None
    connect: str | None = None
    spawn: bool = False
    summary: Path | None = None
    csv: Path | None = None
    trc: Path | None = None
    raw_images: bool = False
    fit: bool = True
    objective: str = "robust"
    threads: int = 2
    seed: int = 0
    recording_id: str = "mvpose"
    log_search: bool = True
    synth: object = None  # SynthOptions for the embedded source (tests, benchmarks); None = the default
    parallel: bool = True  # False: the unoptimised sequential path (same results, slower)
    feature_process: bool = True  # with parallel: read and extract features in a child process
    height: float | None = None  # the subject's standing height (m); None: estimated from the first frames


    def describe(self) -> dict:
        """The options that shape the result (not where it goes: sinks and output paths are left
        out, so that the same run saved under two names gives equal recordings)."""
        sinks = {"save", "connect", "spawn", "summary", "csv", "trc", "synth", "threads", "parallel", "feature_process"}
        d = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(self).items() if k not in sinks}
        d["cameras"] = list(self.cameras) if self.cameras else None
        return d


# ------------------------------------------------------------------------------------------
# Sources: the embedded synthetic studio, or a user's footage on disk
# ------------------------------------------------------------------------------------------
@dataclass
class Frame:
    frame: int
    images: dict[str, np.ndarray]
    gt_joints: np.ndarray | None = None
    gt_maps: dict[str, dict[str, np.ndarray]] | None = None  # cam -> {silhouettes, parts, skin}
    seconds: dict[str, float] = field(default_factory=dict)
    error: str | None = None
    views: list | None = None  # prior-free ViewFeatures, filled by the prefetch thread
    cpu: list = field(default_factory=list)  # CPU seconds of each view's feature extraction
    pre_quality: dict | None = None  # cam -> prior_free_quality(...) when ground-truth maps exist


class SyntheticSource:
    """The embedded default: the synthetic studio rendered on the fly."""

    kind = "synthetic"

    def __init__(self, cameras: Sequence[str] | None, frames: tuple[int, int, int] | None, seed: int = 0,
                 synth=None):
        import dataclasses

        from .synth.rig import DEFAULT_CAMERAS
        from .synth.sequence import SynthOptions, SyntheticSequence

        opts = dataclasses.replace(synth) if synth is not None else SynthOptions(cameras=8, seed=seed)
        if cameras or opts.select is None:
            opts.select = tuple(cameras) if cameras else tuple(DEFAULT_CAMERAS)
        if frames is not None:
            opts.frames = frames
        self.options = opts
        self.seq = SyntheticSequence(opts)
        self.rig: Rig = self.seq.rig
        self.frame_ids: list[int] = list(self.seq.frame_ids)
        self.backgrounds = dict(self.seq.backgrounds)
        self.warnings: list[str] = []

    def description(self) -> str:
        o = self.options
        return (f"embedded synthetic studio: CMU walking clip 07_06, frames {o.frames[0]}:{o.frames[1]}:{o.frames[2]} "
                f"at 25 fps, cameras {', '.join(self.rig.names)}, {o.size[0]}x{o.size[1]}")

    def frames(self) -> Iterator[Frame]:
        for i, fid in enumerate(self.frame_ids):
            t0 = time.perf_counter()
            views = self.seq.render(i)
            dt = time.perf_counter() - t0
            images = {c: v.image for c, v in views.items()}
            gt_maps = {c: {"silhouettes": v.silhouette, "parts": v.parts, "skin": v.skin} for c, v in views.items()}
            yield Frame(fid, images, self.seq.joints[i], gt_maps, {"render": dt})

    def close(self):
        pass


class DiskSource:
    """A capture folder (image folders or videos per camera, calibration, optional ground truth)."""

    kind = "disk"

    def __init__(self, options: RunOptions):
        from .io.footage import open_footage

        self.footage = open_footage(options.data, options.calibration, options.cameras, options.frames,
                                    options.background_frames)
        self.rig = self.footage.rig
        self.frame_ids = self.footage.frame_ids
        self.backgrounds = self.footage.backgrounds
        self.warnings = list(self.footage.warnings)
        from .io.check import ensure_rig_usable

        ensure_rig_usable(self.rig, str(self.footage.calibration_path))
        self._check_sizes()

    def _check_sizes(self):
        """The calibration sanity check that needs images: the first frame's sizes (the images
        are kept for the first frame, which then needs no second decoding)."""
        first = self.frame_ids[0]
        self._first: dict[str, np.ndarray] = {}
        for c in self.rig:
            s = self.footage.streams[c.name]
            if s.files is not None and first not in s.files:
                continue
            img = s.read(first, c.size)  # raises InputError naming the file when the size differs
            if s.files is not None:  # (a video would have to be rewound)
                self._first[c.name] = img

    def description(self) -> str:
        return f"footage {self.footage.root} ({len(self.frame_ids)} frames, cameras {', '.join(self.rig.names)}; calibration {self.footage.calibration_path})"

    def frames(self) -> Iterator[Frame]:
        gt = self.footage.gt_joints
        readers = ThreadPoolExecutor(min(2, len(self.rig)), thread_name_prefix="mvpose-read")
        try:
            yield from self._frames(gt, readers)
        finally:
            readers.shutdown(wait=True)

    def _frames(self, gt, readers) -> Iterator[Frame]:
        for fid in self.frame_ids:
            t0 = time.perf_counter()
            try:
                if fid == self.frame_ids[0] and len(self._first) == len(self.rig):
                    images = {c.name: self._first[c.name] for c in self.rig}
                else:
                    images = self.footage.read(fid, readers)
                self._first = {}
            except InputError as e:
                yield Frame(fid, {}, None, None, {"read": time.perf_counter() - t0}, error=str(e))
                continue
            dt = time.perf_counter() - t0
            gj = gt.get(fid) if gt else None
            yield Frame(fid, images, gj, self.footage.ground_truth_maps(fid) if gt is not None else None, {"read": dt})

    def close(self):
        self.footage.close()


def open_source(options: RunOptions):
    if options.data is None:
        return SyntheticSource(options.cameras, options.frames, options.seed, options.synth)
    return DiskSource(options)


# ------------------------------------------------------------------------------------------
# Quality measurement against ground truth
# ------------------------------------------------------------------------------------------
class Quality:
    """Pools feature-quality figures over views and frames.

    Split in two so that the heavy part runs where the features are extracted (the feature
    process): :func:`prior_free_quality` measures what the prior-dependent relabelling does not
    change (silhouette IoU, skin precision / recall, the ground-truth limb of every contour
    pixel); :meth:`add` then scores the relabelled view (skin ellipse end points, contour labels).
    """

    def __init__(self):
        self.iou: list[float] = []
        self.skin_tp = self.skin_fp = self.skin_fn = 0
        self.endpoint_px: list[float] = []
        self.contour_ok = self.contour_n = 0
        self.overlap_ok = self.overlap_n = 0

    def add(self, pre: dict, vf, gt_joints_2d: dict[str, np.ndarray] | None):
        from .features import quality as q

        if "iou" in pre:
            self.iou.append(pre["iou"])
        if "skin" in pre:
            c = pre["skin"]
            self.skin_tp += c["tp"]
            self.skin_fp += c["fp"]
            self.skin_fn += c["fn"]
        if gt_joints_2d is not None:
            e = q.ellipse_endpoint_errors(vf.skin, gt_joints_2d)
            self.endpoint_px.extend(v for k, v in e.items() if k != "median" and np.isfinite(v))
        gt = pre.get("contour_gt")
        # relabelling keeps the contour pixels (it renames them): the labels line up with them
        if gt is not None and np.array_equal(np.asarray(vf.contour.points), pre["contour_points"]):
            ok = int(np.count_nonzero(np.asarray(vf.contour.labels) == gt))
            n = int(gt.size)
            self.contour_ok += ok
            self.contour_n += n
            if pre["legs_overlap"]:
                self.overlap_ok += ok
                self.overlap_n += n

    def figures(self) -> dict:
        def r(x, nd=4):
            return None if x is None else round(float(x), nd)

        prec = self.skin_tp / (self.skin_tp + self.skin_fp) if (self.skin_tp + self.skin_fp) else None
        rec = self.skin_tp / (self.skin_tp + self.skin_fn) if (self.skin_tp + self.skin_fn) else None
        return {
            "silhouette_iou": r(np.mean(self.iou)) if self.iou else None,
            "skin_precision": r(prec),
            "skin_recall": r(rec),
            "ellipse_endpoint_px": r(np.median(self.endpoint_px), 2) if self.endpoint_px else None,
            "contour_label_accuracy": r(self.contour_ok / self.contour_n) if self.contour_n else None,
            "contour_label_accuracy_overlap": r(self.overlap_ok / self.overlap_n) if self.overlap_n else None,
        }


# ------------------------------------------------------------------------------------------
# The run
# ------------------------------------------------------------------------------------------
def _init_only_joints(views, rig, skeleton, yaw: float) -> np.ndarray | None:
    """The "initialisation only" baseline of a frame (no fitting): the height-scaled default
    skeleton standing at the frame's triangulated silhouette centroid, facing the first frame's
    initial direction."""
    from .fit.init import triangulate_keypoints
    from .skeleton import forward_kinematics, standing_params

    kp = triangulate_keypoints(views, rig, ("root",), max_error=25.0)
    if "root" not in kp:
        return None
    return forward_kinematics(standing_params(skeleton, xy=kp["root"][:2], yaw=yaw), skeleton)


def prior_free_quality(vf, gt: dict[str, np.ndarray]) -> dict:
    """The quality figures of one view's prior-free features against its ground-truth maps
    (``silhouettes``, ``skin``, ``parts``): see :class:`Quality`."""
    from .features import quality as q

    out: dict = {}
    for kind, m in gt.items():
        if m is not None and np.shape(m) != vf.silhouette.mask.shape:
            raise InputError(f"ground truth: the {kind} map of {vf.camera} is {np.shape(m)[1::-1]} pixels, "
                             f"the image {vf.silhouette.mask.shape[::-1]}")
    sil, skin = gt.get("silhouettes"), gt.get("skin")
    # the counts on the box of every mask involved (outside it they are all empty)
    box = _union_box([m for m in (vf.silhouette.mask, vf.skin.mask, sil, skin) if m is not None])
    if sil is not None:
        out["iou"] = q.silhouette_iou(vf.silhouette.mask[box], sil[box] > 0)
    if skin is not None:
        c = q.skin_precision_recall(vf.skin.mask[box], skin[box] > 0)
        out["skin"] = {k: c[k] for k in ("tp", "fp", "fn")}
    parts = gt.get("parts")
    if parts is not None:
        pts = np.asarray(vf.contour.points)
        out["contour_points"] = pts
        out["contour_gt"] = q.contour_gt_labels(pts, parts) if pts.size else np.zeros(0, np.uint8)
        out["legs_overlap"] = bool(q.legs_overlap(parts))
    return out


def _union_box(masks) -> tuple[slice, slice]:
    """The bounding box (slices) of the non-zero pixels of same-shaped 2D masks."""
    rows = np.zeros(masks[0].shape[0], bool)
    cols = np.zeros(masks[0].shape[1], bool)
    for m in masks:
        rows |= m.any(axis=1)
        cols |= m.any(axis=0)
    r, c = np.flatnonzero(rows), np.flatnonzero(cols)
    if r.size == 0:
        return slice(0, 0), slice(0, 0)
    return slice(r[0], r[-1] + 1), slice(c[0], c[-1] + 1)


def _frame_quality(fr, rig) -> dict | None:
    """:func:`prior_free_quality` of every view of a frame with ground-truth maps."""
    if not fr.gt_maps or not fr.views:
        return None
    out = {}
    for vf in fr.views:
        gm = fr.gt_maps.get(vf.camera)
        if gm:
            out[vf.camera] = prior_free_quality(vf, gm)
    return out


def _add_quality(quality: "Quality", rig, feats: dict, pre: dict, gt_joints) -> None:
    for cam in rig:
        if cam.name in pre and cam.name in feats:
            quality.add(pre[cam.name], feats[cam.name], _gt_joints_2d(gt_joints, cam) if gt_joints is not None else None)


def _gt_joints_2d(gt_joints: np.ndarray, camera) -> dict[str, np.ndarray]:
    uv = camera.project(gt_joints)
    return {n: uv[i] for i, n in enumerate(JOINTS)}


def view_pool(threads: int, n_views: int) -> ThreadPoolExecutor | None:
    """The threads extracting a frame's views side by side (None: one after the other)."""
    return ThreadPoolExecutor(max(1, min(threads, n_views)), thread_name_prefix="mvpose-view") if threads > 1 else None


def make_extractor(backgrounds: dict | None, skin_model) -> Callable:
    """``extract(frame, camera) -> ViewFeatures``: one view's prior-free features; adds its CPU
    seconds to ``frame.cpu``."""
    from .features import extract_view

    backgrounds = backgrounds or {}

    def extract(fr, cam):
        t0 = time.thread_time()
        vf = extract_view(fr.images[cam.name], cam.name, background=backgrounds.get(cam.name),
                          skin_model=skin_model, prior=None)
        fr.cpu.append(time.thread_time() - t0)  # list.append is atomic across the view threads
        return vf

    return extract


def extract_frame(fr: Frame, rig, pool, extract) -> Frame:
    """Fill ``fr.views`` with every view's prior-free features (views in parallel on ``pool``)
    and ``fr.pre_quality`` when there are ground-truth maps (which are then dropped); a frame
    whose extraction fails gets ``fr.error``."""
    if fr.error:
        return fr
    try:
        fr.views = list(pool.map(lambda cam: extract(fr, cam), rig)) if pool else [extract(fr, c) for c in rig]
        fr.pre_quality = _frame_quality(fr, rig)
    except MvposeError as e:
        fr.error = str(e)
    except Exception as e:  # noqa: BLE001 - a frame that fails is logged and the run goes on
        fr.error = f"{type(e).__name__}: {e}"
    fr.seconds["features"] = sum(fr.cpu)  # CPU seconds of the views' extraction
    fr.gt_maps = None
    return fr


def _sequential(source, rig, extract):
    """The unoptimised path: read, extract and hand over one frame at a time on this thread."""
    for fr in source.frames():
        yield extract_frame(fr, rig, None, extract)


def _prefetch(source, rig, pool, extract, stop: threading.Event, depth: int = 2):
    """Yield the source's frames with their prior-free features computed one frame ahead.

    A background thread reads (or renders) frame t+1 and runs silhouette and skin extraction on
    it while the caller fits frame t; only the prior-dependent labelling is left for the caller
    (``features.relabel``). OpenCV and numpy release the GIL, so on two cores the stages overlap.
    At most ``depth`` frames wait in the queue, so memory stays flat however long the sequence.
    """
    from .workers import produce, put_until_stopped, until_end

    q: queue.Queue = queue.Queue(maxsize=depth)
    th = threading.Thread(target=produce, name="mvpose-prefetch", daemon=True,
                          args=(source.frames(), lambda fr: extract_frame(fr, rig, pool, extract),
                                lambda item: put_until_stopped(q, item, stop), stop))
    th.start()
    try:
        yield from until_end(q.get)
    finally:
        stop.set()
        th.join(timeout=30)


def run(options: RunOptions, progress: Callable[[int, int], None] | None = None,
        on_frame: Callable[[int, dict], None] | None = None) -> dict:
    """Run the whole pipeline; returns the summary (the ``--summary`` JSON, see README).

    Three things overlap on the machine's cores: reading, prior-free feature extraction and
    JPEG encoding of the next frames, labelling and fitting of the current frame (this thread),
    and logging of the previous frames. The first and the last run in child processes
    (:mod:`mvpose.workers`); with ``feature_process=False`` in a prefetch thread and a recorder
    thread of this process; ``parallel=False`` does everything in turn (the same results).
    """
    from . import evaluate, workers
    from .features import relabel
    from .features.skin import load_default as load_skin_model
    from .fit.stages import FitConfig, predicted_joints_2d
    from .fit.track import Tracker

    if options.objective not in FitConfig.NAMED:
        raise InputError(f"unknown objective {options.objective!r}; choose one of {', '.join(FitConfig.NAMED)}")
    t_start = time.perf_counter()
    in_child = options.parallel and options.feature_process and workers.available()
    recorded = options.save is not None or options.connect is not None or options.spawn
    # the recorder in a child process too when the features are (see mvpose.workers); started
    # first, so that it imports rerun while the source opens
    remote = workers.RemoteRecorder() if in_child and recorded else None
    try:
        if in_child:  # reading and prior-free features in a child process
            source = workers.ProcessSource(options, threads=options.threads,
                                            image_mode=("raw" if options.raw_images else "jpeg") if recorded else "none")
        else:
            source = open_source(options)
    except BaseException:
        if remote is not None:
            remote.discard()
        raise
    rig = source.rig
    fit_config = FitConfig.named(options.objective)
    try:
        kw = dict(save=options.save, connect=options.connect, spawn=options.spawn, raw_images=options.raw_images,
                  recording_id=options.recording_id, description_md=_description(source, options),
                  log_search=options.log_search)
        if remote is not None:
            recorder = remote.open(rig, **kw)
        else:  # rerun is imported only where it is needed
            from .record import Recorder

            recorder = Recorder(rig, **kw)
    except BaseException:
        source.close()
        raise
    rec_pool = ThreadPoolExecutor(1, thread_name_prefix="mvpose-record")  # every recorder call, in order
    rec_futures: collections.deque = collections.deque()
    rec_pool.submit(recorder.log_setup, rig, source.backgrounds).result()
    pool = view_pool(options.threads, len(rig)) if options.parallel and not in_child else None
    extract = None if in_child else make_extractor(source.backgrounds, load_skin_model())

    stage_seconds: dict[str, list[float]] = {}

    def add_time(name, dt):
        stage_seconds.setdefault(name, []).append(dt)

    quality = Quality()
    errors: list[np.ndarray] = []
    init_errors: list[np.ndarray] = []
    estimates: list[tuple[int, np.ndarray]] = []
    gts: list[np.ndarray] = []
    init_pairs: list[tuple[np.ndarray, np.ndarray]] = []  # (initialisation-only joints, ground truth)
    failed: list[dict] = []
    warnings: list[str] = list(source.warnings)
    fit_qualities: list = []  # the fits' self-checks (mvpose.fit.quality), in frame order
    from .skeleton import Skeleton

    # initialises on its first frame (the default skeleton scaled to the standing height, refined
    # whenever a frame shows the person taller), then tracks
    tracker = Tracker(rig, config=fit_config, relabel=relabel,
                      skeleton=Skeleton.default(options.height) if options.height else None)
    skeleton = None
    init_yaw = 0.0
    n_done = 0
    interrupted = False
    stop = threading.Event()

    def timed_log(*args, **kw):
        c0 = time.thread_time()
        recorder.log_frame(*args, **kw)
        add_time("record", time.thread_time() - c0)  # CPU seconds on the recorder's thread

    def log(*args, **kw):
        rec_futures.append(rec_pool.submit(timed_log, *args, **kw))
        while len(rec_futures) > 2:  # bounded: memory stays flat
            rec_futures.popleft().result()

    try:
        if in_child:
            frames = source.frames()
        elif options.parallel:
            frames = _prefetch(source, rig, pool, extract, stop)
        else:
            frames = _sequential(source, rig, extract)
        for k, fr in enumerate(frames):
            for name, dt in fr.seconds.items():
                add_time(name, dt)
            frame_warnings: list[str] = []
            fit = feats = err_mm = None
            error = fr.error
            if error is None:
                try:
                    views = fr.views
                    for v in views:
                        frame_warnings.extend(f"{v.camera}: {w}" for w in v.warnings)
                    if all(v.silhouette.area == 0 for v in views):
                        raise MvposeError("empty silhouette in every view (the person is not in the picture)")
                    priors = tracker.priors() if options.fit else {c.name: None for c in rig}
                    if any(p is not None for p in priors.values()):  # left/right naming from the predicted pose
                        t0 = time.thread_time()
                        views = [relabel(v, priors[v.camera]) for v in views]
                        add_time("features", time.thread_time() - t0)
                    feats = {v.camera: v for v in views}
                    if options.fit:
                        first = not tracker.history
                        t0, c0 = time.perf_counter(), time.thread_time()
                        fit = tracker.step(views, frame=fr.frame)
                        dt, cpu = time.perf_counter() - t0, time.thread_time() - c0
                        stages_share = min(1.0, sum(st.seconds for st in fit.stages) / max(dt, 1e-9))
                        skeleton = tracker.skeleton
                        if first:  # the initialisation's own search, and the views relabelled with its pose
                            add_time("init", cpu * (1.0 - stages_share))
                            feats = {v.camera: relabel(v, predicted_joints_2d(tracker.init.params, skeleton, rig[v.camera]))
                                     for v in views}
                            init_yaw = float(tracker.init.info.get("yaw", 0.0))
                        add_time("fit", cpu * stages_share if first else cpu)
                        for st in fit.stages:
                            add_time(f"fit.{st.name}", st.seconds)
                        frame_warnings.extend(fit.warnings)
                        estimates.append((fr.frame, fit.joints))
                        fit_qualities.append(fit.quality)
                        if fr.gt_joints is not None:
                            err_mm = evaluate.joint_errors(fit.joints, fr.gt_joints)
                            errors.append(err_mm)
                            gts.append(fr.gt_joints)
                            base = _init_only_joints(views, rig, skeleton, init_yaw)
                            if base is not None:
                                init_errors.append(evaluate.joint_errors(base, fr.gt_joints))
                                init_pairs.append((base, fr.gt_joints))
                    if fr.pre_quality:
                        # scored on the recorder's thread (in frame order), off the fitting's path
                        rec_futures.append(rec_pool.submit(_add_quality, quality, rig, feats, fr.pre_quality, fr.gt_joints))
                except MvposeError as e:
                    error = str(e)
                except Exception as e:  # noqa: BLE001 - a frame that fails is logged as failed, the run goes on
                    error = f"{type(e).__name__}: {e}"
            if error is not None:
                failed.append({"frame": fr.frame, "error": error})
                frame_warnings.append(error)
            log(fr.frame, fr.images, features=feats, fit=fit, skeleton=skeleton, gt_joints=fr.gt_joints,
                errors_mm=err_mm, failed=error, warnings=tuple(frame_warnings))
            warnings.extend(f"frame {fr.frame}: {w}" for w in frame_warnings)
            n_done += 1
            if progress:
                progress(k + 1, len(source.frame_ids))
            if on_frame:
                on_frame(fr.frame, {"error_mm": None if err_mm is None else float(np.mean(err_mm))})
    except KeyboardInterrupt:
        interrupted = True
    except BaseException:  # the run cannot go on: no recording is left behind
        rec_pool.submit(recorder.abort, keep=False).result()
        rec_pool.shutdown()
        raise
    finally:
        stop.set()
        if pool:
            pool.shutdown(wait=True)
        source.close()
    try:
        while rec_futures:
            rec_futures.popleft().result()
        if isinstance(recorder, workers.RemoteRecorder):  # its CPU seconds, once all is logged
            add_time("record", rec_pool.submit(recorder.sync).result())
    except BaseException:
        rec_pool.submit(recorder.abort).result()
        rec_pool.shutdown()
        raise

    total = time.perf_counter() - t_start
    def rounded(raw):  # Table 2 figures to 0.1 mm, for the summary
        return {k: {kk: (round(vv, 1) if isinstance(vv, float) else vv) for kk, vv in v.items()} for k, v in raw.items()}

    table2 = table2_text = None
    if gts:
        raw = evaluate.table2(np.stack([e for _, e in estimates][-len(gts):]), np.stack(gts))
        table2_text = evaluate.format_table(raw)
        table2 = rounded(raw)
    init_table2 = None
    if init_pairs:
        init_table2 = rounded(evaluate.table2(np.stack([b for b, _ in init_pairs]), np.stack([g for _, g in init_pairs])))
    summary = build_summary(rig, source, n_done, stage_seconds, total, quality, errors, init_errors, failed,
                            warnings, interrupted, table2, init_table2)
    from .fit.quality import summarise as summarise_fit_quality

    summary["fit_quality"] = summarise_fit_quality(fit_qualities)

    def finish():
        recorder.log_summary(summary, table2_text or "")
        recorder.abort() if interrupted else recorder.close()

    try:
        rec_pool.submit(finish).result()
    except BaseException:
        rec_pool.submit(recorder.abort).result()
        raise
    finally:
        rec_pool.shutdown()
    if options.csv or options.trc:
        from .fit import export

        if options.csv:
            export.write_csv(options.csv, [j for _, j in estimates], frames=[f for f, _ in estimates])
        if options.trc:
            export.write_trc(options.trc, [j for _, j in estimates], rate=25.0, frames=[f for f, _ in estimates])
    if options.summary:
        from .io.atomic import write_text

        write_text(options.summary, json.dumps(summary, indent=2) + "\n")
    if interrupted:
        raise KeyboardInterrupt
    return summary


def build_summary(rig, source, n_done, stage_seconds, total, quality, errors, init_errors, failed, warnings,
                  interrupted, table2=None, init_table2=None) -> dict:

    n = max(n_done, 1)
    per_stage = {k: round(float(np.sum(v)) / n, 4) for k, v in stage_seconds.items()}
    main = {k: per_stage[k] for k in ("render", "read", "features", "init", "fit", "record") if k in per_stage}
    main["total"] = round(total / n, 4)
    detail = {k: v for k, v in per_stage.items() if k not in main}
    err = {"mean": None, "per_joint": {}, "init_mean": None}
    if errors:
        E = np.stack(errors)
        err = {
            "mean": round(float(E.mean()), 2),
            "per_joint": {j: round(float(E[:, i].mean()), 2) for i, j in enumerate(JOINTS)},
            "init_mean": round(float(np.stack(init_errors).mean()), 2) if init_errors else None,
            "per_frame": [round(float(x), 2) for x in E.mean(axis=1)],
            "table2": table2,
            "init_per_joint": ({j: round(float(np.stack(init_errors)[:, i].mean()), 2) for i, j in enumerate(JOINTS)}
                               if init_errors else None),
            "init_table2": init_table2,
        }
    return {
        "schema": SUMMARY_SCHEMA_VERSION,
        "frames": n_done,
        "cameras": rig.names,
        "source": source.description(),
        "seconds_per_frame": main,
        "seconds_per_frame_detail": detail,
        "quality": quality.figures(),
        "error_mm": err,
        "failed_frames": failed,
        "warnings": warnings[:200],
        "interrupted": interrupted,
    }


def _description(source, options: RunOptions) -> str:
    rows = "\n".join(f"| `{k}` | `{v}` |" for k, v in options.describe().items() if v not in (None, False, ""))
    cams = "\n".join(
        f"| {c.name} | {c.size[0]}x{c.size[1]} | {c.K[0, 0]:.0f} | {', '.join(f'{x:.2f}' for x in c.center)} |" for c in source.rig
    )
    return (
        "# mvpose run\n\n"
        f"**Input:** {source.description()}\n\n"
        "Markerless pose estimation after Khademi & Ebrahimnezhad: silhouettes, skin ellipses, graph-labelled "
        "contours, a 15-joint / 29-DOF skeleton fitted bone by bone with Nelder-Mead.\n\n"
        "## Cameras\n\n| camera | size | focal (px) | centre (m) |\n|---|---|---|---|\n" + cams + "\n\n"
        "## Options\n\n| option | value |\n|---|---|\n" + rows + "\n"
    )
