"""Frame-to-frame tracking: the state the per-frame fit needs across frames.

:class:`Tracker` holds the skeleton and the last poses. In the first frame it runs the automatic
initialisation (:func:`mvpose.fit.init.initialise`) and chooses among the first frame's
candidates; later frames go predict -> fit -> check -> recover (:meth:`Tracker.step`): a start
predicted from the last poses (``TrackConfig.velocity``), the frame fitted from it (pulled
weakly towards it: ``ObjectiveConfig.temporal``), its self-check (:mod:`mvpose.fit.quality`),
and, when that drops, the frame refitted from the recovery :class:`Candidate` s and the best
explained kept by one rule (:meth:`Tracker._choose`)::

    tracker = Tracker(rig, config=FitConfig.named("robust"), relabel=relabel)
    for frame in frames:
        priors = tracker.priors()                  # camera -> {joint: (2,)} or None (first frame)
        views = [extract_view(img[c], c, prior=priors[c]) for c in cams]
        fit = tracker.step(views, frame=frame_id)  # FrameFit
        skeleton = tracker.skeleton
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, replace
from typing import Callable, Sequence

import numpy as np

from ..cameras import Rig
from ..features.silhouette import body_keypoints
from ..features.types import ViewFeatures
from ..skeleton import JOINT_INDEX, Skeleton, forward_kinematics
from . import init as initialisation
from .init import limb_multistart, robust_triangulate
from .poses import (ARMS, CROWN, FACING_COS, FACING_WINDOW_S, LEGS, LIMB_STAGES, POSE_HYPOTHESES, facing,
                    limb_params, other_side,
                    pose_hypothesis, reflected_params, swap_arm_params, swap_leg_params, travel_direction,
                    turned_params, walks_backwards, yaw_of)
from .config import FitConfig
from .proportions import FLOOR_MARGIN, HEIGHT_MARGIN, floor_height, height_profile, rescaled
from .quality import FitQuality, fit_quality
from .stages import fit_frame, predicted_joints_2d
from .types import FrameFit

__all__ = ["Tracker", "Candidate", "recovery_candidates", "first_frame_candidates", "at_frame_rate",
           "init_window_frames", "REFERENCE_FPS", "REINIT_DROP", "REINIT_JUMP", "REINIT_SWAP_MARGIN",
           "LIMB_SEARCH_RATIO", "LIMB_SEARCH_GAP_S",
           # the pose operations of mvpose.fit.poses the tracker uses, under their old home
           "POSE_HYPOTHESES", "pose_hypothesis", "swap_arm_params", "swap_leg_params", "turned_params"]

#: the leg parameters (the prediction's ``velocity_legs``)
_LEG_PARAMS = limb_params(LEGS)
#: The self-check says a track may be lost when its mean IoU falls more than REINIT_DROP below
#: the upper quartile of the recent frames', or a stage's cost per sample rises above
#: REINIT_JUMP times its recent median.
REINIT_DROP = 0.06
REINIT_JUMP = 2.5
#: A candidate that exchanges limbs (which silhouettes hardly tell apart) replaces the fit only
#: with an IoU higher by this, or higher by ``TrackConfig.reinit_margin`` at a lower fit cost.
REINIT_SWAP_MARGIN = 0.04
#: A limb looks lost when its cost per sample is over LIMB_SEARCH_RATIO times the other side's;
#: it is searched again at most every LIMB_SEARCH_GAP_S seconds. The same gap follows a
#: multi-start that kept the tracked fit, for a stage's cost jump (not for a drop of the IoU): the
#: jump is measured against the recent frames', which a crossing of the legs keeps high for some
#: frames, and a multi-start on the next frame would search what the last one searched, in vain,
#: on nearly the same images. After a multi-start that changed the fit the track is in flux, and
#: the next jump is searched (a restart from the keypoints is often followed by the legs exchanged).
LIMB_SEARCH_RATIO = 1.6
LIMB_SEARCH_GAP_S = 0.2

#: the frame rate the temporal prior's tolerances are set for
REFERENCE_FPS = 25.0


def init_window_frames(fps: float) -> int:
    """Frames in :data:`mvpose.fit.poses.FACING_WINDOW_S` at ``fps``."""
    return int(round(FACING_WINDOW_S * fps))


def at_frame_rate(config: FitConfig, fps: float) -> FitConfig:
    """``config`` with the temporal prior's per-frame tolerances scaled from 25 fps to ``fps``."""

    k = REFERENCE_FPS / float(fps)
    if abs(k - 1.0) < 1e-9:
        return config
    return config.updated(objective={"temporal_scale": tuple(float(x) * k for x in config.objective.temporal_scale)})


