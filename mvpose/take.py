"""What is done with the whole take once every frame is fitted, in this order:

1. the **backward pass** (``mvpose run --backward``; :mod:`mvpose.fit.backward`):
   the take tracked again from its last frame to its first, and each frame's two fits fused.
   The fused take is the run's result: the summary's ``error_mm`` scores it, the exports hold
   it, and the recording logs it as ``world/skeleton/fused`` beside the forward pass's
   ``world/skeleton/estimate`` (the forward fit's searches stay in the recording);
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

import numpy as np

from .fit.filtering import FilterSpec, filter_track

#: what the exports hold without a filter
PER_FRAME_FIT = FilterSpec("none").describe()
#: ... and with the backward pass
FUSED_FIT = "the per-frame fit, forward and backward passes fused"


def _compact(views) -> bytes:
    """A frame's views as compressed bytes (their masks cropped; no skin likelihood, which the
    fit does not read): a take of a thousand frames then fits in memory."""
    from .workers import pack_view

    return zlib.compress(pickle.dumps([pack_view(v, likelihood=False) for v in views], pickle.HIGHEST_PROTOCOL), 1)


def _expand(blob: bytes):
    from .workers import unpack_view

    return [unpack_view(v) for v in pickle.loads(zlib.decompress(blob))]


class Take:
    """The run's whole-take steps: the backward pass (``options.backward``) and the trajectory
    filter (``options.filter`` at ``options.filter_hz``), over frames captured at ``fps`` by
    ``rig``, fitted with ``config``."""

    def __init__(self, options, fps: float, rig=None, config=None):
        self.spec = FilterSpec(options.filter, float(options.filter_hz))
        self.backward = bool(getattr(options, "backward", False)) and bool(options.fit)
        self.rate, self.rig, self.config = float(fps or 25.0), rig, config
        self.frames: list[int] = []
        self.fits: list = []
        self.skeletons: list = []
        self.views: list[bytes] = []

    def add(self, result) -> None:
        if result.fit is None or result.skeleton is None:
            return
        self.frames.append(int(result.frame))
        self.fits.append(result.fit)
        self.skeletons.append(result.skeleton)
        if self.backward:
            self.views.append(_compact(list(result.features.values())))

    # ------------------------------------------------------------------------------------------
    def _backward_pass(self):
        """(frames, params, joints, skeletons, the backward pass's own joints, figures) of the
        fused take (None with no backward pass or fewer than two frames)."""
        if not self.backward or len(self.frames) < 2:
            return None
        from .features import relabel
        from .fit.backward import SOURCES, fuse, track_backward

        t0 = time.thread_time()
        order = np.argsort(self.frames, kind="stable")
        last = order[-1]
        skeleton = self.skeletons[last]
        back = track_backward(((self.frames[i], _expand(self.views[i])) for i in order[-2::-1]), self.rig, skeleton,
                              self.fits[last], self.config, relabel, self.rate)
        fused = [fuse(self.fits[i], back[self.frames[i]], skeleton) for i in order]
        seconds = time.thread_time() - t0
        frames = np.array([self.frames[i] for i in order])
        params = np.stack([f.params for f in fused])
        joints = np.stack([f.joints for f in fused])
        skeletons = [skeleton if f.source != "forward" else self.skeletons[i] for f, i in zip(fused, order)]
        d = np.array([f.disagreement_m for f in fused])
        figures = {"on": True, "holds": FUSED_FIT, "frames": len(fused),
                   "sources": {s: int(sum(f.source == s for f in fused)) for s in SOURCES},
                   "disagreement_mm": {"median": round(1000 * float(np.median(d)), 1), "max": round(1000 * float(np.max(d)), 1)},
                   "cpu_seconds": round(seconds, 3)}
        back_joints = np.stack([back[self.frames[i]].joints for i in order])
        return frames, params, joints, skeletons, back_joints, figures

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
        backward, fused = {"on": False, "holds": PER_FRAME_FIT}, None
        order = np.argsort(self.frames, kind="stable")
        frames = np.array([self.frames[i] for i in order], int)
        params = [self.fits[i].params for i in order]
        skeletons = [self.skeletons[i] for i in order]
        passes = self._backward_pass()
        if passes is not None:
            frames, params, joints, skeletons, back_joints, backward = passes
            if timings is not None:
                timings.add_seconds("backward", backward["cpu_seconds"])
            fused = evaluation.track_figures(frames, joints)
            per_frame = dict(zip(fused["frames"], fused["per_frame"])) if fused else {}
            backward["error_mm"] = {"forward": evaluation.figures() if fused else None,
                                    "backward": evaluation.track_figures(frames, back_joints)}
            recording.take_skeleton("fused", frames, joints, per_frame)
            exports.use(frames, joints, FUSED_FIT)
        if not self.spec.active or not len(frames):
            return backward, {"method": "none", "holds": backward["holds"], "error_mm": None}, fused
        track = filter_track(frames, np.stack(params), skeletons, self.rate, self.spec)
        figures = evaluation.track_figures(track.frames, track.joints)
        per_frame = dict(zip(figures["frames"], figures["per_frame"])) if figures else {}
        recording.take_skeleton("filtered", track.frames, track.joints, per_frame)
        exports.use(track.frames, track.joints, track.spec.describe())
        return backward, {**track.figures(), "error_mm": figures}, fused
