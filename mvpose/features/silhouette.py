"""Silhouette by background subtraction / chroma keying, and its keypoints (paper Fig. 2).

Background model:

* with a background plate: per pixel, the brightness distortion ``a = (I.B)/(B.B)`` and the
  relative chromaticity distortion ``cd = |I - a B| / |B|`` (Horprasert et al. 1999). A pixel is
  foreground when its chroma differs from the plate (``cd > plate_chroma``) or when it is far
  darker / brighter than the plate (``a`` outside ``[plate_dark, plate_bright]``); shadows and
  vignetting only scale the brightness and stay background.
* without a plate: a Gaussian in normalised (r, g) chromaticity learnt robustly (trimmed
  re-estimation) from a border strip of the image; a pixel is foreground when its Mahalanobis
  distance exceeds ``chroma_sigma`` or when it is darker than ``dark_fraction`` of the median
  border brightness (chroma is meaningless for very dark pixels: hair, dark clothes). A soft
  shadow only darkens, so it keeps the background chroma.

Clean-up at the working resolution: opening, closing, filling holes smaller than
``max_hole_fraction`` of the silhouette, keeping the largest component plus components of at
least ``reattach_min_fraction`` of it within ``reattach_gap`` (fraction of the silhouette
height) of it (re-attaching a body part split off by a break in the mask).
"""
from __future__ import annotations

import collections

import cv2
import numpy as np

from .types import Silhouette

_EMPTY_CONTOUR = np.zeros((0, 2), np.int32)


def empty(shape: tuple[int, int]) -> Silhouette:
    """A silhouette with nothing in it."""
    return Silhouette(mask=np.zeros(shape, bool), keypoints={}, contour=_EMPTY_CONTOUR.copy(), area=0)


def _resize(img: np.ndarray, size_wh: tuple[int, int], interp=cv2.INTER_AREA) -> np.ndarray:
    if (img.shape[1], img.shape[0]) == size_wh:
        return img
    return cv2.resize(img, size_wh, interpolation=interp)


_PLATES: "collections.OrderedDict" = collections.OrderedDict()  # the working-resolution plate terms, per plate


def _plate_terms(plate: np.ndarray, wh: tuple[int, int] | None = None):
    """(B, |B|^2) of a background plate (resized to ``wh``), cached: a plate is the same for
    every frame of a camera, so its float terms are computed once per run, not per frame."""
    key = (id(plate), wh)
    hit = _PLATES.get(key)
    if hit is not None and hit[0] is plate:
        _PLATES.move_to_end(key)
        return hit[1], hit[2]
    p = _resize(plate, wh) if wh is not None else plate
    B = p.astype(np.float32) + 1.0
    bb = cv2.transform(B * B, np.ones((1, 3), np.float32))
    _PLATES[key] = (plate, B, bb)
    while len(_PLATES) > 16:
        _PLATES.popitem(last=False)
    return B, bb


def foreground_plate(img: np.ndarray, plate: np.ndarray, *, plate_chroma: float = 0.12, plate_dark: float = 0.45,
                     plate_bright: float = 1.35, terms=None) -> np.ndarray:
    """Raw foreground (bool) against a background plate (both RGB, same size); ``terms``: the
    plate's cached (B, |B|^2) from :func:`_plate_terms`."""
    I = img.astype(np.float32)
    one = np.ones((1, 3), np.float32)
    if terms is not None:
        B, bb = terms
    else:
        B = plate.astype(np.float32) + 1.0
        bb = cv2.transform(B * B, one)
    # a = I.B / |B|^2 (brightness ratio), cd = |I - a B| / |B| (chroma distance); computed in
    # one reused buffer (the temporaries of the plain expressions doubled the time); a B with a
    # copied to three channels first (numpy's broadcast of a[..., None] took four times longer)
    t = I * B
    a = cv2.transform(t, one)
    a /= bb
    np.multiply(cv2.merge((a, a, a)), B, out=t)
    np.subtract(I, t, out=t)
    np.multiply(t, t, out=t)
    cd = cv2.transform(t, one)
    cd /= bb
    np.sqrt(cd, out=cd)
    return (cd > plate_chroma) | (a < plate_dark) | (a > plate_bright)


