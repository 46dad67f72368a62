"""Calibration files: the TOML schema that anipose and Pose2Sim share (one table per camera with
``name``, ``size`` = [width, height], ``matrix``, ``distortions``, ``rotation`` (Rodrigues),
``translation``; plus ``[metadata]``), and EasyMocap's ``intri.yml`` / ``extri.yml``
(:mod:`mvpose.io.easymocap`), and Qualisys ``.qca.txt`` (:mod:`mvpose.io.qualisys`, read only).
:func:`load_calibration` picks the reader by the file's type.
"""
from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from ..cameras import Camera, Rig, check_units
from ..errors import CalibrationError
from .atomic import write_text
from .easymocap import load_easymocap
from .tomlfile import read_toml



def _num_array(value, shape, where: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: not numeric ({value!r:.60})") from None
    if shape is not None and a.shape != shape:
        if not (shape == (-1,) and a.ndim == 1):
            raise CalibrationError(f"{where}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise CalibrationError(f"{where}: holds a non-finite value")
    return a


def load_toml(path: str | os.PathLike) -> Rig:
    """Read an anipose / Pose2Sim calibration TOML."""
    p = Path(path)
    data = read_toml(p, CalibrationError, "calibration file not found", "not a valid TOML file")
    cams = []
    for key, table in data.items():
        if key == "metadata" or not isinstance(table, dict):
            continue
        where = f"{p} [{key}]"
        for fld in ("size", "matrix", "distortions", "rotation", "translation"):
            if fld not in table:
                raise CalibrationError(f"{where}: missing field '{fld}'")
        name = str(table.get("name", key))
        size = _num_array(table["size"], (2,), f"{where} size")
        K = _num_array(table["matrix"], (3, 3), f"{where} matrix")
        dist = _num_array(table["distortions"], (-1,), f"{where} distortions")
        rvec = _num_array(table["rotation"], (3,), f"{where} rotation")
        tvec = _num_array(table["translation"], (3,), f"{where} translation")
        if dist.size not in (0, 4, 5, 8):
            raise CalibrationError(f"{where} distortions: expected 4, 5 or 8 coefficients, got {dist.size}")
        if size.min() <= 0 or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise CalibrationError(f"{where}: image size and focal lengths must be positive")
        R = cv2.Rodrigues(rvec.reshape(3, 1))[0]
        cams.append(Camera(name, K, dist, R, tvec, (int(size[0]), int(size[1]))))
    if not cams:
        raise CalibrationError(f"{p}: no camera tables found")
    rig = Rig(tuple(cams), dict(data.get("metadata", {})))
    check_units(rig, p)
    return rig


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v)} to TOML")


def dumps_toml(rig: Rig) -> str:
    """The rig as anipose / Pose2Sim calibration TOML text."""
    lines = []
    for i, c in enumerate(rig.cameras):
        lines.append(f"[cam_{i}]")
        lines.append(f"name = {_toml_value(c.name)}")
        lines.append(f"size = {_toml_value([int(c.size[0]), int(c.size[1])])}")
        lines.append(f"matrix = {_toml_value(c.K)}")
        d = c.dist if c.dist.size else np.zeros(5)
        lines.append(f"distortions = {_toml_value(d)}")
        lines.append(f"rotation = {_toml_value(c.rvec)}")
        lines.append(f"translation = {_toml_value(c.t)}")
        lines.append("")
    meta = {"adjusted": False, "error": 0.0}
    meta.update({k: v for k, v in rig.metadata.items() if isinstance(v, (bool, int, float, str, list))})
    lines.append("[metadata]")
    for k, v in meta.items():
        lines.append(f"{k} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"


def save_toml(rig: Rig, path: str | os.PathLike) -> None:
    """Write the rig as anipose / Pose2Sim calibration TOML (atomically)."""
    write_text(path, dumps_toml(rig))


def load_calibration(path: str | os.PathLike) -> Rig:
    """Load a calibration by its file type: ``.toml`` (anipose / Pose2Sim), a Qualisys
    ``.qca.txt`` (:mod:`mvpose.io.qualisys`, converted as Pose2Sim does), or an EasyMocap
    folder / ``intri.yml`` / ``extri.yml``."""
    from .qualisys import is_qca, load_qca

    p = Path(path)
    if is_qca(p):
        return load_qca(p)
    if p.is_dir() or p.suffix.lower() in (".yml", ".yaml"):
        return load_easymocap(p)
    return load_toml(p)
