"""What is done with the whole take once every frame is fitted, in this order:

1. the **backward pass** (:mod:`mvpose.fit.backward`), in one of :data:`BACKWARD_MODES`:
   ``start`` (the default, ``mvpose run --repair-start``): the frames at the take's start that
   the forward pass explains clearly worse than the take typically does
   (:func:`mvpose.fit.backward.start_to_repair`) tracked again backwards from the first frame
   that does not, and fused with their forward fits; ``full`` (``--backward``): the whole take
   tracked again from its last frame to its first, each frame's two fits fused; ``none``
   (``--no-repair-start``). The result (when any frame was tracked again) is the run's
   result: the summary's ``error_mm`` scores it, the exports hold it, and the recording logs it
   as ``world/skeleton/fused`` beside the forward pass's ``world/skeleton/estimate`` (the
   forward fit's searches stay in the recording);
2. the **trajectory filter** (``mvpose run --filter``, :mod:`mvpose.fit.filtering`) over the
   result of 1, logged as ``world/skeleton/filtered`` and handed to the exports in its place.

:class:`Take` is a consumer of the frame results like the others (:meth:`Take.add`: it keeps
each fitted frame's views, compressed, for the backward pass); :meth:`Take.finish` gives the
summary's ``backward`` and ``filter`` keys.
"""
from __future__ import annotations

import pickle
import time
import zlib
from functools import cache

import numpy as np

from .fit.filtering import FilterSpec, filter_track

#: what the exports hold without a filter
PER_FRAME_FIT = FilterSpec("none").describe()
#: ... and with the backward pass
FUSED_FIT = "the per-frame fit, forward and backward passes fused"
#: the backward pass's modes (module docstring)
BACKWARD_MODES = ("none", "start", "full")


#: How much of the take's start the default repair may track again (s): the views of the frames
#: within it are kept until the take's end (~150 KB a frame of four 1080x1920 views), those of
#: the frames after it are not, so a long take does not hold all its views in memory. A start
#: that explains the views worse than the take for longer is left as the forward pass fitted
#: it (the summary's ``backward.note`` says so); ``--backward`` keeps every frame's.
START_REPAIR_MAX_S = 10.0


def backward_mode(value) -> str:
    """``RunOptions.backward`` as one of :data:`BACKWARD_MODES` (True / False: ``full`` / ``none``,
    as the option was a switch for the full pass)."""
    if value is True or value is False:
        return "full" if value else "none"
    if value not in BACKWARD_MODES:
        raise ValueError(f"unknown backward pass {value!r}; one of {', '.join(BACKWARD_MODES)}")
    return str(value)


def _repaired_start(frames) -> str:
    return f"the per-frame fit, its start (frames {frames[0]}-{frames[-1]}) tracked again backwards and fused"


class _Bits:
    """A boolean array with its bits packed eight to a byte (``array()`` gives it back exactly)."""

    __slots__ = ("shape", "data")

    def __init__(self, a: np.ndarray):
        self.shape, self.data = a.shape, np.packbits(a, axis=None)

    def __getstate__(self):
        return self.shape, self.data

    def __setstate__(self, state):
        self.shape, self.data = state

    def array(self) -> np.ndarray:
        n = int(np.prod(self.shape))
        return np.unpackbits(self.data, count=n).view(bool).reshape(self.shape)


def _masks(view, pack: bool):
    """``view`` (a :func:`mvpose.workers.pack_view` one) with its cropped boolean masks' bits
    packed (``pack``) or unpacked again."""
    from dataclasses import replace

    from .workers import Cropped

    def one(m):
        if not isinstance(m, Cropped):
            return m
        if pack and m.crop.dtype == np.bool_:
            return replace(m, crop=_Bits(m.crop))
        if not pack and isinstance(m.crop, _Bits):
            return replace(m, crop=m.crop.array())
        return m

    return replace(view, silhouette=replace(view.silhouette, mask=one(view.silhouette.mask)),
                   skin=replace(view.skin, mask=one(view.skin.mask)))


