"""The Rerun recording of a run: every intermediate of the pipeline, replayable offline.

This is the only module of mvpose that imports ``rerun``. A :class:`Recorder` receives the rig,
then one call per frame with whatever the pipeline produced (images, per-view features, the
fit with its Nelder-Mead traces, ground truth), and writes it to an ``.rrd`` file (``save``),
to a running viewer (``connect``) or to a viewer it starts (``spawn``), with a default
blueprint embedded (one 2D view per camera, a 3D view, the error and cost plots, the log and
the run description).

Timelines
---------
``frame`` (sequence): the frame number. ``time`` (duration): the frame's time in the capture,
``frame / fps`` seconds (given the recorder's ``fps``). ``iteration`` (sequence): a counter of Nelder-Mead
iterations that increases monotonically over the whole run (frame ``f``'s searches occupy a
contiguous range after frame ``f - 1``'s). Per-frame data carry all three timelines: the inputs and
features at the first iteration of their frame, the results (3D skeletons, errors, samples) one
tick after its last iteration; the per-iteration traces carry only ``iteration``. Everything in
``world`` that does not change (cameras, annotation context, floor) is static.

Entity layout
-------------
(``<cam>``: camera name, ``<joint>``: :data:`mvpose.skeleton.JOINTS`, ``<stage>``: the stage
names of :data:`mvpose.skeleton.STAGES`; the same table is returned by :func:`entity_table`)

========================================  ========================================================  ======================================================================
entity                                    archetype                                                 what
========================================  ========================================================  ======================================================================
``world``                                 ViewCoordinates, AnnotationContext                        static: world frame (right-handed, Z up, metres); class ids of limbs, parts, joints
``world/floor``                           LineStrips3D                                              static: a 1 m grid on the floor around the capture volume: z = 0, or the floor measured under the first frame's feet
``world/cameras/<cam>``                   Transform3D, Pinhole                                      static: world-to-camera pose (OpenCV R, t), intrinsics K, image size
``world/cameras/<cam>/background``        EncodedImage                                              static: the empty-scene background plate (when given)
``world/cameras/<cam>/image``             AssetVideo, VideoFrameReference or EncodedImage or Image  video input: the camera's own video file (static) and per frame the reference to its frame; else the image (JPEG quality 85; raw RGB with raw_images=True)
``world/cameras/<cam>/silhouette``        LineStrips2D                                              the silhouette mask's outline: closed polygons within 1 px of its boundary, outer ones before the holes they hold
``world/cameras/<cam>/skin``              LineStrips2D                                              the skin mask's outline, as the silhouette's (detail full / default)
``world/cameras/<cam>/keypoints``         Points2D                                                  silhouette keypoints and skin joints, labelled by name (detail full / default)
``world/cameras/<cam>/skin_ellipses``     LineStrips2D, Points2D, mvpose.EllipseParams              skin ellipse outlines, major-axis end points, and their parameters (detail full / default)
``world/cameras/<cam>/contour``           Points2D                                                  labelled contour pixels, class id = limb id (:data:`mvpose.parts.LIMBS`) (detail full / default)
``world/cameras/<cam>/skeleton``          LineStrips2D                                              the estimated skeleton projected into the view, one strip per bone
``world/cameras/<cam>/search/simplex``    LineStrips2D                                              per iteration: the current stage's bones for every simplex vertex (frames with searches)
``world/cameras/<cam>/search/best_bone``  LineStrips2D                                              per iteration: the current stage's bones for the best vertex (frames with searches)
``world/cameras/<cam>/search/samples``    Points2D, LineStrips2D                                    final-iteration bone samples and lines to the nearest side-1 (red) / side-2 (green) points (frames with searches)
``world/skeleton/estimate``               Points3D                                                  the fitted 15 joints, keypoint ids, connected by the bones
``world/skeleton/ground_truth``           Points3D                                                  the ground-truth joints (when known)
``world/skeleton/fused``                  Points3D                                                  the backward pass's result: the take's start repaired (the default) or the whole take fused (``--backward``), logged after the take is fitted, connected by the bones
``world/skeleton/filtered``               Points3D                                                  the filtered joints (``--filter``), logged after the take is fitted, connected by the bones
``errors/<joint>``                        Scalars, SeriesLines                                      per-joint 3D error, mm
``errors/mean``                           Scalars, SeriesLines                                      mean 3D joint error of the frame, mm
``errors/fused/mean``                     Scalars, SeriesLines                                      mean 3D joint error of the fused skeleton per frame, mm (when the backward pass ran and the error is known)
``errors/filtered/mean``                  Scalars, SeriesLines                                      mean 3D joint error of the filtered skeleton per frame, mm (``--filter``, when known)
``optimizer/<stage>``                     mvpose.StageStats                                         per frame: iterations, evaluations, converged, final cost (detail full / default)
``optimizer/<stage>/cost``                Scalars, SeriesLines                                      the best cost after every iteration (``iteration`` timeline only; frames with searches)
``optimizer/<stage>/final_cost``          Scalars, SeriesLines                                      the final cost of the stage per frame (detail full / default)
``fit_quality/<cam>/iou``                 Scalars, SeriesLines                                      the fit's self-check: IoU of the projected body model with the view's silhouette
``fit_quality/mean``                      Scalars, SeriesLines                                      the frame's mean body-model IoU over the views (no ground truth needed)
``fit_quality/score``                     Scalars, SeriesLines                                      the self-check's score of the frame, 0-1: silhouettes explained and parts inside them (drops when the fit is wrong)
``fit_quality/parts/<joint>``             Scalars, SeriesLines                                      per joint: the fraction of the bone ending in it that lies inside the silhouettes
``fit_quality/<stage>/cost_per_sample``   Scalars, SeriesLines                                      the stage's final cost per bone sample, px
``log``                                   TextLog                                                   one line per frame (error, iterations); warnings (WARN), failed frames (ERROR)
``description``                           TextDocument                                              static: Markdown: input, cameras, options, and the summary table
``summary``                               TextDocument                                              static: the run summary as JSON, without wall-clock figures
========================================  ========================================================  ======================================================================

Determinism
-----------
The same input and options give recordings that ``rerun rrd compare --unordered`` finds equal:
the recording id is fixed (``recording_id``, default ``"mvpose"``), no recording properties are
sent (they hold the start time), the automatic ``log_time`` timeline is off, and **no
wall-clock figure is logged as data**: per-stage seconds never enter the recording, and the
``summary`` / ``description`` documents are stripped of every key that names a time
(:func:`deterministic_summary`); the timings stay in the ``--summary`` JSON file only. The
embedded blueprint has random view ids, which ``rrd compare`` does not look at (it compares the
recording store).

Files
-----
With ``save``, the recording is written to a hidden temporary file beside the target and renamed
onto it by :meth:`Recorder.close` (or :meth:`Recorder.abort` with ``keep=True``) only once the
stream is flushed and the footer written, so a crash never leaves half a file at the target path.
"""
from __future__ import annotations

import atexit
import contextlib
import json
import math
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

import cv2
import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from .errors import InputError
from .options import DETAIL_LEVELS, Detail  # noqa: F401 - what a recording holds, per --detail
from .io.images import JPEG_QUALITY, JpegImage, encode_jpeg
from .parts import LIMB_COLORS, LIMBS, PARTS, part_color
from .skeleton import BONE_JOINT_PAIRS, BONES, JOINT_INDEX, JOINTS, STAGES, Skeleton, forward_kinematics_batch

# ------------------------------------------------------------------------------------------
# Class ids of the one annotation context (logged static at ``world``)
# ------------------------------------------------------------------------------------------
#: Limbs keep their :data:`mvpose.parts.LIMBS` ids (0..8): the contour labels are class ids.
PART_CLASS_OFFSET = 20  #: fine part ``p`` of :data:`mvpose.parts.PARTS` has class id 20 + p
SILHOUETTE_CLASS = 40
SKIN_CLASS = 41
ESTIMATE_CLASS = 50  #: the fitted skeleton (keypoint id = joint index)
GROUND_TRUTH_CLASS = 51
FILTERED_CLASS = 52  #: the filtered skeleton (``--filter``)
FUSED_CLASS = 53  #: the backward pass's result (the take's start repaired, or ``--backward``)

