"""Analytic ray casting of a volumetric body in a blue studio.

The body is a set of primitives built from the 15 joints (:func:`body_primitives`): tapered
capsules ("round cones": two spheres joined by their tangent cone) and ellipsoids, each possibly
under an affine map (the torso's elliptic cross-section). Every pixel's ray is intersected
exactly with every primitive whose projected bounding box contains the pixel; the nearest hit
wins (depth order). The result is an RGB image plus exact ground truth: silhouette, fine part
labels (:data:`mvpose.parts.PARTS`) and skin pixels.

Body model (metres): thighs 0.075 -> 0.05 radius, shins 0.05 -> 0.04, upper arms 0.045 -> 0.04,
forearms 0.035 -> 0.03, hands capsules of radius 0.027 centred on the hand joint along the
forearm, torso a tapered elliptic capsule 0.14 (hips) -> 0.16 (chest) half width and ~0.11
half depth, a shoulder capsule between the shoulder joints, a pelvis ellipsoid joining the
thighs, a neck capsule (radius 0.05) from the neck joint up to the chin, an ellipsoid head
(half axes 0.085 lateral, 0.10 deep, 0.12 tall) whose top lies 1 cm above the **head joint, which is
the crown** (top of the head), feet capsules from behind the ankle forwards. Hair is a dark cap on
the top and back of the head (part ``hair``); the face, the sides and the nape stay skin, so from
the front the face's skin reaches up to the hairline, ~3 cm below the crown.

Colours (RGB): shirt green, trousers dark grey, shoes near black, hair dark brown, skin by
preset. Lambert shading with a light from above-front plus a little camera-side fill and ambient.
Images are RGB (not OpenCV's BGR).

Pixels follow OpenCV's convention (centre of the top-left pixel at (0, 0)). With lens distortion
the rays are cast through the undistorted directions of the pixels, so the image matches
:meth:`mvpose.cameras.Camera.project`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..cameras import Camera
from ..parts import PART_ID
from ..skeleton import JOINT_INDEX

# ----------------------------------------------------------------------------------------
# appearance
# ----------------------------------------------------------------------------------------
SKIN_TONES: dict[str, tuple[int, int, int]] = {
    "light": (236, 198, 172),
    "medium": (205, 150, 112),
    "dark": (125, 84, 58),
}


@dataclass(frozen=True)
class Appearance:
    """Colours (RGB 0..255) and clothing of the synthetic person and the studio.

    skin: skin colour or a preset name of :data:`SKIN_TONES`. sleeves: ``"short"`` (forearms
    bare) or ``"long"``. noise: sensor noise sigma in grey levels.
    """

    skin: tuple[int, int, int] | str = "medium"
    shirt: tuple[int, int, int] = (48, 128, 78)
    trousers: tuple[int, int, int] = (66, 66, 70)
    shoes: tuple[int, int, int] = (28, 27, 30)
    hair: tuple[int, int, int] = (38, 27, 20)
    sleeves: str = "short"
    noise: float = 2.0
    wall: tuple[int, int, int] = (38, 72, 168)
    floor: tuple[int, int, int] = (52, 82, 160)
    shadow_strength: float = 0.45

    def __post_init__(self):
        if self.sleeves not in ("short", "long"):
            raise ValueError(f"sleeves must be 'short' or 'long', not {self.sleeves!r}")
        s = self.skin
        if isinstance(s, str) and "," in s:  # "R,G,B" as typed on a command line
            try:
                s = tuple(int(v) for v in s.split(","))
            except ValueError:
                raise ValueError(f"skin colour must be R,G,B integers, got {self.skin!r}") from None
        if isinstance(s, str):
            if s not in SKIN_TONES:
                raise ValueError(f"unknown skin tone {s!r} (choose {', '.join(SKIN_TONES)} or an RGB triple)")
        else:
            t = tuple(int(v) for v in s)
            if len(t) != 3 or min(t) < 0 or max(t) > 255:
                raise ValueError(f"skin colour must be three values 0..255, got {s!r}")
            object.__setattr__(self, "skin", t)

    @property
    def skin_rgb(self) -> tuple[int, int, int]:
        return SKIN_TONES[self.skin] if isinstance(self.skin, str) else self.skin  # type: ignore[return-value]


# material ids
M_SKIN, M_SHIRT, M_TROUSERS, M_SHOES, M_HAIR, M_HEAD = 1, 2, 3, 4, 5, 6  # M_HEAD: skin or hair by position


@dataclass(frozen=True)
class Primitive:
    """One solid. ``kind`` is ``"cone"`` (round cone between ``a`` and ``b`` with radii ``ra``,
    ``rb``) or ``"ellipsoid"`` (unit sphere at ``a``, radius ``ra``), both in a local space
    ``p_local = A @ (p_world - origin)``; ``A`` is (3, 3) (identity for plain capsules)."""

    kind: str
    part: int
    material: int
    a: np.ndarray
    b: np.ndarray
    ra: float
    rb: float
    A: np.ndarray = field(default_factory=lambda: np.eye(3))
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True, eq=False)
class Rendered:
    """One rendered view.

    image: (H, W, 3) uint8 RGB. silhouette: (H, W) bool, pixels whose ray hits the body.
    parts: (H, W) uint8 part id of the nearest hit (0 = background). skin: (H, W) bool, pixels
    whose nearest hit is skin.
    """

    image: np.ndarray
    silhouette: np.ndarray
    parts: np.ndarray
    skin: np.ndarray


def _unit(v):
    v = np.asarray(v, float)
    n = np.linalg.norm(v)
    return v / n if n > 1e-12 else v


def body_frame(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lateral (towards the person's left), forward and up unit vectors of the torso (3,) each."""
    J = np.asarray(joints, float)
    up = _unit(J[JOINT_INDEX["neck"]] - J[JOINT_INDEX["pelvis"]])
    lat = J[JOINT_INDEX["left_hip"]] - J[JOINT_INDEX["right_hip"]]
    lat = lat + 0.5 * (J[JOINT_INDEX["left_shoulder"]] - J[JOINT_INDEX["right_shoulder"]])
    lat = _unit(lat - up * (lat @ up))
    fwd = np.cross(lat, up)
    return lat, fwd, up