@cache
def _codec():
    """(tag, encode, decode): zstd at level 1 through imagecodecs (a quarter of zlib's time and
    a smaller result), else zlib at level 1."""
    try:
        from imagecodecs import zstd_decode, zstd_encode

        return b"Z", lambda b: zstd_encode(b, level=1), zstd_decode
    except Exception:  # noqa: BLE001 - pragma: no cover - imagecodecs without zstd
        return b"z", lambda b: zlib.compress(b, 1), zlib.decompress


def _compact(views) -> bytes:
    """A frame's views as compressed bytes (their masks cropped and bit-packed; no skin
    likelihood, which the fit does not read): a take of a thousand frames then fits in memory
    (about 150 KB a frame of four 1080x1920 views, made in ~7 ms; zlib over the unpacked masks
    took 22)."""
    from .workers import pack_view

    tag, encode, _ = _codec()
    packed = [_masks(pack_view(v, likelihood=False), True) for v in views]
    return tag + bytes(encode(pickle.dumps(packed, pickle.HIGHEST_PROTOCOL)))


def _expand(blob: bytes):
    from .workers import unpack_view

    decode = _codec()[2] if blob[:1] == b"Z" else zlib.decompress
    return [unpack_view(_masks(v, False)) for v in pickle.loads(decode(blob[1:]))]


