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
from ..skeleton import Skeleton, forward_kinematics
from .config import FitConfig
from .poses import params_from_joints
from .types import FrameFit

__all__ = ["AGREE_M", "FusedFrame", "fuse", "track_backward", "SOURCES"]

#: Two fits of a frame agree when every joint of one is within this distance (m) of the other's:
#: a limb exchanged or lost in one pass puts its end joints 0.3 m and more apart, while fits
#: that only differ within the objective's valley are a few centimetres apart.
AGREE_M = 0.25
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


def _score(fit: FrameFit) -> float:
    q = fit.quality
    for name in ("score", "mean"):
        v = getattr(q, name, float("nan")) if q is not None else float("nan")
        if np.isfinite(v):
            return float(v)
    return float("-inf")


def fuse(forward: FrameFit, backward: FrameFit, skeleton: Skeleton, agree_m: float = AGREE_M) -> FusedFrame:
    """The fused pose of one frame from its forward and backward fits (module docstring)."""
    a, b = np.asarray(forward.joints, float), np.asarray(backward.joints, float)
    d = np.linalg.norm(a - b, axis=1)
    worst = float(np.nanmax(d)) if np.any(np.isfinite(d)) else float("inf")
    if worst <= agree_m:
        start = 0.5 * (np.asarray(forward.params, float) + np.asarray(backward.params, float))
        params = params_from_joints(0.5 * (a + b), skeleton, start=start)
        return FusedFrame(forward.frame, params, forward_kinematics(params, skeleton), "fused", worst)
    kept, source = (backward, "backward") if _score(backward) > _score(forward) else (forward, "forward")
    return FusedFrame(forward.frame, np.asarray(kept.params, float).copy(), np.asarray(kept.joints, float).copy(),
                      source, worst)


def track_backward(frames: Iterable[tuple[int, Sequence[ViewFeatures]]], rig: Rig, skeleton: Skeleton,
                   last: FrameFit, config: FitConfig, relabel: Callable | None, fps: float) -> dict[int, FrameFit]:
    """Track ``frames`` ((frame, views) pairs, **last frame first**, the first of them the frame
    after ``last``'s in reverse order) backwards from ``last``, the forward pass's fit of the
    take's last frame, with ``skeleton``. Returns frame -> its backward fit (``last`` included)."""
    from .track import Tracker

    tracker = Tracker(rig, config=config, relabel=relabel, skeleton=skeleton, fps=fps, reverse=True)
    tracker.resume_from(last)
    out: dict[int, FrameFit] = {int(last.frame): last}
    for frame, views in frames:
        out[int(frame)] = tracker.step(tracker.relabelled(views), frame=int(frame))
    return out
