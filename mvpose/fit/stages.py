"""The hierarchical search (paper section 3, Fig. 7): six Nelder-Mead stages per frame.

Stages in the paper's order -- torso (X, Y, Z, Rx, Ry, Rz), head (3), left arm (clavicle 2 +
upper arm 3 + forearm 1), right arm, left leg (thigh 3 + shin 1), right leg -- each optimising
only its own parameters with everything fitted before it held fixed. Tracking: each frame
starts from the previous frame's result (:func:`fit_sequence`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Callable, ClassVar, Iterable, Sequence

import numpy as np

from ..cameras import Camera, Rig
from ..features.types import ViewFeatures
from ..skeleton import JOINTS, N_PARAMS, STAGES, TRANSLATION_PARAMS, Skeleton, forward_kinematics, stage_params
from .neldermead import minimize
from .objective import ObjectiveConfig, PreparedFrame, StageObjective, prepare_frame
from .poses import legs_apart, swap_leg_params
from .types import FrameFit, StageFit


@dataclass(frozen=True)
class FitConfig:
    """Settings of the per-frame fit.

    objective: :class:`ObjectiveConfig` (N, options). step_translation (m) and step_angle (rad):
    initial simplex edges. xtol: simplex-diameter tolerance (mixed units: m and rad).
    ftol: optional cost-spread tolerance (pixels). max_iter / max_evals: per stage.
    stages: which stages to run, in order (default: the paper's six). passes: how many times
    to run the whole stage sequence (1 = the paper). velocity: damping of the constant-velocity
    prediction used by :class:`mvpose.fit.track.Tracker` (0 = start from the previous pose, the
    paper). swap_legs: also fit the two leg stages from the start with the legs' parameters
    exchanged and keep whichever pair of legs has the lower cost (a left / right leg swap is the
    typical tracking failure when the legs cross). init_stages / init_keep: the initial yaw
    hypotheses are first scored with these stages only and the ``init_keep`` best are fitted in
    full (None: every hypothesis is fitted in full, the previous behaviour). velocity_legs: the
    damping for the leg parameters (6..13) if given (a swinging leg keeps its speed through the
    frames where the two legs' contours merge; None: ``velocity``). swap_legs_within: run the
    leg swap test only when the fitted knees or ankles are closer than this (metres): legs far
    apart are not confused (None: always). swap_legs_margin: the exchanged legs are kept only
    if their cost is lower by this fraction (0: any lower cost; the two crossing legs often fit
    about equally either way, and a swap taken on a 0.2 % difference breaks the track).
    init_rest_prior: the objective's ``rest_prior`` while initialising (:func:`mvpose.fit.init.initialise`,
    which has no tracked torso yet; None: the objective's own). init_face: estimate the first frame's facing from
    the face skin (:func:`mvpose.fit.init.facing_from_face`) and fit only the yaws
    ``init_face_spread`` (degrees) around it (the 8 directions if the face cannot tell).
    relabel_swap: in :class:`mvpose.fit.track.Tracker` (which has the relabelling), when the legs
    are close (``swap_legs_within``), also try the legs exchanged with the views relabelled for
    that pose, and keep it if its leg costs are lower. init_limb_starts: at initialisation, search
    each limb of the best hypotheses from other starts too (:data:`mvpose.fit.init.LIMB_STARTS`:
    a first frame caught mid-motion, arms raised, a leg forward). facing_from_motion: in
    :class:`mvpose.fit.track.Tracker`, once the person has walked 15 cm within the first second,
    a fit that walks backwards is refitted from its reflection (front and back exchanged,
    :func:`mvpose.fit.init.reflected_params`): silhouettes hardly tell front from back, the
    direction of walking does. init_feet: at initialisation, among the hypotheses within 5 %
    of the best cost, keep the one whose feet point where the silhouettes' feet do
    (:func:`mvpose.fit.init.feet_score`). arm_search_every_s: every so many seconds of
    footage, :class:`mvpose.fit.track.Tracker` searches the arms again from the starts of the
    initialisation (kept when they explain the views better): a lost arm comes back; the limbs
    so searched are ``research_stages``. limb_search_on_loss: search a limb of
    ``research_stages`` again as soon as it looks lost -- its stage saw it in no view, or its
    cost per sample is over ``limb_search_ratio`` times the other side's limb's -- at most once
    every ``limb_search_gap_s`` seconds per limb (:meth:`mvpose.fit.track.Tracker._limbs_to_search`).
    reinit: in :class:`mvpose.fit.track.Tracker`, when the self-check
    (:func:`mvpose.fit.quality.fit_quality`) of a frame drops -- its mean body-model IoU falls
    more than ``reinit_drop`` below the upper quartile of the last ``reinit_window`` frames', or a stage's
    cost per sample rises above ``reinit_jump`` times its median -- refit the frame from several
    starts (the previous pose, the legs or the arms exchanged, the body turned round, a fresh
    initialisation from the keypoints) and keep the one whose fit explains the silhouettes best:
    a start replaces the tracked fit only if its mean IoU is higher by ``reinit_margin`` (the
    limbs exchanged, which silhouettes hardly tell apart, also need a lower fit cost, or an IoU
    higher by ``reinit_swap_margin``).
    recheck_s: with ``reinit``, the times (seconds after the first frame) at which a frame is
    refitted from those starts whatever its self-check says (the fresh initialisation only if
    none of the others explains the views as well as the recent frames). The self-check compares
    a frame with its own recent past: a track wrong from its first frame is as wrong in that
    past, and only another start tells.
    init_poses: in the first frame, also fit a few pose hypotheses (mid-stride either way, legs
    apart: :data:`mvpose.fit.track.POSE_HYPOTHESES`) from the initialisation's position and
    facing, and keep the best explained.
    joint_tol: a stage's search also stops when no vertex of its simplex places a joint the
    stage moves more than this (metres) from where the best vertex does (None: only ``xtol``;
    the robust preset's 5 mm is a tenth of the fit's typical joint error), in the stages of
    ``joint_tol_stages`` (the head and arms: their twists are the flat directions; the legs and
    torso converge by ``xtol``). Parameters that move no joint -- an upper arm's twist with the
    elbow straight -- otherwise keep the simplex from shrinking.
    """

    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    step_translation: float = 0.03
    step_angle: float = 0.10
    xtol: float = 2e-3
    ftol: float | None = None
    max_iter: int = 400
    max_evals: int | None = 800
    stages: tuple[str, ...] = tuple(name for name, _ in STAGES)
    passes: int = 1
    velocity: float = 0.0
    swap_legs: bool = False
    init_stages: tuple[str, ...] | None = None
    init_keep: int = 2
    velocity_legs: float | None = None
    swap_legs_within: float | None = None
    swap_legs_margin: float = 0.0
    init_rest_prior: dict | None = None
    init_face: bool = False
    relabel_swap: bool = False
    init_face_spread: tuple[float, ...] = (-45.0, -15.0, 0.0, 15.0, 45.0)
    init_limb_starts: bool = False
    facing_from_motion: bool = False
    init_feet: bool = False
    arm_search_every_s: float | None = None
    research_stages: tuple[str, ...] = ("left_arm", "right_arm", "left_leg", "right_leg")
    limb_search_on_loss: bool = False
    limb_search_ratio: float = 1.6
    limb_search_gap_s: float = 0.2
    reinit: bool = False
    reinit_drop: float = 0.06
    reinit_jump: float = 2.5
    reinit_window: int = 8
    reinit_margin: float = 0.01
    reinit_swap_margin: float = 0.04
    recheck_s: tuple[float, ...] = ()
    init_poses: bool = False
    joint_tol: float | None = None
    joint_tol_stages: tuple[str, ...] = ("head", "left_arm", "right_arm")

    #: Named presets (filled below the class): ``FitConfig.named(name)``.
    NAMED: ClassVar[dict[str, "FitConfig"]] = {}

    @classmethod
    def named(cls, name: str) -> "FitConfig":
        """The preset called ``name`` (:data:`FitConfig.NAMED`); KeyError lists the choices."""
        try:
            return cls.NAMED[name]
        except KeyError:
            raise KeyError(f"unknown fit preset {name!r}; choose one of {', '.join(cls.NAMED)}") from None


def _steps(idx: Sequence[int], cfg: FitConfig) -> np.ndarray:
    return np.array([cfg.step_translation if i in TRANSLATION_PARAMS else cfg.step_angle for i in idx])


def fit_stage(prepared: PreparedFrame, skeleton: Skeleton, params: np.ndarray, stage: str,
              config: FitConfig = FitConfig(), want_samples: bool = True,
              reference: np.ndarray | None = None) -> tuple[np.ndarray, StageFit]:
    """Run one stage from ``params`` (29,); returns the updated 29-vector and its :class:`StageFit`."""
    t0 = time.perf_counter()
    idx = stage_params(stage)
    obj = StageObjective(prepared, skeleton, params, stage, idx, config.objective, reference=reference)
    embed = None
    if config.joint_tol and stage in config.joint_tol_stages:
        moved = obj.moved_joints()
        embed = lambda x: obj.joints(x)[moved]  # noqa: E731
    res = minimize(obj, np.asarray(params, float)[list(idx)], step=_steps(idx, config), xtol=config.xtol,
                   ftol=config.ftol, max_iter=config.max_iter, max_evals=config.max_evals,
                   embed=embed, etol=config.joint_tol or 0.0)
    out = obj.full_params(res.x)
    samples = obj.samples(res.x) if want_samples else ()
    sf = StageFit(stage, tuple(dict(STAGES)[stage]), tuple(idx), res, samples, obj.views_used,
                  time.perf_counter() - t0)
    return out, sf


def _try_leg_swap(prepared, skeleton, p, stages, config, want_samples, reference):
    """Refit both legs from the exchanged leg parameters; keep the pair with the lower cost."""
    cur = [s for s in stages if s.name in ("left_leg", "right_leg")][-2:]
    cost_cur = sum(s.search.cost for s in cur)
    q = swap_leg_params(p)
    alt = []
    for name in ("left_leg", "right_leg"):
        q, sf = fit_stage(prepared, skeleton, q, name, config, want_samples=want_samples, reference=reference)
        alt.append(sf)
    if sum(s.search.cost for s in alt) < cost_cur * (1.0 - config.swap_legs_margin):
        keep = [s for s in stages if s not in cur]
        return q, keep + alt
    return p, stages


def legs_close(p, skeleton, config) -> bool:
    """Whether the pose's knees or ankles are closer than ``swap_legs_within`` (always, if None):
    legs far apart are not confused."""
    if config.swap_legs_within is None:
        return True
    return bool(legs_apart(p, skeleton) < config.swap_legs_within)


def fit_frame(features: Sequence[ViewFeatures], rig: Rig, skeleton: Skeleton, start_params, *,
              config: FitConfig = FitConfig(), frame: int = 0, prepared: PreparedFrame | None = None,
              want_samples: bool = True, reference=None, tracked: bool = False) -> FrameFit:
    """Fit one frame: the six stages in order, each from the result of the ones before.

    Parameters
    ----------
    features : list of ViewFeatures
        One per view (``vf.camera`` names a camera of ``rig``).
    rig : Rig
    skeleton : Skeleton
        Bone lengths (metres).
    start_params : (29,) array
        Where the search starts (initialisation or the previous frame's result).
    config : FitConfig
    frame : int
        Frame number stored in the result.
    prepared : PreparedFrame, optional
        Precomputed trees (built from ``features`` if not given).
    tracked : bool
        Whether ``start_params`` is a tracked prediction (the previous frames' pose carried on):
        only then are the limbs of ``ObjectiveConfig.plant`` held where the start has them.
        Any other start -- an initialisation, a pose hypothesis, a multi-start's candidate, a
        reflection -- guesses at the hands, and holding them there would keep a lost track lost.

    Returns
    -------
    FrameFit
        ``params`` (29,), ``joints`` (15, 3) metres, ``stages`` with every Nelder-Mead iteration,
        ``seconds`` per stage (plus "prepare" and "total"), ``cost`` the sum of the stages'
        final costs (pixels).
    """
    t0 = time.perf_counter()
    start = np.asarray(start_params, float).copy()
    if start.shape != (N_PARAMS,):
        raise ValueError(f"start_params must have {N_PARAMS} entries, got {start.shape}")
    seconds: dict[str, float] = {}
    if config.objective.plant and not tracked:
        config = replace(config, objective=replace(config.objective, plant=()))
    if prepared is None:
        tp = time.perf_counter()
        pose_2d = None
        if config.objective.resplit:
            pose_2d = {vf.camera: predicted_joints_2d(start, skeleton, rig[vf.camera]) for vf in features}
        prepared = prepare_frame(features, rig, config.objective, pose_2d=pose_2d)
        seconds["prepare"] = time.perf_counter() - tp
    p = start.copy()
    stages = []
    warnings = []
    for pass_ in range(max(1, config.passes)):
        last = pass_ == max(1, config.passes) - 1
        for name in config.stages:
            p, sf = fit_stage(prepared, skeleton, p, name, config, want_samples=want_samples and last,
                              reference=reference)
            key = name if pass_ == 0 else f"{name}#{pass_ + 1}"
            seconds[key] = sf.seconds
            stages.append(sf)
            if not sf.views_used:
                warnings.append(f"stage {name}: no view shows its limb; kept the start values")
        if config.swap_legs and {"left_leg", "right_leg"} <= set(config.stages) and legs_close(p, skeleton, config):
            p, stages = _try_leg_swap(prepared, skeleton, p, stages, config, want_samples and last, reference)
    cost = float(sum(s.search.cost for s in stages[-len(config.stages):]))
    seconds["total"] = time.perf_counter() - t0
    return FrameFit(frame, p, forward_kinematics(p, skeleton), start, forward_kinematics(start, skeleton),
                    tuple(stages), seconds, tuple(warnings), cost)


def fit_sequence(frames: Iterable[Sequence[ViewFeatures]], rig: Rig, skeleton: Skeleton, start_params, *,
                 config: FitConfig = FitConfig(), first_frame: int = 0,
                 features_for: Callable | None = None, want_samples: bool = False) -> list[FrameFit]:
    """Track a sequence: frame t starts from frame t-1's result (frame ``first_frame`` from
    ``start_params``).

    frames: iterable of per-frame feature lists. features_for: optional
    ``f(features, prev_params) -> features`` applied before fitting each frame (e.g. the
    contour relabelling with the predicted 2D joints as prior).
    """
    out = []
    p = np.asarray(start_params, float)
    for k, feats in enumerate(frames):
        if features_for is not None:
            feats = features_for(feats, p)
        ff = fit_frame(feats, rig, skeleton, p, config=config, frame=first_frame + k, want_samples=want_samples,
                       tracked=k > 0)
        out.append(ff)
        p = ff.params
    return out


def predicted_joints_2d(params, skeleton: Skeleton, camera: Camera) -> dict[str, np.ndarray]:
    """Pixels of the 15 joints of a pose in one camera: joint name -> (2,) (the labelling prior)."""
    J = forward_kinematics(np.asarray(params, float), skeleton)
    uv = camera.project(J)
    return {n: uv[i].copy() for i, n in enumerate(JOINTS)}


#: Anchor weights of the robust preset: the crown (silhouette top, ~3 px) and the lower neck
#: (neck skin, ~5 px) pin the torso; the feet weakly the ankles; the silhouette centroid (not the
#: pelvis) only faintly; the skin hands and elbows (region extremities, ~2 px) firmly.
ROBUST_ANCHORS = {"pelvis": 0.2, "neck": 0.5, "head": 1.0, "left_ankle": 0.5, "right_ankle": 0.5,
                  "left_hand": 1.0, "right_hand": 1.0, "left_elbow": 1.0, "right_elbow": 1.0}
#: The clavicles (Ry, Rz) stay near rest unless the images insist (sigma 0.15 rad): the
#: shoulders are hardly determined by the silhouettes.
CLAVICLE_PRIOR = {"left_clavicle.ry": 0.15, "left_clavicle.rz": 0.15, "right_clavicle.ry": 0.15, "right_clavicle.rz": 0.15}
#: While tracking, also the thighs' Rz (the leg's swing plane turned about the pelvis's
#: vertical): a torso yawed the wrong way can otherwise be undone by both thighs' Rz, leaving
#: the legs where the silhouettes are but the hips and shoulders turned with every stride.
#: Not while initialising (``init_rest_prior``), where no torso yaw is known yet: a first frame
#: whose yaw hypothesis is off could then not be corrected by the legs.
REST_PRIOR = {**CLAVICLE_PRIOR, "left_thigh.rz": 0.15, "right_thigh.rz": 0.15}

FitConfig.NAMED.update({
    # the paper's eqs. 3-4 exactly: |sum d1 - sum d2| per bone and view, six stages, one pass
    "paper": FitConfig(),
    # eq. 4 per bone (pointwise, capped), plus keypoint anchors, silhouette consistency, joint
    # limits, a temporal prior, limbs below the torso as context, degenerate sides skipped.
    # The arms planted in the torso stage (ObjectiveConfig.plant): carried rigidly, the hands'
    # anchors would hold a torso that sank in mid-swing where it was. The self-check's window of
    # 25 frames: a leg drifting off over a second is caught. Rechecks at 0.12 and 0.32 s: a track
    # wrong from its first frame (arms exchanged) is put right early.
    "robust": FitConfig(
        objective=ObjectiveConfig(n_samples=30, pointwise=True, pointwise_cap=50.0, inside=1.0, limits=1.0,
                                  anchors=1.0, anchor_weights=ROBUST_ANCHORS, context=True, min_side_ratio=0.3,
                                  temporal=0.5, resplit=True, outline=1.0, outline_points=120, lookup="dt",
                                  rest_prior=REST_PRIOR, rest_weight=1.0, plant=("left_arm", "right_arm")),
        xtol=5e-3, max_evals=200, velocity=0.3, velocity_legs=0.8, swap_legs=True, swap_legs_within=0.2,
        swap_legs_margin=0.03, init_rest_prior=CLAVICLE_PRIOR,
        init_face=True, init_limb_starts=True, facing_from_motion=True,
        init_feet=True, arm_search_every_s=1.0, limb_search_on_loss=True, reinit=True, reinit_window=25,
        recheck_s=(0.12, 0.32), init_poses=True,
        joint_tol=0.005),
})