#: The limb each joint is drawn in (its colour).
JOINT_LIMB: dict[str, str] = {
    "pelvis": "torso", "neck": "torso", "head": "head",
    "left_hip": "left_leg", "left_knee": "left_leg", "left_ankle": "left_leg",
    "right_hip": "right_leg", "right_knee": "right_leg", "right_ankle": "right_leg",
    "left_shoulder": "left_arm", "left_elbow": "left_arm", "left_hand": "left_hand",
    "right_shoulder": "right_arm", "right_elbow": "right_arm", "right_hand": "right_hand",
}
#: The limb each bone is drawn in.
BONE_DRAW_LIMB: dict[str, str] = {
    "torso": "torso", "left_hip": "torso", "right_hip": "torso", "head": "head",
    "left_clavicle": "torso", "right_clavicle": "torso",
    "left_upper_arm": "left_arm", "left_forearm": "left_arm",
    "right_upper_arm": "right_arm", "right_forearm": "right_arm",
    "left_thigh": "left_leg", "left_shin": "left_leg",
    "right_thigh": "right_leg", "right_shin": "right_leg",
}
SILHOUETTE_COLOR = (40, 120, 255, 255)
SKIN_COLOR = (255, 170, 0, 255)
ESTIMATE_COLOR = (255, 255, 255)
GROUND_TRUTH_COLOR = (60, 255, 60)
FILTERED_COLOR = (80, 200, 255)
FILTERED_MEAN_COLOR = (80, 200, 255)
FUSED_COLOR = (255, 120, 220)
#: The skeletons logged once the whole take is fitted (:mod:`mvpose.take`): kind -> (class id,
#: colour, the error series' name).
TAKE_SKELETONS = {"fused": (FUSED_CLASS, FUSED_COLOR, "fused mean"),
                  "filtered": (FILTERED_CLASS, FILTERED_COLOR, "filtered mean")}
SIDE1_COLOR = (255, 40, 40)
SIDE2_COLOR = (40, 230, 40)
SIMPLEX_COLOR = (255, 255, 255, 70)
BEST_COLOR = (255, 0, 255)
#: the skin ellipses: faint, thin and under the skeleton, so that the bare torso's large
#: ellipse does not hide the fit
ELLIPSE_COLOR = (255, 170, 0, 140)
ELLIPSE_END_COLOR = (255, 90, 0, 200)

#: no time-based chunk flushing (a day): see :class:`Recorder`
DETERMINISTIC_FLUSH_TICK_S = 86400.0
ELLIPSE_POINTS = 48
#: How far (px) a mask's logged outline may stray from the mask's boundary (Douglas-Peucker):
#: a 1080x1920 silhouette's 1700 boundary vertices become about 300.
OUTLINE_TOLERANCE_PX = 1.0


_ENTITY_TABLE: tuple[tuple[str, str, str], ...] = (
    ("world", "ViewCoordinates, AnnotationContext", "static: world frame (right-handed, Z up, metres); class ids of limbs, parts, joints"),
    ("world/floor", "LineStrips3D", "static: a 1 m grid on the floor around the capture volume: z = 0, or the floor measured under the first frame's feet"),
    ("world/cameras/<cam>", "Transform3D, Pinhole", "static: world-to-camera pose (OpenCV R, t), intrinsics K, image size"),
    ("world/cameras/<cam>/background", "EncodedImage", "static: the empty-scene background plate (when given)"),
    ("world/cameras/<cam>/image", "AssetVideo, VideoFrameReference or EncodedImage or Image",
     "video input: the camera's own video file (static) and per frame the reference to its frame; else the image (JPEG quality 85; raw RGB with raw_images=True)"),
    ("world/cameras/<cam>/silhouette", "LineStrips2D", "the silhouette mask's outline: closed polygons within 1 px of its boundary, outer ones before the holes they hold"),
    ("world/cameras/<cam>/skin", "LineStrips2D", "the skin mask's outline, as the silhouette's (detail full / default)"),
    ("world/cameras/<cam>/keypoints", "Points2D", "silhouette keypoints and skin joints, labelled by name (detail full / default)"),
    ("world/cameras/<cam>/skin_ellipses", "LineStrips2D, Points2D, mvpose.EllipseParams",
     "skin ellipse outlines, major-axis end points, and their parameters (detail full / default)"),
    ("world/cameras/<cam>/contour", "Points2D", "labelled contour pixels, class id = limb id (mvpose.parts.LIMBS) (detail full / default)"),
    ("world/cameras/<cam>/skeleton", "LineStrips2D", "the estimated skeleton projected into the view, one strip per bone"),
    ("world/cameras/<cam>/search/simplex", "LineStrips2D", "per iteration: the current stage's bones for every simplex vertex (frames with searches)"),
    ("world/cameras/<cam>/search/best_bone", "LineStrips2D", "per iteration: the current stage's bones for the best vertex (frames with searches)"),
    ("world/cameras/<cam>/search/samples", "Points2D, LineStrips2D",
     "final-iteration bone samples and lines to the nearest side-1 (red) / side-2 (green) points (frames with searches)"),
    ("world/skeleton/estimate", "Points3D", "the fitted 15 joints, keypoint ids, connected by the bones"),
    ("world/skeleton/ground_truth", "Points3D", "the ground-truth joints (when known)"),
    ("world/skeleton/fused", "Points3D",
     "the backward pass's result: the take's start repaired (the default) or the whole take fused (--backward), logged after the take is fitted, connected by the bones"),
    ("world/skeleton/filtered", "Points3D", "the filtered joints (--filter), logged after the take is fitted, connected by the bones"),
    ("errors/<joint>", "Scalars, SeriesLines", "per-joint 3D error, mm"),
    ("errors/mean", "Scalars, SeriesLines", "mean 3D joint error of the frame, mm"),
    ("errors/fused/mean", "Scalars, SeriesLines", "mean 3D joint error of the fused skeleton per frame, mm (when the backward pass ran and the error is known)"),
    ("errors/filtered/mean", "Scalars, SeriesLines", "mean 3D joint error of the filtered skeleton per frame, mm (--filter, when known)"),
    ("optimizer/<stage>", "mvpose.StageStats", "per frame: iterations, evaluations, converged, final cost (detail full / default)"),
    ("optimizer/<stage>/cost", "Scalars, SeriesLines", "the best cost after every iteration (iteration timeline only; frames with searches)"),
    ("optimizer/<stage>/final_cost", "Scalars, SeriesLines", "the final cost of the stage per frame (detail full / default)"),
    ("fit_quality/<cam>/iou", "Scalars, SeriesLines", "the fit's self-check: IoU of the projected body model with the view's silhouette"),
    ("fit_quality/mean", "Scalars, SeriesLines", "the frame's mean body-model IoU over the views (no ground truth needed)"),
    ("fit_quality/score", "Scalars, SeriesLines",
     "the self-check's score of the frame, 0-1: silhouettes explained and parts inside them (drops when the fit is wrong)"),
    ("fit_quality/parts/<joint>", "Scalars, SeriesLines", "per joint: the fraction of the bone ending in it that lies inside the silhouettes"),
    ("fit_quality/<stage>/cost_per_sample", "Scalars, SeriesLines", "the stage's final cost per bone sample, px"),
    ("log", "TextLog", "one line per frame (error, iterations); warnings (WARN), failed frames (ERROR)"),
    ("description", "TextDocument", "static: Markdown: input, cameras, options, and the summary table"),
    ("summary", "TextDocument", "static: the run summary as JSON, without wall-clock figures"),
)


def entity_table() -> list[tuple[str, str, str]]:
    """The entity layout of a recording: (path pattern, archetype(s), what), as in the module doc.

    Patterns use ``<cam>``, ``<joint>`` and ``<stage>`` placeholders; :func:`match_entity`
    maps a concrete path onto its pattern.
    """
    return list(_ENTITY_TABLE)


def _pattern_regex(pattern: str) -> re.Pattern:
    parts = []
    for tok in re.split(r"(<cam>|<joint>|<stage>)", pattern):
        if tok == "<cam>":
            parts.append(r"[^/]+")
        elif tok == "<joint>":
            parts.append("(?:" + "|".join(JOINTS) + ")")
        elif tok == "<stage>":
            parts.append(r"[^/]+")
        else:
            parts.append(re.escape(tok))
    return re.compile("^" + "".join(parts) + "$")


_PATTERNS = [(p, _pattern_regex(p)) for p, _, _ in _ENTITY_TABLE]


def match_entity(path: str) -> str | None:
    """The :func:`entity_table` pattern a concrete entity path belongs to (None: not in the table)."""
    p = path.lstrip("/")
    for pattern, rx in _PATTERNS:
        if rx.match(p):
            return pattern
    return None


# ------------------------------------------------------------------------------------------
# Deterministic summary
# ------------------------------------------------------------------------------------------
_VOLATILE_KEY = re.compile(r"(^|_|\.)(seconds|second|secs|time|times|timing|timings|fps|wall|elapsed|duration)(_|$)", re.I)


