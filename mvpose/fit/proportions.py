"""The subject's proportions: the height from the fit's own objective
(``TrackConfig.height_profile``), or the limbs from a static trial (:func:`limb_lengths`); and
the floor the height is measured from (``TrackConfig.floor``, :func:`floor_height`).

The skeleton is the default proportions at a height (:meth:`mvpose.skeleton.Skeleton.default`).
The crown says the height only when the person stands straight: mid-stride, or with a knee
bent, the silhouette's top is lower, so the first frame's crown above the floor
(:func:`mvpose.fit.init.estimate_height`) is short (the default sequence: 1.574 m for a
1.643 m subject), and the tracker grows the skeleton only when a later crown stands taller
(1.635 m by the end of the default sequence). The height profile asks the views instead: for a
few candidate heights around the crown's (:data:`HEIGHT_GRID`), the sample frames are refitted
from their fitted pose (the pelvis's height scaled with the body), their final costs summed,
and the height is the vertex of the parabola through the best candidate and its neighbours
(:func:`height_profile`). On the default sequence: 1.625 m from its first frame, 1.644 m from
five frames of its first second.

The tracker (:class:`mvpose.fit.track.Tracker`) profiles the first frame once it is fitted and
takes the profile's height when it is taller than the crown's by more than
:data:`HEIGHT_MARGIN` (the crown is a lower bound), then fits the frame again; later frames
still grow it when a taller crown shows. Not done later in the take: a skeleton changed in
mid-track moved the default sequence's track off (42 mm against 29 with a profile at 1 s).

**A static trial** (``mvpose run --skeleton-from FILE``), as Pose2Sim scales its model to each
subject: the joints of the subject from any other system or take (a CSV or a TRC, read as a
reference is), and :func:`limb_lengths` takes from them what the silhouettes cannot tell -- the
upper arms, forearms, thighs and shins, and the shoulder and hip widths -- as the median over the
file's frames, left and right alike (the mean of the two sides' medians). The torso, the head and
the hips' drop stay the crown's: other systems define the pelvis, the neck and the head
otherwise (Pose2Sim's and MediaPipe's neck is the shoulders' midpoint), and the limbs are where
the height's proportions go wrong for a subject (a synthetic subject with CMU subject 07's own
limbs: its shins 0.41 m, the default proportions' at the crown's height 0.36). The tracker keeps these lengths whatever the height does
(:meth:`mvpose.skeleton.Skeleton.with_lengths`); the height profile is then not run (it only scales
the default proportions). The file's joints define the lengths: with a peer's wrists as
``*_hand``, the fitted hands are its wrists.

**The floor** (:func:`floor_height`): the crown's height is read above a floor, the world's
z = 0 unless the first frame's soles show it elsewhere (a person on a platform, a calibration
whose origin is not on the floor). Each view's lowest sole is met, along its ray, with the
vertical through the point of the nearest fitted ankle's footprint (:data:`FOOTPRINT`) nearest
that camera, and the floor is the median of the views that agree (:data:`FLOOR_AGREE`); the
tracker takes it when it is more than :data:`FLOOR_MARGIN` off z = 0 (docs/method.md, "The
floor").
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..cameras import Rig
from ..features.silhouette import body_keypoints
from ..features.types import ViewFeatures
from ..skeleton import JOINT_INDEX, PARAM_INDEX, Skeleton
from .config import FitConfig
from .poses import facing

__all__ = ["FLOOR_AGREE", "FLOOR_MARGIN", "FOOTPRINT", "FloorEstimate", "HEIGHT_GRID", "HEIGHT_MARGIN",
           "HEIGHT_RANGE", "HeightProfile", "LIMB_BONES", "StaticTrial", "floor_height", "height_profile",
           "limb_lengths", "rescaled"]

#: The candidate heights, as factors on the current height: the first frame's profile, and the
#: window's (around the first frame's answer).
HEIGHT_GRID = (0.92, 0.96, 1.0, 1.04, 1.08)
#: The profile replaces the crown's height only when it is taller by more than this fraction:
#: the crown is a lower bound (any pose but upright standing lowers it), and one frame's profile
#: repeats to about 1.5 % (the default sequence: 1.625 m from its first frame, 1.644 m from five).
HEIGHT_MARGIN = 0.02
#: Heights (m) a profile may give.
HEIGHT_RANGE = (0.9, 2.5)

_TZ = PARAM_INDEX["torso.tz"]


@dataclass(frozen=True)
class HeightProfile:
    """The profile's answer: ``height`` (m), the candidate ``heights`` and the summed ``costs``
    of the sample frames refitted with each."""

    height: float
    heights: tuple[float, ...]
    costs: tuple[float, ...]


def rescaled(params: np.ndarray, height_from: float, height_to: float, floor: float = 0.0) -> np.ndarray:
    """A pose of a skeleton ``height_from`` tall for one ``height_to`` tall: the same angles, the
    pelvis's height above the ``floor`` (m) scaled with the body (the feet stay on the floor)."""
    q = np.asarray(params, float).copy()
    q[_TZ] = floor + (q[_TZ] - floor) * (height_to / height_from)
    return q


