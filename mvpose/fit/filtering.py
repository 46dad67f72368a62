"""Trajectory filtering over the whole take, after every frame is fitted (``mvpose run --filter``).

The per-frame fit is noisy from frame to frame: each frame's search stops somewhere in a basin a
few millimetres and degrees wide. Offline, the take is smoothed as Pose2Sim smooths its
triangulated markers -- a zero-phase low-pass Butterworth filter (:func:`scipy.signal.butter`,
run forwards and backwards by :func:`scipy.signal.filtfilt`; 6 Hz by default) -- but over the
**pose parameters**, not the joints: the 29 parameters of every frame (the pelvis's position and
the bones' rotations, each angle unwrapped over time first) are filtered, and the joints placed
again by forward kinematics with the frame's own skeleton. Bone lengths therefore stay exactly
the fitted skeleton's, which filtering joint positions would not keep.

Gaps: the frames are put on the take's grid (frame ids ``first, first + step, ...``). A failed
frame, or a few, inside the take is bridged for the filter by linear interpolation of the
parameters (up to :data:`MAX_GAP_S` seconds) and left out of the result (nothing is invented for
a frame that was not fitted). A longer gap, or a jump no motion makes between two samples (a
rotation turning by more than :data:`JUMP_RAD`: the tracker's refit from another start, a turn
round or exchanged legs), splits the take into segments filtered on their own, so that the
filter does not smear a discontinuity over its neighbours. A segment too short to filter, or a
cut-off at or above the Nyquist frequency, is kept as fitted (and said in the notes).

:class:`TrajectoryFilter` is the run's consumer: it keeps each fitted frame's parameters and
skeleton (:meth:`TrajectoryFilter.add`) and gives the :class:`FilteredTrack` at the end.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import reduce

import numpy as np

from ..options import FILTER_NAMES as FILTERS  # the filters ``mvpose run --filter`` offers
from ..skeleton import ANGLE_PARAMS, N_JOINTS, N_PARAMS, forward_kinematics

#: Pose2Sim's default cut-off (its ``Config.toml``: ``cut_off_frequency = 6``), Hz.
DEFAULT_CUTOFF_HZ = 6.0
#: The zero-phase filter's order: a 2nd-order Butterworth run forwards and backwards (Pose2Sim's
#: ``order = 4``, halved for filtfilt as Pose2Sim does).
BUTTERWORTH_ORDER = 4
#: Gaps of failed frames up to this long (seconds) are bridged for the filter; longer ones split
#: the take (Pose2Sim interpolates gaps of fewer than 10 frames).
MAX_GAP_S = 0.25
#: A rotation that changes by more than this (radians) between two samples is a discontinuity of
#: the fit (a refit from another start), not motion: the take is split there.
JUMP_RAD = 1.0
#: Segments shorter than this many samples are kept as fitted (with the odd extension filtfilt
#: pads with, four samples are already smoothed closer to a smooth truth than they were fitted).
MIN_SAMPLES = 4

#: the pose vector's angles (everything but the pelvis's position): unwrapped before filtering
_ANGLES = np.array(ANGLE_PARAMS)


@dataclass(frozen=True)
class FilterSpec:
    """A trajectory filter: ``method`` one of :data:`FILTERS`, its cut-off (Hz) and order."""

    method: str = "butterworth"
    cutoff_hz: float = DEFAULT_CUTOFF_HZ
    order: int = BUTTERWORTH_ORDER

    def __post_init__(self):
        if self.method not in FILTERS:
            raise ValueError(f"unknown filter {self.method!r}; choose one of {', '.join(FILTERS)}")
        if not (math.isfinite(self.cutoff_hz) and self.cutoff_hz > 0):
            raise ValueError(f"the cut-off must be a positive frequency, got {self.cutoff_hz!r}")
        if self.order < 2 or self.order % 2:
            raise ValueError(f"the zero-phase order must be even and at least 2, got {self.order!r}")

    @property
    def active(self) -> bool:
        return self.method != "none"

    def describe(self) -> str:
        """What the filtered joints are, in words (the summary, the exports)."""
        if not self.active:
            return "the per-frame fit (no filter)"
        return (f"the filtered joints (zero-phase Butterworth, order {self.order}, {self.cutoff_hz:g} Hz cut-off, "
                "over the pose parameters)")


@dataclass(frozen=True, eq=False)
class FilteredTrack:
    """The filtered take: ``frames`` (T,) the ids of the fitted frames, ``params`` (T, 29) and
    ``joints`` (T, 15, 3) metres, ``spec`` the filter, ``segments`` the (first, last) frame ids of
    each piece filtered on its own, ``notes`` what could not be filtered and why."""

    frames: np.ndarray
    params: np.ndarray
    joints: np.ndarray
    spec: FilterSpec
    segments: tuple[tuple[int, int], ...] = ()
    notes: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(self.frames.size)

    def figures(self) -> dict:
        """The summary's ``filter`` key, without the errors (see :mod:`mvpose.evaluate`)."""
        return {"method": self.spec.method, "cutoff_hz": self.spec.cutoff_hz, "order": self.spec.order,
                "holds": self.spec.describe(), "frames": len(self),
                "segments": [list(s) for s in self.segments], "notes": list(self.notes)}


def frame_step(frames) -> int:
    """Frames between two samples of the take's grid: the greatest common divisor of the gaps."""
    f = np.asarray(frames, np.int64)
    if f.size < 2:
        return 1
    return max(1, int(reduce(math.gcd, (int(d) for d in np.diff(f)))))