def border_model(img: np.ndarray, border: float = 0.04, iters: int = 3, trim_sigma: float = 3.0, min_chroma_std: float = 0.004):
    """Robust Gaussian (mean (2,), inverse covariance (2,2)) of normalised rg on the image border,
    and the median border brightness."""
    h, w = img.shape[:2]
    b = max(2, int(round(border * min(h, w))))
    strips = [img[:b].reshape(-1, 3), img[-b:].reshape(-1, 3), img[b:-b, :b].reshape(-1, 3), img[b:-b, -b:].reshape(-1, 3)]
    px = np.concatenate(strips)
    px = px[:: max(1, len(px) // 20000)].astype(np.float32)
    s = px.sum(1) + 1.0
    rg = px[:, :2] / s[:, None]
    keep = np.ones(len(rg), bool)
    mean = np.median(rg, 0)
    cov = np.cov(rg.T) + np.eye(2) * 1e-6
    for _ in range(iters):
        icov = np.linalg.inv(cov)
        d = rg - mean
        m2 = np.einsum("ni,ij,nj->n", d, icov, d)
        keep = m2 < trim_sigma**2
        if keep.sum() < 10:
            break
        mean = rg[keep].mean(0)
        cov = np.cov(rg[keep].T) + np.eye(2) * 1e-6
    # a floor on the chroma spread: a perfectly flat synthetic background would otherwise make
    # every sensor-noise speck foreground
    ev, V = np.linalg.eigh(cov)
    ev = np.maximum(ev, min_chroma_std**2)
    return mean, V @ np.diag(1.0 / ev) @ V.T, float(np.median(s[keep]))


def foreground_border(img: np.ndarray, *, chroma_sigma: float = 5.0, dark_fraction: float = 0.22, border: float = 0.04,
                      min_chroma_std: float = 0.004) -> np.ndarray:
    """Raw foreground (bool) from a chroma model of the image border."""
    mean, icov, bright = border_model(img, border, min_chroma_std=min_chroma_std)
    return _mahalanobis_fg(img, mean, icov, bright, chroma_sigma, dark_fraction)


def _mahalanobis_fg(img, mean, icov, bright, chroma_sigma, dark_fraction) -> np.ndarray:
    # whitening of (r - mr, g - mg) written as a linear map of RGB divided by the sum s:
    # (u, v) = W A [R, G, B] / s, Mahalanobis distance = |(u, v)| / s
    Lc = np.linalg.cholesky(icov).T
    A = np.array([[1 - mean[0], -mean[0], -mean[0]], [-mean[1], 1 - mean[1], -mean[1]]])
    M = np.vstack([Lc @ A, np.ones((1, 3))]).astype(np.float32)
    t = cv2.transform(img.astype(np.float32), M)
    u, v, s = cv2.split(t)
    q = cv2.magnitude(u, v)
    return (q > chroma_sigma * (s + 1.0)) | (s < dark_fraction * bright)


def clean(fg: np.ndarray, *, open_px: int = 3, close_px: int = 3, max_hole_fraction: float = 0.004,
          reattach_gap: float = 0.04, reattach_min_fraction: float = 0.002) -> np.ndarray:
    """Morphological clean-up of a raw foreground mask (uint8 0/1 in, uint8 0/1 out)."""
    m = np.asarray(fg, bool).astype(np.uint8)
    if open_px > 1:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (open_px, open_px)))
    if close_px > 1:
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (close_px, close_px)))
    # the labels alone first: OpenCV's statistics cost several times the labelling, and one
    # component (the usual case) needs none (it is the mask itself: nothing to choose or re-attach)
    n, lab = cv2.connectedComponents(m, connectivity=8)
    if n <= 1:
        return np.zeros_like(m)
    if n > 2:
        n, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        areas = stats[1:, cv2.CC_STAT_AREA]
        big = 1 + int(np.argmax(areas))
        keep = np.zeros(n, bool)
        keep[big] = True
        main_h = stats[big, cv2.CC_STAT_HEIGHT]
        cand = [i for i in range(1, n) if i != big and stats[i, cv2.CC_STAT_AREA] >= reattach_min_fraction * areas.max()]
        if cand and reattach_gap > 0:
            r = max(1, int(round(reattach_gap * main_h)))
            x, y, w, h = stats[big, :4]
            y0, y1, x0, x1 = max(0, y - r), min(m.shape[0], y + h + r), max(0, x - r), min(m.shape[1], x + w + r)
            near = cv2.dilate((lab[y0:y1, x0:x1] == big).astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
            touched = np.unique(lab[y0:y1, x0:x1][near.astype(bool)])
            for i in cand:
                if i in touched:
                    keep[i] = True
        kept = np.flatnonzero(keep)
        # one component kept: a comparison, several times cheaper than the table lookup
        m = (lab == kept[0]).astype(np.uint8) if len(kept) == 1 else keep.astype(np.uint8)[lab]
    # fill small holes (background components not touching the border), looked for in the
    # mask's box plus a 1-pixel ring: the ring belongs to the outside background, so a region
    # touching the box's edge is open to the image border, as in the whole image
    H, W = m.shape
    bx, by, bw, bh = cv2.boundingRect(m)
    y0, y1 = max(by - 1, 0), min(by + bh + 1, H)
    x0, x1 = max(bx - 1, 0), min(bx + bw + 1, W)
    sub = m[y0:y1, x0:x1]  # a view: filling it fills m
    inv = (1 - sub).astype(np.uint8)
    n2, lab2 = cv2.connectedComponents(inv, connectivity=4)
    if n2 > 2:
        area = cv2.countNonZero(m)
        # a hole: a component with no pixel on the box's edge (label 0 is the person)
        inner = np.bincount(lab2.ravel(), minlength=n2) <= max_hole_fraction * area
        inner[_edge_labels(lab2)] = False
        inner[0] = False
        sub[inner[lab2]] = 1
    return m


def _edge_labels(lab: np.ndarray) -> np.ndarray:
    """The labels present on the outer rows and columns of a label image."""
    return np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))


