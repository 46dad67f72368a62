"""The backward pass: the take tracked a second time, last frame first, and fused with the
forward pass (``mvpose run --backward``; off by default: it more than doubles the fit's CPU
time).

The tracker (:class:`mvpose.fit.track.Tracker`) goes strictly forward: each frame starts from
the frames before it, and a frame fitted wrong stays wrong until a recovery trigger fires. But
the whole take is on disk before anyone looks at the result. The backward pass starts at the
forward pass's last frame (:meth:`Tracker.resume_from`) and tracks towards the first, each
frame from the frame after it, by the same method (the same fit configuration, its recovery
included). Each frame then has two fits that came from opposite sides of the take:

- where they agree (every joint within :data:`AGREE_M` of its counterpart), the fused pose is
  the skeleton's pose nearest the two fits' mean joints (:func:`mvpose.fit.poses.params_from_joints`,
  least squares from the mean of the two parameter vectors): bone lengths are kept exactly;
- where they do not (one of them has a limb exchanged or lost), the fit whose self-check
  (:attr:`mvpose.fit.types.FitQuality.score`) is higher is kept as it is.

Why a mean helps: the fit's objective has shallow valleys, and the pose a frame's search ends at
depends on where it started (the two passes' fits of one frame differ by ~5 cm a joint on the
real demo). Two starts from opposite sides of the take err in different directions, and their
mean is closer to the truth than either (docs/benchmarks.md, "The backward pass").

Pure functions of views, fits and the rig: nothing here records or reads files.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable, Sequence

import numpy as np

from ..cameras import Rig
from ..features.types import ViewFeatures
from ..skeleton import ANGLE_PARAMS, JOINT_INDEX, Skeleton, forward_kinematics
from .config import FitConfig
from .poses import params_from_joints
from .types import FrameFit

__all__ = ["AGREE_M", "FusedFrame", "JUMP_SPEED", "fuse", "jumps", "limb_speed", "apart", "self_check", "repair", "splice", "start_to_repair",
           "track_backward", "SOURCES"]

#: Two fits of a frame agree when every joint of one is within this distance (m) of the other's:
#: a limb exchanged or lost in one pass puts its end joints 0.3 m and more apart, while fits
#: that only differ within the objective's valley are a few centimetres apart.
AGREE_M = 0.25
#: The fused pose's pull toward the two fits' mean parameters (metres per radian, see
#: :func:`mvpose.fit.poses.params_from_joints`): it keeps what the joints leave free (a bone's
#: roll about itself) at the fits' mean instead of where the solver's noise leaves it.
ANCHOR = 1e-3
#: Where a fused frame's pose came from.
SOURCES = ("fused", "forward", "backward")


@dataclass(frozen=True)
class FusedFrame:
    """One frame of the fused take: its pose ``params`` (29,) and ``joints`` (15, 3, m);
    ``source`` (:data:`SOURCES`): the two passes' mean, or one pass's fit where they disagree;
    ``disagreement_m``: the largest distance between the two passes' joints (m)."""

    frame: int
    params: np.ndarray
    joints: np.ndarray
    source: str
    disagreement_m: float


def self_check(fit: FrameFit) -> float:
    """The fit's self-check score (its mean IoU without one; -inf without either)."""
    q = fit.quality
    for name in ("score", "mean"):
        v = getattr(q, name, float("nan")) if q is not None else float("nan")
        if np.isfinite(v):
            return float(v)
    return float("-inf")


def _mean_params(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The mean of two pose vectors, each angle's the nearer way round (an angle of 3.1 and one of
    -3.1 rad mean pi, not 0); the pelvis's position the plain mean."""
    p, q = np.asarray(p, float), np.asarray(q, float)
    d = q - p
    a = list(ANGLE_PARAMS)
    d[a] = (d[a] + np.pi) % (2.0 * np.pi) - np.pi
    return p + 0.5 * d


def apart(forward: FrameFit, backward: FrameFit) -> float:
    """The largest distance (m) between the two fits' joints (inf when none is known in both)."""
    d = np.linalg.norm(np.asarray(forward.joints, float) - np.asarray(backward.joints, float), axis=1)
    return float(np.nanmax(d)) if np.any(np.isfinite(d)) else float("inf")


def fuse(forward: FrameFit, backward: FrameFit, skeleton: Skeleton, agree_m: float = AGREE_M) -> FusedFrame:
    """The fused pose of one frame from its forward and backward fits (module docstring)."""
    a, b = np.asarray(forward.joints, float), np.asarray(backward.joints, float)
    worst = apart(forward, backward)
    if worst <= agree_m:
        params = params_from_joints(0.5 * (a + b), skeleton, start=_mean_params(forward.params, backward.params),
                                    batched=True, anchor=ANCHOR)
        return FusedFrame(forward.frame, params, forward_kinematics(params, skeleton), "fused", worst)
    kept, source = (backward, "backward") if self_check(backward) > self_check(forward) else (forward, "forward")
    return FusedFrame(forward.frame, np.asarray(kept.params, float).copy(), np.asarray(kept.joints, float).copy(),
                      source, worst)


