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

from dataclasses import replace
from typing import Callable, Sequence

import numpy as np

from ..cameras import Rig
from ..features.types import ViewFeatures
from ..skeleton import Skeleton
from .stages import FitConfig, _legs_close, fit_frame, predicted_joints_2d, swap_leg_params
from .types import FrameFit


#: the frame rate the temporal prior's tolerances are set for
REFERENCE_FPS = 25.0


def init_window_frames(fps: float) -> int:
    """Frames in :data:`mvpose.fit.init.FACING_WINDOW_S` at ``fps``."""
    from .init import FACING_WINDOW_S

    return int(round(FACING_WINDOW_S * fps))


def at_frame_rate(config: FitConfig, fps: float) -> FitConfig:
    """``config`` with the temporal prior's per-frame tolerances scaled from 25 fps to ``fps``."""
    from dataclasses import replace

    k = REFERENCE_FPS / float(fps)
    if abs(k - 1.0) < 1e-9:
        return config
    o = config.objective
    legs = o.temporal_scale_legs * k if o.temporal_scale_legs else o.temporal_scale_legs
    return replace(config, objective=replace(o, temporal_scale=tuple(float(x) * k for x in o.temporal_scale),
                                             temporal_scale_legs=legs))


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
    fps : the footage's frame rate. The motion model is per frame (the prediction extrapolates
        the last frame-to-frame change), and the temporal prior's tolerances
        (``ObjectiveConfig.temporal_scale``, set for 25 fps) are scaled by 25 / fps, so that they
        allow the same speed in metres and radians per second at any frame rate.
    refine_height : with no ``skeleton`` given, rescale the default skeleton whenever a frame's
        triangulated silhouette top shows the person taller than so far (mid-stride crowns are
        ~4 % low, so the first frame's estimate is usually short). Equivalent to the pipeline's
        ``StandingHeight`` (both keep the maximum; running both is harmless).
    """

    def __init__(self, rig: Rig, config: FitConfig = FitConfig(), relabel: Callable | None = None,
                 skeleton: Skeleton | None = None, refine_height: bool = True, fps: float = 25.0):
        self.rig = rig
        self.fps = float(fps) if fps and np.isfinite(fps) and fps > 0 else 25.0
        self.config = at_frame_rate(config, self.fps)
        self.relabel = relabel
        self.skeleton: Skeleton | None = skeleton
        self.refine_height = bool(refine_height) and skeleton is None
        self.history: list[np.ndarray] = []  # fitted params, most recent last
        self.init = None  # the Initialisation of the first frame
        self._first_joints = None  # the facing-from-motion test (FitConfig.facing_from_motion)
        self._first_frame = 0
        self._facing_decided = False
        self._steps = 0

    # ------------------------------------------------------------------------------------------
    def predicted_params(self) -> np.ndarray | None:
        """Where the next frame's search starts (None before the first frame)."""
        if not self.history:
            return None
        p = self.history[-1]
        v = np.full(p.shape, float(self.config.velocity))
        if self.config.velocity_legs is not None:
            v[6:14] = float(self.config.velocity_legs)
        if np.any(v > 0) and len(self.history) >= 2:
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
        if self.history and self.refine_height:
            self._update_height(views)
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
            if self.relabel is not None and self.config.relabel_swap and _legs_close(ff.params, self.skeleton, self.config):
                ff = self._relabelled_leg_swap(views, ff, start, frame)
        if self.config.facing_from_motion:
            ff = self._check_facing(views, ff, frame)
        self._steps += 1
        every = int(round(self.config.arm_search_every_s * self.fps)) if self.config.arm_search_every_s else 0
        if every and self._steps % every == 0 and len(self.history) > 0:
            # the arms searched again from the wider starts now and then: an arm lost (a hand
            # far from its prediction is matched to nothing) comes back
            from .init import limb_multistart

            ff = limb_multistart(views, self.rig, self.skeleton, ff, self.config, stages=self.config.research_stages,
                                 reference=self.predicted_params(), refit=False)
        self.history.append(ff.params.copy())
        del self.history[:-3]
        return ff

    def _check_facing(self, views, ff: FrameFit, frame: int) -> FrameFit:
        """Front / back from the motion (:func:`mvpose.fit.init.walks_backwards`), decided once
        in the first second: a fit walking backwards is refitted from its reflection."""
        from .init import reflected_params, walks_backwards

        if self._facing_decided:
            return ff
        if self._first_joints is None:
            self._first_joints, self._first_frame = ff.joints.copy(), frame
            return ff
        if frame - self._first_frame > init_window_frames(self.fps):
            self._facing_decided = True
            return ff
        back = walks_backwards(self._first_joints, ff.joints)
        if back is None:
            return ff
        self._facing_decided = True
        if not back:
            return ff
        q = reflected_params(ff.params, self.skeleton)
        if self.relabel is not None:
            views = [self.relabel(v, predicted_joints_2d(q, self.skeleton, self.rig[v.camera])) for v in views]
        alt = fit_frame(views, self.rig, self.skeleton, q, config=self.config, frame=frame)
        if self.config.init_limb_starts:  # the limbs of a reflection need a wider search, as at initialisation
            from .init import limb_multistart

            alt = limb_multistart(views, self.rig, self.skeleton, alt, self.config)
        self.history = [alt.params.copy()]  # the velocity of the old facing means nothing now
        return replace(alt, warnings=alt.warnings + ("front and back exchanged: the fit walked backwards",))

    def _relabelled_leg_swap(self, views, ff: FrameFit, start, frame: int) -> FrameFit:
        """The legs exchanged, the views relabelled with that pose, the legs refitted: kept if
        the two leg stages cost less than the fit's (each against its own labelling)."""
        from dataclasses import replace

        legs = [s for s in ff.stages if s.name in ("left_leg", "right_leg")][-2:]
        if len(legs) < 2:
            return ff
        q = swap_leg_params(ff.params)
        rel = [self.relabel(v, predicted_joints_2d(q, self.skeleton, self.rig[v.camera])) for v in views]
        alt = fit_frame(rel, self.rig, self.skeleton, q, frame=frame, reference=swap_leg_params(start),
                        config=replace(self.config, stages=("left_leg", "right_leg"), swap_legs=False))
        if alt.cost < sum(s.search.cost for s in legs):
            keep = tuple(s for s in ff.stages if s.name not in ("left_leg", "right_leg"))
            secs = dict(ff.seconds)
            secs["leg_swap"] = alt.seconds.get("total", 0.0)
            return replace(ff, params=alt.params, joints=alt.joints, stages=keep + alt.stages, seconds=secs,
                           cost=float(sum(s.search.cost for s in keep) + alt.cost),
                           warnings=ff.warnings + ("legs exchanged (relabelled swap test)",))
        return ff

    def _update_height(self, views) -> None:
        from .init import _CROWN, robust_triangulate

        sk = self.skeleton
        if sk is None or not np.isfinite(sk.height):
            return
        sub = self.rig.select([v.camera for v in views])
        uv = np.full((len(views), 2), np.nan)
        for c, v in enumerate(views):
            p = v.silhouette.keypoints.get("head_top")
            if p is not None:
                uv[c] = p
        X, _ = robust_triangulate(sub, uv, 25.0)
        if np.all(np.isfinite(X)):
            h = float(X[2]) / _CROWN
            if 0.9 < h < 2.5 and h > sk.height * 1.005:
                self.skeleton = Skeleton.default(h)
