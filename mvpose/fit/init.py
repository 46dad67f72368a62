"""Automatic initialisation in the first frame (paper section 2, "Initialisation").

The person is assumed to stand upright. From the 2D keypoints of the views (silhouette top,
centroid, feet; skin ellipses of the face and hands) robust 3D points are triangulated (views
missing a keypoint are skipped, inconsistent views rejected by trying view subsets), the body
height is estimated from the silhouette top, the default skeleton is scaled to it, and the pose
is started standing at the triangulated root. The person's facing direction cannot be told from
silhouettes alone (front / back and left / right are ambiguous), so several yaw hypotheses are
each fitted on the whole frame and the one with the lowest cost is kept. With
``InitConfig.face`` (the robust preset) the facing is first estimated from the face skin
(:func:`facing_from_face`: a view facing the person sees the face, one behind sees hair) and only
a few yaws around it are fitted; the 8 directions are the fallback when the face cannot tell.

The pose operations it uses (starts, reflections, facing) are in :mod:`mvpose.fit.poses`.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np

from ..cameras import Rig
from ..features.silhouette import body_keypoints
from ..features.types import ViewFeatures
from ..skeleton import JOINT_INDEX, Skeleton, forward_kinematics, standing_params
from .poses import (CROWN, FACING_COS, FACING_MIN_TRAVEL, FACING_WINDOW_S, LIMB_STARTS, facing, limb_start,
                    other_side, params_from_joints, reflected_params, travel_direction, walks_backwards)
from .config import FitConfig
from .stages import fit_frame, predicted_joints_2d

__all__ = ["Initialisation", "initialise", "robust_triangulate", "triangulate_keypoints", "estimate_height",
           "facing_from_face", "limb_multistart", "feet_score", "LIMB_STARTS", "FEET_COST_MARGIN", "FACE_SPREAD_DEG",
           "LIMB_SEARCH_KEEP",
           # the pose operations of mvpose.fit.poses that the initialisation uses, under their old home
           "CROWN", "FACING_COS", "FACING_MIN_TRAVEL", "FACING_WINDOW_S", "facing", "other_side",
           "params_from_joints", "reflected_params", "travel_direction", "walks_backwards"]


@dataclass(frozen=True, eq=False)
class Initialisation:
    """Result of :func:`initialise`.

    params: (29,) starting pose; skeleton: the scaled skeleton; joints: (15, 3) metres (FK of
    params); info: diagnostics (height, triangulated keypoints, per-hypothesis costs, chosen
    yaw, the FrameFit of the chosen hypothesis under ``"fit"``).
    """

    params: np.ndarray
    skeleton: Skeleton
    joints: np.ndarray
    info: dict = field(default_factory=dict)


def robust_triangulate(rig: Rig, uv: np.ndarray, max_error: float = 15.0) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate one point from the views that see it, rejecting inconsistent views.

    Parameters
    ----------
    rig : Rig
    uv : (C, 2) pixels per view, NaN where the view has no keypoint.
    max_error : reprojection error (px) above which a view counts as an outlier.

    Returns
    -------
    X : (3,) metres (NaN if fewer than two consistent views); inliers : (C,) bool.
    """
    uv = np.asarray(uv, float).reshape(len(rig), 2)
    ok = np.all(np.isfinite(uv), axis=1)
    views = np.flatnonzero(ok)
    best = (np.full(3, np.nan), np.zeros(len(rig), bool), np.inf)
    for k in range(len(views), 1, -1):
        for sub in itertools.combinations(views, k):
            m = np.zeros(len(rig), bool)
            m[list(sub)] = True
            X = rig.triangulate(uv[:, None, :], valid=m[:, None])[0]
            if not np.all(np.isfinite(X)):
                continue
            err = rig.reprojection_error(X[None], uv[:, None, :])[:, 0]
            e = float(np.max(err[m]))
            if e <= max_error and (m.sum() > best[1].sum() or (m.sum() == best[1].sum() and e < best[2])):
                best = (X, m, e)
        if best[1].sum() >= k:
            break
    return best[0], best[1]


def _kp(vf: ViewFeatures, name: str):
    d = {**body_keypoints(vf.silhouette), **vf.skin.joints}
    v = d.get(name)
    return None if v is None else np.asarray(v, float)


