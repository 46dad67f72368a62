"""The fitting objective (paper section 4, eqs. 3-4) and its optional improvements.

For bone ``i`` and camera ``c`` the bone is sampled at ``N`` equally spaced 3D points (``N = 100``
in the paper), each projected with :meth:`mvpose.cameras.Camera.project` (so lens distortion is
honoured), and each sample's distance to the nearest point of side 1 and of side 2 of the bone's
limb (:data:`mvpose.parts.BONE_LIMB`) is measured::

    F_{c,i} = | sum_j d1_j - sum_j d2_j |        (4)
    F_i     = sum_c F_{c,i}                      (3)

over the views where the limb is visible (for the arms also where that hand is visible,
:attr:`mvpose.features.types.Skin.hand_visible`). A stage's cost is the sum of ``F_i`` over the
bones it fits. Units: pixels (sum over samples).

One objective, :class:`StageObjective`: each term has its setup (``__init__`` and
:meth:`StageObjective._setup_maps`) and its cost (one method each: ``_side_cost``,
``_samples_cost`` for the sides and ``inside``, ``_anchors_cost``, ``_outline_cost``,
``_limits_cost``, ``_temporal_cost``, ``_rest_cost``), all over the per-frame tables that
:func:`prepare_frame` builds once: the KD-trees of the boundary sides and, when a term needs them
(:func:`uses_maps`), the :class:`DistanceMaps` (side and silhouette distance transforms, anchors,
outline points, stacked over the views). The lookup backend of eq. 4's sides is chosen once per
stage (``lookup``); every other term has one implementation, over the maps.

Options (:class:`ObjectiveConfig`), all off by default so the default **is** the paper's
objective:

``pointwise``
    ``sum_j |d1_j - d2_j|`` instead of ``|sum_j d1_j - sum_j d2_j|``: every sample, not only the
    bone's average, must lie midway between the sides.
``inside``
    weight of a penalty on sample points outside the silhouette: ``inside * sum_j D_out(S_j)``
    with ``D_out`` the distance (px) to the silhouette (channel 0 of the :class:`DistanceMaps`).
``limits``
    weight of a joint-limit penalty: ``limits * N * violation`` (violation in degrees, of the
    stage's parameters against :data:`mvpose.skeleton.JOINT_LIMITS`).
``anchors``
    weight of a weak prior pulling joints towards 2D keypoints of the views (feet, hands from
    the skin ellipses, the crown from the silhouette top, root from the silhouette centroid): ``anchors * N * sum_c rho(e_c)``
    with ``e_c`` the pixel distance of the projected joint to the nearest candidate keypoint and
    ``rho`` a robust (capped) distance.
``min_side_ratio``
    ignore a limb in a view whose shorter boundary side is much shorter than the other (one
    side hidden, e.g. overlapping legs), instead of fitting it against a fragment.
``temporal``
    weight of a weak prior on the change from the predicted pose (the previous frame's, or its
    constant-velocity extrapolation): ``temporal * N * sum_k ((x_k - x_ref_k) / s_k)^2`` with
    ``s = temporal_scale`` (metres for the translation, radians for the angles).
``pointwise_cap``
    with ``pointwise``: each sample's ``|d1 - d2|`` is capped at this many pixels (0 = no cap),
    so a few samples next to a missing stretch of boundary cannot dominate.
``resplit``
    for a limb the features mark invisible in a view (e.g. legs merged in the silhouette) but
    whose contour pixels are labelled, split those pixels into two sides (cut at the pixel
    farthest from the limb's proximal joint as predicted by the start pose) and use them.
``anchor_weights``
    relative weights per anchored joint (overrides :data:`ANCHOR_WEIGHT`; a joint with weight 0
    or missing from the dict is not anchored).
``outline``
    weight of a silhouette-outline term: the model's bones as capsules (radii
    :data:`OUTLINE_RADII`, fractions of the body height, projected at each bone's depth) should
    explain every point of the silhouette's outer contour (``outline_points`` of them per view):
    ``outline * N * 14 * sum_c mean_q min(|dist(q, capsules) - r|, OUTLINE_CAP)``. It makes the
    torso's width in every view -- hence its yaw -- observable. With ``inside`` it is a two-way
    silhouette consistency.
``lookup``
    the backend of eq. 4's sides. ``"tree"`` (default, exact): nearest boundary distances by
    KD-tree queries. ``"dt"``: by bilinear lookups in distance transforms of each side, computed
    once per frame on the silhouette's crop at ``dt_scale`` of the resolution (about 1 px error
    at 0.5), with every view and term of an evaluation batched into a few array operations --
    several times faster. The recorded samples (:meth:`StageObjective.samples`) always come from
    the exact trees.
``rest_prior`` / ``rest_weight``
    a prior pulling parameters towards the rest pose: ``rest_weight * N * sum_k (x_k / s_k)^2``
    over ``rest_prior`` = {parameter name: s_k (radians)}, e.g. the clavicles, which the
    silhouettes barely determine.
``context``
    evaluate in the torso stage also the limbs below it (legs, arms, head) at their current local
    angles, so the torso's yaw and its position along its own axis become observable.
``plant``
    with ``context``: limbs (names of :data:`mvpose.skeleton.CHAINS`, e.g. both arms) that the
    torso stage does not carry rigidly. Their ends (the hands) stay where the start pose has them,
    turned only with the torso's tilt (its turn less the heading, about the start's pelvis), and
    each limb reaches them from the moving shoulder by two-bone IK; the limb's own stage then
    refits it. Carried rigidly, the hands' anchors hold the torso where the start pose had it (a
    torso that sank in one frame cannot rise in the next); planted, they no longer do. Only
    from a tracked start (:func:`mvpose.fit.stages.fit_frame`'s ``tracked``): any other start
    guesses at the hands.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np
from scipy.spatial import cKDTree

from ..cameras import Rig
from ..features.silhouette import body_keypoints, cut_borders, near_border
from ..features.types import ViewFeatures
from ..parts import BONE_LIMB
from ..skeleton import (BONE_INDEX, BONES, CHAINS, JOINT_INDEX, JOINT_LIMITS, STAGES, TORSO_ROTATION, TRANSLATION,
                        TRANSLATION_PARAMS, KinematicPlan, Skeleton, by_name, chain_hinges, forward_kinematics_with_frames,
                        planted_params, rotation_xyz, two_bone_ik)
from . import kernel
from .types import BoneSamples


@dataclass(frozen=True)
class ObjectiveConfig:
    """Options of the objective. The defaults are the paper's objective exactly.

    n_samples: N sample points per bone. pointwise, inside, limits, anchors, context: see the
    module docstring (an anchor's pull saturates at :data:`ANCHOR_CAP` pixels).
    min_side_ratio: a view's limb is ignored if its shorter side has fewer than this fraction of
    the longer side's points (0 = trust the features' visibility flags, the paper's behaviour).
    """

    n_samples: int = 100
    pointwise: bool = False
    inside: float = 0.0
    limits: float = 0.0
    anchors: float = 0.0
    context: bool = False
    min_side_ratio: float = 0.0
    temporal: float = 0.0
    temporal_scale: tuple[float, float] = (0.05, 0.25)
    pointwise_cap: float = 0.0
    resplit: bool = False
    anchor_weights: dict | None = None
    outline: float = 0.0
    outline_points: int = 200
    lookup: str = "tree"
    dt_scale: float = 0.5
    rest_prior: dict | None = None
    rest_weight: float = 0.0
    plant: tuple = ()


#: Keypoint roles for the anchors: joint -> groups of keypoint names that may mark it. The first
#: group with any keypoint present is used; a joint is pulled to the nearest of that group's
#: points (so unassigned pairs such as ``foot_a`` / ``foot_b`` are handled as candidates).
ANCHOR_KEYPOINTS: dict[str, tuple[tuple[str, ...], ...]] = {
    "pelvis": (("root",),),
    "neck": (("neck",),),
    "head": (("head_top",), ("head",)),
    "left_ankle": (("left_foot",), ("foot_a", "foot_b")),
    "right_ankle": (("right_foot",), ("foot_a", "foot_b")),
    "left_hand": (("left_hand",), ("hand_a", "hand_b")),
    "right_hand": (("right_hand",), ("hand_a", "hand_b")),
    "left_elbow": (("left_elbow",), ("elbow_a", "elbow_b")),
    "right_elbow": (("right_elbow",), ("elbow_a", "elbow_b")),
}
#: Relative weight of each anchor (the silhouette centroid is a crude root estimate).
ANCHOR_WEIGHT: dict[str, float] = {"pelvis": 0.3, "neck": 0.0, "head": 1.0, "left_ankle": 1.0, "right_ankle": 1.0,
                                   "left_hand": 1.0, "right_hand": 1.0, "left_elbow": 0.0, "right_elbow": 0.0}


#: Pixel distance at which an anchor's pull saturates, and at which an outline point's gap does.
ANCHOR_CAP = 60.0
OUTLINE_CAP = 30.0

#: Capsule radii of the outline term (fractions of the body height; generic anthropometry).
OUTLINE_RADII: dict[str, float] = {
    "torso": 0.085, "left_hip": 0.07, "right_hip": 0.07, "left_thigh": 0.038, "right_thigh": 0.038,
    "left_shin": 0.027, "right_shin": 0.027, "head": 0.05, "left_clavicle": 0.035, "right_clavicle": 0.035,
    "left_upper_arm": 0.025, "right_upper_arm": 0.025, "left_forearm": 0.02, "right_forearm": 0.02,
}


@dataclass
class ViewData:
    """Per-view, per-frame precomputed data (built once per frame)."""

    camera: object
    trees: dict  # limb -> (tree1, tree2, side1 (K1,2), side2 (K2,2))
    visible: dict  # limb -> bool (limb visible and, for arms, the hand visible)
    anchors: dict  # joint -> (M, 2) candidate pixels
    outline: np.ndarray | None = None  # (Q, 2) silhouette contour points (the outline term)


@dataclass
class PreparedFrame:
    """Everything the objective needs from one frame's features; see :func:`prepare_frame`."""

    views: list[ViewData]
    names: list[str]
    maps: "DistanceMaps | None" = None  # the ``lookup="dt"`` tables
    cap_scale: float = 1.0  # the pixel caps' factor for this frame's resolution (:func:`cap_scale`)


#: The image size (pixels of the shorter side) up to which the pixel caps (``pointwise_cap``,
#: :data:`ANCHOR_CAP`, :data:`OUTLINE_CAP`) hold as they are: they were chosen on images of up
#: to 1080 rows. Above it they grow with the image, so that they cut at the same distance on the
#: body (fixed, they cut at half of it at 3840x2160).
CAP_REFERENCE_PX = 1080.0


def cap_scale(rig: Rig, cameras: Sequence[str]) -> float:
    """The pixel caps' factor for these cameras: their median shorter image side over
    :data:`CAP_REFERENCE_PX`, in steps of a half, never below 1 (so that a calibration's sensor
    window a few pixels larger than the footage, 1088 rows for 1080, changes nothing)."""
    sides = [min(rig[c].size) for c in cameras]
    return max(1.0, round(2.0 * float(np.median(sides)) / CAP_REFERENCE_PX) / 2.0) if sides else 1.0


_LIMBS = sorted(set(BONE_LIMB.values()))
#: channel of each limb side in :class:`DistanceMaps` (channel 0: distance to the silhouette)
_CHANNEL = {limb: (1 + 2 * k, 2 + 2 * k) for k, limb in enumerate(_LIMBS)}
_BIG = 1e4


@dataclass
class DistanceMaps:
    """Per-frame tables of the ``lookup="dt"`` objective, stacked over the views.

    maps: (V, C, Hm, Wm) float32 full-resolution pixel distances on each view's crop at
    ``scale`` (channel 0: to the silhouette, 0 inside; then side 1 and side 2 of each limb in
    :data:`_LIMBS` order); origin (V, 2) the crop's top-left pixel; size (V, 2) its (w, h) in map
    cells; the stacked pinhole projection (A (V, 3, 3), b (V, 3)) and depth (Rz (V, 3), tz (V,))
    when no camera has lens distortion; focal (V,); anchors (V, J, K, 2) candidate pixels per
    :data:`ANCHOR_KEYPOINTS` joint (NaN padded); outline (V, Q, 2) and outline_w (V, Q) (1/count,
    0 for padding).
    """

    maps: np.ndarray
    scale: float
    origin: np.ndarray
    size: np.ndarray
    cams: list
    A: np.ndarray | None
    b: np.ndarray | None
    Rz: np.ndarray
    tz: np.ndarray
    focal: np.ndarray
    anchors: np.ndarray
    outline: np.ndarray
    outline_w: np.ndarray

    def __post_init__(self):
        # the outline's x and y apart, (V, 1, Q) each: the layout of _seg_dist_vs
        self.outline_x = np.ascontiguousarray(self.outline[:, None, :, 0])
        self.outline_y = np.ascontiguousarray(self.outline[:, None, :, 1])

    def outline_gap(self, a: np.ndarray, b: np.ndarray, r: np.ndarray) -> np.ndarray:
        """(V, Q): each outline point's least distance to the capsules a -> b (V, S, 2) of radii r
        (V, S) (negative inside one)."""
        d = _seg_dist_vs(self.outline_x, self.outline_y, a, b)
        d -= r[:, :, None]
        return np.minimum.reduce(d, axis=1)

    def project(self, X: np.ndarray):
        """(M, 3) -> uv (V, M, 2) (NaN behind a camera), z (V, M)."""
        z = X @ self.Rz.T + self.tz  # (M, V)
        z = z.T
        if self.A is None:
            uv = np.stack([c.project(X) for c in self.cams])
            return uv, z
        H = X[None] @ self.A + self.b[:, None, :]
        w = H[..., 2:3]
        if np.minimum.reduce(w, axis=None) > 1e-9:  # (NaN: the comparison fails, the general path below)
            return H[..., :2] / w, z
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = H[..., :2] / w
        uv[~(w[..., 0] > 1e-9)] = np.nan
        return uv, z

    def table(self, view: np.ndarray, channels) -> tuple:
        """Per-point constants of :meth:`lookup_table` for fixed views ``view`` (P,) and
        ``channels`` (ints or (P,) ints): precomputed once per stage."""
        V, C, Hm, Wm = self.maps.shape
        view = np.asarray(view, int)
        base = view * (C * Hm * Wm)
        return (self.origin[view, 0].astype(float), self.origin[view, 1].astype(float),
                self.size[view, 0] - 1.001, self.size[view, 1] - 1.001,
                [base + np.asarray(c, int) * (Hm * Wm) for c in channels])

    def lookup_table(self, tab: tuple, uv: np.ndarray) -> list[np.ndarray]:
        """:meth:`lookup` with the per-point constants of :meth:`table`."""
        return self.gather(self.bilinear(tab, uv), tab[4])

    def bilinear(self, tab: tuple, uv: np.ndarray) -> tuple:
        """The per-point terms of a bilinear lookup at ``uv`` (P, 2) with the constants of
        :meth:`table`: (flat offset, fx, fy, 1 - fx, distance outside the crop), each (P,).
        Indexing them selects points: the lookups of a subset need no terms of their own."""
        ox, oy, wl, hl, _ = tab
        s = self.scale
        Wm = self.maps.shape[3]
        gx = (uv[:, 0] - ox) * s
        gy = (uv[:, 1] - oy) * s
        cx = np.minimum(np.maximum(gx, 0.0), wl)
        cy = np.minimum(np.maximum(gy, 0.0), hl)
        extra = (np.abs(gx - cx) + np.abs(gy - cy)) * (1.0 / s)
        ix = cx.astype(np.int64)
        iy = cy.astype(np.int64)
        fx = cx - ix
        fy = cy - iy
        return iy * Wm + ix, fx, fy, 1 - fx, extra

    def gather(self, terms: tuple, bases) -> list[np.ndarray]:
        """Bilinear values for :meth:`bilinear` terms, one (P,) array per channel base."""
        off, fx, fy, gx1, extra = terms
        Wm = self.maps.shape[3]
        take = self.maps.reshape(-1).take
        out = []
        for b in bases:
            i = b + off
            a = take(i) * gx1 + take(i + 1) * fx
            i += Wm
            c = take(i) * gx1 + take(i + 1) * fx
            out.append(a + (c - a) * fy + extra)
        return out

    def lookup(self, view: np.ndarray, uv: np.ndarray, channels) -> list[np.ndarray]:
        """Bilinear values of ``maps`` at full-res pixels ``uv`` (P, 2) of views ``view`` (P,),
        one (P,) array per entry of ``channels`` (each an int or (P,) ints). Outside a crop the
        value at its border plus the distance to it."""
        s = self.scale
        V, C, Hm, Wm = self.maps.shape
        gx = (uv[:, 0] - self.origin[view, 0]) * s
        gy = (uv[:, 1] - self.origin[view, 1]) * s
        cx = np.clip(gx, 0.0, self.size[view, 0] - 1.001)
        cy = np.clip(gy, 0.0, self.size[view, 1] - 1.001)
        extra = (np.abs(gx - cx) + np.abs(gy - cy)) / s
        ix = cx.astype(np.int64)
        iy = cy.astype(np.int64)
        fx = cx - ix
        fy = cy - iy
        base = view * (C * Hm * Wm) + iy * Wm + ix
        flat = self.maps.reshape(-1)
        out = []
        for c in channels:
            i = base + np.asarray(c) * (Hm * Wm)
            a = flat[i] * (1 - fx) + flat[i + 1] * fx
            b = flat[i + Wm] * (1 - fx) + flat[i + Wm + 1] * fx
            out.append(a * (1 - fy) + b * fy + extra)
        return out


class _MapCache:
    """The distance transforms of the last few frames' views, by what they are computed from: a
    frame is prepared once per start the tracker tries (a relabelling changes some limbs' sides,
    never the silhouette), and most of its maps are the same each time. An entry keeps the
    silhouette it belongs to alive, so that the ``id`` in its key cannot be reused meanwhile;
    bounded (the oldest entries go first). The maps are read-only once stored."""

    def __init__(self, size: int = 96):
        self.size = size
        self._entries: dict = {}

    def get(self, key, owner):
        e = self._entries.get(key)
        return None if e is None or e[0] is not owner else e[1]

    def put(self, key, owner, value: np.ndarray) -> np.ndarray:
        value.setflags(write=False)
        self._entries[key] = (owner, value)
        while len(self._entries) > self.size:
            del self._entries[next(iter(self._entries))]
        return value


_MAP_CACHE = _MapCache()


def build_maps(features: Sequence[ViewFeatures], views: list[ViewData], config: ObjectiveConfig,
               caps: float = 1.0) -> DistanceMaps:
    """The :class:`DistanceMaps` of one frame (``lookup="dt"``); ``caps``: the pixel caps' factor."""
    s = float(config.dt_scale)
    pad = max(24.0, float(config.pointwise_cap) * caps)
    V = len(views)
    boxes = []
    for vf, v in zip(features, views):
        pts = [np.asarray(vf.silhouette.contour, float).reshape(-1, 2)]
        pts += [t[2] for t in v.trees.values()] + [t[3] for t in v.trees.values()]
        P = np.concatenate(pts) if sum(len(q) for q in pts) else np.zeros((1, 2))
        lo = np.floor(P.min(0) - pad)
        hi = np.ceil(P.max(0) + pad)
        boxes.append((lo, np.maximum(np.ceil((hi - lo) * s).astype(int) + 2, 4)))
    Wm = max(b[1][0] for b in boxes)
    Hm = max(b[1][1] for b in boxes)
    C = 1 + 2 * len(_LIMBS)
    # Every cell is written once: a view's maps over its crop, _BIG around it and in the
    # channels of the limbs it does not see (np.full first would write the whole array twice).
    maps = np.empty((V, C, Hm, Wm), np.float32)
    for k, (vf, v) in enumerate(zip(features, views)):
        (x0, y0), (w, h) = boxes[k]
        maps[k, :, h:, :] = _BIG
        maps[k, :, :h, w:] = _BIG
        seen = {0} | {c for limb in v.trees for c in _CHANNEL[limb]}
        for c in range(C):
            if c not in seen:
                maps[k, c, :h, :w] = _BIG
        # channel 0: distance to the silhouette
        m = np.asarray(vf.silhouette.mask, bool)
        H, W = m.shape
        xa, ya = int(max(0, x0)), int(max(0, y0))
        xb, yb = int(min(W, x0 + w / s)), int(min(H, y0 + h / s))
        out = np.full((h, w), 255, np.uint8)
        cut = cut_borders(m)
        if any(cut.values()):  # beyond a border the silhouette touches, the body may go on: no penalty
            gx = x0 + (np.arange(w) + 0.5) / s
            gy = y0 + (np.arange(h) + 0.5) / s
            beyond = np.zeros((h, w), bool)
            beyond[:, (gx < 0) if cut["left"] else slice(0)] = True
            beyond[:, (gx >= W) if cut["right"] else slice(0)] = True
            beyond[(gy < 0) if cut["top"] else slice(0), :] = True
            beyond[(gy >= H) if cut["bottom"] else slice(0), :] = True
        else:
            beyond = None
        where = (float(x0), float(y0), int(w), int(h), s)  # the crop: what every map of this view depends on
        key = ("silhouette", id(vf.silhouette), where)
        dt = _MAP_CACHE.get(key, vf.silhouette)
        if dt is None:
            if xb > xa and yb > ya:
                sub = cv2.resize(m[ya:yb, xa:xb].astype(np.uint8) * 255, None, fx=s, fy=s,
                                 interpolation=cv2.INTER_AREA)
                oy, ox = int(round((ya - y0) * s)), int(round((xa - x0) * s))
                hh, ww = min(sub.shape[0], h - oy), min(sub.shape[1], w - ox)
                out[oy:oy + hh, ox:ox + ww] = np.where(sub[:hh, :ww] >= 128, 0, 255).astype(np.uint8)
            if beyond is not None:
                out[beyond] = 0
            dt = cv2.distanceTransform(out, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            dt = _MAP_CACHE.put(key, vf.silhouette, np.divide(dt, s, out=dt))
        maps[k, 0, :h, :w] = dt
        for limb, (_, _, s1, s2) in v.trees.items():
            for c, side in zip(_CHANNEL[limb], (s1, s2)):
                g = np.rint((side - (x0, y0)) * s).astype(int)
                g[:, 0] = np.clip(g[:, 0], 0, w - 1)
                g[:, 1] = np.clip(g[:, 1], 0, h - 1)
                key = ("side", g.tobytes(), where, id(vf.silhouette))
                dt = _MAP_CACHE.get(key, vf.silhouette)
                if dt is None:
                    img = np.full((h, w), 255, np.uint8)
                    img[g[:, 1], g[:, 0]] = 0
                    dt = cv2.distanceTransform(img, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
                    np.divide(dt, s, out=dt)
                    if beyond is not None:  # a limb that leaves the image: its samples beyond it are free
                        dt[beyond] = 0.0
                    dt = _MAP_CACHE.put(key, vf.silhouette, dt)
                maps[k, c, :h, :w] = dt
    cams = [v.camera for v in views]
    A = b = None
    if not any(c.has_distortion for c in cams):
        A = np.stack([c.P[:, :3].T for c in cams])
        b = np.stack([c.P[:, 3] for c in cams])
    Rz = np.stack([c.R[2] for c in cams])
    tz = np.array([c.t[2] for c in cams])
    focal = np.array([c.K[0, 0] for c in cams])
    J = list(ANCHOR_KEYPOINTS)
    K = max([1] + [len(a) for v in views for a in v.anchors.values()])
    anchors = np.full((V, len(J), K, 2), np.nan)
    for k, v in enumerate(views):
        for j, name in enumerate(J):
            a = v.anchors.get(name)
            if a is not None:
                anchors[k, j, : len(a)] = a
    Q = max([1] + [len(v.outline) for v in views if v.outline is not None])
    outline = np.zeros((V, Q, 2))
    ow = np.zeros((V, Q))
    for k, v in enumerate(views):
        if v.outline is not None and len(v.outline):
            outline[k, : len(v.outline)] = v.outline
            ow[k, : len(v.outline)] = 1.0 / len(v.outline)
    return DistanceMaps(maps, s, np.array([bx[0] for bx in boxes]), np.array([bx[1] for bx in boxes]), cams, A, b,
                        Rz, tz, focal, anchors, outline, ow)


_ARM_HAND = {"left_arm": "left_hand", "right_arm": "right_hand"}


def limb_visible(vf: ViewFeatures, limb: str, min_points: int = 3, min_ratio: float = 0.0) -> bool:
    """Whether a limb's two sides are usable in a view (and, for an arm, its hand is visible).

    A limb is unusable if the features mark it invisible, a side has fewer than ``min_points``
    points, or the shorter side has fewer than ``min_ratio`` times the points of the longer one
    (one side hidden, e.g. two legs overlapping).
    """
    s = vf.contour.sides.get(limb)
    if s is None or not s.visible or len(s.side1) < min_points or len(s.side2) < min_points:
        return False
    n1, n2 = len(s.side1), len(s.side2)
    if min(n1, n2) < min_ratio * max(n1, n2):
        return False
    hand = _ARM_HAND.get(limb)
    if hand is not None and not vf.skin.hand_visible.get(hand, True):
        return False
    return True


_LIMB_LABELS = {"left_arm": ("left_arm", "left_hand"), "right_arm": ("right_arm", "right_hand")}
_LIMB_PROXIMAL = {"left_arm": "left_shoulder", "right_arm": "right_shoulder", "left_leg": "left_hip",
                  "right_leg": "right_hip"}


def resplit_sides(vf: ViewFeatures, limb: str, proximal_xy, min_points: int = 8):
    """Two sides of a limb from its labelled contour pixels (see the ``resplit`` option), or None."""
    from ..parts import LIMB_ID
    from ..features.contour import split_sides

    pts = np.asarray(vf.contour.points).reshape(-1, 2)
    lab = np.asarray(vf.contour.labels)
    if len(pts) != len(lab) or len(pts) < 2 * min_points:
        return None
    ids = [LIMB_ID[n] for n in _LIMB_LABELS.get(limb, (limb,))]
    lab = np.where(np.isin(lab, ids), 255, 0).astype(np.uint8)
    s1, s2 = split_sides(pts, lab, 255, proximal_xy)
    if len(s1) < min_points or len(s2) < min_points:
        return None
    return s1, s2


def _unique_points(P: np.ndarray) -> np.ndarray:
    """``np.unique(P, axis=0)`` of a few finite points (N, 2): the distinct rows, sorted by x then
    y (a frame asks this some 25 times a view; numpy's structured-array path took a tenth of
    the frame's preparation)."""
    if len(P) == 1:
        return P.astype(float, copy=True)
    return np.array(sorted(set(map(tuple, P.tolist()))), float).reshape(-1, 2)


def uses_maps(config: ObjectiveConfig) -> bool:
    """Whether the objective needs the frame's :class:`DistanceMaps`: the ``"dt"`` lookup, or
    a term that only the maps serve (inside, anchors, outline)."""
    return config.lookup == "dt" or config.inside > 0 or config.anchors > 0 or config.outline > 0


def prepare_frame(features: Sequence[ViewFeatures], rig: Rig, config: ObjectiveConfig = ObjectiveConfig(),
                  pose_2d: dict | None = None) -> PreparedFrame:
    """Build the KD-trees (one per view, limb and side), distance transforms and anchors.

    Parameters
    ----------
    features : list of ViewFeatures
        One per view; ``vf.camera`` names the camera of ``rig``.
    rig : Rig
    config : ObjectiveConfig
    pose_2d : camera name -> {joint: (2,)} predicted joints (needed by the ``resplit`` option).
    """
    views = []
    limbs = sorted(set(BONE_LIMB.values()))
    for vf in features:
        cam = rig[vf.camera]
        trees, vis = {}, {}
        shape = np.asarray(vf.silhouette.mask).shape[:2]
        cut = cut_borders(vf.silhouette.mask)
        for limb in limbs:
            s = vf.contour.sides.get(limb)
            ok = limb_visible(vf, limb, min_ratio=config.min_side_ratio)
            vis[limb] = ok
            s1 = s2 = None
            if ok:
                s1 = np.asarray(s.side1, float).reshape(-1, 2)
                s2 = np.asarray(s.side2, float).reshape(-1, 2)
            elif config.resplit and limb in _LIMB_PROXIMAL and pose_2d and pose_2d.get(vf.camera):
                hand = _ARM_HAND.get(limb)
                if hand is None or vf.skin.hand_visible.get(hand, True):
                    r = resplit_sides(vf, limb, pose_2d[vf.camera].get(_LIMB_PROXIMAL[limb]))
                    if r is not None:
                        n1, n2 = len(r[0]), len(r[1])
                        if min(n1, n2) >= config.min_side_ratio * max(n1, n2):
                            s1, s2 = r
                            ok = vis[limb] = True
            if ok and any(cut.values()):  # contour pixels on the image border are not the limb's edge
                s1, s2 = s1[~near_border(s1, shape)], s2[~near_border(s2, shape)]
                ok = vis[limb] = len(s1) >= 3 and len(s2) >= 3
            if ok:
                trees[limb] = (cKDTree(s1), cKDTree(s2), s1, s2)
        anchors = {}
        if config.anchors > 0:
            # where the image border cuts the silhouette, its keypoints there are the border's
            kp = body_keypoints(vf.silhouette)
            kp.update({n: q for n, q in vf.skin.joints.items() if not near_border(q, shape)})
            for joint, groups in ANCHOR_KEYPOINTS.items():
                c = []
                for names in groups:
                    c = [np.asarray(kp[n], float) for n in names if n in kp and np.all(np.isfinite(kp[n]))]
                    if c:
                        break
                hand = joint.replace("elbow", "hand")
                if hand in ("left_hand", "right_hand") and not vf.skin.hand_visible.get(hand, True):
                    c = []
                if c:
                    anchors[joint] = _unique_points(np.asarray(c).reshape(-1, 2))
        outline = None
        if config.outline > 0:
            c = np.asarray(vf.silhouette.contour, float).reshape(-1, 2)
            c = c[~near_border(c, shape)]  # where the image cuts the silhouette, no body outline
            if len(c) >= 8:
                k = np.linspace(0, len(c), min(len(c), config.outline_points), endpoint=False).astype(int)
                outline = c[k]
        views.append(ViewData(cam, trees, vis, anchors, outline))
    names = [vf.camera for vf in features]
    caps = cap_scale(rig, names)
    maps = build_maps(features, views, config, caps) if uses_maps(config) else None
    return PreparedFrame(views, names, maps, caps)


# --------------------------------------------------------------------------------------------
# fast forward kinematics over the bones a stage touches
# --------------------------------------------------------------------------------------------
def _tilt(R: np.ndarray) -> np.ndarray:
    """Rotation ``R`` less its twist about the world's vertical (swing-twist decomposition): the
    part of a turn that tilts, without the change of heading."""
    w = 0.5 * math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2]))
    vz = (R[1, 0] - R[0, 1]) / max(4.0 * w, 1e-12)
    yaw = 2.0 * math.atan2(vz, w)
    c, s = math.cos(yaw), math.sin(yaw)
    return R @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


