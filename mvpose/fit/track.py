"""Frame-to-frame tracking: the state the per-frame fit needs across frames.

:class:`Tracker` holds the skeleton and the last poses. In the first frame it runs the automatic
initialisation (:func:`mvpose.fit.init.initialise`); later frames start from a prediction of the
pose (the previous pose, or a damped constant-velocity extrapolation when
``FitConfig.velocity`` > 0) and the fit may be pulled weakly towards that prediction
(``ObjectiveConfig.temporal``)::

    tracker = Tracker(rig, config=FitConfig.named("robust"), relabel=relabel)
    for frame in frames:
        priors = tracker.priors()                  # camera -> {joint: (2,)} or None (first frame)
        views = [extract_view(img[c], c, prior=priors[c]) for c in cams]
        fit = tracker.step(views, frame=frame_id)  # FrameFit
        skeleton = tracker.skeleton
"""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from ..cameras import Rig
from ..features.types import ViewFeatures
from ..skeleton import Skeleton
from .stages import FitConfig, fit_frame, predicted_joints_2d
from .types import FrameFit


class Tracker:
    """Initialise on the first :meth:`step`, then track.

    Parameters
    ----------
    rig : Rig
    config : FitConfig
    relabel : optional ``relabel(vf, prior) -> ViewFeatures`` (:func:`mvpose.features.relabel`),
        used in the first frame to relabel the views with each initial hypothesis and with the
        chosen initial pose.
    skeleton : fixed bone lengths (default: estimated at initialisation).
    """

    def __init__(self, rig: Rig, config: FitConfig = FitConfig(), relabel: Callable | None = None,
                 skeleton: Skeleton | None = None):
        self.rig = rig
        self.config = config
        self.relabel = relabel
        self.skeleton: Skeleton | None = skeleton
        self.history: list[np.ndarray] = []  # fitted params, most recent last
        self.init = None  # the Initialisation of the first frame

    # ------------------------------------------------------------------------------------------
    def predicted_params(self) -> np.ndarray | None:
        """Where the next frame's search starts (None before the first frame)."""
        if not self.history:
            return None
        p = self.history[-1]
        v = float(self.config.velocity)
        if v > 0 and len(self.history) >= 2:
            p = p + v * (self.history[-1] - self.history[-2])
        return p.copy()

    def priors(self) -> dict[str, dict | None]:
        """camera name -> predicted 2D joints of the next frame (the features' labelling prior),
        None for every camera before the first frame."""
        p = self.predicted_params()
        if p is None:
            return {c.name: None for c in self.rig}
        return {c.name: predicted_joints_2d(p, self.skeleton, c) for c in self.rig}

    def step(self, views: Sequence[ViewFeatures], frame: int = 0) -> FrameFit:
        """Fit one frame (initialising first if this is the first frame)."""
        views = list(views)
        if not self.history:
            from .init import initialise

            init = initialise(views, self.rig, config=self.config, relabel=self.relabel, skeleton=self.skeleton)
            self.init = init
            self.skeleton = init.skeleton
            start = init.params
            if self.relabel is not None:
                views = [self.relabel(v, predicted_joints_2d(start, self.skeleton, self.rig[v.camera])) for v in views]
            ff = fit_frame(views, self.rig, self.skeleton, start, config=self.config, frame=frame)
        else:
            start = self.predicted_params()
            ff = fit_frame(views, self.rig, self.skeleton, start, config=self.config, frame=frame,
                           reference=start)
        self.history.append(ff.params.copy())
        del self.history[:-3]
        return ff
