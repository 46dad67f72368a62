"""How well a fitted pose explains the views, without ground truth (the fit's self-check).

Users of real footage have no ground truth; this is the figure they read. Two measures per
frame:

``iou`` (per view)
    The intersection over union of the body model -- the skeleton's bones as capsules
    (:data:`mvpose.fit.objective.OUTLINE_RADII`, fractions of the body height, projected at each
    bone's depth) -- with the view's silhouette mask, on a coarse grid (``grid`` cells along the
    longer side of the box holding both) for speed. A pose that puts a limb where the silhouette
    has none, or leaves part of the silhouette unexplained, scores lower. With generic capsule
    radii a perfect pose scores about 0.7-0.8, not 1.
``explained`` (per view) and ``parts`` (per bone, pooled over the views)
    The two sides of the IoU, apart: the fraction of the silhouette the body model covers
    (a limb the model does not put where the silhouette shows one leaves part of it
    unexplained), and per bone the fraction of its capsule that lies inside the silhouettes (a
    bone placed off the silhouette in some view). The whole-body IoU barely moves when one limb
    is lost (0.72-0.78 through frames 100 mm off on real footage); these name the part.
``score`` (per frame)
    The self-check's one figure: the mean of the views' ``explained`` and the bones' mean
    ``parts``, 0-1 (higher is better). Both halves are fractions of the same grid, so the score
    has no tuned weight. Its Spearman rank correlation with the true per-frame error is the
    benchmark ``mvpose bench --suite`` reports (docs/benchmarks.md).
``cost_per_sample`` (per stage)
    Each stage's final objective value divided by the number of bone samples it was computed
    over (``n_samples`` x bones x views used): pixels per sample, comparable across rigs and
    stages with different numbers of views and bones. A jump flags a limb the fit lost.

:func:`fit_quality` is a pure function of the features, the rig, the skeleton and the pose;
:func:`summarise` pools a run's frames into the summary's ``fit_quality`` key.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..cameras import Rig
from ..features.types import ViewFeatures
from ..skeleton import BONES, JOINT_INDEX, Skeleton, forward_kinematics
from .objective import OUTLINE_RADII
from .types import FitQuality

_SEG_A = np.array([JOINT_INDEX[b.parent] for b in BONES])
_SEG_B = np.array([JOINT_INDEX[b.child] for b in BONES])
_RADII = np.array([OUTLINE_RADII[b.name] for b in BONES])
#: bone name -> the joint it ends in
BONE_CHILD = {b.name: b.child for b in BONES}


@dataclass(frozen=True, eq=False)
class ViewAgreement:
    """How the body model and one view's silhouette agree, on a grid of cells: ``iou``,
    ``explained`` (silhouette cells the model covers / silhouette cells), ``inside`` (bones,)
    the cells of each bone's capsule inside the silhouette and ``cells`` (bones,) its cells."""

    iou: float
    explained: float
    inside: np.ndarray
    cells: np.ndarray


def model_mask(camera, joints: np.ndarray, height: float, points: np.ndarray) -> np.ndarray:
    """Which pixels ``points`` (P, 2) the capsule body model of ``joints`` (15, 3) covers in ``camera``."""
    return np.any(bone_masks(camera, joints, height, points), axis=1)


def bone_masks(camera, joints: np.ndarray, height: float, points: np.ndarray) -> np.ndarray:
    """(P, bones) which pixels ``points`` (P, 2) each bone's capsule covers in ``camera`` (a
    bone behind the camera or off the projection covers none)."""
    J = np.asarray(joints, float)
    A, B = J[_SEG_A], J[_SEG_B]
    uv = camera.project(np.concatenate([A, B]))
    z = camera.depth(0.5 * (A + B))
    n = len(A)
    a, b = uv[:n], uv[n:]
    ok = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1) & (z > 1e-3)
    out = np.zeros((len(points), n), bool)
    if not ok.any():
        return out
    r = camera.K[0, 0] * _RADII[ok] * height / z[ok]
    a, b = a[ok], b[ok]
    ab = b - a
    den = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-9)
    aqx = points[:, 0:1] - a[None, :, 0]
    aqy = points[:, 1:2] - a[None, :, 1]
    t = np.clip((aqx * ab[None, :, 0] + aqy * ab[None, :, 1]) / den[None], 0.0, 1.0)
    d = np.hypot(aqx - t * ab[None, :, 0], aqy - t * ab[None, :, 1])
    out[:, ok] = d <= r[None]
    return out