_PELVIS = JOINT_INDEX["pelvis"]


def _sum(a: np.ndarray):
    """``a.sum()`` itself (the same reduction, bit for bit) without its Python wrappers: the
    objective's many sums of small arrays spent more in those than in adding."""
    return np.add.reduce(a, axis=None)


def _descendants(bone_names) -> list[str]:
    out = list(bone_names)
    for b in BONES:
        if b.parent_bone in out and b.name not in out:
            out.append(b.name)
    return [b.name for b in BONES if b.name in out]


class StageObjective:
    """The cost of one stage as a function of that stage's parameters only.

    Parameters
    ----------
    prepared : PreparedFrame
    skeleton : Skeleton
    base_params : (29,) array
        The full parameter vector; the stage's entries are replaced by ``x`` on evaluation.
    stage : str
        Stage name (:data:`mvpose.skeleton.STAGES`).
    param_index : tuple of int
        Indices of ``x`` in the 29-vector.
    config : ObjectiveConfig

    Calling the object with ``x`` (len(param_index),) returns the cost (float, pixels).
    """

    def __init__(self, prepared: PreparedFrame, skeleton: Skeleton, base_params, stage: str, param_index,
                 config: ObjectiveConfig = ObjectiveConfig(), reference=None):
        self.prepared = prepared
        self.reference = None if reference is None else np.asarray(reference, float)[np.asarray(param_index, int)]
        self.ref_scale = np.array([config.temporal_scale[0] if i in TRANSLATION_PARAMS else config.temporal_scale[1]
                                   for i in param_index])
        self.skeleton = skeleton
        self.base = np.asarray(base_params, float).copy()
        self.stage = stage
        self.index = np.asarray(param_index, int)
        self.config = config
        stage_bones = dict(STAGES)[stage]
        if config.context and stage == "torso":
            fitted = [b.name for b in BONES if b.name in BONE_LIMB]
        else:
            fitted = [b for b in stage_bones if b in BONE_LIMB]
        self.fitted = fitted  # bones with an objective term
        self.n = int(config.n_samples)
        self.t = np.linspace(0.0, 1.0, self.n)
        # bones whose frames must be recomputed: the stage's bones and, for context, everything below
        self.moving = _descendants(stage_bones) if (config.context and stage == "torso") else list(stage_bones)
        # fixed frames and joints from the base pose
        self.base_joints, self.base_frames = forward_kinematics_with_frames(self.base, skeleton)
        self.limbs = sorted({BONE_LIMB[b] for b in fitted})
        self.limb_bones = {l: [k for k, b in enumerate(fitted) if BONE_LIMB[b] == l] for l in self.limbs}
        self.limit_idx = [(k, JOINT_LIMITS[i]) for k, i in enumerate(self.index) if i in JOINT_LIMITS]
        rp = by_name(config.rest_prior or {})  # parameter name -> s_k, by index
        self._rest_k = np.array([k for k, i in enumerate(self.index) if int(i) in rp], int)
        self._rest_s = np.array([rp[int(i)] for i in self.index if int(i) in rp], float)
        # anchored joints that this stage moves
        moved_joints = {b.child for b in BONES if b.name in self.moving}
        if stage == "torso":
            moved_joints.add("pelvis")
        aw = ANCHOR_WEIGHT if config.anchor_weights is None else config.anchor_weights
        self.anchor_w = {j: float(aw.get(j, 0.0)) for j in ANCHOR_KEYPOINTS}
        self.anchor_joints = ([j for j in ANCHOR_KEYPOINTS if j in moved_joints and self.anchor_w[j] > 0]
                              if config.anchors > 0 else [])
        self.n_evals = 0
        self._joints_cache: dict[bytes, np.ndarray] = {}  # :meth:`joints`' last results
        self._seg_a = np.array([JOINT_INDEX[b.parent] for b in BONES])
        self._seg_b = np.array([JOINT_INDEX[b.child] for b in BONES])
        h = skeleton.height if np.isfinite(skeleton.height) else 1.75
        self._radii = np.array([OUTLINE_RADII[b.name] * h for b in BONES])
        self._proj = [_projector(v.camera) for v in prepared.views]
        # outline: bones that move in this stage; the fixed ones' distances are computed once
        mv = [k for k, b in enumerate(BONES) if b.name in self.moving]
        if self.stage == "torso":
            mv = list(range(len(BONES))) if config.context else mv
        self._ol_move = np.array(mv, int)
        self._ol_still = np.array([k for k in range(len(BONES)) if k not in set(mv)], int)
        # the parameters' terms: limits, temporal and rest priors
        self._lim_k = np.array([k for k, _ in self.limit_idx], int)
        self._lim_lo = np.array([lh[0] for _, lh in self.limit_idx], float)
        self._lim_hi = np.array([lh[1] for _, lh in self.limit_idx], float)
        # plant: these limbs' ends held in the torso stage, the limbs following by IK
        self._planted = []
        self._plant_chains = tuple(config.plant) if (config.context and stage == "torso") else ()
        if self._plant_chains:
            self._hinges = chain_hinges(self.base, skeleton, self._plant_chains)
            for name, (axis, side) in zip(self._plant_chains, self._hinges):
                c = CHAINS[name]
                self._planted.append((JOINT_INDEX[c.root], JOINT_INDEX[c.mid], JOINT_INDEX[c.end],
                                      self.base_joints[JOINT_INDEX[c.end]].copy(), axis, side,
                                      skeleton.lengths[c.upper], skeleton.lengths[c.lower]))
        # the lookup backend, chosen once: the distance maps (``lookup="dt"``) or the KD-trees
        # for eq. 4's sides; the other image terms always go through the maps
        self.compiled = None
        # the pixel caps at this frame's resolution (PreparedFrame.cap_scale)
        k = prepared.cap_scale
        self.side_cap, self.anchor_cap, self.outline_cap = config.pointwise_cap * k, ANCHOR_CAP * k, OUTLINE_CAP * k
        self._fast = config.lookup == "dt" and prepared.maps is not None
        if prepared.maps is not None:
            self._setup_maps()
        # the same evaluation compiled (mvpose.fit.kernel), where it applies
        self.compiled = kernel.StageKernel(self) if (kernel.AVAILABLE and self._fast) else None

    def _setup_maps(self):
        """Each term's setup over the distance maps: index tables of the batched evaluation."""
        M = self.prepared.maps
        cfg = self.config
        V = len(self.prepared.views)
        n = self.n
        nb = len(self.fitted)
        self._fa = np.array([JOINT_INDEX[BONES[BONE_INDEX[b]].parent] for b in self.fitted], int)
        self._fb = np.array([JOINT_INDEX[BONES[BONE_INDEX[b]].child] for b in self.fitted], int)
        sv, si, c1, c2 = [], [], [], []
        for k, v in enumerate(self.prepared.views):
            for r, b in enumerate(self.fitted):
                limb = BONE_LIMB[b]
                if not v.visible.get(limb, False):
                    continue
                sv.append(np.full(n, k))
                si.append(r * n + np.arange(n))
                a, bb = _CHANNEL[limb]
                c1.append(np.full(n, a))
                c2.append(np.full(n, bb))
        cat = lambda L, dt=int: np.concatenate(L).astype(dt) if L else np.zeros(0, dt)  # noqa: E731
        self._sv, self._si, self._c1, self._c2 = cat(sv), cat(si), cat(c1), cat(c2)
        self._n_groups = len(self._sv) // n if n else 0
        self._in_v = np.repeat(np.arange(V), nb * n)
        self._in_i = np.tile(np.arange(nb * n), V)
        self._tab_sides = M.table(self._sv, (self._c1, self._c2)) if len(self._sv) else None
        self._tab_in = M.table(self._in_v, (0,))
        self._side_k = self._sv * (nb * n) + self._si  # each side point's row among all sample points
        names = list(ANCHOR_KEYPOINTS)
        aj = [names.index(j) for j in self.anchor_joints]
        self._an_idx = np.array([JOINT_INDEX[j] for j in self.anchor_joints], int)
        self._an_c = M.anchors[:, aj] if aj else None  # (V, A, K, 2)
        self._an_w = np.array([self.anchor_w[j] for j in self.anchor_joints], float)
        # outline: the moving bones' ends and focal-scaled radii indexed once; the fixed bones'
        # signed distances, once
        self._ol_fixed_v = None
        if cfg.outline > 0:
            self._ol_a, self._ol_b = self._seg_a[self._ol_move], self._seg_b[self._ol_move]
            self._ol_fr = M.focal[:, None] * self._radii[self._ol_move][None]  # (V, S)
            fx = self._ol_still
            if len(fx):
                A, B = self.base_joints[self._seg_a[fx]], self.base_joints[self._seg_b[fx]]
                uv, z = M.project(np.concatenate([A, B, 0.5 * (A + B)]))
                f = len(fx)
                r = M.focal[:, None] * self._radii[fx][None] / np.maximum(z[:, 2 * f:], 0.1)
                self._ol_fixed_v = M.outline_gap(uv[:, :f], uv[:, f:2 * f], r)

    # -- the terms: each one's cost once, over the distance maps ------------------------------
    def _evaluate_maps(self, x, sides: bool = True) -> float:
        """The cost of ``x`` over the distance maps: every term's points projected at once, then
        each term's cost in order (eq. 4's sides -- unless ``sides`` is False, when the KD-trees
        give them -- inside, anchors, outline, limits, temporal, rest)."""
        M = self.prepared.maps
        cfg = self.config
        n = self.n
        J = self.joints(x)
        parts = []
        nb = len(self.fitted)
        if nb:
            A = J[self._fa]
            B = J[self._fb]
            parts.append((A[:, None, :] + self.t[None, :, None] * (B - A)[:, None, :]).reshape(-1, 3))
        na = len(self._an_idx) if (cfg.anchors > 0 and self._an_c is not None) else 0
        if na:
            parts.append(J[self._an_idx])
        no = len(self._ol_move) if cfg.outline > 0 else 0
        if no:
            A = J[self._ol_a]
            B = J[self._ol_b]
            parts += [A, B, 0.5 * (A + B)]
        total = 0.0
        if parts:
            uv, z = M.project(np.concatenate(parts) if len(parts) > 1 else parts[0])
        off = 0
        if nb:
            for c in self._samples_cost(uv[:, :nb * n].reshape(-1, 2), sides):
                total += c
            off = nb * n
        if na:
            total += self._anchors_cost(uv[:, off:off + na])
            off += na
        if no:
            total += self._outline_cost(uv[:, off:off + no], uv[:, off + no:off + 2 * no], z[:, off + 2 * no:off + 3 * no])
        x = np.asarray(x, float)
        total += self._limits_cost(x)
        total += self._temporal_cost(x)
        total += self._rest_cost(x)
        return total

    def _samples_cost(self, pin: np.ndarray, sides: bool) -> list[float]:
        """The terms over the bones' sample points ``pin`` (V * B * N, 2): eq. 4's sides (with
        a penalty for points behind a camera) and ``inside``, in the order they are added."""
        M = self.prepared.maps
        cfg = self.config
        n = self.n
        out = []
        use_sides = sides and len(self._sv)
        finite = math.isfinite(float(_sum(pin)))
        if cfg.inside > 0 and use_sides and finite:
            # the usual case, in one pass: the bilinear terms of every sample point serve the
            # inside term and, selected, the side terms
            terms = M.bilinear(self._tab_in, pin)
            (din,) = M.gather(terms, self._tab_in[4])
            d1, d2 = M.gather(tuple(t[self._side_k] for t in terms), self._tab_sides[4])
            return [self._side_cost(d1, d2), cfg.inside * float(_sum(din))]
        if use_sides:
            pts = pin.reshape(len(self.prepared.views), -1, 2)[self._sv, self._si]
            if not math.isfinite(float(pts.sum())):
                bad = ~np.all(np.isfinite(pts), axis=1)
                out.append(1e6 * n * float(np.any(bad.reshape(-1, n), axis=1).sum()))
                pts = np.where(bad[:, None], 0.0, pts)
            d1, d2 = M.lookup_table(self._tab_sides, pts)
            out.append(self._side_cost(d1, d2))
        if cfg.inside > 0:
            if not finite:
                ok = np.all(np.isfinite(pin), axis=1)
                out.append(cfg.inside * float(M.lookup(self._in_v[ok], pin[ok], (0,))[0].sum()))
            else:
                out.append(cfg.inside * float(_sum(M.lookup_table(self._tab_in, pin)[0])))
        return out

    def _side_cost(self, d1: np.ndarray, d2: np.ndarray) -> float:
        """Eq. 4 over the side points (pointwise and capped, or per bone and view)."""
        cfg = self.config
        if cfg.pointwise:
            dd = np.abs(d1 - d2)
            if cfg.pointwise_cap > 0:
                dd = np.minimum(dd, self.side_cap)
            return float(_sum(dd))
        return float(np.abs((d1 - d2).reshape(-1, self.n).sum(axis=1)).sum())

    def _anchors_cost(self, u: np.ndarray) -> float:
        """``anchors``: each anchored joint's projection ``u`` (V, A, 2) to its nearest candidate
        keypoint, capped at :data:`ANCHOR_CAP`, weighted per joint."""
        d = self._an_c - u[:, :, None, :]
        e = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
        e = np.fmin.reduce(e, axis=2)  # (V, A): the nearest candidate, NaN where none is (padding, behind)
        ok = np.isfinite(e)
        return self.config.anchors * self.n * float(_sum(np.minimum(np.where(ok, e, 0.0), self.anchor_cap) * self._an_w))

    def _outline_cost(self, a: np.ndarray, b: np.ndarray, zmid: np.ndarray) -> float:
        """``outline``: the moving bones' capsules a -> b (V, S, 2) at depths ``zmid`` (V, S)
        with the still bones' (set up once) against each view's outline points."""
        M = self.prepared.maps
        r = self._ol_fr / np.maximum(zmid, 0.1)
        dmin = M.outline_gap(a, b, r)  # (V, Q)
        if self._ol_fixed_v is not None:
            dmin = np.minimum(dmin, self._ol_fixed_v)
        dmin = np.where(np.isnan(dmin), self.outline_cap, dmin)
        return self.config.outline * self.n * len(BONES) * float(_sum(np.minimum(np.abs(dmin), self.outline_cap) * M.outline_w))

    def _limits_cost(self, x: np.ndarray) -> float:
        """``limits``: degrees outside :data:`mvpose.skeleton.JOINT_LIMITS` of the stage's parameters."""
        if not (self.config.limits > 0 and len(self._lim_k)):
            return 0.0
        xv = x[self._lim_k]
        viol = float(_sum(np.maximum(self._lim_lo - xv, 0)) + _sum(np.maximum(xv - self._lim_hi, 0)))
        return self.config.limits * self.n * math.degrees(viol)

    def _temporal_cost(self, x: np.ndarray) -> float:
        """``temporal``: the change from the reference (predicted) pose, in ``temporal_scale`` units."""
        if not (self.config.temporal > 0 and self.reference is not None):
            return 0.0
        return self.config.temporal * self.n * float(_sum(((x - self.reference) / self.ref_scale) ** 2))

    def _rest_cost(self, x: np.ndarray) -> float:
        """The rest prior: ``rest_prior``'s parameters away from rest, in their own scales."""
        if not (self.config.rest_weight > 0 and len(self._rest_k)):
            return 0.0
        return self.config.rest_weight * self.n * float(_sum((x[self._rest_k] / self._rest_s) ** 2))

    # -- kinematics -------------------------------------------------------------------------
    def params(self, x) -> np.ndarray:
        p = self.base.copy()
        p[self.index] = x
        return p

    def joints(self, x) -> np.ndarray:
        """(15, 3) joints for stage parameters ``x`` (only the stage's subtree is recomputed);
        the last few are remembered (the search's convergence test asks for the joints of points
        just evaluated). Read-only."""
        J = self._joints_cache.get(np.asarray(x, float).tobytes())
        if J is None:
            J = self._joints(x) if self.compiled is None else self.compiled.joints(x)
            self._remember(x, J)
        return J

    def _remember(self, x, J: np.ndarray) -> None:
        cache = self._joints_cache
        if len(cache) >= 4:
            del cache[next(iter(cache))]
        cache[np.asarray(x, float).tobytes()] = J

    def _joints(self, x) -> np.ndarray:
        if self.stage == "torso":
            # the torso is the root bone and its stage changes no other angle: every joint it
            # moves turns rigidly with it about the pelvis
            rigid = getattr(self, "_rigid", None)
            if rigid is None:
                m = self.moved_joints()
                R0 = self.base_frames["torso"]
                rigid = self._rigid = (m, (self.base_joints[m] - self.base_joints[_PELVIS]) @ R0)
            m, L = rigid
            p = self.base.copy()
            p[self.index] = x
            J = self.base_joints.copy()
            R = rotation_xyz(*p[TORSO_ROTATION])
            J[m] = p[TRANSLATION] + L @ R.T
            if self._planted:
                # the ends turn with the torso's tilt about the start's pelvis
                T = _tilt(R @ self.base_frames["torso"].T)
                for a, mid, b, end, axis, side, l1, l2 in self._planted:
                    target = self.base_joints[_PELVIS] + T @ (end - self.base_joints[_PELVIS])
                    J[mid], J[b] = two_bone_ik(J[a], target, axis, side, l1, l2)
            return J
        plan = getattr(self, "_fk_plan", None)
        if plan is None:
            plan = self._fk_plan = KinematicPlan(self.moving, self.skeleton)
        p = self.base.copy()
        p[self.index] = x
        J = self.base_joints.copy()
        plan.apply(p, J, self.base_frames.copy())
        return J

    def full_params(self, x) -> np.ndarray:
        """The 29-vector of stage parameters ``x``: the start pose with ``x`` in the stage's
        entries (and, with ``plant`` in the torso stage, the planted limbs' angles that put their
        ends where :meth:`joints` does)."""
        p = self.base.copy()
        p[self.index] = x
        if self._planted:
            J = self.joints(x)
            ends = np.array([J[t[2]] for t in self._planted])
            p = planted_params(p, self.skeleton, self._plant_chains, ends, self._hinges)
        return p

    def moved_joints(self) -> np.ndarray:
        """Indices of the joints this stage's parameters move (the pelvis too in the torso stage)."""
        idx = {JOINT_INDEX[b.child] for b in BONES if b.name in self.moving}
        if self.stage == "torso":
            idx.add(JOINT_INDEX["pelvis"])
        return np.array(sorted(idx), int)

    def sample_points(self, J: np.ndarray) -> np.ndarray:
        """(B, N, 3) sample points on the fitted bones."""
        A = np.array([J[JOINT_INDEX[BONES[BONE_INDEX[b]].parent]] for b in self.fitted])
        B = np.array([J[JOINT_INDEX[BONES[BONE_INDEX[b]].child]] for b in self.fitted])
        return A[:, None, :] + self.t[None, :, None] * (B - A)[:, None, :]

    # -- cost -------------------------------------------------------------------------------
    def __call__(self, x) -> float:
        return self.evaluate(x)[0]

    def evaluate(self, x, want_samples: bool = False):
        """Cost of ``x`` and, if asked, the :class:`BoneSamples` of every (view, fitted bone).

        With ``lookup="dt"`` every term goes through the distance maps (:meth:`_evaluate_maps`);
        with ``"tree"`` (and always when samples are asked for) eq. 4's sides are the exact
        KD-tree distances and the other terms the same as over the maps."""
        self.n_evals += 1
        if self._fast and not want_samples:
            if self.compiled is not None:
                cost, J = self.compiled.evaluate(x)
                if cost == cost:  # NaN: a point behind a camera, which the numpy path handles
                    self._remember(x, J)
                    return cost, None
            return self._evaluate_maps(x), None
        total, samples = self._sides_by_trees(self.joints(x), want_samples)
        if self.prepared.maps is not None:
            total += self._evaluate_maps(x, sides=False)
        else:  # no map term is on: the parameters' terms alone
            xv = np.asarray(x, float)
            total += self._limits_cost(xv) + self._temporal_cost(xv) + self._rest_cost(xv)
        return (total, samples) if want_samples else (total, None)

    def _sides_by_trees(self, J: np.ndarray, want_samples: bool):
        """Eq. 4 with the exact nearest-boundary distances of the KD-trees (and the samples)."""
        cfg = self.config
        n = self.n
        total = 0.0
        samples = []
        if not self.fitted:
            return total, samples
        P3 = self.sample_points(J)  # (B, N, 3)
        nb = P3.shape[0]
        flat = P3.reshape(-1, 3)
        for v, pr in zip(self.prepared.views, self._proj):
            uv = pr(flat)[0].reshape(nb, n, 2)
            for limb in self.limbs:
                if not v.visible.get(limb, False):
                    continue
                t1, t2, s1, s2 = v.trees[limb]
                ks = self.limb_bones[limb]
                pts = uv[ks].reshape(-1, 2)
                good = np.all(np.isfinite(pts), axis=1)
                if not good.all():
                    total += 1e6 * n
                    continue
                d1, i1 = t1.query(pts)
                d2, i2 = t2.query(pts)
                d1b = d1.reshape(len(ks), n)
                d2b = d2.reshape(len(ks), n)
                if cfg.pointwise:
                    dd = np.abs(d1b - d2b)
                    if cfg.pointwise_cap > 0:
                        dd = np.minimum(dd, self.side_cap)
                    total += float(dd.sum())
                else:
                    total += float(np.abs(d1b.sum(axis=1) - d2b.sum(axis=1)).sum())
                if want_samples:
                    for r, k in enumerate(ks):
                        sl = slice(r * n, (r + 1) * n)
                        samples.append(BoneSamples(v.camera.name, self.fitted[k], pts[sl].copy(), d1[sl].copy(),
                                                   d2[sl].copy(), s1[i1[sl]].copy(), s2[i2[sl]].copy()))
        return total, samples

    def samples(self, x) -> tuple[BoneSamples, ...]:
        """The BoneSamples of ``x`` (for the recording): the sample points with their exact
        nearest boundary points, as :meth:`evaluate` gives them (without the cost, which the
        recording takes from the search), at the numpy path's joints (the reference, exactly)."""
        return tuple(self._sides_by_trees(self._joints(x), True)[1])

    @property
    def views_used(self) -> tuple[str, ...]:
        names = []
        for name, v in zip(self.prepared.names, self.prepared.views):
            if any(v.visible.get(l, False) for l in self.limbs):
                names.append(name)
        return tuple(names)