def _segments(grid_known: np.ndarray, values: np.ndarray, max_gap: int) -> list[tuple[int, int]]:
    """(start, stop) index ranges of the grid that are filtered on their own: split at a run of
    more than ``max_gap`` unknown samples and at a jump of more than :data:`JUMP_RAD` between two
    consecutive known samples (``values`` (N, 29) unwrapped, NaN where unknown)."""
    known = np.flatnonzero(grid_known)
    if known.size == 0:
        return []
    out, start = [], known[0]
    for a, b in zip(known[:-1], known[1:]):
        jump = np.max(np.abs(values[b, _ANGLES] - values[a, _ANGLES]))
        if b - a - 1 > max_gap or jump > JUMP_RAD:
            out.append((int(start), int(a) + 1))
            start = b
    out.append((int(start), int(known[-1]) + 1))
    return out


def _lowpass(x: np.ndarray, rate: float, spec: FilterSpec) -> np.ndarray | None:
    """``x`` (n, k) zero-phase low-pass filtered along its first axis (None: too short)."""
    from scipy import signal  # here, not at the top: importing it costs ~0.8 CPU-s (it pulls
    # in scipy.stats), in every run's start-up, while the default run does not filter

    b, a = signal.butter(spec.order // 2, spec.cutoff_hz / (0.5 * rate), btype="low")
    if len(x) < MIN_SAMPLES:
        return None
    padlen = min(3 * max(len(a), len(b)), len(x) - 1)
    return signal.filtfilt(b, a, x, axis=0, padlen=padlen)


def filter_params(frames, params, rate: float, spec: FilterSpec = FilterSpec()) -> tuple[np.ndarray, list, list]:
    """The pose parameters of a take filtered over time.

    Parameters
    ----------
    frames : (T,) increasing frame ids of the fitted frames.
    params : (T, 29) their pose parameters.
    rate : frames per second of the capture (the grid's rate is ``rate / step``).
    spec : the filter.

    Returns
    -------
    (params (T, 29) filtered, segments [(first frame id, last frame id)], notes [str]). The angles
    come back unwrapped (continuous over time), which the skeleton's rotations do not mind.
    """
    frames = np.asarray(frames, np.int64)
    P = np.asarray(params, float).reshape(-1, N_PARAMS)
    if not spec.active or len(frames) == 0:
        return P.copy(), [], []
    step = frame_step(frames)
    grid_rate = float(rate) / step
    if spec.cutoff_hz >= 0.5 * grid_rate:
        return P.copy(), [], [f"not filtered: the cut-off {spec.cutoff_hz:g} Hz is at or above the Nyquist "
                              f"frequency of {grid_rate:g} samples per second"]
    index = (frames - frames[0]) // step
    V = np.full((int(index[-1]) + 1, N_PARAMS), np.nan)
    U = P.copy()
    U[:, _ANGLES] = np.unwrap(P[:, _ANGLES], axis=0)  # over the known samples, in order
    V[index] = U
    known = np.zeros(len(V), bool)
    known[index] = True
    out, segments, notes = V.copy(), [], []
    for s, e in _segments(known, V, max_gap=int(round(MAX_GAP_S * grid_rate))):
        k = np.flatnonzero(known[s:e])
        seg = np.stack([np.interp(np.arange(e - s), k, V[s:e][k, j]) for j in range(N_PARAMS)], axis=1)
        first, last = int(frames[0] + s * step), int(frames[0] + (e - 1) * step)
        smooth = _lowpass(seg, grid_rate, spec)
        if smooth is None:
            notes.append(f"frames {first}-{last}: too short to filter ({e - s} samples), kept as fitted")
            continue
        out[s:e] = smooth
        segments.append((first, last))
    return out[index], segments, notes


def filter_track(frames, params, skeletons, rate: float, spec: FilterSpec = FilterSpec()) -> FilteredTrack:
    """:func:`filter_params`, then each frame's joints by forward kinematics with its own
    skeleton (``skeletons``: one :class:`mvpose.skeleton.Skeleton` per frame): the filtered
    skeleton has the fitted bone lengths exactly."""
    P, segments, notes = filter_params(frames, params, rate, spec)
    joints = np.stack([forward_kinematics(p, sk) for p, sk in zip(P, skeletons)]) if len(P) else np.zeros((0, N_JOINTS, 3))
    return FilteredTrack(np.asarray(frames, np.int64), P, joints, spec, tuple(segments), tuple(notes))


class TrajectoryFilter:
    """The run's consumer: keeps every fitted frame's parameters and skeleton (:meth:`add`);
    :meth:`result` filters them at the end (None with ``--filter none`` or nothing fitted)."""

    def __init__(self, spec: FilterSpec, rate: float):
        self.spec = spec
        self.rate = float(rate)
        self.frames: list[int] = []
        self.params: list[np.ndarray] = []
        self.skeletons: list = []

    def add(self, result) -> None:
        if result.fit is not None and result.skeleton is not None:
            self.frames.append(int(result.frame))
            self.params.append(np.asarray(result.fit.params, float).copy())
            self.skeletons.append(result.skeleton)

    def result(self) -> FilteredTrack | None:
        if not self.spec.active or not self.frames:
            return None
        order = np.argsort(self.frames, kind="stable")
        return filter_track(np.asarray(self.frames)[order], np.stack(self.params)[order],
                            [self.skeletons[i] for i in order], self.rate, self.spec)
