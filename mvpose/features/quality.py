"""Feature quality against ground truth (synthetic data), for the run summary.

Counts are returned where figures are pooled over views and frames.
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage

from ..parts import LIMB_ID, PART_LIMB, PARTS, PART_ID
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
            _, (iy, ix) = ndimage.distance_transform_edt(sub == 0, return_indices=True)
            lab[bad] = sub[iy[y[bad] - y0, x[bad] - x0], ix[y[bad] - y0, x[bad] - x0]]
    return _PART_TO_LIMB[lab]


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
    left = np.isin(parts, [PART_ID["left_thigh"], PART_ID["left_shin"], PART_ID["left_foot"]])
    right = np.isin(parts, [PART_ID["right_thigh"], PART_ID["right_shin"], PART_ID["right_foot"]])
    if not left.any() or not right.any():
        return bool(left.any() or right.any())  # one leg entirely hidden behind the other
    ys, xs = np.nonzero(left | right)
    # the thighs always meet below the pelvis: look below the top third of the legs only
    y_top = int(ys.min() + 0.33 * (ys.max() - ys.min()))
    sl = (slice(y_top, ys.max() + 3), slice(max(0, xs.min() - 2), xs.max() + 3))
    L, R = left[sl], right[sl]
    k = np.ones((2 * gap_px + 1, 2 * gap_px + 1), bool)
    if np.any(ndimage.binary_dilation(L, k) & R):
        return True
    for M in (L, R):
        _, n = ndimage.label(M)
        if n > 1:
            sizes = ndimage.sum(M, ndimage.label(M)[0], range(1, n + 1))
            if np.sort(sizes)[-2] > 0.05 * sizes.sum():
                return True
    return False
