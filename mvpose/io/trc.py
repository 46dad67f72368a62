"""Reading TRC marker files (OpenSim, Pose2Sim, mvpose's own export): the one parser behind
:func:`mvpose.export.trc.read_trc` and the reference reader of :mod:`mvpose.io.footage`."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import InputError

_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}


def read_trc_table(path: str | os.PathLike) -> tuple[list[str], np.ndarray, np.ndarray, float]:
    """A TRC file as it stands: (marker names, frame numbers (T,), positions (T, M, 3) in metres
    in the file's own axes, NaN where a field is empty, and the DataRate). Any problem is an
    :class:`InputError` naming the file."""
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{p}: cannot read TRC ({e})") from None
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise InputError(f"{p}: not a TRC file (no PathFileType header)")
    meta = dict(zip(lines[1].split("\t"), lines[2].split("\t")))
    try:
        rate = float(meta["DataRate"])
        m = int(meta["NumMarkers"])
    except (KeyError, ValueError):
        raise InputError(f"{p}: TRC header lacks DataRate or NumMarkers") from None
    scale = _UNITS.get(meta.get("Units", "m").strip(), 1.0)
    names = [s for s in lines[3].split("\t")[2:] if s][:m]
    frames, data = [], []
    for lineno, ln in enumerate(lines[5:], start=6):
        if not ln.strip():
            continue
        parts = ln.split("\t")
        try:
            f = float(parts[0])
            if not abs(f) < 2 ** 31:  # NaN, infinite, or past any frame number (numpy's int)
                raise InputError(f"{p}: line {lineno}: frame number {parts[0].strip()!r} out of range")
            frames.append(int(f))
            v = [float(x) if x.strip() != "" else np.nan for x in parts[2:2 + 3 * m]]
        except ValueError:
            raise InputError(f"{p}: line {lineno}: non-numeric value") from None
        data.append(v + [np.nan] * (3 * m - len(v)))
    return names, np.asarray(frames, int), np.asarray(data, float).reshape(-1, m, 3) * scale, rate
