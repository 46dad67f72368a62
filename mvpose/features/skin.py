"""Skin detection with RGB histograms (paper section 3-2, after Conaire, O'Connor et al. 2007).

Two 32x32x32 RGB histograms, H of skin pixels and h of non-skin pixels, give the skin
log-likelihood of a colour ``L(r,g,b) = log(H(r,g,b) / h(r,g,b))`` (eq. 1). Thresholding L
inside the (slightly dilated) silhouette, removing small regions and cleaning with morphology
gives the skin regions; a direct least-squares ellipse (Fitzgibbon, Pilu, Fisher 1999;
``cv2.fitEllipseDirect``) is fitted to each region's boundary and the end points of its major
axis are interpreted as joint candidates: the face ellipse gives head (P9) and lower neck (P8),
the others hands (and with short sleeves the elbow at the far end of a forearm region).

Empty bins: both histograms are normalised to densities, smoothed with a small Gaussian over
neighbouring bins (a kernel density estimate; colours one bin away from seen skin are still
skin-like) and floored with a small density ``eps``, so a colour unseen in both classes gets
L close to 0 (no evidence) instead of +-inf.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError
from .types import Ellipse, Silhouette, Skin

BINS = 32
_SHIFT = 3  # 256 / 32 = 8 = 2**3
DEFAULT_PATH = Path(__file__).resolve().parent.parent / "data" / "skin_histograms.npz"


@dataclass(frozen=True, eq=False)
class SkinModel:
    """Skin / non-skin RGB histograms (counts, (32, 32, 32), index [r>>3, g>>3, b>>3]).

    ``smooth_sigma``: Gaussian smoothing of the normalised histograms, in bins.
    ``eps``: density floor added to both normalised histograms (per bin, as a fraction of 1).
    ``lut``: (32768,) float32 log-likelihood table indexed by ``(r>>3)<<10 | (g>>3)<<5 | (b>>3)``.
    """

    H: np.ndarray
    h: np.ndarray
    smooth_sigma: float = 1.0
    eps: float = 1e-6
    lut: np.ndarray | None = None

    def __post_init__(self):
        H = np.asarray(self.H, np.float64).reshape(BINS, BINS, BINS)
        h = np.asarray(self.h, np.float64).reshape(BINS, BINS, BINS)
        object.__setattr__(self, "H", H)
        object.__setattr__(self, "h", h)
        if self.lut is None:
            object.__setattr__(self, "lut", self._compute_lut())

    def _density(self, c: np.ndarray) -> np.ndarray:
        tot = c.sum()
        d = c / tot if tot > 0 else np.zeros_like(c)
        if self.smooth_sigma > 0:
            d = gaussian_smooth(d, self.smooth_sigma)
        return d

    def _compute_lut(self) -> np.ndarray:
        L = np.log(self._density(self.H) + self.eps) - np.log(self._density(self.h) + self.eps)
        return L.astype(np.float32).ravel()  # C order: r major, then g, then b

    @property
    def L(self) -> np.ndarray:
        """(32, 32, 32) log-likelihood ratio log(H/h) (eq. 1) after smoothing and the floor."""
        return self.lut.reshape(BINS, BINS, BINS)

    def save(self, path) -> None:
        """Write the counts compactly (compressed npz, uint32 counts)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, H=np.rint(self.H).astype(np.uint32), h=np.rint(self.h).astype(np.uint32),
                            smooth_sigma=np.float64(self.smooth_sigma), eps=np.float64(self.eps))

    @staticmethod
    def load(path) -> "SkinModel":
        path = Path(path)
        try:
            with np.load(path) as z:
                return SkinModel(z["H"], z["h"], float(z["smooth_sigma"]), float(z["eps"]))
        except FileNotFoundError:
            raise InputError(f"{path}: skin model file not found") from None
        except (KeyError, ValueError, OSError) as e:
            raise InputError(f"{path}: not a skin model file ({e})") from None

    @staticmethod
    def from_pixels(skin_rgb: np.ndarray, nonskin_rgb: np.ndarray, smooth_sigma: float = 1.0, eps: float = 1e-6) -> "SkinModel":
        """Histograms from (N, 3) uint8 RGB samples of each class."""
        return SkinModel(_hist(skin_rgb), _hist(nonskin_rgb), smooth_sigma, eps)