def height_profile(samples: Sequence[tuple[Sequence[ViewFeatures], np.ndarray]], rig: Rig, height: float,
                   config: FitConfig, grid: Sequence[float] = HEIGHT_GRID, floor: float = 0.0) -> HeightProfile:
    """The height whose default skeleton explains ``samples`` ((views, fitted pose) pairs, the
    poses fitted with a skeleton ``height`` tall standing on a ``floor`` at that z, m) best
    (module docstring)."""
    from .objective import prepare_frame
    from .stages import fit_frame, predicted_joints_2d

    base = Skeleton.default(height)
    prepared = []
    for views, params in samples:
        pose_2d = ({v.camera: predicted_joints_2d(params, base, rig[v.camera]) for v in views}
                   if config.objective.resplit else None)
        prepared.append(prepare_frame(views, rig, config.objective, pose_2d=pose_2d))
    heights = np.array([height * float(k) for k in grid])
    costs = np.zeros(len(heights))
    for i, h in enumerate(heights):
        sk = Skeleton.default(h)
        for (views, params), pr in zip(samples, prepared):
            costs[i] += fit_frame(views, rig, sk, rescaled(params, height, h, floor), config=config, prepared=pr,
                                  want_samples=False).cost
    best = int(np.argmin(costs))
    h = float(heights[best])
    if 0 < best < len(heights) - 1:
        a, b, _ = np.polyfit(heights[best - 1:best + 2], costs[best - 1:best + 2], 2)
        if a > 0:
            h = float(np.clip(-b / (2 * a), heights[best - 1], heights[best + 1]))
    h = float(np.clip(h, *HEIGHT_RANGE))
    return HeightProfile(h, tuple(float(x) for x in heights), tuple(float(c) for c in costs))


#: What a static trial gives (:func:`limb_lengths`): each bone's two joints, per side; the
#: clavicle and the hip are half the span between the two sides' shoulders and hips.
LIMB_BONES: dict[str, tuple[str, str]] = {
    "upper_arm": ("shoulder", "elbow"),
    "forearm": ("elbow", "hand"),
    "thigh": ("hip", "knee"),
    "shin": ("knee", "ankle"),
}
_SPANS = {"clavicle": "shoulder", "hip": "hip"}
#: A bone shorter or longer than this (m) in a static trial is not a person's (wrong units, or
#: joints that are not the ones named).
LENGTH_RANGE = (0.05, 0.8)


@dataclass(frozen=True)
class StaticTrial:
    """The lengths a static trial gives (``lengths``: bone name -> metres, both sides' bones
    named), the frames they were taken over, and per length the spread of its frames (the
    interquartile range, m) and its two sides' medians (``sides``: name -> (left, right))."""

    lengths: dict[str, float]
    frames: int
    spread: dict[str, float]
    sides: dict[str, tuple[float, float]]