def extract(image: np.ndarray, background: np.ndarray | None = None, *, working_scale: float = 0.5,
            plate_chroma: float = 0.12, plate_dark: float = 0.45, plate_bright: float = 1.35,
            chroma_sigma: float = 5.0, dark_fraction: float = 0.22, border: float = 0.04,
            open_px: int = 3, close_px: int = 3, max_hole_fraction: float = 0.004,
            reattach_gap: float = 0.04, reattach_min_fraction: float = 0.002, min_area_fraction: float = 0.0005,
            foot_band: float = 0.10, knee_height: float = 0.27, knee_band: float = 0.04, refine: bool = True) -> Silhouette:
    """The silhouette of one RGB uint8 image (H, W, 3) and its keypoints.

    ``background``: optional RGB plate of the empty studio (same size). ``working_scale``:
    resolution of the masks and morphology (``*_px`` sizes are working-resolution pixels).
    ``min_area_fraction``: a silhouette smaller than this fraction of the image is reported
    empty (area 0, no keypoints). ``foot_band``: height of the foot rectangles as a fraction of
    the silhouette height; ``knee_height`` / ``knee_band``: the knee rectangle's centre above
    the bottom and half height, same unit. ``refine``: redo the pixel test at full resolution
    in a band around the coarse boundary (exact edges at the cost of a few ms).
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"expected an RGB image (H, W, 3), got shape {img.shape}")
    Hf, Wf = img.shape[:2]
    s = float(working_scale)
    wh = (max(1, int(round(Wf * s))), max(1, int(round(Hf * s))))
    small = _resize(img, wh)
    if background is not None:
        bg = np.asarray(background)
        if bg.shape != img.shape:
            raise ValueError(f"background plate shape {bg.shape} differs from the image's {img.shape}")
        fg = foreground_plate(small, None, plate_chroma=plate_chroma, plate_dark=plate_dark, plate_bright=plate_bright,
                              terms=_plate_terms(bg, wh))
    else:
        fg = foreground_border(small, chroma_sigma=chroma_sigma, dark_fraction=dark_fraction, border=border)
    m = clean(fg, open_px=open_px, close_px=close_px, max_hole_fraction=max_hole_fraction,
              reattach_gap=reattach_gap, reattach_min_fraction=reattach_min_fraction)
    full = None
    if refine and s != 1.0 and m.any():
        full = _refine_full(img, background, m, plate_chroma=plate_chroma, plate_dark=plate_dark, plate_bright=plate_bright,
                            chroma_sigma=chroma_sigma, dark_fraction=dark_fraction, border=border, small=small)
    return from_mask_small(m, (Hf, Wf), min_area_fraction=min_area_fraction, foot_band=foot_band,
                           knee_height=knee_height, knee_band=knee_band, full=full)


def median_u8(stack: np.ndarray) -> np.ndarray:
    """``np.median(stack, axis=0).astype(np.uint8)`` of a (K, ...) uint8 stack, the same values,
    by selection: each pixel's smallest ``K // 2 + 1`` values are kept in order while the frames
    are inserted one by one (two whole-array minimum / maximum operations per comparison),
    instead of numpy's partition along the first axis."""
    stack = np.asarray(stack)
    if stack.dtype != np.uint8 or len(stack) == 0:
        raise ValueError(f"expected a non-empty uint8 stack, got {stack.dtype} of {len(stack)}")
    n = len(stack)
    k = n // 2 + 1
    kept: list[np.ndarray] = []  # ascending, per pixel
    tmp = np.empty_like(stack[0])
    for f in stack:
        x = f.copy()
        for i in range(len(kept)):  # x goes in at its place; the largest drops out as x
            np.minimum(kept[i], x, out=tmp)
            np.maximum(kept[i], x, out=x)
            kept[i], tmp = tmp, kept[i]
        if len(kept) < k:
            kept.append(x)
    if n % 2:
        return kept[k - 1]
    # an even count: numpy's mean of the two middle values, truncated by astype(np.uint8)
    return ((kept[k - 2].astype(np.uint16) + kept[k - 1]) // 2).astype(np.uint8)


def temporal_median_plate(frames, *, tolerance: float = 0.12, min_support: float = 0.7):
    """A background plate from the footage itself: the per-pixel temporal median of ``frames``
    (a sequence of same-sized RGB uint8 images sampled over the sequence).

    Returns ``(plate, lingering)``: ``lingering`` (H, W) bool marks pixels where fewer than
    ``min_support`` of the frames agree with the median (chroma distortion below ``tolerance``,
    as the plate test measures it): something stood there a good part of the time, so the
    plate may hold it (a person who stays put is part of such a plate).
    """
    stack = np.stack([np.asarray(f) for f in frames])
    plate = median_u8(stack)
    H, W = plate.shape[:2]
    wh = (max(1, W // 2), max(1, H // 2))  # the agreement at half size (it only names regions)
    small = _resize(plate, wh)
    B = small.astype(np.float32) + 1.0
    bb = cv2.transform(B * B, np.ones((1, 3), np.float32))
    agree = np.zeros((wh[1], wh[0]), np.float32)
    for f in stack:
        agree += ~foreground_plate(_resize(f, wh), small, plate_chroma=tolerance, terms=(B, bb))
    agree /= len(stack)
    lingering = cv2.resize((agree < min_support).astype(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST).astype(bool)
    return plate, lingering


def region_words(mask: np.ndarray, min_fraction: float = 0.002) -> str | None:
    """The bounding box of a mask's largest blob (after an opening that drops noise specks) in
    words, as percentages of the image; None when the blob is smaller than ``min_fraction``."""
    m = np.asarray(mask, np.uint8)
    H, W = m.shape
    k = max(1, int(round(min(H, W) / 270)))  # ~ 4 px at 1080: sensor and compression noise is finer
    m = cv2.morphologyEx(m, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1)))
    n, lab, st, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    if n <= 1:
        return None
    i = 1 + int(np.argmax(st[1:, cv2.CC_STAT_AREA]))
    if st[i, cv2.CC_STAT_AREA] < min_fraction * m.size:
        return None
    x, y, w, h = st[i, :4]
    return (f"x {100 * x / W:.0f}-{100 * (x + w) / W:.0f} %, y {100 * y / H:.0f}-{100 * (y + h) / H:.0f} % of the image")


def from_given_mask(mask: np.ndarray, *, working_scale: float = 0.5, open_px: int = 3, close_px: int = 3,
                    max_hole_fraction: float = 0.004, reattach_gap: float = 0.04, reattach_min_fraction: float = 0.002,
                    min_area_fraction: float = 0.0005, foot_band: float = 0.10, knee_height: float = 0.27,
                    knee_band: float = 0.04) -> Silhouette:
    """The silhouette of a given person mask (any non-zero pixel is the person), through the same
    clean-up, keypoints and contour as :func:`extract`: the mask takes the place of the raw
    foreground test. Edges stay the mask's own at full resolution (within the coarse clean-up's
    band; the coarse mask's interior, holes filled, is kept)."""
    full_raw = np.asarray(mask) > 0
    if full_raw.ndim != 2:
        raise ValueError(f"expected a 2D mask, got shape {np.shape(mask)}")
    Hf, Wf = full_raw.shape
    s = float(working_scale)
    wh = (max(1, int(round(Wf * s))), max(1, int(round(Hf * s))))
    small = _resize(full_raw.astype(np.uint8) * 255, wh) > 127
    m = clean(small, open_px=open_px, close_px=close_px, max_hole_fraction=max_hole_fraction,
              reattach_gap=reattach_gap, reattach_min_fraction=reattach_min_fraction)
    full = None
    if s != 1.0 and m.any():
        up = cv2.resize(m * 255, (Wf, Hf), interpolation=cv2.INTER_LINEAR) > 127
        r = int(np.ceil(3 * Wf / wh[0]))
        ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        # the band within the box of the coarse mask plus 2 r (beyond it both the dilation and
        # the erosion are empty, so this is the whole image's result, at a fraction of the cost)
        hs, ws = m.shape
        ys, xs = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
        y0, y1 = max(0, int(ys.min() * Hf / hs) - 2 * r), min(Hf, int((ys.max() + 1) * Hf / hs) + 2 * r)
        x0, x1 = max(0, int(xs.min() * Wf / ws) - 2 * r), min(Wf, int((xs.max() + 1) * Wf / ws) + 2 * r)
        u8 = np.ascontiguousarray(up[y0:y1, x0:x1], dtype=np.uint8)
        full = np.zeros((Hf, Wf), bool)
        full[y0:y1, x0:x1] = (full_raw[y0:y1, x0:x1] & cv2.dilate(u8, ker).astype(bool)) | cv2.erode(u8, ker).astype(bool)
    return from_mask_small(m, (Hf, Wf), min_area_fraction=min_area_fraction, foot_band=foot_band,
                           knee_height=knee_height, knee_band=knee_band, full=full)


def _refine_full(img, background, m, *, small, **kw) -> np.ndarray:
    """Full-resolution mask: the raw foreground test at full resolution inside the bounding box
    of the cleaned working-resolution mask, kept within a band around the coarse boundary; the
    coarse mask's interior (holes filled, re-attached parts) is kept as is."""
    Hf, Wf = img.shape[:2]
    hs, ws = m.shape
    up = cv2.resize(m * 255, (Wf, Hf), interpolation=cv2.INTER_LINEAR) > 127
    ys, xs = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))  # the box's rows and columns
    r = int(np.ceil(3 * Wf / ws))
    y0, y1 = max(0, int(ys.min() * Hf / hs) - 2 * r), min(Hf, int((ys.max() + 1) * Hf / hs) + 2 * r)
    x0, x1 = max(0, int(xs.min() * Wf / ws) - 2 * r), min(Wf, int((xs.max() + 1) * Wf / ws) + 2 * r)
    roi = np.ascontiguousarray(img[y0:y1, x0:x1])
    if background is not None:
        # the plate's full-resolution terms, cached, cut to the box (they are per pixel: B is
        # the plate + 1, |B|^2 a sum of squares of integers, exact in float32)
        B, bb = _plate_terms(np.asarray(background))
        raw = foreground_plate(roi, None, plate_chroma=kw["plate_chroma"], plate_dark=kw["plate_dark"],
                               plate_bright=kw["plate_bright"], terms=(B[y0:y1, x0:x1], bb[y0:y1, x0:x1]))
    else:
        mean, icov, bright = border_model(small, kw["border"])
        raw = _mahalanobis_fg(roi, mean, icov, bright, kw["chroma_sigma"], kw["dark_fraction"])
    cu = up[y0:y1, x0:x1].astype(np.uint8)
    ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    band_out = cv2.dilate(cu, ker).astype(bool)
    inner = cv2.erode(cu, ker).astype(bool)
    f = ((raw & band_out) | inner).astype(np.uint8)
    k3 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    f = cv2.morphologyEx(cv2.morphologyEx(f, cv2.MORPH_OPEN, k3), cv2.MORPH_CLOSE, k3)
    out = np.zeros((Hf, Wf), bool)
    out[y0:y1, x0:x1] = f.astype(bool)
    return out


