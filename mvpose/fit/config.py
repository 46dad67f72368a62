"""The fit's configuration, in sections, and its named presets.

One section per step, each read by one module (in the spirit of Pose2Sim's ``Config.toml``)::

    FitConfig
      objective  ObjectiveConfig   the cost terms and their weights     fit.objective
      search     SearchConfig      the per-frame Nelder-Mead stages     fit.stages
      init       InitConfig        the first frame's initialisation     fit.init (and the tracker's first frame)
      track      TrackConfig       prediction, self-check, recovery     fit.track

The defaults of every section are the paper's method exactly (:data:`FitConfig.NAMED`
``"paper"``); ``"robust"`` is the default of ``mvpose run``. A field is here only when a preset,
a test or a documented option sets it; the method's other constants are module constants next
to the code that uses them.

    cfg = FitConfig.named("robust")
    cfg.updated(search={"stages": ("head",)}, track={"reinit": False})
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import ClassVar

from ..skeleton import STAGES
from .objective import ObjectiveConfig


@dataclass(frozen=True)
class SearchConfig:
    """``[search]`` -- the hierarchical search of one frame (:func:`mvpose.fit.stages.fit_frame`).

    xtol: simplex-diameter tolerance (mixed units: m and rad). max_iter / max_evals: per stage.
    stages: which stages to run, in order (default: the paper's six).
    joint_tol: a stage's search also stops when no vertex of its simplex places a joint the
    stage moves more than this (metres) from where the best vertex does (None: only ``xtol``),
    in the head and arm stages (:data:`mvpose.fit.stages.JOINT_TOL_STAGES`): parameters that move
    no joint -- an upper arm's twist with the elbow straight -- otherwise keep the simplex from
    shrinking.
    swap_legs: also fit the two leg stages from the start with the legs exchanged and keep
    whichever pair has the lower cost (the typical tracking failure when the legs cross), only
    when the fitted knees or ankles are closer than ``swap_legs_within`` metres (None: always),
    and only if the exchanged legs cost less by the fraction ``swap_legs_margin``.
    """

    xtol: float = 2e-3
    max_iter: int = 400
    max_evals: int | None = 800
    stages: tuple[str, ...] = tuple(name for name, _ in STAGES)
    joint_tol: float | None = None
    swap_legs: bool = False
    swap_legs_within: float | None = None
    swap_legs_margin: float = 0.0


@dataclass(frozen=True)
class InitConfig:
    """``[init]`` -- the first frame (:func:`mvpose.fit.init.initialise`, and the tracker's first
    :meth:`~mvpose.fit.track.Tracker.step`).

    rest_prior: the objective's ``rest_prior`` while initialising, which has no tracked torso
    yet (None: the objective's own). face: estimate the first frame's facing from the face skin
    (:func:`mvpose.fit.init.facing_from_face`) and fit only a few yaws around it
    (:data:`mvpose.fit.init.FACE_SPREAD_DEG`; the 8 directions if the face cannot tell).
    limb_starts: search each limb of the best hypotheses from other starts too
    (:data:`mvpose.fit.poses.LIMB_STARTS`: a first frame caught mid-motion); the tracker's
    reflection is searched so as well. feet: among the hypotheses within
    :data:`mvpose.fit.init.FEET_COST_MARGIN` of the best cost, keep the one whose feet point
    where the silhouettes' feet do (:func:`mvpose.fit.init.feet_score`). poses: in the tracker's
    first frame, also fit the initialisation reflected and a few pose hypotheses
    (:data:`mvpose.fit.poses.POSE_HYPOTHESES`) and keep the best explained.
    """

    rest_prior: dict | None = None
    face: bool = False
    limb_starts: bool = False
    feet: bool = False
    poses: bool = False


@dataclass(frozen=True)
class TrackConfig:
    """``[track]`` -- frame to frame (:class:`mvpose.fit.track.Tracker`).

    velocity: damping of the constant-velocity prediction (0 = start from the previous pose,
    the paper); velocity_legs: the damping of the leg parameters if given (a swinging leg keeps
    its speed through the frames where the two legs' contours merge; None: ``velocity``).
    facing_from_motion: once the person has walked :data:`mvpose.fit.poses.FACING_MIN_TRAVEL`
    within the first second, a fit that walks backwards is refitted from its reflection.
    arm_search_every_s: every so many seconds of footage the limbs are searched again from
    :data:`mvpose.fit.poses.LIMB_STARTS` (kept when they explain the views better).
    limb_search_on_loss: search a limb again as soon as it looks lost (its stage saw it in no
    view, or its cost per sample is far over the other side's).
    reinit: when the self-check (:func:`mvpose.fit.quality.fit_quality`) of a frame drops
    against the last ``reinit_window`` frames, refit the frame from the recovery candidates
    (:func:`mvpose.fit.track.recovery_candidates`) and keep the best explained: a candidate
    replaces the tracked fit only if its mean IoU is higher by ``reinit_margin``.
    recheck_s: with ``reinit``, the times (seconds after the first frame) at which a frame is
    refitted from those candidates whatever its self-check says: a track wrong from its first
    frame is as wrong in its recent past, and only another start tells.
    height_profile: with no height given, the skeleton's height is the one the views are
    explained best by (:mod:`mvpose.fit.proportions`: the first frame, then the first second's
    frames), not the crown's height grown whenever a taller crown shows.
    floor: with no height given, the floor is found under the first frame's fit from the
    silhouettes' soles (:func:`mvpose.fit.proportions.floor_height`; a person on a platform, or a
    calibration whose origin is not on the floor) and the crown's height measured from it.
    crown_growth: with no height given, read the height from the first 0.4 s's crowns against
    the fitted crowns (:data:`mvpose.fit.track.CROWN_RATIO_MARGIN`; a skeleton too short cannot
    reach the crown in any pose) and track the take again from its first frame at it
    (:func:`mvpose.pipeline.frames`). Not with given person masks (their outline is the
    segmentation's, generous at the head; the tracker's ``person_masks``). Only in the
    ``crown`` preset (docs/benchmarks.md, "The height from the crown").
    """

    velocity: float = 0.0
    velocity_legs: float | None = None
    facing_from_motion: bool = False
    arm_search_every_s: float | None = None
    limb_search_on_loss: bool = False
    reinit: bool = False
    reinit_window: int = 8
    reinit_margin: float = 0.01
    recheck_s: tuple[float, ...] = ()
    height_profile: bool = False
    floor: bool = False
    crown_growth: bool = False


@dataclass(frozen=True)
class FitConfig:
    """The fit's configuration: one section per step (see the module docstring)."""

    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    init: InitConfig = field(default_factory=InitConfig)
    track: TrackConfig = field(default_factory=TrackConfig)

    #: Named presets (filled below the class): ``FitConfig.named(name)``.
    NAMED: ClassVar[dict[str, "FitConfig"]] = {}

    @classmethod
    def named(cls, name: str) -> "FitConfig":
        """The preset called ``name`` (:data:`FitConfig.NAMED`); KeyError lists the choices."""
        try:
            return cls.NAMED[name]
        except KeyError:
            raise KeyError(f"unknown fit preset {name!r}; choose one of {', '.join(cls.NAMED)}") from None

    def updated(self, **sections) -> "FitConfig":
        """A copy with fields of its sections changed: ``section={field: value}`` per section
        (``objective``, ``search``, ``init``, ``track``)."""
        out = {}
        for name, changes in sections.items():
            if name not in _SECTIONS:
                raise TypeError(f"FitConfig has no section {name!r}; its sections: {', '.join(_SECTIONS)}")
            out[name] = replace(getattr(self, name), **changes)
        return replace(self, **out)


_SECTIONS = tuple(f.name for f in fields(FitConfig))


#: Anchor weights of the robust preset: the crown (silhouette top, ~3 px) and the lower neck
#: (neck skin, ~5 px) pin the torso; the feet weakly the ankles; the silhouette centroid (not the
#: pelvis) only faintly; the skin hands and elbows (region extremities, ~2 px) firmly.
ROBUST_ANCHORS = {"pelvis": 0.2, "neck": 0.5, "head": 1.0, "left_ankle": 0.5, "right_ankle": 0.5,
                  "left_hand": 1.0, "right_hand": 1.0, "left_elbow": 1.0, "right_elbow": 1.0}
#: The clavicles (Ry, Rz) stay near rest unless the images insist (sigma 0.15 rad): the
#: shoulders are hardly determined by the silhouettes.
CLAVICLE_PRIOR = {"left_clavicle.ry": 0.15, "left_clavicle.rz": 0.15, "right_clavicle.ry": 0.15, "right_clavicle.rz": 0.15}
#: While tracking, also the thighs' Rz (the leg's swing plane turned about the pelvis's
#: vertical): a torso yawed the wrong way could otherwise be undone by both thighs' Rz, leaving
#: the legs where the silhouettes are but the hips and shoulders turned with every stride.
#: Not while initialising (``InitConfig.rest_prior``), where no torso yaw is known yet: a first
#: frame whose yaw hypothesis is off could then not be corrected by the legs.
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
        search=SearchConfig(xtol=5e-3, max_evals=200, joint_tol=0.005, swap_legs=True, swap_legs_within=0.2,
                            swap_legs_margin=0.03),
        init=InitConfig(rest_prior=CLAVICLE_PRIOR, face=True, limb_starts=True, feet=True, poses=True),
        track=TrackConfig(velocity=0.3, velocity_legs=0.8, facing_from_motion=True, arm_search_every_s=1.0,
                          limb_search_on_loss=True, reinit=True, reinit_window=25, recheck_s=(0.12, 0.32),
                          height_profile=True, floor=True),
    ),
})
# the robust preset with the height read from the crown over the first 0.4 s and the take
# tracked again from its first frame at it (TrackConfig.crown_growth). Not the default: its
# figures, and why, are in docs/benchmarks.md ("The height from the crown").
FitConfig.NAMED["crown"] = replace(FitConfig.NAMED["robust"],
                                   track=replace(FitConfig.NAMED["robust"].track, crown_growth=True))
