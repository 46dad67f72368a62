"""Cameras and rigs (OpenCV conventions, metres).

A :class:`Camera` maps world points to pixels: ``x_cam = R @ X + t`` (world to camera), then
pinhole projection with OpenCV's distortion model (k1, k2, p1, p2[, k3[, k4, k5, k6]]) and the
intrinsic matrix ``K``. Pixel coordinates follow OpenCV: (0, 0) is the centre of the top-left
pixel, x right, y down. A :class:`Rig` carries all cameras of a capture and triangulates.

The calibration files they are read from and written to are :mod:`mvpose.io.calibration`'s.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from typing import Sequence

import cv2
import numpy as np

from .errors import CalibrationError

@dataclass(frozen=True, eq=False)
class Camera:
    """One calibrated camera.

    name: identifier (maps to the image folder or video of this camera).
    K: (3, 3) intrinsic matrix, pixels. dist: distortion coefficients (0, 4, 5 or 8 values).
    R: (3, 3) world-to-camera rotation. t: (3,) world-to-camera translation, metres.
    size: (width, height) of the image in pixels.
    """

    name: str
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: tuple[int, int]

    def __post_init__(self):
        object.__setattr__(self, "K", np.asarray(self.K, float).reshape(3, 3))
        d = np.asarray(self.dist, float).ravel()
        if d.size not in (0, 4, 5, 8):
            raise ValueError(f"camera {self.name}: expected 0, 4, 5 or 8 distortion coefficients, got {d.size}")
        object.__setattr__(self, "dist", d)
        object.__setattr__(self, "R", np.asarray(self.R, float).reshape(3, 3))
        object.__setattr__(self, "t", np.asarray(self.t, float).reshape(3))
        object.__setattr__(self, "size", (int(self.size[0]), int(self.size[1])))

    # -- geometry ---------------------------------------------------------------------------
    @property
    def width(self) -> int:
        return self.size[0]

    @property
    def height(self) -> int:
        return self.size[1]

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world coordinates, metres."""
        return -self.R.T @ self.t

    @property
    def rvec(self) -> np.ndarray:
        """World-to-camera rotation as a Rodrigues vector."""
        return cv2.Rodrigues(self.R)[0].ravel()

    @property
    def P(self) -> np.ndarray:
        """(3, 4) projection matrix ``K [R | t]`` (ignores distortion)."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    @property
    def has_distortion(self) -> bool:
        return bool(self.dist.size and np.any(self.dist != 0))

    def to_camera(self, X: np.ndarray) -> np.ndarray:
        """World points (..., 3) in camera coordinates (..., 3)."""
        X = np.asarray(X, float)
        return X @ self.R.T + self.t

    def distort(self, xn: np.ndarray) -> np.ndarray:
        """Apply the distortion model to normalised image coordinates (..., 2)."""
        if not self.has_distortion:
            return xn
        d = np.zeros(8)
        d[: self.dist.size] = self.dist
        k1, k2, p1, p2, k3, k4, k5, k6 = d
        x, y = xn[..., 0], xn[..., 1]
        r2 = x * x + y * y
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def project(self, X: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) of world points (..., 3), with lens distortion.

        Points behind the camera come out as NaN.
        """
        Xc = self.to_camera(X)
        z = Xc[..., 2:3]
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = Xc[..., :2] / z
        xn = np.where(z > 1e-9, xn, np.nan)
        xd = self.distort(xn)
        K = self.K
        u = K[0, 0] * xd[..., 0] + K[0, 1] * xd[..., 1] + K[0, 2]
        v = K[1, 1] * xd[..., 1] + K[1, 2]
        return np.stack([u, v], axis=-1)

    def depth(self, X: np.ndarray) -> np.ndarray:
        """Depth (camera z, metres) of world points (..., 3)."""
        return self.to_camera(X)[..., 2]

    def undistort_points(self, uv: np.ndarray) -> np.ndarray:
        """Normalised, undistorted image coordinates (N, 2) of pixels (N, 2)."""
        uv = np.asarray(uv, float).reshape(-1, 1, 2)
        if uv.shape[0] == 0:
            return np.zeros((0, 2))
        d = self.dist if self.dist.size else None
        return cv2.undistortPoints(uv, self.K, d).reshape(-1, 2)

    def ray(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The ray of pixels (N, 2): origin (3,) (camera centre) and unit directions (N, 3), world."""
        xn = self.undistort_points(uv)
        dirs_cam = np.hstack([xn, np.ones((xn.shape[0], 1))])
        dirs = dirs_cam @ self.R  # R.T @ d for each row
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        return self.center, dirs

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Boolean mask of pixels (..., 2) inside the image (finite and within ``margin``)."""
        u, v = uv[..., 0], uv[..., 1]
        w, h = self.size
        with np.errstate(invalid="ignore"):
            return (u >= -0.5 + margin) & (u <= w - 0.5 - margin) & (v >= -0.5 + margin) & (v <= h - 0.5 - margin)

    def scaled(self, factor: float) -> "Camera":
        """The same camera for an image resized by ``factor`` (e.g. 0.5 for half size)."""
        S = np.diag([factor, factor, 1.0])
        K = S @ self.K
        # keep pixel-centre convention: u' = f*(u + 0.5) - 0.5
        K[0, 2] = factor * (self.K[0, 2] + 0.5) - 0.5
        K[1, 2] = factor * (self.K[1, 2] + 0.5) - 0.5
        size = (int(round(self.size[0] * factor)), int(round(self.size[1] * factor)))
        return replace(self, K=K, size=size)

    @staticmethod
    def look_at(name: str, position, target, f: float, size: tuple[int, int], up=(0.0, 0.0, 1.0), dist=()) -> "Camera":
        """A camera at ``position`` looking at ``target`` (world, Z up), focal length ``f`` pixels."""
        c = np.asarray(position, float)
        z = np.asarray(target, float) - c
        z /= np.linalg.norm(z)
        x = np.cross(z, np.asarray(up, float))
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])  # rows: camera axes in world
        t = -R @ c
        w, h = size
        K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
        return Camera(name, K, np.asarray(dist, float), R, t, size)