def limb_lengths(joints: np.ndarray, where: str = "the static trial") -> StaticTrial:
    """The limbs' lengths and the shoulder and hip half-widths of a subject from ``joints``
    ((T, 15, 3) metres, NaN where a joint is missing): each the median over the frames that have
    both of its joints, the left and right bones the mean of the two sides' medians (module
    docstring). A length no frame gives is left out; none at all, or an implausible one
    (:data:`LENGTH_RANGE`), is a ValueError naming ``where``."""
    J = np.asarray(joints, float)
    if J.ndim != 3 or J.shape[1:] != (len(JOINT_INDEX), 3):
        raise ValueError(f"{where}: joints must be (frames, {len(JOINT_INDEX)}, 3), not {J.shape}")

    def median(a: str, b: str, scale: float = 1.0):
        d = np.linalg.norm(J[:, JOINT_INDEX[a]] - J[:, JOINT_INDEX[b]], axis=1) * scale
        d = d[np.isfinite(d)]
        return (float(np.median(d)), float(np.subtract(*np.percentile(d, [75, 25])))) if d.size else None

    lengths, spread, sides = {}, {}, {}
    pairs = {name: ((f"left_{a}", f"left_{b}"), (f"right_{a}", f"right_{b}")) for name, (a, b) in LIMB_BONES.items()}
    for name, (left, right) in pairs.items():
        got = [median(*left), median(*right)]
        vals = [g for g in got if g is not None]
        if not vals:
            continue
        v = float(np.mean([g[0] for g in vals]))
        lengths[f"left_{name}"] = lengths[f"right_{name}"] = v
        spread[name] = float(max(g[1] for g in vals))
        sides[name] = tuple(g[0] if g is not None else float("nan") for g in got)
    for name, joint in _SPANS.items():
        g = median(f"left_{joint}", f"right_{joint}", 0.5)
        if g is not None:
            lengths[f"left_{name}"] = lengths[f"right_{name}"] = g[0]
            spread[name] = g[1]
            sides[name] = (g[0], g[0])
    if not lengths:
        raise ValueError(f"{where}: no frame has both joints of any limb (shoulder, elbow, hand, hip, knee, ankle)")
    bad = {k: v for k, v in lengths.items() if not LENGTH_RANGE[0] <= v <= LENGTH_RANGE[1]}
    if bad:
        k, v = next(iter(bad.items()))
        raise ValueError(f"{where}: {k} would be {v:.3f} m, not a person's (are the joints in metres?)")
    frames = int(np.sum(np.isfinite(J).all(axis=2).any(axis=1)))
    return StaticTrial(lengths, frames, spread, sides)


#: The first frame's floor (:func:`floor_height`) replaces the world's z = 0 when it is farther
#: from it than this (m): the synthetic studio's floors, at z = 0, read 0.7-3.5 cm from their
#: first frames (the feet's real shape against the footprint's ellipse).
FLOOR_MARGIN = 0.04
#: Views whose soles give floors this close (m) agree (the studio's per-view spread on a first
#: frame is 1-3 cm); the floor is the median of the largest agreeing group, which must hold at
#: least half the views and two: one view's sole on the wrong foot, or at the image's edge, must
#: not move the floor (a 3-camera rig whose views said 0.07, 0.14 and 0.59 m over z = 0).
FLOOR_AGREE = 0.025
#: The foot's footprint around the ankle, fractions of the body height (Drillis and Contini: the
#: foot 0.152 long, 0.055 wide; the ankle a quarter of the foot's length from the heel): the heel
#: this far behind the ankle, the toes this far ahead, half the width to either side.
FOOTPRINT = {"heel": 0.035, "toe": 0.117, "half_width": 0.0275}


