"""Per-view feature extraction (paper section 3): silhouette and its keypoints, skin regions
and their ellipses, and the labelled contour.

    >>> vf = extract_view(image, "cam3", background=plate)        # doctest: +SKIP
    >>> vf = relabel(vf, prior)   # new hand / left-right naming once a pose is known  # doctest: +SKIP
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from . import contour as _contour
from . import silhouette as _silhouette
from . import skin as _skin
from .types import ContourLabels, Ellipse, LimbSides, Silhouette, Skin, ViewFeatures

__all__ = ["FeatureConfig", "extract_view", "relabel", "Silhouette", "Skin", "Ellipse", "LimbSides",
           "ContourLabels", "ViewFeatures"]


@dataclass(frozen=True)
class FeatureConfig:
    """Every threshold of the feature extraction. Sizes marked *height* are fractions of the
    silhouette height; *_px are pixels at the working resolution unless noted.

    Silhouette
        working_scale 0.5: resolution of the masks and the morphology.
        plate_chroma 0.12: relative chromaticity distortion |I - aB| / |B| above which a pixel
            differs from the background plate; plate_dark 0.45 / plate_bright 1.35: brightness
            ratio a = I.B / B.B outside which a pixel is foreground whatever its chroma
            (a soft shadow darkens to about 0.55 of the plate).
        chroma_sigma 5.0: Mahalanobis distance in normalised rg from the border model (no plate);
            dark_fraction 0.22: darker than this fraction of the median border brightness is
            foreground; border 0.04: width of the border strip, fraction of the image.
        open_px 3, close_px 3, max_hole_fraction 0.004 (of the silhouette area),
        reattach_gap 0.04 (height), reattach_min_fraction 0.002 (of the largest component),
        min_area_fraction 0.0005 (of the image: smaller is "no person").
        foot_band 0.10, knee_height 0.27, knee_band 0.04 (height): keypoint rectangles.
    Skin
        skin_threshold 1.0: on L = log(H/h) (0 would be equal likelihood of skin and non-skin,
            the Bayes decision for equal priors; 1.0 asks for e times more skin evidence); skin_min_area 150 full-resolution pixels; skin_scale 1.0: resolution of the skin test (inside the
            silhouette's bounding box only);
        skin_dilate_px 6 (full resolution): the silhouette is dilated by this before restricting
            skin to it; hand_inset 0.2 (unused); face_max_drop 0.25 (height);
            hand_back 0.051 (height: fingertips to hand centre), elbow_out 0.013 (height: forearm
            skin end to elbow), arm_min_length 0.145 (height: a longer region is forearm + hand),
            crown_depth 0.0174 (height: skull top to crown), neck_drop 0.0124 (height: bottom of
            the neck skin to the lower neck); calibrated on the synthetic sequence.
    Contour
        hand_radius 0.055, min_armpit_depth 0.03, hip_offset 0.05, neck_range (0.07, 0.22)
        (height).
    """

    working_scale: float = 0.5
    plate_chroma: float = 0.12
    plate_dark: float = 0.45
    plate_bright: float = 1.35
    chroma_sigma: float = 5.0
    dark_fraction: float = 0.22
    border: float = 0.04
    open_px: int = 3
    close_px: int = 3
    max_hole_fraction: float = 0.004
    reattach_gap: float = 0.04
    reattach_min_fraction: float = 0.002
    min_area_fraction: float = 0.0005
    foot_band: float = 0.10
    knee_height: float = 0.27
    knee_band: float = 0.04
    skin_threshold: float = 1.0
    skin_scale: float = 1.0
    skin_min_area: int = 150
    skin_dilate_px: int = 6
    hand_inset: float = 0.2
    face_max_drop: float = 0.25
    hand_back: float = 0.051
    elbow_out: float = 0.013
    arm_min_length: float = 0.145
    crown_depth: float = 0.0174
    neck_drop: float = 0.0124
    hand_radius: float = 0.055
    min_armpit_depth: float = 0.03
    hip_offset: float = 0.05
    neck_range: tuple[float, float] = (0.07, 0.22)

    def silhouette_kwargs(self) -> dict:
        names = ("working_scale", "plate_chroma", "plate_dark", "plate_bright", "chroma_sigma", "dark_fraction", "border",
                 "open_px", "close_px", "max_hole_fraction", "reattach_gap", "reattach_min_fraction", "min_area_fraction",
                 "foot_band", "knee_height", "knee_band")
        return {n: getattr(self, n) for n in names}

    def skin_kwargs(self) -> dict:
        return dict(threshold=self.skin_threshold, min_area=self.skin_min_area, working_scale=self.skin_scale,
                    dilate_px=self.skin_dilate_px, hand_inset=self.hand_inset, face_max_drop=self.face_max_drop,
                    hand_back=self.hand_back, elbow_out=self.elbow_out, arm_min_length=self.arm_min_length,
                    crown_depth=self.crown_depth, neck_drop=self.neck_drop)

    def contour_kwargs(self) -> dict:
        return dict(hand_radius=self.hand_radius, min_armpit_depth=self.min_armpit_depth, hip_offset=self.hip_offset,
                    neck_range=tuple(self.neck_range))


def extract_view(image: np.ndarray, camera_name: str, *, background: np.ndarray | None = None,
                 skin_model: _skin.SkinModel | None = None, prior: dict | None = None,
                 config: FeatureConfig | None = None, mask: np.ndarray | None = None) -> ViewFeatures:
    """All features of one RGB uint8 view: silhouette, skin, labelled contour.

    ``prior``: joint name -> (2,) predicted pixel in this view (e.g. the previous pose
    projected), used to name hands and limb sides left / right; without it the naming falls
    back to the heuristics of :func:`mvpose.features.skin.assign_hands` and
    :mod:`mvpose.features.contour`. ``mask``: a given person mask (H, W), any non-zero pixel is
    the person; it replaces the background subtraction (the clean-up, keypoints and contour are
    the same). ``seconds`` holds the time of each sub-stage.
    """
    cfg = config or FeatureConfig()
    warnings: list[str] = []
    t0 = time.perf_counter()
    if mask is not None:
        kw = cfg.silhouette_kwargs()
        for k in ("plate_chroma", "plate_dark", "plate_bright", "chroma_sigma", "dark_fraction", "border"):
            kw.pop(k)
        sil = _silhouette.from_given_mask(mask, **kw)
    else:
        sil = _silhouette.extract(image, background, **cfg.silhouette_kwargs())
    t1 = time.perf_counter()
    if sil.area == 0:
        warnings.append("no silhouette found")
    sk = _skin.detect(image, sil, skin_model, **cfg.skin_kwargs())
    sk = _skin.assign_hands(sk, prior)
    t2 = time.perf_counter()
    cl = _contour.label_segments(sil, sk, prior, **cfg.contour_kwargs())
    t3 = time.perf_counter()
    if sil.area and "head" not in sk.joints:
        warnings.append("no face skin region")
    return ViewFeatures(camera=camera_name, silhouette=sil, skin=sk, contour=cl,
                        seconds={"silhouette": t1 - t0, "skin": t2 - t1, "contour": t3 - t2, "total": t3 - t0},
                        warnings=tuple(warnings))


def relabel(view_features: ViewFeatures, prior: dict | None, config: FeatureConfig | None = None) -> ViewFeatures:
    """Re-run only the hand assignment and the contour labelling / left-right naming with a new
    ``prior`` (the silhouette and the skin regions are kept)."""
    cfg = config or FeatureConfig()
    t0 = time.perf_counter()
    sk = _skin.assign_hands(view_features.skin, prior)
    cl = _contour.label_segments(view_features.silhouette, sk, prior, **cfg.contour_kwargs())
    sec = dict(view_features.seconds)
    sec["relabel"] = time.perf_counter() - t0
    return replace(view_features, skin=sk, contour=cl, seconds=sec)