def silhouette_iou(vf: ViewFeatures, camera, joints: np.ndarray, height: float, grid: int = 80) -> float:
    """IoU of the projected body model with ``vf``'s silhouette, on a grid of about ``grid``
    cells along the longer side of the box around both (NaN if the silhouette is empty)."""
    agreement = view_agreement(vf, camera, joints, height, grid)
    return agreement.iou if agreement is not None else float("nan")


def view_agreement(vf: ViewFeatures, camera, joints: np.ndarray, height: float, grid: int = 80) -> ViewAgreement | None:
    """:class:`ViewAgreement` of the projected body model with ``vf``'s silhouette, on a grid
    of about ``grid`` cells along the longer side of the box around both (None if the
    silhouette is empty; an IoU of 0 when the box is empty)."""
    mask = vf.silhouette.mask
    H, W = mask.shape
    cont = np.asarray(vf.silhouette.contour, float).reshape(-1, 2)
    if vf.silhouette.area == 0 or not len(cont):
        return None
    J = np.asarray(joints, float)
    uv = camera.project(J)
    uv = uv[np.all(np.isfinite(uv), axis=1)]
    pts = np.concatenate([cont, uv]) if len(uv) else cont
    pad = 0.1 * max(np.ptp(cont[:, 0]), np.ptp(cont[:, 1]), 1.0)
    x0, y0 = np.maximum(pts.min(axis=0) - pad, 0)
    x1, y1 = np.minimum(pts.max(axis=0) + pad, [W - 1, H - 1])
    if x1 <= x0 or y1 <= y0:
        return ViewAgreement(0.0, 0.0, np.zeros(len(BONES)), np.zeros(len(BONES)))
    step = max(x1 - x0, y1 - y0) / float(grid)
    xs = np.arange(x0 + 0.5 * step, x1, step)
    ys = np.arange(y0 + 0.5 * step, y1, step)
    gx, gy = np.meshgrid(xs, ys)
    P = np.stack([gx.ravel(), gy.ravel()], axis=1)
    sil = mask[np.clip(np.rint(P[:, 1]).astype(int), 0, H - 1), np.clip(np.rint(P[:, 0]).astype(int), 0, W - 1)]
    bones = bone_masks(camera, J, height, P)
    model = np.any(bones, axis=1)
    union = int(np.count_nonzero(sil | model))
    both = int(np.count_nonzero(sil & model))
    return ViewAgreement(both / union if union else float("nan"), both / max(int(np.count_nonzero(sil)), 1),
                         sil.astype(float) @ bones, bones.sum(axis=0).astype(float))


