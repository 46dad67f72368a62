"""The synthetic studio's camera rig: cameras on a circle around the capture volume (i3DPost-like).

World frame of :mod:`mvpose.skeleton` (Z up, metres). Camera ``k`` (1-based) sits at azimuth
``start_angle + (k - 1) * 360 / n`` degrees (counter-clockwise from +X), at ``radius`` from the
Z axis and ``height`` above the floor, looking at ``(0, 0, target_height)``. The default start
angle of 20 degrees keeps the walking direction (world Y) off every camera's optical axis.
"""
from __future__ import annotations

import numpy as np

from ..cameras import Camera, Rig

#: The paper's three views (i3DPost cameras 3, 5 and 7), 90 degrees apart.
DEFAULT_CAMERAS: tuple[str, ...] = ("cam3", "cam5", "cam7")

#: The capture volume the default focal length keeps in view: x half width, y half length,
#: height (metres). The shipped walk travels ~4.3 m along Y (centred, joints within |y| < 2.34 m);
#: joints within |x| < 0.31 m; a person up to 1.9 m tall.
WALK_VOLUME = (0.45, 1.6, 1.9)


def volume_points(volume=WALK_VOLUME, n: int = 9) -> np.ndarray:
    """(N, 3) points on the surface of the box ``|x| <= a, |y| <= b, 0 <= z <= h``."""
    a, b, h = volume
    xs, ys, zs = np.linspace(-a, a, n), np.linspace(-b, b, 4 * n), np.linspace(0.0, h, n)
    X, Y, Z = np.meshgrid(xs, ys, zs, indexing="ij")
    P = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)
    on = (np.isclose(np.abs(P[:, 0]), a) | np.isclose(np.abs(P[:, 1]), b) | np.isclose(P[:, 2], 0) | np.isclose(P[:, 2], h))
    return P[on]


def _fitting_focal(positions, target, size, points, margin: float) -> float:
    """Largest focal length (pixels) for which ``points`` project inside every image with ``margin``."""
    w, h = size
    half_w, half_h = (w - 1) / 2 - margin * w, (h - 1) / 2 - margin * h
    f = np.inf
    for c in positions:
        cam = Camera.look_at("tmp", c, target, 1.0, size)
        Xc = cam.to_camera(points)
        z = Xc[:, 2]
        if np.any(z <= 0.05):
            raise ValueError("the capture volume reaches behind a camera; increase the radius")
        fx = half_w / np.max(np.abs(Xc[:, 0] / z))
        fy = half_h / np.max(np.abs(Xc[:, 1] / z))
        f = min(f, fx, fy)
    return float(f)


def studio_rig(n_cameras: int = 8, radius: float = 4.0, height: float = 1.7, size: tuple[int, int] = (1920, 1080),
               target_height: float = 0.95, focal: float | None = None, dist=(), start_angle: float = 20.0,
               volume=WALK_VOLUME, margin: float = 0.03) -> Rig:
    """Cameras ``cam1..camN`` evenly spaced on a circle, all looking at the volume centre.

    Parameters
    ----------
    n_cameras : number of cameras N (>= 1), 360/N degrees apart.
    radius : distance of the camera centres from the world Z axis, metres.
    height : camera height above the floor, metres.
    size : image (width, height), pixels.
    target_height : height of the point all cameras look at, metres.
    focal : focal length in pixels; by default the largest one (shared by all cameras) that keeps
        ``volume`` inside every image with a ``margin`` (fraction of the image size) on each side.
    dist : OpenCV distortion coefficients (k1, k2, p1, p2[, k3]) for all cameras; empty = none.
    start_angle : azimuth of cam1, degrees counter-clockwise from +X.
    volume : (x half width, y half length, height) of the box to keep in view, metres.

    Returns
    -------
    Rig
    """
    n = int(n_cameras)
    if n < 1:
        raise ValueError("need at least one camera")
    az = np.deg2rad(start_angle + 360.0 * np.arange(n) / n)
    positions = np.stack([radius * np.cos(az), radius * np.sin(az), np.full(n, float(height))], 1)
    target = np.array([0.0, 0.0, target_height])
    if focal is None:
        focal = _fitting_focal(positions, target, size, volume_points(volume), margin)
        # barrel / pincushion distortion moves the corners; shrink a little to stay safe
        d = np.asarray(dist, float).ravel()
        if d.size and np.any(d != 0):
            focal *= 1.0 / (1.0 + 0.5 * abs(d[0]) + 0.5 * abs(d[1] if d.size > 1 else 0.0))
    cams = tuple(Camera.look_at(f"cam{k + 1}", positions[k], target, float(focal), size, dist=dist) for k in range(n))
    return Rig(cams, {"source": "mvpose synthetic studio", "radius": float(radius), "height": float(height)})