@dataclass(frozen=True, eq=False)
class Candidate:
    """A start the tracker may fit a frame from, to recover or to choose among in the first frame.

    label: its name (in :attr:`Tracker.tried`, :attr:`Tracker.restarts` and the warnings);
    start: the pose (29,) its search starts from; reference: the temporal prior's pose (None:
    no prior); stages: the stages refitted on the current fit (None: the whole frame);
    exchanges: the limb stages it exchanges left for right (such a candidate needs more to be
    kept: :meth:`Tracker._choose`); relabel: fit it on the views relabelled for its start;
    free_facing: it may face the other way without :meth:`Tracker._turn_allowed`; fit: an
    already fitted frame (the fresh initialisation), not fitted again.
    """

    label: str
    start: np.ndarray
    reference: np.ndarray | None = None
    stages: tuple[str, ...] | None = None
    exchanges: tuple[str, ...] = ()
    relabel: bool = True
    free_facing: bool = False
    fit: FrameFit | None = None


def _leg_length(sk: Skeleton) -> float:
    """The standing pelvis's height above the ankles: the hip's drop and the longer leg."""
    return sk.hip_drop + max(sk.lengths["left_thigh"] + sk.lengths["left_shin"],
                             sk.lengths["right_thigh"] + sk.lengths["right_shin"])


def recovery_candidates(fit_params, previous, prediction) -> list[Candidate]:
    """The starts a lost (or rechecked) track is refitted from: the previous pose (no velocity),
    the fit with the legs or the arms exchanged (only those limbs refitted, the rest of the body
    as tracked; their temporal prior the prediction exchanged alike, so that their fit cost
    compares with the tracked fit's on equal terms), and turned round (fitted even where a turn
    could not be kept: its fit may swing back by up to 90 degrees)."""
    return [Candidate("previous", previous, reference=previous),
            Candidate("legs_exchanged", swap_leg_params(fit_params), reference=swap_leg_params(prediction),
                      stages=LEGS, exchanges=LEGS),
            Candidate("arms_exchanged", swap_arm_params(fit_params), reference=swap_arm_params(prediction),
                      stages=ARMS, exchanges=ARMS),
            Candidate("turned", turned_params(fit_params))]


def first_frame_candidates(init_params, skeleton: Skeleton):
    """The first frame's candidates: the initialisation reflected (front and back exchanged:
    :func:`mvpose.fit.poses.reflected_params`; it may face the other way, as nothing is known
    of the walking yet), and a function of the pose kept so far giving the pose hypotheses
    (:data:`mvpose.fit.poses.POSE_HYPOTHESES`, set on that pose's torso and head)."""
    reflected = Candidate("initialisation reflected", reflected_params(init_params, skeleton), free_facing=True)

    def hypotheses(params) -> list[Candidate]:
        return [Candidate(name, pose_hypothesis(params, name)) for name in POSE_HYPOTHESES]

    return reflected, hypotheses