def deterministic_summary(summary: Any) -> Any:
    """The summary without wall-clock figures: every dict key that names a time is dropped.

    A key is volatile when one of its ``_``-separated words is ``seconds``, ``time``,
    ``timing``, ``fps``, ``wall``, ``elapsed`` or ``duration`` (e.g. ``seconds_per_frame``,
    ``total_time``). This is what the recording stores, so that two runs compare equal.
    """
    if isinstance(summary, Mapping):
        return {k: deterministic_summary(v) for k, v in summary.items() if not _VOLATILE_KEY.search(str(k))}
    if isinstance(summary, (list, tuple)):
        return [deterministic_summary(v) for v in summary]
    if isinstance(summary, np.generic):
        return summary.item()
    if isinstance(summary, np.ndarray):
        return summary.tolist()
    return summary


def _summary_markdown(summary: Mapping) -> str:
    rows = []

    def walk(prefix, v):
        if isinstance(v, Mapping):
            for k, x in v.items():
                walk(f"{prefix}.{k}" if prefix else str(k), x)
        elif isinstance(v, (list, tuple)) and len(v) > 8:
            rows.append((prefix, f"[{len(v)} values]"))
        else:
            rows.append((prefix, json.dumps(v) if not isinstance(v, str) else v))

    walk("", summary)
    return "| figure | value |\n|---|---|\n" + "\n".join(f"| `{k}` | {v} |" for k, v in rows)


# ------------------------------------------------------------------------------------------
# Batched forward kinematics (the NM trace draws thousands of poses per frame)
# ------------------------------------------------------------------------------------------
#: Batched forward kinematics (:func:`mvpose.skeleton.forward_kinematics_batch`) under its
#: recorder name.
fk_batch = forward_kinematics_batch


def stage_base_params(fit) -> list[np.ndarray]:
    """The 29-vector each stage's search varied, one per stage: the one the fit hands over
    (``StageFit.base``), else rebuilt from the initialisation updated by the earlier stages'
    results (Fig. 7; a fit made without the hand-over)."""
    current = np.asarray(fit.init_params, float).copy()
    out = []
    for st in fit.stages:
        base = getattr(st, "base", None)
        out.append(np.asarray(base, float).copy() if base is not None else current.copy())
        idx = list(st.param_index)
        if idx and np.asarray(st.search.x).size == len(idx):
            current[idx] = st.search.x
    return out


# ------------------------------------------------------------------------------------------
# Small geometry helpers
# ------------------------------------------------------------------------------------------
def ellipse_outline(center, axes, angle_deg, n: int = ELLIPSE_POINTS) -> np.ndarray:
    """(n + 1, 2) closed outline of an ellipse with full axis lengths ``axes``."""
    t = np.linspace(0.0, 2 * np.pi, n + 1)
    a, b = float(axes[0]) / 2, float(axes[1]) / 2
    th = math.radians(float(angle_deg))
    c, s = math.cos(th), math.sin(th)
    x, y = a * np.cos(t), b * np.sin(t)
    return np.stack([center[0] + c * x - s * y, center[1] + s * x + c * y], axis=1)


def mask_outline(mask: np.ndarray, tolerance: float = OUTLINE_TOLERANCE_PX) -> list[np.ndarray]:
    """A binary mask's boundary as closed polygons, each (n + 1, 2) float32 pixel coordinates
    (the first point repeated at the end), within ``tolerance`` px of the boundary
    (``cv2.approxPolyDP``).

    Ordered by nesting depth (the outer boundaries of the pieces, then the holes in them, then
    pieces inside holes...); outer boundaries turn one way (positive shoelace area in image
    coordinates) and holes the other, so that :func:`outline_mask` fills them back in.
    """
    m = _as_u8(mask)
    rows = np.flatnonzero(m.any(axis=1))
    if rows.size == 0:
        return []
    # traced on the mask's bounding box and shifted back (the same contours as on the whole
    # image, tests/test_record.py; a 1080p frame's person is a tenth of it)
    cols = np.flatnonzero(m[rows[0]:rows[-1] + 1].any(axis=0))
    y0, x0 = int(rows[0]), int(cols[0])
    box = np.ascontiguousarray(m[y0:int(rows[-1]) + 1, x0:int(cols[-1]) + 1])
    contours, hierarchy = cv2.findContours(box, cv2.RETR_TREE, cv2.CHAIN_APPROX_SIMPLE, offset=(x0, y0))
    return contour_polygons(contours, hierarchy, tolerance)


def contour_polygons(contours, hierarchy, tolerance: float = OUTLINE_TOLERANCE_PX) -> list[np.ndarray]:
    """``cv2.findContours``'s (``RETR_TREE``) contours as :func:`mask_outline` gives them: each
    within ``tolerance`` px (``cv2.approxPolyDP``), closed, ordered by nesting depth and oriented
    (outer boundaries positive, holes negative)."""
    parent = hierarchy[0][:, 3]
    depth = np.zeros(len(contours), int)
    for i in range(len(contours)):
        j = parent[i]
        while j >= 0:
            depth[i] += 1
            j = parent[j]
    out = []
    for i in sorted(range(len(contours)), key=lambda k: (depth[k], k)):
        poly = cv2.approxPolyDP(contours[i], tolerance, True).reshape(-1, 2).astype(np.float32)
        area = _signed_area(poly)
        if (area < 0) if depth[i] % 2 == 0 else (area > 0):
            poly = poly[::-1]
        out.append(np.concatenate([poly, poly[:1]]))
    return out


def _signed_area(poly: np.ndarray) -> float:
    x, y = np.asarray(poly, float).T
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def outline_mask(polygons: Iterable[np.ndarray], size: tuple[int, int]) -> np.ndarray:
    """The mask (h, w) bool that the polygons of :func:`mask_outline` outline (``size`` = (w, h)),
    to within the outline's tolerance: each polygon filled in turn, an outer one with True, a
    hole with False."""
    w, h = size
    out = np.zeros((h, w), np.uint8)
    for poly in polygons:
        p = np.asarray(poly, float).reshape(-1, 2)
        if len(p) > 1 and np.allclose(p[0], p[-1]):
            p = p[:-1]
        if len(p):
            cv2.fillPoly(out, [np.round(p).astype(np.int32)], 0 if _signed_area(p) < 0 else 1)
    return out.astype(bool)


def _jpeg(img) -> bytes:
    """JPEG bytes of an image (an already encoded :class:`mvpose.io.images.JpegImage` is kept)."""
    if isinstance(img, JpegImage):
        return img.data
    return encode_jpeg(img, JPEG_QUALITY).data


def strips_array(segs: np.ndarray) -> pa.Array:
    """(S, P, 2) points of S strips of P points each as the LineStrip2D arrow column, built
    with numpy (rerun's own conversion loops over strips in Python: 25 ms per frame here)."""
    segs = np.ascontiguousarray(segs, dtype=np.float32)
    S, P = segs.shape[0], segs.shape[1]
    dtype = rr.components.LineStrip2DBatch._ARROW_DATATYPE
    flat = pa.array(segs.reshape(-1))
    inner = pa.FixedSizeListArray.from_arrays(flat, type=dtype.value_type)
    offsets = pa.array(np.arange(0, S * P + 1, P, dtype=np.int32))
    return pa.ListArray.from_arrays(offsets, inner, type=dtype)


def _as_u8(mask: np.ndarray) -> np.ndarray:
    """A 0/1 uint8 view (bool masks: no copy) of a mask."""
    m = np.asarray(mask)
    if m.dtype == np.bool_:
        return m.view(np.uint8)
    return (m > 0).view(np.uint8)


def _finite_rows(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, float).reshape(-1, a.shape[-1] if np.ndim(a) else 1)
    return np.all(np.isfinite(a), axis=1)


# ------------------------------------------------------------------------------------------
# The blueprint
# ------------------------------------------------------------------------------------------
#: What a camera's view shows at first (the fit), and what it holds hidden, one click away
#: (the eye beside the entity in the blueprint panel): the features and the searches.
CAMERA_VIEW_SHOWN = ("image", "silhouette", "skeleton")
CAMERA_VIEW_HIDDEN = ("skin", "skin_ellipses", "contour", "keypoints", "search/simplex", "search/best_bone", "search/samples")


_DETAIL_WORDS = {
    "full": "every search of every frame",
    "default": "the searches of every 10th frame and of the frames whose fit carries a warning",
    "light": "images, silhouette outlines, skeletons, errors and the self-check only",
}