def repair(forward: FrameFit, backward: FrameFit, skeleton: Skeleton, agree_m: float = AGREE_M) -> FusedFrame:
    """A frame of the take's repaired start (:func:`start_to_repair`): the two passes' mean
    (:func:`fuse`) where they agree (every joint within ``agree_m``) and the backward fit explains
    the views better (a higher self-check); else the forward fit as it is. The start is repaired
    because the forward pass there is suspect, not known wrong, so the backward fit must both
    explain the views better and stay in the same interpretation of them: on the synthetic cases
    whose start the criterion picks, the backward fits of their first frames read 41-59 mm
    against the forward's 20-26 and score lower; on the perf input as lossy MP4 a backward track
    that lost a limb (0.6 m from the forward fit, 72-126 mm off) scored higher than the forward
    fits (40-48 mm), which the full pass's rule would have kept."""
    worst = apart(forward, backward)
    if worst <= agree_m and self_check(backward) > self_check(forward):
        return fuse(forward, backward, skeleton, agree_m)
    return FusedFrame(forward.frame, np.asarray(forward.params, float).copy(), np.asarray(forward.joints, float).copy(),
                      "forward", worst)


def start_to_repair(scores: Sequence[float]) -> int:
    """How many frames at the take's start the forward pass is to be repaired over (``mvpose
    run``'s default, ``--repair-start``): those before its self-check (``scores``, the take's
    frames in order; NaN where unknown) first comes within the scores' own spread of the take's
    median -- their median absolute deviation -- that is, the frames that explain the views
    clearly worse than the take typically does.

    Why there: a track starts from one frame's initialisation, and a wrong start (a torso turned
    or set too high, a limb on the wrong side) is carried until a trigger or the views put it
    right; the frames before that point explain the views worse than the rest of the take (on the
    real demo the score sits at 0.82-0.85 over frames 0-26 and at 0.855-0.874 after: median
    0.866, spread 0.008). Why the spread: where the scores scatter widely for other reasons
    (the perf input as lossy MP4: spread 0.034) a start a little under the median is not a sign
    of a wrong track, and tracking it again made it worse. Tracked backwards from the first frame
    that explains the views as well as the take typically does, the frames before come from the
    other side. 0 when the first frame already does (or no score is known)."""
    s = np.asarray(scores, float)
    known = np.isfinite(s)
    if not known.any():
        return 0
    median = float(np.median(s[known]))
    spread = float(np.median(np.abs(s[known] - median)))
    reached = known & (s >= median - spread)
    return int(np.argmax(reached))


def track_backward(frames: Iterable[tuple[int, Sequence[ViewFeatures]]], rig: Rig, skeleton: Skeleton,
                   last: FrameFit, config: FitConfig, relabel: Callable | None, fps: float) -> dict[int, FrameFit]:
    """Track ``frames`` ((frame, views) pairs, **last frame first**, the first of them the frame
    after ``last``'s in reverse order) backwards from ``last``, the forward pass's fit of the
    take's last frame, with ``skeleton``. Returns frame -> its backward fit (``last`` included)."""
    from .stages import samples_later, without_samples
    from .track import Tracker

    tracker = Tracker(rig, config=config, relabel=relabel, skeleton=skeleton, fps=fps, reverse=True)
    tracker.resume_from(last)
    out: dict[int, FrameFit] = {int(last.frame): last}
    for frame, views in frames:
        with samples_later():  # the searches' bone samples are for the recording, which does not log these
            out[int(frame)] = without_samples(tracker.step(tracker.relabelled(views), frame=int(frame)))
    return out


#: A limb joint (knee, ankle, elbow, hand) moving faster than this (m/s) between two fitted
#: frames is a jump of the fit, not motion: twice a brisk walk's swinging foot (the default
#: sequence's truth peaks at 3.95 m/s; its fit jumps at 12.1 m/s where the tracker puts back legs
#: it had exchanged three frames before).
JUMP_SPEED = 8.0
#: How far back (s) a jump's frames are tracked again from the frame after it.
JUMP_BACK_S = 0.5

_LIMB_JOINTS = np.array([JOINT_INDEX[f"{side}_{j}"] for side in ("left", "right") for j in ("knee", "ankle", "elbow", "hand")])


def limb_speed(a: np.ndarray, b: np.ndarray, fps: float) -> float:
    """The fastest limb joint's speed (m/s) from joints ``a`` to ``b`` (one frame apart at ``fps``)."""
    d = np.linalg.norm(np.asarray(b, float)[_LIMB_JOINTS] - np.asarray(a, float)[_LIMB_JOINTS], axis=1)
    return float(np.nanmax(d)) * float(fps) if np.any(np.isfinite(d)) else 0.0


def jumps(joints: Sequence[np.ndarray], fps: float, first: int = 1) -> list[int]:
    """Indices k (from ``first``) where the take's fit jumps from frame k - 1 to k (:data:`JUMP_SPEED`)."""
    return [k for k in range(max(1, first), len(joints)) if limb_speed(joints[k - 1], joints[k], fps) > JUMP_SPEED]


def splice(forward: Sequence[FrameFit], backward: Sequence[FrameFit], after: np.ndarray, fps: float) -> tuple[int, float]:
    """Where to hand over from the forward pass to the backward one before a jump: ``forward``
    and ``backward`` are the two passes' fits of the frames before the jump (nearest first),
    ``after`` the joints of the frame after it. Taking the backward fits of the nearest m frames
    and the forward fits before them, the fastest limb joint over the spliced frames (m - 1
    transitions inside the backward track, one into it, one out of it into ``after``) is
    ``worst(m)``; returns the m (>= 1) with the lowest, and that speed (m/s)."""
    best = (0, float("inf"))
    for m in range(1, len(backward) + 1):
        chain = [np.asarray(after, float)] + [np.asarray(b.joints, float) for b in backward[:m]]
        if m < len(forward):
            chain.append(np.asarray(forward[m].joints, float))
        worst = max(limb_speed(x, y, fps) for x, y in zip(chain[:-1], chain[1:]))
        if worst < best[1]:
            best = (m, worst)
    return best