def _cone(part, mat, a, b, ra, rb):
    return Primitive("cone", PART_ID[part] if isinstance(part, str) else part, mat, np.asarray(a, float), np.asarray(b, float), float(ra), float(rb))


def body_primitives(joints: np.ndarray, appearance: Appearance | None = None) -> list[Primitive]:
    """The solids of the body for joints (15, 3) in metres (world frame)."""
    ap = appearance or Appearance()
    J = np.asarray(joints, float)
    g = lambda n: J[JOINT_INDEX[n]]  # noqa: E731
    lat, fwd, up = body_frame(J)
    prims: list[Primitive] = []
    arm_mat = M_SKIN if ap.sleeves == "short" else M_SHIRT
    # legs
    for side in ("left", "right"):
        hip, knee, ankle = g(f"{side}_hip"), g(f"{side}_knee"), g(f"{side}_ankle")
        prims.append(_cone(f"{side}_thigh", M_TROUSERS, hip, knee, 0.075, 0.05))
        prims.append(_cone(f"{side}_shin", M_TROUSERS, knee, ankle, 0.05, 0.04))
        fh = fwd - np.array([0, 0, 1.0]) * fwd[2]
        fh = _unit(fh) if np.linalg.norm(fh) > 0.1 else fwd
        heel = ankle - 0.045 * fh - np.array([0, 0, 0.025])
        toe = ankle + 0.16 * fh - np.array([0, 0, 0.05])
        toe[2] = max(toe[2], 0.03)
        heel[2] = max(heel[2], 0.04)
        prims.append(_cone(f"{side}_foot", M_SHOES, heel, toe, 0.045, 0.035))
    # arms
    for side in ("left", "right"):
        sh, el, hand = g(f"{side}_shoulder"), g(f"{side}_elbow"), g(f"{side}_hand")
        prims.append(_cone(f"{side}_upper_arm", M_SHIRT, sh, el, 0.045, 0.04))
        d = _unit(hand - el)
        wrist = hand - 0.06 * d
        if (wrist - el) @ d < 0.05:
            wrist = el + 0.05 * d
        prims.append(_cone(f"{side}_forearm", arm_mat, el, wrist, 0.035, 0.03))
        prims.append(_cone(f"{side}_hand", M_SKIN, wrist, hand + 0.06 * d, 0.027, 0.027))
    # torso: tapered capsule with an elliptic cross-section (local axes lat, fwd, up)
    pelvis, neck = g("pelvis"), g("neck")
    depth_scale = 0.15 / 0.11  # local units per metre along fwd
    up_scale = 1.0 / 0.75
    A = np.stack([lat, fwd * depth_scale, up * up_scale])
    bottom = pelvis + 0.04 * up
    top = neck - 0.075 * up
    prims.append(Primitive("cone", PART_ID["torso"], M_SHIRT, A @ (bottom - pelvis), A @ (top - pelvis), 0.14, 0.16, A, pelvis))
    # shoulder girdle
    prims.append(_cone("torso", M_SHIRT, g("left_shoulder") - 0.03 * up, g("right_shoulder") - 0.03 * up, 0.05, 0.05))
    # pelvis (trousers) joining the thighs
    hips_mid = 0.5 * (g("left_hip") + g("right_hip"))
    c = 0.5 * (hips_mid + pelvis) + 0.0 * up
    half = np.array([max(0.15, 0.5 * np.linalg.norm(g("left_hip") - g("right_hip")) + 0.075), 0.105, 0.11])
    Ap = np.stack([lat / half[0], fwd / half[1], up / half[2]])
    prims.append(Primitive("ellipsoid", PART_ID["torso"], M_TROUSERS, np.zeros(3), np.zeros(3), 1.0, 1.0, Ap, c))
    # head: ellipsoid whose top is the head joint (crown)
    head = g("head")
    hup = _unit(head - neck)
    hf = fwd - hup * (fwd @ hup)
    hf = _unit(hf) if np.linalg.norm(hf) > 1e-6 else _unit(np.cross(lat, hup))
    hl = np.cross(hup, hf)
    ax = (0.085, 0.10, 0.12)
    hc = head - (ax[2] - 0.01) * hup + 0.012 * hf  # crown 1 cm inside the skull's top
    Ah = np.stack([hl / ax[0], hf / ax[1], hup / ax[2]])
    prims.append(Primitive("ellipsoid", PART_ID["head"], M_HEAD, np.zeros(3), np.zeros(3), 1.0, 1.0, Ah, hc))
    # neck: from the neck joint to under the chin
    chin = neck + 0.11 * hup + 0.005 * hf
    prims.append(_cone("neck", M_SKIN, neck - 0.01 * hup, chin, 0.05, 0.048))
    return prims