class Take:
    """The run's whole-take steps: the backward pass (``options.backward``) and the trajectory
    filter (``options.filter`` at ``options.filter_hz``), over frames captured at ``fps`` by
    ``rig``, fitted with ``config``."""

    def __init__(self, options, fps: float, rig=None, config=None):
        self.spec = FilterSpec(options.filter, float(options.filter_hz))
        self.mode = backward_mode(getattr(options, "backward", "none")) if options.fit else "none"
        self.backward = self.mode != "none"
        self.rate, self.rig, self.config = float(fps or 25.0), rig, config
        self.frames: list[int] = []
        self.fits: list = []
        self.skeletons: list = []
        self.views: dict[int, bytes] = {}  # frame -> its views, kept for the backward pass
        self.note: str | None = None
        #: how many of the first frames' views are kept: all for the full pass, those of the
        #: first START_REPAIR_MAX_S for the start repair, none without a backward pass
        self._keep = {"full": np.inf, "start": self.rate * START_REPAIR_MAX_S, "none": 0}[self.mode]

    def add(self, result) -> None:
        if result.fit is None or result.skeleton is None:
            return
        self.frames.append(int(result.frame))
        self.fits.append(result.fit)
        self.skeletons.append(result.skeleton)
        if len(self.frames) <= self._keep:
            self.views[int(result.frame)] = _compact(list(result.features.values()))

    # ------------------------------------------------------------------------------------------
    def _backward_pass(self):
        """(frames, params, joints, skeletons, the backward pass's frames and own joints, figures)
        of the take after the backward pass (None with none, or with no frame to track again)."""
        if not self.backward or len(self.frames) < 2:
            return None
        from .features import relabel
        from .fit.backward import SOURCES, fuse, repair, start_to_repair, track_backward

        t0 = time.thread_time()
        order = np.argsort(self.frames, kind="stable")
        n = len(order) - 1 if self.mode == "full" else start_to_repair(
            [getattr(self.fits[i].quality, "score", np.nan) for i in order])
        if n < 1:
            return None
        anchor, again = order[n], order[n - 1::-1]  # from the anchor's fit, towards the first frame
        if any(self.frames[i] not in self.views for i in again):
            self.note = (f"the take's start explains the views worse than the take for {n} frames, longer than "
                         f"the repair keeps ({START_REPAIR_MAX_S:g} s): left as the forward pass fitted it")
            return None
        skeleton = self.skeletons[anchor]
        back = track_backward(((self.frames[i], _expand(self.views[self.frames[i]])) for i in again), self.rig, skeleton,
                              self.fits[anchor], self.config, relabel, self.rate)
        if self.mode == "full":
            n += 1  # the last frame too: its two fits are one
        combine = fuse if self.mode == "full" else repair
        fused = [combine(self.fits[i], back[self.frames[i]], skeleton) for i in order[:n]]
        seconds = time.thread_time() - t0
        frames = np.array([self.frames[i] for i in order])
        kept = [self.fits[i] for i in order[n:]]
        params = np.stack([f.params for f in fused] + [f.params for f in kept])
        joints = np.stack([f.joints for f in fused] + [f.joints for f in kept])
        skeletons = ([skeleton if f.source != "forward" else self.skeletons[i] for f, i in zip(fused, order[:n])]
                     + [self.skeletons[i] for i in order[n:]])
        d = np.array([f.disagreement_m for f in fused])
        holds = FUSED_FIT if self.mode == "full" else _repaired_start(frames[:n])
        figures = {"on": True, "mode": self.mode, "holds": holds, "frames": len(fused),
                   "from_frame": int(self.frames[anchor]),
                   "sources": {s: int(sum(f.source == s for f in fused)) for s in SOURCES},
                   "disagreement_mm": {"median": round(1000 * float(np.median(d)), 1), "max": round(1000 * float(np.max(d)), 1)},
                   "cpu_seconds": round(seconds, 3)}
        back_joints = np.stack([back[self.frames[i]].joints for i in order[:n]])
        return frames, params, joints, skeletons, (frames[:n], back_joints), figures

    @staticmethod
    def summary_keys(error_mm: dict, backward: dict, filtered: dict, fused: dict | None) -> dict:
        """The summary's ``backward`` and ``filter`` keys (from :meth:`finish`), and its
        ``error_mm`` as the fused take's (``fused``) when the backward pass ran (the run's result)."""
        keys = {"backward": backward, "filter": filtered}
        if fused:
            keys["error_mm"] = {**error_mm, **fused}
        return keys

    def finish(self, evaluation, recording, exports, timings=None) -> tuple[dict, dict, dict | None]:
        """The backward pass, then the filter; each scored (``evaluation``:
        :class:`mvpose.evaluate.Evaluation`), logged (``recording``:
        :class:`mvpose.workers.Recording`) and given to ``exports``
        (:class:`mvpose.export.JointsExport`). Returns the summary's ``backward`` (``on``,
        ``holds``, ``frames``, ``sources``: how many frames are fused or kept from one pass,
        ``disagreement_mm``, ``cpu_seconds``, and ``error_mm`` of the forward pass and of the
        backward pass alone when scored) and ``filter`` (``method``, ``cutoff_hz``, ``order``,
        ``holds``, ``frames``, ``segments``, ``notes``, ``error_mm``), and the fused take's
        errors (``error_mm``'s figures; None without the backward pass or a reference)."""
        order = np.argsort(self.frames, kind="stable")
        frames = np.array([self.frames[i] for i in order], int)
        params = [self.fits[i].params for i in order]
        skeletons = [self.skeletons[i] for i in order]
        passes = self._backward_pass()
        backward, fused = {"on": False, "mode": self.mode, "holds": PER_FRAME_FIT}, None
        if self.note:
            backward["note"] = self.note
        if passes is not None:
            frames, params, joints, skeletons, (back_frames, back_joints), backward = passes
            if timings is not None:
                timings.add_seconds("backward", backward["cpu_seconds"])
            fused = evaluation.track_figures(frames, joints)
            per_frame = dict(zip(fused["frames"], fused["per_frame"])) if fused else {}
            backward["error_mm"] = {"forward": evaluation.figures() if fused else None,
                                    "backward": evaluation.track_figures(back_frames, back_joints)}
            recording.take_skeleton("fused", frames, joints, per_frame)
            exports.use(frames, joints, backward["holds"])
        if not self.spec.active or not len(frames):
            return backward, {"method": "none", "holds": backward["holds"], "error_mm": None}, fused
        track = filter_track(frames, np.stack(params), skeletons, self.rate, self.spec)
        figures = evaluation.track_figures(track.frames, track.joints)
        per_frame = dict(zip(figures["frames"], figures["per_frame"])) if figures else {}
        recording.take_skeleton("filtered", track.frames, track.joints, per_frame)
        exports.use(track.frames, track.joints, track.spec.describe())
        return backward, {**track.figures(), "error_mm": figures}, fused
