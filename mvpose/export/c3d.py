"""C3D files (Vicon, Visual3D, Mokka, OpenSim's C3D adapter), written with ezc3d.

The 15 joints are C3D points labelled with the joint names (``POINT:LABELS``), in millimetres
(``POINT:UNITS`` = ``mm``, the unit biomechanics tools expect), in the world frame as it is
(right-handed, **Z up**, the floor at z = 0: the usual laboratory frame of C3D files), at the
frame rate of the capture (``POINT:RATE``). Rows are evenly spaced
(:meth:`mvpose.export.motion.Motion.regular`); a frame that was not fitted is written as an
invalid point (residual -1, coordinates NaN), which the readers show as a gap. Each point's
description (``POINT:DESCRIPTIONS``) says which joints the file holds (:attr:`Motion.holds`: the
filtered take or the per-frame fit).
"""
from __future__ import annotations

import os

import numpy as np

from ..errors import MvposeError
from ..io.atomic import atomic_path
from ..skeleton import JOINTS
from .motion import Motion

UNITS = "mm"
_SCALE = 1000.0  # metres -> millimetres


def _ezc3d():
    try:
        import ezc3d
    except ImportError:
        raise MvposeError("writing C3D needs ezc3d: pip install ezc3d (or pip install 'mvpose[exports]')") from None
    return ezc3d


def write_c3d(path: str | os.PathLike, motion: Motion) -> None:
    """Write the joints of ``motion`` as a C3D file at ``path`` (atomically)."""
    m = motion.regular()
    if len(m) == 0:
        raise MvposeError(f"{path}: no fitted frames to write")
    ezc3d = _ezc3d()
    c = ezc3d.c3d()
    P = c["parameters"]["POINT"]
    P["RATE"]["value"] = [float(m.rate)]
    P["LABELS"]["value"] = tuple(JOINTS)
    P["DESCRIPTIONS"]["value"] = tuple(f"mvpose joint {j}" + (f": {m.holds}" if m.holds else "") for j in JOINTS)
    P["UNITS"]["value"] = [UNITS]
    T, n = len(m), len(JOINTS)
    pts = np.ones((4, n, T))
    pts[:3] = np.transpose(m.joints, (2, 1, 0)) * _SCALE  # (3, n, T)
    missing = ~np.all(np.isfinite(pts[:3]), axis=0)  # (n, T)
    pts[:3, missing] = np.nan
    c["data"]["points"] = pts
    res = np.zeros((1, n, T))
    res[0, missing] = -1.0
    c["data"]["meta_points"]["residuals"] = res
    c.add_parameter("MANUFACTURER", "SOFTWARE", "mvpose")
    c.add_parameter("TRIAL", "CAMERA_RATE", [float(m.rate)])
    with atomic_path(path, suffix=".c3d") as tmp:
        c.write(str(tmp))


def c3d_descriptions(path: str | os.PathLike) -> list[str]:
    """The points' descriptions (``POINT:DESCRIPTIONS``) of a C3D file."""
    c = _ezc3d().c3d(str(path))
    return [str(d).strip() for d in c["parameters"]["POINT"]["DESCRIPTIONS"]["value"]]


def read_c3d(path: str | os.PathLike) -> tuple[list[str], np.ndarray, float]:
    """(labels, points (T, M, 3) metres, rate) of a C3D file, read with ezc3d."""
    ezc3d = _ezc3d()
    c = ezc3d.c3d(str(path))
    P = c["parameters"]["POINT"]
    unit = (P.get("UNITS", {}).get("value") or ["mm"])[0].strip()
    scale = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}.get(unit, 1e-3)
    pts = np.transpose(c["data"]["points"][:3], (2, 1, 0)) * scale
    return list(P["LABELS"]["value"]), pts, float(P["RATE"]["value"][0])