@dataclass(frozen=True)
class FloorEstimate:
    """The floor's height (``z``, m) under a fitted pose, from the views' soles: per view the
    lowest sole's height (``views``: camera name -> m), ``agree`` the views of the largest group
    that agree (:data:`FLOOR_AGREE`), ``z`` their median (NaN when no group holds half the
    views and two)."""

    z: float
    views: dict[str, float]
    agree: tuple[str, ...] = ()

    @property
    def found(self) -> bool:
        """Whether the views agree on a floor."""
        return bool(np.isfinite(self.z))


def _footprint_point(ankle: np.ndarray, forward: np.ndarray, toward: np.ndarray, height: float) -> np.ndarray:
    """The point (x, y) of a foot's footprint (:data:`FOOTPRINT`, an ellipse from the heel to the
    toes, the ankle over it) farthest along the horizontal direction ``toward`` (unit (2,)): where
    a camera in that direction sees the foot's lowest point."""
    f = np.asarray(forward, float)
    lat = np.array([-f[1], f[0]])
    a = 0.5 * (FOOTPRINT["heel"] + FOOTPRINT["toe"]) * height
    w = FOOTPRINT["half_width"] * height
    centre = ankle[:2] + (0.5 * (FOOTPRINT["toe"] - FOOTPRINT["heel"]) * height) * f
    u = np.array([toward @ f, toward @ lat])
    k = np.array([a * a * u[0], w * w * u[1]]) / max(float(np.sqrt(a * a * u[0] ** 2 + w * w * u[1] ** 2)), 1e-12)
    return centre + k[0] * f + k[1] * lat


def floor_height(views: Sequence[ViewFeatures], rig: Rig, joints: np.ndarray, height: float,
                 min_views: int = 2) -> FloorEstimate | None:
    """The floor under a fitted pose (``joints`` (15, 3), a skeleton ``height`` m tall) from the
    silhouettes' soles (the lowest pixel of each foot, :func:`mvpose.features.silhouette.body_keypoints`).
    Each sole is the nearest fitted ankle's foot seen from that camera: its footprint's point
    nearest the camera (:func:`_footprint_point`, the feet pointing where the body faces), and its
    ray met with the vertical line through that point gives the sole's height. A view's floor is
    its lowest sole, the floor the median of the largest group of views that agree
    (:data:`FLOOR_AGREE`; NaN if it holds fewer than half the views or than ``min_views``). None
    with fewer than ``min_views`` views that see a sole (the feet cut by the image, or no
    silhouette)."""
    J = np.asarray(joints, float)
    ankles = J[[JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"]]]
    forward = facing(J)
    per_view: dict[str, float] = {}
    for v in views:
        kp = body_keypoints(v.silhouette)
        soles = [kp[k] for k in ("sole_a", "sole_b") if k in kp]
        if not soles:
            continue
        cam = rig[v.camera]
        a2 = cam.project(ankles)
        o, d = cam.ray(np.asarray(soles, float))
        zs = []
        for s, di in zip(soles, d):
            a = ankles[int(np.argmin(np.linalg.norm(a2 - s, axis=1)))]
            toward = o[:2] - a[:2]
            if float(np.linalg.norm(toward)) < 1e-6:
                continue
            p = _footprint_point(a, forward, toward / np.linalg.norm(toward), height)
            dh = di[:2]
            n2 = float(dh @ dh)
            if n2 < 1e-9:
                continue
            t = float((p - o[:2]) @ dh) / n2
            if t > 0:
                zs.append(float(o[2] + t * di[2]))
        if zs:
            per_view[v.camera] = min(zs)
    if len(per_view) < min_views:
        return None
    names = sorted(per_view, key=per_view.get)
    z = np.array([per_view[n] for n in names])
    groups = [np.flatnonzero(np.abs(z - zi) <= FLOOR_AGREE) for zi in z]
    best = max(groups, key=lambda g: (len(g), -float(np.ptp(z[g]))))
    if len(best) < max(min_views, (len(z) + 1) // 2):
        return FloorEstimate(float("nan"), per_view)
    return FloorEstimate(float(np.median(z[best])), per_view, tuple(names[i] for i in best))