# ----------------------------------------------------------------------------------------
# ray casting kernels (rays from the origin, unit directions d (N, 3), local space)
# ----------------------------------------------------------------------------------------
def _hit_sphere(ro, rd, c, r):
    """Nearest hit t (N,) of rays ro + t rd (rd unit, (N,3)) with a sphere; inf on a miss."""
    oc = ro - c
    b = rd @ oc
    cc = oc @ oc - r * r
    h = b * b - cc
    t = np.full(rd.shape[0], np.inf)
    ok = h >= 0
    t[ok] = -b[ok] - np.sqrt(h[ok])
    t[t < 0] = np.inf
    return t


def _hit_round_cone(ro, rd, pa, pb, ra, rb):
    """Nearest hit t (N,) of rays (ro (3,), rd unit (N, 3)) with a round cone; inf on a miss.

    After Inigo Quilez's analytic round-cone intersector. Requires |ra - rb| < |pb - pa|.
    """
    ba = pb - pa
    oa = ro - pa
    ob = ro - pb
    rr = ra - rb
    m0 = ba @ ba
    m1 = ba @ oa
    m2 = rd @ ba
    m3 = rd @ oa
    m5 = oa @ oa
    m6 = rd @ ob
    m7 = ob @ ob
    n = rd.shape[0]
    t_out = np.full(n, np.inf)
    if m0 < 1e-12:  # degenerate: a sphere
        return _hit_sphere(ro, rd, pa, max(ra, rb))
    d2 = m0 - rr * rr
    k2 = d2 - m2 * m2
    k1 = d2 * m3 - m1 * m2 + m2 * rr * ra
    k0 = d2 * m5 - m1 * m1 + m1 * rr * ra * 2.0 - m0 * ra * ra
    h = k1 * k1 - k0 * k2
    ok = h >= 0
    if not ok.any():
        return t_out
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-np.sqrt(np.where(ok, h, 0.0)) - k1) / k2
    y = m1 - ra * rr + t * m2
    body = ok & (y > 0) & (y < d2) & np.isfinite(t)
    t_out[body] = t[body]
    rest = ok & ~body
    if rest.any():
        h1 = m3 * m3 - m5 + ra * ra
        h2 = m6 * m6 - m7 + rb * rb
        t1 = np.where(rest & (h1 > 0), -m3 - np.sqrt(np.maximum(h1, 0)), np.inf)
        t2 = np.where(rest & (h2 > 0), -m6 - np.sqrt(np.maximum(h2, 0)), np.inf)
        t_out[rest] = np.minimum(t1, t2)[rest]
    t_out[t_out < 0] = np.inf
    return t_out