def triangulate_keypoints(features: Sequence[ViewFeatures], rig: Rig, names: Sequence[str] = ("root", "head_top", "head", "neck"),
                          max_error: float = 15.0) -> dict[str, np.ndarray]:
    """Triangulate named keypoints seen in several views: name -> (3,) metres (missing if < 2 views)."""
    sub = rig.select([vf.camera for vf in features])
    out = {}
    for n in names:
        uv = np.full((len(features), 2), np.nan)
        for c, vf in enumerate(features):
            p = _kp(vf, n)
            if p is not None:
                uv[c] = p
        X, inl = robust_triangulate(sub, uv, max_error)
        if np.all(np.isfinite(X)):
            out[n] = X
    return out


def estimate_height(features: Sequence[ViewFeatures], rig: Rig, floor_z: float = 0.0) -> float:
    """Body height (m) from the silhouette tops: triangulated crown above the floor.

    Falls back to intersecting each view's top ray with the vertical line through the
    triangulated root when the tops do not triangulate consistently.
    """
    kp = triangulate_keypoints(features, rig, ("head_top", "root"), max_error=25.0)
    if "head_top" in kp:
        return float(kp["head_top"][2] - floor_z)
    if "root" not in kp:
        raise ValueError("cannot estimate the body height: no view pair sees the silhouette top and root")
    zs = []
    for vf in features:
        p = _kp(vf, "head_top")
        if p is None:
            continue
        o, d = rig[vf.camera].ray(p[None])
        d = d[0]
        # closest point of the ray to the vertical line through the root
        r = kp["root"]
        h = np.hypot(*(r[:2] - o[:2]))
        dh = np.hypot(d[0], d[1])
        t = h / max(dh, 1e-9)
        zs.append(o[2] + t * d[2])
    return float(np.median(zs) - floor_z)


def facing_from_face(features: Sequence[ViewFeatures], rig: Rig, head: np.ndarray) -> float | None:
    """The person's yaw (radians) from the face skin, or None if it cannot tell.

    A view facing the person's front sees the face (a large skin region at the head), one
    behind sees hair and at most the neck. Each view's face-ellipse area, scaled to metric by
    its depth ((z / f)^2; 0 when the view has no face ellipse), is modelled as
    ``a_c = alpha + u . d_c`` with ``d_c`` the horizontal unit direction from the head to camera
    ``c``; with three or more views the least-squares ``u`` points where the face looks. None
    with fewer than three views or a fit that does not grow towards the front.
    """
    rows, a = [], []
    for vf in features:
        cam = rig[vf.camera]
        faces = [float(e.area) for e in vf.skin.ellipses if getattr(e, "role", "") == "face"]
        area = max(faces) if faces else 0.0
        z = float(cam.depth(np.asarray(head, float)[None])[0])
        if not np.isfinite(z) or z <= 0:
            continue
        C = -cam.R.T @ cam.t
        d = C[:2] - head[:2]
        n = np.linalg.norm(d)
        if n < 1e-6:
            continue
        rows.append([1.0, d[0] / n, d[1] / n])
        a.append(area * (z / cam.K[0, 0]) ** 2)
    if len(rows) < 3 or max(a) <= 0:
        return None
    sol, *_ = np.linalg.lstsq(np.asarray(rows), np.asarray(a), rcond=None)
    u = sol[1:]
    if np.linalg.norm(u) < 0.1 * max(a):
        return None
    return float(np.arctan2(-u[0], u[1]))  # rest faces +Y: facing (-sin yaw, cos yaw)