def gaussian_smooth(d: np.ndarray, sigma: float, truncate: float = 4.0) -> np.ndarray:
    """``scipy.ndimage.gaussian_filter(d, sigma, mode="constant")`` of a small array (the
    histograms), axis by axis with the same kernel (radius ``truncate * sigma``, normalised):
    equal to it to rounding (``tests/test_features.py``), without importing scipy.ndimage, which
    was a sixth of the feature process's start-up."""
    r = int(truncate * float(sigma) + 0.5)
    x = np.arange(-r, r + 1)
    w = np.exp(-0.5 / float(sigma) ** 2 * x ** 2)
    w /= w.sum()
    out = np.asarray(d, np.float64)
    for axis in range(out.ndim):
        p = np.moveaxis(out, axis, 0)
        q = np.pad(p, [(r, r)] + [(0, 0)] * (p.ndim - 1))
        acc = np.zeros_like(p)
        for k, wk in enumerate(w):
            acc += wk * q[k:k + len(p)]
        out = np.moveaxis(acc, 0, axis)
    return out


def _index(rgb: np.ndarray) -> np.ndarray:
    """Flat histogram index of uint8 RGB values (..., 3)."""
    rgb = np.asarray(rgb, np.uint8)
    r = (rgb[..., 0] >> _SHIFT).astype(np.int32)
    g = (rgb[..., 1] >> _SHIFT).astype(np.int32)
    b = (rgb[..., 2] >> _SHIFT).astype(np.int32)
    return (r << 10) | (g << 5) | b


def _hist(rgb: np.ndarray) -> np.ndarray:
    idx = _index(np.asarray(rgb).reshape(-1, 3))
    return np.bincount(idx, minlength=BINS**3).astype(np.float64).reshape(BINS, BINS, BINS)


_DEFAULT: SkinModel | None = None


def load_default() -> SkinModel:
    """The shipped model (``mvpose/data/skin_histograms.npz``, trained on the UCI data set)."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = SkinModel.load(DEFAULT_PATH)
    return _DEFAULT


# -- training ------------------------------------------------------------------------------
#: Brightness factors of the shading augmentation of the skin samples (see train_from_uci).
SHADES = (0.45, 0.55, 0.7, 0.85, 1.0, 1.1)


def _shade(rgb: np.ndarray, shades) -> np.ndarray:
    out = [np.clip(np.rint(rgb.astype(np.float64) * f), 0, 255).astype(np.uint8) for f in shades]
    return np.concatenate(out)


def train_from_uci(path, smooth_sigma: float = 1.0, eps: float = 1e-6, shades=SHADES) -> SkinModel:
    """Histograms from the UCI Skin Segmentation text file.

    The file's header says ``r,g,b,skin`` but the columns are **B, G, R, label** (the order of
    the original UCI file), and label 1 = skin, 2 = non-skin.

    ``shades``: photometric augmentation of the skin samples. The UCI skin pixels come from
    frontally lit face photographs; on a body under studio light, shading and darker skin tones
    scale RGB multiplicatively, so each skin sample is also counted at these brightness factors
    (an empty tuple or (1.0,) trains on the raw samples only).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: UCI skin file not found")
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, dtype=np.int64, ndmin=2)
    except ValueError as e:
        raise InputError(f"{path}: not a UCI skin file of B,G,R,label rows ({e})") from None
    if data.ndim != 2 or data.shape[1] != 4 or data.shape[0] == 0:
        raise InputError(f"{path}: expected rows of 4 integers B,G,R,label")
    if data[:, :3].min() < 0 or data[:, :3].max() > 255 or not np.isin(data[:, 3], (1, 2)).all():
        raise InputError(f"{path}: colour values must be 0..255 and labels 1 (skin) or 2 (non-skin)")
    rgb = data[:, [2, 1, 0]].astype(np.uint8)
    lab = data[:, 3]
    if not (lab == 1).any() or not (lab == 2).any():
        raise InputError(f"{path}: needs both skin (1) and non-skin (2) rows")
    sk = rgb[lab == 1]
    if shades and tuple(shades) != (1.0,):
        sk = _shade(sk, shades)
    return SkinModel.from_pixels(sk, rgb[lab == 2], smooth_sigma, eps)


def train_from_images(images, masks, smooth_sigma: float = 1.0, eps: float = 1e-6, valid=None) -> SkinModel:
    """Histograms from RGB images (H, W, 3) uint8 and boolean skin masks (H, W).

    ``valid``: optional masks of the pixels to use at all (e.g. exclude unlabelled pixels).
    """
    H = np.zeros((BINS, BINS, BINS))
    h = np.zeros((BINS, BINS, BINS))
    n = 0
    for i, (img, m) in enumerate(zip(images, masks)):
        img = np.asarray(img)
        m = np.asarray(m).astype(bool)
        if img.ndim != 3 or img.shape[2] != 3 or img.shape[:2] != m.shape:
            raise InputError(f"image {i}: shape {img.shape} does not match mask shape {m.shape}")
        v = np.ones_like(m) if valid is None else np.asarray(valid[i]).astype(bool)
        H += _hist(img[m & v])
        h += _hist(img[~m & v])
        n += 1
    if n == 0:
        raise InputError("no training images given")
    if H.sum() == 0 or h.sum() == 0:
        raise InputError("training masks hold no skin pixels or no non-skin pixels")
    return SkinModel(H, h, smooth_sigma, eps)