def default_blueprint(rig, detail: Detail | None = None) -> rrb.Blueprint:
    """The fit first: on the left one 2D view per camera with the image, the silhouette's outline
    and the projected skeleton; the features (skin outline and ellipses, contour labels,
    keypoints) and the searches (simplex, best bone, samples) are in the same views, hidden, one
    click away in the blueprint panel (only what ``detail`` logs). On the right the 3D view
    (cameras, both skeletons), as tall as the cameras. Below, one unit per plot: the joint
    errors (mm), the self-check's IoU (0-1), the cost per sample (px), the optimiser's costs,
    and the log above the run description. Every view is visible (no tabs: a view in a hidden
    tab is not drawn) and named differently from its origin. ``rig``: a Rig, or a list of
    camera names."""
    detail = detail or DETAIL_LEVELS["default"]
    names = [c if isinstance(c, str) else c.name for c in rig]
    sizes = [(1920, 1080) if isinstance(c, str) else tuple(c.size) for c in rig]
    hidden = [e for e in CAMERA_VIEW_HIDDEN if (detail.search_every if e.startswith("search/") else detail.features)]
    cam_views = [
        rrb.Spatial2DView(origin=f"world/cameras/{c}", name=f"Camera {c}",
                          contents=[f"$origin/{e}" for e in CAMERA_VIEW_SHOWN + tuple(hidden)],
                          overrides={f"world/cameras/{c}/{e}": rrb.EntityBehavior(visible=False) for e in hidden})
        for c in names
    ]
    size = sizes[0] if sizes else (1920, 1080)
    cols = _grid_columns(len(cam_views), size)
    cams = rrb.Grid(*cam_views, grid_columns=cols)
    # the cameras get the width their grid needs at the row's height, the 3D view about a square
    cams_width = cols * size[0] / (math.ceil(len(cam_views) / cols) * size[1])
    in_3d = ["+ world/**"]
    for c in names:
        in_3d += [f"- world/cameras/{c}/background", f"- world/cameras/{c}/search/**", f"- world/cameras/{c}/contour",
                  f"- world/cameras/{c}/skin_ellipses", f"- world/cameras/{c}/keypoints", f"- world/cameras/{c}/skin"]
    view_3d = rrb.Spatial3DView(origin="world", name="3D: cameras and skeletons", contents=in_3d,
                                eye_controls=_eye(rig))
    plots = [
        rrb.TimeSeriesView(origin="errors", name="Joint errors (mm)", plot_legend=rrb.PlotLegend(visible=False)),
        rrb.TimeSeriesView(origin="fit_quality", name="Fit self-check: IoU and score (0-1)",
                           contents=[f"$origin/{c}/iou" for c in names] + ["$origin/mean", "$origin/score",
                                                                             "$origin/parts/**"],
                           overrides={f"fit_quality/parts/{b.child}": rrb.EntityBehavior(visible=False) for b in BONES},
                           axis_y=rrb.ScalarAxis(range=(0.0, 1.0)), plot_legend=rrb.PlotLegend(visible=False)),
        rrb.TimeSeriesView(origin="fit_quality", name="Cost per sample (px)",
                           contents=[f"$origin/{stage}/cost_per_sample" for stage, _ in STAGES],
                           plot_legend=rrb.PlotLegend(visible=False)),
    ]
    if detail.optimizer or detail.search_every:
        plots.append(rrb.TimeSeriesView(origin="optimizer", name="Optimiser cost", plot_legend=rrb.PlotLegend(visible=False)))
    text = rrb.Vertical(rrb.TextLogView(origin="log", name="Run log"),
                        rrb.TextDocumentView(origin="description", name="About this run"))
    return rrb.Blueprint(
        rrb.Vertical(rrb.Horizontal(cams, view_3d, column_shares=[cams_width, 1.0]),
                     rrb.Horizontal(*plots, text, column_shares=[2] * len(plots) + [3]),
                     row_shares=[5, 2]),
        rrb.BlueprintPanel(state="expanded"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="frame"),
        collapse_panels=False,
    )


def _grid_columns(n: int, image_size: tuple[int, int], area: tuple[float, float] = (3.0, 2.5)) -> int:
    """The number of columns that shows ``n`` images of ``image_size`` (w, h) largest in a
    grid cell area of aspect ``area`` (w, h): portrait footage side by side, landscape stacked."""
    w, h = (float(v) for v in image_size)

    def scale(cols: int) -> float:
        rows = math.ceil(n / cols)
        return min(area[0] / cols / w, area[1] / rows / h)

    return max(range(1, max(1, n) + 1), key=lambda cols: (scale(cols), -cols))


def _eye(rig) -> rrb.EyeControls3D | None:
    """A 3D eye between the first two cameras, above and behind them, looking at the centre."""
    centres = [c.center for c in rig if not isinstance(c, str)]
    if not centres:
        return None
    C = np.array(centres)
    target = np.array([C[:, 0].mean(), C[:, 1].mean(), 0.9])
    r = float(np.median(np.linalg.norm(C[:, :2] - target[:2], axis=1))) or 3.0
    d = C[0, :2] - target[:2]
    ang = math.atan2(d[1], d[0]) + math.pi / max(2, len(C))  # between the first two cameras
    pos = target + np.array([1.2 * r * math.cos(ang), 1.2 * r * math.sin(ang), 0.7 * r])
    return rrb.EyeControls3D(position=pos.tolist(), look_target=target.tolist(), eye_up=[0.0, 0.0, 1.0])


def annotation_context() -> rr.AnnotationContext:
    """Limbs (ids 0..8), fine parts (20 + part id), the masks (40, 41) and the two skeletons
    (50 estimate, 51 ground truth, 52 filtered, keypoint id = joint index, connected by the bones)."""
    classes: list[Any] = []
    for i, name in LIMBS.items():
        classes.append(rr.ClassDescription(info=rr.AnnotationInfo(id=i, label=name, color=LIMB_COLORS[name])))
    for i, name in PARTS.items():
        classes.append(rr.ClassDescription(info=rr.AnnotationInfo(id=PART_CLASS_OFFSET + i, label=name, color=part_color(name))))
    classes.append(rr.ClassDescription(info=rr.AnnotationInfo(id=SILHOUETTE_CLASS, label="silhouette", color=SILHOUETTE_COLOR)))
    classes.append(rr.ClassDescription(info=rr.AnnotationInfo(id=SKIN_CLASS, label="skin", color=SKIN_COLOR)))
    est_kp = [rr.AnnotationInfo(id=i, label=j, color=LIMB_COLORS[JOINT_LIMB[j]]) for i, j in enumerate(JOINTS)]
    gt_kp = [rr.AnnotationInfo(id=i, label=j) for i, j in enumerate(JOINTS)]
    pairs = [tuple(int(x) for x in p) for p in BONE_JOINT_PAIRS]
    classes.append(rr.ClassDescription(info=rr.AnnotationInfo(id=ESTIMATE_CLASS, label="estimate", color=ESTIMATE_COLOR),
                                       keypoint_annotations=est_kp, keypoint_connections=pairs))
    classes.append(rr.ClassDescription(info=rr.AnnotationInfo(id=GROUND_TRUTH_CLASS, label="ground_truth", color=GROUND_TRUTH_COLOR),
                                       keypoint_annotations=gt_kp, keypoint_connections=pairs))
    for kind, (cid, color, _) in TAKE_SKELETONS.items():
        classes.append(rr.ClassDescription(info=rr.AnnotationInfo(id=cid, label=kind, color=color),
                                           keypoint_annotations=gt_kp, keypoint_connections=pairs))
    return rr.AnnotationContext(classes)