#: ``TrackConfig.crown_growth``: the skeleton rescaled to the views' crown. Over the last
#: CROWN_WINDOW_S seconds, the median ratio of the triangulated crown's height above the floor
#: to the fitted pose's crown (its head joint): a skeleton too short cannot reach the crown in
#: any pose (the ratio over 1), one too tall bends under it (under 1). When the median is more
#: than CROWN_RATIO_MARGIN off 1, :attr:`Tracker.crown_height` is the height times it, never
#: below the tallest crown seen (the crown is a lower bound), and the take is tracked again from
#: its first frame at it (:func:`mvpose.pipeline.frames`: rescaling in mid-track moved the
#: default sequence's track off). On the suite's base case (not the cases it reports):
#: the ratio 1.027 at 1.57 m, 1.004 at the rendered 1.643, 0.995 at 1.70 -- both ways, so that
#: noise does not ratchet the height up, as a growth-only rule did (the default sequence to
#: 1.71 m). Frames with a hand above 80 % of the head's height are left out (the silhouette's
#: top may be the hand).
CROWN_WINDOW_S = 0.4
CROWN_RATIO_MARGIN = 0.01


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
    reverse : the frames come last first (the backward pass): the walking direction, which
        tells front from back, is read the other way round.
    person_masks : the silhouettes are given person masks (a segmentation's), whose top is not
        trusted to grow the skeleton by (``TrackConfig.crown_growth``).
    lengths : bones whose lengths are known (a static trial's,
        :func:`mvpose.fit.proportions.limb_lengths`): kept whatever the height (the crown's, or
        ``skeleton``'s) does to the others; no height profile then.
    refine_height : with no ``skeleton`` given, rescale the default skeleton whenever a frame's
        triangulated silhouette top shows the person taller than so far (mid-stride crowns are
        low, so the first frame's estimate is usually short; the crown's height in the fitted pose
        is not used instead: a skeleton too tall fits bent, which makes it taller).
    """

    def __init__(self, rig: Rig, config: FitConfig = FitConfig(), relabel: Callable | None = None,
                 skeleton: Skeleton | None = None, refine_height: bool = True, fps: float = 25.0,
                 reverse: bool = False, lengths: dict[str, float] | None = None, person_masks: bool = False):
        self.rig = rig
        self.lengths = dict(lengths) if lengths else None
        self.reverse = bool(reverse)
        self.fps = float(fps) if fps and np.isfinite(fps) and fps > 0 else 25.0
        self.config = at_frame_rate(config, self.fps)
        self.relabel = relabel
        self.skeleton: Skeleton | None = skeleton.with_lengths(self.lengths) if skeleton is not None else None
        self.refine_height = bool(refine_height) and skeleton is None
        self.history: list[np.ndarray] = []  # fitted params, most recent last
        self.init = None  # the Initialisation of the first frame
        self._first_joints = None  # the facing-from-motion test (TrackConfig.facing_from_motion)
        self._first_frame = 0
        self._facing_decided = False
        self._steps = 0
        #: the tracked steps (1 = the frame after the first) refitted from the multi-start's starts whatever the
        #: self-check says (TrackConfig.recheck_s)
        self._recheck_steps = {max(1, int(round(t * self.fps))) for t in self.config.track.recheck_s}
        self.recent: deque[FitQuality] = deque(maxlen=max(3, int(config.track.reinit_window)))  # the self-checks
        self.restarts: list[tuple[int, str]] = []  # (frame, start kept) of every multi-start
        self.tried: list[tuple[int, str, float, float]] = []  # (frame, start, mean IoU, cost) of every start tried
        self._searched: dict[str, int] = {}  # limb stage -> the step it was last searched again
        self._restart_step = 0  # the step of the last multi-start
        self._search_gap = max(1, int(round(LIMB_SEARCH_GAP_S * self.fps)))  # LIMB_SEARCH_GAP_S in steps
        self._pelvis: deque[np.ndarray] = deque(maxlen=init_window_frames(self.fps) + 1)  # recent pelvis positions
        #: the height from the objective (TrackConfig.height_profile): the profiles made, (frame,
        #: HeightProfile), and the CPU seconds they took
        self.profiles_height = bool(self.config.track.height_profile) and self.refine_height and not self.lengths
        self.height_profiles: list = []
        self.height_seconds = 0.0
        #: the floor's height (m): the world's z = 0 until the first frame's soles show it elsewhere
        #: (TrackConfig.floor; then the crown's height is measured from it), and that estimate
        #: (:class:`mvpose.fit.proportions.FloorEstimate`, None if not made)
        self.floor = 0.0
        self.floor_estimate = None
        self.floor_measured = False  # the floor taken from the estimate (and the height measured from it)
        #: the height from the crown (TrackConfig.crown_growth): this frame's triangulated crown
        #: (z, m) and the first frames' ratios of the two heights above the floor
        self.grows_to_crown = bool(self.config.track.crown_growth) and self.refine_height and not person_masks
        self._crown_z = float("nan")
        self._crown_height = 0.0  # the tallest crown's height so far (a lower bound of the height)
        self._crown_decided = False
        self.crown_height: float | None = None  # the height read from the crown, to track the take at again
        self.crown_ratio: float | None = None  # the window's median ratio, once read
        self._crown_ratios: deque[float] = deque(maxlen=max(3, int(round(CROWN_WINDOW_S * self.fps))))

    def resume_from(self, fit: FrameFit) -> None:
        """Track on from a frame fitted by another tracker (the backward pass starts from the
        forward pass's last frame, :mod:`mvpose.fit.backward`): its pose starts the next frame,
        its self-check is the recent quality, front / back counts as decided, and the first
        frames' rechecks (``TrackConfig.recheck_s``) are not run again."""
        self.history = [np.asarray(fit.params, float).copy()]
        if fit.quality is not None:
            self.recent.append(fit.quality)
        self._pelvis.append(np.asarray(fit.joints, float)[JOINT_INDEX["pelvis"]].copy())
        self._facing_decided = True
        self._steps = max(self._recheck_steps, default=0)

    # ------------------------------------------------------------------------------------------
    def predicted_params(self) -> np.ndarray | None:
        """Where the next frame's search starts (None before the first frame)."""
        if not self.history:
            return None
        p = self.history[-1]
        track = self.config.track
        v = np.full(p.shape, float(track.velocity))
        if track.velocity_legs is not None:
            v[_LEG_PARAMS] = float(track.velocity_legs)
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

    def relabelled(self, views: Sequence[ViewFeatures]) -> list[ViewFeatures]:
        """``views`` relabelled (``relabel``) with the next frame's :meth:`priors` (left / right
        named from the predicted pose); as they are before the first frame or without ``relabel``."""
        priors = self.priors()
        if self.relabel is None or all(p is None for p in priors.values()):
            return list(views)
        return [self.relabel(v, priors[v.camera]) for v in views]

    def step(self, views: Sequence[ViewFeatures], frame: int = 0) -> FrameFit:
        """Fit one frame: predict -> fit -> check -> recover (the first frame: initialise and
        choose among the first frame's candidates). The result carries its self-check
        (``FrameFit.quality``)."""
        views = list(views)
        if not self.history:
            ff, q = self._initialise(views, frame)
            if self.config.track.floor and self.refine_height:
                ff, q = self._floor_first_frame(views, ff, q, frame)
            if self.profiles_height and not self.floor_measured:
                ff, q = self._profile_first_frame(views, ff, q, frame)
        else:
            if self.refine_height:
                self._update_height(views)
            start = self.predicted_params()                                  # predict
            ff = fit_frame(views, self.rig, self.skeleton, start, config=self.config, frame=frame,
                           reference=start, tracked=True)                    # fit
            self._steps += 1
            q = self._quality(views, ff, frame)                              # check
            ff, q = self._recover(views, ff, q, start, frame)                # recover
            if self.crown_pending:
                self._read_crown(ff)
        if self.config.track.facing_from_motion:
            flipped = self._check_facing(views, ff, frame)
            if flipped is not ff:
                ff, q = flipped, self._quality(views, flipped, frame)
        ff = replace(ff, quality=q)
        self.recent.append(q)
        self._pelvis.append(np.asarray(ff.joints, float)[JOINT_INDEX["pelvis"]].copy())
        self.history.append(ff.params.copy())
        del self.history[:-3]
        return ff

    # -- the height from the objective (mvpose.fit.proportions) ---------------------------------
    def _set_height(self, height: float) -> None:
        """Change the skeleton to the default at ``height`` (the given :attr:`lengths` kept);
        the history's pelvis height scaled with the legs."""
        old = self.skeleton
        self.skeleton = Skeleton.default(height).with_lengths(self.lengths)
        legs = height / old.height if not self.lengths else _leg_length(self.skeleton) / _leg_length(old)
        self.history = [rescaled(p, 1.0, legs, self.floor) for p in self.history]

    def _floor_first_frame(self, views, ff: FrameFit, q, frame: int):
        """The floor under the first frame's fit (:func:`mvpose.fit.proportions.floor_height`);
        when the views agree on it and it is more than :data:`FLOOR_MARGIN` off the world's
        z = 0, the floor is taken from it, the crown's height measured from it and the frame
        fitted again (the rescaled fit and a new initialisation, the lower cost kept; the
        first-frame records, :attr:`tried` and :attr:`restarts`, then hold both). The height is then
        the crown's above the measured floor, and no height profile is made (its costs keep
        falling with the height on a raised floor: the body model has no feet, and a taller
        skeleton reaches the soles; docs/benchmarks.md, "The floor")."""
        t0 = time.thread_time()
        est = floor_height(views, self.rig, ff.joints, self.skeleton.height)
        self.floor_estimate = est
        if est is not None and est.found and abs(est.z - self.floor) > FLOOR_MARGIN:
            crown = self.skeleton.height * CROWN + self.floor  # the crown's z the height was read from
            old = self.skeleton.height
            self.floor, self.floor_measured = est.z, True
            height = float(np.clip((crown - self.floor) / CROWN, 0.9, 2.5))
            self._set_height(height)
            # the frame's fit on the new skeleton from two starts, the lower cost kept: the
            # first fit rescaled, and a new initialisation (its choice among the facings and
            # poses is a close call on a real first frame, and the skeleton changes it)
            rescaled_fit = fit_frame(views, self.rig, self.skeleton, rescaled(ff.params, old, height, self.floor),
                                     config=self.config, frame=frame)
            first_init = self.init
            ff, q = self._initialise(views, frame)
            if rescaled_fit.cost < ff.cost:
                ff, q, self.init = rescaled_fit, self._quality(views, rescaled_fit, frame), first_init
        self.height_seconds += time.thread_time() - t0
        return ff, q

    def _profile_first_frame(self, views, ff: FrameFit, q, frame: int):
        """The first frame's height profile (:func:`mvpose.fit.proportions.height_profile`) on
        its fit; when it says the person is taller than the crown did by more than
        :data:`HEIGHT_MARGIN`, the skeleton is the profile's and the frame is fitted again."""
        t0 = time.thread_time()
        crown = self.skeleton.height  # the initialisation's, from the crown
        prof = height_profile([(views, ff.params)], self.rig, crown, self.config, floor=self.floor)
        self.height_profiles.append((frame, prof))
        if prof.height > crown * (1.0 + HEIGHT_MARGIN):
            start = rescaled(ff.params, crown, prof.height, self.floor)
            self._set_height(prof.height)
            ff = fit_frame(views, self.rig, self.skeleton, start, config=self.config, frame=frame)
            q = self._quality(views, ff, frame)
        self.height_seconds += time.thread_time() - t0
        return ff, q

    def _initialise(self, views, frame: int):
        """The first frame initialised (:func:`mvpose.fit.init.initialise`) and fitted; with
        ``InitConfig.poses`` also fitted from :func:`first_frame_candidates` (the initialisation
        reflected, then the pose hypotheses), each kept by the rule of :meth:`_choose`. The
        initialisation's front / back is a guess when the face does not tell (or tells wrong).
        Returns (FrameFit, FitQuality) and sets :attr:`init`."""
        init = initialisation.initialise(views, self.rig, config=self.config, relabel=self.relabel,
                                         skeleton=self.skeleton, lengths=self.lengths, floor_z=self.floor)
        self.skeleton = init.skeleton
        current = self._fit_candidate(views, Candidate("initialisation", init.params), frame, None)
        self.tried.append((frame, current[2], current[1].mean, current[0].cost))
        if self.config.init.poses:
            reflected, hypotheses = first_frame_candidates(init.params, self.skeleton)
            best = self._choose(views, [reflected], frame, current, note_current=False)
            if best is not current:
                init = replace(init, params=best[0].params.copy(), joints=best[0].joints.copy(),
                               info={**init.info, "reflected": True})
            current = (best[0], best[1], "initialisation")
            best = self._choose(views, hypotheses(init.params), frame, current)
            if best[2] != "initialisation":
                init = replace(init, params=best[0].params.copy(), joints=best[0].joints.copy(),
                               info={**init.info, "pose_hypothesis": best[2]})
            self.restarts.append((frame, best[2]))
            current = best
        self.init = init
        return current[0], current[1]

    def _recover(self, views, ff: FrameFit, q: FitQuality, start, frame: int):
        """The tracked fit ``ff`` (self-check ``q``) after the recovery policies: the limbs that
        look lost searched again (:meth:`_limbs_to_search`), and with ``TrackConfig.reinit``, when
        the self-check drops or at a step of ``recheck_s``, the frame refitted from the
        :func:`recovery_candidates` (:meth:`_multi_start`). Returns (fit, quality)."""
        search = self._limbs_to_search(ff, q)
        if search:
            # the limbs searched again from the initialisation's starts: a lost arm (a hand
            # far from its prediction is matched to nothing) comes back
            for name in search:
                self._searched[name] = self._steps
            found = limb_multistart(views, self.rig, self.skeleton, ff, self.config, stages=search,
                                    reference=start, refit=False)
            if found is not ff:
                ff, q = found, self._quality(views, found, frame)
        track = self.config.track
        cause = self._lost(q) if track.reinit else None
        if (cause == "jump" and self.restarts and self.restarts[-1][1] == "prediction"
                and self._steps - self._restart_step < self._search_gap):
            cause = None  # a multi-start a moment ago searched this and found nothing better
        lost = cause is not None
        if not (lost or (track.reinit and self._steps in self._recheck_steps)):
            return ff, q
        if lost and self.config.objective.plant:
            # the hands were held where a doubtful prediction put them: the prediction refitted
            # without that hold (not ``tracked``) replaces the fit if it explains the views better
            unheld = Candidate("prediction", start, reference=start, relabel=False, free_facing=True)
            ff, q, _ = self._choose(views, [unheld], frame, (ff, q, "prediction"), note_current=False, note=False)
        ff, q, label = self._multi_start(views, ff, q, frame)
        self.restarts.append((frame, label))
        self._restart_step = self._steps
        if label != "prediction":
            why = "self-check dropped" if lost else f"recheck at step {self._steps}"
            ff = replace(ff, warnings=ff.warnings + (f"{why}: refitted, kept the start {label!r}",))
            self.history = []  # no velocity carried over from the lost track
        return ff, q

    def _check_facing(self, views, ff: FrameFit, frame: int) -> FrameFit:
        """Front / back from the motion (:func:`mvpose.fit.init.walks_backwards`), decided once
        in the first second: a fit walking backwards is refitted from its reflection."""
        if self._facing_decided:
            return ff
        if self._first_joints is None:
            self._first_joints, self._first_frame = ff.joints.copy(), frame
            return ff
        if frame - self._first_frame > init_window_frames(self.fps):
            self._facing_decided = True
            return ff
        back = (walks_backwards(ff.joints, self._first_joints) if self.reverse
                else walks_backwards(self._first_joints, ff.joints))
        if back is None:
            return ff
        self._facing_decided = True
        if not back:
            return ff
        q = reflected_params(ff.params, self.skeleton)
        if self.relabel is not None:
            views = [self.relabel(v, predicted_joints_2d(q, self.skeleton, self.rig[v.camera])) for v in views]
        alt = fit_frame(views, self.rig, self.skeleton, q, config=self.config, frame=frame)
        if self.config.init.limb_starts:  # the limbs of a reflection need a wider search, as at initialisation
            alt = limb_multistart(views, self.rig, self.skeleton, alt, self.config)
        self.history = [alt.params.copy()]  # the velocity of the old facing means nothing now
        return replace(alt, warnings=alt.warnings + ("front and back exchanged: the fit walked backwards",))
    # ------------------------------------------------------------------------------------------
    def _quality(self, views, ff: FrameFit, frame: int) -> FitQuality:
        return fit_quality(views, self.rig, self.skeleton, ff.params, stages=ff.stages,
                           n_samples=self.config.objective.n_samples, frame=frame)

    def _lost(self, q: FitQuality) -> str | None:
        """Whether the self-check says the track may be lost, and why: ``"drop"``, the mean IoU
        far below the upper quartile of the recent frames', or ``"jump"``, a stage's cost per
        sample jumped (:data:`REINIT_DROP`, :data:`REINIT_JUMP`); None if it does not."""
        vals = [r.mean for r in self.recent if np.isfinite(r.mean)]
        if not vals or not np.isfinite(q.mean):
            return None
        base = float(np.percentile(vals, 75))
        if q.mean < base - REINIT_DROP:
            return "drop"
        for name, v in q.cost_per_sample.items():
            prev = [r.cost_per_sample[name] for r in self.recent if name in r.cost_per_sample]
            if prev and v > REINIT_JUMP * max(float(np.median(prev)), 0.5):
                return "jump"
        return None

    def _multi_start(self, views, ff: FrameFit, q: FitQuality, frame: int):
        """Refit the frame from the :func:`recovery_candidates` and keep the best explained
        (:meth:`_choose`), and -- only if none of these explains the views again (:meth:`_lost`
        still says so) -- a fresh initialisation from the keypoints at the current facing (and
        its opposite when a turn would be kept), by the same rule. Returns (fit, quality, label)."""
        current = (ff, q, "prediction")
        best = self._choose(views, recovery_candidates(ff.params, self.history[-1], self.predicted_params()),
                            frame, current)
        if not self._lost(best[1]):
            return best
        may_turn = self._turn_allowed(replace(ff, joints=forward_kinematics(turned_params(ff.params), self.skeleton)), ff)
        try:
            yaw = yaw_of(ff.params)
            init = initialisation.initialise(views, self.rig, config=self.config.updated(init={"face": False}),
                                             relabel=self.relabel, skeleton=self.skeleton,
                                             yaws=[yaw, yaw + np.pi] if may_turn else [yaw])
        except ValueError:  # the keypoints do not triangulate: no fresh start
            return best
        fresh = Candidate("keypoints", init.params, relabel=False, fit=replace(init.info["fit"], frame=frame))
        return self._choose(views, [fresh], frame, best, facing_of=ff, note_current=False)

    def _limbs_to_search(self, ff: FrameFit, q: FitQuality) -> tuple[str, ...]:
        """The limb stages to search again from :data:`mvpose.fit.poses.LIMB_STARTS` in this
        frame: all of them every ``TrackConfig.arm_search_every_s`` seconds, and, with
        ``limb_search_on_loss``, a limb that looks lost -- its stage found it in no view, or its
        cost per sample is over :data:`LIMB_SEARCH_RATIO` times the other side's -- unless it was
        searched less than :data:`LIMB_SEARCH_GAP_S` seconds ago."""
        cfg = self.config.track
        every = int(round(cfg.arm_search_every_s * self.fps)) if cfg.arm_search_every_s else 0
        if every and self._steps % every == 0:
            return LIMB_STAGES
        if not cfg.limb_search_on_loss:
            return ()
        gap = self._search_gap
        used = {st.name: bool(st.views_used) for st in ff.stages}
        cps = q.cost_per_sample
        out = []
        for name in LIMB_STAGES:
            if name not in used or self._steps - self._searched.get(name, -gap) < gap:
                continue
            other = other_side(name)
            lost = not used[name]
            if not lost and name in cps and other in cps and np.isfinite(cps[name]) and np.isfinite(cps[other]):
                lost = cps[name] > LIMB_SEARCH_RATIO * max(cps[other], 1e-9)
            if lost:
                out.append(name)
        return tuple(out)

    def walking_direction(self) -> np.ndarray | None:
        """The horizontal direction (unit (2,)) the pelvis moved in over the last
        :data:`mvpose.fit.init.FACING_WINDOW_S` of tracked frames, or None while it moved less
        than :data:`mvpose.fit.init.FACING_MIN_TRAVEL` (standing, or just started)."""
        if len(self._pelvis) < 2:
            return None
        first, last = (self._pelvis[-1], self._pelvis[0]) if self.reverse else (self._pelvis[0], self._pelvis[-1])
        return travel_direction(first, last)

    def _turn_allowed(self, fit: FrameFit, current: FrameFit) -> bool:
        """Whether a start's ``fit`` may replace ``current`` when it faces the other way (more
        than 90 degrees) from the last tracked frame (``current`` itself in the first frame):
        silhouettes hardly tell front from back, and nobody turns round between two frames, so
        only when the walking so far says ``fit`` faces forwards (:func:`mvpose.fit.init.facing`
        within 60 degrees of :meth:`walking_direction`) and the last frame did not. Starts that
        keep the facing are always allowed."""
        ref = forward_kinematics(self.history[-1], self.skeleton) if self.history else current.joints
        a, b = facing(fit.joints), facing(ref)
        if float(np.dot(a, b)) >= 0.0:
            return True
        d = self.walking_direction()
        return d is not None and float(np.dot(a, d)) > FACING_COS and float(np.dot(b, d)) <= FACING_COS

    def _fit_candidate(self, views, cand: "Candidate", frame: int, current: FrameFit | None):
        """``cand`` fitted: (fit, quality, label), on the views relabelled for its start
        (``cand.relabel``); only its ``stages`` refitted on ``current`` if it names some."""
        rel = views
        if cand.fit is not None:
            f = cand.fit
        else:
            if cand.relabel and self.relabel is not None:
                rel = [self.relabel(v, predicted_joints_2d(cand.start, self.skeleton, self.rig[v.camera])) for v in views]
            if cand.stages:
                f = self._refit_stages(rel, current, cand.start, cand.stages, frame, cand.reference)
            else:
                f = fit_frame(rel, self.rig, self.skeleton, cand.start, config=self.config, frame=frame,
                              reference=cand.reference)
        return f, self._quality(rel, f, frame), cand.label

    def _choose(self, views, candidates, frame: int, current, *, facing_of: FrameFit | None = None,
                note_current: bool = True, note: bool = True):
        """Fit each of ``candidates`` and return the best (fit, quality, label) by one rule:
        ``current`` unless a candidate's mean IoU beats the best so far by more than
        ``TrackConfig.reinit_margin`` -- for a candidate that exchanges limbs (which silhouettes
        hardly tell apart) by more than :data:`REINIT_SWAP_MARGIN`, or by ``reinit_margin`` at
        a lower fit cost. A candidate whose fit faces the other way from ``facing_of`` (default:
        ``current``'s fit) is kept only as :meth:`_turn_allowed` says, unless it is
        ``free_facing``. Every fit is noted in :attr:`tried` (with ``note``)."""
        best = current
        against = current[0] if facing_of is None else facing_of
        margin = self.config.track.reinit_margin
        if note and note_current:
            self.tried.append((frame, current[2], current[1].mean, current[0].cost))
        for cand in candidates:
            f, qf, label = self._fit_candidate(views, cand, frame, against)
            if note:
                self.tried.append((frame, label, qf.mean, f.cost))
            if not cand.free_facing and not self._turn_allowed(f, against):
                continue
            gain = qf.mean - best[1].mean if np.isfinite(qf.mean) else -np.inf
            if cand.exchanges:
                better = gain > REINIT_SWAP_MARGIN or (gain > margin and f.cost < best[0].cost)
            else:
                better = gain > margin
            if better:
                best = (f, qf, label)
        return best

    def _refit_stages(self, views, ff: FrameFit, start, stages, frame: int, reference,
                      seconds_key: str = "refit") -> FrameFit:
        """``ff`` with ``stages`` refitted from ``start`` (everything else held at ``start``,
        which should agree with ``ff`` outside those stages), the refitted stages last; its cost
        is the refitted stages' plus ``ff``'s others, their time ``seconds[seconds_key]``."""
        alt = fit_frame(views, self.rig, self.skeleton, start, frame=frame, reference=reference,
                        config=self.config.updated(search={"stages": tuple(stages), "swap_legs": False}))
        keep = tuple(s for s in ff.stages if s.name not in stages)
        return replace(ff, params=alt.params, joints=alt.joints, stages=keep + alt.stages,
                       seconds={**ff.seconds, seconds_key: alt.seconds.get("total", 0.0)},
                       cost=float(sum(s.search.cost for s in keep) + alt.cost))

    def crown_reading(self) -> dict | None:
        """The summary's ``skeleton.crown``: the ratio read (the median, over how many frames), the
        height it was read at and the height the take is tracked again at (None: it stood)."""
        if self.crown_ratio is None:
            return None
        return {"ratio": round(self.crown_ratio, 4), "frames": len(self._crown_ratios),
                "height_m": round(float(self.skeleton.height), 4),
                "to_m": None if self.crown_height is None else round(float(self.crown_height), 4)}

    @property
    def crown_pending(self) -> bool:
        """The first frames are still being read for the crown's height (``TrackConfig.crown_growth``)."""
        return self.grows_to_crown and not self._crown_decided

    def _read_crown(self, ff: FrameFit) -> None:
        """One frame's ratio of the crown to the fitted crown (:data:`CROWN_WINDOW_S`); once the
        window is full, :attr:`crown_height` is the height the take should be tracked at again
        (None: the skeleton stands)."""
        J = np.asarray(ff.joints, float)
        head = float(J[JOINT_INDEX["head"], 2]) - self.floor
        crown = self._crown_z - self.floor
        hands = max(float(J[JOINT_INDEX["left_hand"], 2]), float(J[JOINT_INDEX["right_hand"], 2])) - self.floor
        if np.isfinite(crown) and np.isfinite(head) and head > 0.5 and hands < 0.8 * head:
            self._crown_ratios.append(crown / head)  # the silhouette's top is the head's only while the hands are below it
        if self._steps < self._crown_ratios.maxlen and len(self._crown_ratios) < self._crown_ratios.maxlen:
            return
        self._crown_decided = True
        if len(self._crown_ratios) < 3:
            return
        r = self.crown_ratio = float(np.median(self._crown_ratios))
        if abs(r - 1.0) > CROWN_RATIO_MARGIN:
            self.crown_height = float(np.clip(self.skeleton.height * r, self._crown_height, 2.5))

    def _update_height(self, views) -> None:
        sk = self.skeleton
        if sk is None or not np.isfinite(sk.height):
            return
        sub = self.rig.select([v.camera for v in views])
        uv = np.full((len(views), 2), np.nan)
        for c, v in enumerate(views):
            p = body_keypoints(v.silhouette).get("head_top")
            if p is not None:
                uv[c] = p
        X, _ = robust_triangulate(sub, uv, 25.0)
        self._crown_z = float(X[2]) if np.all(np.isfinite(X)) else float("nan")
        if np.all(np.isfinite(X)):
            h = (float(X[2]) - self.floor) / CROWN
            if 0.9 < h < 2.5:
                self._crown_height = max(self._crown_height, h)
                if h > sk.height * 1.005:
                    self._set_height(h)