_IMG_EXT = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def train(source: Path, masks: Path | None, out: Path) -> SkinModel:
    """Train a skin model and write it to ``out`` (npz).

    ``source`` is either the UCI ``Skin_NonSkin.txt`` file (``masks`` None) or a folder of RGB
    images, with ``masks`` a folder of skin masks of the same file stems (non-zero = skin).
    Raises :class:`mvpose.errors.InputError` with a one-line message for bad input.
    """
    source, out = Path(source), Path(out)
    if not source.exists():
        raise InputError(f"{source}: not found")
    if source.is_file():
        if masks is not None:
            raise InputError(f"{source}: a text file needs no masks; give a folder of images to use masks")
        model = train_from_uci(source)
    else:
        if masks is None:
            raise InputError(f"{source}: a folder of images needs a folder of skin masks (--masks)")
        masks = Path(masks)
        if not masks.is_dir():
            raise InputError(f"{masks}: mask folder not found")
        imgs = sorted(p for p in source.iterdir() if p.suffix.lower() in _IMG_EXT)
        if not imgs:
            raise InputError(f"{source}: no images ({', '.join(_IMG_EXT)}) found")
        mask_by_stem = {p.stem: p for p in masks.iterdir() if p.suffix.lower() in _IMG_EXT}
        pairs = []
        for p in imgs:
            mp = mask_by_stem.get(p.stem)
            if mp is None:
                raise InputError(f"{p}: no mask named {p.stem}.* in {masks}")
            pairs.append((p, mp))

        def _images():
            for p, _ in pairs:
                im = cv2.imread(str(p), cv2.IMREAD_COLOR)
                if im is None:
                    raise InputError(f"{p}: cannot read image")
                yield cv2.cvtColor(im, cv2.COLOR_BGR2RGB)

        def _masks():
            for _, mp in pairs:
                m = cv2.imread(str(mp), cv2.IMREAD_GRAYSCALE)
                if m is None:
                    raise InputError(f"{mp}: cannot read mask")
                yield m > 0

        model = train_from_images(_images(), _masks())
    try:
        model.save(out)
    except OSError as e:
        raise InputError(f"{out}: cannot write skin model ({e.strerror or e})") from None
    return model


# -- detection -----------------------------------------------------------------------------
def likelihood(image: np.ndarray, model: SkinModel | None = None) -> np.ndarray:
    """(H, W) float32 skin log-likelihood L of an RGB uint8 image (one table lookup per pixel)."""
    model = model or load_default()
    return model.lut[_index(image)]


def _to_full(p: np.ndarray, scale: float) -> np.ndarray:
    return (np.asarray(p, float) + 0.5) / scale - 0.5


def _ellipse_from_points(pts: np.ndarray, area: int) -> Ellipse | None:
    """cv2.fitEllipseDirect on (N, 2) boundary points; None when degenerate."""
    pts = np.asarray(pts, np.float32).reshape(-1, 1, 2)
    if pts.shape[0] < 5:
        return None
    try:
        (cx, cy), (w, h), ang = cv2.fitEllipseDirect(pts)
    except cv2.error:
        return None
    if not (np.isfinite([cx, cy, w, h, ang]).all()) or w <= 0 or h <= 0:
        return None
    # OpenCV: the axis of length w lies along angle ang; make the first axis the major one
    if w >= h:
        major, minor, a = w, h, ang
    else:
        major, minor, a = h, w, ang + 90.0
    a = float(a % 180.0)
    d = np.array([np.cos(np.deg2rad(a)), np.sin(np.deg2rad(a))]) * major / 2
    c = np.array([cx, cy], float)
    return Ellipse(center=c, axes=np.array([major, minor], float), angle_deg=a, ends=np.stack([c - d, c + d]), area=int(area))


