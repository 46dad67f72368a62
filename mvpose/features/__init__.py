"""Per-view feature extraction (paper section 3): silhouette and its keypoints, skin regions
and their ellipses, and the labelled contour.

    >>> vf = extract_view(image, "cam3", background=plate)        # doctest: +SKIP
    >>> vf = relabel(vf, prior)   # new hand / left-right naming once a pose is known  # doctest: +SKIP
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import importlib

import numpy as np

from .types import ContourLabels, Ellipse, LimbSides, Silhouette, Skin, ViewFeatures

#: The stages' modules, imported on first use: a process that only reads the results (the
#: recorder, unpickling a frame's :class:`ViewFeatures`) needs :mod:`.types` alone, not the
#: stages' scipy.sparse, scipy.ndimage and OpenCV set-up (~0.4 CPU-s of its start-up).
_STAGES = ("contour", "quality", "silhouette", "skin")


def __getattr__(name: str):
    if name in _STAGES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["FeatureConfig", "extract_view", "relabel", "Silhouette", "Skin", "Ellipse", "LimbSides",
           "ContourLabels", "ViewFeatures"]


@dataclass(frozen=True)
class FeatureConfig:
    """The feature extraction's configuration: one section per module, each a mapping of that
    module's keyword thresholds to override (their defaults, and what each means, are in the
    signatures of :func:`mvpose.features.silhouette.extract`, :func:`mvpose.features.skin.detect`
    and :func:`mvpose.features.contour.label_segments`).

    working_scale: resolution of the silhouette's masks and morphology (0.5). silhouette,
    skin, contour: overrides of the thresholds of those modules, e.g.
    ``FeatureConfig(silhouette={"plate_chroma": 0.15})``.
    """

    working_scale: float = 0.5
    silhouette: dict = field(default_factory=dict)
    skin: dict = field(default_factory=dict)
    contour: dict = field(default_factory=dict)

    def silhouette_kwargs(self) -> dict:
        return {"working_scale": self.working_scale, **self.silhouette}

    def skin_kwargs(self) -> dict:
        return dict(self.skin)

    def contour_kwargs(self) -> dict:
        return dict(self.contour)


#: the silhouette thresholds of the background subtraction alone (not taken by a given mask)
_PLATE_ONLY = ("plate_chroma", "plate_dark", "plate_bright", "chroma_sigma", "dark_fraction", "border")


def extract_view(image: np.ndarray, camera_name: str, *, background: np.ndarray | None = None,
                 skin_model: "skin.SkinModel | None" = None, prior: dict | None = None,
                 config: FeatureConfig | None = None, mask: np.ndarray | None = None) -> ViewFeatures:
    """All features of one RGB uint8 view: silhouette, skin, labelled contour.

    ``prior``: joint name -> (2,) predicted pixel in this view (e.g. the previous pose
    projected), used to name hands and limb sides left / right; without it the naming falls
    back to the heuristics of :func:`mvpose.features.skin.assign_hands` and
    :mod:`mvpose.features.contour`. ``mask``: a given person mask (H, W), any non-zero pixel is
    the person; it replaces the background subtraction (the clean-up, keypoints and contour are
    the same). ``seconds`` holds the time of each sub-stage.
    """
    from . import contour as _contour, silhouette as _silhouette, skin as _skin

    cfg = config or FeatureConfig()
    warnings: list[str] = []
    t0 = time.perf_counter()
    if mask is not None:
        kw = {k: v for k, v in cfg.silhouette_kwargs().items() if k not in _PLATE_ONLY}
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
    from . import contour as _contour, skin as _skin

    cfg = config or FeatureConfig()
    t0 = time.perf_counter()
    sk = _skin.assign_hands(view_features.skin, prior)
    cl = _contour.label_segments(view_features.silhouette, sk, prior, **cfg.contour_kwargs())
    sec = dict(view_features.seconds)
    sec["relabel"] = time.perf_counter() - t0
    return replace(view_features, skin=sk, contour=cl, seconds=sec)