# ------------------------------------------------------------------------------------------
# The recorder
# ------------------------------------------------------------------------------------------
class Recorder:
    """Writes one run to Rerun. See the module docstring for the entity layout.

    rig: the cameras (:class:`mvpose.cameras.Rig`). save: ``.rrd`` target (written atomically).
    connect: a viewer's gRPC URL (``rerun+http://HOST:PORT/proxy``; ``""`` for the default).
    spawn: start a native viewer and stream to it. With none of the three the recorder is a
    no-op. raw_images: log the images uncompressed instead of JPEG. recording_id: fixed so that
    two runs compare equal. description_md: Markdown shown in the description view.
    record_timing: also log wall-clock seconds (``timing/<stage>`` scalars, and in the log
    lines); off by default because it makes recordings differ between identical runs.
    log_search: draw the Nelder-Mead simplex / best bones and the cost per iteration (on the
    frames that ``detail`` gives searches; the final samples are logged there either way).
    fps: the capture's frame rate: frames also carry the ``time`` timeline (``frame / fps`` s).
    videos: camera -> video file (MP4, a codec the viewer decodes): the file is logged once as
    the camera's ``image`` (an ``AssetVideo``, the user's own bytes) and frame ``f`` as a
    reference to the video's ``f``-th frame (its presentation timestamp); the images given for
    these cameras are not logged. detail: the level of detail, a name of :data:`DETAIL_LEVELS`.
    """

    def __init__(self, rig, *, save: str | os.PathLike | None = None, connect: str | None = None, spawn: bool = False,
                 raw_images: bool = False, recording_id: str = "mvpose", description_md: str = "",
                 app_id: str = "mvpose", record_timing: bool = False, log_search: bool = True,
                 fps: float | None = None, videos: Mapping[str, str | os.PathLike] | None = None,
                 detail: str = "default"):
        if detail not in DETAIL_LEVELS:
            raise ValueError(f"detail {detail!r}: choose one of {', '.join(DETAIL_LEVELS)}")
        self.detail = DETAIL_LEVELS[detail]
        self.videos = {c: Path(p) for c, p in (videos or {}).items()}
        self._video_times: dict[str, np.ndarray] = {}  # camera -> presentation time (ns) of each video frame
        self.rig = rig
        self.fps = float(fps) if fps else None
        self.cameras = [c.name for c in rig]
        self.raw_images = raw_images
        self.record_timing = record_timing
        self.log_search = log_search
        self.description_md = description_md
        self.target: Path | None = Path(save) if save is not None else None
        self._tmp: Path | None = None
        self._done = False
        self._iteration = 0
        self._frames = 0
        self._result_ticks: dict[int, int] = {}  # frame -> the iteration tick its results were logged at
        self.enabled = bool(save is not None or connect is not None or spawn)
        # chunk boundaries must not depend on timing, or two identical runs split their rows into
        # different chunks and `rerun rrd compare` finds them different: no periodic flush, only
        # flushes by size (memory stays bounded), which depend on the logging order alone
        batcher = rr.ChunkBatcherConfig(flush_tick=DETERMINISTIC_FLUSH_TICK_S, flush_num_bytes=1024 * 1024,
                                        flush_num_rows=64)
        self.rec = rr.RecordingStream(app_id, recording_id=recording_id, send_properties=False, batcher_config=batcher)
        self._floor_box = None  # the floor grid's extent (x, y lows and highs), from log_setup's cameras
        self.rec.set_log_time_enabled(False)
        self.blueprint = default_blueprint(rig, self.detail)
        sinks: list[Any] = []
        if self.target is not None:
            try:
                self.target.parent.mkdir(parents=True, exist_ok=True)
                fd, tmp = tempfile.mkstemp(prefix=f".{self.target.name}.", suffix=".tmp", dir=self.target.parent)
            except OSError as e:
                raise InputError(f"{self.target}: cannot write the recording there ({e.strerror or e})") from None
            os.close(fd)
            self._tmp = Path(tmp)
            atexit.register(self._cleanup_tmp)
            sinks.append(rr.FileSink(str(self._tmp)))
        if spawn:
            rr.spawn(connect=False, hide_welcome_screen=True)
            if connect is None:
                connect = ""
        if connect is not None:
            sinks.append(rr.GrpcSink(connect or None))
        if sinks:
            self.rec.set_sinks(*sinks, default_blueprint=self.blueprint)
        self.mean_error_mm: list[float] = []
        self._pool = None

    # -- lifecycle ---------------------------------------------------------------------------
    def _cleanup_tmp(self) -> None:
        if self._tmp is not None and not self._done:
            with contextlib.suppress(OSError):
                self._tmp.unlink()

    def _finish(self, keep: bool) -> None:
        if self._done:
            return
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        try:
            self.rec.flush()
            self.rec.disconnect()  # drops the file sink: writes the footer and closes the file
            if self._tmp is not None:
                if keep:
                    umask = os.umask(0)
                    os.umask(umask)
                    os.chmod(self._tmp, 0o666 & ~umask)  # mkstemp made it 0600
                    os.replace(self._tmp, self.target)
                else:
                    self._tmp.unlink(missing_ok=True)
        except BaseException:
            if self._tmp is not None:
                with contextlib.suppress(OSError):
                    self._tmp.unlink()
            raise
        finally:
            self._done = True

    def close(self) -> None:
        """Flush everything; with ``save``, rename the finished file onto the target."""
        self._finish(keep=True)

    def abort(self, keep: bool = True) -> None:
        """Stop after an interruption: with ``keep`` the frames so far become a valid file at the
        target (footer written, then renamed); without it the temporary file is removed."""
        if not self._done and keep:
            with contextlib.suppress(Exception):
                self.rec.log("log", rr.TextLog(f"run interrupted after {self._frames} frame(s)", level=rr.TextLogLevel.WARN))
        self._finish(keep=keep)

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort(keep=exc_type is KeyboardInterrupt)

    # -- setup -------------------------------------------------------------------------------
    def log_setup(self, rig=None, backgrounds: Mapping[str, np.ndarray] | None = None) -> None:
        """Static data: world coordinates, annotation context, floor, cameras, backgrounds, description."""
        if not self.enabled:  # no sink: nothing to log (rerun would buffer it all in memory)
            return
        rig = rig if rig is not None else self.rig
        rec = self.rec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, annotation_context(), static=True)
        centres = np.array([c.center for c in rig]) if len(rig) else np.zeros((1, 3))
        mid = centres.mean(axis=0)
        dist = float(np.median(np.linalg.norm(centres - mid, axis=1))) if len(rig) > 1 else 3.0
        plane = float(np.clip(0.12 * dist, 0.15, 1.0))
        # floor grid: 1 m lines covering the cameras' footprint
        self._floor_box = (np.floor(np.min(centres[:, :2], axis=0) * 0.6) - 1, np.ceil(np.max(centres[:, :2], axis=0) * 0.6) + 1)
        self._log_floor(0.0)
        for cam in rig:
            path = f"world/cameras/{cam.name}"
            rec.log(
                path,
                rr.Transform3D(translation=cam.t, mat3x3=cam.R, relation=rr.TransformRelation.ChildFromParent),
                rr.Pinhole(image_from_camera=cam.K, resolution=[cam.width, cam.height], camera_xyz=rr.ViewCoordinates.RDF,
                           image_plane_distance=plane),
                static=True,
            )
            if backgrounds and cam.name in backgrounds and backgrounds[cam.name] is not None:
                rec.log(f"{path}/background", self._image(backgrounds[cam.name]), static=True)
            if cam.name in self.videos:
                self._log_video(cam.name, self.videos[cam.name])
        for name in JOINTS:
            rec.log(f"errors/{name}", rr.SeriesLines(colors=[LIMB_COLORS[JOINT_LIMB[name]]], names=[name], widths=[1.0]), static=True)
        rec.log("errors/mean", rr.SeriesLines(colors=[(255, 255, 255)], names=["mean"], widths=[3.0]), static=True)
        for kind, (_, color, name) in TAKE_SKELETONS.items():
            rec.log(f"errors/{kind}/mean", rr.SeriesLines(colors=[color], names=[name], widths=[3.0]), static=True)
        for i, (stage, _) in enumerate(STAGES):
            color = LIMB_COLORS.get(stage, LIMB_COLORS["torso"] if stage == "torso" else (200, 200, 200))
            if self.detail.search_every:
                rec.log(f"optimizer/{stage}/cost", rr.SeriesLines(colors=[color], names=[f"{stage} cost"]), static=True)
            if self.detail.optimizer:
                rec.log(f"optimizer/{stage}/final_cost", rr.SeriesLines(colors=[color], names=[f"{stage} final cost"],
                                                                        widths=[2.0]), static=True)
            rec.log(f"fit_quality/{stage}/cost_per_sample", rr.SeriesLines(colors=[color], names=[f"{stage} cost / sample"]),
                    static=True)
        for cam in rig:
            rec.log(f"fit_quality/{cam.name}/iou", rr.SeriesLines(names=[f"{cam.name} IoU"]), static=True)
        rec.log("fit_quality/mean", rr.SeriesLines(colors=[(255, 255, 255)], names=["mean IoU"], widths=[3.0]), static=True)
        rec.log("fit_quality/score", rr.SeriesLines(colors=[(255, 90, 200)], names=["score"], widths=[3.0]), static=True)
        for name in (b.child for b in BONES):  # every joint a bone ends in (all but the pelvis)
            rec.log(f"fit_quality/parts/{name}", rr.SeriesLines(colors=[LIMB_COLORS[JOINT_LIMB[name]]], names=[name], widths=[1.0]),
                    static=True)
        rec.log("description", rr.TextDocument(self._description(), media_type=rr.MediaType.MARKDOWN), static=True)

    def _log_video(self, cam: str, path: Path) -> None:
        """The camera's video file as its static ``image`` (the file's own bytes), and the
        presentation times of its frames for the per-frame references."""
        try:
            asset = rr.AssetVideo(path=path)
            times = np.asarray(asset.read_frame_timestamps_nanos(), np.int64)
        except Exception as e:  # noqa: BLE001 - rerun's demuxer: a file it cannot read is logged as such
            self.rec.log("log", rr.TextLog(f"{path}: the viewer cannot read this video ({e}); camera {cam} has no images",
                                           level=rr.TextLogLevel.WARN), static=True)
            self._video_times[cam] = np.zeros(0, np.int64)
            return
        self.rec.log(f"world/cameras/{cam}/image", asset, static=True)
        self._video_times[cam] = np.sort(times)

    def _description(self, summary_md: str = "") -> str:
        md = self.description_md or f"# mvpose run\n\nCameras: {', '.join(self.cameras)}\n"
        if summary_md:
            md = md.rstrip() + "\n\n## Summary\n\n" + summary_md.strip() + "\n"
        md += ("\n\n## Reading this recording\n\nEach camera's view shows the image, the silhouette's outline and the "
               "projected skeleton. The features (skin outline and ellipses, contour labels, keypoints) and the "
               "searches (simplex, best bone, samples) are in the same views, hidden: open the view in the blueprint "
               "panel and click the eye beside the entity. Timelines: `frame` (per frame), `time` (its seconds in the "
               "capture) and `iteration` (every Nelder-Mead iteration of the run, monotonic). Switch to `iteration` to "
               "replay the searches: the simplex (faint) and the best vertex (magenta) of the current stage in every "
               f"view, and the cost per stage. Level of detail: `{self.detail.name}` ({_DETAIL_WORDS[self.detail.name]}). "
               "Wall-clock timings are not in the recording (they would make identical runs differ); see the "
               "`--summary` JSON.\n")
        return md

    def _images(self, imgs: list) -> list:
        """Image archetypes for several images (arrays, or JpegImage encoded elsewhere); JPEG
        encoding runs on two threads (cv2 releases the GIL)."""
        if self.raw_images or len(imgs) < 2 or all(isinstance(im, JpegImage) for im in imgs):
            return [self._image(im) for im in imgs]
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(2, thread_name_prefix="mvpose-jpeg")
        return [rr.EncodedImage(contents=b, media_type=rr.MediaType.JPEG) for b in self._pool.map(_jpeg, imgs)]

    def _image(self, img):
        if self.raw_images and not isinstance(img, JpegImage):
            return rr.Image(np.ascontiguousarray(img), color_model="RGB" if np.ndim(img) == 3 else "L")
        return rr.EncodedImage(contents=_jpeg(img), media_type=rr.MediaType.JPEG)

    # -- one frame ---------------------------------------------------------------------------
    def _log_floor(self, z: float) -> None:
        """The static floor grid (``world/floor``) at height ``z`` (m)."""
        lo, hi = self._floor_box
        lines = [np.array([[x, lo[1], z], [x, hi[1], z]]) for x in np.arange(lo[0], hi[0] + 1)]
        lines += [np.array([[lo[0], y, z], [hi[0], y, z]]) for y in np.arange(lo[1], hi[1] + 1)]
        self.rec.log("world/floor", rr.LineStrips3D(lines, colors=[(110, 110, 110)], radii=rr.Radius.ui_points(0.5)),
                     static=True)

    def log_frame(self, frame: int, images: Mapping[str, np.ndarray] | None = None,
                  features: Mapping[str, Any] | None = None, fit=None, skeleton: Skeleton | None = None,
                  gt_joints: np.ndarray | None = None, errors_mm: np.ndarray | None = None,
                  seconds: Mapping[str, float] | None = None, failed: str | None = None,
                  warnings: Iterable[str] = (), floor: float | None = None) -> None:
        """Log everything that exists for one frame (any argument may be None / empty; ``floor``:
        the floor's height measured at this frame, m, which moves the static floor grid)."""
        if not self.enabled:
            return
        rec = self.rec
        if floor is not None and self._floor_box is not None:
            self._log_floor(float(floor))
        it0 = self._iteration
        n_iter = sum(st.search.n_iterations for st in fit.stages) if fit is not None else 0
        it_end = it0 + n_iter  # results tick: one after the last search iteration
        self._iteration = it_end + 1
        self._frames += 1
        self._result_ticks[int(frame)] = it_end

        searches = fit is not None and self.detail.searches(self._frames - 1, flagged=bool(fit.warnings))

        self._set_frame_time(frame)
        rec.set_time("iteration", sequence=it0)
        self._log_video_frames(frame)
        imgs = [(c, im) for c, im in (images or {}).items() if im is not None and c not in self.videos]
        for cam_name, arch in zip([c for c, _ in imgs], self._images([im for _, im in imgs])):
            rec.log(f"world/cameras/{cam_name}/image", arch)
        for cam_name, vf in (features or {}).items():
            if vf is not None:
                self._log_features(f"world/cameras/{cam_name}", vf)

        if searches and skeleton is not None and self.log_search:
            self._log_search(fit, skeleton, it0)

        self._set_frame_time(frame)
        rec.set_time("iteration", sequence=it_end)
        if fit is not None:
            self._log_fit_results(fit, skeleton)
            if searches:
                self._log_samples(fit)
        if gt_joints is not None:
            g = np.asarray(gt_joints, float)
            ok = _finite_rows(g)
            rec.log("world/skeleton/ground_truth",
                    rr.Points3D(g[ok], class_ids=GROUND_TRUTH_CLASS, keypoint_ids=np.flatnonzero(ok), radii=0.02,
                                show_labels=False))
        mean = None
        if errors_mm is not None:
            e = np.asarray(errors_mm, float)
            for name, v in zip(JOINTS, e):
                if np.isfinite(v):
                    rec.log(f"errors/{name}", rr.Scalars(float(v)))
            if np.isfinite(e).any():
                mean = float(np.nanmean(e))
                rec.log("errors/mean", rr.Scalars(mean))
                self.mean_error_mm.append(mean)
        if self.record_timing and seconds:
            for k, v in seconds.items():
                rec.log(f"timing/{k}", rr.Scalars(float(v)))

        # the log line: deterministic figures only (unless record_timing)
        if failed:
            rec.log("log", rr.TextLog(f"frame {frame}: FAILED: {failed}", level=rr.TextLogLevel.ERROR))
        else:
            parts = []
            parts.append(f"mean error {mean:.1f} mm" if mean is not None else "no ground truth" if fit is not None else "not fitted")
            if fit is not None:
                parts.append(f"{n_iter} iterations, {sum(st.search.n_evals for st in fit.stages)} evaluations")
            if self.record_timing and seconds:
                parts.append(f"{sum(seconds.values()):.3f} s")
            rec.log("log", rr.TextLog(f"frame {frame}: " + ", ".join(parts), level=rr.TextLogLevel.INFO))
        for w in warnings:
            rec.log("log", rr.TextLog(f"frame {frame}: {w}", level=rr.TextLogLevel.WARN))

    def _log_video_frames(self, frame: int) -> None:
        """Frame ``frame`` of every camera with a video: a reference to the video's frame."""
        for cam, times in self._video_times.items():
            if 0 <= frame < len(times):
                self.rec.log(f"world/cameras/{cam}/image", rr.VideoFrameReference(nanoseconds=int(times[frame])))
            elif len(times):
                self.rec.log("log", rr.TextLog(f"frame {frame}: not in the video of camera {cam} ({len(times)} frames)",
                                               level=rr.TextLogLevel.WARN))

    def _set_frame_time(self, frame: int) -> None:
        self.rec.set_time("frame", sequence=int(frame))
        if self.fps:
            self.rec.set_time("time", duration=int(frame) / self.fps)

    def _log_features(self, path: str, vf) -> None:
        rec = self.rec
        sil = getattr(vf, "silhouette", None)
        skin = getattr(vf, "skin", None)
        contour = getattr(vf, "contour", None)
        if sil is not None and sil.mask is not None:
            rec.log(f"{path}/silhouette", rr.LineStrips2D(mask_outline(sil.mask), class_ids=SILHOUETTE_CLASS, show_labels=False,
                                                          radii=rr.Radius.ui_points(1.5), draw_order=5.0))
        if not self.detail.features:
            return
        if skin is not None and skin.mask is not None:
            rec.log(f"{path}/skin", rr.LineStrips2D(mask_outline(skin.mask), class_ids=SKIN_CLASS, show_labels=False,
                                                    radii=rr.Radius.ui_points(1.0), draw_order=6.0))
        # keypoints: silhouette keypoints and skin joints
        names, pts, colors = [], [], []
        for src, color in ((getattr(sil, "keypoints", None), (255, 255, 0)), (getattr(skin, "joints", None), (0, 255, 255))):
            for k, v in (src or {}).items():
                v = np.asarray(v, float).ravel()
                if v.size == 2 and np.all(np.isfinite(v)):
                    names.append(k)
                    pts.append(v)
                    colors.append(color)
        if contour is not None:
            for k, v in (contour.keypoints or {}).items():
                v = np.asarray(v, float).ravel()
                if v.size == 2 and np.all(np.isfinite(v)) and k not in names:
                    names.append(k)
                    pts.append(v)
                    colors.append((255, 128, 0))
        if pts:
            rec.log(f"{path}/keypoints", rr.Points2D(np.array(pts), labels=names, colors=colors,
                                                    radii=rr.Radius.ui_points(4.0), show_labels=False, draw_order=30.0))
        if skin is not None:
            ells = list(skin.ellipses or ())
            outlines = [ellipse_outline(e.center, e.axes, e.angle_deg) for e in ells]
            ends = [np.asarray(e.ends, float).reshape(2, 2) for e in ells]
            params = [] if not ells else [
                rr.DynamicArchetype("mvpose.EllipseParams", components={
                    "center_x": np.array([e.center[0] for e in ells], np.float64),
                    "center_y": np.array([e.center[1] for e in ells], np.float64),
                    "major": np.array([e.axes[0] for e in ells], np.float64),
                    "minor": np.array([e.axes[1] for e in ells], np.float64),
                    "angle_deg": np.array([e.angle_deg for e in ells], np.float64),
                    "area": np.array([e.area for e in ells], np.int64),
                    "role": [str(e.role) for e in ells],
                })]  # no ellipses: nothing to log (an empty DynamicArchetype is an error in rerun)
            rec.log(
                f"{path}/skin_ellipses",
                rr.LineStrips2D(outlines, colors=[ELLIPSE_COLOR], labels=[e.role for e in ells], show_labels=False,
                                radii=rr.Radius.ui_points(1.0), draw_order=20.0),
                rr.Points2D(np.concatenate(ends) if ends else np.zeros((0, 2)), colors=[ELLIPSE_END_COLOR],
                            radii=rr.Radius.ui_points(2.5), draw_order=21.0),
                *params,
            )
        if contour is not None and contour.points is not None and len(contour.points):
            labels = np.asarray(contour.labels, np.uint16)
            rec.log(f"{path}/contour", rr.Points2D(np.asarray(contour.points, np.float32), class_ids=labels,
                                                   radii=rr.Radius.ui_points(1.5), draw_order=10.0))

    def _log_search(self, fit, skeleton: Skeleton, it0: int) -> None:
        """The Nelder-Mead traces: cost per iteration, and the simplex / best bones per view."""
        rec = self.rec
        rec.disable_timeline("frame")
        rec.disable_timeline("time")
        bases = stage_base_params(fit)
        it = it0
        simplex_cols: dict[str, list] = {c: [] for c in self.cameras}
        best_cols: dict[str, list] = {c: [] for c in self.cameras}
        lens_simplex, lens_best, times = [], [], []
        for st, base in zip(fit.stages, bases):
            S = np.asarray(st.search.simplices, float)  # (I, n+1, n)
            I = S.shape[0]
            if I == 0:
                continue
            iters = np.arange(it, it + I, dtype=np.int64)
            costs = np.asarray(st.search.costs, float)
            best = costs[:, 0] if costs.ndim == 2 else costs.reshape(I, -1)[:, 0]
            rec.send_columns(f"optimizer/{st.name}/cost", indexes=[rr.TimeColumn("iteration", sequence=iters)],
                             columns=rr.Scalars.columns(scalars=best))
            # poses of every vertex of every iteration
            V = S.shape[1]
            P = np.repeat(base[None], I * V, axis=0)
            P[:, list(st.param_index)] = S.reshape(I * V, -1)
            J = fk_batch(P, skeleton, st.bones).reshape(I, V, len(JOINTS), 3)
            pairs = [(JOINT_INDEX[BONES[_bone_index(b)].parent], JOINT_INDEX[BONES[_bone_index(b)].child]) for b in st.bones]
            seg_idx = np.array(pairs, int).reshape(-1, 2)  # (nb, 2)
            nb = len(pairs)
            seg = J[:, :, seg_idx, :]  # (I, V, nb, 2, 3)
            for cam in self.rig:
                uv = cam.project(seg).astype(np.float32)  # (I, V, nb, 2, 2)
                simplex_cols[cam.name].append(uv[:, 1:].reshape(-1, 2, 2))
                best_cols[cam.name].append(uv[:, 0].reshape(-1, 2, 2))
            lens_simplex.append(np.full(I, (V - 1) * nb))
            lens_best.append(np.full(I, nb))
            times.append(iters)
            it += I
        if not times:
            return
        times_a = np.concatenate(times)
        ls = np.concatenate(lens_simplex)
        lb = np.concatenate(lens_best)
        for cam in self.cameras:
            base_path = f"world/cameras/{cam}/search"
            rec.send_columns(f"{base_path}/simplex", indexes=[rr.TimeColumn("iteration", sequence=times_a)],
                             columns=rr.LineStrips2D.columns(strips=strips_array(np.concatenate(simplex_cols[cam]))).partition(ls))
            rec.send_columns(f"{base_path}/best_bone", indexes=[rr.TimeColumn("iteration", sequence=times_a)],
                             columns=rr.LineStrips2D.columns(strips=strips_array(np.concatenate(best_cols[cam]))).partition(lb))
        # constant styling, once per entity (static)
        if not getattr(self, "_search_styled", False):
            for cam in self.cameras:
                base_path = f"world/cameras/{cam}/search"
                rec.log(f"{base_path}/simplex", rr.LineStrips2D.from_fields(colors=[SIMPLEX_COLOR], radii=rr.Radius.ui_points(1.0),
                                                                            draw_order=40.0), static=True)
                rec.log(f"{base_path}/best_bone", rr.LineStrips2D.from_fields(colors=[BEST_COLOR], radii=rr.Radius.ui_points(2.5),
                                                                              draw_order=41.0), static=True)
            self._search_styled = True

    def _log_fit_results(self, fit, skeleton) -> None:
        rec = self.rec
        J = np.asarray(fit.joints, float)
        ok = _finite_rows(J)
        rec.log("world/skeleton/estimate", rr.Points3D(J[ok], class_ids=ESTIMATE_CLASS, keypoint_ids=np.flatnonzero(ok), radii=0.025,
                                                          show_labels=False))
        # projected skeleton per view
        bone_colors = [LIMB_COLORS[BONE_DRAW_LIMB[b.name]] for b in BONES]
        pairs = np.array(BONE_JOINT_PAIRS, int)
        for cam in self.rig:
            uv = cam.project(J[pairs])  # (14, 2, 2)
            good = np.all(np.isfinite(uv.reshape(len(pairs), -1)), axis=1)
            rec.log(f"world/cameras/{cam.name}/skeleton",
                    rr.LineStrips2D(uv[good].astype(np.float32), colors=[c for c, g in zip(bone_colors, good) if g],
                                    labels=[b.name for b, g in zip(BONES, good) if g], radii=rr.Radius.ui_points(2.5),
                                    draw_order=35.0, show_labels=False))
        # per-stage statistics and the final cost
        for st in (fit.stages if self.detail.optimizer else ()):
            rec.log(f"optimizer/{st.name}", rr.DynamicArchetype("mvpose.StageStats", components={
                "iterations": np.array([st.search.n_iterations], np.int64),
                "evaluations": np.array([st.search.n_evals], np.int64),
                "converged": np.array([bool(st.search.converged)]),
                "final_cost": np.array([float(st.search.cost)], np.float64),
            }))
            if np.isfinite(st.search.cost):
                rec.log(f"optimizer/{st.name}/final_cost", rr.Scalars(float(st.search.cost)))
        # the self-check (mvpose.fit.types.FitQuality), when the fit carries one
        q = getattr(fit, "quality", None)
        if q is not None:
            for cam, v in q.iou.items():
                if np.isfinite(v):
                    rec.log(f"fit_quality/{cam}/iou", rr.Scalars(float(v)))
            if np.isfinite(q.mean):
                rec.log("fit_quality/mean", rr.Scalars(float(q.mean)))
            score = getattr(q, "score", float("nan"))
            if np.isfinite(score):
                rec.log("fit_quality/score", rr.Scalars(float(score)))
            for joint, v in (q.joint_parts().items() if hasattr(q, "joint_parts") else ()):
                if np.isfinite(v):
                    rec.log(f"fit_quality/parts/{joint}", rr.Scalars(float(v)))
            for name, v in q.cost_per_sample.items():
                if np.isfinite(v):
                    rec.log(f"fit_quality/{name}/cost_per_sample", rr.Scalars(float(v)))
    def _log_samples(self, fit) -> None:
        """The final iteration's bone samples, with lines to the nearest boundary points (Fig. 9)."""
        rec = self.rec
        by_cam: dict[str, list] = {}
        for st in fit.stages:
            for s in st.samples:
                by_cam.setdefault(s.camera, []).append(s)
        for cam, samples in by_cam.items():
            pts = [np.asarray(s.points, np.float32).reshape(-1, 2) for s in samples]
            n1 = [np.asarray(s.nearest1, np.float32).reshape(-1, 2) for s in samples]
            n2 = [np.asarray(s.nearest2, np.float32).reshape(-1, 2) for s in samples]
            P = np.concatenate(pts) if pts else np.zeros((0, 2), np.float32)
            A = np.concatenate(n1) if n1 else np.zeros((0, 2), np.float32)
            B = np.concatenate(n2) if n2 else np.zeros((0, 2), np.float32)
            seg1 = np.stack([P, A], axis=1)
            seg2 = np.stack([P, B], axis=1)
            k1 = np.all(np.isfinite(seg1.reshape(len(P), -1)), axis=1)
            k2 = np.all(np.isfinite(seg2.reshape(len(P), -1)), axis=1)
            strips = np.concatenate([seg1[k1], seg2[k2]])
            colors = np.array([SIDE1_COLOR] * int(k1.sum()) + [SIDE2_COLOR] * int(k2.sum()), np.uint8).reshape(-1, 3)
            rec.log(f"world/cameras/{cam}/search/samples",
                    rr.Points2D(P, colors=[(255, 255, 255)], radii=rr.Radius.ui_points(2.0), draw_order=45.0),
                    rr.LineStrips2D(strips, colors=colors, radii=rr.Radius.ui_points(0.75), draw_order=44.0))

    # -- the end -----------------------------------------------------------------------------
    def log_take_skeleton(self, kind: str, frames, joints, errors_mean_mm=None) -> None:
        """A skeleton of the whole take (``kind``, one of :data:`TAKE_SKELETONS`: the fused
        passes, the filtered joints; ``frames`` (T,) and ``joints`` (T, 15, 3)), logged once
        every frame is fitted, each frame at the time of its fit's results; ``errors_mean_mm``:
        frame -> mean error (mm) of those joints."""
        if not self.enabled:
            return
        cid = TAKE_SKELETONS[kind][0]
        rec = self.rec
        errors_mean_mm = errors_mean_mm or {}
        for f, J in zip(frames, joints):
            f = int(f)
            self._set_frame_time(f)
            rec.set_time("iteration", sequence=self._result_ticks.get(f, self._iteration))
            J = np.asarray(J, float)
            ok = _finite_rows(J)
            rec.log(f"world/skeleton/{kind}", rr.Points3D(J[ok], class_ids=cid, keypoint_ids=np.flatnonzero(ok),
                                                          radii=0.02, show_labels=False))
            e = errors_mean_mm.get(f)
            if e is not None and np.isfinite(e):
                rec.log(f"errors/{kind}/mean", rr.Scalars(float(e)))

    def log_summary(self, summary: Mapping, markdown_table: str = "") -> None:
        """Store the summary (static ``summary`` JSON and the description's table), with every
        wall-clock figure removed (:func:`deterministic_summary`)."""
        if not self.enabled:
            return
        clean = deterministic_summary(dict(summary))
        text = json.dumps(clean, indent=1, sort_keys=True, allow_nan=True, default=str)
        self.rec.log("summary", rr.TextDocument(text, media_type=rr.MediaType.TEXT), static=True)
        md = markdown_table.strip() if markdown_table else ""
        md = (md + "\n\n" if md else "") + _summary_markdown({k: v for k, v in clean.items() if k not in ("warnings",)})
        self.rec.log("description", rr.TextDocument(self._description(md), media_type=rr.MediaType.MARKDOWN), static=True)


