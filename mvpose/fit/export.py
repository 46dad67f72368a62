"""Export of fitted joints: long CSV (``frame,joint,x,y,z``, metres) and TRC (OpenSim / Pose2Sim).

Both are written atomically (:mod:`mvpose.io.atomic`).
"""
from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from ..io.atomic import write_text
from ..skeleton import JOINTS


def _as_frames(joints) -> np.ndarray:
    J = np.asarray(joints, float)
    if J.ndim == 2:
        J = J[None]
    if J.ndim != 3 or J.shape[1:] != (len(JOINTS), 3):
        raise ValueError(f"expected joints of shape (T, {len(JOINTS)}, 3), got {J.shape}")
    return J


def csv_text(joints, frames=None) -> str:
    """Long CSV text: header ``frame,joint,x,y,z``, one row per frame and joint (metres).

    joints: (T, 15, 3) metres. frames: (T,) frame numbers (default 0..T-1).
    """
    J = _as_frames(joints)
    fr = np.arange(J.shape[0]) if frames is None else np.asarray(frames, int)
    out = io.StringIO()
    out.write("frame,joint,x,y,z\n")
    for t, f in enumerate(fr):
        for k, name in enumerate(JOINTS):
            x, y, z = J[t, k]
            out.write(f"{int(f)},{name},{x:.6f},{y:.6f},{z:.6f}\n")
    return out.getvalue()


def write_csv(path: str | os.PathLike, joints, frames=None) -> None:
    """Write :func:`csv_text` to ``path`` atomically."""
    write_text(path, csv_text(joints, frames))


def read_csv(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a long joints CSV: returns (frames (T,), joints (T, 15, 3) metres; NaN if missing).

    The same reader as the ground truth's (:func:`mvpose.io.footage.read_joints_csv`).
    """
    from ..io.footage import read_joints_csv

    frames, J = read_joints_csv(Path(path))
    return np.asarray(frames), J


def trc_text(joints, rate: float = 25.0, frames=None, name: str = "mvpose.trc") -> str:
    """TRC text (PathFileType 4, (X/Y/Z), units m), marker names = joint names.

    joints: (T, 15, 3) metres. rate: frames per second (DataRate = CameraRate = OrigDataRate).
    frames: frame numbers (default 1..T as TRC counts from 1); Time = (frame - first) / rate.
    """
    J = _as_frames(joints)
    T = J.shape[0]
    fr = np.arange(1, T + 1) if frames is None else np.asarray(frames, int)
    n = len(JOINTS)
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{rate:g}\t{rate:g}\t{T}\t{n}\tm\t{rate:g}\t{int(fr[0]) if T else 1}\t{T}",
        "Frame#\tTime\t" + "\t\t\t".join(JOINTS) + "\t\t",
        "\t\t" + "\t".join(f"X{k + 1}\tY{k + 1}\tZ{k + 1}" for k in range(n)),
        "",
    ]
    for t in range(T):
        vals = "\t".join("" if not np.isfinite(v) else f"{v:.6f}" for v in J[t].ravel())
        lines.append(f"{int(fr[t])}\t{(fr[t] - fr[0]) / rate:.6f}\t{vals}")
    return "\n".join(lines) + "\n"


def write_trc(path: str | os.PathLike, joints, rate: float = 25.0, frames=None) -> None:
    """Write :func:`trc_text` to ``path`` atomically."""
    write_text(path, trc_text(joints, rate, frames, Path(path).name))


def read_trc(path: str | os.PathLike) -> tuple[list[str], np.ndarray, np.ndarray, float]:
    """Read a TRC file: (marker names, frames (T,), joints (T, M, 3), data rate)."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    if not lines or not lines[0].startswith("PathFileType"):
        raise ValueError(f"{path}: not a TRC file")
    keys = lines[1].split("\t")
    vals = lines[2].split("\t")
    meta = dict(zip(keys, vals))
    rate = float(meta["DataRate"])
    m = int(meta["NumMarkers"])
    names = [s for s in lines[3].split("\t")[2:] if s]
    frames, data = [], []
    for ln in lines[5:]:
        if not ln.strip():
            continue
        parts = ln.split("\t")
        frames.append(int(parts[0]))
        v = [float(x) if x != "" else np.nan for x in parts[2:2 + 3 * m]]
        data.append(v)
    return names, np.asarray(frames), np.asarray(data, float).reshape(-1, m, 3), rate


class JointsExport:
    """The joint files a run was asked for (``--csv``, ``--trc``): a consumer of the frame
    results that keeps every fitted frame's joints (:meth:`add`) and writes the files at the
    end (:meth:`write`). ``rate``: the sequence's frames per second (the TRC's DataRate)."""

    def __init__(self, csv: str | os.PathLike | None = None, trc: str | os.PathLike | None = None,
                 rate: float = 25.0):
        self.csv, self.trc, self.rate = csv, trc, float(rate)
        self.frames: list[int] = []
        self.joints: list[np.ndarray] = []

    @property
    def wanted(self) -> bool:
        return bool(self.csv or self.trc)

    def add(self, result) -> None:
        if self.wanted and result.fit is not None:
            self.frames.append(result.frame)
            self.joints.append(result.fit.joints)

    def write(self) -> None:
        if self.csv:
            write_csv(self.csv, self.joints, frames=self.frames)
        if self.trc:
            write_trc(self.trc, self.joints, rate=self.rate, frames=self.frames)
