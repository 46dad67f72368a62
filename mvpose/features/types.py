"""Typed results of the per-view feature extraction (paper section 3).

All pixel coordinates are (x, y) floats in the **full-resolution** image of the camera, OpenCV
convention (integer = pixel centre), even when a stage works at a reduced resolution.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class Silhouette:
    """A binary silhouette and its keypoints.

    mask: (H, W) bool, the person. keypoints: name -> (2,) pixel; a keypoint that could not be
    found is absent. Names used: ``root`` (centroid), ``head_top``, ``foot_a`` / ``foot_b``
    (foot centroids, image-left first: which is the person's left is not known in 2D),
    ``knee_a`` / ``knee_b``, ``crotch``, ``armpit_a`` / ``armpit_b``, ``neck_a`` / ``neck_b``
    and any others the contour labelling uses.
    contour: (K, 2) int pixel coordinates of the outer boundary, in order around the silhouette.
    """

    mask: np.ndarray
    keypoints: dict[str, np.ndarray]
    contour: np.ndarray
    area: int


@dataclass(frozen=True, eq=False)
class Ellipse:
    """One skin region's direct least-squares ellipse (cv2.fitEllipseDirect).

    center (2,), axes (2,) full lengths (major, minor) in pixels, angle_deg of the major axis
    (image x towards y), ends (2, 2): the two end points of the major axis. area: region pixels.
    boundary: (N, 2) float full-resolution pixels of the region's outer boundary (None when the
    ellipse was not fitted to a region), used to find the region's own extremities.
    """

    center: np.ndarray
    axes: np.ndarray
    angle_deg: float
    ends: np.ndarray
    area: int
    role: str = "unknown"  # "face", "hand", "arm" (forearm + hand, short sleeves), "unknown"
    boundary: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Skin:
    """Skin detection in one view.

    likelihood: (h, w) float32 L = log(H/h) (may be at working resolution; ``scale`` maps its
    pixels to full resolution: full = (p + 0.5) / scale - 0.5). mask: (H, W) bool full-res skin.
    ellipses: fitted ellipses. joints: interpreted joint candidates, name -> (2,) pixel, e.g.
    ``head``, ``neck``, ``hand_a``/``hand_b`` (or ``left_hand``/``right_hand`` once assigned),
    ``elbow_a``... hand_visible: ``left_hand`` / ``right_hand`` -> bool once assigned.
    candidates: the hand candidates in ``hand_a``, ``hand_b`` order, each a tuple of its
    interpretations ``(hand (2,), elbow (2,) or None)``, the preferred one first (the other puts
    the hand at the region's other end); the prior-based assignment may pick either.
    bare_skin: some skin region is too big for a face or a hand (a bare torso or bare legs); a
    hand then need not show as a region of its own, so no hand counts as hidden for lack of one,
    and the silhouette's arm extremities are hand candidates too.
    """

    likelihood: np.ndarray
    scale: float
    mask: np.ndarray
    ellipses: tuple[Ellipse, ...]
    joints: dict[str, np.ndarray]
    hand_visible: dict[str, bool]
    candidates: tuple = ()
    bare_skin: bool = False  # a skin region too big for a face or hand (bare torso / legs): no hand visibility from skin


@dataclass(frozen=True, eq=False)
class LimbSides:
    """The two boundary sides of one limb's contour (Bound 1 and Bound 2 of eq. 4).

    side1, side2: (K1, 2) and (K2, 2) float pixel coordinates. visible: False where the limb
    could not be labelled in this view (it is then fitted from the other views only).
    """

    limb: str
    side1: np.ndarray
    side2: np.ndarray
    visible: bool = True


@dataclass(frozen=True, eq=False)
class ContourLabels:
    """The labelled silhouette contour of one view.

    points: (K, 2) int contour pixels; labels: (K,) uint8 limb ids (:data:`mvpose.parts.LIMBS`);
    sides: limb name -> :class:`LimbSides`; keypoints: the contour keypoints used as path
    sources and destinations, name -> (2,).
    """

    points: np.ndarray
    labels: np.ndarray
    sides: dict[str, LimbSides]
    keypoints: dict[str, np.ndarray]


@dataclass(frozen=True, eq=False)
class ViewFeatures:
    """Everything extracted from one view of one frame."""

    camera: str
    silhouette: Silhouette
    skin: Skin
    contour: ContourLabels
    seconds: dict[str, float] = field(default_factory=dict)  # per sub-stage timing
    warnings: tuple[str, ...] = ()