def limb_multistart(features: Sequence[ViewFeatures], rig: Rig, skeleton: Skeleton, ff, config: FitConfig,
                    stages: Sequence[str] = tuple(LIMB_STARTS), reference=None, refit: bool = True):
    """The frame fit ``ff`` with each limb stage also searched from the :data:`LIMB_STARTS`
    (everything else held at ``ff``'s result); a start is kept when its stage costs less. Returns
    a FrameFit of the improved pose: refitted once in full from it, or with ``refit=False`` with
    the improved stages' results put in place of the old ones."""
    from .objective import prepare_frame
    from .stages import fit_stage

    p = np.asarray(ff.params, float).copy()
    pose_2d = {vf.camera: predicted_joints_2d(p, skeleton, rig[vf.camera]) for vf in features}
    prepared = prepare_frame(features, rig, config.objective, pose_2d=pose_2d)
    stage_cost = {s.name: s.search.cost for s in ff.stages}
    better: dict = {}
    changed = False
    for stage, starts in LIMB_STARTS.items():
        if stage not in stages or stage not in stage_cost or stage not in config.search.stages:
            continue
        for st in starts:
            q = limb_start(p, stage, st)
            q2, sf = fit_stage(prepared, skeleton, q, stage, config, want_samples=False, reference=reference)
            if sf.search.cost < stage_cost[stage]:
                stage_cost[stage], p, changed = sf.search.cost, q2, True
                better[stage] = sf
    if not changed:
        return ff
    if not refit:
        stages_ = tuple(better.get(st.name, st) for st in ff.stages)
        return replace(ff, params=p, joints=forward_kinematics(p, skeleton), stages=stages_,
                       cost=float(sum(st.search.cost for st in stages_)),
                       warnings=ff.warnings + (f"{', '.join(better)}: a wider search found a better fit",))
    return fit_frame(features, rig, skeleton, p, config=config, frame=ff.frame, want_samples=False, reference=reference)


#: the feet test (:func:`feet_score`) picks among hypotheses within this fraction of the best cost
FEET_COST_MARGIN = 0.05
#: with ``InitConfig.face``: the yaws fitted around the face's (degrees)
FACE_SPREAD_DEG = (-45.0, -15.0, 0.0, 15.0, 45.0)
#: with ``InitConfig.limb_starts``: the limbs of this many best hypotheses (and their
#: reflections) are searched from :data:`mvpose.fit.poses.LIMB_STARTS`
LIMB_SEARCH_KEEP = 2


def feet_score(joints: np.ndarray, features: Sequence[ViewFeatures], rig: Rig, *, toe=(0.06, 0.18),
               heel=(-0.15, -0.07), n: int = 5) -> float:
    """How well a pose's facing agrees with the silhouettes' feet: feet point forwards, so in
    every view the silhouette should cover the floor just ahead of each ankle (``toe``, metres
    along the facing) and not behind it (``heel``). Sum over views and feet of the inside
    fraction of ``n`` points ahead less that behind (near the floor, under the ankle)."""
    J = np.asarray(joints, float)
    f = np.append(facing(J), 0.0)
    ts = np.linspace(*toe, n)
    hs = np.linspace(*heel, n)
    total = 0.0
    for vf in features:
        cam = rig[vf.camera]
        m = vf.silhouette.mask
        if m is None or not np.any(m):
            continue
        H, W = m.shape
        for a in ("left_ankle", "right_ankle"):
            A = J[JOINT_INDEX[a]].copy()
            A[2] = max(A[2] - 0.03, 0.02)
            for t, w in ((ts, 1.0), (hs, -1.0)):
                uv = cam.project(A[None] + t[:, None] * f[None])
                x, y = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
                ok = (x >= 0) & (x < W) & (y >= 0) & (y < H)
                inside = np.zeros(len(t), bool)
                inside[ok] = m[y[ok], x[ok]]
                total += w * float(inside.mean())
    return total


