"""Where frames come from: the embedded synthetic studio or a user's footage on disk, and the
prior-free feature extraction every frame gets before the fit.

A source has ``kind``, ``rig``, ``frame_ids``, ``backgrounds``, ``warnings``, ``fps`` (frames per
second; frame ``f`` is at ``f / fps`` s) and ``fps_source`` (where the rate came from), ``videos``
(camera -> the video file the recording carries as it is, instead of one JPEG a frame), ``description()``,
``frames()`` (an iterator of :class:`Frame`) and ``close()``. :func:`extract_frame` fills a
frame's prior-free views (silhouette, skin, a first contour labelling) and, where ground-truth
maps exist, the quality figures measured on them. How sources and extraction are spread over
threads and processes is :mod:`mvpose.workers`'s business, not this module's.
"""
from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Iterator, Sequence

import numpy as np

from .cameras import Rig
from .errors import InputError, MvposeError
from .options import RunOptions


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
    masks: dict[str, np.ndarray] | None = None  # cam -> given person mask (bool), dropped after extraction


class SyntheticSource:
    """The embedded default: the synthetic studio rendered on the fly."""

    kind = "synthetic"
    person_masks = False  # the silhouettes are the renders' own (no person masks)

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
        self.fps = float(opts.fps)
        self.fps_source = "synthetic"
        self.videos: dict = {}  # rendered frames: logged as JPEG images

    def description(self) -> str:
        o = self.options
        return (f"embedded synthetic studio: CMU walking clip 07_06, frames {o.frames[0]}:{o.frames[1]}:{o.frames[2]} "
                f"at {float(o.fps):g} fps, cameras {', '.join(self.rig.names)}, {o.size[0]}x{o.size[1]}")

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
                                    options.background_frames, masks=options.masks, reference=options.reference)
        self.rig = self.footage.rig
        self.frame_ids = self.footage.frame_ids
        self.backgrounds = self.footage.backgrounds
        self.warnings = list(self.footage.warnings)
        self.fps, self.fps_source = self.footage.fps, self.footage.fps_source
        self.videos = self.footage.videos()
        #: the silhouettes come from given person masks (the tracker trusts their top less)
        self.person_masks = self.footage.masks is not None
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
        from .io.footage import silhouette_source

        fo = self.footage
        ref = f"; reference joints {fo.reference_path}" if fo.reference_path is not None else ""
        return (f"footage {fo.root} ({len(self.frame_ids)} frames, cameras {', '.join(self.rig.names)}; calibration "
                f"{fo.calibration_path}; silhouettes: {silhouette_source(fo)}{ref})")

    def frames(self) -> Iterator[Frame]:
        """The frames in order, each read (images, masks, ground-truth maps) while the one before
        it is being used: one frame ahead, on its own thread, which decodes a frame's images
        side by side on two more (decoding releases the GIL, so the reading overlaps the
        consumer's feature extraction instead of waiting for it)."""
        gt = self.footage.gt_joints
        readers = ThreadPoolExecutor(min(2, len(self.rig)), thread_name_prefix="mvpose-read")
        ahead = ThreadPoolExecutor(1, thread_name_prefix="mvpose-ahead")
        try:
            ids = iter(self.frame_ids)
            nxt = next(ids, None)
            pending = ahead.submit(self._load, nxt, gt, readers) if nxt is not None else None
            while pending is not None:
                fr = pending.result()  # a MaskSizeError (the run stops) is raised here
                nxt = next(ids, None)
                pending = ahead.submit(self._load, nxt, gt, readers) if nxt is not None else None
                yield fr
        finally:
            ahead.shutdown(wait=True, cancel_futures=True)
            readers.shutdown(wait=True)

    def _load(self, fid: int, gt, readers) -> Frame:
        """One frame read: its images, masks and ground truth, or a Frame with the read's error."""
        from .io.footage import MaskSizeError

        t0 = time.perf_counter()
        try:
            if fid == self.frame_ids[0] and len(self._first) == len(self.rig):
                images = {c.name: self._first[c.name] for c in self.rig}
            else:
                images = self.footage.read(fid, readers)
            self._first = {}
            masks = self.footage.read_masks(fid, images)
        except MaskSizeError:  # the camera's masks cannot be used at all: the run stops
            raise
        except InputError as e:
            return Frame(fid, {}, None, None, {"read": time.perf_counter() - t0}, error=str(e))
        dt = time.perf_counter() - t0
        gj = gt.get(fid) if gt else None
        return Frame(fid, images, gj, self.footage.ground_truth_maps(fid) if gt is not None else None, {"read": dt},
                     masks=masks or None)

    def close(self):
        self.footage.close()


def open_source(options: RunOptions):
    """The run's frame source; its ``fps`` is ``options.fps`` when given, else the data's own."""
    if options.data is None:
        source = SyntheticSource(options.cameras, options.frames, options.seed, options.synth)
    else:
        source = DiskSource(options)
    if options.fps:
        source.fps, source.fps_source = float(options.fps), "--fps"
    elif source.fps_source == "default":
        source.warnings.append(f"no frame rate in {options.data} (no capture.json, no video): "
                               f"assuming {source.fps:g} fps (set it with --fps)")
    return source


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
                          skin_model=skin_model, prior=None, mask=(fr.masks or {}).get(cam.name))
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
    fr.masks = None
    return fr



def _frame_quality(fr, rig) -> dict | None:
    """:func:`mvpose.features.quality.prior_free_quality` of every view of a frame with ground-truth maps."""
    from .features.quality import prior_free_quality

    if not fr.gt_maps or not fr.views:
        return None
    out = {}
    for vf in fr.views:
        gm = fr.gt_maps.get(vf.camera)
        if gm:
            out[vf.camera] = prior_free_quality(vf, gm)
    return out
