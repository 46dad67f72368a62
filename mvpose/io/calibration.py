"""Reading a calibration by its file type (the one entry point the CLI and the footage reader use).

* ``*.qca.txt`` / ``*.qca``: Qualisys (:mod:`mvpose.io.qualisys`, converted as Pose2Sim does);
* a folder, ``intri.yml`` / ``extri.yml``: EasyMocap (:mod:`mvpose.io.easymocap`);
* anything else: anipose / Pose2Sim TOML (:func:`mvpose.cameras.load_toml`).
"""
from __future__ import annotations

import os
from pathlib import Path

from ..cameras import Rig, load_toml


def load_calibration(path: str | os.PathLike) -> Rig:
    """The rig of a calibration file or folder, by its type (see the module docstring)."""
    from .qualisys import is_qca, load_qca

    p = Path(path)
    if is_qca(p):
        return load_qca(p)
    if p.is_dir() or p.suffix.lower() in (".yml", ".yaml"):
        from .easymocap import load_easymocap

        return load_easymocap(p)
    return load_toml(p)