def _bone_index(name: str) -> int:
    from .skeleton import BONE_INDEX

    return BONE_INDEX[name]


# ------------------------------------------------------------------------------------------
# Reading recordings back (for ``mvpose inspect`` and the snapshot tests)
# ------------------------------------------------------------------------------------------
class RecordingReadError(ValueError):
    """The file is not a readable Rerun recording."""


class ChunkData:
    """One chunk of a recording read back: entity path, static flag, timeline columns (numpy
    int64 per timeline), component columns (pyarrow, one list entry per row, keyed by
    ``Archetype:component``), the rows' ids (for ordering), ``nbytes``: the size of its Arrow
    data (what a viewer holds in memory for it), and ``stored_bytes``: about what it takes in
    the file (its Arrow IPC message LZ4-compressed, as ``.rrd`` files store chunks)."""

    __slots__ = ("entity", "static", "times", "columns", "row_ids", "nbytes", "stored_bytes")

    def __init__(self, entity: str, static: bool, times: dict, columns: dict, row_ids: list, nbytes: int = 0,
                 stored_bytes: int = 0):
        self.entity, self.static, self.times, self.columns, self.row_ids = entity, static, times, columns, row_ids
        self.nbytes, self.stored_bytes = nbytes, stored_bytes

    @property
    def num_rows(self) -> int:
        return len(self.row_ids)