def from_mask(mask: np.ndarray, **kw) -> Silhouette:
    """Keypoints and contour of a given full-resolution boolean mask (no clean-up)."""
    mask = np.asarray(mask).astype(np.uint8)
    return from_mask_small(mask, mask.shape, **kw)


def from_mask_small(m: np.ndarray, full_shape: tuple[int, int], *, min_area_fraction: float = 0.0005,
                    foot_band: float = 0.10, knee_height: float = 0.27, knee_band: float = 0.04,
                    full: np.ndarray | None = None) -> Silhouette:
    """Silhouette from a working-resolution 0/1 mask: upsample (or use the given full-resolution
    mask ``full``), contour, keypoints."""
    Hf, Wf = full_shape
    hs, ws = m.shape
    sx, sy = ws / Wf, hs / Hf
    if m.sum() < max(1.0, min_area_fraction * hs * ws):
        return empty((Hf, Wf))
    if full is not None:
        full = np.asarray(full, bool)
    elif (hs, ws) == (Hf, Wf):
        full = m.astype(bool)
    else:
        full = cv2.resize(m * 255, (Wf, Hf), interpolation=cv2.INTER_LINEAR) > 127
    fu = full.astype(np.uint8)
    contours, _ = cv2.findContours(fu, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return empty((Hf, Wf))
    c = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.int32)
    area = int(cv2.countNonZero(fu))
    kp = keypoints_small(m, sx, sy, foot_band=foot_band, knee_height=knee_height, knee_band=knee_band)
    if kp:
        kp.update(contour_keypoints(c, kp))
    return Silhouette(mask=full, keypoints=kp, contour=c, area=area)