# --------------------------------------------------------------------------------------------
def initialise(features: Sequence[ViewFeatures], rig: Rig, *, config: FitConfig = FitConfig(),
               yaws: Sequence[float] | None = None, skeleton: Skeleton | None = None,
               relabel: Callable | None = None, floor_z: float = 0.0,
               lengths: dict[str, float] | None = None) -> Initialisation:
    """Initialise the first frame with no pose given.

    Parameters
    ----------
    features : list of ViewFeatures (one per view of the first frame).
    rig : Rig (must contain the views' cameras).
    config : FitConfig used to fit each yaw hypothesis.
    yaws : yaw hypotheses (radians); default 8 directions 45 degrees apart.
    skeleton : use these bone lengths instead of the height-scaled default.
    lengths : with no ``skeleton``, bones whose lengths are given (a static trial's,
        :func:`mvpose.fit.proportions.limb_lengths`) on the height-scaled default.
    relabel : optional ``relabel(vf, prior: dict joint -> (2,)) -> ViewFeatures`` applied per
        hypothesis before fitting it (the left / right labelling depends on the hypothesis).
    floor_z : floor height, metres.

    Returns
    -------
    Initialisation
        ``params`` are the fitted parameters of the best hypothesis (so the first frame's fit is
        already done: ``info["fit"]`` holds its FrameFit), ``info["start_params"]`` the standing
        pose it started from.
    """
    info: dict = {}
    if config.init.rest_prior is not None:
        config = config.updated(objective={"rest_prior": config.init.rest_prior})
    height = estimate_height(features, rig, floor_z)
    info["height"] = height
    sk = skeleton if skeleton is not None else Skeleton.default(float(np.clip(height / CROWN, 1.0, 2.4))).with_lengths(lengths)
    kp = triangulate_keypoints(features, rig, ("root", "head_top", "head", "neck", "left_hand", "right_hand",
                                               "hand_a", "hand_b", "foot_a", "foot_b"))
    info["keypoints"] = kp
    if "root" in kp:
        root = kp["root"]
    elif "head_top" in kp:
        root = kp["head_top"] - np.array([0, 0, 0.42 * height])
    else:
        raise ValueError("cannot initialise: neither the silhouette centroid nor its top triangulates in two views")
    if yaws is None:
        face_yaw = None
        if config.init.face:
            head = kp.get("head", kp.get("head_top"))
            face_yaw = facing_from_face(features, rig, head if head is not None else root + [0, 0, 0.6])
        info["face_yaw"] = face_yaw
        if face_yaw is not None:  # the face tells front from back: a few yaws around it
            yaws = [face_yaw + np.deg2rad(d) for d in FACE_SPREAD_DEG]
        else:
            yaws = list(np.deg2rad(np.arange(0, 360, 45)))
    yaws = list(yaws)
    hyps = []
    for yaw in yaws:
        p0 = standing_params(sk, floor_z=floor_z, xy=root[:2], yaw=float(yaw))
        feats = features
        if relabel is not None:
            feats = [relabel(vf, predicted_joints_2d(p0, sk, rig[vf.camera])) for vf in features]
        ff = fit_frame(feats, rig, sk, p0, config=config, frame=0, want_samples=False)
        hyps.append((ff.cost, float(yaw), p0, ff))
    info["hypotheses"] = [(float(np.rad2deg(y)), c) for c, y, _, _ in hyps]
    if config.init.limb_starts:
        # a real first frame is mid-motion: the limbs searched from other starts too (arms
        # raised either way, either leg forward), the LIMB_SEARCH_KEEP best hypotheses
        best = sorted(hyps, key=lambda h: h[0])[:LIMB_SEARCH_KEEP]
        # ... and each one's reflection (facing the other way): front / back is what a
        # standing start gets wrong most easily
        near = lambda a, b: abs((a - b + np.pi) % (2 * np.pi) - np.pi) < 0.3  # noqa: E731
        for c, yaw, p0, ff in list(best):
            back = [h for h in hyps if near(h[1], yaw + np.pi)]
            if back and not any(near(b[1], back[0][1]) for b in best):
                best.append(back[0])
        redo = []
        for c, yaw, p0, ff in best:
            feats = features
            if relabel is not None:
                feats = [relabel(vf, predicted_joints_2d(p0, sk, rig[vf.camera])) for vf in features]
            # refitted in full from the improved limbs (putting them in place alone, as while
            # tracking, can leave a first frame turned round: tests/test_real.py)
            ff2 = limb_multistart(feats, rig, sk, ff, config)
            redo.append((ff2.cost, yaw, p0, ff2))
        hyps = hyps + redo
        info["limb_multistart"] = [(float(np.rad2deg(y)), c) for c, y, _, _ in redo]
    cost, yaw, p0, ff = min(hyps, key=lambda h: h[0])
    if config.init.feet:
        # silhouettes hardly tell front from back: among the hypotheses that explain them about
        # as well as the best, the one whose feet point where the silhouettes' feet do
        close = [h for h in hyps if h[0] <= cost * (1.0 + FEET_COST_MARGIN)]
        scores = [(feet_score(h[3].joints, features, rig), -h[0], k) for k, h in enumerate(close)]
        info["feet"] = [(float(np.rad2deg(close[k][1])), close[k][0], sc) for sc, _, k in scores]
        cost, yaw, p0, ff = close[max(scores)[2]]
    info["yaw"] = yaw
    info["fit"] = ff
    info["start_params"] = p0
    return Initialisation(ff.params.copy(), sk, ff.joints.copy(), info)
