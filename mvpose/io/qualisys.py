"""Qualisys calibrations (``*.qca.txt``, XML), converted the way Pose2Sim does.

Per ``<camera>`` (Pose2Sim's ``read_qca`` / ``calib_qca_fun``):

* image size from ``fov_video``: (right - left + 1, bottom - top + 1), the sensor window;
* focal lengths, principal point and distortion (k1, k2, p1, p2): the ``intrinsic``
  attributes divided by 64, the principal point then less ``fov_video`` left / top;
* ``transform``: r11..r33 read row by row and transposed, x, y, z in millimetres / 1000, is the
  camera-to-world pose; world-to-camera is R = r^T, t = -R T;
* every camera is then turned by pi about its own x axis (R <- Rx R, t <- Rx t, Rx = diag(1, -1, -1)).

The camera's name is its ``serial``. The video can be a few pixels narrower than the sensor
window (1080 against 1088): :mod:`mvpose.io.footage` then takes the video's size.
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..cameras import Camera, Rig, check_units
from ..errors import CalibrationError

_RX = np.diag([1.0, -1.0, -1.0])


def is_qca(path: str | os.PathLike) -> bool:
    """True for a Qualisys calibration file name (``*.qca.txt`` or ``*.qca``)."""
    n = Path(path).name.lower()
    return n.endswith(".qca.txt") or n.endswith(".qca")


def _attrs(el, names, where: str) -> list[float]:
    out = []
    for n in names:
        v = el.get(n)
        if v is None:
            raise CalibrationError(f"{where}: missing attribute '{n}'")
        try:
            x = float(v)
        except ValueError:
            raise CalibrationError(f"{where}: attribute '{n}' is not numeric ({v!r:.40})") from None
        if not np.isfinite(x):
            raise CalibrationError(f"{where}: attribute '{n}' is not finite")
        out.append(x)
    return out


def load_qca(path: str | os.PathLike) -> Rig:
    """Read a Qualisys ``.qca.txt`` calibration as a :class:`~mvpose.cameras.Rig` (metres, OpenCV)."""
    p = Path(path)
    if not p.is_file():
        raise CalibrationError(f"{p}: calibration file not found")
    try:
        root = ET.parse(p).getroot()
    except ET.ParseError as e:
        raise CalibrationError(f"{p}: not a valid Qualisys XML file ({e})") from None
    cams = []
    for i, el in enumerate(root.iter("camera")):
        name = el.get("serial") or f"cam{i + 1:02d}"
        where = f"{p} camera {name}"
        fov, intr, tr = el.find("fov_video"), el.find("intrinsic"), el.find("transform")
        for tag, node in (("fov_video", fov), ("intrinsic", intr), ("transform", tr)):
            if node is None:
                raise CalibrationError(f"{where}: missing <{tag}>")
        left, top, right, bottom = _attrs(fov, ("left", "top", "right", "bottom"), f"{where} fov_video")
        size = (int(round(right - left + 1)), int(round(bottom - top + 1)))
        fu, fv, cu, cv = (x / 64.0 for x in _attrs(intr, ("focalLengthU", "focalLengthV", "centerPointU", "centerPointV"),
                                                   f"{where} intrinsic"))
        dist = np.array(_attrs(intr, ("radialDistortion1", "radialDistortion2", "tangentalDistortion1",
                                      "tangentalDistortion2"), f"{where} intrinsic")) / 64.0
        K = np.array([[fu, 0.0, cu - left], [0.0, fv, cv - top], [0.0, 0.0, 1.0]])
        r = np.array(_attrs(tr, [f"r{a}{b}" for a in "123" for b in "123"], f"{where} transform")).reshape(3, 3).T
        T = np.array(_attrs(tr, ("x", "y", "z"), f"{where} transform")) / 1000.0
        R = r.T
        t = -R @ T
        R, t = _RX @ R, _RX @ t
        if size[0] <= 0 or size[1] <= 0 or fu <= 0 or fv <= 0:
            raise CalibrationError(f"{where}: image size and focal lengths must be positive")
        cams.append(Camera(name, K, dist, R, t, size))
    if not cams:
        raise CalibrationError(f"{p}: no <camera> elements found")
    rig = Rig(tuple(cams), {"source": "qualisys", "file": p.name})
    check_units(rig, p)
    return rig