def _projector(cam):
    """``f(X (M, 3)) -> (uv (M, 2), z (M,))``: a plain pinhole product when the camera has no
    distortion (the common case, several times faster than Camera.project), else Camera.project."""
    if cam.has_distortion:
        return lambda X: (cam.project(X), cam.depth(X))
    P = cam.P
    A, b = P[:, :3].T.copy(), P[:, 3].copy()
    KR, Rt = cam.R[2], cam.t[2]

    def f(X):
        H = X @ A + b
        z = H[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = H[:, :2] / z[:, None]
        uv[z <= 1e-9] = np.nan
        return uv, X @ KR + Rt
    return f


def _seg_dist_vs(Qx: np.ndarray, Qy: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(V, S, Q) distances of points (Qx, Qy) (each (V, 1, Q)) to segments a -> b (V, S, 2).

    The segments on the middle axis and the points on the last (so that the innermost loop of
    every operation runs over the many points, not the few segments); in place, and the sqrt of
    the sum of squares rather than hypot."""
    ab = b - a
    abx = ab[..., 0:1]  # (V, S, 1)
    aby = ab[..., 1:2]
    inv = 1.0 / np.maximum(ab[..., 0] ** 2 + ab[..., 1] ** 2, 1e-9)[:, :, None]
    aqx = Qx - a[..., 0:1]
    aqy = Qy - a[..., 1:2]
    t = aqx * abx
    t += aqy * aby
    t *= inv
    np.maximum(t, 0.0, out=t)  # (np.clip's wrappers cost more than the clipping here)
    np.minimum(t, 1.0, out=t)
    dx = aqx - t * abx
    dy = aqy - t * aby
    dx *= dx
    dy *= dy
    dx += dy
    return np.sqrt(dx, out=dx)