def read_recording(path: str | os.PathLike, sizes: bool = False) -> tuple[dict, list[ChunkData]]:
    """All chunks of the first recording store of an ``.rrd``, plus store info
    (``application_id``, ``recording_id``, ``blueprints``: number of blueprint stores). With
    ``sizes``, each chunk's ``stored_bytes`` is measured too (it compresses every chunk).

    Raises :class:`RecordingReadError` (one line) when the file cannot be read as a recording.
    """
    from rerun.chunk import RrdReader

    p = Path(path)
    try:
        reader = RrdReader(p)
        recs = reader.recordings()
        if not recs:
            raise RecordingReadError("holds no recording")
        n_bp = len(reader.blueprints())
        chunks = reader.stream(store=recs[0]).to_chunks()
    except RecordingReadError:
        raise
    except Exception as e:  # the bindings raise ValueError / OSError / RuntimeError variants
        msg = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise RecordingReadError(f"not a readable Rerun recording ({msg})") from None
    out = []
    for ch in chunks:
        rb = ch.to_record_batch()
        tl = set(ch.timeline_names)
        times, cols, rows = {}, {}, []
        for i, f in enumerate(rb.schema):
            col = rb.column(i)
            if f.name == "rerun.controls.RowId":
                rows = [bytes(x) for x in col.to_pylist()]
            elif f.name in tl:
                times[f.name] = np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.int64)
            else:
                cols[f.name] = col
        if not rows:
            rows = list(range(rb.num_rows))
        out.append(ChunkData(ch.entity_path, bool(ch.is_static), times, cols, rows, int(rb.nbytes), _stored_bytes(rb) if sizes else 0))
    info = {"application_id": recs[0].application_id, "recording_id": recs[0].recording_id, "blueprints": n_bp}
    return info, out