def fit_quality(features: Sequence[ViewFeatures], rig: Rig, skeleton: Skeleton, params=None, *, joints=None,
                stages: Sequence = (), n_samples: int = 30, frame: int = 0, grid: int = 80) -> FitQuality:
    """The self-check of a pose: per-view silhouette IoU and per-stage cost per sample.

    Parameters
    ----------
    features : the frame's ViewFeatures (one per view).
    rig : Rig holding the views' cameras.
    skeleton : bone lengths and height (the capsule radii scale with ``skeleton.height``).
    params : (29,) pose, or ``joints`` (15, 3) metres directly.
    stages : the fit's StageFit list (for ``cost_per_sample``; the last run of each stage counts).
    n_samples : the objective's samples per bone.
    """
    if joints is None:
        joints = forward_kinematics(np.asarray(params, float), skeleton)
    height = float(skeleton.height) if np.isfinite(skeleton.height) else 1.75
    views = {vf.camera: view_agreement(vf, rig[vf.camera], joints, height, grid) for vf in features}
    iou = {c: (a.iou if a is not None else float("nan")) for c, a in views.items()}
    seen = [a for a in views.values() if a is not None]
    explained = {c: a.explained for c, a in views.items() if a is not None}
    cells = np.sum([a.cells for a in seen], axis=0) if seen else np.zeros(len(BONES))
    inside = np.sum([a.inside for a in seen], axis=0) if seen else np.zeros(len(BONES))
    parts = {b.name: (float(inside[k] / cells[k]) if cells[k] else float("nan")) for k, b in enumerate(BONES)}
    shown = [v for v in parts.values() if np.isfinite(v)]
    score = 0.5 * (float(np.mean(list(explained.values()))) + float(np.mean(shown))) if explained and shown else float("nan")
    cps: dict[str, float] = {}
    for st in stages:
        if not st.views_used:  # no view showed the limb: its cost is the priors' alone, not per sample
            cps.pop(st.name, None)
            continue
        n = max(1, int(n_samples) * max(1, len(st.bones)) * len(st.views_used))
        cps[st.name] = float(st.search.cost) / n
    vals = np.array([v for v in iou.values() if np.isfinite(v)])
    return FitQuality(int(frame), iou, cps, float(vals.mean()) if vals.size else float("nan"),
                      float(vals.min()) if vals.size else float("nan"), explained, parts, score)


def summarise(qualities: Sequence[FitQuality]) -> dict | None:
    """The summary's ``fit_quality``: ``mean`` / ``min`` IoU over all frames and views,
    ``per_camera`` mean IoU, ``per_frame`` mean IoU (in frame order), ``frames`` their numbers,
    ``cost_per_sample`` mean per stage, ``score`` / ``score_min`` the self-check's score over the
    frames and ``score_per_frame``, ``parts`` the mean per joint of the bone ending in it
    (None when nothing was fitted)."""
    qs = [q for q in qualities if q is not None]
    if not qs:
        return None

    def r(x):
        return None if x is None or not np.isfinite(x) else round(float(x), 4)

    allv = [v for q in qs for v in q.iou.values() if np.isfinite(v)]
    cams: dict[str, list[float]] = {}
    stages: dict[str, list[float]] = {}
    for q in qs:
        for c, v in q.iou.items():
            if np.isfinite(v):
                cams.setdefault(c, []).append(v)
        for s, v in q.cost_per_sample.items():
            if np.isfinite(v):
                stages.setdefault(s, []).append(v)
    scores = [q.score for q in qs if np.isfinite(q.score)]
    joints: dict[str, list[float]] = {}
    for q in qs:
        for j, v in q.joint_parts().items():
            if np.isfinite(v):
                joints.setdefault(j, []).append(v)
    return {
        "mean": r(np.mean(allv)) if allv else None,
        "min": r(np.min(allv)) if allv else None,
        "per_camera": {c: r(np.mean(v)) for c, v in cams.items()},
        "per_frame": [r(q.mean) for q in qs],
        "frames": [int(q.frame) for q in qs],
        "cost_per_sample": {s: r(np.mean(v)) for s, v in stages.items()},
        "score": r(np.mean(scores)) if scores else None,
        "score_min": r(np.min(scores)) if scores else None,
        "score_per_frame": [r(q.score) for q in qs],
        "parts": {j: r(np.mean(v)) for j, v in joints.items()},
    }


class FitQualityLog:
    """A per-frame consumer of the run: collects each fit's self-check (``result.fit.quality``)
    and gives the summary's ``fit_quality`` (:func:`summarise`)."""

    def __init__(self):
        self.qualities: list[FitQuality] = []

    def add(self, result) -> None:
        q = getattr(getattr(result, "fit", None), "quality", None)
        if q is not None:
            self.qualities.append(q)

    def figures(self) -> dict | None:
        return summarise(self.qualities)