def _cone_normal(p, pa, pb, ra, rb):
    """Outward normals (N, 3) of a round cone at surface points p (N, 3)."""
    ba = pb - pa
    L = np.linalg.norm(ba)
    u = ba / L
    s = (p - pa) @ u
    q = p - pa - s[:, None] * u
    r = np.linalg.norm(q, axis=1)
    sin_a = (ra - rb) / L
    cos_a = np.sqrt(max(1 - sin_a * sin_a, 0.0))
    # tangent point along the axis offset
    s_a = sin_a * ra
    s_b = L + sin_a * rb
    radial = q / np.maximum(r, 1e-12)[:, None]
    n_side = cos_a * radial + sin_a * u
    n = n_side.copy()
    sa = s < s_a - 0.0
    if sa.any():
        n[sa] = (p[sa] - pa) / ra
    sb = s > s_b
    if sb.any():
        n[sb] = (p[sb] - pb) / rb
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


# ----------------------------------------------------------------------------------------
# camera rays
# ----------------------------------------------------------------------------------------
_RAY_CACHE: dict = {}


def _camera_key(camera: Camera):
    return (camera.K.tobytes(), camera.dist.tobytes(), camera.size)


def _normalised_grid(camera: Camera) -> np.ndarray | None:
    """(H, W, 2) float32 undistorted normalised coordinates of every pixel (distorted cameras only)."""
    if not camera.has_distortion:
        return None
    key = _camera_key(camera)
    grid = _RAY_CACHE.get(key)
    if grid is None:
        w, h = camera.size
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pts = np.stack([u.ravel(), v.ravel()], 1).reshape(-1, 1, 2)
        xn = cv2.undistortPoints(pts, camera.K, camera.dist).reshape(-1, 2)
        # refine so that camera.distort(xn) reproduces the pixel (cv2 stops after a few iterations)
        K = camera.K
        yd = (pts[:, 0, 1] - K[1, 2]) / K[1, 1]
        xd = (pts[:, 0, 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
        target = np.stack([xd, yd], 1)
        for _ in range(8):
            xn = xn - (camera.distort(xn) - target)
        grid = xn.reshape(h, w, 2).astype(np.float32)
        if len(_RAY_CACHE) > 16:
            _RAY_CACHE.clear()
        _RAY_CACHE[key] = grid
    return grid


def _rays(camera: Camera, box) -> np.ndarray:
    """Unit ray directions (h*w, 3) in the camera frame for pixel box (u0, v0, u1, v1), exclusive."""
    u0, v0, u1, v1 = box
    grid = _normalised_grid(camera)
    if grid is None:
        K = camera.K
        y = (np.arange(v0, v1) - K[1, 2]) / K[1, 1]
        x = (np.arange(u0, u1)[None, :] - K[0, 2] - K[0, 1] * y[:, None]) / K[0, 0]
        X = x
        Y = np.broadcast_to(y[:, None], X.shape)
    else:
        g = grid[v0:v1, u0:u1].astype(np.float64)
        X, Y = g[..., 0], g[..., 1]
    d = np.stack([X, Y, np.ones_like(X)], -1).reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d


def _bbox(camera: Camera, pts_cam: np.ndarray, margin: int = 3):
    """Pixel box (u0, v0, u1, v1) (clipped, exclusive ends) covering camera-frame points, or None."""
    w, h = camera.size
    z = pts_cam[:, 2]
    if np.all(z <= 1e-3):
        return None
    if np.any(z <= 1e-3):
        return (0, 0, w, h)
    xn = pts_cam[:, :2] / z[:, None]
    xd = camera.distort(xn)
    K = camera.K
    u = K[0, 0] * xd[:, 0] + K[0, 1] * xd[:, 1] + K[0, 2]
    v = K[1, 1] * xd[:, 1] + K[1, 2]
    u0 = max(int(np.floor(u.min())) - margin, 0)
    v0 = max(int(np.floor(v.min())) - margin, 0)
    u1 = min(int(np.ceil(u.max())) + margin + 1, w)
    v1 = min(int(np.ceil(v.max())) + margin + 1, h)
    if u0 >= u1 or v0 >= v1:
        return None
    return (u0, v0, u1, v1)


_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)


def _local_to_camera(prim: Primitive, camera: Camera):
    """Linear map M (3,3) and offset o (3,) with p_local = M @ x_cam + o."""
    # x_world = R^T (x_cam - t);  p_local = A (x_world - origin)
    M = prim.A @ camera.R.T
    o = -M @ camera.t - prim.A @ prim.origin
    return M, o


def _prim_bbox_points(prim: Primitive) -> np.ndarray:
    """(8, 3) corners of a local-space box enclosing the primitive."""
    if prim.kind == "ellipsoid":
        lo = prim.a - prim.ra
        hi = prim.a + prim.ra
    else:
        lo = np.minimum(prim.a - prim.ra, prim.b - prim.rb)
        hi = np.maximum(prim.a + prim.ra, prim.b + prim.rb)
    c, hw = (lo + hi) / 2, (hi - lo) / 2
    return c + _CORNERS * hw


# ----------------------------------------------------------------------------------------
# background
# ----------------------------------------------------------------------------------------
def _floor_hits(camera: Camera, d: np.ndarray):
    """World points (N, 3) where camera-frame rays d (N, 3) meet the floor z = 0, and a mask."""
    r3 = camera.R[:, 2]  # world z of a camera-frame vector: r3 . x_cam  (since R^T row 2 = R[:, 2])
    C = camera.center
    dz = d @ r3
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -C[2] / dz
    ok = (dz < -1e-6) & (s > 0)
    dw = d @ camera.R  # world directions
    P = C + np.where(ok, s, 0.0)[:, None] * dw
    return P, ok


def background_plate(camera: Camera, appearance: Appearance | None = None, rng: np.random.Generator | None = None) -> np.ndarray:
    """The empty studio seen by ``camera``: (H, W, 3) uint8 RGB, without sensor noise.

    A blue wall and a slightly lighter blue floor (z = 0, radius 6 m around the origin), with a
    soft falloff towards the back and lens vignetting. ``rng`` adds a faint fixed pattern (the
    texture of the backdrop); pass None for a smooth plate.
    """
    ap = appearance or Appearance()
    w, h = camera.size
    step = 4  # the plate is smooth: shade a coarse grid of pixels, then interpolate
    us, vs = np.arange(0, w, step), np.arange(0, h, step)
    grid = _normalised_grid(camera)
    if grid is None:
        K = camera.K
        y = (vs - K[1, 2]) / K[1, 1]
        X = (us[None, :] - K[0, 2] - K[0, 1] * y[:, None]) / K[0, 0]
        Y = np.broadcast_to(y[:, None], X.shape)
    else:
        g = grid[::step, ::step].astype(np.float64)
        X, Y = g[..., 0], g[..., 1]
    d = np.stack([X, Y, np.ones_like(X)], -1).reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    P, on_floor = _floor_hits(camera, d)
    rad = np.linalg.norm(P[:, :2], axis=1)
    floor_w = np.where(on_floor, np.clip((6.0 - rad) / 1.0, 0.0, 1.0), 0.0)
    wall = np.asarray(ap.wall, float)
    floor = np.asarray(ap.floor, float)
    # wall brightness: a bit darker higher up (lights point down)
    elev = (d @ camera.R)[:, 2]
    wall_gain = 1.0 - 0.25 * np.clip(elev, 0, 1)
    floor_gain = 1.0 - 0.18 * np.clip(rad / 6.0, 0, 1)
    col = (1 - floor_w)[:, None] * (wall * wall_gain[:, None]) + floor_w[:, None] * (floor * floor_gain[:, None])
    img = cv2.resize(col.reshape(vs.size, us.size, 3).astype(np.float32), (us.size * step, vs.size * step),
                     interpolation=cv2.INTER_LINEAR)[:h, :w]
    # vignetting (cos^4-like falloff from the principal point)
    K = camera.K
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - K[0, 2]) ** 2 + (yy - K[1, 2]) ** 2) / (0.5 * np.hypot(w, h)) ** 2
    vig = 1.0 - 0.28 * r2
    img = img * vig[..., None]
    if rng is not None:
        tex = rng.normal(0.0, 1.0, (h // 8 + 1, w // 8 + 1)).astype(np.float32)
        tex = cv2.resize(cv2.GaussianBlur(tex, (0, 0), 1.5), (w, h), interpolation=cv2.INTER_LINEAR)
        img = img * (1.0 + 0.02 * tex[..., None])
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


_NOISE_BANK: dict = {}


#: Noise of an image of ``n`` values starts at an offset drawn from [0, NOISE_OFFSETS).
NOISE_OFFSETS = 2_000_003


def _noise_bank(n: int, sigma: float) -> np.ndarray:
    """A fixed bank of int16 Gaussian noise, at least ``n + NOISE_OFFSETS`` values long. Banks
    of any length share their first values (one seeded stream), so what an image gets does not
    depend on the images rendered before it in the process."""
    key = round(float(sigma), 4)
    bank = _NOISE_BANK.get(key)
    if bank is None or bank.size < n + NOISE_OFFSETS:
        g = np.random.default_rng(12345)
        size = n + NOISE_OFFSETS
        bank = np.rint(g.normal(0.0, sigma, size)).astype(np.int16)
        _NOISE_BANK.clear()
        _NOISE_BANK[key] = bank
    return bank


def _shadow(camera: Camera, joints: np.ndarray, ap: Appearance, out: np.ndarray) -> None:
    """Darken the floor under the person in ``out`` (H, W, 3) int16, in place."""
    J = np.asarray(joints, float)
    feet = J[[JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"]]]
    centre = J[JOINT_INDEX["pelvis"]].copy()
    # blob in floor coordinates: an ellipse around the pelvis and both feet
    blobs = [(centre[:2], 0.32, 0.55), (feet[0, :2], 0.14, 0.6), (feet[1, :2], 0.14, 0.6)]
    lo = np.min([b[0] - 2.2 * b[1] for b in blobs], axis=0)
    hi = np.max([b[0] + 2.2 * b[1] for b in blobs], axis=0)
    corners = np.array([[x, y, 0.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
    box = _bbox(camera, camera.to_camera(corners), margin=2)
    if box is None:
        return
    u0, v0, u1, v1 = box
    d = _rays(camera, box)
    P, ok = _floor_hits(camera, d)
    dark = np.zeros(d.shape[0])
    for c, s, a in blobs:
        r2 = np.sum((P[:, :2] - c) ** 2, axis=1) / (s * s)
        dark = np.maximum(dark, a * np.exp(-0.5 * r2))
    dark = np.where(ok, dark, 0.0) * ap.shadow_strength / 0.6
    gain = (1.0 - dark).reshape(v1 - v0, u1 - u0, 1)
    sub = out[v0:v1, u0:u1]
    sub[...] = np.rint(sub * gain).astype(np.int16)


# ----------------------------------------------------------------------------------------
# rendering
# ----------------------------------------------------------------------------------------
_LIGHT = _unit([0.25, -0.35, 1.0])  # towards the light: above, a little to the front


def _material_colour(mat: int, ap: Appearance) -> np.ndarray:
    return np.asarray({M_SKIN: ap.skin_rgb, M_SHIRT: ap.shirt, M_TROUSERS: ap.trousers, M_SHOES: ap.shoes,
                       M_HAIR: ap.hair}[mat], float)


def render_view(joints: np.ndarray, camera: Camera, appearance: Appearance | None = None,
                rng: np.random.Generator | None = None, background: np.ndarray | None = None) -> Rendered:
    """Render the body with joints (15, 3) (metres, world) seen by ``camera``.

    Parameters
    ----------
    joints : (15, 3) joint positions in :data:`mvpose.skeleton.JOINTS` order, metres.
    camera : the camera (its size sets the image size; distortion is honoured).
    appearance : colours and clothing; default :class:`Appearance`.
    rng : source of the sensor noise (its offset in a fixed noise bank); None = no noise.
    background : (H, W, 3) uint8 RGB plate; by default :func:`background_plate` (slow: pass a
        precomputed plate when rendering many frames).

    Returns
    -------
    Rendered with image (H, W, 3) uint8 RGB, silhouette (H, W) bool, parts (H, W) uint8,
    skin (H, W) bool.
    """
    ap = appearance or Appearance()
    return render_primitives(body_primitives(joints, ap), camera, ap, rng, background, shadow_joints=joints)


def render_primitives(prims: list[Primitive], camera: Camera, appearance: Appearance | None = None,
                      rng: np.random.Generator | None = None, background: np.ndarray | None = None,
                      shadow_joints: np.ndarray | None = None) -> Rendered:
    """Ray cast a list of :class:`Primitive` (nearest hit wins) over a background plate.

    ``shadow_joints`` (15, 3), when given, casts the soft floor shadow of a person standing there.
    Returns a :class:`Rendered` like :func:`render_view`.
    """
    ap = appearance or Appearance()
    w, h = camera.size
    if background is None:
        background = background_plate(camera, ap, None)
    if background.shape != (h, w, 3):
        raise ValueError(f"background plate has shape {background.shape}, camera {camera.name} needs {(h, w, 3)}")
    Rt = camera.R
    light_cam = Rt @ _LIGHT
    # per-primitive boxes
    entries = []
    for pr in prims:
        M, o = _local_to_camera(pr, camera)
        Minv = np.linalg.inv(M)
        corners_cam = (_prim_bbox_points(pr) - o) @ Minv.T
        box = _bbox(camera, corners_cam)
        if box is not None:
            entries.append((pr, M, o, box))
    sil = np.zeros((h, w), bool)
    parts = np.zeros((h, w), np.uint8)
    skin = np.zeros((h, w), bool)
    img = background.astype(np.int16)
    if entries:
        U0 = min(e[3][0] for e in entries)
        V0 = min(e[3][1] for e in entries)
        U1 = max(e[3][2] for e in entries)
        V1 = max(e[3][3] for e in entries)
        bw, bh = U1 - U0, V1 - V0
        zbuf = np.full(bh * bw, np.inf)
        pbuf = np.zeros(bh * bw, np.uint8)
        sbuf = np.zeros(bh * bw, bool)
        cbuf = np.zeros((bh * bw, 3))
        for pr, M, o, (u0, v0, u1, v1) in entries:
            d = _rays(camera, (u0, v0, u1, v1))
            rdl = d @ M.T
            L = np.linalg.norm(rdl, axis=1)
            rdl /= L[:, None]
            if pr.kind == "ellipsoid":
                tl = _hit_sphere(o, rdl, pr.a, pr.ra)
            else:
                tl = _hit_round_cone(o, rdl, pr.a, pr.b, pr.ra, pr.rb)
            t = tl / L
            # indices into the union buffer
            ys, xs = np.divmod(np.arange(d.shape[0]), u1 - u0)
            idx = (ys + (v0 - V0)) * bw + xs + (u0 - U0)
            win = np.isfinite(t) & (t < zbuf[idx])
            if not win.any():
                continue
            ii = idx[win]
            zbuf[ii] = t[win]
            pl = o + tl[win, None] * rdl[win]  # local hit points
            if pr.kind == "ellipsoid":
                nl = pl - pr.a
            else:
                nl = _cone_normal(pl, pr.a, pr.b, pr.ra, pr.rb)
            n_cam = nl @ M  # inverse-transpose of p_local = M x: n_cam = M^T n_local
            n_cam /= np.maximum(np.linalg.norm(n_cam, axis=1, keepdims=True), 1e-12)
            dv = d[win]
            lam = np.clip(n_cam @ light_cam, 0, None)
            fill = np.clip(-(n_cam * dv).sum(1), 0, None)
            shade = 0.38 + 0.5 * lam + 0.22 * fill
            if pr.material == M_HEAD:
                # hair on the top and back: local coords (lat, fwd, up) on the unit sphere
                q = pl - pr.a
                hair = (q[:, 2] - 0.8 * q[:, 1]) > 0.25
                col = np.where(hair[:, None], _material_colour(M_HAIR, ap), _material_colour(M_SKIN, ap))
                part = np.where(hair, PART_ID["hair"], PART_ID["head"]).astype(np.uint8)
                is_skin = ~hair
            else:
                col = np.broadcast_to(_material_colour(pr.material, ap), (ii.size, 3))
                part = pr.part
                is_skin = pr.material == M_SKIN
            cbuf[ii] = col * shade[:, None]
            pbuf[ii] = part
            sbuf[ii] = is_skin
        hitmask = np.isfinite(zbuf).reshape(bh, bw)
        sil[V0:V1, U0:U1] = hitmask
        parts[V0:V1, U0:U1] = pbuf.reshape(bh, bw)
        skin[V0:V1, U0:U1] = sbuf.reshape(bh, bw)
        if shadow_joints is not None:
            _shadow(camera, shadow_joints, ap, img)
        sub = img[V0:V1, U0:U1]
        body = np.clip(np.rint(cbuf.reshape(bh, bw, 3)), 0, 255).astype(np.int16)
        sub[hitmask] = body[hitmask]
    elif shadow_joints is not None:
        _shadow(camera, shadow_joints, ap, img)
    if rng is not None and ap.noise > 0:
        n = h * w * 3
        bank = _noise_bank(n, ap.noise)
        off = int(rng.integers(0, NOISE_OFFSETS))
        img += bank[off: off + n].reshape(h, w, 3)
    np.clip(img, 0, 255, out=img)
    return Rendered(img.astype(np.uint8), sil, parts, skin)