#: Pixels from the image border within which a silhouette point counts as cut by the border.
BORDER_PX = 2.0
#: Keypoints measured from the silhouette's lowest row (the feet, soles, the knees at a fraction
#: of the height above it): meaningless when the image's bottom border cuts the silhouette.
FROM_BOTTOM = ("bottom", "foot_a", "foot_b", "sole_a", "sole_b", "knee_a", "knee_b")
#: Keypoints measured from the silhouette's highest row.
FROM_TOP = ("head_top",)


def near_border(points, shape, margin: float = BORDER_PX) -> np.ndarray:
    """Whether image points (..., 2) lie within ``margin`` pixels of the border of an image of
    ``shape`` (H, W) or beyond it: such points are where the image cuts the person."""
    q = np.asarray(points, float)
    H, W = shape[:2]
    x, y = q[..., 0], q[..., 1]
    with np.errstate(invalid="ignore"):
        return (x < margin) | (y < margin) | (x > W - 1 - margin) | (y > H - 1 - margin)


def cut_borders(mask) -> dict[str, bool]:
    """Which image borders the silhouette ``mask`` (H, W) touches: "left", "right", "top",
    "bottom". Beyond them the person may go on."""
    m = np.asarray(mask, bool)
    if m.ndim != 2 or not m.size:
        return {"left": False, "right": False, "top": False, "bottom": False}
    return {"left": bool(m[:, 0].any()), "right": bool(m[:, -1].any()), "top": bool(m[0].any()),
            "bottom": bool(m[-1].any())}


def body_keypoints(sil: Silhouette) -> dict[str, np.ndarray]:
    """The keypoints of ``sil`` that are points of the body, not of the image border: none
    within :data:`BORDER_PX` of the border, none of :data:`FROM_BOTTOM` when the silhouette
    touches the image's bottom row (the legs leave the image: its lowest row is the border's,
    not the feet's), none of :data:`FROM_TOP` when it touches the top row, and no ``root`` (the
    centroid of what is left of the person) when it touches any border.

    The contour labelling still uses all of ``sil.keypoints`` (they describe the region in the
    image); the fit's anchors and the initialisation's triangulation use these."""
    kp = sil.keypoints
    if not kp:
        return {}
    cut = cut_borders(sil.mask)
    drop = set(FROM_BOTTOM if cut["bottom"] else ()) | set(FROM_TOP if cut["top"] else ())
    if any(cut.values()):
        drop.add("root")
    shape = np.asarray(sil.mask).shape
    return {n: q for n, q in kp.items() if n not in drop and not bool(near_border(q, shape))}


def _full(x: float, y: float, sx: float, sy: float) -> np.ndarray:
    return np.array([(x + 0.5) / sx - 0.5, (y + 0.5) / sy - 0.5])


