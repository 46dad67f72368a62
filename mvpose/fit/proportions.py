"""The subject's height from the fit's own objective (``TrackConfig.height_profile``).

The skeleton is the default proportions at a height (:meth:`mvpose.skeleton.Skeleton.default`).
The crown says the height only when the person stands straight: mid-stride, or with a knee
bent, the silhouette's top is lower, so the first frame's crown above the floor
(:func:`mvpose.fit.init.estimate_height`) is short (the default sequence: 1.574 m for a
1.643 m subject), and the tracker grows the skeleton only when a later crown stands taller
(1.635 m by the end of the default sequence). The height profile asks the views instead: for a
few candidate heights around the crown's (:data:`HEIGHT_GRID`), the sample frames are refitted
from their fitted pose (the pelvis's height scaled with the body), their final costs summed,
and the height is the vertex of the parabola through the best candidate and its neighbours
(:func:`height_profile`). On the default sequence: 1.625 m from its first frame, 1.644 m from
five frames of its first second.

The tracker (:class:`mvpose.fit.track.Tracker`) profiles the first frame once it is fitted and
takes the profile's height when it is taller than the crown's by more than
:data:`HEIGHT_MARGIN` (the crown is a lower bound), then fits the frame again; later frames
still grow it when a taller crown shows. Not done later in the take: a skeleton changed in
mid-track moved the default sequence's track off (42 mm against 29 with a profile at 1 s).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..cameras import Rig
from ..features.types import ViewFeatures
from ..skeleton import PARAM_INDEX, Skeleton
from .config import FitConfig

__all__ = ["HEIGHT_GRID", "HEIGHT_MARGIN", "HEIGHT_RANGE", "HeightProfile", "height_profile",
           "rescaled"]

#: The candidate heights, as factors on the current height: the first frame's profile, and the
#: window's (around the first frame's answer).
HEIGHT_GRID = (0.92, 0.96, 1.0, 1.04, 1.08)
#: The profile replaces the crown's height only when it is taller by more than this fraction:
#: the crown is a lower bound (any pose but upright standing lowers it), and one frame's profile
#: repeats to about 1.5 % (the default sequence: 1.625 m from its first frame, 1.644 m from five).
HEIGHT_MARGIN = 0.02
#: Heights (m) a profile may give.
HEIGHT_RANGE = (0.9, 2.5)

_TZ = PARAM_INDEX["torso.tz"]


@dataclass(frozen=True)
class HeightProfile:
    """The profile's answer: ``height`` (m), the candidate ``heights`` and the summed ``costs``
    of the sample frames refitted with each."""

    height: float
    heights: tuple[float, ...]
    costs: tuple[float, ...]


def rescaled(params: np.ndarray, height_from: float, height_to: float) -> np.ndarray:
    """A pose of a skeleton ``height_from`` tall for one ``height_to`` tall: the same angles, the
    pelvis's height scaled with the body (the feet stay on the same floor)."""
    q = np.asarray(params, float).copy()
    q[_TZ] *= height_to / height_from
    return q


def height_profile(samples: Sequence[tuple[Sequence[ViewFeatures], np.ndarray]], rig: Rig, height: float,
                   config: FitConfig, grid: Sequence[float] = HEIGHT_GRID) -> HeightProfile:
    """The height whose default skeleton explains ``samples`` ((views, fitted pose) pairs, the
    poses fitted with a skeleton ``height`` tall) best (module docstring)."""
    from .objective import prepare_frame
    from .stages import fit_frame, predicted_joints_2d

    base = Skeleton.default(height)
    prepared = []
    for views, params in samples:
        pose_2d = ({v.camera: predicted_joints_2d(params, base, rig[v.camera]) for v in views}
                   if config.objective.resplit else None)
        prepared.append(prepare_frame(views, rig, config.objective, pose_2d=pose_2d))
    heights = np.array([height * float(k) for k in grid])
    costs = np.zeros(len(heights))
    for i, h in enumerate(heights):
        sk = Skeleton.default(h)
        for (views, params), pr in zip(samples, prepared):
            costs[i] += fit_frame(views, rig, sk, rescaled(params, height, h), config=config, prepared=pr,
                                  want_samples=False).cost
    best = int(np.argmin(costs))
    h = float(heights[best])
    if 0 < best < len(heights) - 1:
        a, b, _ = np.polyfit(heights[best - 1:best + 2], costs[best - 1:best + 2], 2)
        if a > 0:
            h = float(np.clip(-b / (2 * a), heights[best - 1], heights[best + 1]))
    h = float(np.clip(h, *HEIGHT_RANGE))
    return HeightProfile(h, tuple(float(x) for x in heights), tuple(float(c) for c in costs))
