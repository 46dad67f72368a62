"""Feature quality against ground truth (synthetic data), for the run summary.

Counts are returned where figures are pooled over views and frames.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..errors import InputError
from ..parts import LIMB_ID, PART_LIMB, PARTS, PART_ID
from ..skeleton import JOINTS
from .types import ContourLabels, Skin

#: limb id of every part id (index = part id)
_PART_TO_LIMB = np.zeros(256, np.uint8)
for _pid, _name in PARTS.items():
    _PART_TO_LIMB[_pid] = LIMB_ID[PART_LIMB[_name]]


def silhouette_iou(mask: np.ndarray, gt: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1.0 when both are empty)."""
    m, g = np.asarray(mask, bool), np.asarray(gt, bool)
    union = np.count_nonzero(m | g)
    return 1.0 if union == 0 else np.count_nonzero(m & g) / union


def skin_precision_recall(mask: np.ndarray, gt_skin: np.ndarray) -> dict[str, int | float]:
    """Counts ``tp``, ``fp``, ``fn`` (pool them over views and frames) and the per-image
    ``precision`` and ``recall`` (NaN when undefined)."""
    m, g = np.asarray(mask, bool), np.asarray(gt_skin, bool)
    tp = int(np.count_nonzero(m & g))
    fp = int(np.count_nonzero(m & ~g))
    fn = int(np.count_nonzero(~m & g))
    return {"tp": tp, "fp": fp, "fn": fn,
            "precision": tp / (tp + fp) if tp + fp else float("nan"),
            "recall": tp / (tp + fn) if tp + fn else float("nan")}


def pooled_precision_recall(counts) -> tuple[float, float]:
    """Precision and recall of a list of :func:`skin_precision_recall` results."""
    tp = sum(c["tp"] for c in counts)
    fp = sum(c["fp"] for c in counts)
    fn = sum(c["fn"] for c in counts)
    return (tp / (tp + fp) if tp + fp else float("nan"), tp / (tp + fn) if tp + fn else float("nan"))


def ellipse_endpoint_errors(skin: Skin, gt_joints_2d: dict) -> dict[str, float]:
    """Pixel distance from each interpreted skin joint (head, neck, left/right hand and elbow;
    image-side names hand_a/hand_b are matched to the nearer ground-truth hand) to the projected
    ground-truth joint of that name. ``median`` of them is included (NaN when none)."""
    gt = {k: np.asarray(v, float) for k, v in gt_joints_2d.items()}
    out: dict[str, float] = {}
    for k, p in skin.joints.items():
        p = np.asarray(p, float)
        if k in gt:
            out[k] = float(np.linalg.norm(p - gt[k]))
        elif k.startswith(("hand_", "elbow_")):
            kind = k.split("_")[0]
            ds = [float(np.linalg.norm(p - gt[f"{s}_{kind}"])) for s in ("left", "right") if f"{s}_{kind}" in gt]
            if ds:
                out[k] = min(ds)
    vals = [v for v in out.values() if np.isfinite(v)]
    out["median"] = float(np.median(vals)) if vals else float("nan")
    return out


def contour_gt_labels(points: np.ndarray, gt_parts: np.ndarray) -> np.ndarray:
    """Ground-truth limb id of each contour pixel: the limb of the GT part at that pixel, or of
    the nearest GT foreground pixel when the pixel is GT background."""
    P = np.asarray(points, int).reshape(-1, 2)
    parts = np.asarray(gt_parts)
    H, W = parts.shape
    x = np.clip(P[:, 0], 0, W - 1)
    y = np.clip(P[:, 1], 0, H - 1)
    lab = parts[y, x].astype(np.int64)
    bad = lab == 0
    if bad.any() and np.any(parts):
        x0, x1 = max(0, x.min() - 40), min(W, x.max() + 41)
        y0, y1 = max(0, y.min() - 40), min(H, y.max() + 41)
        sub = parts[y0:y1, x0:x1]
        if np.any(sub):
            by, bx = y[bad] - y0, x[bad] - x0
            near = _nearest_parts(sub, by, bx)
            if near is None:  # a pixel with no part near it: the whole crop's feature transform
                from scipy import ndimage  # (rare: imported only here)

                _, (iy, ix) = ndimage.distance_transform_edt(sub == 0, return_indices=True)
                near = sub[iy[by, bx], ix[by, bx]]
            lab[bad] = near
    return _PART_TO_LIMB[lab]


def _disk_offsets(radius: int) -> tuple[np.ndarray, np.ndarray]:
    """(dy, dx) of the pixel offsets within ``radius``, nearest first, ties by dx then dy."""
    dy, dx = np.mgrid[-radius:radius + 1, -radius:radius + 1]
    d2 = dy * dy + dx * dx
    keep = d2 <= radius * radius
    dy, dx, d2 = dy[keep], dx[keep], d2[keep]
    order = np.lexsort((dy, dx, d2))
    return dy[order], dx[order]


#: the search disk of :func:`_nearest_parts` (pixels): contour pixels off the ground-truth
#: silhouette are mostly 1-2 px from it
_NEAR = _disk_offsets(8)


