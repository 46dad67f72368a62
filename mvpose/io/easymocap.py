"""EasyMocap calibration: ``intri.yml`` and ``extri.yml`` (OpenCV FileStorage).

intri.yml holds ``names`` (a sequence of camera names), ``K_<cam>`` (3x3) and ``dist_<cam>``
(1x5); extri.yml holds ``R_<cam>`` (Rodrigues 3x1) or ``Rot_<cam>`` (3x3) and ``T_<cam>``
(3x1, metres). Image sizes are not part of EasyMocap's files: mvpose stores them as
``H_<cam>`` / ``W_<cam>`` in intri.yml when it writes one, and otherwise takes them from the
principal point (2 * c + 1) until the images are read.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..cameras import Camera, Rig, check_units
from ..errors import CalibrationError


def _paths(path: Path) -> tuple[Path, Path]:
    if path.is_dir():
        return path / "intri.yml", path / "extri.yml"
    if path.name.startswith("extri"):
        return path.with_name(path.name.replace("extri", "intri")), path
    return path, path.with_name(path.name.replace("intri", "extri"))


def _open(path: Path) -> cv2.FileStorage:
    if not path.is_file():
        raise CalibrationError(f"{path}: calibration file not found")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError):  # OpenCV raises SystemError on some malformed files
        fs = None
    if fs is None or not fs.isOpened():
        raise CalibrationError(f"{path}: not a readable OpenCV YAML file")
    try:
        is_map = fs.root().isMap()
    except (cv2.error, SystemError):
        is_map = False
    if not is_map:  # e.g. a bare sequence or scalar: OpenCV asserts on every field lookup
        fs.release()
        raise CalibrationError(f"{path}: not an OpenCV YAML file of named fields")
    return fs


def _mat(fs: cv2.FileStorage, key: str, path: Path, shape=None, required=True):
    node = fs.getNode(key)
    if node.empty() or node.isNone():
        if required:
            raise CalibrationError(f"{path}: missing field '{key}'")
        return None
    if node.isReal() or node.isInt():
        m = np.array([node.real()])
    elif node.isString():
        raise CalibrationError(f"{path}: field '{key}' is not numeric ({node.string()[:40]!r})")
    else:
        try:
            m = node.mat()
        except cv2.error:
            m = None
        if m is None:
            raise CalibrationError(f"{path}: field '{key}' is not a numeric matrix")
    m = np.asarray(m, float)
    if not np.all(np.isfinite(m)):
        raise CalibrationError(f"{path}: field '{key}' holds a non-finite value")
    if shape is not None and m.size != int(np.prod(shape)):
        raise CalibrationError(f"{path}: field '{key}' has {m.size} values, expected {int(np.prod(shape))}")
    return m.reshape(shape) if shape is not None else m


def load_easymocap(path: str | Path) -> Rig:
    intri, extri = _paths(Path(path))
    fi, fe = _open(intri), _open(extri)
    try:
        return _load(fi, fe, intri, extri)
    except cv2.error as e:  # any other malformed structure OpenCV asserts on
        msg = str(e).strip().splitlines()[-1][:80] if str(e).strip() else type(e).__name__
        raise CalibrationError(f"{intri.parent}: malformed EasyMocap calibration ({msg})") from None


def _load(fi, fe, intri: Path, extri: Path) -> Rig:
    names_node = fi.getNode("names")
    if names_node.empty() or names_node.isNone():
        names_node = fe.getNode("names")
    if names_node.empty() or not names_node.isSeq():
        raise CalibrationError(f"{intri}: missing field 'names'")
    names = [names_node.at(i).string() or str(int(names_node.at(i).real())) for i in range(names_node.size())]
    cams = []
    for n in names:
        K = _mat(fi, f"K_{n}", intri, (3, 3))
        dist = _mat(fi, f"dist_{n}", intri, None, required=False)
        dist = np.zeros(5) if dist is None else dist.ravel()
        if dist.size not in (4, 5, 8):
            raise CalibrationError(f"{intri}: field 'dist_{n}' has {dist.size} values, expected 4, 5 or 8")
        Rot = _mat(fe, f"Rot_{n}", extri, (3, 3), required=False)
        if Rot is None:
            rvec = _mat(fe, f"R_{n}", extri, (3,))
            Rot = cv2.Rodrigues(rvec.reshape(3, 1))[0]
        T = _mat(fe, f"T_{n}", extri, (3,))
        H = _mat(fi, f"H_{n}", intri, None, required=False)
        W = _mat(fi, f"W_{n}", intri, None, required=False)
        if H is not None and W is not None:
            size = (int(W.ravel()[0]), int(H.ravel()[0]))
        else:
            size = (int(round(2 * K[0, 2] + 1)), int(round(2 * K[1, 2] + 1)))
        cams.append(Camera(n, K, dist, Rot, T, size))
    fi.release()
    fe.release()
    rig = Rig(tuple(cams), {"source": "easymocap"})
    check_units(rig, extri)
    return rig


def _open_for_writing(path: Path, rig: Rig) -> cv2.FileStorage:
    """An OpenCV FileStorage for writing, with the ``names`` sequence both files start with."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("names", cv2.FileNode_SEQ)
    for c in rig:
        fs.write("", c.name)
    fs.endWriteStruct()
    return fs


def save_easymocap(rig: Rig, folder: str | Path) -> tuple[Path, Path]:
    """Write ``intri.yml`` and ``extri.yml`` into ``folder``."""
    from .atomic import atomic_path

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    intri, extri = folder / "intri.yml", folder / "extri.yml"
    with atomic_path(intri, ".yml") as tmp:
        fs = _open_for_writing(tmp, rig)
        for c in rig:
            fs.write(f"K_{c.name}", c.K)
            d = c.dist if c.dist.size else np.zeros(5)
            fs.write(f"dist_{c.name}", d.reshape(1, -1))
            fs.write(f"H_{c.name}", int(c.size[1]))
            fs.write(f"W_{c.name}", int(c.size[0]))
        fs.release()
    with atomic_path(extri, ".yml") as tmp:
        fs = _open_for_writing(tmp, rig)
        for c in rig:
            fs.write(f"R_{c.name}", c.rvec.reshape(3, 1))
            fs.write(f"Rot_{c.name}", c.R)
            fs.write(f"T_{c.name}", c.t.reshape(3, 1))
        fs.release()
    return intri, extri