def keypoints_small(m: np.ndarray, sx: float, sy: float, *, foot_band: float = 0.10, knee_height: float = 0.27,
                    knee_band: float = 0.04) -> dict[str, np.ndarray]:
    """Region keypoints from a working-resolution mask, returned in full-resolution pixels:
    root, head_top, foot_a/b, sole_a/b, knee_a/b, crotch, and ``bottom`` (lowest row)."""
    # the moments of the mask's box, moved to the image's origin: integer sums, exact in doubles
    m8 = np.ascontiguousarray(m if m.dtype == np.uint8 else m != 0, dtype=np.uint8)
    bx, by, bw, bh = cv2.boundingRect(m8)
    M = cv2.moments(m8[by:by + bh, bx:bx + bw], binaryImage=True)
    if M["m00"] <= 0:
        return {}
    kp: dict[str, np.ndarray] = {}
    cx, cy = (M["m10"] + bx * M["m00"]) / M["m00"], (M["m01"] + by * M["m00"]) / M["m00"]
    kp["root"] = _full(cx, cy, sx, sy)
    rows = np.flatnonzero(m.any(1))
    y0, y1 = int(rows[0]), int(rows[-1])
    top_x = np.flatnonzero(m[y0])
    kp["head_top"] = _full(float(np.median(top_x)), float(y0), sx, sy)
    hgt = y1 - y0 + 1
    kp["bottom"] = _full(cx, float(y1), sx, sy)
    # feet: split the legs at the background gap between them (open downwards, near the
    # floor), else the components of the bottom rectangle
    gap = leg_gap(m, cy, y1, hgt)
    feet_px = []  # (xs, ys) of each foot's pixels, image-left first
    if gap is not None:
        la, lb = _split_legs(m, gap)
        for leg in (la, lb):
            ys, xs = leg
            if ys.size == 0:
                feet_px = []
                break
            yl = ys.max()
            sel = ys >= yl - foot_band * hgt
            feet_px.append((xs[sel], ys[sel]))
        if feet_px and min(len(f[0]) for f in feet_px) < 0.08 * max(len(f[0]) for f in feet_px):
            feet_px = []  # a sliver, not a foot
        if feet_px:
            gy, gx = gap
            yt = gy.min()
            kp["crotch"] = _full(float(np.median(gx[gy == yt])), float(yt), sx, sy)
    b0 = max(y0, int(round(y1 - foot_band * hgt)))
    band = np.ascontiguousarray(m[b0:y1 + 1])
    n, lab, st, cen = cv2.connectedComponentsWithStats(band, connectivity=8)
    if not feet_px and n > 1:
        tot = st[1:, cv2.CC_STAT_AREA].sum()
        order = sorted(range(1, n), key=lambda i: -st[i, cv2.CC_STAT_AREA])
        for i in sorted([i for i in order[:2] if st[i, cv2.CC_STAT_AREA] >= 0.12 * tot], key=lambda i: cen[i][0]):
            ys, xs = np.nonzero(lab == i)
            feet_px.append((xs, ys + b0))
    fx = []
    for tag, (xs, ys) in zip("ab", feet_px):
        kp[f"foot_{tag}"] = _full(float(xs.mean()), float(ys.mean()), sx, sy)
        yb = ys.max()
        kp[f"sole_{tag}"] = _full(float(np.median(xs[ys == yb])), float(yb), sx, sy)
        fx.append(float(xs.mean()))
    feet = fx
    # knees: components of a band at knee height, matched to the feet by x
    kc = y1 - knee_height * hgt
    k0, k1 = max(y0, int(round(kc - knee_band * hgt))), min(y1, int(round(kc + knee_band * hgt)))
    if k1 > k0 and feet:
        kb = np.ascontiguousarray(m[k0:k1 + 1])
        n2, lab2, st2, cen2 = cv2.connectedComponentsWithStats(kb, connectivity=8)
        comps = [i for i in range(1, n2) if st2[i, cv2.CC_STAT_AREA] >= 0.12 * st2[1:, cv2.CC_STAT_AREA].sum()]
        if len(comps) >= 2 and len(feet) == 2:
            comps = sorted(sorted(comps, key=lambda i: -st2[i, cv2.CC_STAT_AREA])[:2], key=lambda i: cen2[i][0])
            for tag, i in zip("ab", comps):
                kp[f"knee_{tag}"] = _full(cen2[i][0], cen2[i][1] + k0, sx, sy)
        elif comps:
            i = max(comps, key=lambda i: st2[i, cv2.CC_STAT_AREA])
            if len(feet) == 2:  # one blob at knee height: shift towards each foot
                for tag, f in zip("ab", feet):
                    kp[f"knee_{tag}"] = _full(0.5 * (cen2[i][0] + f), cen2[i][1] + k0, sx, sy)
            else:
                kp["knee_a"] = _full(cen2[i][0], cen2[i][1] + k0, sx, sy)
    return kp