def fit_ellipses(mask: np.ndarray, min_area: int = 1, scale: float = 1.0, offset=(0, 0)) -> tuple[Ellipse, ...]:
    """A direct least-squares ellipse on the outer boundary of each region of a boolean mask.

    ``scale``: the mask's resolution relative to full resolution (coordinates are returned at
    full resolution). ``offset``: (x, y) of the mask's top-left pixel in the working-resolution
    image, when the mask is a crop. Regions smaller than ``min_area`` (mask pixels) are skipped.
    Ellipses are sorted by area, largest first.
    """
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    if m.size == 0 or not m.any():
        return ()
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    out = []
    for c in contours:
        area = int(cv2.contourArea(c)) + len(c) // 2  # pixel count approx (area + half the boundary)
        if area < min_area:
            continue
        pts = c.reshape(-1, 2) + np.asarray(offset, np.int32)
        e = _ellipse_from_points(pts, area)
        if e is None:
            continue
        if scale != 1.0:
            e = Ellipse(_to_full(e.center, scale), e.axes / scale, e.angle_deg, _to_full(e.ends, scale),
                        int(round(e.area / scale**2)), e.role)
        e = replace(e, boundary=_to_full(pts, scale) if scale != 1.0 else pts.astype(float))
        out.append(e)
    out.sort(key=lambda e: -e.area)
    return tuple(out)