def _nearest_parts(parts: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> np.ndarray | None:
    """The value of the nearest non-zero pixel of ``parts`` to each pixel (ys, xs), as
    ``ndimage.distance_transform_edt(parts == 0, return_indices=True)`` picks it (among pixels
    at the same distance, the one of the smallest column, then row), found among the pixels
    within 8 px (the whole disk: the distance is exact); None when a pixel has none that near."""
    dy, dx = _NEAR
    H, W = parts.shape
    py, px = ys[:, None] + dy[None], xs[:, None] + dx[None]
    inside = (py >= 0) & (py < H) & (px >= 0) & (px < W)
    v = np.where(inside, parts[np.clip(py, 0, H - 1), np.clip(px, 0, W - 1)], 0)
    hit = v != 0
    if not hit.any(axis=1).all():
        return None
    return v[np.arange(len(ys)), np.argmax(hit, axis=1)]  # the first offset with a part


def contour_label_accuracy(contour: ContourLabels, gt_parts: np.ndarray) -> dict[str, float | int]:
    """Share of contour pixels whose label equals the ground-truth limb. Returns ``accuracy``,
    ``correct`` and ``total`` (pool the counts) and per-limb accuracy ``acc_<limb>``."""
    P = np.asarray(contour.points)
    if P.size == 0:
        return {"accuracy": float("nan"), "correct": 0, "total": 0}
    gt = contour_gt_labels(P, gt_parts)
    ok = contour.labels == gt
    out: dict[str, float | int] = {"accuracy": float(ok.mean()), "correct": int(ok.sum()), "total": int(ok.size)}
    for lid in np.unique(gt):
        sel = gt == lid
        name = [k for k, v in LIMB_ID.items() if v == lid][0]
        out[f"acc_{name}"] = float(ok[sel].mean())
    return out


#: whether a part id (index) is of the left / the right leg
_LEFT_LEG = np.zeros(256, bool)
_LEFT_LEG[[PART_ID["left_thigh"], PART_ID["left_shin"], PART_ID["left_foot"]]] = True
_RIGHT_LEG = np.zeros(256, bool)
_RIGHT_LEG[[PART_ID["right_thigh"], PART_ID["right_shin"], PART_ID["right_foot"]]] = True


def legs_overlap(gt_parts: np.ndarray, gap_px: int = 1) -> bool:
    """True when the left and right leg regions of a GT part map touch (within ``gap_px``, below
    the top third of the legs, where the thighs always meet) or occlude each other (a leg split
    in several pieces by the other leg, or hidden)."""
    parts = np.asarray(gt_parts)
    # the same test on the parts' bounding box (plus a margin wider than every window below:
    # outside it the map is empty, as beyond the image border), not on the whole image
    rows, cols = np.flatnonzero(parts.any(axis=1)), np.flatnonzero(parts.any(axis=0))
    if rows.size:
        m = 2 * gap_px + 4
        parts = parts[max(0, rows[0] - m):rows[-1] + 1 + m, max(0, cols[0] - m):cols[-1] + 1 + m]
    if parts.dtype == np.uint8:  # (a table lookup; np.isin took a third of this test)
        left, right = _LEFT_LEG[parts], _RIGHT_LEG[parts]
    else:
        left, right = np.isin(parts, np.flatnonzero(_LEFT_LEG)), np.isin(parts, np.flatnonzero(_RIGHT_LEG))
    if not left.any() or not right.any():
        return bool(left.any() or right.any())  # one leg entirely hidden behind the other
    ys, xs = np.nonzero(left | right)
    # the thighs always meet below the pelvis: look below the top third of the legs only
    y_top = int(ys.min() + 0.33 * (ys.max() - ys.min()))
    sl = (slice(y_top, ys.max() + 3), slice(max(0, xs.min() - 2), xs.max() + 3))
    L, R = left[sl], right[sl]
    # (OpenCV's dilation and 4-connected components: scipy.ndimage's binary_dilation and label
    # give the same, tests/test_features.py; the feature process need not import scipy.ndimage)
    k = np.ones((2 * gap_px + 1, 2 * gap_px + 1), np.uint8)
    if np.any(cv2.dilate(L.astype(np.uint8), k).astype(bool) & R):
        return True
    for M in (L, R):
        n, _, stats, _ = cv2.connectedComponentsWithStats(M.astype(np.uint8), connectivity=4)
        sizes = stats[1:, cv2.CC_STAT_AREA]
        if n > 2 and np.sort(sizes)[-2] > 0.05 * sizes.sum():
            return True
    return False


# ------------------------------------------------------------------------------------------
# Pooled over a run
# ------------------------------------------------------------------------------------------
def prior_free_quality(vf, gt: dict[str, np.ndarray]) -> dict:
    """The quality figures of one view's prior-free features against its ground-truth maps
    (``silhouettes``, ``skin``, ``parts``): see :class:`FeatureQuality`."""
    out: dict = {}
    for kind, m in gt.items():
        if m is not None and np.shape(m) != vf.silhouette.mask.shape:
            raise InputError(f"ground truth: the {kind} map of {vf.camera} is {np.shape(m)[1::-1]} pixels, "
                             f"the image {vf.silhouette.mask.shape[::-1]}")
    sil, skin = gt.get("silhouettes"), gt.get("skin")
    # the counts on the box of every mask involved (outside it they are all empty)
    box = _union_box([m for m in (vf.silhouette.mask, vf.skin.mask, sil, skin) if m is not None])
    if sil is not None:
        out["iou"] = silhouette_iou(vf.silhouette.mask[box], sil[box] > 0)
    if skin is not None:
        c = skin_precision_recall(vf.skin.mask[box], skin[box] > 0)
        out["skin"] = {k: c[k] for k in ("tp", "fp", "fn")}
    parts = gt.get("parts")
    if parts is not None:
        pts = np.asarray(vf.contour.points)
        out["contour_points"] = pts
        out["contour_gt"] = contour_gt_labels(pts, parts) if pts.size else np.zeros(0, np.uint8)
        out["legs_overlap"] = bool(legs_overlap(parts))
    return out


def _union_box(masks) -> tuple[slice, slice]:
    """The bounding box (slices) of the non-zero pixels of same-shaped 2D masks."""
    rows = np.zeros(masks[0].shape[0], bool)
    cols = np.zeros(masks[0].shape[1], bool)
    for m in masks:
        rows |= m.any(axis=1)
        cols |= m.any(axis=0)
    r, c = np.flatnonzero(rows), np.flatnonzero(cols)
    if r.size == 0:
        return slice(0, 0), slice(0, 0)
    return slice(r[0], r[-1] + 1), slice(c[0], c[-1] + 1)


class FeatureQuality:
    """Pools feature-quality figures over views and frames: a consumer of the run's frame
    results (:meth:`add`), read by the summary (:meth:`figures`).

    Split in two so that the heavy part runs where the features are extracted (the feature
    process): :func:`prior_free_quality` measures what the prior-dependent relabelling does not
    change (silhouette IoU, skin precision / recall, the ground-truth limb of every contour
    pixel); :meth:`add_view` then scores the relabelled view (skin ellipse end points, contour labels).
    """

    def __init__(self, rig=None):
        self.rig = rig
        self.iou: list[float] = []
        self.skin_tp = self.skin_fp = self.skin_fn = 0
        self.endpoint_px: list[float] = []
        self.contour_ok = self.contour_n = 0
        self.overlap_ok = self.overlap_n = 0

    def add(self, result) -> None:
        """Score one frame result (a :class:`mvpose.pipeline.FrameResult`) whose frame had
        ground-truth maps."""
        pre, feats, gt = result.pre_quality, result.features, result.gt_joints
        if not pre or not feats or result.error is not None:
            return
        for cam in self.rig:
            if cam.name in pre and cam.name in feats:
                uv = cam.project(gt) if gt is not None else None
                self.add_view(pre[cam.name], feats[cam.name],
                              {n: uv[i] for i, n in enumerate(JOINTS)} if uv is not None else None)

    def add_view(self, pre: dict, vf, gt_joints_2d: dict[str, np.ndarray] | None):
        if "iou" in pre:
            self.iou.append(pre["iou"])
        if "skin" in pre:
            c = pre["skin"]
            self.skin_tp += c["tp"]
            self.skin_fp += c["fp"]
            self.skin_fn += c["fn"]
        if gt_joints_2d is not None:
            e = ellipse_endpoint_errors(vf.skin, gt_joints_2d)
            self.endpoint_px.extend(v for k, v in e.items() if k != "median" and np.isfinite(v))
        gt = pre.get("contour_gt")
        # relabelling keeps the contour pixels (it renames them): the labels line up with them
        if gt is not None and np.array_equal(np.asarray(vf.contour.points), pre["contour_points"]):
            ok = int(np.count_nonzero(np.asarray(vf.contour.labels) == gt))
            n = int(gt.size)
            self.contour_ok += ok
            self.contour_n += n
            if pre["legs_overlap"]:
                self.overlap_ok += ok
                self.overlap_n += n

    def figures(self) -> dict:
        def r(x, nd=4):
            return None if x is None else round(float(x), nd)

        prec = self.skin_tp / (self.skin_tp + self.skin_fp) if (self.skin_tp + self.skin_fp) else None
        rec = self.skin_tp / (self.skin_tp + self.skin_fn) if (self.skin_tp + self.skin_fn) else None
        return {
            "silhouette_iou": r(np.mean(self.iou)) if self.iou else None,
            "skin_precision": r(prec),
            "skin_recall": r(rec),
            "ellipse_endpoint_px": r(np.median(self.endpoint_px), 2) if self.endpoint_px else None,
            "contour_label_accuracy": r(self.contour_ok / self.contour_n) if self.contour_n else None,
            "contour_label_accuracy_overlap": r(self.overlap_ok / self.overlap_n) if self.overlap_n else None,
        }
