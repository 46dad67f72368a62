"""TRC marker files (OpenSim, Pose2Sim): the 15 joints as markers named as the joints.

Layout (tab-separated, as Pose2Sim writes them)::

    PathFileType  4  (X/Y/Z)  <file name>
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
    50  50  12  15  m  50  0  12
    Frame#  Time  pelvis      left_hip ...
                  X1  Y1  Z1  X2  Y2  Z2 ...
    <blank line>
    0  0.000000  x y z ...

Axes are OpenSim's, **Y up**, converted from the world frame (Z up) the way Pose2Sim converts its
Z-up calibrations: TRC ``(X, Y, Z)`` = world ``(y, z, x)`` (a rotation, right-handed; a person
facing world +Y faces OpenSim's +X). Units metres. ``Frame#`` is mvpose's frame id, ``Time`` =
frame / frame rate. Rows are evenly spaced (:meth:`mvpose.export.motion.Motion.regular`); a frame
that was not fitted has empty fields.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..io.atomic import write_text
from ..io.trc import read_trc_table
from ..skeleton import JOINTS
from .motion import Motion

#: world (x, y, z) -> TRC (X, Y, Z) = (y, z, x); rows are the TRC axes
WORLD_TO_TRC = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def trc_text(joints, rate: float = 25.0, frames=None, name: str = "mvpose.trc") -> str:
    """TRC text of (T, 15, 3) world joints (metres) at frame ids ``frames`` (default 0..T-1)
    captured at ``rate`` frames per second."""
    J = np.asarray(joints, float)
    fr = np.arange(len(J)) if frames is None else np.asarray(frames, int)
    return motion_trc_text(Motion(fr, J, rate), name)


def motion_trc_text(motion: Motion, name: str = "mvpose.trc") -> str:
    m = motion.regular()
    T, n = len(m), len(JOINTS)
    rate = m.rate
    start = int(m.frames[0]) if T else 0
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{rate:g}\t{rate:g}\t{T}\t{n}\tm\t{rate:g}\t{start}\t{T}",
        "Frame#\tTime\t" + "\t\t\t".join(JOINTS) + "\t\t",
        "\t\t" + "\t".join(f"X{k + 1}\tY{k + 1}\tZ{k + 1}" for k in range(n)),
        "",
    ]
    P = m.joints @ WORLD_TO_TRC.T
    for t in range(T):
        vals = "\t".join("" if not np.isfinite(v) else f"{v:.6f}" for v in P[t].ravel())
        lines.append(f"{int(m.frames[t])}\t{m.times[t]:.6f}\t{vals}")
    return "\n".join(lines) + "\n"


def write_trc(path: str | os.PathLike, joints, rate: float = 25.0, frames=None) -> None:
    """Write :func:`trc_text` to ``path`` atomically."""
    write_text(path, trc_text(joints, rate, frames, Path(path).name))


def write_motion_trc(path: str | os.PathLike, motion: Motion) -> None:
    write_text(path, motion_trc_text(motion, Path(path).name))


def read_trc(path: str | os.PathLike, world: bool = True) -> tuple[list[str], np.ndarray, np.ndarray, float]:
    """Read a TRC file: (marker names, frames (T,), markers (T, M, 3), data rate).

    ``world``: convert the TRC's Y-up axes back to mvpose's world frame (Z up); in the units the
    file declares (``Units``; mm are converted to metres).
    """
    names, frames, P, rate = read_trc_table(path)
    if world:
        P = P @ WORLD_TO_TRC  # inverse of a rotation: its transpose, applied on the right
    return names, frames, P, rate