def leg_gap(m: np.ndarray, cy: float, y1: int, hgt: float, near_floor: float = 0.3,
            min_height: float = 0.01) -> tuple[np.ndarray, np.ndarray] | None:
    """The background gap between the legs: (ys, xs) of its pixels, or None.

    Below the centroid row ``cy``, background pixels with silhouette both to their left and to
    their right in the same row are "between" body parts; the 4-connected region of them whose
    lowest row is within ``near_floor`` of the height above the bottom ``y1``, that is open to
    the outside (to the floor, or to the air under a lifted foot; not a hole) and that reaches
    highest is the gap between the legs. Its
    top is the crotch (or the highest point where the legs part, when they touch above it).
    """
    r0 = int(np.ceil(cy))
    if y1 - r0 < 3:
        return None
    band = np.asarray(m[r0:y1 + 1]).astype(bool)
    # the rows' columns that hold silhouette, with one background column either side where the
    # image has it: the same regions, and the same ones open to the outside, as over the whole
    # width (the background beyond is all one with those columns), at a fraction of the pixels
    cols = np.flatnonzero(band.any(axis=0))
    if cols.size == 0:
        return None
    x_off = max(0, int(cols[0]) - 1)
    sub = np.ascontiguousarray(band[:, x_off:min(band.shape[1], int(cols[-1]) + 2)])
    left = np.maximum.accumulate(sub, axis=1)
    right = np.maximum.accumulate(sub[:, ::-1], axis=1)[:, ::-1]
    inner = ~sub & left & right
    if not inner.any():
        return None
    # only background open to the outside (a hole enclosed by the silhouette is not on its
    # outer contour): 4-connected background components touching the left, right or bottom
    bgp = np.pad((~sub).astype(np.uint8), ((0, 1), (1, 1)), constant_values=1)
    nb, lb = cv2.connectedComponents(bgp, connectivity=4)
    outside = np.zeros(nb, bool)
    outside[np.unique(np.concatenate([lb[-1], lb[:, 0], lb[:, -1]]))] = True
    outside[0] = False
    inner = (inner & outside[lb[:-1, 1:-1]]).astype(np.uint8)
    if not inner.any():
        return None
    n, lab, st, _ = cv2.connectedComponentsWithStats(inner, connectivity=4)
    best, best_top = None, None
    for i in range(1, n):
        top, h = st[i, cv2.CC_STAT_TOP], st[i, cv2.CC_STAT_HEIGHT]
        bottom = top + h - 1
        if (y1 - r0) - bottom > near_floor * hgt or h < max(2, min_height * hgt):
            continue
        if best is None or top < best_top:
            best, best_top = i, top
    if best is None:
        return None
    ys, xs = np.nonzero(lab == best)
    return ys + r0, xs + x_off


def _split_legs(m: np.ndarray, gap: tuple[np.ndarray, np.ndarray]):
    """Pixels (ys, xs) of the silhouette below the gap's top, left and right of the gap: in rows
    the gap crosses, left / right of its pixels; in rows below it, of the split column of the
    lowest gap row."""
    gy, gx = gap
    yt = int(gy.min())
    H = m.shape[0]
    rows = np.arange(yt, H)
    lo = np.full(rows.size, np.inf)
    hi = np.full(rows.size, -np.inf)
    np.minimum.at(lo, gy - yt, gx.astype(float))
    np.maximum.at(hi, gy - yt, gx.astype(float))
    have = np.isfinite(lo)
    if not have.any():
        return (np.zeros(0, int), np.zeros(0, int)), (np.zeros(0, int), np.zeros(0, int))
    # rows without gap pixels (below the gap, or above a lifted foot): the split of the nearest gap row
    idx = np.flatnonzero(have)
    near = idx[np.clip(np.searchsorted(idx, np.arange(rows.size)), 0, idx.size - 1)]
    mid = np.where(have, 0.5 * (np.where(have, lo, 0) + np.where(have, hi, 0)), 0.0)
    lo = np.where(have, lo, mid[near])
    hi = np.where(have, hi, mid[near])
    ys, xs = np.nonzero(m[yt:])
    a = xs < lo[ys]
    b = xs > hi[ys]
    return (ys[a] + yt, xs[a]), (ys[b] + yt, xs[b])


# -- keypoints on the contour ----------------------------------------------------------------
def _nearest(c: np.ndarray, p: np.ndarray) -> int:
    d = c - np.asarray(p, float)[None]
    return int(np.argmin(np.einsum("ij,ij->i", d, d)))


def _smooth(v: np.ndarray, w: int) -> np.ndarray:
    if w <= 1 or v.size < 3:
        return v.astype(float)
    k = np.ones(w) / w
    pad = w // 2
    vp = np.concatenate([np.full(pad, v[0]), v, np.full(w - 1 - pad, v[-1])]).astype(float)
    return np.convolve(vp, k, mode="valid")


