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
        of the take after the backward pass (None with none, or with no frame tracked again)."""
        if not self.backward or len(self.frames) < 2:
            return None
        from .fit.backward import SOURCES, FusedFrame, fuse, repair, start_to_repair

        t0 = time.thread_time()
        order = np.argsort(self.frames, kind="stable")
        seq = list(self.fits[i] for i in order)  # the take's result so far, in frame order
        skeletons = [self.skeletons[i] for i in order]
        n = len(order) - 1 if self.mode == "full" else start_to_repair(
            [getattr(self.fits[i].quality, "score", np.nan) for i in order])
        back: dict = {}  # frame -> its backward fit, for every frame tracked again
        fused, repaired_start = [], None
        if n >= 1:
            again = order[n - 1::-1]  # from the anchor's fit, towards the first frame
            if any(self.frames[i] not in self.views for i in again):
                self.note = (f"the take's start explains the views worse than the take for {n} frames, longer than "
                             f"the repair keeps ({START_REPAIR_MAX_S:g} s): left as the forward pass fitted it")
            else:
                anchor = order[n]
                skeleton = self.skeletons[anchor]
                tracked = self._track_back(again, anchor)
                back.update({f: g for f, g in tracked.items() if self.mode == "full" or f != self.frames[anchor]})
                m = n + 1 if self.mode == "full" else n  # the full pass: the last frame too (its two fits are one)
                combine = fuse if self.mode == "full" else repair
                fused = [combine(self.fits[i], tracked[self.frames[i]], skeleton) for i in order[:m]]
                seq[:m] = fused
                skeletons[:m] = [skeleton if f.source != "forward" else sk for f, sk in zip(fused, skeletons[:m])]
                repaired_start = (n, int(self.frames[anchor]))
        jumped = self._repair_jumps(order, seq, skeletons, back, max(n, 0)) if self.mode == "start" else []
        if repaired_start is None and not any(j.get("repaired") for j in jumped):
            return None
        seconds = time.thread_time() - t0
        frames = np.array([self.frames[i] for i in order])
        params = np.stack([f.params for f in seq])
        joints = np.stack([f.joints for f in seq])
        kinds = [f.source for f in seq if isinstance(f, FusedFrame)]  # the frames tracked again
        d = np.array([f.disagreement_m for f in fused]) if fused else np.zeros(0)
        if self.mode == "full":
            holds = FUSED_FIT
        else:
            parts = [f"its start (frames {frames[0]}-{frames[repaired_start[0] - 1]}) tracked again backwards and fused"] if repaired_start else []
            parts += [f"frames {j['repaired'][0]}-{j['repaired'][1]} tracked again backwards from a jump at {j['frame']}"
                      for j in jumped if j.get("repaired")]
            holds = "the per-frame fit, " + "; ".join(parts)
        figures = {"on": True, "mode": self.mode, "holds": holds, "frames": len(fused),
                   "from_frame": repaired_start[1] if repaired_start else None,
                   "sources": {s: int(sum(k == s for k in kinds)) for s in SOURCES},
                   "disagreement_mm": ({"median": round(1000 * float(np.median(d)), 1), "max": round(1000 * float(np.max(d)), 1)}
                                       if len(d) else None),
                   "jumps": jumped, "cpu_seconds": round(seconds, 3)}
        bf = np.array(sorted(back), int)
        back_joints = np.stack([back[f].joints for f in bf]) if len(bf) else np.zeros((0, joints.shape[1], 3))
        return frames, params, joints, skeletons, (bf, back_joints), figures

    def _track_back(self, again, anchor) -> dict:
        """The frames ``again`` (indices, nearest the anchor first) tracked backwards from the
        anchor's forward fit, with the anchor's skeleton."""
        from .features import relabel
        from .fit.backward import track_backward

        return track_backward(((self.frames[i], _expand(self.views[self.frames[i]])) for i in again), self.rig,
                              self.skeletons[anchor], self.fits[anchor], self.config, relabel, self.rate)

    def _repair_jumps(self, order, seq, skeletons, back, first: int) -> list[dict]:
        """Where the result jumps (:func:`mvpose.fit.backward.jumps`, after the repaired start),
        the frames before the jump tracked again backwards from the frame after it, over
        :data:`mvpose.fit.backward.JUMP_BACK_S`; its fits of the nearest frames replace the
        forward ones, as many as make the spliced result move slowest
        (:func:`mvpose.fit.backward.splice`), if it then no longer jumps there and the
        self-check does not drop (by more than 0.01 on their mean).
        A fit that jumps is wrong on one side of the jump; the side the backward track picks is
        the one that joins its neighbours without a jump. ``seq`` and ``skeletons`` are changed
        in place; returns the summary's ``backward.jumps``."""
        from .fit.backward import JUMP_BACK_S, JUMP_SPEED, FusedFrame, apart, jumps, limb_speed, self_check, splice

        out = []
        reach = max(1, int(round(JUMP_BACK_S * self.rate)))
        for k in jumps([f.joints for f in seq], self.rate, first=first + 1):
            speed = limb_speed(seq[k - 1].joints, seq[k].joints, self.rate)
            row = {"frame": int(self.frames[order[k]]), "speed_m_s": round(speed, 2), "repaired": None}
            out.append(row)
            lo = max(first, k - reach)
            again = order[k - 1:lo - 1:-1] if lo > 0 else order[k - 1::-1]
            if len(again) == 0 or any(self.frames[i] not in self.views for i in again):
                row["note"] = "views not kept"
                continue
            b = self._track_back(again, order[k])
            fw = [seq[j] for j in range(k - 1, k - 1 - len(again), -1)]
            bw = [b[self.frames[i]] for i in again]
            m, worst = splice(fw, bw, seq[k].joints, self.rate)
            new = [FusedFrame(f.frame, np.asarray(g.params, float).copy(), np.asarray(g.joints, float).copy(), "backward",
                              apart(f, g)) for f, g in zip(fw[:m], bw[:m])][::-1]  # frames k - m .. k - 1
            drop = np.mean([self_check(f) for f in fw[:m]]) - np.mean([self_check(g) for g in bw[:m]])
            row["repaired_speed_m_s"] = round(worst, 2)
            if worst >= speed or worst > JUMP_SPEED or drop > 0.01:
                continue
            seq[k - m:k] = new
            skeletons[k - m:k] = [self.skeletons[order[k]]] * m
            back.update({int(f.frame): g for f, g in zip(new, bw[:m][::-1])})
            row["repaired"] = [int(self.frames[order[k - m]]), int(self.frames[order[k - 1]])]
        return out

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