@dataclass(frozen=True, eq=False)
class Rig:
    """All cameras of one capture, in a fixed order."""

    cameras: tuple[Camera, ...]
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "cameras", tuple(self.cameras))
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise CalibrationError(f"duplicate camera names in rig: {names}")

    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self):
        return iter(self.cameras)

    def __getitem__(self, key: int | str) -> Camera:
        if isinstance(key, str):
            for c in self.cameras:
                if c.name == key:
                    return c
            raise KeyError(f"no camera named {key!r} (have {', '.join(self.names)})")
        return self.cameras[key]

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def select(self, names: Sequence[str]) -> "Rig":
        """The sub-rig of the named cameras, in the order given."""
        missing = [n for n in names if n not in self.names]
        if missing:
            raise CalibrationError(f"unknown camera(s) {', '.join(missing)}; the calibration has {', '.join(self.names)}")
        return Rig(tuple(self[n] for n in names), dict(self.metadata))

    def project(self, X: np.ndarray) -> np.ndarray:
        """Pixels (C, ..., 2) of world points (..., 3) in every camera."""
        return np.stack([c.project(X) for c in self.cameras])

    def triangulate(self, uv: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
        """Linear (DLT) triangulation of N points seen in the C views.

        uv: (C, N, 2) pixels (distorted, as measured); NaN or ``valid == False`` marks a view
        that does not see a point. Returns (N, 3) world points; NaN where fewer than two views
        see a point.
        """
        uv = np.asarray(uv, float)
        if uv.ndim == 2:
            uv = uv[:, None, :]
        C, N, _ = uv.shape
        if C != len(self.cameras):
            raise ValueError(f"got points for {C} views, rig has {len(self.cameras)}")
        ok = np.all(np.isfinite(uv), axis=-1)
        if valid is not None:
            ok &= np.asarray(valid, bool).reshape(C, N)
        xn = np.full((C, N, 2), np.nan)
        for c, cam in enumerate(self.cameras):
            if ok[c].any():
                xn[c, ok[c]] = cam.undistort_points(uv[c, ok[c]])
        out = np.full((N, 3), np.nan)
        for n in range(N):
            rows = []
            for c, cam in enumerate(self.cameras):
                if not ok[c, n]:
                    continue
                P = np.hstack([cam.R, cam.t[:, None]])
                x, y = xn[c, n]
                rows.append(x * P[2] - P[0])
                rows.append(y * P[2] - P[1])
            if len(rows) < 4:
                continue
            A = np.asarray(rows)
            _, _, vt = np.linalg.svd(A)
            h = vt[-1]
            if abs(h[3]) > 1e-12:
                out[n] = h[:3] / h[3]
        return out

    def reprojection_error(self, X: np.ndarray, uv: np.ndarray) -> np.ndarray:
        """Pixel distance (C, N) between projections of X (N, 3) and measured uv (C, N, 2)."""
        return np.linalg.norm(self.project(X) - uv, axis=-1)

    def spread(self) -> float:
        """Largest distance between two camera centres, metres."""
        cs = np.array([c.center for c in self.cameras])
        return float(np.max(np.linalg.norm(cs[:, None] - cs[None], axis=-1))) if len(cs) > 1 else 0.0


# ------------------------------------------------------------------------------------------
# Calibration files
# ------------------------------------------------------------------------------------------
def check_units(rig: Rig, path: str | os.PathLike = "calibration") -> None:
    """Reject rigs whose camera centres are implausibly far apart (millimetres read as metres)."""
    spread = rig.spread()
    if spread > 100.0:
        raise CalibrationError(
            f"{path}: camera centres lie {spread:.0f} units apart; translations look like millimetres, "
            "but mvpose expects metres (divide them by 1000)"
        )