def _stored_bytes(rb: pa.RecordBatch) -> int:
    """About the bytes a chunk takes in an ``.rrd`` file: its Arrow IPC stream, LZ4-compressed
    (the file's own framing and the rerun version's details aside: the sum over a recording's
    chunks comes within a few per cent of the file's size)."""
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, rb.schema) as w:
        w.write_batch(rb)
    return len(pa.compress(sink.getvalue(), codec="lz4_raw", asbytes=True))


def entity_rows(chunks: list[ChunkData], entity: str, column: str, timeline: str = "frame") -> list[tuple[int | None, Any]]:
    """(time on ``timeline`` or None for static, row value as Python) of one column of one
    entity, in logging order."""
    ent = "/" + entity.lstrip("/")
    rows = []
    for ch in chunks:
        if ch.entity != ent or column not in ch.columns:
            continue
        vals = ch.columns[column].to_pylist()
        t = ch.times.get(timeline)
        for k, v in enumerate(vals):
            if v is None:
                continue
            rows.append((ch.row_ids[k], None if t is None else int(t[k]), v))
    rows.sort(key=lambda r: r[0])
    return [(t, v) for _, t, v in rows]


def _flat_numpy(value) -> np.ndarray:
    """Flatten a pyarrow (nested list / fixed-size list) scalar or array to a 1-D numpy array."""
    arr = value.values if isinstance(value, pa.Scalar) else value
    if arr is None:
        return np.zeros(0)
    while pa.types.is_list(arr.type) or pa.types.is_large_list(arr.type) or pa.types.is_fixed_size_list(arr.type):
        arr = arr.flatten()
    return arr.to_numpy(zero_copy_only=False)


def entity_arrays(chunks: list[ChunkData], entity: str, column: str, timeline: str = "frame") -> list[tuple[int | None, np.ndarray]]:
    """Like :func:`entity_rows` but each row's value flattened to a 1-D numpy array (fast for
    images and point clouds; reshape to (-1, 2) / (-1, 3) / (h, w) as the archetype says)."""
    ent = "/" + entity.lstrip("/")
    rows = []
    for ch in chunks:
        if ch.entity != ent or column not in ch.columns:
            continue
        col = ch.columns[column]
        t = ch.times.get(timeline)
        for k in range(len(col)):
            if not col[k].is_valid:
                continue
            rows.append((ch.row_ids[k], None if t is None else int(t[k]), _flat_numpy(col[k])))
    rows.sort(key=lambda r: r[0])
    return [(t, v) for _, t, v in rows]