def _resize_mask(m: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    if m.shape == shape:
        return m.astype(bool)
    return cv2.resize(m.astype(np.uint8) * 255, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR) > 127


def drop_small(mask: np.ndarray, min_area: int) -> np.ndarray:
    """The 8-connected regions of a 0/1 uint8 mask of at least ``min_area`` pixels (uint8 0/1).
    The areas are counted from the labels (OpenCV's statistics cost several times the labelling)."""
    n, lab = cv2.connectedComponents(mask, connectivity=8)
    keep = np.bincount(lab.ravel(), minlength=n) >= min_area
    keep[0] = False
    return keep[lab].astype(np.uint8)


def detect(image: np.ndarray, silhouette: Silhouette | None = None, model: SkinModel | None = None, *,
           threshold: float = 1.0, min_area: int = 150, working_scale: float = 1.0, dilate_px: int = 6,
           hand_inset: float = 0.2, face_max_drop: float = 0.25, hand_back: float = 0.051, elbow_out: float = 0.013,
           arm_min_length: float = 0.145, crown_depth: float = 0.0174, neck_drop: float = 0.0124) -> Skin:
    """Skin regions, their ellipses and the interpreted joint candidates in one view.

    threshold: on L (eq. 1); min_area: smallest kept region, full-resolution pixels;
    working_scale: resolution of the likelihood and the masks (1.0: skin regions are small, and
    only the silhouette's bounding box is looked up); dilate_px: the silhouette is
    dilated by this many full-resolution pixels before restricting skin to it;
    hand_inset: the hand estimate is placed this fraction of the major axis inside the hand
    end of a forearm ellipse (the hand centre rather than the fingertips); face_max_drop: the
    face is the highest region whose top lies within this fraction of the silhouette height
    below head_top; hand_back ... neck_drop: see :func:`interpret`.
    """
    model = model or load_default()
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"expected an RGB image (H, W, 3), got shape {img.shape}")
    Hf, Wf = img.shape[:2]
    s = float(working_scale)
    wh = (max(1, round(Wf * s)), max(1, round(Hf * s)))
    hs, ws = wh[1], wh[0]
    s = 0.5 * (ws / Wf + hs / Hf)
    # restrict to the silhouette's bounding box (plus the dilation): the likelihood outside is
    # the table's minimum (never skin)
    y0, y1, x0, x1 = 0, hs, 0, ws
    sm = None
    if silhouette is not None:
        sil = silhouette.mask
        if sil is None or not np.any(sil):
            L = np.full((hs, ws), model.lut.min(), np.float32)
            return Skin(likelihood=L, scale=s, mask=np.zeros((Hf, Wf), bool), ellipses=(), joints={}, hand_visible={})
        r = max(1, int(round(dilate_px * s)))
        ys, xs = np.nonzero(sil.any(1))[0], np.nonzero(sil.any(0))[0]
        y0, y1 = max(0, int(ys[0] * s) - r - 2), min(hs, int((ys[-1] + 1) * s) + r + 2)
        x0, x1 = max(0, int(xs[0] * s) - r - 2), min(ws, int((xs[-1] + 1) * s) + r + 2)
        smf = _resize_mask(sil, (hs, ws)) if s != 1.0 else sil
        sm = cv2.dilate(np.ascontiguousarray(smf[y0:y1, x0:x1]).astype(np.uint8),
                        cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))).astype(bool)
    if s == 1.0:
        crop = img[y0:y1, x0:x1]
    else:
        fy0, fy1, fx0, fx1 = int(y0 / s), min(Hf, int(np.ceil(y1 / s))), int(x0 / s), min(Wf, int(np.ceil(x1 / s)))
        crop = cv2.resize(np.ascontiguousarray(img[fy0:fy1, fx0:fx1]), (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    Lc = likelihood(crop, model)
    L = np.full((hs, ws), model.lut.min(), np.float32)
    L[y0:y1, x0:x1] = Lc
    mc = Lc > threshold
    if sm is not None:
        mc &= sm
    # morphology, regions and ellipses on the crop only (nothing outside it can be skin); the
    # crop's margin exceeds every kernel, so the result equals the whole-image computation
    mu = np.pad(mc.astype(np.uint8), 4)
    k3 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    mu = cv2.morphologyEx(mu, cv2.MORPH_OPEN, k3)
    mu = cv2.morphologyEx(mu, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
    min_small = max(1, int(round(min_area * s * s)))
    mu = drop_small(mu, min_small)
    # fill holes inside each region (eyes, mouth, specular highlights)
    if mu.any():
        cs, _ = cv2.findContours(mu, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(mu, cs, -1, 1, thickness=cv2.FILLED)
    ellipses = fit_ellipses(mu, min_area=min_small, scale=s, offset=(x0 - 4, y0 - 4))
    m = np.zeros((hs, ws), np.uint8)
    m[y0:y1, x0:x1] = mu[4:-4, 4:-4]
    mask_full = _resize_mask(m, (Hf, Wf))
    skin = Skin(likelihood=L, scale=s, mask=mask_full, ellipses=ellipses, joints={}, hand_visible={})
    return interpret(skin, silhouette, hand_inset=hand_inset, face_max_drop=face_max_drop, hand_back=hand_back,
                     elbow_out=elbow_out, arm_min_length=arm_min_length, crown_depth=crown_depth, neck_drop=neck_drop)


def _axis(e: Ellipse) -> np.ndarray:
    a = np.deg2rad(e.angle_deg)
    return np.array([np.cos(a), np.sin(a)])


def _boundary(e: Ellipse) -> np.ndarray:
    """The region's boundary points, or 64 points of the ellipse when it has none."""
    if e.boundary is not None and len(e.boundary) >= 5:
        return np.asarray(e.boundary, float)
    th = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    u = _axis(e)
    v = np.array([-u[1], u[0]])
    return e.center + np.outer(np.cos(th) * e.axes[0] / 2, u) + np.outer(np.sin(th) * e.axes[1] / 2, v)


def _extremity(B: np.ndarray, c: np.ndarray, u: np.ndarray, band: float) -> tuple[np.ndarray, float]:
    """The region's extremity in direction ``u`` from ``c``: the farthest boundary position along
    ``u``, centred across the axis on the boundary points within ``band`` of it. Returns (point,
    its position along u)."""
    t = (B - c) @ u
    tm = float(t.max())
    v = np.array([-u[1], u[0]])
    sel = t >= tm - max(band, 1.0)
    return c + tm * u + float(((B[sel] - c) @ v).mean()) * v, tm


def _cross_centre(B: np.ndarray, c: np.ndarray, u: np.ndarray, t0: float, band: float) -> np.ndarray:
    """The point at position ``t0`` along ``u`` (from ``c``), centred between the region's
    boundary points near that position (on the axis when there are none)."""
    t = (B - c) @ u
    v = np.array([-u[1], u[0]])
    sel = np.abs(t - t0) <= max(band, 1.0)
    off = float(((B[sel] - c) @ v).mean()) if sel.any() else 0.0
    return c + t0 * u + off * v


#: a hand-only region: the hand is at most this fraction of its length back from its tip
_HAND_MAX_BACK = 0.65


def arm_options(e: Ellipse, height: float, *, hand_back: float = 0.051, elbow_out: float = 0.013,
                arm_min_length: float = 0.145) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """Both interpretations (hand, elbow or None) of a non-face skin region, one per choice of
    its hand end.

    The region's own extremities along its major axis are used, not the ellipse's ends (they
    overshoot a capsule-like region). Hand: the hand-end extremity (the fingertips) moved back
    ``hand_back`` of the silhouette height along the axis (half a hand: the hand joint is the
    centre of the hand), never past the middle of a forearm region nor past 0.65 of a hand-only
    region (long sleeves: the sleeve may hide the wrist end). Elbow: only when the region is at
    least ``arm_min_length`` of the height long (short sleeves: forearm + hand), the other
    extremity moved out by ``elbow_out`` (the sleeve hides the skin just below the elbow).
    Without a height the region's width sets the scale (hand_back 1.3 widths, elbow_out 0.33,
    arm length 4.5 widths).
    """
    B = _boundary(e)
    u = _axis(e)
    w = max(float(e.axes[1]), 1.0)
    if height > 0:
        hb, eo, amin = hand_back * height, elbow_out * height, arm_min_length * height
    else:
        hb, eo, amin = 1.3 * w, 0.33 * w, 4.5 * w
    band = 0.25 * w
    p_plus, t_plus = _extremity(B, e.center, u, band)
    p_minus, t_minus = _extremity(B, e.center, -u, band)
    ext = t_plus + t_minus
    is_arm = ext >= amin
    out = []
    for tip_h, d, th, tip_e in ((p_plus, u, t_plus, p_minus), (p_minus, -u, t_minus, p_plus)):
        back = min(hb, (0.5 if is_arm else _HAND_MAX_BACK) * ext)
        hand = _cross_centre(B, e.center, d, th - back, band)
        elbow = tip_e - eo * d if is_arm else None
        out.append((hand, elbow))
    return out


def interpret(skin: Skin, silhouette: Silhouette | None, *, hand_inset: float = 0.2, face_max_drop: float = 0.25,
              hand_back: float = 0.051, elbow_out: float = 0.013, arm_min_length: float = 0.145,
              crown_depth: float = 0.0174, neck_drop: float = 0.0124) -> Skin:
    """Give the ellipses roles and turn the skin regions into joint candidates.

    Face: the highest region near ``head_top`` (its top within ``face_max_drop`` of the
    silhouette height). Head (P9, the crown): from the face region's centre along the direction
    to ``head_top`` to where the silhouette ends (the top of the skull), moved back
    ``crown_depth`` of the height (the crown is ~3 cm inside the skull's top). Neck (P8, the
    lower neck): the lower extremity of the face + neck region (centred across the neck), moved
    down ``neck_drop`` of the height (the shirt collar hides the base of the neck). Without a
    silhouette the ellipse's upper / lower major-axis ends are used.
    Other regions (up to two, largest first) are hands, see :func:`arm_options`; the hand end is
    the one farther from the shoulders (a point ~0.17 of the height below head_top, or the neck)
    unless :func:`assign_hands` gets a prior. ``hand_inset`` is unused (kept for compatibility).
    """
    ells = list(skin.ellipses)
    if not ells:
        return replace(skin, joints={}, hand_visible={}, candidates=())
    kp = silhouette.keypoints if silhouette is not None else {}
    height = _sil_height(silhouette)
    face_i = None
    # a region bigger than a face (+ neck) or than a forearm + hand cannot be one: bare skin of
    # the torso or the legs (alone, or merged with the face or the arms) is no joint evidence
    fits_face = [height <= 0 or (e.area <= FACE_MAX_AREA * height ** 2 and e.axes[0] <= FACE_MAX_LENGTH * height)
                 for e in ells]
    fits_hand = [height <= 0 or (e.area <= ARM_MAX_AREA * height ** 2 and e.axes[0] <= ARM_MAX_LENGTH * height)
                 for e in ells]
    if "head_top" in kp and height > 0:
        top = kp["head_top"]
        cands = []
        for i, e in enumerate(ells):
            e_top = e.center[1] - _half_extent_y(e)
            if (fits_face[i] and e_top - top[1] <= face_max_drop * height and abs(e.center[0] - top[0]) < 0.25 * height
                    and e.center[1] - top[1] <= FACE_MAX_CENTRE_DROP * height):
                cands.append((e.center[1], i))
        if cands:
            face_i = min(cands)[1]
    elif ells:  # no silhouette: the highest sizeable region
        face_i = int(np.argmin([e.center[1] for e in ells]))
    joints: dict[str, np.ndarray] = {}
    roles = ["unknown"] * len(ells)
    if face_i is not None:
        e = ells[face_i]
        roles[face_i] = "face"
        up, down = (e.ends[0], e.ends[1]) if e.ends[0][1] < e.ends[1][1] else (e.ends[1], e.ends[0])
        if height > 0 and silhouette is not None and silhouette.mask is not None:
            u = np.asarray(kp["head_top"], float) - e.center
            nu = float(np.linalg.norm(u))
            u = u / nu if nu > 1e-6 else np.array([0.0, -1.0])
            if u[1] > -np.cos(np.deg2rad(35)):  # head_top is not above the face (a raised hand): vertical
                u = np.array([0.0, -1.0])
            joints["head"] = _crown(silhouette.mask, e.center, u, height) - crown_depth * height * u
            B = _boundary(e)
            lo, tl = _extremity(B, e.center, -u, 0.25 * max(float(e.axes[1]), 1.0))
            joints["neck"] = lo - neck_drop * height * u
        else:
            joints["head"] = up.copy()
            joints["neck"] = down.copy()
    root = kp.get("root")
    if "neck" in joints:
        ref = joints["neck"]
    elif "head_top" in kp and height > 0:
        ref = np.asarray(kp["head_top"], float) + np.array([0.0, 0.17 * height])
    else:
        ref = root
    others = [i for i in range(len(ells)) if i != face_i and fits_hand[i]
              and not (face_i is None and "head_top" in kp and height > 0 and _near_top(ells[i], kp["head_top"], height))][:2]
    hands = []
    for i in others:
        e = ells[i]
        opts = arm_options(e, height, hand_back=hand_back, elbow_out=elbow_out, arm_min_length=arm_min_length)
        r = ref if ref is not None else e.center
        if np.linalg.norm(opts[1][0] - r) > np.linalg.norm(opts[0][0] - r):
            opts = opts[::-1]
        roles[i] = "arm" if opts[0][1] is not None else "hand"
        hands.append((opts[0][0], opts[0][1], i, tuple(opts)))
    bare = height > 0 and any(not (a or b) for a, b in zip(fits_face, fits_hand))
    if bare and len(hands) < 2:
        hands.extend(_contour_hands(kp, height, hand_back, [h[0] for h in hands])[: 2 - len(hands)])
    hands.sort(key=lambda t: t[0][0])  # image-left first
    for tag, (hand, elbow, _, _) in zip("ab", hands):
        joints[f"hand_{tag}"] = hand
        if elbow is not None:
            joints[f"elbow_{tag}"] = elbow
    ells = [replace(e, role=r) for e, r in zip(ells, roles)]
    return replace(skin, ellipses=tuple(ells), joints=joints, hand_visible={}, candidates=tuple(h[3] for h in hands),
                   bare_skin=bool(bare))


def _contour_hands(kp: dict, height: float, hand_back: float, taken) -> list:
    """Hand candidates at the silhouette's arm extremities (``contour_hand_a/b``, found where an
    armpit separates the arm from the torso), moved back ``hand_back`` of the height towards
    the shoulder (the extremity is the fingertips); one already within 0.06 of the height of a
    skin hand is left out. Entries as :func:`interpret`'s ``hands``."""
    out = []
    for tag in "ab":
        tip = kp.get(f"contour_hand_{tag}")
        sh = kp.get(f"shoulder_{tag}")
        if tip is None:
            continue
        tip = np.asarray(tip, float)
        if any(np.linalg.norm(tip - np.asarray(t, float)) < 0.06 * height for t in taken):
            continue
        d = (np.asarray(sh, float) - tip) if sh is not None else np.array([0.0, -1.0])
        n = float(np.linalg.norm(d))
        back = min(hand_back * height, 0.3 * n) if n > 1e-6 else 0.0
        hand = tip + (d / n if n > 1e-6 else d) * back
        out.append((hand, None, -1, ((hand, None),)))
    return out


#: the largest skin region that can be a face with its neck: area (fraction of the silhouette
#: height squared; a face + neck is ~0.012) and major axis (fraction of the height; ~0.2)
FACE_MAX_AREA = 0.03
FACE_MAX_LENGTH = 0.3
#: a face's centre is at most this far (fraction of the height) below the silhouette top (~0.09)
FACE_MAX_CENTRE_DROP = 0.16
#: the largest skin region that can be an arm (a bare arm, shoulder to fingertips, is ~0.45 of
#: the height long; a forearm + hand ~0.007 of the height squared, ~0.25 long)
ARM_MAX_AREA = 0.025
ARM_MAX_LENGTH = 0.5


def _near_top(e: Ellipse, top, height: float) -> bool:
    """A region centred where the face is (no face found): not to be taken for a hand."""
    return bool(e.center[1] - top[1] <= 0.1 * height and abs(e.center[0] - top[0]) < 0.1 * height)


def _crown(mask: np.ndarray, c: np.ndarray, u: np.ndarray, height: float) -> np.ndarray:
    """The last silhouette pixel from ``c`` along ``u`` (the top of the skull)."""
    H, W = mask.shape
    t = np.arange(0.0, max(4.0, 0.5 * height))
    P = c[None] + t[:, None] * u[None]
    x = np.rint(P[:, 0]).astype(int)
    y = np.rint(P[:, 1]).astype(int)
    ok = (x >= 0) & (x < W) & (y >= 0) & (y < H)
    inside = np.zeros(len(t), bool)
    inside[ok] = mask[y[ok], x[ok]]
    out = np.flatnonzero(~inside)
    k = int(out[0]) - 1 if out.size else len(t) - 1
    return c + max(k, 0) * u


def _sil_height(sil: Silhouette | None) -> float:
    if sil is None or sil.area == 0 or "head_top" not in sil.keypoints:
        return 0.0
    ys = [v[1] for k, v in sil.keypoints.items() if k.startswith("foot")]
    bottom = max(ys) if ys else sil.keypoints["root"][1] * 2 - sil.keypoints["head_top"][1]
    return float(bottom - sil.keypoints["head_top"][1])


def _half_extent_y(e: Ellipse) -> float:
    a, b = e.axes[0] / 2, e.axes[1] / 2
    t = np.deg2rad(e.angle_deg)
    return float(np.sqrt((a * np.sin(t)) ** 2 + (b * np.cos(t)) ** 2))


def assign_hands(skin: Skin, prior: dict | None) -> Skin:
    """Name the hand candidates left / right from predicted 2D joints.

    ``prior``: joint name -> (2,) pixel (e.g. the previous pose projected), using ``left_hand``,
    ``right_hand`` and, when present, ``left_elbow`` / ``right_elbow``. The assignment of the
    image-side candidates ``hand_a`` / ``hand_b`` to left / right with the minimum total distance
    wins. ``hand_visible[left_hand / right_hand]`` is False for a hand no skin region matched.
    Without a prior (or without hand predictions) the candidates keep their ``_a`` / ``_b``
    names and both hands count as visible when two candidates exist.
    """
    j = {k: v for k, v in skin.joints.items() if not k.startswith(("left_", "right_"))}
    cands = []  # each: list of interpretations (hand, elbow or None), the preferred first
    for tag in "ab":
        if f"hand_{tag}" in j:
            cands.append([(j.pop(f"hand_{tag}"), j.pop(f"elbow_{tag}", None))])
    if skin.candidates:
        cands = [list(c) for c in skin.candidates]
    else:
        # candidates that were already assigned earlier
        for side in ("left", "right"):
            if f"{side}_hand" in skin.joints:
                cands.append([(skin.joints[f"{side}_hand"], skin.joints.get(f"{side}_elbow"))])
    P = {k: np.asarray(v, float) for k, v in (prior or {}).items() if v is not None and np.all(np.isfinite(v))}
    if "left_hand" not in P and "right_hand" not in P:
        out = dict(j)
        for tag, opts in zip("ab", sorted(cands, key=lambda c: c[0][0][0])):
            hnd, elb = opts[0]
            out[f"hand_{tag}"] = hnd
            if elb is not None:
                out[f"elbow_{tag}"] = elb
        seen = len(cands) >= 2 or skin.bare_skin
        vis = {"left_hand": seen, "right_hand": seen}
        return replace(skin, joints=out, hand_visible=vis)

    def cost1(opt, side):
        hnd, elb = opt
        p = P.get(f"{side}_hand")
        if p is None:
            return 1e9
        d = float(np.linalg.norm(hnd - p))
        e = P.get(f"{side}_elbow")
        if elb is not None and e is not None:
            d += 0.5 * float(np.linalg.norm(elb - e))
        return d

    def cost(c, side):
        return min(cost1(o, side) for o in c)

    def pick(c, side):
        return min(c, key=lambda o: cost1(o, side))

    best, best_cost = {}, np.inf
    sides = ("left", "right")
    n = len(cands)
    # enumerate injective maps candidate -> side (at most 2 candidates)
    options = [{}]
    if n >= 1:
        options += [{0: s} for s in sides]
    if n >= 2:
        options += [{1: s} for s in sides] + [{0: "left", 1: "right"}, {0: "right", 1: "left"}]
    scale = _prior_scale(P)
    for opt in options:
        c_tot = sum(cost(cands[i], s) for i, s in opt.items())
        # every unmatched candidate or predicted hand costs a gate distance
        c_tot += (n - len(opt)) * scale + (2 - len(opt)) * scale
        if c_tot < best_cost:
            best, best_cost = opt, c_tot
    out = dict(j)
    vis = {"left_hand": skin.bare_skin, "right_hand": skin.bare_skin}
    for i, s in best.items():
        hnd, elb = pick(cands[i], s)
        out[f"{s}_hand"] = hnd
        if elb is not None:
            out[f"{s}_elbow"] = elb
        vis[f"{s}_hand"] = True
    return replace(skin, joints=out, hand_visible=vis)


def _prior_scale(P: dict) -> float:
    """Gate distance for the hand assignment: half the predicted forearm + upper arm, or 150 px."""
    for s in ("left", "right"):
        a, b, c = P.get(f"{s}_shoulder"), P.get(f"{s}_elbow"), P.get(f"{s}_hand")
        if a is not None and b is not None and c is not None:
            return max(20.0, 0.6 * (np.linalg.norm(a - b) + np.linalg.norm(b - c)))
    return 150.0
