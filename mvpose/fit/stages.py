"""The hierarchical search (paper section 3, Fig. 7): six Nelder-Mead stages per frame.

Stages in the paper's order -- torso (X, Y, Z, Rx, Ry, Rz), head (3), left arm (clavicle 2 +
upper arm 3 + forearm 1), right arm, left leg (thigh 3 + shin 1), right leg -- each optimising
only its own parameters with everything fitted before it held fixed. Tracking: each frame
starts from the previous frame's result (:func:`fit_sequence`).
"""
from __future__ import annotations

import contextlib
import functools
import threading
import time
import weakref
from dataclasses import replace
from typing import Callable, Iterable, Iterator, Sequence

import numpy as np

from ..cameras import Camera, Rig
from ..features.types import ViewFeatures
from ..skeleton import JOINTS, N_PARAMS, TRANSLATION_PARAMS, Skeleton, forward_kinematics, stage_bones, stage_params
from .config import FitConfig, InitConfig, SearchConfig, TrackConfig
from .neldermead import minimize
from .objective import PreparedFrame, StageObjective, prepare_frame
from .poses import LEGS, legs_apart, swap_leg_params
from .types import FrameFit, StageFit

__all__ = ["fit_stage", "fit_frame", "fit_sequence", "legs_close", "predicted_joints_2d", "samples_later",
           "with_samples", "without_samples", "STEP_TRANSLATION",
           "STEP_ANGLE", "JOINT_TOL_STAGES",
           # the configuration (mvpose.fit.config) and the leg swap (mvpose.fit.poses), under their old home
           "FitConfig", "SearchConfig", "InitConfig", "TrackConfig", "swap_leg_params"]


#: Initial simplex edges of a stage's search: metres for the translation, radians for the angles.
STEP_TRANSLATION = 0.03
STEP_ANGLE = 0.10
#: The stages whose search also stops by ``SearchConfig.joint_tol`` (the head's and the arms'
#: twists are the flat directions; the legs and the torso converge by ``xtol``).
JOINT_TOL_STAGES = ("head", "left_arm", "right_arm")


# -- bone samples on demand ---------------------------------------------------------------
# A stage's final bone samples (the sample points with their nearest boundary points, Fig. 9)
# are for the recording only, which shows them for a tenth of the frames (--detail default); a
# frame's fit and its recovery searches run some fifteen stages, most of them discarded. Within
# samples_later() a stage keeps what computes them (its objective and result) instead, and
# with_samples(fit) computes them for the fit that is kept, if it is recorded.
_LATER = threading.local()
_SAMPLERS: "weakref.WeakKeyDictionary[StageFit, Callable[[], tuple]]" = weakref.WeakKeyDictionary()


@contextlib.contextmanager
def samples_later() -> Iterator[None]:
    """Within this block, on this thread, :func:`fit_stage` leaves each stage's ``samples``
    empty and keeps what computes them, for :func:`with_samples` (or :func:`without_samples`)."""
    before = getattr(_LATER, "on", False)
    _LATER.on = True
    try:
        yield
    finally:
        _LATER.on = before


def with_samples(fit: FrameFit) -> FrameFit:
    """``fit`` with the bone samples of the stages fitted within :func:`samples_later` (the same
    samples :func:`fit_stage` would have computed then)."""
    stages = tuple(replace(st, samples=f()) if (f := _SAMPLERS.pop(st, None)) is not None else st
                   for st in fit.stages)
    return fit if all(a is b for a, b in zip(stages, fit.stages)) else replace(fit, stages=stages)


def without_samples(fit: FrameFit) -> FrameFit:
    """Let go of what would compute ``fit``'s deferred samples (its frame's distance maps among
    it): the samples are not wanted."""
    for st in fit.stages:
        _SAMPLERS.pop(st, None)
    return fit


def _steps(idx: Sequence[int]) -> np.ndarray:
    return np.array([STEP_TRANSLATION if i in TRANSLATION_PARAMS else STEP_ANGLE for i in idx])


def fit_stage(prepared: PreparedFrame, skeleton: Skeleton, params: np.ndarray, stage: str,
              config: FitConfig = FitConfig(), want_samples: bool = True,
              reference: np.ndarray | None = None) -> tuple[np.ndarray, StageFit]:
    """Run one stage from ``params`` (29,); returns the updated 29-vector and its :class:`StageFit`."""
    t0 = time.perf_counter()
    idx = stage_params(stage)
    obj = StageObjective(prepared, skeleton, params, stage, idx, config.objective, reference=reference)
    embed, moved = None, ()
    search = config.search
    if search.joint_tol and stage in JOINT_TOL_STAGES:
        moved = obj.moved_joints()
        embed = lambda x: obj.joints(x)[moved]  # noqa: E731
    x0, steps, etol = np.asarray(params, float)[list(idx)], _steps(idx), search.joint_tol or 0.0
    res = None
    if obj.compiled is not None:  # the same search, compiled (mvpose.fit.kernel)
        res = obj.compiled.minimize(x0, steps, search.xtol, search.max_iter, search.max_evals, moved, etol)
        if res is not None:
            obj.n_evals += res.n_evals
    if res is None:
        res = minimize(obj, x0, step=steps, xtol=search.xtol, max_iter=search.max_iter,
                       max_evals=search.max_evals, embed=embed, etol=etol)
    out = obj.full_params(res.x)
    later = want_samples and getattr(_LATER, "on", False)
    samples = obj.samples(res.x) if want_samples and not later else ()
    sf = StageFit(stage, stage_bones(stage), tuple(idx), res, samples, obj.views_used,
                  time.perf_counter() - t0, base=np.asarray(params, float).copy())
    if later:
        _SAMPLERS[sf] = functools.partial(obj.samples, res.x.copy())
    return out, sf


def _try_leg_swap(prepared, skeleton, p, stages, config, want_samples, reference):
    """Refit both legs from the exchanged leg parameters; keep the pair with the lower cost."""
    cur = [s for s in stages if s.name in LEGS][-2:]
    cost_cur = sum(s.search.cost for s in cur)
    q = swap_leg_params(p)
    alt = []
    for name in LEGS:
        q, sf = fit_stage(prepared, skeleton, q, name, config, want_samples=want_samples, reference=reference)
        alt.append(sf)
    if sum(s.search.cost for s in alt) < cost_cur * (1.0 - config.search.swap_legs_margin):
        keep = [s for s in stages if s not in cur]
        return q, keep + alt
    return p, stages


def legs_close(p, skeleton, config) -> bool:
    """Whether the pose's knees or ankles are closer than ``SearchConfig.swap_legs_within``
    (always, if None): legs far apart are not confused."""
    within = config.search.swap_legs_within
    if within is None:
        return True
    return bool(legs_apart(p, skeleton) < within)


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
        config = config.updated(objective={"plant": ()})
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
    names = config.search.stages
    for name in names:
        p, sf = fit_stage(prepared, skeleton, p, name, config, want_samples=want_samples, reference=reference)
        seconds[name] = sf.seconds
        stages.append(sf)
        if not sf.views_used:
            warnings.append(f"stage {name}: no view shows its limb; kept the start values")
    if config.search.swap_legs and set(LEGS) <= set(names) and legs_close(p, skeleton, config):
        p, stages = _try_leg_swap(prepared, skeleton, p, stages, config, want_samples, reference)
    cost = float(sum(s.search.cost for s in stages[-len(names):]))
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