def side_arcs(c: np.ndarray, kp: dict) -> dict:
    """Contour indices of the head top and soles and the two head-to-sole arcs.

    Returns ``{"top": i, "sole_a": i, "sole_b": i?, "arc_a": idx array (head top -> sole a),
    "arc_b": idx array (head top -> sole b or the other way round to the single sole),
    "inner": idx array sole a -> sole b (not through the head), or empty}``.
    """
    K = len(c)
    top = _nearest(c, kp["head_top"])
    out: dict = {"top": top}
    soles = [k for k in ("sole_a", "sole_b") if k in kp]
    if not soles:
        soles_pts = [kp.get("bottom", kp["root"])]
    else:
        soles_pts = [kp[k] for k in soles]
    si = [_nearest(c, p) for p in soles_pts]
    rel = [(i - top) % K for i in si]
    fwd = lambda a, n: (a + np.arange(n + 1)) % K  # noqa: E731
    if len(si) == 2 and rel[0] != rel[1]:
        first = 0 if rel[0] < rel[1] else 1
        second = 1 - first
        arc_first = fwd(top, rel[first])  # top -> first sole going forward
        arc_second = (top - np.arange((top - si[second]) % K + 1)) % K  # top -> second sole going backward
        inner = fwd(si[first], (si[second] - si[first]) % K)
        arcs = {first: arc_first, second: arc_second}
        out.update(sole_a=si[0], sole_b=si[1], arc_a=arcs[0], arc_b=arcs[1], inner_ab=inner if first == 0 else inner[::-1])
    else:
        s0 = si[0]
        a1 = fwd(top, (s0 - top) % K)
        a2 = (top - np.arange((top - s0) % K + 1)) % K
        if c[a1, 0].mean() > c[a2, 0].mean():
            a1, a2 = a2, a1
        out.update(sole_a=s0, arc_a=a1, arc_b=a2, inner_ab=np.zeros(0, int))
    return out


def walk_side(c: np.ndarray, arc: np.ndarray, kp: dict, height: float, *, neck_range=(0.07, 0.22),
              min_armpit_depth: float = 0.03, hip_offset: float = 0.05, hand_points=(), hand_radius: float = 0.05) -> dict:
    """Keypoint positions along one head-to-sole arc, as positions into ``arc``.

    neck: the point closest (in x) to the head axis in the neck height range; armpit: the top
    of the deepest downward-open gap after the neck (depth >= ``min_armpit_depth`` of the
    height), hand: the lowest point between neck and armpit (or the arc point nearest a skin
    hand within ``hand_radius``), shoulder: the point between neck and hand nearest the armpit,
    hip: the first point after the armpit (or neck) below ``root + hip_offset``.
    """
    P = c[arc].astype(float)
    n = len(P)
    res: dict = {}
    if n < 8 or height <= 0:
        return res
    top_y = kp["head_top"][1]
    y = _smooth(P[:, 1], max(1, int(0.01 * height)))
    ax = kp["head_top"][0]
    lo, hi = top_y + neck_range[0] * height, top_y + neck_range[1] * height
    cand = np.flatnonzero((P[:, 1] >= lo) & (P[:, 1] <= hi))
    if cand.size == 0:
        return res
    neck = int(cand[np.argmin(np.abs(P[cand, 0] - ax))])
    res["neck"] = neck
    hip_y = kp["root"][1] + hip_offset * height
    below = np.flatnonzero(P[neck:, 1] >= hip_y)
    hip_limit = neck + int(below[0]) if below.size else n - 1
    # armpit search between neck and the hip line
    seg = y[neck:hip_limit + 1]
    armpit = None
    if seg.size > 3:
        cm = np.maximum.accumulate(seg)
        depth = cm - seg
        j = int(np.argmax(depth))
        if depth[j] >= min_armpit_depth * height:
            armpit = neck + j
    hand = None
    if hand_points is not None and len(hand_points):
        end = armpit if armpit is not None else hip_limit
        if end > neck + 1:
            best = None
            for hp in hand_points:
                d = np.linalg.norm(P[neck:end] - np.asarray(hp, float)[None], axis=1)
                j = int(np.argmin(d))
                if d[j] <= hand_radius * height and (best is None or d[j] < best[0]):
                    best = (d[j], neck + j)
            if best is not None:
                hand = best[1]
    if armpit is not None:
        if hand is None:
            hand = neck + int(np.argmax(y[neck:armpit + 1]))
        res["armpit"] = armpit
    if hand is not None and hand > neck:
        res["hand"] = hand
        ref = P[armpit] if armpit is not None else P[hand]
        if armpit is not None:
            d = np.linalg.norm(P[neck:hand + 1] - ref[None], axis=1)
            res["shoulder"] = neck + int(np.argmin(d))
        else:
            res["shoulder"] = neck + max(1, (hand - neck) // 3)
    start = res.get("armpit", res.get("hand", neck))
    below = np.flatnonzero(P[start:, 1] >= hip_y)
    res["hip"] = start + int(below[0]) if below.size else n - 1
    return res


def contour_keypoints(c: np.ndarray, kp: dict, hand_points=(), **kw) -> dict[str, np.ndarray]:
    """Contour keypoints (full-resolution pixels): neck_a/b, shoulder_a/b, hand_a/b (contour
    extremity of a separated arm), armpit_a/b, hip_a/b."""
    if len(c) < 16 or "head_top" not in kp:
        return {}
    height = float(kp.get("bottom", kp["root"])[1] - kp["head_top"][1])
    arcs = side_arcs(c, kp)
    out = {}
    for tag in "ab":
        arc = arcs[f"arc_{tag}"]
        w = walk_side(c, arc, kp, height, hand_points=hand_points, **kw)
        for name, j in w.items():
            out[f"{name}_{tag}" if name != "hand" else f"contour_hand_{tag}"] = c[arc[j]].astype(float)
    return out
