"""Typed results of the skeleton fitting (paper sections 4-6)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..skeleton import BONES

_BONE_CHILD = {b.name: b.child for b in BONES}


@dataclass(frozen=True, eq=False)
class NelderMeadResult:
    """A Nelder-Mead search with every iteration exposed.

    x: (n,) best vertex; cost: its value; simplices: (I, n+1, n) the simplex after each
    iteration, vertices sorted best first; costs: (I, n+1) their values; steps: (I,) the kind of
    step each iteration took ("reflect", "expand", "contract_outside", "contract_inside",
    "shrink"); n_evals: objective evaluations; converged: stopped by the diameter tolerance.
    """

    x: np.ndarray
    cost: float
    simplices: np.ndarray
    costs: np.ndarray
    steps: tuple[str, ...]
    n_evals: int
    converged: bool

    @property
    def n_iterations(self) -> int:
        return int(self.simplices.shape[0])


@dataclass(frozen=True, eq=False)
class BoneSamples:
    """The objective's view of one bone at the final iteration, in one camera.

    points: (N, 2) sample points on the projected bone; d1, d2: (N,) distances to the nearest
    point of side 1 and side 2; nearest1, nearest2: (N, 2) those nearest boundary points.
    """

    camera: str
    bone: str
    points: np.ndarray
    d1: np.ndarray
    d2: np.ndarray
    nearest1: np.ndarray
    nearest2: np.ndarray


@dataclass(frozen=True, eq=False)
class StageFit:
    """One stage of the hierarchical search (Fig. 7).

    name: "torso", "head", "left_arm", ...; bones: bones it fits; param_index: indices into the
    29-vector it optimised; search: the Nelder-Mead trace (over those parameters only);
    samples: final-iteration samples per (camera, bone); views_used: cameras whose features
    entered the objective; base: (29,) the pose the search varied (its entries outside
    ``param_index`` are what the stage held fixed; the recorder draws the trace from it).
    """

    name: str
    bones: tuple[str, ...]
    param_index: tuple[int, ...]
    search: NelderMeadResult
    samples: tuple[BoneSamples, ...]
    views_used: tuple[str, ...]
    seconds: float
    base: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class FrameFit:
    """The fit of one frame.

    params: (29,) final parameters; joints: (15, 3) metres; init_params / init_joints: where the
    search started (the initialisation in frame 0, the previous frame's result later);
    stages: per-stage traces in the order run; seconds: per-stage wall time; cost: the sum of
    the stages' final objective values (pixels; NaN if unknown); quality: the fit's self-check
    without ground truth (:class:`FitQuality`, set by the tracker; None if not
    computed).
    """

    frame: int
    params: np.ndarray
    joints: np.ndarray
    init_params: np.ndarray
    init_joints: np.ndarray
    stages: tuple[StageFit, ...]
    seconds: dict[str, float] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    cost: float = float("nan")
    quality: object = None


@dataclass(frozen=True, eq=False)
class FitQuality:
    """The self-check of one frame's fit.

    frame: the frame number. iou: camera -> IoU of the projected body model with the silhouette
    (NaN for a view with an empty silhouette). cost_per_sample: stage name -> final cost / number
    of samples (pixels), for the stages that saw their limb in some view (a stage that saw it in
    none has only its priors' cost, which is not per sample). mean / min: over the views with a finite IoU (NaN if none).
    explained: camera -> the fraction of the silhouette the body model covers. parts: bone name
    -> the fraction of the bone's capsule inside the silhouettes, over the views that show it
    (NaN if none does). score: the mean of the mean ``explained`` and the mean of ``parts`` (NaN
    when unknown).
    """

    frame: int
    iou: dict[str, float]
    cost_per_sample: dict[str, float] = field(default_factory=dict)
    mean: float = float("nan")
    min: float = float("nan")
    explained: dict[str, float] = field(default_factory=dict)
    parts: dict[str, float] = field(default_factory=dict)
    score: float = float("nan")

    def joint_parts(self) -> dict[str, float]:
        """:attr:`parts` keyed by the joint each bone ends in (every joint but the pelvis: the
        shin's is the ankle, the forearm's the hand, the torso's the neck)."""
        return {_BONE_CHILD[b]: v for b, v in self.parts.items()}
